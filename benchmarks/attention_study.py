"""Does attention help? AtLoc (paper init), AtLoc (identity init) and AtLoc without attention, over seeds.

Each arm is trained with the demo's recipe and data (``atloc.demo.recipe``,
the embedded street) for ``--epochs`` epochs and ``--seeds`` seeds into
``<out>/<arm>-s<seed>``; finished runs are reused, interrupted ones resumed.
For every run it then measures, through ``explain`` (cached per checkpoint):

- LOOP1+LOOP2 median and mean position and rotation errors (``last.pt``);
- the distractor-saliency ratio (share of gradient x input on cars and
  pedestrians / their share of the image) on LOOP1+LOOP2;
- the feature-distance rise on PROBE_STATIC (a parked camera while cars
  pass; normalised by the run's median training-pair distance);
- errors on frames with and without distractors, and in the dark, glare and
  bright bins of the light changes (``explain.robustness``);
- regression or retrieval (``explain.retrieval``): the 1-NN and k-NN
  training poses in the run's feature space against the regressed pose, and
  how far predictions lie from the training trajectory;
- the attention diagnostics at step 0 and at the end (``metrics.jsonl``).

and reports mean ± std over seeds in ``<out>/study.json`` and
``<out>/study.md`` (the table ``docs/study.md`` holds), with
``<out>/study.png``. Run by hand, not in CI:

    python benchmarks/attention_study.py --out runs/attention-study --seeds 0 1 2 --epochs 15

``--pretrained on`` runs the same study from ImageNet weights where the torch
hub cache has them (these machines cannot download them).
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from atloc.demo.defaults import TEST_SEQUENCES
from atloc.demo.config import DemoConfig
from atloc.demo.run import ensure_scenes, ensure_trained
from atloc.demo.recipe import train_config
from atloc.runs.config import TrainConfig

log = logging.getLogger("attention_study")


@dataclass(frozen=True)
class Arm:
    """One model of the study: a network and how its attention starts."""

    name: str
    model: str
    attention_init: str = "paper"


ARMS = (Arm("atloc-paper", "atloc", "paper"), Arm("atloc-identity", "atloc", "identity"),
        Arm("atloc-basic", "atloc-basic"))


def arm_config(arm: Arm, out: Path, data: Path, seed: int, epochs: int, precision: str, pretrained: str
               ) -> TrainConfig:
    """The demo recipe's TrainConfig for one (arm, seed), into ``<out>/<arm>-s<seed>``."""
    demo = DemoConfig(out=out, data=data, seed=seed, precision=precision, progress=False)
    cfg = train_config(demo, arm.model, epochs=epochs)
    cfg.out = out / f"{arm.name}-s{seed}"
    cfg.attention_init, cfg.pretrained = arm.attention_init, pretrained
    return cfg


def train_all(out: Path, data: Path, seeds: list[int], epochs: int, arms: tuple[Arm, ...] = ARMS,
              precision: str = "auto", pretrained: str = "off") -> list[tuple[Arm, int, Path]]:
    """Train (or reuse) every (arm, seed); returns them with their run folders, seed-major."""
    ensure_scenes(DemoConfig(data=data, indoor=False))
    done, cfgs = [], []
    for seed in seeds:
        for arm in arms:
            cfg = arm_config(arm, out, data, seed, epochs, precision, pretrained)
            log.info("%s seed %d -> %s", arm.name, seed, cfg.out)
            cfgs.append(cfg)
            done.append((arm, seed, cfg.out))
    ensure_trained(cfgs, progress=False)  # two at a time on a CPU (atloc.train.concurrent)
    return done


#: Where each measure is taken (the demo's test traversals, and the probes made for the question).
LIGHT_SEQUENCE = "PROBE_LIGHT"
STATIC_SEQUENCE = "PROBE_STATIC"
#: Frames "without" and "with" distractors on LOOP1+LOOP2 (share of the image they cover), and the light bins
#: of PROBE_LIGHT (exposure); the extremes of ``explain.robustness``'s bins.
FEW_DISTRACTORS, MANY_DISTRACTORS = 0.05, 0.20
DARK_EXPOSURE, BRIGHT_EXPOSURE = 0.8, 1.2


def _median_where(values, errors, lo: float, hi: float) -> tuple[float, int]:
    pick = (values >= lo) & (values < hi)
    return (float(np.median(errors[pick])) if pick.any() else float("nan")), int(pick.sum())


