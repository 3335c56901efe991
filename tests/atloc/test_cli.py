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
    listed = out.split("COMMAND", 1)[1]
    for name in ("info", "synth", "data", "train", "eval", "import", "demo", "explain", "view", "app"):
        assert f"\n    {name} " in listed, name


def test_a_command_builds_only_its_own_parser():
    """``atloc eval`` does not import the scene generators (``atloc synth`` reads its defaults from them) nor any
    other command's module; ``-v`` before the command and ``import`` (module ``release_import``) find theirs."""
    code = ("import sys\nfrom atloc.cli import build_parser, command_for, split_command_words\n"
            "for argv in (['eval', 'RUN'], ['-v', 'eval', 'RUN', '--seq', 'LOOP1']):\n"
            "    ours, rest = split_command_words(argv)\n"
            "    assert ours[-1] == 'eval' and rest[0] == 'RUN'\n"
            "    assert build_parser().parse_args(ours).command == 'eval'\n"
            "    assert command_for(['eval']).parser().parse_args(rest).run.name == 'RUN'\n"
            "assert command_for(['import']).main.__module__ == 'atloc.cli.release_import'\n"
            "print(sorted(m for m in sys.modules if m.startswith(('atloc.cli.', 'atloc.data.synth'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert eval(out.stdout) == ["atloc.cli.data", "atloc.cli.dataclass_args", "atloc.cli.eval",
                                "atloc.cli.release_import"]


def test_an_unknown_command_is_refused_naming_the_commands(capsys):
    assert main(["evaluate", "RUN"]) == 2
    err = capsys.readouterr().err
    assert "evaluate" in err and "eval" in err.replace("evaluate", "") and "synth" in err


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
    info = json.loads(capsys.readouterr().out)
    timing = info["matmul_1024_ms"]
    assert timing["fp32"] > 0 and timing["bf16"] > 0 and timing["bf16_speedup"] > 0
    assert info["cpu"] and set(info["cpu_flags"]) <= {"avx2", "avx512f", "avx512_bf16", "amx_bf16"}


def test_matmul_timing_measures_the_work():
    """A matmul with 64x the work must take clearly longer: the timer times the multiplication, not a constant
    (the bound is loose: small products are overhead-bound and the machine may be busy)."""
    import torch
    from atloc.precision import time_matmul
    small, large = time_matmul(torch.float32, n=256, repeats=20), time_matmul(torch.float32, n=1024, repeats=5)
    assert large > 2 * small


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "atloc", "info", "--no-measure"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "torchvision" in out.stdout


def test_atloc_error_is_one_line_without_traceback(monkeypatch, capsys):
    from atloc import environment
    from atloc.errors import AtLocError

    def boom(measure):
        raise AtLocError("/some/file: broken")
    monkeypatch.setattr(environment, "environment_info", boom)  # (atloc info imports it when it runs)
    assert main(["info"]) == 2
    err = capsys.readouterr().err
    assert err == "atloc info: error: /some/file: broken\n"


def test_the_eval_command_offers_every_protocol():
    """atloc eval's --protocol choices (written out: the parser is built without torch) are atloc.evaluate's."""
    from atloc.cli import command_for
    from atloc.evaluate import PROTOCOLS

    action = next(a for a in command_for(["eval"]).parser()._actions if "--protocol" in a.option_strings)
    assert tuple(action.choices) == PROTOCOLS
