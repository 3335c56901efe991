"""Bad input, as a table: every entry point ends with one line naming the culprit, exit status 2, no traceback,
and nothing that was on disk before is lost or changed.

Each case damages one thing in a private ``world`` (the dataset's files, the
run's files, a checkpoint) or passes one bad value, then runs a command
in-process through the same function its console script or ``python -m``
calls (``atloc.cli.main``, ``<module>.cli``); ``test_entry_points_in_a_subprocess``
checks that those wrappers are what the shell runs. Bad command-line flags of
``atloc train/eval/demo`` have their own table (tests/atloc/test_bad_command_lines.py).
"""

from __future__ import annotations

import importlib
import os
import pickle
import socket
import subprocess
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from atloc.cli import main as atloc_main

from tests.helpers import World, changes, snapshot, write_pose_txt, write_sevenscenes_scene


@dataclass
class Case:
    """A command and what its one error line must name."""

    entry: str  # "atloc" or a module with ``COMMAND``: "explain.saliency", "views.viser_view"
    argv: list[str]
    named: tuple[str, ...]  # each must appear in the line
    allowed_new: tuple[str, ...] = ("cache/",)  # where new files may appear (image stores)
    after: Callable[[], None] | None = None  # a further check once the command has failed
    cleanup: Callable[[], None] | None = None


CASES: dict[str, Callable[[World], Case]] = {}
#: case name -> the part of the workbench it feeds
PART: dict[str, str] = {}
PARTS = ("RobotCar reader", "7-Scenes reader", "run files", "checkpoints", "explain", "viewers")


def bad_input(part: str):
    def register(fn: Callable[[World], Case]) -> Callable[[World], Case]:
        assert part in PARTS and fn.__name__ not in CASES
        CASES[fn.__name__], PART[fn.__name__] = fn, part
        return fn
    return register


def _eval(w: World, *extra: str) -> list[str]:
    return ["eval", str(w.run), "--no-progress", "--workers", "0", *extra]


def _edit_line(path: Path, row: int, edit: Callable[[str], str]) -> None:
    lines = path.read_text().splitlines()
    lines[row] = edit(lines[row])
    path.write_text("\n".join(lines) + "\n")


def _set_field(line: str, column: int, value: str) -> str:
    cells = line.split(",")
    cells[column] = value
    return ",".join(cells)


def _replace_file(path: Path, data: bytes) -> None:
    """New bytes at ``path`` without writing into a hard-linked original."""
    path.unlink()
    path.write_bytes(data)


def _model_state(w: World) -> dict:
    return torch.load(w.run / "checkpoints" / "best.pt", map_location="cpu", weights_only=True)


# ------------------------------------------------------------------------------ RobotCar readers (atloc eval)

@bad_input("RobotCar reader")
def ins_missing_column(w):
    ins = w.seq() / "gps" / "ins.csv"
    ins.write_text(ins.read_text().replace("northing", "nothing", 1))
    return Case("atloc", _eval(w), (f"{ins}:1", "northing"))


@bad_input("RobotCar reader")
def ins_value_not_a_number(w):
    ins = w.seq() / "gps" / "ins.csv"
    _edit_line(ins, 5, lambda line: _set_field(line, 5, "abc"))
    return Case("atloc", _eval(w), (f"{ins}:6", "'abc'"))


@bad_input("RobotCar reader")
def ins_value_nan(w):
    ins = w.seq() / "gps" / "ins.csv"
    _edit_line(ins, 5, lambda line: _set_field(line, 6, "nan"))
    return Case("atloc", _eval(w), (f"{ins}:6", "NaN"))


@bad_input("RobotCar reader")
def ins_header_only(w):
    ins = w.seq() / "gps" / "ins.csv"
    ins.write_text(ins.read_text().splitlines()[0] + "\n")
    return Case("atloc", _eval(w), (str(ins), "no data rows"))


@bad_input("RobotCar reader")
def image_timestamps_missing(w):
    (w.seq() / "stereo.timestamps").unlink()
    return Case("atloc", _eval(w), (str(w.seq() / "stereo.timestamps"),))


@bad_input("RobotCar reader")
def image_timestamp_not_an_integer(w):
    path = w.seq() / "stereo.timestamps"
    _edit_line(path, 3, lambda line: "hello world")
    return Case("atloc", _eval(w), (f"{path}:4", "'hello world'"))