def measure_run(path: Path) -> dict:
    """Every number of the study for one trained run (``last.pt``); explain's caches make a rerun cheap."""
    from atloc.evaluate import evaluate_run
    from atloc.runs import RunDir, open_run
    from explain import distractors, feature_distance, retrieval, robustness

    metrics = evaluate_run(path, sequences=TEST_SEQUENCES, checkpoint="last", workers=0, progress=False)
    o = metrics["overall"]
    run = open_run(path, "last")
    row: dict = {"median_t_m": o["median_t_m"], "mean_t_m": o["mean_t_m"], "median_r_deg": o["median_r_deg"],
                 "mean_r_deg": o["mean_r_deg"], "baseline_median_t_m": o["baseline_median_t_m"]}

    tables = [distractors.sequence_table([run], s) for s in TEST_SEQUENCES]
    label = run.model_name
    ratios = np.concatenate([t[f"ratio_uniform_{label}"].to_numpy() for t in tables])
    row["distractor_saliency_ratio"] = float(np.nanmean(ratios))
    # against the location-matched nulls (this frame's map under other frames' masks; the run's mean map under
    # this frame's mask), with block-bootstrap intervals and the verdict explain.distractors gives
    for seq, table in zip(TEST_SEQUENCES, tables):
        summary = distractors.summarise(table, [label]).iloc[0]
        for null in ("permutation", "mean_map"):
            for part in ("", "_lo", "_hi"):
                row[f"{seq}_ratio_{null}{part}"] = float(summary[f"ratio_{null}{part}"])
        row[f"{seq}_distractor_verdict"] = str(summary["verdict"])
        row[f"{seq}_distractor_frames"] = int(summary["frames"])

    profile = feature_distance.feature_distance_profile([run], STATIC_SEQUENCE)
    row["static_feature_rise"] = float(profile.summary().iloc[0]["mean"])

    frames, _, _ = robustness.frame_table([run], list(TEST_SEQUENCES))
    err = frames[f"t_error_m_{run.model_name}"].to_numpy()
    share = frames["distractor_fraction"].to_numpy()
    row["few_distractors_median_t_m"], row["few_distractors_frames"] = _median_where(share, err, 0, FEW_DISTRACTORS)
    row["many_distractors_median_t_m"], row["many_distractors_frames"] = _median_where(
        share, err, MANY_DISTRACTORS, np.inf)
    light, _, _ = robustness.frame_table([run], [LIGHT_SEQUENCE])
    err, exposure = light[f"t_error_m_{run.model_name}"].to_numpy(), light["exposure"].to_numpy()
    row["light_median_t_m"] = float(np.median(err))
    row["dark_median_t_m"], row["dark_frames"] = _median_where(exposure, err, 0, DARK_EXPOSURE)
    row["bright_median_t_m"], row["bright_frames"] = _median_where(exposure, err, BRIGHT_EXPOSURE, np.inf)

    _, found = retrieval.run_retrieval(run, list(TEST_SEQUENCES))
    r = found["overall"]
    row.update(nn1_median_t_m=r["nn1_median_t_m"], knn_median_t_m=r["knn_median_t_m"], knn_k=r["k"],
               regression_beats_nn1=r["regression_beats_nn1"],
               prediction_to_training_median_m=r["prediction_to_training_median_m"],
               truth_to_training_median_m=r["truth_to_training_median_m"])
    for label, s in found.items():
        if label != "overall":
            alias = label.split(" ")[0]
            row[f"{alias}_regression_median_t_m"] = s["regression_median_t_m"]
            row[f"{alias}_nn1_median_t_m"] = s["nn1_median_t_m"]
            row[f"{alias}_knn_median_t_m"] = s["knn_median_t_m"]

    log_rows = RunDir(path).read_metrics_log()
    start = log_rows[0].get("attention_start") or {}
    end = log_rows[-1].get("attention") or {}
    for name, values in (("start", start), ("end", end)):
        for k in ("row_entropy", "row_max", "branch_ratio"):
            row[f"attention_{name}_{k}"] = values.get(k, float("nan"))
    row.update(images=sum(r["images"] for r in log_rows), train_s=sum(r["epoch_s"] for r in log_rows),
               precision=log_rows[-1]["precision"])
    return row


def init_statistics(run_path: Path, seeds: list[int], frames: int = 64) -> dict[str, dict[str, float]]:
    """The attention at step 0 (no training) on LOOP1 frames (as ``run_path`` normalises them), per init,
    mean over ``seeds``.

    ``imagenet-style`` is the release's init with ImageNet weights as far as it can be had here: the
    attention keeps PyTorch's default Linear init while the encoder is random (kaiming) rather than ImageNet.
    """
    import torch

    from atloc.models import build_model
    from atloc.runs import open_run
    from explain.attention import batch_statistics
    from explain.cache import frame_batches, open_sequence

    run = open_run(run_path, "last")
    ref = open_sequence(run, "LOOP1")
    rows = np.unique(np.linspace(0, len(ref) - 1, frames).round().astype(int))
    images = torch.cat([x for _, _, x in frame_batches(ref, 64, rows)])
    out: dict[str, list[dict]] = {"paper": [], "identity": [], "imagenet-style": []}
    for seed in seeds:
        for name in out:
            torch.manual_seed(seed)
            model = build_model("atloc", pretrained=False, attention_init="identity" if name == "identity" else "paper")
            if name == "imagenet-style":
                for layer in (model.att.g, model.att.theta, model.att.phi, model.att.W):
                    layer.reset_parameters()
            out[name].append(batch_statistics(model, images))
    return {name: {k: float(np.mean([r[k] for r in rs])) for k in rs[0]} for name, rs in out.items()}


