"""``atloc data``: look at datasets on disk.

``atloc data inspect`` reads one split from the pose files alone (no images
needed) and prints frame counts, frames dropped by the RobotCar coverage
policy, translation statistics and extent; ``--json`` prints one JSON object.
It mirrors ``atloc.data.stats.main``.
"""

from __future__ import annotations

import argparse
import json
import typing
from pathlib import Path
from typing import Any

from atloc.cli.dataclass_args import add_retired_flag
from atloc.command import Command, add_seq_argument
from atloc.data.aliases import SPLITS
from atloc.data.formats import FORMATS, dataset_format
from atloc.data.index import DATASET_KINDS
from atloc.data.stats import main as stats_main
from atloc.errors import AtLocError
from atloc.runs.config import DataConfig, check_ground_truth

#: What ``--ins-rows`` (before the ground truths had names) became.
INS_ROWS_HINT = "use --ground-truth sdk (was all), sdk-good (was good) or release"
#: Every format's ground truths, as the run config types them (``atloc.data.readers.ground_truth_choices``:
#: which apply to which format).
GROUND_TRUTH_CHOICES: tuple[str, ...] = typing.get_args(
    next(a for a in typing.get_args(typing.get_type_hints(DataConfig)["ground_truth"]) if a is not type(None)))


def add_flags(p: argparse.ArgumentParser) -> None:
    """The flags of ``inspect``, one to one."""
    p.add_argument("--dataset", required=True, choices=DATASET_KINDS, help="on-disk format")
    p.add_argument("--root", required=True, type=Path, help="folder holding the scene folders (or a scene folder)")
    p.add_argument("--scene", help="scene folder name (default: the only one under --root)")
    p.add_argument("--split", default="train", choices=SPLITS)
    add_seq_argument(p, many=True, what="sequence folder", default="the split's")
    p.add_argument("--ground-truth", choices=GROUND_TRUTH_CHOICES, default=None,
                   help="RobotCar: sdk (default: every INS row, the SDK's interpolation), sdk-good "
                        "(INS_SOLUTION_GOOD rows only) or release (what the AtLoc release computed); 7-Scenes: "
                        "dataset (default: the frame-*.pose.txt files), dslam or sfm (Brachmann et al.'s pseudo "
                        "ground truths, from --pseudo-gt)")
    p.add_argument("--pseudo-gt", type=Path, default=None, metavar="DIR",
                   help="7-Scenes --ground-truth dslam or sfm: the folder holding <scene>_train.txt and "
                        "<scene>_test.txt (visloc_pseudo_gt_limitations' pgt/dslam/7scenes or pgt/sfm/7scenes)")
    add_retired_flag(p, "--ins-rows", INS_ROWS_HINT)
    p.add_argument("--max-gap", type=float, metavar="S",
                   help="RobotCar, sdk and sdk-good: drop frames in gaps between the INS rows used longer than "
                        "S seconds (default 5)")
    p.add_argument("--max-extrapolation", type=float, metavar="S",
                   help="RobotCar, sdk and sdk-good: extrapolate at most S seconds beyond the INS rows used "
                        "(default 1)")
    p.add_argument("--focal", type=float, help="7-Scenes: focal length in pixels at 640x480 (default 525); "
                   "Cambridge Landmarks: at the images' size (default: reconstruction.nvm's)")
    p.add_argument("--json", dest="as_json", action="store_true", help="print one JSON object")


def inspect(dataset: str, root: Path, scene: str | None = None, split: str = "train", seq: list[str] | None = None,
            ground_truth: str | None = None, pseudo_gt: Path | None = None, max_gap: float | None = None,
            max_extrapolation: float | None = None, focal: float | None = None, as_json: bool = False) -> int:
    """Print the summary of one split read from its pose files (``atloc.data.stats.main``), or one JSON object."""
    coverage = [f for f, v in (("--max-gap", max_gap), ("--max-extrapolation", max_extrapolation)) if v is not None]
    if coverage:
        option_applies(" and ".join(coverage), "max_gap_s", dataset)
    check_ground_truth(DataConfig(dataset=dataset, ground_truth=ground_truth, pseudo_gt=pseudo_gt))
    if ground_truth == "release" and coverage:
        raise AtLocError(f"{' and '.join(coverage)}: the release ground truth has no coverage policy (it holds the "
                         f"last GOOD row and drops no frame); use --ground-truth sdk or sdk-good")
    if focal is not None:
        option_applies("--focal", "focal", dataset)
    given = {"max_gap_s": max_gap, "max_extrapolation_s": max_extrapolation, "focal": focal,
             "ground_truth": ground_truth, "pseudo_gt": pseudo_gt}
    options: dict[str, Any] = {k: v for k, v in given.items() if v is not None}
    summary = stats_main(dataset, root, scene, split, seq, **options)
    print(json.dumps(summary) if as_json else format_summary(summary))
    return 0


def option_applies(flag: str, option: str, dataset: str) -> None:
    """AtLocError when the reader of ``dataset`` has no option ``option``, naming the formats whose readers do."""
    if option not in dataset_format(dataset).options:
        takes = [name for name, fmt in FORMATS.items() if option in fmt.options]
        raise AtLocError(f"{flag} {'apply' if ' and ' in flag else 'applies'} to --dataset {' and '.join(takes)} only")


def format_summary(s: dict[str, Any]) -> str:
    """A readable table of an inspect summary."""
    k = s["intrinsics"]
    lines = [
        f"{s['dataset']}  {s['root']}  scene {s['scene']}  split {s['split']}"
        + (f"  ground truth {s['ground_truth']}" if s.get("ground_truth") else "")
        + (f" from {s['pseudo_gt']}" if s.get("pseudo_gt") else ""),
        f"intrinsics  fx {k['fx']:.3f} fy {k['fy']:.3f} cx {k['cx']:.3f} cy {k['cy']:.3f}"
        f" at {k['width']}x{k['height']}",
        "",
    ]
    width = max([len("sequence"), *(len(q["name"]) for q in s["sequences"])])
    lines.append(f"{'sequence':<{width}}  {'frames':>7}  {'dropped':>7}")
    for q in s["sequences"]:
        lines.append(f"{q['name']:<{width}}  {q['frames']:>7}  {q['dropped']:>7}")
    lines.append(f"{'total':<{width}}  {s['frames']:>7}  {s['dropped']:>7}")
    lines.append("")
    fmt = lambda v: "  ".join(f"{x:14.3f}" for x in v)  # noqa: E731
    lines.append(f"t_mean (m)  {fmt(s['t_mean'])}")
    lines.append(f"t_std  (m)  {fmt(s['t_std'])}")
    lines.append(f"extent {s['extent_m']:.1f} m (bounding-box diagonal), path length {s['path_length_m']:.1f} m")
    if s.get("frame_fit"):
        lines.append(frame_fit_line(s["frame_fit"]))
    return "\n".join(lines)


def frame_fit_line(fit: dict[str, Any]) -> str:
    """One line of a ``FrameFit.as_dict()``: the similarity between two ground truths and its verdict."""
    verdict = "the same frame" if fit["same_frame"] else "another frame"
    return (f"{fit['target']} vs {fit['source']} poses over {fit['frames']} frames: {verdict} (scale "
            f"{fit['scale']:.4f}, rotation {fit['rotation_deg']:.2f}°, centroids {fit['centroid_offset_m']:.3f} m "
            f"apart; camera centres {fit['median_unaligned_m']:.3f} m apart (median), "
            f"{fit['median_residual_m']:.3f} m after the similarity)")


COMMAND = Command(inspect, add_flags, description="Read one split of a dataset from its pose files and summarise it.")
