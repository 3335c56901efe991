"""The training frames nearest to a frame in feature space: what the model "recognises" a frame as.

For a frame of any sequence, the k training frames whose cached features
are nearest (L2), with their ground-truth poses and how far those lie from
the frame's own pose: a frame whose nearest training frames are far away
in space is one the features confuse with another place.

    python -m explain.neighbours --run runs/demo/atloc --seq LOOP1 --frame 40
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from atloc.command import Command, add_progress_argument, add_run_arguments, add_seq_argument, positive_int
from atloc.errors import AtLocError
from atloc.geometry import rotation_error_deg
from atloc.runs import Run, open_run
from explain.cache import check_frames, open_sequence, sequence_features
from explain.split_features import split_features
from explain.knn import nearest_reference


def nearest_training_frames(run: Run, seq: str, frame: int, k: int = 5, feature: str = "attended",
                            progress: bool = False) -> pd.DataFrame:
    """The ``k`` training frames nearest to ``frame`` of ``seq`` in feature space, nearest first.

    Columns: rank, sequence (label), frame (row in it), frame_id, feature_distance, x, y, z (its true
    position), position_offset_m and rotation_offset_deg (from the query frame's true pose).
    """
    if k < 1:
        raise AtLocError(f"k {k}: must be at least 1")
    ref = open_sequence(run, seq)
    row = int(check_frames(ref, [frame])[0])
    query = sequence_features(run, ref, progress=progress)
    train = split_features(run, "train", feature, progress)
    k = min(k, len(train))
    dist, idx = nearest_reference(query.feature(feature)[row:row + 1], train.features, k, return_distance=True)
    idx, dist = idx[0], dist[0]
    offset = np.linalg.norm(train.t_true[idx] - query.t_true[row], axis=1)
    turn = rotation_error_deg(train.q_true[idx], np.broadcast_to(query.q_true[row], (k, 4)))
    labels = train.labels
    return pd.DataFrame({"rank": np.arange(1, k + 1), "sequence": [labels[s] for s in train.sequence[idx]],
                         "frame": train.frame[idx], "frame_id": train.frame_ids[idx], "feature_distance": dist,
                         "x": train.t_true[idx, 0], "y": train.t_true[idx, 1], "z": train.t_true[idx, 2],
                         "position_offset_m": offset, "rotation_offset_deg": np.asarray(turn)})


def main(run: Path, seq: str, frame: int, k: int = 5, feature: str = "attended", checkpoint: str = "auto",
         root: Path | None = None, progress: bool = True) -> pd.DataFrame:
    """Print and return the ``k`` training frames nearest to ``frame`` of ``seq`` in feature space."""
    table = nearest_training_frames(open_run(run, checkpoint, root), seq, frame, k, feature, progress)
    print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    return table


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The command's flags, one to one with ``main``'s parameters."""
    add_run_arguments(parser)
    add_seq_argument(parser, required=True)
    parser.add_argument("--frame", type=int, required=True, help="frame (row in the sequence)")
    parser.add_argument("--k", type=positive_int, default=5, help="how many training frames")
    parser.add_argument("--feature", default="attended", help="attended or encoder")
    add_progress_argument(parser)

COMMAND = Command(main, add_flags)


if __name__ == "__main__":
    COMMAND.run_as_main()
