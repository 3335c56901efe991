"""The app's views: widgets and layout only; every number and figure comes from ``explain`` (and ``views``)."""

from __future__ import annotations

import functools
from pathlib import Path

import altair as alt
import numpy as np
import pandas as pd
import streamlit as st

from app.runs import OpenedRun
from app.trajectories import recording_panel, trajectories_panel, viser_panel
from atloc.errors import AtLocError
from atloc.models import ATTENTION_MODELS
from atloc.models.attention import UNIFORM_ROW_ENTROPY
from atloc.runs import RunDir
from explain import (attention, curves, distractors, embeddings, feature_distance, neighbours, render, saliency,
                     sanity)
from explain.annotations import sequence_annotations
from explain.cache import is_cached, open_sequence, run_labels, sequence_features, split_sequences


def _error_box(fn):
    """Run a view; an AtLocError (bad input, a broken run) shows as one line and the rest of the app works."""
    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except AtLocError as exc:
            st.error(str(exc))
    return wrapped


def _forward_passes(runs: list, names_of) -> None:
    """Compute the cached forward passes a view needs, with a progress bar (a no-op when all are cached).

    ``names_of(run)``: the sequences of that run the view reads. The work is ``explain.cache``'s; only
    the bar is here.
    """
    todo = [(run, name) for run in runs for name in names_of(run) if not is_cached(run, name)]
    if not todo:
        return
    bar = st.progress(0.0, text="forward passes")
    for k, (run, name) in enumerate(todo):
        bar.progress(k / len(todo), text=f"forward pass {k + 1} of {len(todo)}: {run.name}, {name}")
        sequence_features(run, name)
    bar.empty()


def _sequence_picker(opened: list[OpenedRun], key: str = "seq") -> str:
    names = opened[0].run.sequence_names()
    default = names.index("LOOP1") if "LOOP1" in names else 0
    return st.sidebar.selectbox("sequence", names, index=default, key=key)


# ------------------------------------------------------------------------------------------------ Runs

@_error_box
def runs_view(folder: Path, names: list[str]) -> None:
    """Paper-style tables across runs and sequences (from ``atloc eval``'s metrics.json) and training curves."""
    st.header("Runs")
    st.caption("How accurate is each run, per sequence, against always predicting the training mean?")
    rows = []
    for name in names:
        run_dir = RunDir(Path(folder) / name)
        try:
            data = run_dir.read_eval_metrics()
        except AtLocError as exc:  # one damaged run: its line, the others' numbers
            st.error(str(exc))
            continue
        for csv in run_dir.predictions_not_in_metrics(data):
            st.warning(f"{name}: {csv.name} is newer than the metrics.json this table reads (an interrupted or later "
                       f"`atloc eval`?); evaluate the run again")
        if data:
            for seq, m in {**data.get("sequences", {}), "overall": data.get("overall", {})}.items():
                if m.get("frames"):
                    rows.append({"run": name, "sequence": m.get("alias") or seq, "frames": m["frames"],
                                 "median t (m)": m["median_t_m"], "median R (deg)": m["median_r_deg"],
                                 "mean t (m)": m["mean_t_m"], "mean R (deg)": m["mean_r_deg"],
                                 "baseline median t (m)": m.get("baseline_median_t_m")})
    if rows:
        st.dataframe(pd.DataFrame(rows), hide_index=True, width="stretch")
    else:
        st.info("No run has been evaluated yet: `atloc eval RUN` writes the numbers this table shows.")
    frame = curves.training_curves({name: Path(folder) / name for name in names}, on_error=st.error)
    if frame.empty:
        return
    st.subheader("Training curves")

    def chart(column: str, title: str, data: pd.DataFrame, rule: float | None = None):
        part = data.dropna(subset=[column])
        lines = alt.Chart(part).mark_line(point=True).encode(
            x="epoch:Q", y=alt.Y(f"{column}:Q", title=title), color="run:N", tooltip=["run", "epoch", column])
        if rule is not None:
            lines += alt.Chart(pd.DataFrame({"y": [rule]})).mark_rule(strokeDash=[4, 4]).encode(y="y:Q")
        st.altair_chart(lines, width="stretch")

    left, right = st.columns(2)
    with left:
        chart("loss", "training loss", frame)
    if frame["val_median_t_m"].notna().any():
        with right:
            chart("val_median_t_m", "validation median position error (m)", frame)
    if frame["row_entropy"].notna().any():
        st.caption("Attention diagnostics (epoch 0: as initialised). A uniform row has entropy ln 256 = "
                   f"{UNIFORM_ROW_ENTROPY:.2f} nats (dashed), a one-hot row 0; |W(y)| / |x| is how much the "
                   "block changes the feature.")
        cols = st.columns(3)
        for col, (column, title, rule) in zip(cols, (
                ("row_entropy", "mean row entropy (nats)", UNIFORM_ROW_ENTROPY),
                ("row_max", "mean largest weight per row", None),
                ("branch_ratio", "|W(y)| / |x|", None))):
            with col:
                chart(column, title, frame, rule)


