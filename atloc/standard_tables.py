"""The benchmarks' standard tables (docs/design.md §6): recall at thresholds and the AtLoc paper's layout.

**Recall** at a pair (``t`` metres, ``r`` degrees) is the share of frames whose position error is below ``t``
*and* whose rotation error is below ``r``, both strictly: a frame exactly at a threshold is not counted. That is
how hloc counts it (cvg/Hierarchical-Localization c13273bd, ``hloc/pipelines/Cambridge/utils.py`` line 143,
``np.mean((errors_t < th_t) & (errors_R < th_R))``, the ``evaluate`` its 7-Scenes pipeline imports too), and how
the 7-Scenes pseudo ground truth's evaluation does (tsattler/visloc_pseudo_gt_limitations 22b7c48,
``evaluate_estimates.py`` line 110, ``errors < opt.error_threshold`` on ``max(r deg, t cm)``, which is
``t < 5 cm and r < 5 deg``).

**The paper's layout**: per dataset format, the rows the AtLoc paper reports a scene in: 7-Scenes, one row per
scene with its median position and rotation error; RobotCar, the route (LOOP, FULL) with its mean and its median
position and rotation error. A run is trained on one scene, so its table is that scene's row(s), computed over
every frame the evaluation scored (``overall``); the paper's numbers are not reproduced here.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from atloc.data.formats import FORMAT_NAMES, dataset_format
from atloc.errors import AtLocError

#: (position threshold in metres, rotation threshold in degrees)
Threshold = tuple[float, float]

#: hloc's outdoor thresholds (0.25 m, 2 deg), (0.5 m, 5 deg), (5 m, 10 deg): the last three pairs of
#: ``threshs_t`` / ``threshs_R``, cvg/Hierarchical-Localization c13273bd ``hloc/pipelines/Cambridge/utils.py``
#: lines 140-141.
HLOC_OUTDOOR: tuple[Threshold, ...] = ((0.25, 2.0), (0.5, 5.0), (5.0, 10.0))
#: 7-Scenes' 5 cm, 5 deg: the fourth pair of the same hloc lines, and tsattler/visloc_pseudo_gt_limitations
#: 22b7c48 ``evaluate_estimates.py`` line 19 (``--error_threshold`` default 5, on ``max(r deg, t cm)``,
#: ``evaluation_util.py`` line 64).
SEVEN_SCENES_5CM_5DEG: tuple[Threshold, ...] = ((0.05, 5.0),)
#: What the recall counts, as metrics.json records it.
RECALL_RULE = "share of frames with t_error_m < t and r_error_deg < r (strict, as hloc)"


@dataclass(frozen=True)
class StandardTables:
    """What a dataset format's results are reported with: the default recall thresholds and the paper's layout.

    ``paper_table``: which published table the layout follows; ``statistics``: its rows per scene, ``median`` or
    ``mean`` then ``median``; ``paper_scenes``: scene folder -> the paper's name for it, in the paper's order."""

    recall: tuple[Threshold, ...]
    paper_table: str
    statistics: tuple[str, ...]
    paper_scenes: dict[str, str] = field(default_factory=dict)


#: Each dataset format's tables are its format object's (``DatasetFormat.tables``, defined beside its reader:
#: ``atloc.data.sevenscenes``, ``robotcar``, ``cambridge``). A format without them: hloc's outdoor thresholds,
#: medians per scene.
OTHER_FORMAT = StandardTables(HLOC_OUTDOOR, "median errors per scene", ("median",))


def standard_tables(kind: str) -> StandardTables:
    """The thresholds and layout of dataset format ``kind`` (``DatasetFormat.tables``, else ``OTHER_FORMAT``)."""
    return dataset_format(kind).tables or OTHER_FORMAT


def __getattr__(name: str):
    """``DATASET_TABLES``: format name -> its ``StandardTables``, from the registry (``atloc.data.formats``)."""
    if name == "DATASET_TABLES":
        return {kind: standard_tables(kind) for kind in FORMAT_NAMES}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def parse_threshold(text: str) -> Threshold:
    """argparse type of ``--recall``: ``T,R``, metres and degrees, each finite and above 0."""
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        t, r = float(parts[0]), float(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not T,R (metres,degrees), e.g. 0.25,2") from None
    if not (math.isfinite(t) and math.isfinite(r) and t > 0 and r > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: both thresholds must be finite and above 0")
    return t, r


def recall_thresholds(kind: str, given: Iterable[Threshold] | None = None) -> tuple[Threshold, ...]:
    """``given`` (checked: no pair twice) or the format's defaults."""
    if given is None:
        return standard_tables(kind).recall
    pairs = tuple((float(t), float(r)) for t, r in given)
    if not pairs:
        raise AtLocError("--recall: give at least one T,R pair")
    for i, pair in enumerate(pairs):
        if pair in pairs[:i]:
            raise AtLocError(f"--recall: {recall_key(pair)} given twice")
    return pairs


def recall_key(threshold: Threshold) -> str:
    """The key of a threshold pair in metrics.json's ``recall``: ``"0.25 m, 2 deg"``."""
    return f"{threshold[0]:g} m, {threshold[1]:g} deg"


def recall_at(t_err: np.ndarray, r_err: np.ndarray, thresholds: Sequence[Threshold]) -> dict[str, float | None]:
    """``recall_key`` -> the share of frames under both thresholds (strictly); None for no frames."""
    t_err, r_err = np.asarray(t_err, np.float64), np.asarray(r_err, np.float64)
    if len(t_err) == 0:
        return {recall_key(p): None for p in thresholds}
    return {recall_key((t, r)): float(np.mean((t_err < t) & (r_err < r))) for t, r in thresholds}


def paper_table(metrics: dict, kind: str, scene: str) -> dict:
    """The run's numbers in the paper's layout, for metrics.json: ``table``, ``statistics``, ``rows`` (per
    statistic: ``scene`` as the paper names it, ``paper_scene`` whether the paper has that scene, ``statistic``,
    ``t_m``, ``r_deg``), ``sequences`` (which sequences the rows cover)."""
    layout = standard_tables(kind)
    overall = metrics["overall"]
    name = layout.paper_scenes.get(scene, scene)
    rows = [{"scene": name, "paper_scene": scene in layout.paper_scenes, "statistic": stat,
             "t_m": overall[f"{stat}_t_m"], "r_deg": overall[f"{stat}_r_deg"]} for stat in layout.statistics]
    return {"table": layout.paper_table, "statistics": list(layout.statistics), "rows": rows,
            "sequences": list(metrics["sequences"])}


def format_paper_table(paper: dict, column: str) -> str:
    """The paper-layout rows as text: scene, statistic, then ``t m, r°`` under ``column`` (the run's model), the
    cell as the paper writes it, so the run's column can be set beside the paper's methods."""
    width = max([len("scene"), *(len(r["scene"]) for r in paper["rows"])])
    cell = max(len(column), 16)
    lines = [f"as the paper lays it out: {paper['table']}",
             f"{'scene':{width}s}  {'statistic':9s}  {column:>{cell}s}"]
    for r in paper["rows"]:
        value = "-" if r["t_m"] is None else f"{r['t_m']:.2f} m, {r['r_deg']:.2f}°"
        lines.append(f"{r['scene']:{width}s}  {r['statistic']:9s}  {value:>{cell}s}")
    if paper["rows"] and not paper["rows"][0]["paper_scene"]:
        lines.append(f"({paper['rows'][0]['scene']} is not one of the paper's scenes)")
    return "\n".join(lines)
