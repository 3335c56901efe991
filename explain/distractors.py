"""Saliency on distractors: the paper's claim (attention ignores cars, people) as a number.

For each frame of a generated sequence, the share of the saliency mass that
falls on distractor pixels, against the share of the image the distractors
cover (their masks from ``atloc_annotations.npz``, brought to the network's
input crop). The ratio share / area is 1 for a map that does not care about
distractors, below 1 for one that looks away from them, above 1 for one
that looks at them. Per sequence: the mean ratio over frames where
distractors cover at least ``min_area`` of the crop, per run (AtLoc against
atloc-basic). Real datasets have no masks: their sequences are reported and
skipped.

    python -m explain.distractors --seq LOOP1 LOOP2 PROBE_STATIC
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from atloc.console import OneLineErrorParser, add_progress_argument, add_run_arguments, run_cli
from atloc.errors import AtLocError
from atloc.fileio import atomic_path
from atloc.runs import Run
from explain.annotations import no_annotations_message, sequence_annotations
from explain.cache import open_runs, open_sequence, run_labels, split_sequences
from explain.saliency import METHODS, TARGETS, check_choice, sequence_saliency

log = logging.getLogger(__name__)

#: Frames whose distractors cover less of the crop than this are left out of the mean ratio.
MIN_AREA = 0.01


def distractor_share(maps: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Share of saliency on distractors and their share of the area.

    maps: (N, H, W) >= 0; masks: (N, H, W) in [0, 1] (the share of each pixel covered).
    Returns (share (N,), area (N,)); share is NaN for an all-zero map.
    """
    if maps.shape != masks.shape:
        raise ValueError(f"maps {maps.shape} and masks {masks.shape} differ in shape")
    maps = maps.astype(np.float64)
    mass = maps.sum(axis=(1, 2))
    on = (maps * masks).sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(mass > 0, on / mass, np.nan)
    return share, masks.astype(np.float64).mean(axis=(1, 2))


