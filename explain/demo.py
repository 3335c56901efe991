"""The explain outputs of the demo's two runs: what ``atloc demo`` builds after training.

The cheap analyses, on ``<out>/atloc`` and ``<out>/atloc-basic``: gradient x
input saliency of |t| on the test sequences and PROBE_STATIC with the share
on distractors, the attention summaries, the feature-distance profiles of
LOOP1 and PROBE_STATIC, and t-SNE maps of the test split with the
retrieval numbers. The costly methods (IntegratedGradients, SmoothGrad,
UMAP) run on request through their own modules. Everything is cached in the
runs, so a second call only redraws.

    python -m explain.demo --out runs/demo
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

from atloc.command import Command, add_out_argument, add_progress_argument
from atloc.demo.defaults import DEFAULT_OUT, EXPLAIN_SEQUENCES, SALIENCY_SEQUENCES, demo_runs
from atloc.errors import AtLocError
from explain import attention, distractors, embeddings, feature_distance, saliency
from explain.cache import open_runs, sequence_features, split_sequences

log = logging.getLogger(__name__)

#: What the demo's plan counts (atloc.demo): the forward passes of EXPLAIN_SEQUENCES, the saliency of SALIENCY_SEQUENCES.
ATTENTION_SEQUENCES = EXPLAIN_SEQUENCES
PROFILE_SEQUENCES = ("LOOP1", "PROBE_STATIC")


def build(out: Path = DEFAULT_OUT, progress: bool = True) -> dict[str, list[Path]]:
    """Build the demo's explain outputs for the runs in ``out``; returns the files by analysis."""
    paths = demo_runs(out)
    missing = [p for p in paths if not p.is_dir()]
    if missing:
        raise AtLocError(f"{missing[0]}: no such run; run `atloc demo --out {out}` first")
    runs = open_runs(paths, checkpoint="last")
    built: dict[str, list[Path]] = {}
    t0 = time.perf_counter()
    for run in runs:  # one forward pass per run and sequence; every analysis below reads it
        for name in split_sequences(run, "train") + list(ATTENTION_SEQUENCES):
            sequence_features(run, name, progress=progress)
    log.info("explain: forward passes in %.0f s", time.perf_counter() - t0)
    for run in runs:
        frames = []
        for name in SALIENCY_SEQUENCES:
            folder = saliency.main(run.dir.path, name, "gradxinput", "t_norm", checkpoint="last", video=False,
                                   pngs=4, progress=progress)
            frames += sorted(folder.glob("frame_*.png"))[:1]
        built[f"saliency ({run.model_name})"] = frames
    summary = distractors.main(paths, list(SALIENCY_SEQUENCES), checkpoint="last", progress=progress)
    if summary is not None:
        built["saliency on distractors"] = [summary, summary.with_name(summary.name.replace("summary_", "share_")
                                                                       ).with_suffix(".png")]
    folder = attention.main(paths[0], list(ATTENTION_SEQUENCES), checkpoint="last")
    built["attention"] = [folder / "summary.json", *sorted(folder.glob("summaries_*.png"))]
    built["feature distance"] = [p for seq in PROFILE_SEQUENCES
                                 for p in feature_distance.main(seq, paths, checkpoint="last", progress=progress)]
    written = embeddings.main(paths, "test", ["tsne"], checkpoint="last", progress=progress)
    built["embeddings"] = list(written.values())
    log.info("explain: all outputs in %.0f s", time.perf_counter() - t0)
    return built


def main(out: Path = DEFAULT_OUT, progress: bool = True) -> dict[str, list[Path]]:
    built = build(out, progress)
    for name, files in built.items():
        print(f"{name}: " + ", ".join(str(p) for p in files))
    return built


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The command's flags, one to one with ``main``'s parameters."""
    add_out_argument(parser, DEFAULT_OUT, what="the demo's folder (atloc demo --out)")
    add_progress_argument(parser)

COMMAND = Command(main, add_flags)


if __name__ == "__main__":
    COMMAND.run_as_main()