@bad_input("RobotCar reader")
def image_timestamps_out_of_order(w):
    path = w.seq() / "stereo.timestamps"
    _edit_line(path, 3, lambda line: "9999999999999999 1")
    return Case("atloc", _eval(w), (f"{path}:5", "9999999999999999"))


@bad_input("RobotCar reader")
def image_truncated(w):
    image = w.images()[2]
    image.write_bytes(image.read_bytes()[:200])
    return Case("atloc", _eval(w), (str(image), "cannot decode"))


@bad_input("RobotCar reader")
def image_missing(w):
    image = w.images()[2]
    image.unlink()
    return Case("atloc", _eval(w), (str(image),))


@bad_input("RobotCar reader")
def image_of_another_size(w):
    image = w.images()[2]
    cv2.imwrite(str(image), np.zeros((60, 80), np.uint8))
    return Case("atloc", _eval(w), (str(image), "(60, 80, 3)"))


@bad_input("RobotCar reader")
def split_names_a_missing_sequence(w):
    split = w.scene / "test_split.txt"
    split.write_text(split.read_text() + "2030-01-01-00-00-00\n")
    return Case("atloc", _eval(w), (str(split), "2030-01-01-00-00-00"))


@bad_input("RobotCar reader")
def dataset_metadata_not_json(w):
    meta = w.scene / "atloc_dataset.json"
    meta.write_text("{not json")
    return Case("atloc", _eval(w), (str(meta),))


@bad_input("RobotCar reader")
def data_root_moved(w):
    w.data.rename(w.root / "elsewhere")
    return Case("atloc", _eval(w), (str(w.data),))


# ------------------------------------------------------------------------------ 7-Scenes readers (atloc data)

def _chess(w: World) -> Path:
    write_sevenscenes_scene(w.root / "7scenes")
    return w.root / "7scenes" / "chess"


def _inspect(w: World) -> list[str]:
    return ["data", "inspect", "--dataset", "7scenes", "--root", str(w.root / "7scenes"), "--scene", "chess"]


@bad_input("7-Scenes reader")
def pose_not_rigid(w):
    pose = _chess(w) / "seq-01" / "frame-000001.pose.txt"
    write_pose_txt(pose, np.diag([2.0, 1.0, 1.0, 1.0]))
    return Case("atloc", _inspect(w), (str(pose), "orthonormal"))


@bad_input("7-Scenes reader")
def pose_nan(w):
    pose = _chess(w) / "seq-01" / "frame-000001.pose.txt"
    write_pose_txt(pose, np.where(np.eye(4) > 0, np.nan, 0.0))
    return Case("atloc", _inspect(w), (str(pose), "NaN"))


@bad_input("7-Scenes reader")
def pose_three_rows(w):
    pose = _chess(w) / "seq-01" / "frame-000001.pose.txt"
    pose.write_text("".join(pose.read_text().splitlines(keepends=True)[:3]))
    return Case("atloc", _inspect(w), (str(pose), "got 3"))


@bad_input("7-Scenes reader")
def pose_file_missing_for_an_image(w):
    pose = _chess(w) / "seq-01" / "frame-000002.pose.txt"
    pose.unlink()
    return Case("atloc", _inspect(w), (str(pose),))


@bad_input("7-Scenes reader")
def split_file_bad_line(w):
    split = _chess(w) / "TrainSplit.txt"
    split.write_text("sequence1\nbanana\n")
    return Case("atloc", _inspect(w), (f"{split}:2", "'banana'"))


@bad_input("7-Scenes reader")
def split_file_names_a_missing_folder(w):
    split = _chess(w) / "TrainSplit.txt"
    split.write_text("sequence1\nsequence9\n")
    return Case("atloc", _inspect(w), (f"{split}:2", "seq-09"))


@bad_input("7-Scenes reader")
def split_file_absent_and_the_published_split_names_a_missing_folder(w):
    chess = _chess(w)  # sequences 1 to 3; chess's published training split is 1, 2, 4 and 6
    (chess / "TrainSplit.txt").unlink()
    return Case("atloc", _inspect(w), (str(chess / "seq-04"), "no TrainSplit.txt", "published split"))


