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
    first row's ``attention_start``."""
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
    """Label -> run folder, to the curves of all of them (a ``run`` column first); runs without a log are skipped.

    ``on_error``: called with the one-line message of a run whose log is damaged, which is then skipped
    (default: the AtLocError is raised).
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
