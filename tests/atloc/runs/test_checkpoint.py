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


def test_opening_for_the_weights_maps_the_file_and_reads_the_same_tensors(trained_run, tmp_path):
    """``load_checkpoint`` (not for resuming) maps ``last.pt``: its tensors equal a full read's, are backed by the
    file rather than copied out of it; an older, non-zip torch file is read whole by the same call."""
    from atloc.models.torch_file import read_torch_file

    last = RunDir(trained_run).last
    mapped, read = load_checkpoint(last, "atloc"), torch.load(last, weights_only=True)
    assert mapped["model_state_dict"].keys() == read["model_state_dict"].keys()
    assert all(torch.equal(mapped["model_state_dict"][k], v) for k, v in read["model_state_dict"].items())
    assert all(torch.equal(a, b) for a, b in zip(mapped["optim_state_dict"]["state"][0].values(),
                                                 read["optim_state_dict"]["state"][0].values()))
    weight = mapped["model_state_dict"]["feature_extractor.conv1.weight"]
    if os.path.exists("/proc/self/maps"):  # Linux: the tensor's storage lies in a mapping of last.pt
        spans = [tuple(int(x, 16) for x in line.split()[0].split("-"))
                 for line in open("/proc/self/maps").read().splitlines() if line.endswith(str(last.resolve()))]
        assert any(lo <= weight.data_ptr() < hi for lo, hi in spans), spans
    legacy = tmp_path / "legacy.pt"
    torch.save({"w": torch.arange(4.0)}, legacy, _use_new_zipfile_serialization=False)
    assert torch.equal(read_torch_file(legacy, mmap=True)["w"], torch.arange(4.0))
