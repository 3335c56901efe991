"""How peaked AtLoc's 256x256 attention softmax is, at random init and in a trained run.

The attention block has no 1/sqrt(d) scale (DESIGN §2), so at random init
its affinities are large and every row of the softmax is close to one-hot.
This prints, over frames of one sequence: the mean of each row's largest
weight, the share of rows whose largest weight exceeds 0.9, the mean row
entropy (a uniform row has ln 256 = 5.55 nats) and the size of the attention
branch's output relative to its input, |W(y)| / |x|.

    python benchmarks/attention_saturation.py --run runs/demo/atloc --seq LOOP1
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import torch

from atloc.data.transforms import ImageNormalizer
from atloc.models import build_model
from atloc.runs import open_run


def saturation(model: torch.nn.Module, images: torch.Tensor) -> dict[str, float]:
    """Statistics of the attention of ``model`` on normalised images (B, 3, H, W)."""
    with torch.no_grad():
        f = model.eval().forward_features(images)
    rows = f.attention.double()  # (B, 256, 256), rows sum to 1
    row_max = rows.max(dim=-1).values
    entropy = -(rows * rows.clamp_min(1e-300).log()).sum(dim=-1)
    branch = (f.attended - f.encoder).norm(dim=1) / f.encoder.norm(dim=1)
    return {"row_max": row_max.mean().item(), "rows_over_0.9": (row_max > 0.9).double().mean().item(),
            "entropy_nats": entropy.mean().item(), "branch_over_input": branch.mean().item()}


def main(run: Path, seq: str, checkpoint: str = "last", frames: int = 48, seed: int = 0) -> dict[str, dict]:
    opened = open_run(run, checkpoint)
    model, cfg, stats = opened.model, opened.config, opened.stats
    if cfg.model not in ("atloc", "atloc-plus"):
        raise SystemExit(f"{run}: an {cfg.model} run has no attention block")
    dataset = opened.dataset(opened.index("test", [seq]), progress=False)
    step = max(1, len(dataset) // frames)
    images = ImageNormalizer(stats.image)(torch.stack([torch.as_tensor(dataset[i]["image"])
                                                       for i in range(0, len(dataset), step)])).float()
    torch.manual_seed(seed)
    result = {"random init": saturation(build_model(cfg.model, pretrained=False), images),
              f"trained ({checkpoint})": saturation(model, images)}
    print(f"{len(images)} frames of {seq}; a uniform row has entropy {math.log(256):.2f} nats")
    print(f"{'':16s} {'mean row max':>12s} {'rows > 0.9':>10s} {'entropy':>8s} {'|W(y)|/|x|':>10s}")
    for name, r in result.items():
        print(f"{name:16s} {r['row_max']:12.4f} {r['rows_over_0.9']:10.1%} {r['entropy_nats']:8.2f} "
              f"{r['branch_over_input']:10.3f}")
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