@bad_input("7-Scenes reader")
def sequence_without_frames(w):
    seq = _chess(w) / "seq-02"
    for f in seq.iterdir():
        f.unlink()
    return Case("atloc", _inspect(w), (str(seq),))


@bad_input("7-Scenes reader")
def colour_image_corrupt_at_training(w):
    image = _chess(w) / "seq-01" / "frame-000001.color.png"
    image.write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    out = w.root / "run7"
    return Case("atloc", ["train", "--dataset", "7scenes", "--root", str(w.root / "7scenes"), "--scene", "chess",
                          "--out", str(out), "--epochs", "1", "--batch-size", "2", "--resize", "32", "--crop-size",
                          "32", "--pretrained", "off", "--workers", "0", "--cache-dir", str(w.cache),
                          "--val-fraction", "0", "--no-progress"], (str(image), "cannot decode"))


# ------------------------------------------------------------------------------ the run's files

@bad_input("run files")
def config_not_json(w):
    (w.run / "config.json").write_text('{"model": ')
    return Case("atloc", _eval(w), (str(w.run / "config.json"),))


@bad_input("run files")
def config_unknown_model(w):
    w.edit_config(model="vidloc")
    return Case("atloc", _eval(w), (str(w.run / "config.json"), "'vidloc'"))


@bad_input("run files")
def config_value_of_the_wrong_type(w):
    w.edit_config(data__crop_size="big")
    return Case("atloc", _eval(w), (str(w.run / "config.json"), "crop_size 'big'"))


@bad_input("run files")
def config_from_a_newer_atloc(w):
    w.edit_config(schema=99)
    return Case("atloc", _eval(w), (str(w.run / "config.json"), "schema 99"))


@bad_input("run files")
def config_unknown_key(w):
    w.edit_config(colour="red")
    return Case("atloc", _eval(w), (str(w.run / "config.json"), "colour"))


@bad_input("run files")
def statistics_not_json(w):
    (w.run / "stats.json").write_text("[1, 2")
    return Case("atloc", _eval(w), (str(w.run / "stats.json"),))


@bad_input("run files")
def statistics_missing(w):
    (w.run / "stats.json").unlink()
    return Case("atloc", _eval(w), (str(w.run / "stats.json"),))


@bad_input("run files")
def metrics_log_line_not_json_on_resume(w):
    log = w.run / "metrics.jsonl"
    log.write_text("{garbage\n" + log.read_text())
    return Case("atloc", ["train", "--out", str(w.run), "--resume", "--epochs", "3", "--no-progress"],
                (str(log), "line 1"))


@bad_input("run files")
def predictions_folder_is_a_file(w):
    import shutil

    shutil.rmtree(w.run / "predictions")
    (w.run / "predictions").write_text("not a folder")
    return Case("atloc", _eval(w), (str(w.run / "predictions"),))


# ------------------------------------------------------------------------------ checkpoints