def share_ratio(share: np.ndarray, area: np.ndarray, min_area: float = MIN_AREA) -> np.ndarray:
    """share / area per frame, NaN where distractors cover less than ``min_area``. (N,) -> (N,)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(area >= min_area, share / area, np.nan)


def sequence_table(runs: list[Run], seq: str, method: str = "gradxinput", target: str = "t_norm",
                   min_area: float = MIN_AREA, progress: bool = False) -> pd.DataFrame | None:
    """Per frame of ``seq``: the distractor area and, per run, the saliency share and ratio; None without masks."""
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
    table = None
    for run, label, ref in zip(runs, labels, refs):
        masks = notes.crop_masks(run.config.data.resize, run.config.data.crop_size)
        maps = sequence_saliency(ref, method, target, progress=progress)
        share, area = distractor_share(maps, masks)
        if table is None:
            table = pd.DataFrame({"sequence": ref.label, "frame": np.arange(len(ref)),
                                  "frame_id": ref.index.sequences[0].frame_ids, "distractor_area": area})
        table[f"share_{label}"] = share
        table[f"ratio_{label}"] = share_ratio(share, area, min_area)
    return table


def summarise(table: pd.DataFrame, labels: list[str]) -> pd.DataFrame:
    """One row per run: frames counted, mean distractor area, mean share and mean ratio (with its std)."""
    rows = []
    for label in labels:
        ratio = table[f"ratio_{label}"]
        counted = ratio.notna()
        rows.append({"sequence": table["sequence"].iloc[0], "run": label, "frames": int(counted.sum()),
                     "mean_area": float(table.loc[counted, "distractor_area"].mean()),
                     "mean_share": float(table.loc[counted, f"share_{label}"].mean()),
                     "mean_ratio": float(ratio.mean()), "std_ratio": float(ratio.std())})
    return pd.DataFrame(rows)


def share_figure(tables: list[pd.DataFrame], summary: pd.DataFrame, labels: list[str], title: str = "") -> Figure:
    """Left: the mean ratio per sequence and run (1 = no preference). Right: share against area per frame."""
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax_bar, ax_pts = fig.subplots(1, 2)
    seqs = list(dict.fromkeys(summary["sequence"]))
    width = 0.8 / max(1, len(labels))
    for k, label in enumerate(labels):
        rows = summary[summary["run"] == label].set_index("sequence").reindex(seqs)
        ax_bar.bar(np.arange(len(seqs)) + k * width, rows["mean_ratio"], width, yerr=rows["std_ratio"],
                   capsize=3, label=label)
    ax_bar.axhline(1.0, color="k", lw=0.8, ls="--")
    ax_bar.set_xticks(np.arange(len(seqs)) + width * (len(labels) - 1) / 2, [s.split(" ")[0] for s in seqs])
    ax_bar.set_ylabel("saliency share / distractor area")
    ax_bar.set_title("mean ratio per sequence (1 = blind to distractors)")
    ax_bar.legend()
    table = pd.concat(tables)
    for label in labels:
        keep = table[f"ratio_{label}"].notna()
        ax_pts.scatter(table.loc[keep, "distractor_area"], table.loc[keep, f"share_{label}"], s=6, alpha=0.5,
                       label=label)
    top = float(np.nanmax(table["distractor_area"])) if len(table) else 1.0
    ax_pts.plot([0, top], [0, top], "k--", lw=0.8, label="share = area")
    ax_pts.set_xlabel("distractor share of the crop")
    ax_pts.set_ylabel("saliency share on distractors")
    ax_pts.set_title("per frame")
    ax_pts.legend()
    if title:
        fig.suptitle(title)
    return fig


def main(runs: list[Path] | None = None, seq: list[str] | None = None, method: str = "gradxinput",
         target: str = "t_norm", checkpoint: str = "auto", root: Path | None = None, out: Path | None = None,
         min_area: float = MIN_AREA, progress: bool = True) -> Path | None:
    """Write the per-frame CSV, the summary CSV and the plot; returns the summary CSV (None: no masks anywhere)."""
    check_choice(method, target)
    opened = open_runs(runs, checkpoint, root)
    labels = run_labels(opened)
    names = seq or split_sequences(opened[0], "test")
    tables = [t for t in (sequence_table(opened, s, method, target, min_area, progress) for s in names)
              if t is not None]
    if not tables:
        print(f"no sequence of {', '.join(names)} has distractor masks (real datasets have none): nothing written")
        return None
    summary = pd.concat([summarise(t, labels) for t in tables], ignore_index=True)
    out = Path(out) if out is not None else opened[0].dir.path / "explain" / "distractors"
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{method}_{target}"
    with atomic_path(out / f"frames_{stem}.csv") as tmp:
        pd.concat(tables).to_csv(tmp, index=False)
    with atomic_path(out / f"summary_{stem}.csv") as tmp:
        summary.to_csv(tmp, index=False)
    with atomic_path(out / f"share_{stem}.png") as tmp:
        share_figure(tables, summary, labels, f"{method} saliency of {target} on distractors").savefig(tmp, dpi=110)
    print(summary.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {out / f'frames_{stem}.csv'}, {out / f'summary_{stem}.csv'}, {out / f'share_{stem}.png'}")
    return out / f"summary_{stem}.csv"


def build_parser(prog: str = "python -m explain.distractors") -> argparse.ArgumentParser:
    parser = OneLineErrorParser(prog=prog, description=__doc__.splitlines()[0])
    add_run_arguments(parser, many=True)
    parser.add_argument("--seq", nargs="+", default=None, help="sequences or aliases (default: the test split's)")
    parser.add_argument("--method", default="gradxinput", help=f"one of {', '.join(METHODS)}")
    parser.add_argument("--target", default="t_norm", help=f"one of {', '.join(TARGETS)}")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default RUN/explain/distractors)")
    parser.add_argument("--min-area", type=float, default=MIN_AREA,
                        help="frames with less distractor area are left out of the ratio")
    add_progress_argument(parser)
    return parser


def cli(argv: list[str] | None = None, prog: str = "python -m explain.distractors") -> int:
    """The command line: exit status 0, or 2 with a one-line error on stderr."""
    return run_cli(main, build_parser(prog), argv)


if __name__ == "__main__":
    raise SystemExit(cli())
