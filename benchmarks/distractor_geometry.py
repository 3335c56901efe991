"""Where a demo run's distractors sit in the crop, and how the crop's share differs from the whole render's.

For each sequence: the distractors' cover of the crop's top, middle and
bottom third (why share / area, the uniform null, is not the chance level
of saliency that is not spread evenly), and the crop's distractor share
against the render's per frame (what ``explain.robustness`` now bins by):
mean and largest difference in points, and how many frames fall on
different sides of the 5% and 20% bin edges.

    python benchmarks/distractor_geometry.py --run runs/demo/atloc --seq LOOP1 LOOP2 PROBE_STATIC
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from atloc.runs import open_run
from explain.annotations import sequence_annotations
from explain.cache import open_sequence


def main(run: Path, seqs: list[str], checkpoint: str = "last") -> None:
    opened = open_run(run, checkpoint, load_model=False)
    data = opened.config.data
    for seq in seqs:
        ref = open_sequence(opened, seq)
        notes = sequence_annotations(ref)
        if notes is None:
            print(f"{ref.label}: no annotations")
            continue
        masks = notes.crop_masks(data.resize, data.crop_size)
        third = masks.shape[1] // 3
        top, middle, bottom = (masks[:, :third].mean(), masks[:, third:2 * third].mean(), masks[:, 2 * third:].mean())
        crop, render = masks.mean(axis=(1, 2)), notes.values["distractor_fraction"]
        points = np.abs(crop - render) * 100
        sides = {edge: int(((crop >= edge) != (render >= edge)).sum()) for edge in (0.05, 0.20)}
        print(f"{ref.label}: {len(masks)} frames; cover of the crop's top / middle / bottom third {top:.1%} / "
              f"{middle:.1%} / {bottom:.1%}; crop share - render share: mean {points.mean():.1f} points, largest "
              f"{points.max():.1f}; frames on different sides of 5%: {sides[0.05]}, of 20%: {sides[0.20]}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=Path("runs/demo/atloc"))
    parser.add_argument("--seq", nargs="+", default=["LOOP1", "LOOP2", "PROBE_STATIC"])
    parser.add_argument("--checkpoint", default="last")
    args = parser.parse_args()
    main(args.run, args.seq, args.checkpoint)
