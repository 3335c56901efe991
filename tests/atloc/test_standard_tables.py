"""The standard tables of ``atloc eval``: recall at thresholds, counted again another way, and the paper's layout.

The recall is checked against a plain loop over frames with errors placed exactly on the thresholds (a frame on
a threshold is not counted, as hloc counts: ``<``, not ``<=``), per sequence and overall; the printout's paper
layout against the numbers it must hold; ``--recall``'s bad pairs through the command line; and an
``atloc eval --recall`` of a tiny run against the recall recounted from the predictions CSVs it wrote.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from atloc.cli import main
from atloc.data.index import DatasetIndex, Intrinsics, Sequence
from atloc.errors import AtLocError
from atloc.pose_metrics import FramePoses, format_table, sequence_metrics
from atloc.runs.predictions import read_predictions_csv
from atloc.standard_tables import (HLOC_OUTDOOR, SEVEN_SCENES_5CM_5DEG, paper_table, recall_at, recall_key,
                                   recall_thresholds)


def counted(t_err, r_err, t, r) -> float:
    """The recall written out frame by frame: both errors strictly below their thresholds."""
    hits = 0
    for te, re in zip(list(t_err), list(r_err)):
        if float(te) < t and float(re) < r:
            hits += 1
    return hits / len(t_err)


def test_a_frame_exactly_on_a_threshold_is_not_counted():
    # (0.25, 2): on t, just under both, on r, over t, well under both -> 2 of 5
    t_err = np.array([0.25, 0.2499, 0.1, 0.3, 0.0])
    r_err = np.array([1.0, 1.9999, 2.0, 1.0, 0.0])
    assert recall_at(t_err, r_err, [(0.25, 2.0)]) == {"0.25 m, 2 deg": pytest.approx(2 / 5)}
    # the same frames at hloc's three pairs, against the loop; 5 m, 10 deg holds every frame
    got = recall_at(t_err, r_err, HLOC_OUTDOOR)
    assert list(got) == ["0.25 m, 2 deg", "0.5 m, 5 deg", "5 m, 10 deg"]
    assert got == {recall_key(p): pytest.approx(counted(t_err, r_err, *p)) for p in HLOC_OUTDOOR}
    assert got["0.5 m, 5 deg"] == 1.0 and got["5 m, 10 deg"] == 1.0


def test_recall_on_random_errors_with_ties_matches_the_loop():
    rng = np.random.default_rng(7)
    t_err = rng.choice([0.05, 0.25, 0.5, 5.0, 0.01, 0.3, 7.0], size=400) * rng.choice([1.0, 1.0, 0.999, 1.001], 400)
    r_err = rng.choice([2.0, 5.0, 10.0, 1.0, 4.0, 30.0], size=400) * rng.choice([1.0, 1.0, 0.999, 1.001], 400)
    assert (t_err == 0.25).any() and (r_err == 2.0).any()  # ties on the thresholds are there
    pairs = (*SEVEN_SCENES_5CM_5DEG, *HLOC_OUTDOOR)
    got = recall_at(t_err, r_err, pairs)
    for p in pairs:
        assert got[recall_key(p)] == pytest.approx(counted(t_err, r_err, *p), abs=1e-12), p
    assert 0 < got["0.25 m, 2 deg"] < got["0.5 m, 5 deg"] < 1


def _index(kind: str, scene: str) -> DatasetIndex:
    """Two sequences of 4 and 2 frames at the origin, identity rotations."""
    def seq(name, n):
        return Sequence(name, np.arange(n, dtype=np.int64), [Path(f"{name}/{i}.png") for i in range(n)],
                        np.tile(np.eye(4), (n, 1, 1)))
    return DatasetIndex(kind, Path("/x"), scene, "test", [seq("seq-a", 4), seq("seq-b", 2)],
                        Intrinsics(1, 1, 1, 1, 2, 2))


def _poses(index: DatasetIndex, t_off: list[float], yaw_deg: list[float]) -> FramePoses:
    n = len(index)
    half = np.radians(np.asarray(yaw_deg)) / 2
    q_pred = np.c_[np.cos(half), np.zeros(n), np.zeros(n), np.sin(half)]
    t_pred = np.c_[np.asarray(t_off, float), np.zeros(n), np.zeros(n)]
    return FramePoses(np.zeros((n, 3)), np.tile([1.0, 0, 0, 0], (n, 1)), t_pred, q_pred)


#: seq-a: 0.1 m 1 deg, 0.1 m 3 deg, 0.4 m 1 deg, 6 m 1 deg; seq-b: 0.2 m 1 deg, 0.1 m 20 deg
T_OFF = [0.1, 0.1, 0.4, 6.0, 0.2, 0.1]
YAW = [1.0, 3.0, 1.0, 1.0, 1.0, 20.0]


def test_recall_per_sequence_and_overall():
    index = _index("robotcar", "loop")
    m = sequence_metrics(_poses(index, T_OFF, YAW), index, np.zeros(3), HLOC_OUTDOOR)
    a, b, overall = m["sequences"]["seq-a"]["recall"], m["sequences"]["seq-b"]["recall"], m["overall"]["recall"]
    assert a == pytest.approx({"0.25 m, 2 deg": 1 / 4, "0.5 m, 5 deg": 3 / 4, "5 m, 10 deg": 3 / 4})
    assert b == pytest.approx({"0.25 m, 2 deg": 1 / 2, "0.5 m, 5 deg": 1 / 2, "5 m, 10 deg": 1 / 2})
    assert overall == pytest.approx({"0.25 m, 2 deg": 2 / 6, "0.5 m, 5 deg": 4 / 6, "5 m, 10 deg": 4 / 6})
    assert m["overall"]["scene"] == "loop"  # overall is the run's scene
    for key in ("frames", "median_t_m", "mean_t_m", "median_r_deg", "mean_r_deg", "baseline_median_t_m"):
        assert key in m["overall"] and key in m["sequences"]["seq-a"]  # what other readers take is still there


def test_default_thresholds_per_dataset_and_given_ones():
    assert recall_thresholds("7scenes") == ((0.05, 5.0),)
    assert recall_thresholds("robotcar") == ((0.25, 2.0), (0.5, 5.0), (5.0, 10.0))
    assert recall_thresholds("cambridge") == HLOC_OUTDOOR
    assert recall_thresholds("7scenes", [(1, 10), (0.05, 5)]) == ((1.0, 10.0), (0.05, 5.0))  # in the order given
    with pytest.raises(AtLocError, match="0.5 m, 5 deg given twice"):
        recall_thresholds("robotcar", [(0.5, 5), (0.25, 2), (0.5, 5.0)])


def _metrics(kind: str, scene: str) -> dict:
    index = _index(kind, scene)
    m = sequence_metrics(_poses(index, T_OFF, YAW), index, np.zeros(3), recall_thresholds(kind))
    m.update(model="atloc", recall_thresholds=[list(p) for p in recall_thresholds(kind)],
             paper_table=paper_table(m, kind, scene))
    return m


def _block(text: str) -> list[str]:
    return text.split("as the paper lays it out: ", 1)[1].splitlines()


def test_the_7scenes_table_is_the_papers_median_per_scene():
    m = _metrics("7scenes", "redkitchen")
    o = m["overall"]
    rows = m["paper_table"]["rows"]
    assert rows == [{"scene": "Kitchen", "paper_scene": True, "statistic": "median",
                     "t_m": o["median_t_m"], "r_deg": o["median_r_deg"]}]
    assert o["median_t_m"] == pytest.approx(0.15) and o["median_r_deg"] == pytest.approx(1.0)
    assert o["mean_t_m"] != pytest.approx(o["median_t_m"])  # a mean in the median's place would show
    block = _block(format_table(m, "title"))
    assert block[0].startswith("AtLoc (AAAI 2020) Table 1, 7-Scenes")
    assert block[1].split() == ["scene", "statistic", "atloc"]
    assert block[2].split() == ["Kitchen", "median", "0.15", "m,", "1.00°"]  # position then rotation, m and °
    assert len(block) == 3


def test_the_robotcar_table_is_the_papers_mean_then_median_per_route():
    m = _metrics("robotcar", "loop")
    o = m["overall"]
    text = format_table(m, "title")
    block = _block(text)
    assert block[0].startswith("AtLoc (AAAI 2020) Table 2, Oxford RobotCar")
    assert block[2].split() == ["LOOP", "mean", f"{o['mean_t_m']:.2f}", "m,", f"{o['mean_r_deg']:.2f}°"]
    assert block[3].split() == ["LOOP", "median", f"{o['median_t_m']:.2f}", "m,", f"{o['median_r_deg']:.2f}°"]
    assert f"{o['mean_t_m']:.2f}" == "1.15" and f"{o['median_t_m']:.2f}" == "0.15"  # (0.1+0.1+0.4+6+0.2+0.1)/6
    # the per-sequence table: a recall column per pair, in percent
    header = next(line for line in text.splitlines() if line.startswith("sequence"))
    assert "<0.25 m 2°" in header and "<0.5 m 5°" in header and "<5 m 10°" in header
    assert header.index("<0.25 m 2°") < header.index("<0.5 m 5°") < header.index("<5 m 10°")
    overall = next(line for line in text.splitlines() if line.startswith("overall"))
    assert overall.split()[-3:] == ["33.3%", "66.7%", "66.7%"]
    seq_b = next(line for line in text.splitlines() if line.startswith("seq-b"))
    assert seq_b.split()[-3:] == ["50.0%", "50.0%", "50.0%"]


def test_a_scene_the_paper_does_not_have_keeps_its_name_and_says_so():
    m = _metrics("robotcar", "street")
    assert [r["scene"] for r in m["paper_table"]["rows"]] == ["street", "street"]
    assert not m["paper_table"]["rows"][0]["paper_scene"]
    assert "(street is not one of the paper's scenes)" in format_table(m)


@pytest.mark.parametrize("pair, named", [
    ("0.25", "'0.25' is not T,R"),
    ("0.25,2,3", "'0.25,2,3' is not T,R"),
    ("x,2", "'x,2' is not T,R"),
    ("0.25;2", "'0.25;2' is not T,R"),
    ("0,2", "'0,2': both thresholds must be finite and above 0"),
    ("0.25,-1", "'0.25,-1': both thresholds"),
    ("nan,2", "'nan,2': both thresholds"),
    ("0.25,inf", "'0.25,inf': both thresholds"),
])
def test_a_malformed_recall_pair_is_one_line(tmp_path, capsys, pair, named):
    run = tmp_path / "run"
    assert main(["eval", str(run), "--no-progress", "--recall", "0.5,5", pair]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "--recall" in err and named in err, err
    assert list(tmp_path.iterdir()) == []


def test_atloc_eval_recall_is_the_recall_of_its_predictions_csvs(trained_basic_run, copy_run, capsys):
    """``atloc eval --recall`` on a tiny run: metrics.json's recall per sequence and overall is the recall counted
    again from the predictions CSVs, at thresholds placed among the run's own errors."""
    from atloc.evaluate import evaluate_run
    from atloc.runs import RunDir

    run = RunDir(copy_run(trained_basic_run))
    first = evaluate_run(run.path, workers=0, progress=False)
    assert first["recall_thresholds"] == [list(p) for p in HLOC_OUTDOOR]  # the street is in RobotCar's format
    csvs = [read_predictions_csv(run.predictions_csv(Path(s["predictions_file"]).stem))
            for s in first["sequences"].values()]
    t_all = np.concatenate([c["t_error_m"] for c in csvs])
    r_all = np.concatenate([c["r_error_deg"] for c in csvs])
    # pairs among the errors' quartiles, so each share is neither 0 nor 1 and the two conditions both bite
    pairs = [(float(f"{t:.3g}"), float(f"{r:.3g}")) for t, r in
             zip(np.quantile(t_all, [0.3, 0.6, 0.9]), np.quantile(r_all, [0.9, 0.6, 0.3]))]
    capsys.readouterr()
    assert main(["eval", str(run.path), "--workers", "0", "--no-progress",
                 "--recall", *[f"{t:g},{r:g}" for t, r in pairs]]) == 0
    printed = capsys.readouterr().out
    metrics = json.loads(run.metrics.read_text())
    assert metrics["recall_thresholds"] == [list(p) for p in pairs]
    keys = [recall_key(p) for p in pairs]
    all_t, all_r = [], []
    for name, s in metrics["sequences"].items():
        csv = read_predictions_csv(run.predictions_csv(Path(s["predictions_file"]).stem))
        t_err, r_err = csv["t_error_m"], csv["r_error_deg"]
        for t, r in pairs:  # the CSV's 6 decimals cannot move a frame across a threshold
            assert np.abs(t_err - t).min() > 1e-5 and np.abs(r_err - r).min() > 1e-5
        assert list(s["recall"]) == keys
        assert s["recall"] == {recall_key(p): pytest.approx(counted(t_err, r_err, *p), abs=1e-12) for p in pairs}
        all_t += list(t_err)
        all_r += list(r_err)
    overall = {recall_key(p): counted(all_t, all_r, *p) for p in pairs}
    assert metrics["overall"]["recall"] == pytest.approx(overall, abs=1e-12)
    assert any(0 < v < 1 for v in overall.values())
    assert metrics["overall"]["scene"] == metrics["scene"] == "street"
    rows = metrics["paper_table"]["rows"]
    assert [(r["statistic"], r["t_m"], r["r_deg"]) for r in rows] == [
        ("mean", metrics["overall"]["mean_t_m"], metrics["overall"]["mean_r_deg"]),
        ("median", metrics["overall"]["median_t_m"], metrics["overall"]["median_r_deg"])]
    overall_line = next(line for line in printed.splitlines() if line.startswith("overall"))
    assert overall_line.split()[-len(pairs):] == [f"{100 * overall[k]:.1f}%" for k in keys]
    # a pair given twice: one line, before anything is written
    before = run.metrics.read_bytes()
    assert main(["eval", str(run.path), "--no-progress", "--recall", "1,5", "1.0,5.0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "1 m, 5 deg given twice" in err, err
    assert run.metrics.read_bytes() == before
