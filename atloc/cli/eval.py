"""``atloc eval RUN``: metrics, per-frame predictions and trajectory plots of a trained run."""

from __future__ import annotations

import argparse
from pathlib import Path

from atloc.cli.data import GROUND_TRUTH_CHOICES, INS_ROWS_HINT
from atloc.cli.dataclass_args import add_retired_flag
from atloc.command import Command, add_progress_argument, add_seq_argument, non_negative_int, positive_int
from atloc.side_executor import side_executor
from atloc.data.pairing import PAIRINGS
from atloc.data.formats import FORMAT_NAMES
from atloc.standard_tables import parse_threshold, standard_tables


def evaluate(run: Path, split: str = "test", seq: list[str] | None = None, checkpoint: str = "auto",
             root: Path | None = None, ground_truth: list[str] | None = None, pseudo_gt: list[Path] | None = None,
             align: str = "none", protocol: str | None = None, pairing: str | None = None,
             recall: list[tuple[float, float]] | None = None, batch_size: int = 32, workers: int = 0,
             progress: bool = True) -> int:
    """Evaluate ``run`` (``atloc.evaluate.evaluate_run``) and print what was scored, how, and the tables."""
    with side_executor() as side:  # started first: its matplotlib import overlaps torch's, below
        # deferred on purpose (tests/test_deferred_imports.py): torch's import overlaps the side process's start
        from atloc.evaluate import OWN_PROTOCOL, PROTOCOL_SOURCES, WHOLE_IMAGE_PROTOCOLS, evaluate_run
        from atloc.pose_metrics import format_table

        metrics = evaluate_run(run, split=split, sequences=seq, checkpoint=checkpoint, root=root,
                               batch_size=batch_size, workers=workers, progress=progress, ground_truth=ground_truth,
                               pairing=pairing, pseudo_gt=pseudo_gt, align=align, protocol=protocol, side=side,
                               recall=recall)
    differs = ", ".join(f"{k} {v} (own: {OWN_PROTOCOL[k]})" for k, v in metrics["differs_from_own"].items())
    protocol = metrics["protocol"]
    unlike = "".join(f"; unlike {PROTOCOL_SOURCES.get(protocol)}: {u}" for u in metrics.get(f"unlike_{protocol}", []))
    print(f"protocol {protocol}: " + (f"differs from this project's own protocol in {differs}"
                                      if differs else "this project's own settings") + unlike)
    if protocol in WHOLE_IMAGE_PROTOCOLS:
        h, w = metrics["input_size"]
        print(f"test-time images: the whole resized image, {w}x{h}, no crop (own protocol: the run's square centre "
              f"crop, which the explain layer reads)")
    if protocol in PROTOCOL_SOURCES:
        print(f"{metrics['split']} split: {', '.join(metrics['sequences'])} ({metrics['split_source']})")
    scored = "".join([f", ground truth {metrics['ground_truth']}" if metrics.get("ground_truth") else "",
                      f", {metrics['pairing']} pairing" if metrics["pairing"] != "exact" else ""])
    print(format_table(metrics, f"{metrics['model']} ({run}, {Path(metrics['checkpoint']).name} of epoch "
                                f"{metrics['checkpoint_epoch']}, {metrics['split']} split{scored})"))
    compared = metrics.get("ground_truths", {})
    if len(compared) > 1 or any(g["frame_fit"] for g in compared.values()):
        from atloc.ground_truths import format_side_by_side  # (imports torch: see evaluate's deferred import)

        print()
        print(format_side_by_side(metrics))
    return 0


def add_flags(p: argparse.ArgumentParser) -> None:
    """The flags of ``evaluate``, one to one."""
    p.add_argument("run", type=Path, help="run directory (from atloc train)")
    p.add_argument("--split", default="test", choices=["train", "test"], help="split to evaluate (default: test)")
    add_seq_argument(p, many=True, default="the split's")
    p.add_argument("--checkpoint", default="auto",
                   help="auto (best.pt when the run validated on frames outside the test split, else last.pt), "
                        "best, last or a checkpoint file (default: auto)")
    p.add_argument("--root", type=Path, default=None,
                   help="the dataset root, when the data has moved since training")
    p.add_argument("--ground-truth", nargs="+", choices=GROUND_TRUTH_CHOICES, default=None, metavar="GT",
                   help="score against this ground truth of the run's dataset instead of the run's: RobotCar sdk, "
                        "sdk-good or release (what the AtLoc release computed); 7-Scenes dataset, dslam or sfm "
                        "(Brachmann et al.'s pseudo ground truths, --pseudo-gt). Several (dslam sfm): each on the "
                        "frames all list, their medians side by side and in metrics.json's ground_truths; the "
                        "CSVs and plots show the first")
    p.add_argument("--pseudo-gt", nargs="+", type=Path, default=None, metavar="DIR",
                   help="the folder of each pseudo ground truth --ground-truth names, in order "
                        "(visloc_pseudo_gt_limitations' pgt/dslam/7scenes, pgt/sfm/7scenes; default: the run's own)")
    p.add_argument("--align", choices=("none", "similarity"), default="none",
                   help="a ground truth in another frame than the one the run trained on (compared on the "
                        "training frames' camera centres): none (default) refuses it; similarity maps the "
                        "predictions into its frame by the similarity fitted there first")
    add_retired_flag(p, "--ins-rows", INS_ROWS_HINT)
    p.add_argument("--protocol", choices=("own", "release", "geomapnet", "ms-transformer"), default=None,
                   help="own: the run's ground truth, each pose with its own image, the run's centre crop; release: "
                        "as the AtLoc release scored its models (its RobotCar ground truth and pairing, its own "
                        "split files); geomapnet: as geomapnet's eval.py scored PoseNet and MapNet (the same "
                        "ground truth and pairing, geomapnet's split files, the whole resized image without "
                        "crop); ms-transformer: as MS-Transformer's main.py tested (the run's own transform, its "
                        "Resize(256) + CenterCrop(224)); default: the protocol of the source atloc import read the "
                        "run from, else own. "
                        "--ground-truth and --pairing override it")
    p.add_argument("--pairing", choices=PAIRINGS, default=None,
                   help="exact (own protocol): each frame's pose with its own image; release: with the image the AtLoc "
                        "release paired it with (RobotCar: one frame more behind per sequence of the list; "
                        "7-Scenes: the exact pairing); release-processed: as release, on the images as the "
                        "release's process_robotcar.py stored them (a frame more behind again)")
    p.add_argument("--recall", nargs="+", type=parse_threshold, default=None, metavar="T,R",
                   help="report the share of frames with position error below T metres and rotation error below R "
                        "degrees, for each pair; default: the dataset format's, "
                        + "; ".join(f"{kind} " + " ".join(f"{t:g},{r:g}" for t, r in standard_tables(kind).recall)
                                    for kind in FORMAT_NAMES))
    p.add_argument("--batch-size", type=positive_int, default=32)
    p.add_argument("--workers", type=non_negative_int, default=0,
                   help="loader processes (default 0: the loader only crops from the image store, and a process of "
                        "its own would take CPU time from the network's threads)")
    add_progress_argument(p)


COMMAND = Command(evaluate, add_flags,
                  description="Evaluate a trained run: metrics.json, per-frame predictions, trajectory plots.")