# ---------------------------------------------------------------------------------------------- Frames

@_error_box
def frames_view(opened: list[OpenedRun]) -> None:
    """One frame: the image with both runs' saliency, its distractor share, attention, errors, place, neighbours."""
    st.header("Frames")
    st.caption("Where does each model look in this frame, and what does it take the frame for?")
    seq = _sequence_picker(opened)
    runs = [o.run for o in opened]
    labels = run_labels(runs)
    refs = [open_sequence(r, seq) for r in runs]
    _forward_passes(runs, lambda r: [seq] + split_sequences(r, "train"))
    n = len(refs[0])
    c1, c2, c3, c4, c5 = st.columns([3, 2, 2, 2, 2])
    frame = c1.slider("frame", 0, n - 1, min(n - 1, st.session_state.get("frame", 0)), key="frame")
    method = c2.selectbox("method", saliency.METHODS, key="method")
    if not saliency.saliency_method(method).takes_target:  # the release's: its target is its own, shown, not
        # chosen (a widget of its own key, so the targets' selector never sees its options change under it)
        target = c3.selectbox("target", [saliency.saliency_method(method).fixed_target], key="release_target",
                              disabled=True,
                              help="the release's map is of the mean of the six normalised outputs")
    else:
        target = c3.selectbox("target", saliency.TARGETS, index=saliency.TARGETS.index(saliency.DEFAULT_TARGET),
                              key="target")
    show = c4.selectbox("show", ["overlay", "raw map"], key="saliency_show",
                        help="the map over the dimmed crop, or the map alone (its crop pixels, no blur)")
    blur = c5.number_input("blur σ (crop px)", 0.0, 4.0, 0.0, 0.5, key="saliency_blur",
                           help="Gaussian blur of the drawn map, in crop pixels (display only; 0: none)")
    display = render.Display(blur_sigma=float(blur), raw=show == "raw map")  # as the PNGs and Rerun draw it
    images = saliency.sequence_images(refs[0], np.array([frame]))
    cols = st.columns(1 + len(runs))
    cols[0].image(render.upsampled_images(images, display)[0], caption=f"{refs[0].label}, frame {frame}",
                  width="stretch", clamp=True)
    notes = sequence_annotations(refs[0])
    feats = [sequence_features(run, ref) for run, ref in zip(runs, refs)]  # each cached pass read once
    if notes is not None:  # the nulls need every frame's map (cached in the run once computed)
        with st.spinner(f"{method} saliency of {target} on every frame, for the distractor nulls"):
            shares = distractors.sequence_table(runs, seq, method, target)
            share_summary = distractors.summarise(shares, labels)
    for col, run, ref, label, f in zip(cols[1:], runs, refs, labels, feats):
        with st.spinner(f"{method} saliency of {target} ({label})"):
            maps = saliency.sequence_saliency(ref, method, target, frames=[frame])
        what = saliency.method_caption(method, target, run, run.config.data.crop_size)
        col.image(render.saliency_panels(images, maps, display, with_image=False)[0],
                  caption=f"{label}: {what}; {display.caption()}", width="stretch")
        text = f"error {f.t_error_m[frame]:.2f} m, {f.r_error_deg[frame]:.1f}°"
        if notes is not None:
            text += "; " + distractors.frame_caption(shares, share_summary, label, frame)
        col.caption(text)
        col.caption(sanity.verdict_caption(run, seq, method, target))
    if notes is None:
        st.caption("This dataset has no distractor masks (only generated scenes do).")
    else:
        st.caption("Null shares: uniform = the distractors' area; permutation = this frame's map under the other "
                   "frames' masks (frames a block length or more away, scaled to this frame's area); mean map = "
                   "this frame's mask under the mean of the other frames' maps. Sequence ratios are of means "
                   f"over frames with at least {distractors.MIN_AREA:.0%} distractors, with 95% block-jackknife "
                   "intervals; 'looks away' needs both intervals below 1 and both ratios below those of the "
                   "controls (the same method on the network with every weight re-initialised, and the input "
                   "alone) beyond their intervals, else 'not specific to the model'.")
    left, right = st.columns(2)
    with left:
        st.subheader("Place on the route")
        truth = feats[0].t_true
        route = pd.concat([pd.DataFrame({"east": truth[:, 1], "north": truth[:, 0], "kind": "ground truth"})]
                          + [pd.DataFrame({"east": f.t_pred[:, 1], "north": f.t_pred[:, 0],
                                           "kind": f"{label} prediction"}) for f, label in zip(feats, labels)])
        here = pd.DataFrame({"east": [truth[frame, 1]], "north": [truth[frame, 0]]})
        base = alt.Chart(route).mark_circle(size=12).encode(
            x=alt.X("east:Q", scale=alt.Scale(zero=False)), y=alt.Y("north:Q", scale=alt.Scale(zero=False)),
            color="kind:N")
        st.altair_chart(base + alt.Chart(here).mark_point(size=200, color="black", shape="cross").encode(
            x="east:Q", y="north:Q"), width="stretch")
    with right:
        if runs[0].model_name in ATTENTION_MODELS:
            st.subheader("Attention matrix")
            rows, mats = attention.attention_matrices(refs[0], [frame])
            st.pyplot(attention.matrices_figure(rows, mats, f"{labels[0]}, frame {frame}"))
        if attention.spatial_names(runs[0]):
            st.subheader("Spatial attention")
            got = attention.spatial_attention_maps(refs[0], [frame])
            for name, maps in got.maps.items():
                st.image(render.saliency_panels(images, maps, display, with_image=False)[0], width="stretch",
                         caption=f"{labels[0]}: {name} attention (the last decoder layer's, of the scene's query); "
                                 f"entropy {got.entropy[name][0]:.2f} of {got.uniform[name]:.2f} nats (uniform)")
        st.subheader("Nearest training frames in feature space")
        st.dataframe(neighbours.nearest_training_frames(runs[0], seq, frame, k=5), hide_index=True)


