"""The cost of checking saliency: the sanity check and the faithfulness curves of gradient x input on 100 frames of
a 256x256 model, and integrated gradients per frame against the forward+backward passes it is made of.

Three measurements, each printed with the CPU, its flags, torch's kernel level, the threads and the load average:

- (a) ``atloc explain sanity`` of gradient x input, |t| (``explain.sanity.main`` with its defaults, all it does:
  the cascading randomisation of every stage, heads down to conv1, the second seed's and the permuted-pose model's
  maps, the input-alone maps, the similarities, the summary, the figures; ``--modes cascade independent`` adds
  one stage at a time, twice the maps). The controls are two copies of the run itself (so their maps
  cost what a trained control's cost; no training is timed), the cache overwritten every repeat;
- (b) ``atloc explain faithfulness`` of gradient x input, |t|, with the module's defaults (``explain.faithfulness.
  main``: the default imputation, blur, deletion and insertion, the map and its three control orders, captum's
  infidelity and sensitivity), the maps recomputed every repeat; and whether (a) + (b) fit in 10 minutes;
- (c) integrated gradients (``explain.saliency``, 32 steps, the default options) per frame against the floor the
  issue sets: 32 x one forward + backward (weights frozen, input gradients only) at the best batch of the sweep,
  target 1.3x; the same at other pass sizes, and the project's call before (one captum call over the batch,
  ``internal_batch_size=64``), each in a fresh process (the settings in turn, a process per setting and repeat),
  its peak resident memory (``VmHWM``, reset once the model and frames are in memory) beside the process's
  memory before the step, with the passes it made; and the largest difference between its maps and the call
  before's.

The model: ``--run`` an existing run, or (default) a street loop rendered at crop x 4/3 crop pixels and an AtLoc
run trained on it for one epoch at ``--crop`` (resize = crop, ``--pretrained off``, fp32), made once into
``--make-run DIR`` (a few minutes at 100 frames and 256x256: 125 frames per training lap, so LOOP1 has 100).
What the weights learnt does not change what these cost; its shapes do.

``--avx2`` re-runs the script with ``ATEN_CPU_CAPABILITY=avx2`` and ``ONEDNN_MAX_CPU_ISA=AVX2``: torch's and
oneDNN's AVX2 kernels only, on an AVX-512/AMX Xeon the nearest this project has to the 2-core AVX2 EPYC the issue
names (the ISA oneDNN reports is printed). It does not make the Xeon an EPYC (caches, clocks and cores differ):
give both the same threads, and name the CPU and mode with every figure.

The timings need a quiet machine: with other work on the same two cores, passes of a few images took 10-40 times
their quiet time here (threads waiting on each other), so the load average is printed beside every figure.

    python benchmarks/explain_cost.py                           # 100 frames, 256x256, medians of 3 (IG) and 1
    python benchmarks/explain_cost.py --avx2
    python benchmarks/explain_cost.py --frames 8 --crop 64 --repeats 1 --ig-frames 2   # a quick check
    python benchmarks/explain_cost.py --parts ig --repeats 5    # (c) alone
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

#: What ``--avx2`` sets: torch's own kernels (ATen's dispatch) and oneDNN's, AVX2 at most.
AVX2_ENV = {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2"}
#: The issue's budget for (a) + (b) and its bound on integrated gradients per frame.
BUDGET_S = 600.0
ISSUE_FRAMES = 100
IG_BOUND = 1.3
#: The project's integrated-gradients call before this benchmark: one captum call over the batch, 64 images a pass.
BEFORE_INTERNAL_BATCH = 64
TARGET = "t_norm"
METHOD = "gradxinput"
IG_STEPS = 32


def status_mb(field: str) -> float:
    """A memory figure of this process from /proc/self/status (``VmRSS`` now, ``VmHWM`` its peak), MB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"/proc/self/status has no {field}")


