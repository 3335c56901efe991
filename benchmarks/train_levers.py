"""What each CPU training lever is worth at the demo's shapes, against the plain step, in the same session.

A "step" is what ``atloc train`` does per batch (AtLoc forward, the
learned-weight loss, backward, Adam) on random images of the demo's size,
fp32 (or ``--precision``), channels-last. The variants, each timed in its own
fresh process (the allocator setting is per process), interleaved over
``--repeats`` rounds so a machine whose speed drifts hurts them alike:

- ``plain``: Adam's default per-parameter loop, glibc's default allocator,
  every core in one process (the step as it was);
- ``fused``: Adam's fused CPU kernel (``fused=True``): one pass over each
  parameter, no temporaries;
- ``reuse``: freed buffers kept for reuse (``atloc.memory.reuse_freed_memory``)
  rather than handed back to the kernel and faulted in again, zeroed, on the
  next step;
- ``fused+reuse``: both (what ``atloc train`` does on the CPU);
- ``fused+reuse NCHW``: the same with the model and images in the default
  memory format instead of channels-last (the weight gradients of
  channels-last convolutions are copied between layouts each step);
- ``pair``: two processes at once, each with half the cores and
  ``fused+reuse``, as ``atloc demo`` trains its two models; its figure is
  the two processes' images/s added up.

Prints the median images/s of each and its ratio to ``plain``. With
``--profile``, instead: where one step's time goes (torch.profiler, self CPU
time per operator and input shape, averaged over ``--steps`` steps) for
``plain`` and for ``fused+reuse``:

    python benchmarks/train_levers.py --repeats 5
    python benchmarks/train_levers.py --profile --steps 4
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

VARIANTS = ("plain", "fused", "reuse", "fused+reuse", "fused+reuse NCHW", "pair")


def worker(fused: bool, reuse: bool, threads: int, crop: int, batch: int, steps: int, precision: str,
           profile: bool = False, channels_last: bool = True) -> float:
    """Images/s of ``steps`` timed training steps after 3 warm-up steps, in this process (``profile``: print the
    operators' share of those steps instead of timing them)."""
    import torch

    from atloc.memory import reuse_freed_memory
    from atloc.precision import autocast
    from atloc.losses import build_criterion
    from atloc.models import build_model

    torch.set_num_threads(threads)
    if reuse:
        reuse_freed_memory()
    torch.manual_seed(0)
    layout = torch.channels_last if channels_last else torch.contiguous_format
    model = build_model("atloc", pretrained=False).train().to(memory_format=layout)
    criterion = build_criterion("atloc")
    optimizer = torch.optim.Adam(list(model.parameters()) + list(criterion.parameters()), lr=1e-4,
                                 fused=fused or None)
    x = torch.randn(batch, 3, crop, crop).contiguous(memory_format=layout)
    y = torch.randn(batch, 6)

    def step() -> None:
        with autocast(precision, "cpu"):
            pred = model(x)
        loss = criterion(pred.float(), y).total
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    for _ in range(3):
        step()
    if profile:
        from torch.profiler import ProfilerActivity
        from torch.profiler import profile as profiler

        with profiler(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
            for _ in range(steps):
                step()
        rows = sorted(prof.key_averages(group_by_input_shape=True), key=lambda e: -e.self_cpu_time_total)
        total = sum(e.self_cpu_time_total for e in rows)
        print(f"{total / steps / 1e3:.0f} ms of operator time per step; the largest:")
        for e in rows[:14]:
            shapes = ", ".join(str(list(s)) for s in e.input_shapes[:2] if s)
            print(f"  {e.self_cpu_time_total / steps / 1e3:6.1f} ms  {e.count // steps:4d} calls  {e.key:32s} {shapes}")
        return 0.0
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return steps * batch / (time.perf_counter() - start)


def _spawn(args: argparse.Namespace, fused: bool, reuse: bool, threads: int, channels_last: bool = True
           ) -> subprocess.Popen:
    cmd = [sys.executable, __file__, "--worker", json.dumps(
        {"fused": fused, "reuse": reuse, "threads": threads, "crop": args.crop, "batch": args.batch_size,
         "steps": args.steps, "precision": args.precision, "channels_last": channels_last})]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)


def _images_per_s(procs: list[subprocess.Popen]) -> float:
    total = 0.0
    for p in procs:
        out, _ = p.communicate()
        if p.returncode:
            raise SystemExit(f"a worker failed (exit {p.returncode})")
        total += float(out.strip().splitlines()[-1])
    return total


def main(repeats: int, crop: int, batch_size: int, steps: int, precision: str) -> dict:
    import torch

    from atloc.cpu import cpu_model, cpu_speed_flags

    args = argparse.Namespace(crop=crop, batch_size=batch_size, steps=steps, precision=precision)
    cores = torch.get_num_threads()
    rates: dict[str, list[float]] = {v: [] for v in VARIANTS}
    for r in range(repeats):
        for v in VARIANTS:
            if v == "pair":
                procs = [_spawn(args, True, True, max(1, cores // 2)) for _ in range(2)]
            else:
                procs = [_spawn(args, "fused" in v, "reuse" in v, cores, channels_last="NCHW" not in v)]
            rates[v].append(_images_per_s(procs))
        print(f"round {r + 1}/{repeats}: " + ", ".join(f"{v} {rates[v][-1]:.1f}" for v in VARIANTS), flush=True)
    base = statistics.median(rates["plain"])
    print(f"\n{cpu_model()} ({', '.join(cpu_speed_flags())}), {cores} threads, torch {torch.__version__}; AtLoc "
          f"training steps at {crop}x{crop}, batch {batch_size}, {precision}, medians of {repeats}")
    result = {"cpu": cpu_model(), "threads": cores, "crop": crop, "batch_size": batch_size, "precision": precision,
              "images_per_s": rates, "ratio": {}}
    for v in VARIANTS:
        med = statistics.median(rates[v])
        result["ratio"][v] = med / base
        print(f"  {v:17s} {med:6.1f} images/s  {med / base:.2f}x  (range {min(rates[v]):.1f}-{max(rates[v]):.1f})")
    return result


def cli() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--crop", type=int, default=64)
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--steps", type=int, default=12)
    p.add_argument("--precision", choices=("fp32", "bf16"), default="fp32")
    p.add_argument("--profile", action="store_true", help="print where a step's time goes instead")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        settings = json.loads(a.worker)
        rate = worker(**settings)
        if not settings.get("profile"):
            print(rate)
    elif a.profile:
        import torch

        for label, fused in (("plain", False), ("fused+reuse", True)):
            print(f"\n{label}, {torch.get_num_threads()} threads, {a.crop}x{a.crop}, batch {a.batch_size}, "
                  f"{a.precision}:", flush=True)
            cmd = [sys.executable, __file__, "--worker", json.dumps(
                {"fused": fused, "reuse": fused, "threads": torch.get_num_threads(), "crop": a.crop,
                 "batch": a.batch_size, "steps": a.steps, "precision": a.precision, "profile": True})]
            subprocess.run(cmd, check=True)
    else:
        main(a.repeats, a.crop, a.batch_size, a.steps, a.precision)


if __name__ == "__main__":
    cli()
