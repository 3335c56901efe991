"""Run checkpoints: best.pt holds what inference needs, last.pt what resuming needs; pickled code is refused."""

import os

import pytest
import torch

from atloc.cli import main
from atloc.errors import CheckpointError
from atloc.runs import RunDir
from atloc.runs.checkpoint import load_checkpoint, save_checkpoint


def test_best_is_an_inference_checkpoint_last_can_resume(trained_run):
    rd = RunDir(trained_run)
    best, last = torch.load(rd.best, weights_only=True), torch.load(rd.last, weights_only=True)
    assert best["kind"] == "inference" and last["kind"] == "resume"
    assert not {"optim_state_dict", "scheduler_state_dict"} & set(best)
    assert {"model_state_dict", "criterion_state_dict", "config", "stats", "epoch", "model_name"} <= set(best)
    assert {"optim_state_dict", "scheduler_state_dict", "stats"} <= set(last)
    # Adam keeps two moments per weight: the resume checkpoint is about three times the inference one
    ratio = rd.last.stat().st_size / rd.best.stat().st_size
    assert 2.8 < ratio < 3.2, ratio
    weights = sum(v.numel() * v.element_size() for v in best["model_state_dict"].values())
    assert rd.best.stat().st_size < 1.02 * weights
    with pytest.raises(CheckpointError, match="an inference checkpoint .* resuming needs last.pt"):
        load_checkpoint(rd.best, "atloc", for_resume=True)


class _Payload:
    """Unpickling this runs ``os.system`` (if a loader allowed it): it would create the marker file."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_a_checkpoint_holding_code_is_refused_and_its_payload_never_runs(trained_run, tmp_path, capsys):
    marker = tmp_path / "payload-ran"
    evil = tmp_path / "evil.pt"
    good = torch.load(RunDir(trained_run).best, weights_only=True)
    save_checkpoint(evil, {**good, "extra": _Payload(marker)})
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(evil)
    assert str(info.value) == f"{evil}: not loaded: holds Python objects beyond tensors (posix.system)"
    capsys.readouterr()
    assert main(["eval", str(trained_run), "--checkpoint", str(evil), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "not loaded: holds Python objects beyond tensors" in err and err.count("\n") == 1
    assert "weights_only" not in err and "Traceback" not in err
    assert not marker.exists()
    # the same file loaded the unsafe way would have run it: the test's payload is real
    torch.load(evil, weights_only=False)
    assert marker.exists()


def test_a_checkpoint_of_another_model_names_both(trained_run, trained_basic_run):
    with pytest.raises(CheckpointError, match="holds a 'atloc-basic' model, the run trains 'atloc'"):
        load_checkpoint(RunDir(trained_basic_run).last, "atloc")
