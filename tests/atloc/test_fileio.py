"""Atomic writes: old or new content, never half; the temporaries of dead writers are removed, others' kept."""

from __future__ import annotations

import os
import subprocess

import pytest

from atloc.fileio import _HOST, atomic_path, remove_dead_temporaries, write_text_atomic


def _dead_pid() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def test_a_failed_write_keeps_the_old_content_and_leaves_no_temporary(tmp_path):
    path = write_text_atomic(tmp_path / "a.json", "old")
    with pytest.raises(RuntimeError):
        with atomic_path(path) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_the_temporary_names_host_and_process_and_keeps_the_suffix(tmp_path):
    with atomic_path(tmp_path / "store.npy") as tmp:
        assert tmp.name == f".store.{_HOST}-{os.getpid()}.tmp.npy"
        tmp.write_text("x")
    assert (tmp_path / "store.npy").read_text() == "x"


def test_only_the_temporaries_of_dead_processes_of_this_host_are_removed(tmp_path):
    dead, alive = _dead_pid(), os.getpid()
    names = {
        "dead": f".store.{_HOST}-{dead}.tmp.npy",
        "alive": f".store.{_HOST}-{alive}.tmp.npy",
        "other host": f".store.elsewhere-{dead}.tmp.npy",
        "other file": f".other.{_HOST}-{dead}.tmp.npy",
        "other suffix": f".store.{_HOST}-{dead}.tmp.json",
        "older format": f".store.{dead}.tmp.npy",  # written before the host was in the name
    }
    for name in names.values():
        (tmp_path / name).write_text("partial")
    removed = remove_dead_temporaries(tmp_path / "store.npy")
    assert sorted(p.name for p in removed) == sorted([names["dead"], names["older format"]])
    left = {p.name for p in tmp_path.iterdir()}
    assert left == set(names.values()) - {names["dead"], names["older format"]}


def test_the_next_writer_of_a_file_removes_what_a_killed_one_left(tmp_path):
    left = tmp_path / f".store.{_HOST}-{_dead_pid()}.tmp.npy"
    left.write_text("partial")
    with atomic_path(tmp_path / "store.npy") as tmp:
        tmp.write_text("whole")
    assert not left.exists() and (tmp_path / "store.npy").read_text() == "whole"


def test_json_written_has_no_nan_token_and_reads_back_with_any_json_reader(tmp_path):
    import json
    import math

    import numpy as np

    from atloc.fileio import json_safe, write_json_atomic

    data = {"nan": math.nan, "inf": -math.inf, "np": np.float32(0.25), "n": np.int64(7),
            "nested": [{"x": np.float64("nan")}, (1.0, math.nan)], "text": "NaN"}
    path = write_json_atomic(tmp_path / "x.json", data)
    text = path.read_text()
    assert "NaN" not in text.replace('"NaN"', "") and "Infinity" not in text
    back = json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))  # strict: no NaN
    assert back == {"nan": None, "inf": None, "np": 0.25, "n": 7, "nested": [{"x": None}, [1.0, None]], "text": "NaN"}
    assert json_safe(data)["np"] == 0.25 and type(json_safe(data)["np"]) is float