def reset_peak() -> bool:
    """Start the peak (``VmHWM``) again from the memory held now, so a step's peak is its own (Linux 4.0+).
    ``getrusage``'s ``ru_maxrss`` cannot be reset, and a process started from a big one inherits its size there."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def load() -> str:
    return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg())


# ---------------------------------------------------------------- the model


def make_run(folder: Path, frames: int, crop: int) -> Path:
    """A street loop whose LOOP1 has ``frames`` frames, rendered at about 4:3 with ``crop`` rows, and a one-epoch
    AtLoc run on it at ``crop`` (resize = crop), in ``folder / street-<crop>px-<frames>``, made once."""
    from atloc.data.synth import street
    from atloc.runs import RunDir, TrainConfig
    from atloc.train.loop import train

    base = folder / f"street-{crop}px-{frames}"
    data, run = base / "data", base / "run"
    lap = max(5, math.ceil(frames * 5 / 4))  # the test laps get 4/5 of a training lap's frames
    if not (data / "street" / "atloc_dataset.json").is_file():
        street.main(out=data, scene="street", seed=0, frames=lap, width=2 * round(crop * 2 / 3), height=crop)
    if not RunDir(run).last.is_file():
        cfg = TrainConfig(out=run, pretrained="off", progress=False, precision="fp32")
        cfg.data.dataset, cfg.data.root, cfg.data.scene, cfg.data.workers = "robotcar", data, "street", 0
        cfg.data.resize, cfg.data.crop_size, cfg.data.cache_dir = crop, crop, base / "store"
        cfg.optim.epochs, cfg.optim.batch_size = 1, 8
        train(cfg)
    return run


def open_frames(run: Path, seq: str, frames: int):
    """(the opened run, the sequence, its first ``frames`` rows, their normalised crops (N, 3, S, S))."""
    import numpy as np
    import torch

    from atloc.runs import open_run
    from explain.cache import check_frames, frame_batches, open_sequence

    opened = open_run(run)
    ref = open_sequence(opened, seq)
    rows = check_frames(ref, np.arange(min(frames, len(ref))))
    images = torch.cat([x for _, _, x in frame_batches(ref, 64, rows)])  # also fills the image store once
    return opened, ref, rows, images


def control_copies(run: Path, scratch: Path) -> tuple[Path, Path]:
    """Two copies of the run (checkpoints hard-linked where the file system allows) to stand for the sanity
    check's second seed and permuted-pose model: their maps cost what those models' would."""
    def copy(src: str, dst: str) -> str:
        if src.endswith(".pt"):
            try:
                os.link(src, dst)
                return dst
            except OSError:
                pass
        return shutil.copy2(src, dst)

    copies = []
    for name in ("seed-control", "permuted-control"):
        dst = scratch / name
        if not dst.exists():
            shutil.copytree(run, dst, copy_function=copy, ignore=shutil.ignore_patterns("explain", "views"))
        copies.append(dst)
    return copies[0], copies[1]


# ---------------------------------------------------------------- workers (fresh processes: their own peak memory)


def forward_backward(model, x):
    """One forward and backward pass of the saliency target, weights frozen: what every method is made of."""
    import torch

    from explain.saliency_methods import frozen_weights
    from explain.saliency_targets import target_values

    x = x.detach().clone().requires_grad_(True)
    with torch.enable_grad(), frozen_weights(model):
        (grad,) = torch.autograd.grad(target_values(model(x), TARGET).sum(), x)
    return grad


def worker_sweep(args) -> dict:
    """Forward+backward per image at each batch of ``--batches`` (median of ``--repeats``, the batches taken in
    turn each round), and each batch's peak memory (ascending, so the peak left by a smaller one is below it)."""
    import torch

    opened, _, _, images = open_frames(args.run, args.seq, max(args.batches))
    model = opened.model.eval()
    before = status_mb("VmRSS")
    batches = {b: images[torch.arange(b) % len(images)] for b in sorted(args.batches)}
    peaks = {}
    for b, x in batches.items():
        reset_peak()
        forward_backward(model, x)  # oneDNN makes its kernels for this shape once
        peaks[b] = status_mb("VmHWM")
    times: dict[int, list[float]] = {b: [] for b in batches}
    for _ in range(args.repeats):
        for b, x in batches.items():
            t0 = time.perf_counter()
            forward_backward(model, x)
            times[b].append(time.perf_counter() - t0)
    out = {b: {"ms_per_image": 1000 * statistics.median(times[b]) / b, "peak_rss_mb": peaks[b]} for b in batches}
    return {"batches": out, "rss_before_mb": before}


