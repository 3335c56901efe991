"""How peaked AtLoc's 256x256 attention softmax is, at random init and in a trained run.

The attention block has no 1/sqrt(d) scale (docs/design.md §2), so at random init
its affinities are large and every row of the softmax is close to one-hot.
This prints, over frames of one sequence, ``explain.attention``'s summaries:
the mean of each row's largest weight, the share of rows whose largest
weight exceeds 0.9, the mean row entropy (a uniform row has ln 256 = 5.55
nats) and the size of the attention branch's output relative to its input,
|W(y)| / |x|.

    python benchmarks/attention_saturation.py --run runs/demo/atloc --seq LOOP1
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from atloc.models import build_model
from atloc.models.attention import UNIFORM_ROW_ENTROPY
from atloc.runs import open_run
from explain.attention import batch_statistics, check_attention
from explain.cache import frame_batches, open_sequence


def main(run: Path, seq: str, checkpoint: str = "last", frames: int = 48, seed: int = 0) -> dict[str, dict]:
    opened = open_run(run, checkpoint)
    check_attention(opened)
    ref = open_sequence(opened, seq)
    rows = np.arange(0, len(ref), max(1, len(ref) // frames))
    images = torch.cat([x for _, _, x in frame_batches(ref, 64, rows)])
    torch.manual_seed(seed)
    result = {"random init": batch_statistics(build_model(opened.model_name, pretrained=False), images),
              f"trained ({checkpoint})": batch_statistics(opened.model, images)}
    print(f"{len(images)} frames of {seq}; a uniform row has entropy {UNIFORM_ROW_ENTROPY:.2f} nats")
    print(f"{'':16s} {'mean row max':>12s} {'rows > 0.9':>10s} {'entropy':>8s} {'|W(y)|/|x|':>10s}")
    for name, r in result.items():
        print(f"{name:16s} {r['row_max']:12.4f} {r['rows_over_0.9']:10.1%} {r['row_entropy']:8.2f} "
              f"{r['branch_ratio']:10.3f}")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="an atloc run directory")
    parser.add_argument("--seq", default="LOOP1", help="sequence or alias")
    parser.add_argument("--checkpoint", default="last")
    parser.add_argument("--frames", type=int, default=48)
    parser.add_argument("--seed", type=int, default=0, help="seed of the randomly initialised model")
    args = parser.parse_args()
    main(args.run, args.seq, args.checkpoint, args.frames, args.seed)
