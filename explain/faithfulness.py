"""Faithfulness in pose units: do the pixels a saliency map ranks first move the pose when they are taken away?

Deletion and insertion curves (Petsiuk et al., RISE, 2018; ROAD, Rong et al., ICML 2022) over the normalised
crop x (C, S, S) the network sees, through a copy of the model for inference (``PoseRegressor.inference_copy``):

- the orders (``explain.deletion_orders``): the crop's pixels in square blocks of ``block`` pixels ranked by the
  method's saliency map of the target (``map``, ``explain.saliency.sequence_saliency``, cached; the method from
  the registry, ``explain.saliency_methods``), or by a control: ``random`` (seeded per frame), ``input`` (|x|, no
  model) and ``sobel`` (the input's edges, no model);
- the imputations (``explain.imputation``): what a removed pixel becomes: ``blur``, ``mean`` (the training mean)
  or ``road`` (ROAD's noisy linear imputation, tested equal to Quantus');
- the curves (``explain.faithfulness_curves``): at step k of ``steps`` the first round(k / steps * blocks) blocks
  removed (deletion) or put back (insertion), and after each step the change of the target and the position and
  rotation errors against the ground truth; areas under them as trapezoids over the fraction (0..1);
- what they say (``explain.faithfulness_metrics``): each order's mean areas and the map's area minus each
  control's, with its interval over frames and whether the map beats the control beyond it. For deletion a
  larger area of target change means the order finds what moves the target sooner; for insertion a smaller one
  means it puts back what sets the target sooner.

Beside the curves, per frame, captum's ``infidelity`` and ``sensitivity_max`` of the method's map
(``explain.captum_metrics``), each over ``perturb_samples`` perturbations seeded per frame.

Outputs in ``RUN/explain/faithfulness/<seq>/<method>_<target>/``: ``curves.csv`` (one row per frame, imputation,
curve, order and step), ``aucs.csv`` (one row per frame, imputation, curve and order), ``frames.csv`` (one row per
frame: its errors, infidelity and sensitivity), ``summary.json`` and ``curves.png`` (the mean curves per order).

    python -m explain.faithfulness --run runs/demo/atloc --seq LOOP1 --method gradxinput --target t_norm
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from matplotlib.figure import Figure
from tqdm import tqdm

from atloc.command import (
    Command,
    add_out_argument,
    add_progress_argument,
    add_run_arguments,
    add_seq_argument,
    non_negative_int,
    positive_int,
)
from atloc.errors import AtLocError
from atloc.fileio import atomic_path, write_json_atomic
from atloc.runs import open_run
from explain.cache import check_frames, frame_batches, open_sequence, split_sequences
from explain.captum_metrics import (
    INFIDELITY_SIGMA,
    PERTURB_SAMPLES,
    SENSITIVITY_RADIUS,
    infidelity_scores,
    sensitivity_scores,
)
from explain.deletion_orders import ORDER_HELP, ORDERS, check_settings, default_block, order_scores
from explain.faithfulness_curves import (
    CURVE_BATCH,
    CURVES,
    DEFAULT_STEPS,
    QUANTITIES,
    QUANTITY_LABELS,
    Curves,
    Settings,
    faithfulness_curves,
    trapezoid,
)
from explain.faithfulness_metrics import mean_curves, summary
from explain.imputation import DEFAULT_IMPUTATIONS, IMPUTATIONS, ROAD_NOISE, check_imputations, default_blur_sigma
from explain.method_options import MethodOptions
from explain.saliency import sequence_saliency
from explain.saliency_methods import METHODS, saliency_method
from explain.saliency_targets import DEFAULT_TARGET, TARGETS

def curve_table(curves: Curves, rows: np.ndarray, frame_ids: np.ndarray) -> pd.DataFrame:
    """One row per frame, imputation, curve, order and step: the fraction and every quantity."""
    i, c, o, b, k = np.indices(curves.values["target_change"].shape).reshape(5, -1)
    table = pd.DataFrame({"frame": rows[b], "frame_id": frame_ids[b], "imputation": np.array(curves.imputations)[i],
                          "curve": np.array(CURVES)[c], "order": np.array(curves.orders)[o], "step": k,
                          "fraction": curves.fractions[k]})
    for q in ("target", *QUANTITIES):
        table[q] = curves.values[q].reshape(-1)
    return table


def auc_table(curves: Curves, rows: np.ndarray, frame_ids: np.ndarray) -> pd.DataFrame:
    """One row per frame, imputation, curve and order: the area under each quantity's curve (``auc_<quantity>``)."""
    aucs = curves.aucs()
    i, c, o, b = np.indices(aucs["target_change"].shape).reshape(4, -1)
    table = pd.DataFrame({"frame": rows[b], "frame_id": frame_ids[b], "imputation": np.array(curves.imputations)[i],
                          "curve": np.array(CURVES)[c], "order": np.array(curves.orders)[o]})
    for q in QUANTITIES:
        table[f"auc_{q}"] = aucs[q].reshape(-1)
    return table