def worker_ig(args) -> dict:
    """Integrated gradients of ``--ig-frames`` frames in one call, as ``compute_sequence_saliency`` makes it:
    ours at ``--pass-images`` (0: the default), or the call before (``--before``). Seconds per frame (the second
    call: the first makes oneDNN's kernels), the peak memory of both calls against the process before them, the
    passes of a call; the call before also compares its maps with ours (after its peak is taken)."""
    import torch
    from captum.attr import IntegratedGradients

    from explain.map_normalisation import normalise_maps
    from explain.method_options import MethodOptions, pass_images
    from explain.saliency_methods import attributions, frozen_weights
    from explain.saliency_targets import target_values

    opened, _, _, images = open_frames(args.run, args.seq, args.ig_frames)
    model = opened.model.eval()
    options = MethodOptions(ig_steps=IG_STEPS, internal_batch_size=args.pass_images or None)

    def before_call(x):
        """The project's call before: IntegratedGradients over the whole batch, internal_batch_size 64."""
        x = x.detach().float().clone().requires_grad_(True)
        forward = lambda inp, rows: target_values(model(inp), TARGET, rows)  # noqa: E731
        with torch.enable_grad(), frozen_weights(model):
            return IntegratedGradients(forward).attribute(
                x, baselines=torch.zeros_like(x), n_steps=IG_STEPS, internal_batch_size=BEFORE_INTERNAL_BATCH,
                additional_forward_args=(None,)).detach()

    def ours(x):
        return attributions(model, x, "integrated_gradients", TARGET, options=options)

    call = before_call if args.before else ours
    before = status_mb("VmRSS")
    reset = reset_peak()
    call(images)  # oneDNN makes its kernels for the pass shapes once
    passes: list[int] = []
    hook = model.register_forward_pre_hook(lambda module, inputs: passes.append(len(inputs[0])))
    from saliency_speed import timed  # this script's folder is first on sys.path

    s, attr = timed(lambda: call(images), args.repeats)
    hook.remove()
    out = {"s_per_frame": s / len(images), "frames": len(images), "rss_before_mb": before,
           "peak_rss_mb": status_mb("VmHWM"), "peak_reset": reset, "passes": passes[:len(passes) // args.repeats],
           "pass_images": BEFORE_INTERNAL_BATCH if args.before else pass_images(options, *images.shape[-2:])}
    if args.before:
        mine = ours(images)
        diff = (normalise_maps(mine.abs().amax(dim=1)) - normalise_maps(attr.abs().amax(dim=1))).abs()
        out["max_map_diff"] = float(diff.max())
        out["max_attr_rel_diff"] = float((mine - attr).abs().max() / attr.abs().max())
    return out


def run_worker(args, kind: str, *extra: str, repeats: int | None = None) -> dict:
    cmd = [sys.executable, __file__, "--worker", kind, "--run", str(args.run), "--seq", args.seq,
           "--repeats", str(repeats or args.repeats), "--ig-frames", str(args.ig_frames),
           "--batches", *map(str, args.batches), *extra]
    if args.threads:
        cmd += ["--threads", str(args.threads)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------- the header


def onednn_isa() -> str:
    """The ISA oneDNN says it runs (``ONEDNN_VERBOSE``'s info line), from a tiny convolution in a fresh process."""
    code = "import torch; torch.nn.functional.conv2d(torch.randn(1, 3, 64, 64), torch.randn(64, 3, 7, 7), stride=2)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "ONEDNN_VERBOSE": "1"})
    for line in done.stdout.splitlines():
        if ",isa:" in line:
            return line.split(",isa:", 1)[1].strip()
    return "not reported (oneDNN ran no primitive)"


def header(args) -> str:
    import torch

    from atloc.cpu import cpu_model, cpu_speed_flags

    mode = ("AVX2-only (" + ", ".join(f"{k}={os.environ.get(k)}" for k in AVX2_ENV) + ")"
            if args.avx2 else "native")
    return (f"CPU: {cpu_model()}; flags: {' '.join(cpu_speed_flags()) or 'none of avx2 avx512f avx512_bf16 amx'}\n"
            f"mode: {mode}; torch's kernels {torch.backends.cpu.get_cpu_capability()}, oneDNN: {onednn_isa()}\n"
            f"threads {torch.get_num_threads()} of {os.cpu_count()} CPUs; torch {torch.__version__}; fp32; {load()}")


# ---------------------------------------------------------------- the measurements


def time_sanity(args, scratch: Path) -> float:
    from explain import sanity

    seed_copy, permuted_copy = control_copies(args.run, scratch)
    frames = list(range(args.frames))
    from saliency_speed import timed

    s, _ = timed(lambda: sanity.main(args.run, args.seq, method=[METHOD], target=[TARGET], frames=frames,
                                     seed_run=seed_copy, permuted_run=permuted_copy,
                                     out=scratch / "sanity", overwrite=True, progress=False),
                 args.command_repeats)
    return s


def time_faithfulness(args, scratch: Path) -> float:
    from explain import faithfulness
    from saliency_speed import timed

    frames = list(range(args.frames))
    s, _ = timed(lambda: faithfulness.main(args.run, args.seq, method=METHOD, target=TARGET, frames=frames,
                                           out=scratch / "faithfulness", overwrite=True, progress=False),
                 args.command_repeats)
    return s


def report_ig(args) -> dict:
    from explain.method_options import MethodOptions, pass_images

    crop = args.crop
    default = pass_images(MethodOptions(), crop, crop)
    passes = args.ig_passes or sorted({max(1, default // 2), default, default * 2})
    args.batches = sorted(set(args.batches) | {default})  # the floor's sweep holds the pass IG makes
    sweep = run_worker(args, "sweep")
    rows = {int(b): v for b, v in sweep["batches"].items()}
    best = min(rows, key=lambda b: rows[b]["ms_per_image"])
    floor_s = IG_STEPS * rows[best]["ms_per_image"] / 1000
    print(f"(c) forward + backward of {TARGET}, weights frozen, {crop}x{crop}, median of {args.repeats} "
          f"(the process held {sweep['rss_before_mb']:.0f} MB before; {load()}):")
    for b, v in rows.items():
        print(f"    batch {b:3d}: {v['ms_per_image']:7.1f} ms/image{'  <- best' if b == best else ''}   "
              f"peak RSS {v['peak_rss_mb']:6.0f} MB")
    print(f"    floor for integrated gradients: {IG_STEPS} steps x {rows[best]['ms_per_image']:.1f} ms = "
          f"{floor_s:.2f} s/frame (bound {IG_BOUND}x: {IG_BOUND * floor_s:.2f} s)")
    settings = {p: ("--pass-images", str(p)) for p in passes}
    settings["before"] = ("--before",)
    rounds: dict = {key: [] for key in settings}
    for _ in range(args.repeats):  # a fresh process per setting and round, the settings in turn: drift hits all
        for key, extra in settings.items():
            rounds[key].append(run_worker(args, "ig", *extra, repeats=1))
    results = {key: {**runs[0], "s_per_frame": statistics.median(r["s_per_frame"] for r in runs),
                     "peak_rss_mb": max(r["peak_rss_mb"] for r in runs)} for key, runs in rounds.items()}
    print(f"(c) integrated gradients, {IG_STEPS} steps, {args.ig_frames} frames in one call, median of "
          f"{args.repeats} processes each ({load()}):")
    for p, v in results.items():
        what = (f"before: one captum call, internal_batch_size {BEFORE_INTERNAL_BATCH}" if p == "before" else
                f"ours, passes of {p} images" + (" (the default)" if p == default else ""))
        ratio = v["s_per_frame"] / floor_s
        made = ", ".join(f"{n} x {size}" for size, n in sorted(Counter(v["passes"]).items(), reverse=True))
        print(f"    {what:48s} {v['s_per_frame']:6.2f} s/frame = {ratio:4.2f}x the floor "
              f"({'within' if ratio <= IG_BOUND else 'above'} {IG_BOUND}x); passes {made}; peak RSS "
              f"{v['peak_rss_mb']:6.0f} MB, {v['peak_rss_mb'] - v['rss_before_mb']:+6.0f} MB over the process "
              f"before the step" + ("" if v["peak_reset"] else " (peak not reset: since the process began)"))
    b = results["before"]
    print(f"    maps, ours against before: largest difference {b['max_map_diff']:.1e} (normalised maps, stored in "
          f"fp16: 4.9e-4 apart at 1), attributions {b['max_attr_rel_diff']:.1e} of their largest")
    return {"sweep": rows, "best_batch": best, "floor_s": floor_s, "ig": {str(k): v for k, v in results.items()}}


def main(args) -> dict:
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.run is None:
        args.run = make_run(args.make_run, args.frames, args.crop)
    from explain.randomise import model_stages

    opened, ref, rows, images = open_frames(args.run, args.seq, args.frames)
    args.frames, args.crop = len(rows), images.shape[-1]  # what the run has, made or given
    stages = model_stages(opened.model)
    print(header(args))
    print(f"run {args.run}: {opened.model_name}, {images.shape[-1]}x{images.shape[-1]} crops, {ref.label} "
          f"{len(rows)} frames")
    del opened, ref, images
    result: dict = {}
    scratch = Path(tempfile.mkdtemp(prefix="explain-cost-"))
    try:
        if "sanity" in args.parts:
            result["sanity_s"] = time_sanity(args, scratch)
            # the trained model, every cascading step, the second seed and the permuted-pose model
            models = 1 + len(stages) + 2
            print(f"(a) sanity check of {METHOD} of {TARGET}, {args.frames} frames, {models} models' maps "
                  f"({len(stages)} stages: {', '.join(stages)}): {result['sanity_s']:.1f} s = "
                  f"{result['sanity_s'] / args.frames:.2f} s/frame (median of {args.command_repeats}; {load()})")
        if "faithfulness" in args.parts:
            result["faithfulness_s"] = time_faithfulness(args, scratch)
            print(f"(b) faithfulness curves of {METHOD} of {TARGET}, {args.frames} frames, the module's "
                  f"defaults: {result['faithfulness_s']:.1f} s = {result['faithfulness_s'] / args.frames:.2f} "
                  f"s/frame (median of {args.command_repeats}; {load()})")
        if "sanity" in args.parts and "faithfulness" in args.parts:
            total = result["sanity_s"] + result["faithfulness_s"]
            scaled = "" if args.frames == ISSUE_FRAMES else (
                f"; at {ISSUE_FRAMES} frames, in proportion: {total * ISSUE_FRAMES / args.frames:.0f} s (fixed costs "
                f"included: an over-estimate)")
            print(f"(a) + (b): {total:.1f} s, {'fits' if total <= BUDGET_S else 'does not fit'} in "
                  f"{BUDGET_S / 60:.0f} minutes ({total / BUDGET_S:.2f} of it) at {args.frames} frames on this CPU "
                  f"in this mode{scaled}")
        if "ig" in args.parts:
            result["ig"] = report_ig(args)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return result


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=None, help="an existing run (default: make one, --make-run)")
    parser.add_argument("--make-run", type=Path, default=Path(tempfile.gettempdir()) / "atloc-explain-cost",
                        help="where the street loop and its one-epoch run are made once (default: %(default)s)")
    parser.add_argument("--seq", default="LOOP1")
    parser.add_argument("--frames", type=int, default=100, help="frames of the sanity check and the curves")
    parser.add_argument("--crop", type=int, default=256, help="crop of the made run (default 256)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats of the forward+backward and IG timings")
    parser.add_argument("--command-repeats", type=int, default=1, help="repeats of (a) and (b) (default 1)")
    parser.add_argument("--ig-frames", type=int, default=4, help="frames of each integrated-gradients call")
    parser.add_argument("--ig-passes", type=int, nargs="+", default=None,
                        help="pass sizes of integrated gradients to time (default: the default, half and twice)")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 2, 4, 8, 16, 32],
                        help="batches of the forward+backward sweep")
    parser.add_argument("--parts", nargs="+", choices=("sanity", "faithfulness", "ig"),
                        default=["sanity", "faithfulness", "ig"])
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default torch's)")
    parser.add_argument("--avx2", action="store_true",
                        help=f"run with {' '.join(f'{k}={v}' for k, v in AVX2_ENV.items())}: AVX2 kernels only")
    parser.add_argument("--worker", choices=("sweep", "ig"), help=argparse.SUPPRESS)
    parser.add_argument("--pass-images", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--before", action="store_true", help=argparse.SUPPRESS)
    return parser


if __name__ == "__main__":
    args = build_parser().parse_args()
    if args.avx2 and any(os.environ.get(k) != v for k, v in AVX2_ENV.items()):
        # the kernel level is read when torch loads: set it, then start again (the workers inherit it)
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, **AVX2_ENV})
    if args.worker:
        if args.threads:
            import torch

            torch.set_num_threads(args.threads)
        print(json.dumps({"sweep": worker_sweep, "ig": worker_ig}[args.worker](args)))
    else:
        main(args)
