import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import atloc.cli
from atloc.data.readers import choose_scene, open_index
from atloc.data.stats import main as inspect_main
from atloc.errors import DatasetError

from tests.helpers import Circle, REAL_LOOP_TRAIN, make_ins, write_robotcar_sequence, write_sevenscenes_scene

REPO = Path(__file__).resolve().parents[3]


def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    rc = atloc.cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_main_summarises_a_robotcar_split(robotcar):
    root, stamps = robotcar
    s = inspect_main("robotcar", root, "loop", "train")
    n = sum(len(v) for v in stamps.values())
    assert s["frames"] == n and s["dropped"] == 0 and s["scene"] == "loop" and s["split"] == "train"
    assert [q["name"] for q in s["sequences"]] == list(stamps)
    assert all(q["dropped"] == 0 for q in s["sequences"])
    idx = open_index("robotcar", root, "loop", require_images=False)
    t = idx.positions
    np.testing.assert_allclose(s["t_mean"], t.mean(0))
    np.testing.assert_allclose(s["t_std"], t.std(0, ddof=0))
    assert s["extent_m"] == pytest.approx(np.linalg.norm(t.max(0) - t.min(0)))
    assert s["intrinsics"]["fx"] == 964.828979 and s["aliases"]["LOOP1"] == "2014-06-23-15-41-25"


def test_cli_json_is_one_object_and_works_without_images(tmp_path, capsys):
    write_sevenscenes_scene(tmp_path, "chess", images=False)
    rc, out, err = _cli(capsys, "data", "inspect", "--dataset", "7scenes", "--root", str(tmp_path), "--json")
    assert rc == 0, err
    s = json.loads(out)  # exactly one JSON document
    assert s["frames"] == 7 and s["dataset"] == "7scenes" and s["scene"] == "chess"
    assert [(q["name"], q["frames"], q["dropped"]) for q in s["sequences"]] == [("seq-01", 4, 0), ("seq-02", 3, 0)]
    assert len(s["t_mean"]) == 3 and len(s["t_std"]) == 3 and s["extent_m"] > 0
    rc, out, _ = _cli(capsys, "data", "inspect", "--dataset", "7scenes", "--root", str(tmp_path),
                      "--split", "test", "--seq", "seq-01", "3", "--json")
    assert [q["name"] for q in json.loads(out)["sequences"]] == ["seq-01", "seq-03"]


def test_cli_table(robotcar, capsys):
    root, stamps = robotcar
    rc, out, _ = _cli(capsys, "data", "inspect", "--dataset", "robotcar", "--root", str(root / "loop"))
    assert rc == 0
    assert all(name in out for name in stamps) and "t_std" in out and "extent" in out


def _one_sequence_scene(tmp_path) -> tuple[str, ...]:
    """A one-sequence RobotCar scene with images 1.5 s before, inside, and 0.5 s past its INS log; returns the
    ``atloc data inspect --json`` words for it."""
    ins = make_ins(Circle(), np.arange(1.0, 3.0, 0.02))
    write_robotcar_sequence(tmp_path / "s" / "a", np.array([-0.5, 1.5, 2.5]), ins, images=False)
    (tmp_path / "s" / "train_split.txt").write_text("a\n")
    return ("data", "inspect", "--dataset", "robotcar", "--root", str(tmp_path), "--json")


def test_cli_coverage_options(tmp_path, capsys):
    base = _one_sequence_scene(tmp_path)
    assert json.loads(_cli(capsys, *base)[1])["dropped"] == 1
    assert json.loads(_cli(capsys, *base, "--max-extrapolation", "2")[1])["dropped"] == 0
    rc, _, err = _cli(capsys, *base, "--focal", "500")
    assert rc == 2 and len(err.strip().splitlines()) == 1


