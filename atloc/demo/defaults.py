"""What ``atloc demo`` trains and where it leaves it: the one list of the demo's models and sequences.

Light on purpose (no torch): the flags of every analysis default to the demo's
runs, and ``atloc --help`` builds them.
"""

from __future__ import annotations

from pathlib import Path

#: The demo's two runs: AtLoc and its no-attention ablation, each in ``<out>/<model>``.
MODELS = ("atloc", "atloc-basic")
#: ``atloc demo --out``'s default, relative to the working directory.
DEFAULT_OUT = Path("runs/demo")
#: The test traversals both runs are evaluated on.
TEST_SEQUENCES = ["LOOP1", "LOOP2"]
#: What the explain step passes forward per model besides the test frames (train split and the probes), and
#: the sequences whose saliency it computes.
EXPLAIN_SEQUENCES = ["LOOP1", "LOOP2", "PROBE_STATIC", "PROBE_LIGHT"]
SALIENCY_SEQUENCES = ["LOOP1", "LOOP2", "PROBE_STATIC"]
#: The demo passes when AtLoc's median test position error is at most this fraction of the baseline's.
TARGET_RATIO = 0.4


def demo_runs(out: Path = DEFAULT_OUT) -> list[Path]:
    """The run folders of the demo written to ``out``: ``<out>/atloc``, ``<out>/atloc-basic``."""
    return [Path(out) / m for m in MODELS]
