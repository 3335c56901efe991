"""``atloc demo`` itself: the configuration, the plan from measured throughput, training, evaluation, the comparison.

The steps are listed in ``atloc.demo``'s docstring. The explain step is passed
in by the caller (``atloc demo`` passes ``explain.demo.build``), so nothing
under ``atloc`` but the command's dispatcher imports ``explain``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path

from atloc.cpu import cpu_model, cpu_speed_flags
from atloc.data.synth import indoor, street
from atloc.demo.defaults import EXPLAIN_SEQUENCES, MODELS, SALIENCY_SEQUENCES, TARGET_RATIO, TEST_SEQUENCES
from atloc.demo.config import DemoConfig
from atloc.demo.plan import DemoPlan, plan_demo
from atloc.demo.recipe import train_config
from atloc.evaluate import evaluate_run
from atloc.pose_metrics import format_table
from atloc.fileio import write_json_atomic
from atloc.precision import default_device, resolve_precision
from atloc.runs.config import TrainConfig
from atloc.runs.data import open_split
from atloc.runs.run_dir import RunDir
from atloc.train.concurrent import runs_at_once, split_threads, train_runs
from atloc.train import throughput

log = logging.getLogger(__name__)


def ensure_scenes(cfg: DemoConfig) -> None:
    for name, module, wanted in (("street", street, True), ("indoor", indoor, cfg.indoor)):
        if wanted and not (cfg.data / name / "atloc_dataset.json").is_file():
            t0 = time.perf_counter()
            module.main(out=cfg.data, scene=name, seed=cfg.seed)
            log.info("generated the %s scene in %.0f s", name, time.perf_counter() - t0)


def _trained(run: RunDir) -> TrainConfig | None:
    """The config of a run whose training finished (its last epoch is logged), else None."""
    if not (run.config.is_file() and run.last.is_file()):
        return None
    cfg = TrainConfig.load(run.config)
    rows = run.read_metrics_log()
    return cfg if rows and (rows[-1]["epoch"] >= cfg.optim.epochs or "stopped" in rows[-1]) else None


def pending(cfg: TrainConfig) -> TrainConfig | None:
    """What is left to train of ``cfg``: None when its run finished, its own configuration resumed when it was
    interrupted, else ``cfg`` itself (the demo and the studies reuse finished runs)."""
    run = RunDir(cfg.out)
    if _trained(run) is not None:
        log.info("%s: already trained", run.path)
        return None
    if run.last.is_file():
        cfg = TrainConfig.load(run.config)
        cfg.resume = True
    return cfg


def ensure_trained(cfgs: list[TrainConfig], progress: bool = True, processes: int | None = None) -> int:
    """Train what is left of each config (``pending``), ``processes`` at once (default: several on a CPU,
    ``atloc.train.concurrent``). Returns how many runs trained at once (0: nothing was left to train)."""
    todo = [c for c in map(pending, cfgs) if c is not None]
    return train_runs(todo, progress, processes) if todo else 0


def make_plan(cfg: DemoConfig, elapsed_s: float) -> DemoPlan:
    """Measure this machine's throughput with the recipe's model and batch, and plan the epochs from it.

    With ``--explain auto`` the explain outputs are planned in when the plan
    still fits the budget with them, else left for afterwards (said in the plan).
    """
    t0 = time.perf_counter()
    probe = train_config(cfg, "atloc", epochs=1)
    device = default_device()
    precision = resolve_precision(cfg.precision, device)
    frames = len(open_split(probe.data, "train", require_images=False))
    test_frames = len(open_split(probe.data, "test", TEST_SEQUENCES, require_images=False))
    # one model on every thread, and (on a CPU) one on its share of them: the two models train at the same time
    # only where that trains more images per second in all (it does on two AVX2 cores; docs/demo.md)
    ips = throughput.measure_train_throughput("atloc", cfg.crop_size, cfg.batch_size, precision, device)
    at_once = runs_at_once(device.type, most=len(MODELS))
    if at_once > 1:
        shared = throughput.measure_train_throughput("atloc", cfg.crop_size, cfg.batch_size, precision, device,
                                          threads=split_threads(at_once))
        if at_once * shared > ips:
            ips = shared
        else:
            at_once = 1
    per_epoch = frames // cfg.batch_size * cfg.batch_size  # whole batches (drop_last)
    elapsed = elapsed_s + time.perf_counter() - t0
    common = dict(epochs=cfg.epochs, max_images=cfg.max_images, max_minutes=cfg.max_minutes, at_once=at_once)
    plain = plan_demo(ips, per_epoch, elapsed, test_frames, cpu_model(), precision, **common)
    if cfg.explain == "off":
        return plain
    explain_frames = frames + len(open_split(probe.data, "test", EXPLAIN_SEQUENCES, require_images=False))
    saliency_frames = len(open_split(probe.data, "test", SALIENCY_SEQUENCES, require_images=False))
    full = plan_demo(ips, per_epoch, elapsed, test_frames, cpu_model(), precision, explain_frames=explain_frames,
                     saliency_frames=saliency_frames, **common)
    if cfg.explain == "on" or (full.total_s <= full.budget_s and full.reaches_target >= plain.reaches_target):
        return full
    plain.notes.append(f"the explain outputs (about {full.explain_s / 60:.1f} min more) do not fit as well: "
                       f"build them afterwards with `atloc explain demo --out {cfg.out}` (and the 3D "
                       f"recordings with `atloc view rerun {cfg.out}/atloc`)")
    return plain


def main(cfg: DemoConfig, build_explain: Callable[[Path, bool], dict[str, list[Path]]] | None = None) -> dict:
    """Run the demo; returns the comparison written to ``<out>/comparison.json``.

    ``build_explain(out, progress)``: builds the explain outputs of the runs in
    ``out`` and returns what it wrote by analysis (``explain.demo.build``).
    """
    cfg.validate()
    start = time.perf_counter()
    timings: dict[str, float] = {}
    ensure_scenes(cfg)
    timings["scenes_s"] = time.perf_counter() - start
    runs = {model: RunDir(cfg.out / model) for model in MODELS}
    plan = None
    if not all(_trained(r) for r in runs.values()):
        plan = make_plan(cfg, timings["scenes_s"])
        print(plan.summary(), flush=True)
        timings["plan_s"] = time.perf_counter() - start - timings["scenes_s"]
    t0 = time.perf_counter()
    if plan is not None:
        timings["trained_at_once"] = ensure_trained(
            [train_config(cfg, model, epochs=plan.epochs, precision=plan.precision) for model in MODELS], cfg.progress,
            processes=plan.at_once)
    timings["train_s"] = time.perf_counter() - t0
    results, trained = {}, {}
    for model, run in runs.items():
        t0 = time.perf_counter()
        results[model] = evaluate_run(run.path, sequences=TEST_SEQUENCES, checkpoint="last", workers=0,
                                      progress=cfg.progress)
        timings[f"{model}_eval_s"] = time.perf_counter() - t0
        trained[model] = _what_trained(run)
    built: dict[str, list[Path]] = {}
    if build_explain is not None and cfg.explain != "off" and (plan is None or plan.explain_s or cfg.explain == "on"):
        t0 = time.perf_counter()
        built = build_explain(cfg.out, cfg.progress)
        timings["explain_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - start

    atloc_m, basic_m = results["atloc"]["overall"], results["atloc-basic"]["overall"]
    ratio = atloc_m["median_t_m"] / atloc_m["baseline_median_t_m"]
    comparison = {
        "models": {name: r["overall"] for name, r in results.items()},
        "sequences": {name: r["sequences"] for name, r in results.items()},
        "atloc_over_baseline": ratio,
        "target_ratio": TARGET_RATIO,
        "localises": ratio <= TARGET_RATIO,
        "cpu": cpu_model(),
        "cpu_flags": cpu_speed_flags(),
        "plan": plan.to_dict() if plan is not None else None,
        "trained": trained,
        "timings_s": timings,
        "settings": {k: str(v) for k, v in vars(cfg).items()},
        "explain": {k: [str(p) for p in v] for k, v in built.items()},
    }
    write_json_atomic(cfg.out / "comparison.json", comparison)

    for name, r in results.items():
        print(format_table(r, f"\n{name} on LOOP1/LOOP2 (embedded street)"))
    met = "met" if ratio <= TARGET_RATIO else "NOT met"
    print(f"\nAtLoc median position error {atloc_m['median_t_m']:.2f} m vs {basic_m['median_t_m']:.2f} m without "
          f"attention; always predicting the training mean gives {atloc_m['baseline_median_t_m']:.2f} m "
          f"(AtLoc/baseline = {ratio:.2f}, target <= {TARGET_RATIO}: {met})")
    t = trained["atloc"]
    print(f"each model trained {t['images']} images ({t['epochs']} epoch{'s' if t['epochs'] != 1 else ''}, "
          f"{t['precision']}, "
          f"{t['images_per_s']:.0f} images/s) on {cpu_model()}; the demo took {timings['total_s'] / 60:.1f} min")
    print(f"runs in {cfg.out}/atloc and {cfg.out}/atloc-basic; look at {cfg.out}/atloc/trajectory_*.png and "
          f"{cfg.out}/comparison.json; re-evaluate with: atloc eval {cfg.out}/atloc --seq LOOP1 LOOP2")
    if built:
        print("explain outputs (open the PNGs; CSVs hold the numbers behind them):")
        for name, paths in built.items():
            print(f"  {name}: " + ", ".join(str(p) for p in paths))
    elif cfg.explain != "off":
        print(f"explain outputs not built; build them with: atloc explain demo --out {cfg.out}, and the 3D "
              f"recordings with: atloc view rerun {cfg.out}/atloc")
    return comparison


def _what_trained(run: RunDir) -> dict:
    """Epochs, images, precision and mean images/s of a finished run, from its metrics log."""
    rows = run.read_metrics_log()
    known = all("images" in r for r in rows)  # runs of older versions did not log it
    return {"epochs": len(rows), "images": sum(r["images"] for r in rows) if known else None,
            "precision": rows[-1].get("precision") if rows else None,
            "images_per_s": sum(r["images_per_s"] for r in rows) / max(1, len(rows)),
            "train_s": sum(r["epoch_s"] for r in rows)}
