"""Accuracy study: atloc vs atloc-basic over several seeds on the embedded street scene.

Each (model, seed) is trained with the demo's recipe for ``--epochs`` epochs, evaluated on the test traversals LOOP1 and LOOP2 (more
distractors, other light than training), and the medians are summarised as
mean ± std over seeds. Finished runs are reused, so the study can be
interrupted and continued. Run by hand, not in CI (about 10 s per epoch per
model on 2 cores):

    python benchmarks/accuracy_study.py --epochs 40 --seeds 0 1 2 --out runs/study
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from atloc.demo import MODELS, TEST_SEQUENCES, DemoConfig, ensure_scenes
from atloc.demo.recipe import train_config
from atloc.evaluate import evaluate_run
from atloc.fileio import write_json_atomic
from atloc.runs import RunDir


def main(out: Path, data: Path, epochs: int, seeds: list[int]) -> dict:
    from atloc.train.loop import train

    ensure_scenes(DemoConfig(data=data, indoor=False))
    rows = []
    for seed in seeds:
        for model in MODELS:
            cfg = train_config(DemoConfig(out=out / f"seed{seed}", data=data, seed=seed, progress=False), model,
                               epochs=epochs)
            run = RunDir(cfg.out)
            log_rows = run.read_metrics_log()
            if not (log_rows and log_rows[-1]["epoch"] >= epochs):
                cfg.resume = run.last.is_file()
                train(cfg)
            metrics = evaluate_run(run.path, sequences=TEST_SEQUENCES, checkpoint="last", progress=False)
            rows.append({"model": model, "seed": seed, "overall": metrics["overall"],
                         "sequences": {s["alias"] or name: s for name, s in metrics["sequences"].items()}})
            o = metrics["overall"]
            print(f"{model:12s} seed {seed}: median {o['median_t_m']:.2f} m {o['median_r_deg']:.2f}°  "
                  f"mean {o['mean_t_m']:.2f} m {o['mean_r_deg']:.2f}°", flush=True)

    summary = {}
    print(f"\n{epochs} epochs, seeds {seeds}, LOOP1+LOOP2 of the embedded street (mean ± std over seeds)")
    print(f"{'model':12s} {'median t (m)':>16s} {'median r (°)':>16s} {'mean t (m)':>16s} {'mean r (°)':>16s}")
    for model in MODELS:
        mine = [r["overall"] for r in rows if r["model"] == model]
        cell = {}
        for key in ("median_t_m", "median_r_deg", "mean_t_m", "mean_r_deg"):
            v = np.array([m[key] for m in mine])
            cell[key] = {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
                         "values": v.tolist()}
        summary[model] = cell
        print(f"{model:12s} " + " ".join(f"{cell[k]['mean']:8.2f} ± {cell[k]['std']:5.2f}"
                                         for k in ("median_t_m", "median_r_deg", "mean_t_m", "mean_r_deg")))
    baseline = rows[0]["overall"]["baseline_median_t_m"]
    print(f"mean-position baseline: median {baseline:.2f} m")
    result = {"epochs": epochs, "seeds": seeds, "runs": rows, "summary": summary, "baseline_median_t_m": baseline}
    write_json_atomic(out / "study.json", result)
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/study"))
    parser.add_argument("--data", type=Path, default=Path("data/embedded"))
    parser.add_argument("--epochs", type=int, default=40)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    main(args.out, args.data, args.epochs, args.seeds)
