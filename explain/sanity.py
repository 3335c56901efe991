"""Sanity checks of saliency maps: does a map depend on what the model learnt? (Adebayo et al., NeurIPS 2018)

For each method and target, over the frames of one sequence, the trained
model's map is compared with the maps of:

- **model-parameter randomisation** (``explain.randomise``): the network with
  its stages re-initialised as its own init does (seeded), *cascading* from
  the pose heads down to conv1 (the last step is a fully random network), and
  with ``--modes cascade independent`` also *independently* one stage at a
  time (twice the maps; the verdict reads only the cascade);
- **data randomisation**: a model trained on the same frames with their poses
  shuffled among them (``atloc train --permute-poses SEED``), when present;
- **references**: a second model trained alike with another seed (how alike
  two trained maps are: the similarity a map that depends on learning can
  keep), and the **input-alone map** (|normalised input| maximised over the
  colour channels: what gradient x input gives for a constant gradient, no
  model at all).

Similarity per frame (``explain.similarity``): Spearman rank correlation of
absolute maps (and of signed maps for methods with a sign), SSIM and HOG
correlation. The verdict (Spearman of absolute maps, intervals from
``explain.intervals`` over frames in time order): ``passes`` only when the
map is farther from its fully randomised counterpart than the two trained
seeds are from each other (the interval of the per-frame difference lies
above 0), no closer to the input-alone map than the randomised model's map
is (that difference's interval does not lie above 0), and, with the
permuted-pose model present, farther from its map than the seeds are from
each other; otherwise ``fails`` with the reason; a sequence too short for an
honest interval says so instead.

``--train-controls`` trains the second seed and the permuted-pose model from
the run's own config (so at its scale: the demo's for a demo run) into
``RUN/explain/sanity/controls/``, where later calls find them.

    atloc explain sanity --run demo/atloc --seq LOOP1 --method gradxinput saliency --target t_norm
"""

from __future__ import annotations

import argparse
import json
import logging
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from tqdm import tqdm

from atloc.command import (
    OneLineErrorParser,
    add_progress_argument,
    add_run_arguments,
    exit_process,
    non_negative_int,
    positive_int,
    run_cli,
)
from atloc.errors import AtLocError
from atloc.fileio import atomic_path, write_json_atomic
from atloc.runs import Run, open_run
from atloc.runs.config import TrainConfig
from explain.cache import SequenceRef, check_frames, open_sequence, split_sequences
from explain.controls import Maps, fully_random, input_maps, model_maps, variant_name
from explain.intervals import TOO_SHORT, Interval, mean_interval
from explain.randomise import MODES, Randomisation, model_stages, randomisations
from explain.render import Display, render_saliency
from explain.saliency import (CHEAP_METHODS, DEFAULT_TARGET, METHODS, SIGNED_METHODS, TARGETS, MethodOptions,
                              check_choice)
from explain.similarity import MapFeatures, compare_features, map_features

log = logging.getLogger(__name__)

PASSES, FAILS = "passes", "fails"
#: The measure the verdict reads (Adebayo et al.'s first): Spearman rank correlation of the absolute maps.
VERDICT_MEASURE = "spearman"
#: Where ``--train-controls`` puts the control runs, under the run's folder, and their names.
CONTROLS = Path("explain") / "sanity" / "controls"
SEED_CONTROL, PERMUTED_CONTROL = "seed-{seed}", "permuted-poses"
#: The randomisations made by default: the cascade, which the verdict reads (its last step is the network that
#: learnt nothing); ``--modes cascade independent`` adds one stage at a time, doubling the maps to make.
DEFAULT_MODES = ("cascade",)


def check_modes(modes: tuple[str, ...] | list[str] | None) -> tuple[str, ...]:
    """The randomisation modes asked for, in ``MODES`` order (default: the cascade), or a one-line error."""
    chosen = tuple(modes or DEFAULT_MODES)
    unknown = [m for m in chosen if m not in MODES]
    if unknown or not chosen:
        raise AtLocError(f"randomisation mode {unknown[0] if unknown else chosen!r}: must be one or more of "
                         f"{', '.join(MODES)}")
    return tuple(m for m in MODES if m in chosen)


