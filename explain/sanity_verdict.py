"""The sanity checks' verdict: does a map depend on what the model learnt? (Adebayo et al., NeurIPS 2018)

It reads the Spearman correlation of absolute maps (``VERDICT_MEASURE``),
per frame in time order, with intervals from ``explain.intervals``:
``passes`` only when the map is farther from its fully randomised
counterpart than the two trained seeds are from each other (the interval of
the per-frame difference lies above 0), no closer to the input-alone map
than the randomised model's map is (that difference's interval does not lie
above 0), and, with the permuted-pose model present, farther from its map
than the seeds are from each other; otherwise ``fails`` with the reason
(no second seed is a failure: nothing to compare with); a sequence too short
for an honest interval says so instead (``TOO_SHORT``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from explain.controls import variant_name
from explain.intervals import TOO_SHORT, Interval, mean_interval
from explain.randomise import Randomisation

PASSES, FAILS = "passes", "fails"
#: The measure the verdict reads (Adebayo et al.'s first): Spearman rank correlation of the absolute maps.
VERDICT_MEASURE = "spearman"


def interval_row(values: np.ndarray) -> dict:
    """mean, lo, hi and the interval's words for one per-frame series in time order.

    Args:
        values: one similarity per frame, in time order, shape (N,).

    Returns:
        ``mean``, ``lo``, ``hi`` (``explain.intervals.mean_interval``; NaN bounds when too short), ``interval`` (how
        it was made) and ``reason`` (why it is missing, '' when it is not).

    Examples:
        >>> row = interval_row(np.full(40, 0.5))
        >>> row["mean"], row["lo"], row["hi"], row["reason"]
        (0.5, 0.5, 0.5, '')
        >>> interval_row(np.array([0.1, 0.2, 0.3]))["reason"]
        'too short for an honest interval: 3 frames (at least 10 needed)'
    """
    iv = mean_interval(np.asarray(values, np.float64))
    return {"mean": iv.estimate, "lo": iv.lo, "hi": iv.hi, "interval": iv.method, "reason": iv.reason}


@dataclass(frozen=True)
class Verdict:
    """``passes`` / ``fails`` / ``too short`` and why, in words a user reads."""

    verdict: str
    reason: str


def decide(trained_vs_random: np.ndarray, seeds: np.ndarray | None, trained_vs_input: np.ndarray,
           random_vs_input: np.ndarray, trained_vs_permuted: np.ndarray | None = None) -> tuple[Verdict, dict]:
    """The verdict from per-frame similarities in time order (module docstring); also the intervals it read.

    Args:
        trained_vs_random: the trained map against the fully randomised model's, shape (N,).
        seeds: the trained map against the second seed's, shape (N,); None: no second seed, which fails (nothing
            to compare with).
        trained_vs_input: the trained map against the input alone, shape (N,).
        random_vs_input: the fully randomised model's map against the input alone, shape (N,).
        trained_vs_permuted: the trained map against the permuted-pose model's, shape (N,), when there is one.

    Returns:
        the ``Verdict`` and the intervals it read by name (``explain.intervals.Interval``).

    Examples:
        >>> rng = np.random.default_rng(0)
        >>> near = lambda mean: mean + 0.02 * rng.standard_normal(120)  # one similarity per frame
        >>> verdict, tests = decide(near(0.1), near(0.8), near(0.3), near(0.5))
        >>> verdict.verdict, sorted(tests), round(tests["seeds_minus_random"].estimate, 2)
        ('passes', ['input_trained_minus_random', 'seeds_minus_random'], 0.7)
        >>> decide(near(0.7), near(0.7), near(0.3), near(0.5))[0].verdict  # as close to random as to a seed
        'fails'
        >>> decide(near(0.1), None, near(0.3), near(0.5))[0].verdict
        'fails'
        >>> decide(near(0.1)[:3], near(0.8)[:3], near(0.3)[:3], near(0.5)[:3])[0].verdict
        'too short for an honest interval'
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


def summarise(table: pd.DataFrame, stages: list[str], seed: int) -> dict:
    """Mean similarity per comparison and measure with its interval, and the verdict (``decide``).

    ``table``: ``explain.sanity.sanity_table``'s, one row per frame, comparison and measure; ``stages``: the
    model's, top down; ``seed``: the randomisation's (the fully random model is the cascade over every stage).
    """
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
