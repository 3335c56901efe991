"""The ``atloc`` command: help, info, error handling."""

import json
import subprocess
import sys

import pytest

from atloc.cli import main


def test_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "info" in out


def test_no_command_prints_help(capsys):
    assert main([]) == 0
    assert "usage: atloc" in capsys.readouterr().out


def test_info_json(capsys):
    assert main(["info", "--json", "--no-measure"]) == 0
    info = json.loads(capsys.readouterr().out)
    import torch
    assert info["torch"] == torch.__version__
    assert info["torch_threads"] == torch.get_num_threads()
    assert isinstance(info["bf16_fast_cpu"], bool)
    assert info["precision_auto"] in ("bf16", "fp32")
    assert "matmul_1024_ms" not in info


def test_info_measures_bf16(capsys):
    assert main(["info", "--json"]) == 0
    timing = json.loads(capsys.readouterr().out)["matmul_1024_ms"]
    assert timing["fp32"] > 0 and timing["bf16"] > 0
    assert timing["bf16_speedup"] == pytest.approx(timing["fp32"] / timing["bf16"], rel=0.05)


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "atloc", "info", "--no-measure"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "torchvision" in out.stdout


def test_atloc_error_is_one_line_without_traceback(monkeypatch, capsys):
    from atloc.cli import info
    from atloc.errors import AtLocError

    def boom(measure):
        raise AtLocError("/some/file: broken")
    monkeypatch.setattr(info, "environment_info", boom)
    assert main(["info"]) == 2
    err = capsys.readouterr().err
    assert err == "atloc info: error: /some/file: broken\n"