def interval_row(values: np.ndarray) -> dict:
    """mean, lo, hi and the interval's words for one per-frame series in time order."""
    iv = mean_interval(np.asarray(values, np.float64))
    return {"mean": iv.estimate, "lo": iv.lo, "hi": iv.hi, "interval": iv.method, "reason": iv.reason}


@dataclass(frozen=True)
class Verdict:
    """``passes`` / ``fails`` / ``too short`` and why, in words a user reads."""

    verdict: str
    reason: str


def decide(trained_vs_random: np.ndarray, seeds: np.ndarray | None, trained_vs_input: np.ndarray,
           random_vs_input: np.ndarray, trained_vs_permuted: np.ndarray | None = None) -> tuple[Verdict, dict]:
    """The verdict from per-frame similarities (N,) in time order (module docstring); also the intervals it read.

    seeds: trained map vs the second seed's (None: no second seed, which fails: nothing to compare with).
    """
    intervals: dict[str, Interval] = {}
    if seeds is None:
        return Verdict(FAILS, "no second trained seed to compare with (train the controls: "
                              "--train-controls, or name one with --seed-run)"), intervals
    intervals["seeds_minus_random"] = mean_interval(seeds - trained_vs_random)
    intervals["input_trained_minus_random"] = mean_interval(trained_vs_input - random_vs_input)
    if trained_vs_permuted is not None:
        intervals["seeds_minus_permuted"] = mean_interval(seeds - trained_vs_permuted)
    short = [iv for iv in intervals.values() if not (math.isfinite(iv.lo) and math.isfinite(iv.hi))]
    if short:
        return Verdict(TOO_SHORT, short[0].reason or "no interval could be computed"), intervals
    reasons = []
    d = intervals["seeds_minus_random"]
    if not d.lo > 0:
        reasons.append(f"the map is no farther from the fully randomised model's than two trained seeds are from "
                       f"each other (seeds minus random {d.estimate:+.3f} [{d.lo:+.3f}, {d.hi:+.3f}])")
    d = intervals["input_trained_minus_random"]
    if d.lo > 0:
        reasons.append(f"the map is closer to the input alone than the randomised model's map is "
                       f"({d.estimate:+.3f} [{d.lo:+.3f}, {d.hi:+.3f}])")
    if "seeds_minus_permuted" in intervals:
        d = intervals["seeds_minus_permuted"]
        if not d.lo > 0:
            reasons.append(f"the map is no farther from the permuted-pose model's than two trained seeds are from "
                           f"each other ({d.estimate:+.3f} [{d.lo:+.3f}, {d.hi:+.3f}])")
    if reasons:
        return Verdict(FAILS, "; ".join(reasons)), intervals
    return Verdict(PASSES, "farther from the randomised model's map than the seeds are from each other, and no "
                           "closer to the input alone than the randomised map"), intervals


# ---------------------------------------------------------------- controls


def control_dir(run: Run, name: str) -> Path:
    return run.dir.path / CONTROLS / name


def control_configs(run: Run) -> dict[str, TrainConfig]:
    """The configs of the controls: the run's own with the next seed, and with its training poses permuted."""
    cfg = TrainConfig.load(run.dir.config)
    seed = cfg.seed + 1
    return {SEED_CONTROL.format(seed=seed): replace(cfg, seed=seed, resume=False,
                                                    out=control_dir(run, SEED_CONTROL.format(seed=seed))),
            PERMUTED_CONTROL: replace(cfg, data=replace(cfg.data, permute_poses=cfg.seed), resume=False,
                                      out=control_dir(run, PERMUTED_CONTROL))}


def find_control(run: Run, name: str) -> Path | None:
    """The control run ``name`` under the run's folder, if trained (it has a last checkpoint)."""
    path = control_dir(run, name)
    return path if (path / "checkpoints" / "last.pt").is_file() else None


def train_missing_controls(run: Run, progress: bool = True) -> list[Path]:
    """Train the controls that are missing (two at once where the machine allows); returns their folders."""
    from atloc.train.concurrent import train_runs

    todo = [cfg for name, cfg in control_configs(run).items() if find_control(run, name) is None]
    for cfg in todo:
        cfg.out.parent.mkdir(parents=True, exist_ok=True)
    if todo:
        print(f"training {len(todo)} control run(s) with the run's config: {', '.join(str(c.out) for c in todo)}")
        train_runs(todo, progress=progress)
    return [Path(c.out) for c in control_configs(run).values()]