def curves_figure(fractions: np.ndarray, means: np.ndarray, imputations: tuple[str, ...], orders: tuple[str, ...],
                  title: str = "") -> Figure:
    """The mean curves per order. means: (imputations, curves, orders, quantities, steps + 1), ``QUANTITIES`` in
    order; one row of panels per quantity, one column per imputation and curve, the area in each legend."""
    n_cols = len(imputations) * len(CURVES)
    fig = Figure(figsize=(3.2 * n_cols, 2.6 * len(QUANTITIES) + 0.5), layout="constrained")
    axes = np.asarray(fig.subplots(len(QUANTITIES), n_cols, squeeze=False))
    for i, imputation in enumerate(imputations):
        for c, curve in enumerate(CURVES):
            col = i * len(CURVES) + c
            for q, quantity in enumerate(QUANTITIES):
                ax = axes[q, col]
                for o, name in enumerate(orders):
                    y = means[i, c, o, q]
                    ax.plot(fractions, y, marker=".", label=f"{name} ({trapezoid(y, fractions):.3g})")
                ax.set_title(f"{curve}, {imputation}", fontsize=9)
                ax.set_xlabel("fraction of blocks " + ("removed" if curve == "deletion" else "put back"), fontsize=8)
                ax.set_ylabel(QUANTITY_LABELS[quantity], fontsize=8)
                ax.grid(alpha=0.3)
                ax.legend(fontsize=7, title="order (area)", title_fontsize=7)
    if title:
        fig.suptitle(title)
    return fig