@bad_input("checkpoints")
def checkpoint_truncated(w):
    best = w.run / "checkpoints" / "best.pt"
    _replace_file(best, best.read_bytes()[: best.stat().st_size // 2])
    return Case("atloc", _eval(w, "--checkpoint", "best"), (str(best), "cannot read"))


@bad_input("checkpoints")
def checkpoint_empty(w):
    best = w.run / "checkpoints" / "best.pt"
    _replace_file(best, b"")
    return Case("atloc", _eval(w, "--checkpoint", "best"), (str(best),))


@bad_input("checkpoints")
def checkpoint_not_a_torch_file(w):
    path = w.root / "notes.pt"
    path.write_text("hello")
    return Case("atloc", _eval(w, "--checkpoint", str(path)), (str(path), "not a file torch.save wrote"))


def _payload(marker: Path):
    class Payload:
        def __reduce__(self):
            return os.system, (f"touch {marker}",)
    return Payload()


@bad_input("checkpoints")
def checkpoint_whose_torch_pickle_runs_code(w):
    path, marker = w.root / "evil.pt", w.root / "PAYLOAD_RAN"
    torch.save({"format": "atloc-run-checkpoint/1", "model_state_dict": _payload(marker)}, path)

    def never_ran():
        assert not marker.exists(), "the checkpoint's payload ran"
    return Case("atloc", _eval(w, "--checkpoint", str(path)), (str(path), "posix.system"), after=never_ran)


@bad_input("checkpoints")
def checkpoint_that_is_a_plain_pickle_running_code(w):
    path, marker = w.root / "evil.pkl.pt", w.root / "PAYLOAD_RAN"
    path.write_bytes(pickle.dumps({"model_state_dict": _payload(marker)}))

    def never_ran():
        assert not marker.exists(), "the checkpoint's payload ran"
    return Case("atloc", _eval(w, "--checkpoint", str(path)), (str(path),), after=never_ran)


@bad_input("checkpoints")
def checkpoint_of_another_model(w):
    from atloc.models import build_model

    ck = _model_state(w)
    ck["model_name"], ck["model_state_dict"] = "atloc-basic", build_model("atloc-basic", pretrained=False).state_dict()
    path = w.root / "basic.pt"
    torch.save(ck, path)
    return Case("atloc", _eval(w, "--checkpoint", str(path)), (str(path), "'atloc-basic'", "'atloc'"))


@bad_input("checkpoints")
def checkpoint_missing_keys(w):
    ck = _model_state(w)
    for key in ("att.g.weight", "att.g.bias"):
        del ck["model_state_dict"][key]
    path = w.root / "partial.pt"
    torch.save(ck, path)
    return Case("atloc", _eval(w, "--checkpoint", str(path)), (str(path), "'atloc'", "att.g.weight", "att.g.bias"))


@bad_input("checkpoints")
def checkpoint_tensor_of_another_shape(w):
    ck = _model_state(w)
    ck["model_state_dict"]["fc_xyz.weight"] = torch.zeros(3, 7)
    path = w.root / "reshaped.pt"
    torch.save(ck, path)
    return Case("atloc", _eval(w, "--checkpoint", str(path)), (str(path), "fc_xyz.weight"))


@bad_input("checkpoints")
def checkpoint_that_is_a_bare_state_dict(w):
    path = w.root / "bare.pt"
    torch.save(_model_state(w)["model_state_dict"], path)
    return Case("atloc", _eval(w, "--checkpoint", str(path)), (str(path), "not an atloc run checkpoint"))


@bad_input("checkpoints")
def checkpoint_for_resume_truncated(w):
    last = w.run / "checkpoints" / "last.pt"
    _replace_file(last, last.read_bytes()[:1000])
    return Case("atloc", ["train", "--out", str(w.run), "--resume", "--epochs", "3", "--no-progress"], (str(last),))


@bad_input("checkpoints")
def checkpoint_named_that_does_not_exist(w):
    return Case("atloc", _eval(w, "--checkpoint", "nightly"), ("nightly",))


# ------------------------------------------------------------------------------ explain

def _run(w: World) -> list[str]:
    return ["--run", str(w.run), "--no-progress"]


@bad_input("explain")
def explain_unknown_sequence(w):
    return Case("explain.feature_distance", [*_run(w), "--seq", "LOOP9"], ("'LOOP9'", "LOOP1"))


@bad_input("explain")
def explain_frame_out_of_range(w):
    return Case("explain.saliency", [*_run(w), "--seq", "LOOP1", "--frames", "999"], ("frame 999", "0..11"))


@bad_input("explain")
def explain_unknown_method(w):
    return Case("explain.saliency", [*_run(w), "--seq", "LOOP1", "--method", "magic"], ("'magic'",))


@bad_input("explain")
def explain_annotations_damaged(w):
    ann = w.seq() / "atloc_annotations.npz"
    ann.write_bytes(b"garbage")
    return Case("explain.distractors", [*_run(w), "--seq", "LOOP1"], (str(ann), "not an .npz archive"),
                allowed_new=("cache/", "run/explain/"))


@bad_input("explain")
def explain_output_under_a_file(w):
    blocker = w.root / "a-file"
    blocker.write_text("x")
    return Case("explain.saliency", [*_run(w), "--seq", "LOOP1", "--pngs", "1", "--no-video", "--out",
                                     str(blocker / "saliency")], (str(blocker),),
                allowed_new=("cache/", "run/explain/"))


@bad_input("explain")
def explain_run_that_does_not_exist(w):
    return Case("explain.embeddings", ["--run", str(w.root / "nope"), "--no-progress"], (str(w.root / "nope"),))


@bad_input("explain")
def explain_flag_not_an_integer(w):
    return Case("explain.neighbours", ["--run", str(w.run), "--seq", "LOOP1", "--frame", "x"], ("'x'", "--frame"))


# ------------------------------------------------------------------------------ viewers

@bad_input("viewers")
def viewer_unknown_sequence(w):
    return Case("views.rerun_view", ["--run", str(w.run), "--seq", "NOPE"], ("'NOPE'",))


@bad_input("viewers")
def viewer_predictions_damaged(w):
    csv = next((w.run / "predictions").glob("LOOP1_*.csv"))
    _edit_line(csv, 3, lambda line: "1,2,x")
    return Case("views.rerun_view", ["--run", str(w.run), "--seq", "LOOP1"], (str(csv),))


@bad_input("viewers")
def viewer_sequence_not_evaluated(w):
    return Case("views.viser_view", ["--run", str(w.run), "--seq", "LOOP2"], ("LOOP2", "atloc eval"))


def _held_port() -> tuple[int, socket.socket]:
    """A port on 127.0.0.1 that a listening socket holds (close it to free the port)."""
    holder = socket.socket()
    holder.bind(("127.0.0.1", 0))
    holder.listen()
    return holder.getsockname()[1], holder


@bad_input("viewers")
def viewer_port_in_use(w):
    port, holder = _held_port()
    return Case("views.viser_view", ["--run", str(w.run), "--seq", "LOOP1", "--port", str(port)],
                (f"port {port}", "in use"), cleanup=holder.close)


@bad_input("viewers")
def app_port_in_use(w):
    port, holder = _held_port()
    return Case("atloc", ["app", "--runs", str(w.root), "--port", str(port), "--no-browser"],
                (f"port {port}", "--port"), cleanup=holder.close)


@bad_input("viewers")
def app_port_out_of_range(w):
    return Case("atloc", ["app", "--runs", str(w.root), "--port", "70000"], ("70000", "--port"))


@bad_input("viewers")
def viewer_port_out_of_range(w):
    return Case("views.rerun_view", ["--run", str(w.run), "--seq", "LOOP1", "--serve", "--port", "70000"],
                ("70000", "--port"))


# ------------------------------------------------------------------------------ the tests

def run_entry(entry: str, argv: list[str]) -> int:
    if entry == "atloc":
        return atloc_main(argv)
    return importlib.import_module(entry).COMMAND.cli(argv)


def test_at_least_30_bad_inputs_and_some_for_every_part():
    assert len(CASES) >= 30
    for part in PARTS:
        assert sum(p == part for p in PART.values()) >= 4, part


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_is_one_line_exit_2_and_nothing_is_lost(world, name, capsys):
    case = CASES[name](world)
    before = snapshot(world.root)
    capsys.readouterr()
    try:
        with warnings.catch_warnings(record=True) as warned:  # a warning would be more lines on a user's stderr
            warnings.simplefilter("always")
            code = run_entry(case.entry, case.argv)
    finally:
        if case.cleanup:
            case.cleanup()
    err = capsys.readouterr().err
    assert [str(w.message) for w in warned] == []
    lines = [line for line in err.strip().splitlines() if "error:" in line]
    assert code == 2, err
    assert "Traceback" not in err, err
    assert len(lines) == 1, err
    for named in case.named:
        assert named in lines[0], f"{named!r} not in {lines[0]!r}"
    assert changes(before, world.root, case.allowed_new) == []
    if case.after:
        case.after()


@pytest.mark.parametrize("command, named", [
    (["atloc", "eval", "{root}/nope"], "{root}/nope"),
    ([sys.executable, "-m", "explain.feature_distance", "--run", "{root}/nope", "--seq", "LOOP1"], "{root}/nope"),
    ([sys.executable, "-m", "views.rerun_view", "--run", "{root}/nope"], "{root}/nope"),
    ([sys.executable, "-m", "explain.saliency", "--frames", "x"], "'x'"),
])
def test_entry_points_in_a_subprocess(tmp_path, command, named):
    """What the shell runs: the console script and ``python -m`` exit 2 with the one line (the table above
    calls the same functions in-process)."""
    command = [c.format(root=tmp_path) for c in command]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=Path(__file__).parents[2])
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    assert done.stderr.count("\n") == 1 and named.format(root=tmp_path) in done.stderr, done.stderr