def control_run(run: Run, given: Path | None, name: str, checkpoint: str, root: Path | None) -> Run | None:
    """The control given on the command line, else the one trained under the run's folder, else None."""
    path = given if given is not None else find_control(run, name)
    if path is None:
        return None
    other = open_run(path, checkpoint if given is not None else "last", root)
    if other.model_name != run.model_name or other.config.data.crop_size != run.config.data.crop_size:
        raise AtLocError(f"{path}: a {other.model_name} run at {other.config.data.crop_size} px; the control of "
                         f"{run.dir.path} must be a {run.model_name} at {run.config.data.crop_size} px")
    return other


# ---------------------------------------------------------------- the check


def sanity_table(ref: SequenceRef, method: str, target: str, rows: np.ndarray, seed_ref: SequenceRef | None,
                 permuted_ref: SequenceRef | None, seed: int = 0, options: MethodOptions = MethodOptions(),
                 batch_size: int = 16, overwrite: bool = False, progress: bool = False,
                 modes: tuple[str, ...] = DEFAULT_MODES) -> tuple[pd.DataFrame, dict[str, Maps]]:
    """Per frame and comparison, every similarity measure (long format), and the maps compared (by variant).
    ``modes``: the randomisations made, cascading and/or independent (the verdict reads the cascade's last)."""
    model = ref.run.model
    stages = model_stages(model)
    steps = [r for r in randomisations(model, seed) if r.mode in check_modes(modes)]
    bar = tqdm(total=len(steps) + 1 + (seed_ref is not None) + (permuted_ref is not None), disable=not progress,
               desc=f"sanity {method} {target} {ref.label}", unit="model", leave=False)
    maps: dict[str, Maps] = {"trained": model_maps(ref, method, target, rows, None, options, batch_size, overwrite)}
    bar.update()
    heads_alone = Randomisation("cascade", 1, seed)
    for r in steps:
        if r.mode == "independent" and r.depth == 1 and variant_name(heads_alone) in maps:
            maps[variant_name(r)] = maps[variant_name(heads_alone)]  # heads alone is the cascade's first step
        else:
            maps[variant_name(r)] = model_maps(ref, method, target, rows, r, options, batch_size, overwrite)
        bar.update()
    for name, other in (("seed", seed_ref), ("permuted", permuted_ref)):
        if other is not None:
            maps[name] = model_maps(other, method, target, rows, None, options, batch_size, overwrite)
            bar.update()
    bar.close()
    maps["input"] = input_maps(ref, rows)
    full = variant_name(fully_random(model, seed))
    pairs = {variant_name(r): ("trained", variant_name(r), r.mode, r.depth, r.label(stages)) for r in steps}
    pairs.update({"input": ("trained", "input", "reference", 0, "trained vs input alone"),
                  "random_vs_input": (full, "input", "reference", 0, "fully random vs input alone")})
    if seed_ref is not None:
        pairs["seed"] = ("trained", "seed", "reference", 0, "two trained seeds")
    if permuted_ref is not None:
        pairs["permuted"] = ("trained", "permuted", "data", 0, "trained on permuted poses")
    # ranks and HOG made once a variant; kept only for the maps compared more than once
    kept = {"trained", "input", full}
    features: dict[str, MapFeatures] = {}

    def features_of(name: str) -> MapFeatures:
        made = features.get(name) or map_features(maps[name].absolute, maps[name].signed)
        if name in kept:
            features[name] = made
        return made

    parts = []
    for name, (a, b, mode, depth, label) in pairs.items():
        for measure, values in compare_features(features_of(a), features_of(b)).items():
            parts.append(pd.DataFrame({"sequence": ref.label, "method": method, "target": target, "frame": rows,
                                       "comparison": name, "mode": mode, "depth": depth, "label": label,
                                       "measure": measure, "similarity": values}))
    return pd.concat(parts, ignore_index=True), maps


