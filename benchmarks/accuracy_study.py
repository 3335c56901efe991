"""Accuracy study: the demo's recipe at several training budgets, models and seeds, on the embedded street.

Each (model, epochs, seed) is trained with the demo's recipe
(``atloc.demo.recipe``) into ``<out>/<model>-e<epochs>-s<seed>``, evaluated
on the test traversals LOOP1 and LOOP2 from ``last.pt``, and reported as
its median position error over the mean-position baseline's: the curve
behind the demo's plan (``docs/demo.md``). Finished runs are reused, so the
study can be interrupted and continued. Writes ``study.json`` and
``study.png`` (ratio against images trained per model) into ``--out``. Runs are
trained two at a time on a CPU (``atloc.train.concurrent``). Run by hand, not
in CI:

    python benchmarks/accuracy_study.py --epochs 3 5 7 10 --seeds 0 1 --out runs/study
    python benchmarks/accuracy_study.py --models atloc atloc:paper --epochs 6 8 --seeds 0 1 2
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from atloc.demo.defaults import MODELS, TARGET_RATIO, TEST_SEQUENCES
from atloc.demo.config import DemoConfig
from atloc.demo.run import ensure_scenes, ensure_trained
from atloc.demo.recipe import train_config
from atloc.evaluate import evaluate_run
from atloc.fileio import atomic_path, write_json_atomic
from atloc.runs import RunDir


def main(out: Path, data: Path, epochs: list[int], seeds: list[int], models: list[str],
         precision: str = "auto") -> dict:
    from atloc.cpu import cpu_model

    ensure_scenes(DemoConfig(data=data, indoor=False))
    rows, cfgs = [], {}
    for e in epochs:
        for seed in seeds:
            for model in models:
                demo = DemoConfig(out=out, data=data, seed=seed, precision=precision, progress=False)
                name, _, init = model.partition(":")
                cfg = train_config(demo, name, epochs=e)
                if init:  # else the recipe's
                    cfg.attention_init = init
                cfg.out = out / f"{model.replace(':', '-')}-e{e}-s{seed}"
                cfgs[(e, seed, model)] = cfg
    ensure_trained(list(cfgs.values()), progress=False)  # two at a time on a CPU (atloc.train.concurrent)
    for e in epochs:
        for seed in seeds:
            for model in models:
                run = RunDir(cfgs[(e, seed, model)].out)
                log_rows = run.read_metrics_log()
                metrics = evaluate_run(run.path, sequences=TEST_SEQUENCES, checkpoint="last", workers=0,
                                       progress=False)
                o = metrics["overall"]
                row = {"model": model, "epochs": e, "seed": seed, "images": sum(r["images"] for r in log_rows),
                       "train_s": sum(r["epoch_s"] for r in log_rows), "precision": log_rows[-1]["precision"],
                       "ratio": o["median_t_m"] / o["baseline_median_t_m"], "overall": o,
                       "sequences": {s["alias"] or name: s for name, s in metrics["sequences"].items()}}
                rows.append(row)
                print(f"{model:12s} {e:3d} epochs ({row['images']} images) seed {seed}: median {o['median_t_m']:.2f} m "
                      f"{o['median_r_deg']:.1f}°, mean {o['mean_t_m']:.2f} m; /baseline {row['ratio']:.3f}",
                      flush=True)

    print(f"\nLOOP1+LOOP2 of the embedded street, {cpu_model()}; median position error / mean-position baseline "
          f"(mean ± std over seeds {seeds})")
    summary = {}
    for model in models:
        for e in epochs:
            r = [x for x in rows if x["model"] == model and x["epochs"] == e]
            ratios = np.array([x["ratio"] for x in r])
            cell = {"images": r[0]["images"], "ratio_mean": float(ratios.mean()),
                    "ratio_std": float(ratios.std(ddof=1)) if len(ratios) > 1 else 0.0, "ratios": ratios.tolist(),
                    "median_t_m": [x["overall"]["median_t_m"] for x in r]}
            summary[f"{model}/{e}"] = cell
            print(f"{model:12s} {e:3d} epochs {cell['images']:6d} images: {cell['ratio_mean']:.3f} ± "
                  f"{cell['ratio_std']:.3f}  ({', '.join(f'{v:.3f}' for v in ratios)})")
    baseline = rows[0]["overall"]["baseline_median_t_m"]
    print(f"mean-position baseline: median {baseline:.2f} m; target ratio <= {TARGET_RATIO}")
    result = {"epochs": epochs, "seeds": seeds, "models": models, "cpu": cpu_model(), "runs": rows,
              "summary": summary, "baseline_median_t_m": baseline}
    write_json_atomic(out / "study.json", result)
    _plot(out / "study.png", summary, models, epochs)
    return result


def model_spec(text: str) -> str:
    """``MODEL`` or ``MODEL:INIT`` (an attention init of ``atloc.models.ATTENTION_INITS``), checked."""
    from atloc.models import ATTENTION_INITS, ATTENTION_MODELS

    name, _, init = text.partition(":")
    if name not in MODELS or (init and (init not in ATTENTION_INITS or name not in ATTENTION_MODELS)):
        raise argparse.ArgumentTypeError(f"{text!r}: expected one of {', '.join(MODELS)}, optionally "
                                         f"{'/'.join(ATTENTION_MODELS)}:INIT with INIT in {', '.join(ATTENTION_INITS)}")
    return text


def _plot(path: Path, summary: dict, models: list[str], epochs: list[int]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=110)
    for model in models:
        cells = [summary[f"{model}/{e}"] for e in epochs]
        x = [c["images"] for c in cells]
        ax.errorbar(x, [c["ratio_mean"] for c in cells], yerr=[c["ratio_std"] for c in cells], marker="o",
                    capsize=3, label=model)
    ax.axhline(TARGET_RATIO, color="k", ls="--", lw=1, label=f"target {TARGET_RATIO}")
    ax.set_xlabel("images trained per model")
    ax.set_ylabel("median position error / mean-position baseline")
    ax.set_title("demo recipe, LOOP1+LOOP2 of the embedded street")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/study"))
    parser.add_argument("--data", type=Path, default=Path("data/embedded"))
    parser.add_argument("--epochs", type=int, nargs="+", default=[3, 5, 7, 10])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--models", nargs="+", default=list(MODELS), type=model_spec,
                        help="the demo's models (AtLoc with the recipe's attention init); MODEL:INIT trains MODEL "
                             "with --attention-init INIT (e.g. atloc:paper)")
    parser.add_argument("--precision", default="auto", choices=["auto", "bf16", "fp32"])
    args = parser.parse_args()
    main(args.out, args.data, args.epochs, args.seeds, args.models, args.precision)
