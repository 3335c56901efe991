"""``atloc data``: look at datasets on disk.

``atloc data inspect`` reads one split from the pose files alone (no images
needed) and prints frame counts, frames dropped by the RobotCar coverage
policy, translation statistics and extent; ``--json`` prints one JSON object.
It mirrors ``atloc.data.stats.main``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from atloc.data.aliases import SPLITS
from atloc.data.index import DATASET_KINDS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("data", help="inspect datasets on disk", description="Look at datasets on disk.")
    sub = parser.add_subparsers(dest="data_command", metavar="ACTION")
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])

    p = sub.add_parser("inspect", help="frames, coverage and translation statistics of one split",
                       description="Read one split of a dataset from its pose files and summarise it.")
    p.add_argument("--dataset", required=True, choices=DATASET_KINDS, help="on-disk format")
    p.add_argument("--root", required=True, type=Path, help="folder holding the scene folders (or a scene folder)")
    p.add_argument("--scene", help="scene folder name (default: the only one under --root)")
    p.add_argument("--split", default="train", choices=SPLITS)
    p.add_argument("--seq", dest="sequences", nargs="+", metavar="NAME",
                   help="sequence folders or aliases (LOOP1, seq-03) to read instead of the split")
    p.add_argument("--ins-rows", choices=("all", "good"), default=None,
                   help="RobotCar: ground truth from every INS row (default, the SDK's protocol) or only "
                        "INS_SOLUTION_GOOD rows")
    p.add_argument("--max-gap", type=float, metavar="S",
                   help="RobotCar: drop frames in gaps between the INS rows used longer than S seconds (default 5)")
    p.add_argument("--max-extrapolation", type=float, metavar="S",
                   help="RobotCar: extrapolate at most S seconds beyond the INS rows used (default 1)")
    p.add_argument("--focal", type=float, help="7-Scenes: focal length in pixels at 640x480 (default 525)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_inspect)


def _inspect(args: argparse.Namespace) -> int:
    from atloc.data.stats import main
    from atloc.errors import AtLocError

    if args.dataset != "robotcar" and (args.max_gap is not None or args.max_extrapolation is not None
                                       or args.ins_rows is not None):
        raise AtLocError("--ins-rows, --max-gap and --max-extrapolation apply to --dataset robotcar only")
    if args.dataset != "7scenes" and args.focal is not None:
        raise AtLocError("--focal applies to --dataset 7scenes only")
    given = {"max_gap_s": args.max_gap, "max_extrapolation_s": args.max_extrapolation, "focal": args.focal,
             "ins_rows": args.ins_rows}
    options: dict[str, Any] = {k: v for k, v in given.items() if v is not None}
    summary = main(args.dataset, args.root, args.scene, args.split, args.sequences, **options)
    print(json.dumps(summary) if args.json else format_summary(summary))
    return 0


def format_summary(s: dict[str, Any]) -> str:
    """A readable table of an inspect summary."""
    k = s["intrinsics"]
    lines = [
        f"{s['dataset']}  {s['root']}  scene {s['scene']}  split {s['split']}",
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
    return "\n".join(lines)