#: Columns of the study table: key of ``measure_run`` -> heading, format.
TABLE = {
    "median_t_m": ("LOOP1+2 median t (m)", "{:.2f}"),
    "mean_t_m": ("LOOP1+2 mean t (m)", "{:.2f}"),
    "median_r_deg": ("median R (°)", "{:.1f}"),
    "distractor_saliency_ratio": ("saliency on distractors / their area (uniform null)", "{:.3f}"),
    **{f"{seq}_ratio_{null}": (f"{seq} saliency share / {null.replace('_', '-')} null", "{:.3f}")
       for seq in TEST_SEQUENCES for null in ("permutation", "mean_map")},
    "static_feature_rise": ("PROBE_STATIC feature rise (norm.)", "{:.3f}"),
    "few_distractors_median_t_m": (f"median t, distractors < {FEW_DISTRACTORS:.0%} of the crop (m)", "{:.2f}"),
    "many_distractors_median_t_m": (f"median t, distractors >= {MANY_DISTRACTORS:.0%} of the crop (m)", "{:.2f}"),
    "light_median_t_m": ("PROBE_LIGHT median t (m)", "{:.2f}"),
    "dark_median_t_m": (f"PROBE_LIGHT exposure < {DARK_EXPOSURE} (m)", "{:.2f}"),
    "bright_median_t_m": (f"PROBE_LIGHT exposure >= {BRIGHT_EXPOSURE} (m)", "{:.2f}"),
    "nn1_median_t_m": ("1-NN retrieval median t (m)", "{:.2f}"),
    "knn_median_t_m": ("k-NN retrieval median t (m)", "{:.2f}"),
    "regression_beats_nn1": ("regression beats 1-NN (frames)", "{:.2f}"),
    "prediction_to_training_median_m": ("prediction to training path (m)", "{:.2f}"),
    "attention_start_row_entropy": ("attention entropy at step 0 (nats)", "{:.2f}"),
    "attention_end_row_entropy": ("attention entropy at the end (nats)", "{:.2f}"),
    "attention_start_branch_ratio": ("\\|W(y)\\|/\\|x\\| at step 0", "{:.3f}"),
    "attention_end_branch_ratio": ("\\|W(y)\\|/\\|x\\| at the end", "{:.3f}"),
}


def summarise(rows: list[dict], arms: tuple[Arm, ...]) -> dict[str, dict[str, dict[str, float]]]:
    """Arm -> key -> mean, std (ddof 1), values over seeds."""
    out = {}
    for arm in arms:
        mine = [r for r in rows if r["arm"] == arm.name]
        cell = {}
        for key in TABLE:
            v = np.array([r.get(key, np.nan) for r in mine], dtype=np.float64)
            ok = v[np.isfinite(v)]
            cell[key] = {"mean": float(ok.mean()) if len(ok) else float("nan"),
                         "std": float(ok.std(ddof=1)) if len(ok) > 1 else 0.0, "values": v.tolist()}
        out[arm.name] = cell
    return out


