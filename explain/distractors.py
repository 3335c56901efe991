"""Saliency on distractors: the paper's claim (attention ignores cars, people) against location-matched nulls.

For each frame of a generated sequence, the share of the saliency mass on
distractor pixels (their masks from ``atloc_annotations.npz``, brought to the
network's input crop), against what that share would be if the map did not
care where this frame's distractors are: their area (right only for a map
spread evenly), the frame's map under the other frames' masks (permutation)
and the run's usual map under the frame's mask (mean map). The statistics and
their intervals: ``explain.distractor_stats``; the tables, the verdicts and
each claim set beside its controls (the same method on the run's network with
every stage re-initialised, and the input alone): ``explain.distractor_tables``.
"Looks away" is said only when both location-matched intervals lie below 1
and the controls do not say the same, "looks at" likewise above; real datasets
have no masks: their sequences are reported and skipped.

    python -m explain.distractors --seq LOOP1 LOOP2 PROBE_STATIC
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from atloc.command import Command, add_out_argument, add_progress_argument, add_run_arguments, add_seq_argument
from atloc.errors import AtLocError
from atloc.fileio import atomic_path, write_json_atomic
from atloc.runs import Run
from explain import controls
from explain.annotations import no_annotations_message, sequence_annotations
from explain.cache import open_runs, open_sequence, run_labels, split_sequences
from explain.distractor_stats import LOOKS_AT, LOOKS_AWAY, MIN_AREA, NULLS
from explain.distractor_tables import (
    CONTROL_SEED,
    NOT_SPECIFIC,
    control_label,
    run_area,
    share_table,
    summarise,
    summary_labels,
)
from explain.intervals import LEVEL, TOO_SHORT
from explain.saliency import sequence_saliency
from explain.saliency_methods import METHODS, SaliencyMethod, saliency_method
from explain.saliency_targets import DEFAULT_TARGET, TARGETS

log = logging.getLogger(__name__)

def sequence_table(runs: list[Run], seq: str, method: str | SaliencyMethod = "gradxinput", target: str | None = None,
                   min_area: float = MIN_AREA, progress: bool = False, with_controls: bool = True
                   ) -> pd.DataFrame | None:
    """Per frame of ``seq``: the distractor area, the nulls' gap (``block_length``) and, per run, the observed
    share, both location-matched nulls and the three ratios (``ratio_uniform`` = share / area); None without
    masks. ``attrs["null_inputs"]`` keeps what ``summarise`` needs to recompute the nulls (``share_table``).
    ``with_controls``: the same columns for each run's controls (``control_label``): its fully randomised
    network's maps of the method and the input-alone maps, which ``summarise`` sets the run's claim beside."""
    method = saliency_method(method)
    target = method.check_target(target)
    labels = run_labels(runs)
    refs = [open_sequence(run, seq) for run in runs]
    for run, ref in zip(runs[1:], refs[1:]):
        if len(ref) != len(refs[0]):
            raise AtLocError(f"{seq}: {len(ref)} frames in {run.dir.path}, {len(refs[0])} in {runs[0].dir.path}; "
                             f"compare runs of one dataset")
    notes = sequence_annotations(refs[0])  # the dataset's masks, read once (each run crops them its own way)
    if notes is None:
        log.info(no_annotations_message(refs[0]))
        return None
    maps, masks = {}, {}
    rows = np.arange(len(refs[0]))
    for run, label, ref in zip(runs, labels, refs):
        mask = notes.crop_masks(run.config.data.resize, run.config.data.crop_size, preprocess=run.config.data.preprocess)
        masks[label] = mask
        maps[label] = sequence_saliency(ref, method, target, progress=progress)
        if with_controls:  # the same method on the network that learnt nothing, and the input alone: same masks
            random = controls.model_maps(ref, method, target, rows, controls.fully_random(run.model, CONTROL_SEED))
            maps[control_label(label, "random")], masks[control_label(label, "random")] = random.absolute, mask
            maps[control_label(label, "input")] = controls.input_maps(ref, rows).absolute
            masks[control_label(label, "input")] = mask
    return share_table(refs[0].label, refs[0].index.sequences[0].frame_ids, maps, masks, min_area)


def _with_interval(r, name: str) -> str:
    """'1.05 [0.99, 1.11]' for ratio ``name`` of a summary row; the bare ratio when it has no interval."""
    mid, lo, hi = r[f"ratio_{name}"], r[f"ratio_{name}_lo"], r[f"ratio_{name}_hi"]
    return f"{mid:.2f} [{lo:.2f}, {hi:.2f}]" if np.isfinite(lo) and np.isfinite(hi) else f"{mid:.2f} (no interval)"


def _frames_words(r) -> str:
    """'192 frames, about 29 independent, 4 groups' for a summary row."""
    words = f"{r['frames']} frames, about {r['independent_frames']:.0f} independent"
    return words + (f", {r['interval_groups']} groups" if r["interval_groups"] else "")


def verdict_lines(summary: pd.DataFrame) -> list[str]:
    """One line per run and sequence: both location-matched ratios with their intervals, and the verdict
    (with the reason when there is no interval)."""
    out = []
    for _, r in summary.iterrows():
        said = r["verdict"] + (f" ({r['interval_reason']})" if r["interval_reason"] else "")
        if isinstance(r.get("verdict_reason"), str) and r["verdict_reason"]:
            said += f" ({r['verdict_reason']})"
        out.append(f"{r['sequence']}, {r['run']}: observed / permutation null {_with_interval(r, 'permutation')}, "
                   f"observed / mean-map null {_with_interval(r, 'mean_map')} ({_frames_words(r)}): {said}")
    return out


def frame_caption(table: pd.DataFrame, summary: pd.DataFrame, label: str, frame: int) -> str:
    """The app's words for one frame and run: observed share, the three nulls, and the sequence's ratios."""
    row = table.iloc[int(frame)]
    seq = summary[summary["run"] == label].iloc[0]
    pct = lambda v: "n/a" if not np.isfinite(v) else f"{v:.1%}"  # noqa: E731
    return (f"saliency on distractors {pct(row[f'share_{label}'])} of the mass; nulls: uniform (their area) "
            f"{pct(run_area(table, label)[int(frame)])}, permutation {pct(row[f'null_permutation_{label}'])}, mean map "
            f"{pct(row[f'null_mean_map_{label}'])}. Sequence, observed / null: permutation "
            f"{_with_interval(seq, 'permutation')}, mean map {_with_interval(seq, 'mean_map')} "
            f"(95%, {_frames_words(seq)}): {seq['verdict']}"
            + (f" ({seq['verdict_reason']})" if isinstance(seq.get("verdict_reason"), str) and seq["verdict_reason"]
               else ""))


def share_figure(tables: list[pd.DataFrame], summary: pd.DataFrame, labels: list[str], title: str = "") -> Figure:
    """Left: observed / null per sequence, run and null with its 95% block-jackknife interval (1 = as the null).
    Right: the observed share against the permutation null, per frame."""
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax_bar, ax_pts = fig.subplots(1, 2)
    seqs = list(dict.fromkeys(summary["sequence"]))
    groups = [(label, null) for label in labels for null in NULLS]
    width = 0.8 / max(1, len(groups))
    markers = {"uniform": "s", "permutation": "o", "mean_map": "^"}
    for k, (label, null) in enumerate(groups):
        rows = summary[summary["run"] == label].set_index("sequence").reindex(seqs)
        mid = rows[f"ratio_{null}"].to_numpy(np.float64)
        err = np.abs(np.vstack([mid - rows[f"ratio_{null}_lo"], rows[f"ratio_{null}_hi"] - mid]))
        ax_bar.errorbar(np.arange(len(seqs)) + k * width, mid, yerr=np.nan_to_num(err), fmt=markers[null],
                        color=f"C{labels.index(label)}", capsize=3, label=f"{label}, {null.replace('_', '-')} null",
                        alpha=0.5 if null == "uniform" else 1.0)
    ax_bar.axhline(1.0, color="k", lw=0.8, ls="--")
    ax_bar.set_xticks(np.arange(len(seqs)) + width * (len(groups) - 1) / 2, [s.split(" ")[0] for s in seqs])
    ax_bar.set_ylabel("observed share / null share")
    ax_bar.set_title("ratio of means per sequence, 95% block jackknife")
    ax_bar.legend(fontsize=7)
    table = pd.concat(tables)
    for label in labels:
        keep = table[f"ratio_permutation_{label}"].notna()
        ax_pts.scatter(table.loc[keep, f"null_permutation_{label}"], table.loc[keep, f"share_{label}"], s=6,
                       alpha=0.5, label=label)
    top = float(np.nanmax([np.nanmax(table[f"null_permutation_{label}"]) for label in labels])) \
        if len(table) and np.isfinite(table[[f"null_permutation_{label}" for label in labels]].to_numpy()).any() \
        else 1.0
    ax_pts.plot([0, top], [0, top], "k--", lw=0.8, label="share = null")
    ax_pts.set_xlabel("permutation null (share under other frames' masks)")
    ax_pts.set_ylabel("saliency share on distractors")
    ax_pts.set_title("per frame")
    ax_pts.legend()
    if title:
        fig.suptitle(title)
    return fig


def main(runs: list[Path] | None = None, seq: list[str] | None = None, method: str = "gradxinput",
         target: str | None = None, checkpoint: str = "auto", root: Path | None = None, out: Path | None = None,
         min_area: float = MIN_AREA, progress: bool = True) -> Path | None:
    """Write the per-frame CSV, the summary CSV and JSON and the plot; returns the summary CSV (None: no masks).

    ``target`` None: the method's default (``SaliencyMethod.check_target``)."""
    chosen = saliency_method(method)
    target = chosen.check_target(target)
    opened = open_runs(runs, checkpoint, root)
    labels = run_labels(opened)
    names = seq or split_sequences(opened[0], "test")
    tables = [t for t in (sequence_table(opened, s, chosen, target, min_area, progress) for s in names)
              if t is not None]
    if not tables:
        print(f"no sequence of {', '.join(names)} has distractor masks (real datasets have none): nothing written")
        return None
    shown_labels = summary_labels(tables[0], labels)  # each run, then its controls
    summary = pd.concat([summarise(t, shown_labels, min_area) for t in tables], ignore_index=True)
    out = Path(out) if out is not None else opened[0].dir.path / "explain" / "distractors"
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{chosen.name}_{target}"
    with atomic_path(out / f"frames_{stem}.csv") as tmp:
        pd.concat(tables).to_csv(tmp, index=False)
    with atomic_path(out / f"summary_{stem}.csv") as tmp:
        summary.to_csv(tmp, index=False)
    write_json_atomic(out / f"summary_{stem}.json", {
        "method": chosen.name, "target": target, "runs": labels, "min_area": min_area, "level": LEVEL, "nulls": {
            "uniform": "the distractors' area a_i (right only for a map spread evenly over the crop)",
            "permutation": "a_i * sum_j C[i, j] / sum_j a_j over frames j with |i - j| >= block_length: "
                           "this frame's map under the other frames' masks, scaled to this frame's area",
            "mean_map": "mean over frames j with |i - j| >= block_length of C[j, i]: the share of the mean of "
                        "the other frames' unit-mass maps under this frame's mask"},
        "ratio": "sum(observed) / sum(null) over the counted frames (area >= min_area), with a 95% interval from "
                 "a block jackknife (explain.intervals): interval_groups groups of consecutive frames, as many as "
                 "the independent_frames allow, the nulls recomputed without each group, Student's t quantiles",
        "block_length": "the nulls' gap: frames nearer than this to a frame are left out of its nulls",
        "verdict": f"'{LOOKS_AWAY}' / '{LOOKS_AT}' only when both location-matched intervals lie below / above 1 "
                   f"and the run's ratios differ from both controls' (its fully randomised network's map, the input "
                   f"alone) beyond their intervals, for both nulls; '{NOT_SPECIFIC}' when a control makes the same "
                   f"claim (verdict_reason); '{TOO_SHORT}' when the sequence holds too few independent frames "
                   f"(interval_reason); verdict_nulls: the verdict before the controls",
        "controls": {"random": f"the run's network with every stage re-initialised (seed {CONTROL_SEED}), the same "
                               "method and target", "input": "|normalised input| maximised over channels, no model"},
        "summary": summary.to_dict(orient="records")})
    with atomic_path(out / f"share_{stem}.png") as tmp:
        share_figure(tables, summary, shown_labels, f"{chosen.name} saliency of {target} on distractors").savefig(
            tmp, dpi=110)
    shown = summary[["sequence", "run", "frames", "independent_frames", "interval_groups", "mean_area", "mean_share",
                     "mean_null_permutation", "mean_null_mean_map", "ratio_uniform", "ratio_permutation",
                     "ratio_mean_map"]]
    print(shown.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print("\n".join(verdict_lines(summary)))
    print(f"wrote {out / f'frames_{stem}.csv'}, {out / f'summary_{stem}.csv'} (and .json), "
          f"{out / f'share_{stem}.png'}")
    return out / f"summary_{stem}.csv"


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The command's flags, one to one with ``main``'s parameters."""
    add_run_arguments(parser, many=True)
    add_seq_argument(parser, many=True, default="the test split's")
    parser.add_argument("--method", default="gradxinput", help=f"one of {', '.join(METHODS)}")
    parser.add_argument("--target", default=None,
                        help=f"one of {', '.join(TARGETS)} (default {DEFAULT_TARGET}); not with --method release")
    add_out_argument(parser, "RUN/explain/distractors")
    parser.add_argument("--min-area", type=float, default=MIN_AREA,
                        help="frames with less distractor area are left out of the ratios")
    add_progress_argument(parser)


COMMAND = Command(main, add_flags)

if __name__ == "__main__":
    COMMAND.run_as_main()