def main(run: Path, seq: str | None = None, method: str = "gradxinput", target: str | None = None,
         frames: list[int] | None = None, imputation: list[str] | None = None, steps: int = DEFAULT_STEPS,
         block: int | None = None, seed: int = 0, blur_sigma: float | None = None, road_noise: float = ROAD_NOISE,
         perturb_samples: int = PERTURB_SAMPLES, checkpoint: str = "auto", root: Path | None = None,
         out: Path | None = None, batch_size: int = 32, overwrite: bool = False, progress: bool = True) -> Path:
    """Deletion and insertion curves of one sequence's frames (default all) for the map of ``method`` and
    ``target`` beside the control orders, with captum's infidelity and sensitivity; returns the output folder
    (``RUN/explain/faithfulness/<seq>/<method>_<target>``). ``seed``: the random order, ROAD's noise, captum's
    perturbations and SmoothGrad's noise."""
    chosen = saliency_method(method)
    target = chosen.check_target(target)
    imputations = check_imputations(imputation)
    if blur_sigma is not None and not blur_sigma > 0:
        raise AtLocError(f"blur sigma {blur_sigma}: must be above 0 (crop pixels)")
    if not road_noise >= 0:
        raise AtLocError(f"ROAD noise {road_noise}: must be 0 or more (normalised units)")
    opened = open_run(run, checkpoint, root)
    crop = opened.config.data.crop_size
    block = default_block(crop) if block is None else block
    blocks = check_settings(crop, block, steps)
    sigma = default_blur_sigma(crop) if blur_sigma is None else float(blur_sigma)
    settings = Settings(steps, block, imputations, sigma, float(road_noise), seed)
    ref = open_sequence(opened, seq or split_sequences(opened, "test")[0])
    rows = check_frames(ref, frames)
    options = MethodOptions(seed=seed)
    maps = sequence_saliency(ref, chosen, target, rows, batch_size, options=options, overwrite=overwrite,
                             progress=progress)
    where = {int(r): i for i, r in enumerate(rows)}
    model = opened.model
    model.eval()
    fast = model.inference_copy()  # the curves' and infidelity's forward passes, no gradients
    truth_all = ref.dataset.targets
    poses_all = ref.index.poses
    frame_ids = ref.index.sequences[0].frame_ids.astype(np.int64)
    parts: list[Curves] = []
    infidelity, sensitivity = [], []
    per_chunk = max(1, batch_size // steps)  # a chunk's perturbed images of one curve make about one batch
    bar = tqdm(total=len(rows) * len(imputations) * len(CURVES) * len(ORDERS), disable=not progress,
               desc=f"faithfulness {chosen.name} {target} {ref.label}", unit="curve", leave=False)
    with bar:
        for chunk_rows, _, x in frame_batches(ref, per_chunk, rows):
            k = [where[int(r)] for r in chunk_rows]
            chunk_maps = maps[k]
            truth = truth_all[chunk_rows]
            scores = order_scores(x.numpy(), chunk_maps, chunk_rows, block, seed)
            parts.append(faithfulness_curves(fast, x, scores, target, settings, chunk_rows, truth.numpy(),
                                             poses_all[chunk_rows], opened.stats.pose, CURVE_BATCH, bar))
            infidelity.append(infidelity_scores(fast, x, torch.from_numpy(chunk_maps), target, truth, chunk_rows,
                                                seed, perturb_samples))
            sensitivity.append(sensitivity_scores(model, x, chosen, target, truth, chunk_rows, seed, options,
                                                  perturb_samples))
    curves = Curves(parts[0].fractions, parts[0].imputations, parts[0].orders,
                    {q: np.concatenate([p.values[q] for p in parts], axis=3) for q in parts[0].values},
                    {q: np.concatenate([p.base[q] for p in parts]) for q in parts[0].base})
    infid, sens = np.concatenate(infidelity), np.concatenate(sensitivity)
    name, what = chosen.label(opened, crop), chosen.caption(target, opened, crop, options)
    out = Path(out) if out is not None else opened.dir.path / "explain" / "faithfulness" / ref.stem / f"{name}_{target}"
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "curves.csv") as tmp:
        curve_table(curves, rows, frame_ids[rows]).to_csv(tmp, index=False)
    with atomic_path(out / "aucs.csv") as tmp:
        auc_table(curves, rows, frame_ids[rows]).to_csv(tmp, index=False)
    frame_table = pd.DataFrame({"frame": rows, "frame_id": frame_ids[rows], "target": curves.base["target"],
                                "t_error_m": curves.base["t_error_m"], "r_error_deg": curves.base["r_error_deg"],
                                "infidelity": infid, "sensitivity_max": sens})
    with atomic_path(out / "frames.csv") as tmp:
        frame_table.to_csv(tmp, index=False)
    result = {
        "sequence": ref.label, "method": chosen.name, "target": target, "caption": what, "frames": len(rows),
        "crop": crop, "block": block, "blocks": blocks, "steps": steps, "fractions": curves.fractions.tolist(),
        "seed": seed, "orders": {o: ORDER_HELP[o] for o in ORDERS},
        "imputations": {i: {"blur": {"sigma_px": sigma, "border": "reflect-101 (OpenCV's default)"},
                            "mean": {"value": 0.0, "units": "normalised (the training mean image)"},
                            "road": {"noise_std": float(road_noise), "units": "normalised"}}[i] for i in imputations},
        "reading": {"deletion": "larger area of target change: the order finds what moves the target sooner",
                    "insertion": "smaller area of target change: the order puts back what sets the target sooner"},
        "captum_settings": {"infidelity": {"perturbation": f"I ~ N(0, {INFIDELITY_SIGMA}^2) per input value",
                                           "normalize": True, "n_perturb_samples": perturb_samples},
                            "sensitivity_max": {"perturbation": f"uniform in [-{SENSITIVITY_RADIUS}, "
                                                                f"{SENSITIVITY_RADIUS}] per input value",
                                                "n_perturb_samples": perturb_samples}},
        **summary(curves, infid, sens),
    }
    write_json_atomic(out / "summary.json", result)
    with atomic_path(out / "curves.png") as tmp:
        curves_figure(curves.fractions, mean_curves(curves), curves.imputations, curves.orders,
                      f"{ref.label}: {what}, {len(rows)} frames, {block} px blocks").savefig(tmp, dpi=100)
    for imputation_name in imputations:
        diff = result["map_minus"][imputation_name]
        said = []
        for curve in CURVES:
            d = diff[curve]["random"]["target_change"]
            beats = {True: "beats random", False: "does not beat random", None: d["reason"]}[d["beats"]]
            said.append(f"{curve} {d['mean']:+.4g} [{d['lo']:+.4g}, {d['hi']:+.4g}]: {beats}")
        print(f"{ref.label} {what}, {imputation_name}: area of target change, map minus random: {'; '.join(said)}")
    print(f"wrote curves, areas, frames (CSV), summary.json and curves.png to {out}")
    return out


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The command's flags, one to one with ``main``'s parameters."""
    add_run_arguments(parser)
    add_seq_argument(parser)
    parser.add_argument("--method", default="gradxinput", help=f"one of {', '.join(METHODS)}")
    parser.add_argument("--target", default=None, help=f"one of {', '.join(TARGETS)} (default {DEFAULT_TARGET})")
    parser.add_argument("--frames", type=int, nargs="+", default=None, help="frame rows (default: all)")
    parser.add_argument("--imputation", nargs="+", default=None,
                        help=f"one or more of {', '.join(IMPUTATIONS)} (default: {', '.join(DEFAULT_IMPUTATIONS)}; "
                             "ROAD's costs about twice the others at 256 px)")
    parser.add_argument("--steps", type=positive_int, default=DEFAULT_STEPS,
                        help=f"steps of each curve (default {DEFAULT_STEPS}: an eighth of the blocks a step)")
    parser.add_argument("--block", type=positive_int, default=None,
                        help="block side in crop pixels (default: 8 at 256 px, 4 at 32 px)")
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="seed of the random order, ROAD's noise and captum's perturbations (default 0)")
    parser.add_argument("--blur-sigma", type=float, default=None,
                        help="blur imputation's sigma in crop pixels (default: 5 px at 224, scaled)")
    parser.add_argument("--road-noise", type=float, default=ROAD_NOISE,
                        help=f"std of ROAD's noise, normalised units (default {ROAD_NOISE})")
    parser.add_argument("--perturb-samples", type=positive_int, default=PERTURB_SAMPLES,
                        help=f"perturbations of captum's infidelity and sensitivity_max (default {PERTURB_SAMPLES})")
    add_out_argument(parser, "RUN/explain/faithfulness/...")
    parser.add_argument("--batch-size", type=positive_int, default=32)
    parser.add_argument("--overwrite", action="store_true", help="recompute the cached maps")
    add_progress_argument(parser)


COMMAND = Command(main, add_flags, epilog="orders:\n" + "\n".join(f"  {k:7s} {v}" for k, v in ORDER_HELP.items()))

if __name__ == "__main__":
    COMMAND.run_as_main()
