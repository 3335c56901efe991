"""The flags both viewers share (``views.rerun_view``, ``views.viser_view``): ground truth alone from a dataset.

Each viewer declares its own flags in its module (``add_flags``, ``COMMAND``);
these are the ones they have in common.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from atloc.data.formats import FORMAT_NAMES

#: The dataset formats (``atloc.data.formats.FORMAT_NAMES``).
DATASETS = FORMAT_NAMES


def add_ground_truth_arguments(parser: argparse.ArgumentParser) -> None:
    """``--dataset --root --scene`` (ground truth alone, no run) and ``--checkpoint`` (whose explain outputs)."""
    parser.add_argument("--dataset", choices=DATASETS, default=None,
                        help="ground truth alone from a dataset on disk, no run (with --root and --seq)")
    parser.add_argument("--root", type=Path, default=None, help="the dataset's folder (with --dataset)")
    parser.add_argument("--scene", default=None, help="scene folder under --root (default: the only one)")
    parser.add_argument("--checkpoint", default="auto",
                        help="which checkpoint's explain outputs (saliency, attention) to read: auto, best, last or "
                             "a file")
