"""Training curves: a run's ``metrics.jsonl`` as one row per epoch, with the attention diagnostics.

Per epoch: the training loss, the validation errors (when the run validated
that epoch) and, for models with attention, the diagnostics ``atloc train``
records (mean row entropy, mean largest weight per row, |W(y)| / |x|; on the
validation frames, or a fixed spread of training frames when none are held
out). Epoch 0 is the network as initialised (``attention_start``), so the
curves show where the attention started from.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from atloc.errors import AtLocError
from atloc.models.attention import ATTENTION_SUMMARIES
from atloc.runs import RunDir

#: Columns of ``training_curves`` besides run and epoch.
CURVE_COLUMNS = ("loss", "val_median_t_m", "val_median_r_deg", *ATTENTION_SUMMARIES)


def curve_rows(rows: list[dict]) -> pd.DataFrame:
    """metrics.jsonl rows -> one row per epoch (``CURVE_COLUMNS``, NaN where not recorded); epoch 0 from the
    first row's ``attention_start``.

    Args:
        rows: the log's rows (dicts) in order, as ``RunDir.read_metrics_log`` gives them.

    Returns:
        a DataFrame of E rows (E epochs, plus epoch 0 when recorded) and the columns ``epoch``, ``CURVE_COLUMNS``
        (float64).

    Examples:
        >>> start = {"row_entropy": 5.5, "row_max": 0.01, "branch_ratio": 0.1}
        >>> rows = [{"epoch": 1, "loss": 2.5, "attention_start": start},
        ...         {"epoch": 2, "loss": 1.5, "val": {"median_t_m": 0.8, "median_r_deg": 12.0}}]
        >>> curves = curve_rows(rows)
        >>> curves.columns.tolist()
        ['epoch', 'loss', 'val_median_t_m', 'val_median_r_deg', 'row_entropy', 'row_max', 'branch_ratio']
        >>> curves[["epoch", "loss", "val_median_t_m", "row_entropy"]].values.tolist()  # epoch 0: as initialised
        [[0.0, nan, nan, 5.5], [1.0, 2.5, nan, nan], [2.0, 1.5, 0.8, nan]]
    """
    out = []
    for r in rows:
        if "attention_start" in r:
            out.append({"epoch": 0, **{k: r["attention_start"].get(k) for k in ATTENTION_SUMMARIES}})
        val, att = r.get("val") or {}, r.get("attention") or {}
        out.append({"epoch": r.get("epoch"), "loss": r.get("loss"), "val_median_t_m": val.get("median_t_m"),
                    "val_median_r_deg": val.get("median_r_deg"), **{k: att.get(k) for k in ATTENTION_SUMMARIES}})
    frame = pd.DataFrame(out, columns=["epoch", *CURVE_COLUMNS])
    return frame.astype({c: np.float64 for c in CURVE_COLUMNS})


def training_curves(run_dirs: dict[str, Path], on_error: Callable[[str], object] | None = None) -> pd.DataFrame:
    r"""Label -> run folder, to the curves of all of them (a ``run`` column first); runs without a log are skipped.

    ``on_error``: called with the one-line message of a run whose log is damaged, which is then skipped
    (default: the AtLocError is raised).

    Args:
        run_dirs: label -> run folder.
        on_error: called with the message of each run whose metrics.jsonl is damaged, or None to raise.

    Returns:
        a DataFrame with the columns ``run``, ``epoch``, ``CURVE_COLUMNS``: ``curve_rows`` of each run, one after
        the other (no rows, the same columns, when no run has a log).

    Examples:
        >>> import json, tempfile
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     _ = Path(folder, "metrics.jsonl").write_text(json.dumps({"epoch": 1, "loss": 2.5}) + "\n")
        ...     curves = training_curves({"mine": Path(folder), "not started": Path(folder, "missing")})
        >>> curves[["run", "epoch", "loss"]].values.tolist()
        [['mine', 1, 2.5]]
        >>> len(training_curves({})), training_curves({}).columns[:3].tolist()
        (0, ['run', 'epoch', 'loss'])
    """
    parts = []
    for label, path in run_dirs.items():
        try:
            rows = RunDir(Path(path)).read_metrics_log()
        except AtLocError as exc:
            if on_error is None:
                raise
            on_error(str(exc))
            continue
        if rows:
            frame = curve_rows(rows)
            frame.insert(0, "run", label)
            parts.append(frame)
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=["run", "epoch", *CURVE_COLUMNS])
