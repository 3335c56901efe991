"""``atloc eval`` of each imported family (PoseNet, MapNet, MS-Transformer) against a plain loop over the same
frames in the originals' eval style, measured side by side on the CPU at hand.

The plain loop is what geomapnet's ``scripts/eval.py`` and MS-Transformer's ``main.py`` test branch do: a
DataLoader-free loop of batch 1, each frame decoded from its file (PIL; skimage for MS-Transformer), the
original's torchvision transform (geomapnet: ``Resize(256)``, no crop; MS-Transformer: ``Resize(256)``,
``CenterCrop(224)``), ``ToTensor``, ``Normalize``, the network (the same weights) in fp32 under ``no_grad``,
then numpy's ``qexp`` (or the quaternion's normalisation) and the two errors per frame. ``atloc eval`` runs as
users run it, on the run ``atloc import`` wrote: the image store (built by a first call, so the timed calls
read it), batches, the network's inference copy, metrics, CSVs and plots. Both answer the same question:
their median errors are printed beside the times, and must agree (to 1e-4 m or a millionth: random weights
put the predictions kilometres away, where float32 rounds in tenths of a millimetre).

A generated 7-Scenes-format room of 256x256 images (``atloc synth indoor``), ``--frames`` training frames
per sequence (test sequences get 2/5 of it each), random weights of the released sizes, written as each
source's trainer writes them. Medians of ``--repeats``, each path timed in turn in this process.

    python benchmarks/imported_eval_speed.py --frames 60 --repeats 3
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from atloc.cpu import cpu_model, cpu_speed_flags

FAMILIES = ("posenet", "mapnet", "ms-transformer")


def make_scene(root: Path, frames: int) -> Path:
    from atloc.cli import main as atloc_main

    assert atloc_main(["synth", "indoor", "--out", str(root), "--frames", str(frames), "--scene", "chess",
                       "--width", "256", "--height", "256"]) == 0
    return root


def write_checkpoint(path: Path, family: str) -> torch.nn.Module:
    """Random weights of the released sizes, saved as the family's trainer saves them; returns the network."""
    from atloc.models import build_model

    torch.manual_seed(0)
    if family == "ms-transformer":
        from atloc.models.ms_regressor import MSTransformerRegressor

        net = MSTransformerRegressor(scene=0).eval()
        torch.save(net.state_dict(), path)  # its main.py: a raw state dict
        return net
    net = build_model("posenet", pretrained=False).eval()
    prefix = "mapnet." if family == "mapnet" else ""
    torch.save({"epoch": 1, "model_state_dict": {prefix + k: v for k, v in net.state_dict().items()},
                "optim_state_dict": {}, "criterion_state_dict": {"sax": torch.tensor([0.0]),
                                                                 "saq": torch.tensor([-3.0])}}, path)
    return net


def plain_loop(net: torch.nn.Module, family: str, run: Path) -> tuple[float, float]:
    """(seconds, median position error) of the original's loop over the run's test frames."""
    import torchvision.transforms as T
    from PIL import Image
    from skimage.io import imread

    from atloc.geometry import qexp
    from atloc.runs import open_run

    opened = open_run(run, load_model=False)
    index = opened.index("test")
    mean, std = opened.stats.image.mean, opened.stats.image.std
    steps = [T.Resize(256)] + ([T.CenterCrop(224)] if family == "ms-transformer" else [])
    transform = T.Compose(steps + [T.ToTensor(), T.Normalize(mean=list(mean), std=list(std))])
    pose_m, pose_s = opened.stats.pose.t_mean, opened.stats.pose.t_std
    errors = []
    started = time.perf_counter()
    with torch.no_grad():
        for path, pose in zip(index.image_paths, index.poses):
            if family == "ms-transformer":
                x = transform(Image.fromarray(imread(path)))
                out = net.forward_native(x[None])[0].numpy()
                t = out[:3]
            else:
                x = transform(Image.open(path).convert("RGB"))
                out = net(x[None])[0].numpy()
                t = out[:3] * pose_s + pose_m
                qexp(out[3:].astype(np.float64))
            errors.append(float(np.linalg.norm(t - pose[:3, 3])))
    return time.perf_counter() - started, float(np.median(errors))


def atloc_eval(run: Path) -> tuple[float, float, float]:
    """(seconds of evaluate_run, of its predictions, median position error)."""
    from atloc.evaluate import evaluate_run

    started = time.perf_counter()
    metrics = evaluate_run(run, progress=False)
    return time.perf_counter() - started, metrics["seconds"]["predict"], metrics["overall"]["median_t_m"]


def main(frames: int = 60, repeats: int = 3, keep: Path | None = None) -> dict:
    from atloc.runs import open_run
    from atloc.runs.importers import import_checkpoint

    work = Path(keep) if keep is not None else Path(tempfile.mkdtemp(prefix="atloc-imported-eval-"))
    root = work / "room"
    if not (root / "chess").is_dir():
        make_scene(root, frames)
    print(f"CPU: {cpu_model()} ({', '.join(cpu_speed_flags()) or 'no AVX-512/AMX'}); torch "
          f"{torch.__version__}, {torch.get_num_threads()} threads")
    rows = {}
    for family in FAMILIES:
        ck = work / f"{family}.pth"
        net = write_checkpoint(ck, family)
        run = work / "runs" / family
        if not run.is_dir():
            import_checkpoint(ck, "7scenes", root, "chess", run, model=family)
        atloc_eval(run)  # builds the image store: the timed calls read it, as a user's second call does
        plain, ours, predict = [], [], []
        for _ in range(repeats):
            s, median_plain = plain_loop(net, family, run)
            plain.append(s)
            whole, p, median_ours = atloc_eval(run)
            ours.append(whole)
            predict.append(p)
        if abs(median_plain - median_ours) > max(1e-4, 1e-6 * abs(median_ours)):  # float32 rounding of both
            raise SystemExit(f"{family}: the two paths disagree (median {median_plain:.6f} m against "
                             f"{median_ours:.6f} m)")
        n = len(open_run(run, load_model=False).index("test"))
        rows[family] = {"frames": n, "plain_s": statistics.median(plain), "eval_s": statistics.median(ours),
                        "predict_s": statistics.median(predict), "median_t_m": median_ours}
    print(f"{'family':16s} {'frames':>6s} {'plain loop':>11s} {'atloc eval':>11s} {'(predict)':>10s} "
          f"{'plain/eval':>10s}  median error")
    for family, r in rows.items():
        print(f"{family:16s} {r['frames']:6d} {r['plain_s']:9.2f} s {r['eval_s']:9.2f} s {r['predict_s']:8.2f} s "
              f"{r['plain_s'] / r['eval_s']:9.2f}x  {r['median_t_m']:.4f} m (both)")
    print(f"(runs and scene in {work})")
    return rows


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60, help="training frames per sequence of the room")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--keep", type=Path, default=None, help="work folder to keep (and reuse) the room and runs")
    return parser


if __name__ == "__main__":
    args = build_parser().parse_args()
    main(args.frames, args.repeats, args.keep)
