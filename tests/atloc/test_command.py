"""atloc.command: flags passed by keyword, one parser per analysis for both spellings, the shared switches."""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import inspect
import os
import subprocess
import sys
from pathlib import Path

import pytest

from atloc.cli import main as atloc_main
from atloc.cli import ANALYSES, command_for, command_name, leaves
from atloc.command import (
    Command,
    OneLineErrorParser,
    UsageError,
    add_out_argument,
    add_seq_argument,
    add_progress_argument,
    add_run_arguments,
    call_main,
    non_negative_int,
    positive_int,
    run_cli,
    tcp_port,
)

VIEWERS = ("views.rerun_view", "views.viser_view")


def _dests(parser: argparse.ArgumentParser) -> set[str]:
    return {a.dest for a in parser._actions if a.dest not in ("help", argparse.SUPPRESS)}


def test_call_main_passes_each_flag_to_its_namesake_whatever_the_order():
    def main(first: int, second: str = "b", third: bool = False):
        return first, second, third

    args = argparse.Namespace(third=True, second="x", first=3)  # the parser's order is not main's
    assert call_main(main, args) == (3, "x", True)


def test_call_main_refuses_a_flag_main_does_not_take():
    def main(run, seq=None):
        return run

    with pytest.raises(TypeError, match="no parameter for flag destination.*frames"):
        call_main(main, argparse.Namespace(run="r", seq=None, frames=[1]))
    assert call_main(main, argparse.Namespace(run="r", func=print), ignore=("func",)) == "r"


def test_call_main_hands_unknown_flags_to_a_main_that_takes_any_keyword():
    def main(run, **rest):
        return run, rest

    assert call_main(main, argparse.Namespace(run="r", frames=[1])) == ("r", {"frames": [1]})


@pytest.mark.parametrize("words", sorted(leaves()), ids=" ".join)
def test_every_flag_of_every_atloc_command_names_a_parameter_of_its_main(words):
    """Every command of ``atloc`` is a Command whose parser and ``main`` cannot drift: each destination is a
    parameter, each required parameter a flag (``atloc train`` and ``demo`` take their dataclass's fields)."""
    command = command_for(words)
    params = inspect.signature(command.main).parameters
    dests = _dests(command.parser())
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        assert dests and all("." in d or d.isidentifier() for d in dests)
        return
    assert dests <= set(params), dests - set(params)
    required = {n for n, p in params.items() if p.default is inspect.Parameter.empty}
    assert required <= dests, required - dests


@pytest.mark.parametrize("module", [f"explain.{m}" for m in ANALYSES] + list(VIEWERS))
def test_every_flag_of_every_command_names_a_parameter_of_its_main(module):
    """The parser and ``main`` cannot drift: each destination is a parameter, each required parameter a flag."""
    mod = importlib.import_module(module)
    params = inspect.signature(mod.main).parameters
    dests = _dests(mod.COMMAND.parser())
    assert dests <= set(params), dests - set(params)
    required = {n for n, p in params.items() if p.default is inspect.Parameter.empty}
    assert required <= dests, required - dests


@pytest.mark.parametrize("name", ANALYSES)
def test_atloc_explain_has_exactly_the_flags_of_python_m_explain(name, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "1000")  # no wrapping: the two program names differ in length
    with pytest.raises(SystemExit):
        importlib.import_module(f"explain.{name}").COMMAND.cli(["--help"])
    module_help = capsys.readouterr().out
    with pytest.raises(SystemExit) as done:
        atloc_main(["explain", command_name(name), "--help"])
    assert done.value.code == 0
    atloc_help = capsys.readouterr().out
    assert f"atloc explain {command_name(name)}" in atloc_help and "--help" in module_help
    assert atloc_help.replace(f"atloc explain {command_name(name)}", "PROG") == \
        module_help.replace(f"python -m explain.{name}", "PROG")


def test_atloc_explain_calls_main_with_the_module_parsers_values(monkeypatch, tmp_path):
    import explain.feature_distance as fd

    seen = []
    monkeypatch.setattr(fd, "COMMAND", dataclasses.replace(fd.COMMAND, main=lambda **kw: seen.append(kw)))
    argv = ["--seq", "LOOP1", "--run", str(tmp_path / "a"), "--run", str(tmp_path / "b"), "--start", "7",
            "--normalise", "none", "--no-progress"]
    assert atloc_main(["explain", "feature-distance", *argv]) == 0
    assert atloc_main(["-v", "explain", "feature_distance", *argv]) == 0  # atloc's own flag before, the alias
    assert fd.COMMAND.cli(argv) == 0
    assert seen[0] == seen[1] == seen[2]
    assert seen[0]["runs"] == [tmp_path / "a", tmp_path / "b"] and seen[0]["start"] == 7
    assert seen[0]["progress"] is False and seen[0]["normalise"] == "none"