def summarise(table: pd.DataFrame, stages: list[str], seed: int) -> dict:
    """Mean similarity per comparison and measure with its interval, and the verdict (``decide``)."""
    rows = []
    for (name, measure), part in table.groupby(["comparison", "measure"], sort=False):
        first = part.iloc[0]
        rows.append({"comparison": name, "mode": first["mode"], "depth": int(first["depth"]), "label": first["label"],
                     "measure": measure, **interval_row(part.sort_values("frame")["similarity"].to_numpy())})

    def series(name: str) -> np.ndarray | None:
        part = table[(table["comparison"] == name) & (table["measure"] == VERDICT_MEASURE)]
        return part.sort_values("frame")["similarity"].to_numpy(np.float64) if len(part) else None

    full = variant_name(Randomisation("cascade", len(stages), seed))
    verdict, intervals = decide(series(full), series("seed"), series("input"), series("random_vs_input"),
                                series("permuted"))
    return {"verdict": verdict.verdict, "reason": verdict.reason, "measure": VERDICT_MEASURE,
            "tests": {k: asdict(v) for k, v in intervals.items()}, "similarities": rows}


# ---------------------------------------------------------------- figures


def sanity_figure(summary: dict, stages: list[str], title: str = "") -> Figure:
    """Adebayo et al.'s figure: similarity to the trained map against the stages randomised (left: cascading,
    right, when made: one stage alone), each measure with its interval, and the references as horizontal lines."""
    rows = pd.DataFrame(summary["similarities"])
    modes = [m for m in MODES if (rows["mode"] == m).any()] or list(DEFAULT_MODES)
    fig = Figure(figsize=(6 * len(modes), 4.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(modes), sharey=True))
    measures = list(dict.fromkeys(rows["measure"]))
    for ax, mode in zip(axes, modes):
        part = rows[rows["mode"] == mode]
        for k, measure in enumerate(measures):
            m = part[part["measure"] == measure].sort_values("depth")
            if not len(m):
                continue
            x = m["depth"].to_numpy()
            mid = m["mean"].to_numpy(np.float64)
            err = np.abs(np.vstack([mid - m["lo"].to_numpy(np.float64), m["hi"].to_numpy(np.float64) - mid]))
            ax.errorbar(x, mid, yerr=np.nan_to_num(err), marker="o", capsize=3, color=f"C{k}", label=measure)
        for ref, style in (("seed", "--"), ("input", ":"), ("permuted", "-.")):
            m = rows[(rows["comparison"] == ref) & (rows["measure"] == VERDICT_MEASURE)]
            if len(m):
                ax.axhline(float(m["mean"].iloc[0]), color="k", ls=style, lw=1,
                           label=f"{m['label'].iloc[0]} ({VERDICT_MEASURE})")
        ax.axhline(0, color="grey", lw=0.5)
        ticks = np.arange(1, len(stages) + 1)
        ax.set_xticks(ticks, [("+" if mode == "cascade" and i else "") + s for i, s in enumerate(stages)],
                      rotation=30)
        ax.set_xlabel("stages randomised, from the output down" if mode == "cascade" else "stage randomised alone")
        ax.set_title("cascading randomisation" if mode == "cascade" else "independent randomisation")
    axes[0].set_ylabel("similarity to the trained model's map")
    axes[-1].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"{title}: {summary['verdict']}" if title else summary["verdict"])
    return fig