# ------------------------------------------------------------------------------------ Feature distance

@_error_box
def feature_distance_view(opened: list[OpenedRun]) -> None:
    """The paper's Fig. 8 from a chosen start frame, with the annotations under it."""
    st.header("Feature distance")
    st.caption("Do the features stay put when only traffic or light changes, and move when the camera does?")
    seq = _sequence_picker(opened, key="fd_seq")
    runs = [o.run for o in opened]
    n = len(open_sequence(runs[0], seq))
    c1, c2, c3 = st.columns(3)
    start = c1.number_input("start frame", 0, n - 1, 0, key="fd_start")
    feature = c2.selectbox("feature", ["attended", "encoder"], key="fd_feature")
    normalise = c3.selectbox("normalise", feature_distance.NORMALISE_CHOICES, key="fd_normalise")
    _forward_passes(runs, lambda r: [seq] + (split_sequences(r, "train") if normalise == "train" else []))
    with st.spinner("feature distances"):
        profile = feature_distance.feature_distance_profile(runs, seq, int(start), feature, normalise)
    st.pyplot(feature_distance.profile_figure(profile))
    st.dataframe(profile.summary(), width="content")


# ------------------------------------------------------------------------------------------ Embeddings

@_error_box
def embeddings_view(opened: list[OpenedRun]) -> None:
    """Interactive maps of a split's features with the numbers beside them, per run."""
    st.header("Embeddings")
    st.caption("Do spatially close images get close features, and distant ones distant features?")
    c1, c2, c3 = st.columns(3)
    split = c1.selectbox("split", ["test", "train"], key="emb_split")
    method = c2.selectbox("method", list(embeddings.METHODS), key="emb_method")
    colour = c3.selectbox("colour by", ["route_position_m", "sequence", "t_error_m"], key="emb_colour")
    runs = [o.run for o in opened]
    labels = run_labels(runs)
    _forward_passes(runs, lambda r: split_sequences(r, split) + split_sequences(r, "train"))
    results = []
    for run, label in zip(runs, labels):
        with st.spinner(f"{method} of {label}'s {split} features (cached after the first time)"):
            results.append(embeddings.analyse_run(run, label, split, [method]))
    cols = st.columns(len(results))
    for col, res in zip(cols, results):
        table = res.table
        col.subheader(res.label)
        chart = alt.Chart(table).mark_circle(size=18).encode(
            x=alt.X(f"{method}_x:Q", title=None), y=alt.Y(f"{method}_y:Q", title=None),
            color=alt.Color(f"{colour}:{'N' if colour == 'sequence' else 'Q'}",
                            scale=alt.Scale(scheme="sinebow") if colour == "route_position_m" else alt.Undefined),
            tooltip=["sequence", "frame", "frame_id", alt.Tooltip("x:Q", format=".1f"),
                     alt.Tooltip("y:Q", format=".1f"), alt.Tooltip("z:Q", format=".1f"),
                     alt.Tooltip("t_error_m:Q", format=".2f")]).interactive()
        col.altair_chart(chart, width="stretch")
    st.subheader("Separation numbers")
    st.dataframe(embeddings.metrics_table({r.label: r.metrics for r in results}), width="stretch")


# ---------------------------------------------------------------------------------------- Trajectories

@_error_box
def trajectories_view(opened: list[OpenedRun]) -> None:
    """Ground truth against prediction in 3D, coloured by error; the Rerun recording; the viser scene."""
    st.header("Trajectories")
    st.caption("Where along the route does each model go wrong, and by how much?")
    seq = _sequence_picker(opened, key="traj_seq")
    trajectories_panel(opened, seq)
    left, right = st.columns(2)
    with left:
        recording_panel(opened, seq)
    with right:
        viser_panel(opened, seq)
