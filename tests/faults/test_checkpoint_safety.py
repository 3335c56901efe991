"""A checkpoint is data, never code: every loader refuses a pickle that would run code, before it runs.

``test_no_loader_unpickles_freely`` reads the source of every package for
calls that could unpickle arbitrary objects; the other tests feed a crafted
file to each way a checkpoint or weights file gets in (a run's
``--checkpoint``, the original release's files, the ImageNet weights in the
hub cache) and check that the payload never ran.
"""

from __future__ import annotations

import ast
import os
from pathlib import Path

import pytest
import torch

from atloc.errors import AtLocError

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("atloc", "explain", "views", "app", "benchmarks", "scripts")


class Payload:
    """Unpickling this runs ``touch <marker>``."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


@pytest.fixture
def crafted(tmp_path) -> tuple[Path, Path]:
    """(a torch.save file whose state dict unpickles to code, the marker that code would create)."""
    marker = tmp_path / "PAYLOAD_RAN"
    path = tmp_path / "crafted.pt"
    torch.save({"format": "atloc-run-checkpoint/1", "epoch": 0, "model_name": "atloc",
                "model_state_dict": {"fc_xyz.weight": Payload(marker)}}, path)
    return path, marker


def _calls(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            yield node, ast.unparse(node.func)


def test_no_loader_unpickles_freely():
    problems = []
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            for call, name in _calls(ast.parse(path.read_text())):
                where = f"{path.relative_to(REPO)}:{call.lineno}"
                kwargs = {k.arg: ast.unparse(k.value) for k in call.keywords}
                if name == "torch.load" and kwargs.get("weights_only") != "True":
                    problems.append(f"{where}: torch.load without weights_only=True")
                if name in ("pickle.load", "pickle.loads", "torch.jit.load", "dill.load", "joblib.load"):
                    problems.append(f"{where}: {name}")
                if name in ("np.load", "numpy.load") and kwargs.get("allow_pickle", "False") != "False":
                    problems.append(f"{where}: np.load with allow_pickle")
    assert problems == []


def _never_ran(marker: Path) -> None:
    assert not marker.exists(), "the crafted file's payload ran"


def test_read_torch_file_refuses_it_naming_the_global(crafted):
    from atloc.models.torch_file import read_torch_file

    path, marker = crafted
    with pytest.raises(AtLocError, match=r"not loaded: holds Python objects beyond tensors \(posix.system\)") as info:
        read_torch_file(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)
    _never_ran(marker)


def test_an_original_release_checkpoint_is_refused(crafted):
    from atloc.models.release_checkpoint import load_original_checkpoint

    path, marker = crafted
    with pytest.raises(AtLocError, match="beyond tensors"):
        load_original_checkpoint(path)
    _never_ran(marker)


def test_imagenet_weights_in_the_hub_cache_are_refused(crafted, tmp_path, monkeypatch):
    from atloc.models import backbone, build_model

    path, marker = crafted
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    weights = backbone.imagenet_weights_path()
    weights.parent.mkdir(parents=True)
    weights.write_bytes(path.read_bytes())
    with pytest.raises(AtLocError, match="beyond tensors") as info:
        build_model("atloc", pretrained="on")
    assert str(weights) in str(info.value) and "\n" not in str(info.value)
    _never_ran(marker)


@pytest.mark.parametrize("entry", ["explain.cache", "views.rerun_view", "explain.saliency"])
def test_explain_and_the_viewers_refuse_it_as_a_run_checkpoint(evaluated_run, crafted, entry, capsys):
    import importlib

    path, marker = crafted
    code = importlib.import_module(entry).COMMAND.cli(["--run", str(evaluated_run), "--seq", "LOOP1", "--checkpoint",
                                               str(path)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and str(path) in err and "beyond tensors" in err, err
    _never_ran(marker)


def test_the_app_refuses_it_and_shows_why(evaluated_run, crafted, tmp_path):
    """The app opens a run's own checkpoints: a crafted best.pt in a run under its folder."""
    from app.runs import open_app_run

    from tests.helpers import link_copy

    path, marker = crafted
    folder = tmp_path / "runs"
    run = link_copy(evaluated_run, folder / "evil")
    for name in ("best.pt", "last.pt"):
        (run / "checkpoints" / name).unlink()
        (run / "checkpoints" / name).write_bytes(path.read_bytes())
    opened = open_app_run(folder, "evil")
    assert opened.run is None and "beyond tensors" in opened.error and "\n" not in opened.error
    _never_ran(marker)
