"""Training curves from metrics.jsonl rows: epoch 0 from the start, validation and attention where recorded."""

from __future__ import annotations

import math

from explain.curves import curve_rows, training_curves


def test_curve_rows_from_hand_made_rows():
    rows = [
        {"epoch": 1, "loss": 2.0, "attention_start": {"row_entropy": 0.1, "row_max": 0.99, "branch_ratio": 1.5},
         "attention": {"row_entropy": 3.0, "row_max": 0.2, "branch_ratio": 0.5}},
        {"epoch": 2, "loss": 1.0, "val": {"median_t_m": 4.0, "median_r_deg": 2.0},
         "attention": {"row_entropy": 5.0, "row_max": 0.05, "branch_ratio": 0.1}},
        {"epoch": 3, "loss": 0.5},  # e.g. a model without attention, or a run of an older version
    ]
    frame = curve_rows(rows)
    assert list(frame["epoch"]) == [0, 1, 2, 3]
    start = frame.iloc[0]
    assert start["row_max"] == 0.99 and math.isnan(start["loss"])
    assert frame.iloc[2]["val_median_t_m"] == 4.0 and math.isnan(frame.iloc[1]["val_median_t_m"])
    assert list(frame["row_entropy"][:3]) == [0.1, 3.0, 5.0] and math.isnan(frame.iloc[3]["row_entropy"])


def test_training_curves_of_real_runs(trained_run, trained_basic_run, tmp_path):
    frame = training_curves({"a": trained_run, "b": trained_basic_run, "none": tmp_path})
    assert set(frame["run"]) == {"a", "b"}
    a, b = frame[frame["run"] == "a"], frame[frame["run"] == "b"]
    assert list(a["epoch"]) == [0, 1, 2] and a["row_entropy"].notna().all()
    assert a["val_median_t_m"].iloc[1:].notna().all()  # the tiny run validates every epoch
    assert b["row_entropy"].isna().all() and list(b["epoch"]) == [1]
