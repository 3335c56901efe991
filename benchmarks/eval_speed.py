"""Evaluation from image files, end to end as a user waits for it: ``atloc eval`` against the original's loop.

Each measurement is a fresh process (interpreter start, imports, opening the
run, decoding, predicting, writing the metrics), timed from outside:

- ``original``: this script with ``--original``, built the way the original
  release's ``eval.py`` works: per sample, the dataset's decode (demosaicing
  for RobotCar) and resize of the short side (with atloc's filter, so both
  see the same pixels; the release used PIL's), then PIL/torchvision
  ``CenterCrop``, ``ToTensor``, ``Normalize``; batch 1, fp32, NCHW, ``torch.no_grad``;
- ``atloc eval (cold)``: ``atloc eval`` with an empty image cache (it decodes
  every file once into the resized uint8 store);
- ``atloc eval (warm)``: ``atloc eval`` again, reading the store.

Same run (a copy in a scratch folder, so the run's own files are untouched),
same frames, same threads. Both print their median position error, so the
answers are compared too. Medians of ``--repeats``. Besides the whole
process, each path's fixed cost: everything but its forward passes (start,
imports, opening the run, the index, decoding or the store, metrics, CSVs,
plots), the process's time less the forward-pass time it reports
(``metrics.json``'s ``seconds.forward`` for ``atloc eval``); and, timed the
same way in the same repeats, a process that only imports torch, the part of
either fixed cost no evaluation code can lower.

At the demo's 64x64 (its run, RobotCar format) and at the default 256x256
(``--make-run DIR``: a 7-Scenes-format room of 640x480 images, 96 test
frames, and a one-epoch run on it, made once into DIR):

    python benchmarks/eval_speed.py --run runs/demo/atloc --seq LOOP1 LOOP2
    python benchmarks/eval_speed.py --make-run /tmp/eval256 --seq TEST1 TEST2
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from atloc.cpu import cpu_model, cpu_speed_flags


def original_eval(run: Path, seqs: list[str]) -> dict:
    """The original release's evaluation loop on ``run``'s weights; returns frames, median error, seconds."""
    import numpy as np
    import torch
    import torchvision.transforms as T
    from PIL import Image

    from atloc.data.image_store import image_loader, resize_short_side
    from atloc.pose_metrics import FramePoses
    from atloc.runs import open_run

    t0 = time.perf_counter()
    opened = open_run(run)
    model = opened.model.eval()
    cfg = opened.config.data
    index = opened.index("test", seqs)
    decode = image_loader(index.kind, cfg.camera_models)
    # the short side resized with the filter the model was trained on (atloc's store), so both see the same pixels
    transform = T.Compose([T.CenterCrop(cfg.crop_size), T.ToTensor(),
                           T.Normalize(opened.stats.image.mean, opened.stats.image.std)])
    outputs, forward_s = [], 0.0
    with torch.no_grad():
        for seq in index.sequences:
            for path in seq.image_paths:
                x = transform(Image.fromarray(resize_short_side(decode(path), cfg.resize))).unsqueeze(0)
                f0 = time.perf_counter()
                outputs.append(model(x).numpy())
                forward_s += time.perf_counter() - f0
    poses = FramePoses.from_outputs(np.concatenate(outputs), index, opened.stats.pose)
    return {"frames": len(index), "median_t_m": float(np.median(poses.t_error_m)),
            "inner_s": time.perf_counter() - t0, "forward_s": forward_s}


def timed_process(cmd: list[str], env: dict) -> tuple[float, str]:
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{done.stderr[-2000:]}")
    return elapsed, done.stdout


def main(run: Path, seqs: list[str], repeats: int = 5) -> dict:
    scratch = Path(tempfile.mkdtemp(prefix="eval-speed-"))
    copy = scratch / "run"
    shutil.copytree(run, copy, ignore=shutil.ignore_patterns("explain", "views", "predictions", "*.png"))
    env = dict(os.environ)
    times: dict[str, list[float]] = {"original": [], "atloc eval (cold)": [], "atloc eval (warm)": []}
    torch_import: list[float] = []
    fixed: dict[str, list[float]] = {label: [] for label in times}
    answers: dict[str, float] = {}
    ours = [sys.executable, "-m", "atloc", "eval", str(copy), "--seq", *seqs, "--workers", "0", "--no-progress"]
    for r in range(repeats):
        torch_import.append(timed_process([sys.executable, "-c", "import torch"], env)[0])
        s, out = timed_process([sys.executable, __file__, "--original", "--run", str(copy), "--seq", *seqs], env)
        reported = json.loads(out.strip().splitlines()[-1])
        times["original"].append(s)
        fixed["original"].append(s - reported["forward_s"])
        answers["original"] = reported["median_t_m"]
        cold_env = {**env, "ATLOC_CACHE_DIR": str(scratch / f"cache-{r}")}
        for label, e in (("atloc eval (cold)", cold_env), ("atloc eval (warm)", cold_env)):
            s, _ = timed_process(ours, e)
            times[label].append(s)
            fixed[label].append(s - json.loads((copy / "metrics.json").read_text())["seconds"]["forward"])
        answers["atloc eval"] = json.loads((copy / "metrics.json").read_text())["overall"]["median_t_m"]
    frames = json.loads((copy / "metrics.json").read_text())["overall"]["frames"]
    shutil.rmtree(scratch, ignore_errors=True)
    import torch

    print(f"CPU: {cpu_model()}; flags: {' '.join(cpu_speed_flags()) or 'none of avx2 avx512f avx512_bf16 amx'}; "
          f"threads {torch.get_num_threads()}; torch {torch.__version__}")
    print(f"{run} on {', '.join(seqs)}: {frames} frames, whole processes, medians of {repeats}")
    base = statistics.median(times["original"])
    result = {"cpu": cpu_model(), "frames": frames, "seqs": seqs, "answers_median_t_m": answers, "paths": {}}
    for label, ts in times.items():
        s, f = statistics.median(ts), statistics.median(fixed[label])
        result["paths"][label] = {"s": s, "images_per_s": frames / s, "speedup": base / s, "fixed_s": f}
        print(f"{label:20s} {s:7.2f} s  {frames / s:7.1f} images/s  {base / s:5.2f}x   fixed cost {f:5.2f} s, "
              f"forward passes {s - f:5.2f} s")
    result["import_torch_s"] = statistics.median(torch_import)
    print(f"{'import torch':20s} {result['import_torch_s']:7.2f} s  (a process that only imports torch: "
          f"the floor under both fixed costs)")
    print(f"median position error: original {answers['original']:.3f} m, atloc eval {answers['atloc eval']:.3f} m")
    return result


def make_run(folder: Path, frames: int = 120, width: int = 640, height: int = 480) -> Path:
    """A 7-Scenes-format room (``frames`` per training sequence, so 4/5 of them as test frames in TEST1 + TEST2:
    96 by default) and a one-epoch AtLoc run at the default 256x256 on it, in ``folder``, made once (the run's
    accuracy does not matter here, its shapes do)."""
    from atloc.data.synth import indoor
    from atloc.runs import RunDir, TrainConfig
    from atloc.train.loop import train

    data, run = folder / "data", folder / "run"
    if not (data / "indoor" / "atloc_dataset.json").is_file():
        indoor.main(out=data, scene="indoor", seed=0, frames=frames, width=width, height=height)
    if not RunDir(run).last.is_file():
        cfg = TrainConfig(out=run, pretrained="off", progress=True, precision="fp32")
        cfg.data.dataset, cfg.data.root, cfg.data.scene, cfg.data.workers = "7scenes", data, "indoor", 0
        cfg.optim.epochs = 1
        train(cfg)
    return run


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--run", type=Path)
    group.add_argument("--make-run", type=Path, help="make (once) and time a 256x256 7-Scenes-format run there")
    parser.add_argument("--seq", nargs="+", default=["LOOP1", "LOOP2"])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--original", action="store_true", help="run the original-style loop once (a worker)")
    a = parser.parse_args()
    if a.original:
        print(json.dumps(original_eval(a.run, a.seq)))
    else:
        main(a.run or make_run(a.make_run), a.seq, a.repeats)
