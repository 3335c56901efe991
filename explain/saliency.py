"""Saliency: which pixels move a chosen output of the model (docs/design.md §7).

The methods (``explain.saliency_methods``: one class each, chosen by name
from ``SALIENCY_METHODS``) and the targets they explain
(``explain.saliency_targets``) are computed here over a sequence's frames:
its maps are cached per sequence, method, target and checkpoint
(``explain.cache``), and Grad-CAM's layer and the costlier methods' options
(the seed among them: ``SaliencyMethod.key_options``), so a later call,
analysis or view reads them back. Every map is (N, S, S) in [0, 1], divided
by its frame's maximum (``release``: min-max, as the release, so its minimum
is 0); beside it each frame's least and largest |attribution|, so maps can
be put back in the method's units (``raw_maps``), and integrated gradients'
completeness (``completeness_table``).

Maps are drawn one way everywhere (``explain.render``: the app's Frames
view, the PNGs and WebM written here, the Rerun recording).

    python -m explain.saliency --run runs/demo/atloc --seq LOOP1 --method gradxinput --target t_norm
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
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
from atloc.fileio import atomic_path
from atloc.runs import open_run
from explain.cache import (
    SequenceRef,
    check_frames,
    frame_batches,
    open_sequence,
    read_cached,
    sequence_dir,
    split_sequences,
    write_cached,
)
from explain.cache_key import cache_key
from explain.method_options import MethodOptions
from explain.render import SCALES, Display, saliency_panels, sequence_scale, write_video
from explain.saliency_methods import METHODS, SaliencyMethod, method_caption, saliency_method
from explain.saliency_targets import DEFAULT_TARGET, RELEASE_TARGET, TARGET_HELP, TARGETS


def saliency_key(ref: SequenceRef, method: str | SaliencyMethod, target: str | None,
                 options: MethodOptions = MethodOptions()) -> dict:
    """The cache key of ``ref``'s ``method`` maps of ``target``: the one place it is built, for the writer
    (``sequence_saliency``) and the readers (``views.trajectory``) alike (``explain.cache_key``)."""
    chosen = saliency_method(method)
    return cache_key(ref, kind="saliency", method=chosen.name, target=chosen.check_target(target),
                     options=chosen.key_options(options, ref.run, ref.run.config.data.crop_size))


def compute_sequence_saliency(ref: SequenceRef, method: SaliencyMethod, target: str, rows: np.ndarray,
                              batch_size: int, options: MethodOptions, progress: bool) -> dict[str, np.ndarray]:
    """The maps of ``rows`` (float16); ``raw_min``, ``raw_max``: each frame's least and largest |attribution| (max
    over channels), what its map was normalised by (so maps can be put back in the method's units and drawn on one
    scale: ``sequence_raw_maps``); and what the method keeps beside them (``SaliencyMethod.frame_arrays``: for
    integrated gradients each frame's completeness, ``ig_gap`` and ``ig_delta``)."""
    model = ref.run.model
    truth_all = ref.dataset.targets
    parts: dict[str, list[np.ndarray]] = {"maps": [], "raw_min": [], "raw_max": []}
    for chunk, _, x in frame_batches(ref, batch_size, rows, progress, desc=f"{method.name} {target} {ref.label}"):
        truth = truth_all[chunk]
        attr = method.attribute(model, x, target, truth, options, rows=chunk)
        parts["maps"].append(method.absolute_maps(attr).half().numpy())
        raw = attr.abs().amax(dim=1).flatten(1)
        parts["raw_min"].append(raw.amin(dim=1).double().numpy())
        parts["raw_max"].append(raw.amax(dim=1).double().numpy())
        for name, values in method.frame_arrays(model, x, attr, target, truth).items():
            parts.setdefault(name, []).append(values.numpy())
    return {"rows": rows, **{k: np.concatenate(v) for k, v in parts.items() if v}}


def sequence_arrays(ref: SequenceRef, method: str | SaliencyMethod = "gradxinput", target: str | None = None,
                    frames: list[int] | np.ndarray | None = None, batch_size: int = 32,
                    options: MethodOptions = MethodOptions(), overwrite: bool = False,
                    progress: bool = False) -> dict[str, np.ndarray]:
    """Every cached per-frame array of a sequence's frames (default all), in their order: ``maps`` (N, S, S)
    float16 in [0, 1] and what ``compute_sequence_saliency`` keeps beside them, read from the cache once.

    ``target`` None: the method's default (``SaliencyMethod.check_target``). Frames asked for in a later call that
    the cache already holds are not recomputed.
    """
    chosen = saliency_method(method)
    target = chosen.check_target(target)
    rows = check_frames(ref, frames)
    key = saliency_key(ref, chosen, target, options)
    path = sequence_dir(ref) / f"saliency_{chosen.name}_{target}.npz"
    held = None if overwrite else read_cached(path, key)
    if held is None or not np.isin(rows, held["rows"]).all():
        todo = rows if held is None else np.setdiff1d(rows, held["rows"])
        new = compute_sequence_saliency(ref, chosen, target, todo, batch_size, options, progress)
        if held is not None:  # merge with what was cached, kept in frame order (every per-frame array alike)
            all_rows = np.concatenate([held["rows"], new["rows"]])
            order = np.argsort(all_rows, kind="stable")
            new = {"rows": all_rows[order], **{k: np.concatenate([held[k], new[k]])[order]
                                                for k in new if k != "rows" and k in held}}
        write_cached(path, key, new)
        held = new
    where = {int(r): i for i, r in enumerate(held["rows"])}
    k = [where[int(r)] for r in rows]
    return {name: values[k] for name, values in held.items()}


def sequence_saliency(ref: SequenceRef, method: str | SaliencyMethod = "gradxinput", target: str | None = None,
                      frames: list[int] | np.ndarray | None = None, batch_size: int = 32,
                      options: MethodOptions = MethodOptions(), overwrite: bool = False,
                      progress: bool = False) -> np.ndarray:
    """Cached saliency maps of a sequence's frames (default all): (N, S, S) float32 in [0, 1] (``sequence_arrays``)."""
    return sequence_arrays(ref, method, target, frames, batch_size, options, overwrite, progress)["maps"].astype(
        np.float32)


def completeness_table(arrays: dict[str, np.ndarray]) -> pd.DataFrame:
    """Integrated gradients' completeness per frame from its ``sequence_arrays``: frame, F(x) - F(0), the
    attributions' sum minus it (``explain.saliency_methods.completeness``), and that delta relative to
    |F(x) - F(0)|."""
    gap, delta = arrays["ig_gap"], arrays["ig_delta"]
    with np.errstate(divide="ignore", invalid="ignore"):
        relative = np.abs(delta) / np.abs(gap)
    return pd.DataFrame({"frame": arrays["rows"], "target_gap": gap, "delta": delta, "relative_delta": relative})


def sequence_completeness(ref: SequenceRef, target: str, frames: list[int] | np.ndarray | None = None,
                          options: MethodOptions = MethodOptions(), batch_size: int = 32) -> pd.DataFrame:
    """``completeness_table`` of integrated gradients' maps of ``frames`` (computed where the cache lacks them)."""
    return completeness_table(sequence_arrays(ref, "integrated_gradients", target, frames, batch_size, options))


def raw_maps(arrays: dict[str, np.ndarray], method: str | SaliencyMethod) -> np.ndarray:
    """The maps of ``sequence_arrays`` back in the method's own units, |attribution| max over channels (to float16
    rounding): (N, S, S) float32, comparable across frames (each stored map is divided by its frame's maximum;
    ``release``'s min-max is undone too: ``SaliencyMethod.raw_maps``)."""
    return saliency_method(method).raw_maps(arrays["maps"].astype(np.float32), arrays["raw_min"], arrays["raw_max"])


def sequence_raw_maps(ref: SequenceRef, method: str | SaliencyMethod, target: str,
                      frames: list[int] | np.ndarray | None = None, options: MethodOptions = MethodOptions(),
                      batch_size: int = 32) -> np.ndarray:
    """``raw_maps`` of the cached maps of ``frames`` (computed where the cache lacks them)."""
    return raw_maps(sequence_arrays(ref, method, target, frames, batch_size, options), method)


def sequence_images(ref: SequenceRef, rows: np.ndarray) -> np.ndarray:
    """The test-time crops of the given frames: (N, S, S, 3) uint8 RGB."""
    return np.stack([ref.dataset[int(i)]["image"].numpy() for i in rows])


def completeness_summary(table: pd.DataFrame, options: MethodOptions) -> dict:
    """What ``saliency.json`` says of integrated gradients' completeness (``completeness_table``)."""
    return {"reading": "sum of the attributions minus F(x) - F(baseline), per frame (captum's convergence delta); "
                       "0 for an exact path integral: more steps bring it down",
            "steps": options.ig_steps, "median_abs_delta": float(np.median(np.abs(table["delta"]))),
            "median_relative_delta": float(np.nanmedian(table["relative_delta"])),
            "max_relative_delta": float(np.nanmax(table["relative_delta"]))}


def main(run: Path, seq: str | None = None, method: str = "gradxinput", target: str | None = None,
         frames: list[int] | None = None,
         checkpoint: str = "auto", root: Path | None = None, out: Path | None = None, batch_size: int = 32,
         video: bool = True, pngs: int = 8, seed: int = 0, display_size: int = 256, blur: float = 0.0,
         raw: bool = False, scale: str = "frame", overwrite: bool = False, progress: bool = True) -> Path:
    """Saliency of one sequence: cache the maps, write PNGs, a WebM video and ``saliency.json`` (what was drawn and
    how); returns the output folder (``RUN/explain/saliency/<seq>/<method>_<target>``, Grad-CAM as
    ``gradcam@<layer>``); ``target`` None: the method's default. ``scale``: ``frame`` draws each frame on its own
    scale (1 = its 99th percentile), ``sequence`` every frame on one (1 = the 99th percentile of the frames'
    maps in the method's units together), so the frames' colours compare."""
    chosen = saliency_method(method)
    target = chosen.check_target(target)
    display = Display(size=display_size, blur_sigma=blur, raw=raw, scale=scale)
    options = MethodOptions(seed=seed)
    opened = open_run(run, checkpoint, root)
    ref = open_sequence(opened, seq or split_sequences(opened, "test")[0])
    rows = check_frames(ref, frames)
    crop = opened.config.data.crop_size
    arrays = sequence_arrays(ref, chosen, target, rows, batch_size, options, overwrite, progress)
    maps = arrays["maps"].astype(np.float32)
    images = sequence_images(ref, rows)
    sequence_top = None
    if display.scale == "sequence":  # the maps in the method's units, on one scale for every frame drawn
        maps, sequence_top = sequence_scale(raw_maps(arrays, chosen), display.percentile)
    name, what = chosen.label(opened, crop), method_caption(chosen, target, opened, crop, options)
    out = Path(out) if out is not None else opened.dir.path / "explain" / "saliency" / ref.stem / f"{name}_{target}"
    out.mkdir(parents=True, exist_ok=True)
    shown = rows[np.linspace(0, len(rows) - 1, min(pngs, len(rows))).round().astype(int)] if pngs else []
    where = {int(r): i for i, r in enumerate(rows)}
    for r in tqdm(shown, disable=not progress, desc="saliency PNGs", leave=False):
        k = where[int(r)]
        panel = saliency_panels(images[k:k + 1], maps[k:k + 1], display,
                                titles=[[f"{ref.label}, frame {int(r)}: {what}", display.caption()]])[0]
        cv2.imwrite(str(out / f"frame_{int(r):05d}.png"), cv2.cvtColor(panel, cv2.COLOR_RGB2BGR))
    meta = {"sequence": ref.label, "method": chosen.name, "target": target, "frames": len(rows),
            "pngs": [int(r) for r in shown],
            "crop": crop, "options": chosen.key_options(options, opened, crop), "display": vars(display),
            "caption": f"{what}; {display.caption()}", "sequence_scale_top": sequence_top,
            **chosen.metadata(opened, crop)}
    if chosen.keeps_completeness:
        table = completeness_table(arrays)
        with atomic_path(out / "completeness.csv") as tmp:
            table.to_csv(tmp, index=False)
        meta["completeness"] = said = completeness_summary(table, options)
        print(f"{ref.label}: integrated gradients' completeness, {options.ig_steps} steps: median |delta| "
              f"{said['median_abs_delta']:.3g} ({said['median_relative_delta']:.1%} of |F(x) - F(0)|, at most "
              f"{said['max_relative_delta']:.1%}); per frame in completeness.csv")
    with atomic_path(out / "saliency.json") as tmp:
        tmp.write_text(json.dumps(meta, indent=1) + "\n")
    print(f"{ref.label}: {what} on {len(rows)} frames; {len(shown)} PNGs in {out}")
    if video:
        def panels(chunk: int = 64) -> Iterator[np.ndarray]:  # drawn 64 frames at a time
            for start in range(0, len(rows), chunk):
                part = slice(start, start + chunk)
                yield from saliency_panels(images[part], maps[part], display,
                                           titles=[[f"{ref.label}, frame {int(r)}: {what}"] for r in rows[part]])

        path = write_video(out / "saliency.webm", panels())
        print(f"video: {path}")
    return out


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The command's flags, one to one with ``main``'s parameters."""
    add_run_arguments(parser)
    add_seq_argument(parser)
    parser.add_argument("--method", default="gradxinput", help=f"one of {', '.join(METHODS)}")
    parser.add_argument("--target", default=None,
                        help=f"one of {', '.join(TARGETS)} (default {DEFAULT_TARGET}); not with --method release, "
                             f"whose target is fixed: {RELEASE_TARGET}, the mean of the six outputs")
    parser.add_argument("--frames", type=int, nargs="+", default=None, help="frame rows (default: all)")
    add_out_argument(parser, "RUN/explain/saliency/...")
    parser.add_argument("--batch-size", type=positive_int, default=32)
    parser.add_argument("--video", action=argparse.BooleanOptionalAction, default=True, help="write the WebM video")
    parser.add_argument("--pngs", type=non_negative_int, default=8, help="PNGs to write, spread over the frames")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="SmoothGrad's noise seed (default 0)")
    parser.add_argument("--display-size", type=positive_int, default=256, help="side of the drawn maps in pixels")
    parser.add_argument("--blur", type=float, default=0.0,
                        help="Gaussian blur of the drawn maps, sigma in crop pixels (default 0: none)")
    parser.add_argument("--raw", action="store_true", help="draw the raw map alone instead of over the crop")
    parser.add_argument("--scale", choices=SCALES, default="frame",
                        help="frame: each frame on its own scale (1 = its 99th percentile; frames do not compare); "
                             "sequence: one scale for every frame (default frame)")
    parser.add_argument("--overwrite", action="store_true", help="recompute the cached maps")
    add_progress_argument(parser)


COMMAND = Command(main, add_flags, epilog="targets:\n" + "\n".join(f"  {k:11s} {v}" for k, v in TARGET_HELP.items())
                  + f"\nmethod release: the original release's map, |d {RELEASE_TARGET} / dx * x| (the mean of the "
                    "six normalised outputs), max over channels, min-max per frame; no --target")

if __name__ == "__main__":
    COMMAND.run_as_main()