def markdown_table(summary: dict, arms: tuple[Arm, ...]) -> str:
    """The study table (rows: measures, columns: arms), mean ± std over seeds."""
    lines = ["| measure | " + " | ".join(a.name for a in arms) + " |", "|---|" + "---:|" * len(arms)]
    for key, (heading, fmt) in TABLE.items():
        cells = []
        for arm in arms:
            c = summary[arm.name][key]
            cells.append("n/a" if c["mean"] != c["mean"] else f"{fmt.format(c['mean'])} ± {fmt.format(c['std'])}")
        lines.append(f"| {heading} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def verdict_table(rows: list[dict]) -> str:
    """Per run and test sequence: the share against both location-matched nulls, 95% intervals, the verdict."""
    lines = ["| run | sequence | frames | / permutation null [95%] | / mean-map null [95%] | verdict |",
             "|---|---|---:|---|---|---|"]
    for r in rows:
        for seq in TEST_SEQUENCES:
            cells = [f"{r[f'{seq}_ratio_{n}']:.2f} [{r[f'{seq}_ratio_{n}_lo']:.2f}, {r[f'{seq}_ratio_{n}_hi']:.2f}]"
                     for n in ("permutation", "mean_map")]
            lines.append(f"| {r['arm']} s{r['seed']} | {seq} | {r[f'{seq}_distractor_frames']} | {cells[0]} | "
                         f"{cells[1]} | {r[f'{seq}_distractor_verdict']} |")
    return "\n".join(lines)


def plot(path: Path, rows: list[dict], arms: tuple[Arm, ...]) -> None:
    """Per arm: each seed's LOOP1+2 median error, 1-NN retrieval error and saliency ratio (points), mean (bar)."""
    from matplotlib.figure import Figure

    from atloc.fileio import atomic_path

    panels = (("median_t_m", "LOOP1+2 median position error (m)"),
              ("nn1_median_t_m", "1-NN retrieval median error (m)"),
              ("distractor_saliency_ratio", "saliency on distractors / area"),
              ("LOOP1_ratio_permutation", "LOOP1 share / permutation null"),
              ("static_feature_rise", "PROBE_STATIC feature rise"))
    fig = Figure(figsize=(16, 3.6), layout="constrained")
    for ax, (key, title) in zip(fig.subplots(1, len(panels)), panels):
        for i, arm in enumerate(arms):
            v = np.array([r[key] for r in rows if r["arm"] == arm.name], dtype=np.float64)
            ax.bar(i, np.nanmean(v), color=f"C{i}", alpha=0.4)
            ax.scatter(np.full(len(v), i), v, color=f"C{i}", zorder=3)
        ax.set_xticks(range(len(arms)), [a.name for a in arms], fontsize=8)
        ax.set_title(title, fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)


def main(out: Path, data: Path, seeds: list[int], epochs: int, precision: str = "auto", pretrained: str = "off",
         train_only: bool = False) -> dict:
    from atloc.cpu import cpu_model
    from atloc.fileio import write_json_atomic

    runs = train_all(out, data, seeds, epochs, precision=precision, pretrained=pretrained)
    if train_only:
        return {"runs": [str(p) for _, _, p in runs]}
    rows = []
    for arm, seed, path in runs:
        log.info("measuring %s", path)
        rows.append({"arm": arm.name, "seed": seed, "run": str(path), **measure_run(path)})
        r = rows[-1]
        print(f"{arm.name:15s} seed {seed}: median {r['median_t_m']:.2f} m, mean {r['mean_t_m']:.2f} m, 1-NN "
              f"{r['nn1_median_t_m']:.2f} m, saliency ratio {r['distractor_saliency_ratio']:.3f}, static rise "
              f"{r['static_feature_rise']:.3f}", flush=True)
    summary = summarise(rows, ARMS)
    inits = init_statistics(runs[0][2], seeds)
    table = markdown_table(summary, ARMS)
    baseline = rows[0]["baseline_median_t_m"]
    result = {"cpu": cpu_model(), "epochs": epochs, "seeds": seeds, "pretrained": pretrained,
              "images_per_run": rows[0]["images"], "baseline_median_t_m": baseline, "runs": rows,
              "summary": summary, "init_statistics": inits}
    write_json_atomic(out / "study.json", result)
    init_lines = ["| init (step 0, LOOP1 frames) | mean row max | rows > 0.9 | row entropy (nats) | \\|W(y)\\|/\\|x\\| |",
                  "|---|---:|---:|---:|---:|"]
    for name, s in inits.items():
        init_lines.append(f"| {name} | {s['row_max']:.4f} | {s['rows_over_0.9']:.1%} | {s['row_entropy']:.2f} | "
                          f"{s['branch_ratio']:.3f} |")
    verdicts = verdict_table(rows)
    text = (f"{table}\n\n{verdicts}\n\nMean ± std over seeds {seeds}; {epochs} epochs ({rows[0]['images']} images) per run, "
            f"pretrained {pretrained}, {cpu_model()}. Mean-position baseline: median {baseline:.2f} m.\n\n"
            + "\n".join(init_lines) + "\n")
    (out / "study.md").write_text(text)
    plot(out / "study.png", rows, ARMS)
    print("\n" + text)
    print(f"wrote {out / 'study.json'}, {out / 'study.md'} and {out / 'study.png'}")
    return result


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/attention-study"))
    parser.add_argument("--data", type=Path, default=Path("data/embedded"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--epochs", type=int, default=15, help="epochs per run (the demo plans 15 on a 2-core EPYC)")
    parser.add_argument("--precision", default="auto", choices=["auto", "bf16", "fp32"])
    parser.add_argument("--pretrained", default="off", choices=["off", "on", "auto"],
                        help="ImageNet encoder weights (on: required from the torch hub cache)")
    parser.add_argument("--train-only", action="store_true", help="train the runs, measure nothing")
    return parser


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    a = build_parser().parse_args()
    main(a.out, a.data, a.seeds, a.epochs, a.precision, a.pretrained, a.train_only)