def example_maps(images: np.ndarray, maps: dict[str, Maps], columns: list[tuple[str, str]], picks: list[int],
                 display: Display = Display(size=128)) -> np.ndarray:
    """A grid of drawn maps: a row per picked frame (positions in ``images``), a column per (variant, title).

    images (N, S, S, 3) uint8; returns one uint8 RGB image with the titles written above the columns.
    """
    tile = display.size
    cells = []
    for i in picks:
        row = [cv2.resize(images[i], (tile, tile), interpolation=cv2.INTER_AREA)]
        row += [render_saliency(images[i:i + 1], maps[name].absolute[i:i + 1], display)[0] for name, _ in columns]
        cells.append(np.concatenate(row, axis=1))
    grid = np.concatenate(cells, axis=0)
    header = np.full((22, grid.shape[1], 3), 255, np.uint8)
    for k, text in enumerate(["crop"] + [t for _, t in columns]):
        cv2.putText(header, text[:18], (k * tile + 3, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([header, grid], axis=0)


# ---------------------------------------------------------------- reading back


def summary_path(run_dir: Path, stem: str, method: str, target: str) -> Path:
    return Path(run_dir) / "explain" / "sanity" / stem / f"summary_{method}_{target}.json"


def read_verdict(run: Run, seq: str, method: str, target: str | None) -> dict | None:
    """The sanity verdict written for this run's checkpoint, sequence, method and target, or None if none was.

    Returns {"verdict", "reason", "sequence"}: what the app's Frames view shows beside a map.
    """
    target = check_choice(method, target)
    ref = open_sequence(run, seq)
    path = summary_path(run.dir.path, ref.stem, method, target)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if data.get("checkpoint_digest") != run.digest:
        return None  # written for another checkpoint of the run
    return {"verdict": data["verdict"], "reason": data["reason"], "sequence": data["sequence"]}


def verdict_caption(run: Run, seq: str, method: str, target: str | None) -> str:
    """What the app says beside a map: the sanity verdict of its method and target on this sequence, or the
    command that computes it."""
    target = check_choice(method, target)
    said = read_verdict(run, seq, method, target)
    if said is None:
        flags = f"--method {method}" + ("" if method == "release" else f" --target {target}")
        return (f"sanity check of {method} of {target}: not run for this checkpoint (`atloc explain sanity --run "
                f"{run.dir.path} --seq {seq} {flags} --train-controls`)")
    return f"sanity check of {method} of {target} on {said['sequence']}: {said['verdict']} — {said['reason']}"


# ---------------------------------------------------------------- the command


def main(run: Path, seq: str | None = None, method: list[str] | None = None, target: list[str] | None = None,
         frames: list[int] | None = None, checkpoint: str = "auto", root: Path | None = None,
         seed_run: Path | None = None, permuted_run: Path | None = None, train_controls: bool = False,
         randomisation_seed: int = 0, modes: list[str] | None = None, batch_size: int = 16, examples: int = 3,
         out: Path | None = None, overwrite: bool = False, progress: bool = True) -> Path:
    """Run the sanity checks for every method and target given; returns the output folder
    (``RUN/explain/sanity/<seq>``: ``frames_<method>_<target>.csv``, ``summary_<method>_<target>.json``,
    ``sanity_<method>_<target>.png``, ``examples_<method>_<target>.png``)."""
    methods = method or ["gradxinput"]
    targets = target or [None]
    pairs = [(m, check_choice(m, t)) for m in methods for t in (targets if m != "release" else [None])]
    modes = check_modes(modes)
    opened = open_run(run, checkpoint, root)
    if train_controls:
        train_missing_controls(opened, progress)
    seed_name = SEED_CONTROL.format(seed=opened.config.seed + 1)
    seed_other = control_run(opened, seed_run, seed_name, checkpoint, root)
    permuted_other = control_run(opened, permuted_run, PERMUTED_CONTROL, checkpoint, root)
    ref = open_sequence(opened, seq or split_sequences(opened, "test")[0])
    rows = check_frames(ref, frames)
    seed_ref = None if seed_other is None else open_sequence(seed_other, ref.name)
    permuted_ref = None if permuted_other is None else open_sequence(permuted_other, ref.name)
    for other in (seed_ref, permuted_ref):
        if other is not None and len(other) != len(ref):
            raise AtLocError(f"{other.run.dir.path}: {ref.label} has {len(other)} frames there, {len(ref)} here; "
                             f"a control must read the same frames")
    stages = model_stages(opened.model)
    out = Path(out) if out is not None else opened.dir.path / "explain" / "sanity" / ref.stem
    out.mkdir(parents=True, exist_ok=True)
    images = np.stack([ref.dataset[int(i)]["image"].numpy() for i in rows]) if examples else None
    for m, t in pairs:
        table, maps = sanity_table(ref, m, t, rows, seed_ref, permuted_ref, randomisation_seed, MethodOptions(),
                                   batch_size, overwrite, progress, modes)
        summary = {"sequence": ref.label, "method": m, "target": t, "frames": len(rows),
                   "checkpoint_digest": opened.digest, "stages": stages, "randomisation_seed": randomisation_seed,
                   "modes": list(modes),
                   "seed_run": None if seed_other is None else str(seed_other.dir.path),
                   "permuted_run": None if permuted_other is None else str(permuted_other.dir.path),
                   "signed": m in SIGNED_METHODS, **summarise(table, stages, randomisation_seed)}
        stem = f"{m}_{t}"
        with atomic_path(out / f"frames_{stem}.csv") as tmp:
            table.to_csv(tmp, index=False)
        write_json_atomic(out / f"summary_{stem}.json", summary)
        with atomic_path(out / f"sanity_{stem}.png") as tmp:
            sanity_figure(summary, stages, f"{ref.label}, {m} of {t}").savefig(tmp, dpi=110)
        if examples:
            picks = sorted(set(np.linspace(0, len(rows) - 1, min(examples, len(rows))).round().astype(int).tolist()))
            columns = [("trained", "trained")]
            columns += [(variant_name(Randomisation("cascade", d, randomisation_seed)), f"+{s}" if d > 1 else s)
                        for d, s in enumerate(stages, start=1)]
            columns += [(name, name) for name in ("seed", "permuted", "input") if name in maps]
            grid = example_maps(images, maps, columns, picks)
            with atomic_path(out / f"examples_{stem}.png") as tmp:
                cv2.imwrite(str(tmp), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))
        tests = summary["tests"]
        said = ", ".join(f"{k} {v['estimate']:+.3f} [{v['lo']:+.3f}, {v['hi']:+.3f}]" for k, v in tests.items())
        print(f"{ref.label}, {m} of {t} ({len(rows)} frames): {summary['verdict']} — {summary['reason']}"
              + (f" ({said})" if said else ""))
    print(f"wrote {out}")
    return out


def build_parser(prog: str = "python -m explain.sanity") -> argparse.ArgumentParser:
    parser = OneLineErrorParser(prog=prog, description=__doc__.splitlines()[0])
    add_run_arguments(parser)
    parser.add_argument("--seq", default=None, help="sequence or alias (default: the test split's first)")
    parser.add_argument("--method", nargs="+", default=None,
                        help=f"methods (default gradxinput): {', '.join(METHODS)}; cheap: {', '.join(CHEAP_METHODS)}")
    parser.add_argument("--target", nargs="+", default=None,
                        help=f"targets (default {DEFAULT_TARGET}): {', '.join(TARGETS)}")
    parser.add_argument("--frames", type=int, nargs="+", default=None, help="frame rows (default: all)")
    parser.add_argument("--seed-run", type=Path, default=None,
                        help="a second run trained alike with another seed (default: the trained control, if any)")
    parser.add_argument("--permuted-run", type=Path, default=None,
                        help="a run trained on permuted poses (default: the trained control, if any)")
    parser.add_argument("--train-controls", action="store_true",
                        help="first train the missing controls (next seed, permuted poses) with the run's config "
                             "into RUN/explain/sanity/controls/")
    parser.add_argument("--randomisation-seed", type=non_negative_int, default=0,
                        help="seed of the re-initialised weights (default 0)")
    parser.add_argument("--modes", nargs="+", choices=MODES, default=None,
                        help=f"randomisations (default {' '.join(DEFAULT_MODES)}: the verdict reads its last step; "
                             "independent re-initialises one stage at a time, twice the maps)")
    parser.add_argument("--batch-size", type=positive_int, default=16)
    parser.add_argument("--examples", type=non_negative_int, default=3, help="frames in the example-maps figure")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default RUN/explain/sanity/<seq>)")
    parser.add_argument("--overwrite", action="store_true", help="recompute the cached maps")
    add_progress_argument(parser)
    return parser


def cli(argv: list[str] | None = None, prog: str = "python -m explain.sanity") -> int:
    """The command line: exit status 0, or 2 with a one-line error on stderr."""
    return run_cli(main, build_parser(prog), argv)


if __name__ == "__main__":
    exit_process(cli())