def test_cli_ground_truth(tmp_path, capsys):
    base = _one_sequence_scene(tmp_path)
    # 1.5 s before the log: dropped by the SDK's coverage policy, held at the first row by the release's
    assert json.loads(_cli(capsys, *base, "--ground-truth", "sdk-good")[1])["dropped"] == 1
    assert json.loads(_cli(capsys, *base, "--ground-truth", "release")[1])["dropped"] == 0
    for extra, named in ((("--ground-truth", "release", "--max-gap", "1"), "--max-gap: the release ground truth"),
                         (("--ins-rows", "good"), "--ins-rows is gone: use --ground-truth sdk (was all), sdk-good"),
                         (("--ground-truth", "good"), "invalid choice: 'good'")):
        rc, out, err = _cli(capsys, *base, *extra)
        assert rc == 2 and out == "" and err.count("\n") == 1 and named in err and "Traceback" not in err, err
    rc, _, err = _cli(capsys, "data", "inspect", "--dataset", "7scenes", "--root", str(tmp_path),
                      "--ground-truth", "sdk-good")
    assert rc == 2 and "--ground-truth sdk-good: not a ground truth of --dataset 7scenes" in err


def test_cli_error_is_one_line_without_traceback(tmp_path, capsys):
    rc, out, err = _cli(capsys, "data", "inspect", "--dataset", "robotcar", "--root", str(tmp_path / "absent"))
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(tmp_path / "absent") in lines[0] and "Traceback" not in err


def test_subprocess_error_exit(tmp_path):
    write_sevenscenes_scene(tmp_path, "chess", images=False)
    (tmp_path / "chess" / "TrainSplit.txt").write_text("sequence1\nsequence9\n")
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run(
        [sys.executable, "-m", "atloc", "data", "inspect", "--dataset", "7scenes", "--root", str(tmp_path)],
        capture_output=True, text=True, cwd=REPO, env=env, timeout=120,
    )
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert f"{tmp_path / 'chess' / 'TrainSplit.txt'}:2:" in lines[0]


# ---------------------------------------------------------------- open_index


def test_open_index_dispatch_and_errors(tmp_path):
    write_sevenscenes_scene(tmp_path / "7s", "chess", images=False)
    write_sevenscenes_scene(tmp_path / "7s", "fire", frames={1: 2, 2: 2}, images=False)
    with pytest.raises(DatasetError, match="7scenes, robotcar, cambridge"):
        open_index("kitti", tmp_path, None)
    with pytest.raises(DatasetError, match=str(tmp_path / "nope")):
        open_index("7scenes", tmp_path / "nope", None)
    with pytest.raises(DatasetError, match="chess, fire"):
        open_index("7scenes", tmp_path / "7s", None, require_images=False)
    with pytest.raises(DatasetError, match="chess, fire"):
        open_index("7scenes", tmp_path / "7s", "office", require_images=False)
    assert open_index("7scenes", tmp_path / "7s", "fire", require_images=False).scene == "fire"
    # a scene folder given as the root
    assert choose_scene("7scenes", tmp_path / "7s" / "chess", None) == (tmp_path / "7s", "chess")
    assert len(open_index("7scenes", tmp_path / "7s" / "chess", None, require_images=False)) == 7


# ---------------------------------------------------------------- the real LOOP files


def test_inspect_real_loop_train(real_robotcar_root):
    s = inspect_main("robotcar", real_robotcar_root, None, "train")
    assert s["scene"] == "loop"
    assert {q["name"]: q["frames"] + q["dropped"] for q in s["sequences"]} == REAL_LOOP_TRAIN
    assert s["frames"] == 6204 and s["dropped"] == 0
    assert 50 < s["t_std"][0] < 500 and 50 < s["t_std"][1] < 500 and s["t_std"][2] < 10
    assert 300 < s["extent_m"] < 700
    strict = inspect_main("robotcar", real_robotcar_root, "loop", "train", max_gap_s=1.0, ground_truth="sdk-good")
    assert [q["dropped"] for q in strict["sequences"]] == [248, 100]
    # every row (the default) has no gap of a second: the limit drops nothing
    every = inspect_main("robotcar", real_robotcar_root, "loop", "train", max_gap_s=1.0)
    assert [q["dropped"] for q in every["sequences"]] == [0, 0]
