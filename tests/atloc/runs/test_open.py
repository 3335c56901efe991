"""open_run: a run opens from anywhere, says where it looked when its data moved, picks the right checkpoint."""

import json
import shutil

import pytest

from atloc.cli import main
from atloc.errors import AtLocError
from atloc.runs import RunDir, TrainConfig, open_run
from atloc.runs.open import choose_checkpoint
from atloc.train.loop import train

from tests.helpers import tiny_args, tiny_config


def test_train_in_one_folder_evaluate_from_another(tiny_street, cache_dir, tmp_path, monkeypatch, capsys):
    project, elsewhere = tmp_path / "project", tmp_path / "elsewhere"
    shutil.copytree(tiny_street, project / "data")
    elsewhere.mkdir()
    monkeypatch.chdir(project)
    # every path given relative to the training folder
    assert main(tiny_args("data", "runs/a", cache_dir, "--epochs", "1")) == 0
    recorded = json.loads((project / "runs" / "a" / "config.json").read_text())
    assert recorded["data"]["root"] == str(project / "data") and recorded["out"] == str(project / "runs" / "a")
    monkeypatch.chdir(elsewhere)
    capsys.readouterr()
    assert main(["eval", str(project / "runs" / "a"), "--seq", "LOOP1", "--workers", "0", "--no-progress"]) == 0
    assert "overall" in capsys.readouterr().out
    assert not (elsewhere / "data").exists()  # nothing generated where the user stands


def test_moved_data_names_both_paths_and_root_overrides(tiny_street, cache_dir, tmp_path, copy_run, capsys):
    data = tmp_path / "data"
    shutil.copytree(tiny_street, data)
    run = tmp_path / "run"
    train(tiny_config(data, run, cache_dir, epochs=1))
    moved = tmp_path / "moved"
    data.rename(moved)
    capsys.readouterr()
    assert main(["eval", str(run), "--seq", "LOOP1", "--workers", "0", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(data) in err and str(RunDir(run).config) in err and "--root" in err
    assert main(["eval", str(run), "--seq", "LOOP1", "--root", str(moved), "--workers", "0", "--no-progress"]) == 0
    assert json.loads(RunDir(run).metrics.read_text())["data_root"] == str(moved)
    # a config written before absolute paths (schema 1, a relative root): the message shows what was tried
    cfg = json.loads(RunDir(run).config.read_text())
    cfg["data"]["root"] = "data/embedded-elsewhere"
    del cfg["schema"]
    RunDir(run).config.write_text(json.dumps(cfg))
    with pytest.raises(AtLocError, match=r"data root data/embedded-elsewhere recorded in .*config.json \(tried /"):
        open_run(run)


def test_the_opened_run_holds_what_readers_need(trained_run):
    run = open_run(trained_run)
    assert run.model is not None and not run.model.training
    assert run.config.model == "atloc" and run.checkpoint_path == RunDir(trained_run).best
    assert len(run.digest) == 16 and run.digest == open_run(trained_run, "best").digest
    assert run.digest != open_run(trained_run, "last").digest  # another file, another key
    index = run.index("test", ["LOOP1"])
    folder = index.sequences[0].name
    assert run.label(folder, index) == f"LOOP1 ({folder})" and run.stem(folder, index) == f"LOOP1_{folder}"
    sample = run.dataset(index, progress=False)[0]
    assert tuple(sample["image"].shape) == (32, 32, 3)


def test_auto_checkpoint_follows_the_validation(trained_run, copy_run):
    rd = RunDir(trained_run)
    cfg = TrainConfig.load(rd.config)
    assert cfg.data.val_fraction > 0 and choose_checkpoint(rd, cfg, "auto") == rd.best  # held-out frames
    cfg.data.val_fraction = 0.0
    assert choose_checkpoint(rd, cfg, "auto") == rd.last  # no validation: no best to trust
    cfg.schema, cfg.data.val_fraction = 1, 0.1
    assert choose_checkpoint(rd, cfg, "auto") == rd.last  # old runs validated on the test split
    cfg.data.val_seqs = ["2026-01-05-09-12-31"]
    assert choose_checkpoint(rd, cfg, "auto") == rd.best
    copy = RunDir(copy_run(trained_run))
    copy.best.unlink()
    with pytest.raises(AtLocError, match=r"best.pt: no such checkpoint \(checkpoints in .*: last.pt\)"):
        choose_checkpoint(copy, cfg, "best")


def test_not_a_run(tmp_path):
    with pytest.raises(AtLocError, match="no such run directory"):
        open_run(tmp_path / "absent")
    with pytest.raises(AtLocError, match="config.json: no such run configuration"):
        open_run(tmp_path)