def test_atloc_explain_errors_are_one_line_with_its_own_name(capsys):
    assert atloc_main(["explain", "neighbours", "--run", "r", "--seq", "L", "--frame", "3", "--k", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("atloc explain neighbours: error: argument --k: 0 is below 1")
    assert atloc_main(["explain", "nope"]) == 2
    assert "invalid choice: 'nope'" in capsys.readouterr().err
    assert atloc_main(["explain"]) == 2  # no analysis: the list, not a traceback
    assert "feature-distance" in capsys.readouterr().out


@pytest.mark.parametrize("module", [f"explain.{m}" for m in ANALYSES] + ["views.rerun_view"])
def test_every_long_running_command_has_the_same_progress_switch(module):
    parser = importlib.import_module(module).COMMAND.parser()
    action = next(a for a in parser._actions if a.dest == "progress")
    assert action.option_strings == ["--progress", "--no-progress"] and action.default is True


def test_a_command_exits_with_its_mains_status_or_zero_and_parses_with_its_own_parser(capsys):
    def main(code: int = 0, flag: bool = False):
        return code if not flag else {"a": "dict"}

    def add_flags(parser):
        parser.add_argument("--code", type=int, default=0)
        parser.add_argument("--flag", action="store_true")

    command = Command(main, add_flags)
    assert command.prog == f"python -m {__name__}" and command.parser("x y").prog == "x y"
    assert command.cli(["--code", "3"]) == 3 and command.cli(["--flag"]) == 0 and command.cli([]) == 0
    assert command.cli(["--code", "x"], prog="atloc t") == 2
    assert capsys.readouterr().err.startswith("atloc t: error: argument --code: invalid int value")


def test_python_m_names_the_module_in_usage_and_errors(tmp_path):
    """Run as ``python -m pkg.tool``, ``main`` is defined in ``__main__``: the usage still names ``pkg.tool``."""
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "tool.py").write_text(
        '"""A tool."""\nfrom atloc.command import Command\n\n\ndef main(k: int = 1):\n    return k\n\n\n'
        'COMMAND = Command(main, lambda p: p.add_argument("--k", type=int, default=1))\n\n'
        'if __name__ == "__main__":\n    COMMAND.run_as_main()\n')
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(Path(__file__).resolve().parents[2])])}
    shown = subprocess.run([sys.executable, "-m", "pkg.tool", "--help"], capture_output=True, text=True, env=env,
                           cwd=tmp_path)
    assert shown.returncode == 0 and shown.stdout.startswith("usage: python -m pkg.tool") and "A tool." in shown.stdout
    refused = subprocess.run([sys.executable, "-m", "pkg.tool", "--k", "x"], capture_output=True, text=True, env=env,
                             cwd=tmp_path)
    assert refused.returncode == 2 and refused.stderr.startswith("python -m pkg.tool: error: argument --k")
    assert subprocess.run([sys.executable, "-m", "pkg.tool", "--k", "4"], env=env, cwd=tmp_path).returncode == 4


def test_the_shared_flags_and_validators():
    parser = OneLineErrorParser(prog="p")
    add_run_arguments(parser, many=True)
    add_progress_argument(parser)
    add_seq_argument(parser, many=True)
    add_out_argument(parser, "RUN/explain/x")
    args = parser.parse_args(["--seq", "A", "B", "--out", "o"])
    assert args.seq == ["A", "B"] and str(args.out) == "o"
    one = OneLineErrorParser(prog="q")
    add_seq_argument(one, required=True)
    add_out_argument(one, Path("runs/demo"))
    args = one.parse_args(["--seq", "A"])
    assert args.seq == "A" and args.out == Path("runs/demo")
    with pytest.raises(UsageError):
        one.parse_args(["--seq", "A", "B"])
    args = parser.parse_args(["--run", "a", "--run", "b", "--no-progress"])
    assert [str(p) for p in args.runs] == ["a", "b"] and args.progress is False and args.checkpoint == "auto"
    assert parser.parse_args([]).runs is None  # the demo's runs are the analysis's default, not the parser's
    assert positive_int("3") == 3 and non_negative_int("0") == 0 and tcp_port("65535") == 65535
    for fn, bad in ((positive_int, "0"), (non_negative_int, "-1"), (tcp_port, "65536"), (positive_int, "x")):
        with pytest.raises(argparse.ArgumentTypeError):
            fn(bad)


def test_run_cli_turns_an_unknown_flag_into_one_line(capsys):
    parser = OneLineErrorParser(prog="python -m x")
    parser.add_argument("--k", type=positive_int, default=1)
    assert run_cli(lambda k: None, parser, ["--k", "0"]) == 2
    assert capsys.readouterr().err.strip() == "python -m x: error: argument --k: 0 is below 1 (see python -m x --help)"
    assert run_cli(lambda k: None, parser, ["--k", "2"]) == 0


def test_exit_process_keeps_the_status_output_and_atexit_handlers_and_skips_the_final_collection():
    """The exit status and buffered output arrive, atexit handlers run (after the freeze: what was alive is set
    aside, so the interpreter's last collection has nothing of it to walk)."""
    code = ("import atexit, gc, sys\nfrom atloc.command import exit_process\n"
            "atexit.register(lambda: print('atexit frozen', gc.get_freeze_count() > 1000))\n"
            "sys.stdout.write('buffered ')\nexit_process(3)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 3 and out.stdout == "buffered atexit frozen True\n", (out.stdout, out.stderr)


@pytest.mark.parametrize("entry", [["-m", "atloc"], ["-c", "from atloc.cli import entry_point; entry_point()"]])
def test_both_atloc_entry_points_exit_with_the_command_status(entry, tmp_path):
    out = subprocess.run([sys.executable, *entry, "eval", str(tmp_path / "nope")], capture_output=True, text=True)
    assert out.returncode == 2 and out.stderr.strip().endswith(f"{tmp_path / 'nope'}: no such run directory")
