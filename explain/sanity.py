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
correlation. The verdict (``explain.sanity_verdict``: Spearman of absolute
maps, intervals from ``explain.intervals`` over frames in time order):
``passes`` only when the map is farther from its fully randomised
counterpart than the two trained seeds are from each other, no closer to the
input-alone map than the randomised model's map is, and, with the
permuted-pose model present, farther from its map than the seeds are from
each other; otherwise ``fails`` with the reason; a sequence too short for an
honest interval says so instead. The figures: ``explain.sanity_figures``.

``--train-controls`` trains the second seed and the permuted-pose model from
the run's own config (so at its scale: the demo's for a demo run) into
``RUN/explain/sanity/controls/``, where later calls find them
(``explain.control_runs``).

    atloc explain sanity --run demo/atloc --seq LOOP1 --method gradxinput saliency --target t_norm
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from tqdm import tqdm

from atloc.command import (
    Command,
    add_out_argument,
    add_progress_argument,
    add_run_arguments,
    add_seq_argument,
    non_negative_int,
    positive_int,
)
from atloc.errors import AtLocError
from atloc.fileio import atomic_path, write_json_atomic
from atloc.runs import Run, open_run
from explain.cache import SequenceRef, check_frames, open_sequence, split_sequences
from explain.control_runs import PERMUTED_CONTROL, SEED_CONTROL, control_run, train_missing_controls
from explain.controls import Maps, fully_random, input_maps, model_maps, variant_name
from explain.method_options import MethodOptions
from explain.randomise import DEFAULT_MODES, MODES, Randomisation, check_modes, model_stages, randomisations
from explain.saliency_methods import CHEAP_METHODS, METHODS, SaliencyMethod, saliency_method
from explain.saliency_targets import DEFAULT_TARGET, TARGETS
from explain.sanity_figures import example_maps, sanity_figure
from explain.sanity_verdict import summarise
from explain.similarity import MapFeatures, compare_features, map_features


def sanity_table(ref: SequenceRef, method: SaliencyMethod, target: str, rows: np.ndarray, seed_ref: SequenceRef | None,
                 permuted_ref: SequenceRef | None, seed: int = 0, options: MethodOptions = MethodOptions(),
                 batch_size: int = 16, overwrite: bool = False, progress: bool = False,
                 modes: tuple[str, ...] = DEFAULT_MODES) -> tuple[pd.DataFrame, dict[str, Maps]]:
    """Per frame and comparison, every similarity measure (long format), and the maps compared (by variant).
    ``method``: from the registry (``explain.saliency_methods.saliency_method``), its maps made by its ``attribute``
    (``explain.controls.model_maps``) on the run's model and its randomised copies (the model protocol's stages:
    ``explain.randomise``). ``modes``: the randomisations made, cascading and/or independent (the verdict reads
    the cascade's last)."""
    model = ref.run.model
    stages = model_stages(model)
    steps = [r for r in randomisations(model, seed) if r.mode in check_modes(modes)]
    bar = tqdm(total=len(steps) + 1 + (seed_ref is not None) + (permuted_ref is not None), disable=not progress,
               desc=f"sanity {method.name} {target} {ref.label}", unit="model", leave=False)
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
            parts.append(pd.DataFrame({"sequence": ref.label, "method": method.name, "target": target, "frame": rows,
                                       "comparison": name, "mode": mode, "depth": depth, "label": label,
                                       "measure": measure, "similarity": values}))
    return pd.concat(parts, ignore_index=True), maps


def summary_path(run_dir: Path, stem: str, method: str | SaliencyMethod, target: str) -> Path:
    """Where ``main`` writes the summary of one method and target on the sequence of folder ``stem``."""
    return Path(run_dir) / "explain" / "sanity" / stem / f"summary_{saliency_method(method).name}_{target}.json"


def read_verdict(run: Run, seq: str, method: str | SaliencyMethod, target: str | None) -> dict | None:
    """The sanity verdict written for this run's checkpoint, sequence, method and target, or None if none was.

    Returns {"verdict", "reason", "sequence"}: what the app's Frames view shows beside a map.
    """
    method = saliency_method(method)
    target = method.check_target(target)
    ref = open_sequence(run, seq)
    path = summary_path(run.dir.path, ref.stem, method, target)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if data.get("checkpoint_digest") != run.digest:
        return None  # written for another checkpoint of the run
    return {"verdict": data["verdict"], "reason": data["reason"], "sequence": data["sequence"]}


def verdict_caption(run: Run, seq: str, method: str | SaliencyMethod, target: str | None) -> str:
    """What the app says beside a map: the sanity verdict of its method and target on this sequence, or the
    command that computes it."""
    method = saliency_method(method)
    target = method.check_target(target)
    said = read_verdict(run, seq, method, target)
    if said is None:
        flags = f"--method {method.name}" + (f" --target {target}" if method.takes_target else "")
        return (f"sanity check of {method.name} of {target}: not run for this checkpoint (`atloc explain sanity "
                f"--run {run.dir.path} --seq {seq} {flags} --train-controls`)")
    return f"sanity check of {method.name} of {target} on {said['sequence']}: {said['verdict']} — {said['reason']}"


def main(run: Path, seq: str | None = None, method: list[str] | None = None, target: list[str] | None = None,
         frames: list[int] | None = None, checkpoint: str = "auto", root: Path | None = None,
         seed_run: Path | None = None, permuted_run: Path | None = None, train_controls: bool = False,
         randomisation_seed: int = 0, modes: list[str] | None = None, batch_size: int = 16, examples: int = 3,
         out: Path | None = None, overwrite: bool = False, progress: bool = True) -> Path:
    """Run the sanity checks for every method and target given; returns the output folder
    (``RUN/explain/sanity/<seq>``: ``frames_<method>_<target>.csv``, ``summary_<method>_<target>.json``,
    ``sanity_<method>_<target>.png``, ``examples_<method>_<target>.png``)."""
    methods = [saliency_method(m) for m in method or ["gradxinput"]]
    targets = target or [None]
    pairs = [(m, m.check_target(t)) for m in methods for t in (targets if m.takes_target else [None])]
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
        summary = {"sequence": ref.label, "method": m.name, "target": t, "frames": len(rows),
                   "checkpoint_digest": opened.digest, "stages": stages, "randomisation_seed": randomisation_seed,
                   "modes": list(modes),
                   "seed_run": None if seed_other is None else str(seed_other.dir.path),
                   "permuted_run": None if permuted_other is None else str(permuted_other.dir.path),
                   "signed": m.signed, **summarise(table, stages, randomisation_seed)}
        stem = f"{m.name}_{t}"
        with atomic_path(out / f"frames_{stem}.csv") as tmp:
            table.to_csv(tmp, index=False)
        write_json_atomic(out / f"summary_{stem}.json", summary)
        with atomic_path(out / f"sanity_{stem}.png") as tmp:
            sanity_figure(summary, stages, f"{ref.label}, {m.name} of {t}").savefig(tmp, dpi=110)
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
        print(f"{ref.label}, {m.name} of {t} ({len(rows)} frames): {summary['verdict']} — {summary['reason']}"
              + (f" ({said})" if said else ""))
    print(f"wrote {out}")
    return out


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The command's flags, one to one with ``main``'s parameters."""
    add_run_arguments(parser)
    add_seq_argument(parser)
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
    add_out_argument(parser, "RUN/explain/sanity/<seq>")
    parser.add_argument("--overwrite", action="store_true", help="recompute the cached maps")
    add_progress_argument(parser)


COMMAND = Command(main, add_flags)

if __name__ == "__main__":
    COMMAND.run_as_main()
