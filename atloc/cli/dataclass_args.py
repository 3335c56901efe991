"""Flags from nested dataclasses, one to one: a field ``batch_size`` becomes ``--batch-size``.

Nested dataclass fields are flattened (their names must stay unique), so
``TrainConfig.optim.lr`` is ``--lr``. Literal types become choices, bools
become ``--x/--no-x``, ``Optional[list[str]]`` takes one or more values.
A field with ``metadata={"cli": False}`` (bookkeeping such as a schema
version) gets no flag.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from pathlib import Path
from typing import Any


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _unwrap_optional(tp):
    if typing.get_origin(tp) is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return tp


def add_dataclass_arguments(parser: argparse.ArgumentParser, cls: type, path: tuple[str, ...] = (),
                            seen: set[str] | None = None) -> None:
    """Add one flag per leaf field of dataclass ``cls`` (recursively) to ``parser``."""
    seen = set() if seen is None else seen
    hints = typing.get_type_hints(cls)
    defaults = cls()
    group = parser.add_argument_group(cls.__name__) if path else parser
    for f in dataclasses.fields(cls):
        if not f.metadata.get("cli", True):
            continue
        tp = _unwrap_optional(hints[f.name])
        default = getattr(defaults, f.name)
        if dataclasses.is_dataclass(tp):
            add_dataclass_arguments(parser, tp, path + (f.name,), seen)
            continue
        if f.name in seen:
            raise ValueError(f"flag {_flag(f.name)} defined twice in {cls.__name__}")
        seen.add(f.name)
        dest = ".".join(path + (f.name,))
        help_ = f.metadata.get("help", "")
        kwargs: dict[str, Any] = {"dest": dest, "default": argparse.SUPPRESS}
        if tp is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
            help_ += f" (default: {'on' if default else 'off'})" if default is not None else ""
        elif typing.get_origin(tp) is typing.Literal:
            kwargs["choices"] = list(typing.get_args(tp))
            help_ += f" (default: {default})"
        elif typing.get_origin(tp) is list:
            kwargs["nargs"] = "+"
            kwargs["metavar"] = "NAME"
            kwargs["type"] = typing.get_args(tp)[0]
        else:
            kwargs["type"] = Path if tp is Path else tp
            kwargs["metavar"] = f.name.upper()
            help_ += f" (default: {default})" if default is not None else ""
        group.add_argument(_flag(f.name), help=help_, **kwargs)


class _RetiredFlag(argparse.Action):
    """A flag that was renamed: giving it is a one-line usage error that names the flag now."""

    def __init__(self, option_strings, dest, hint: str = "", **kwargs):
        super().__init__(option_strings, dest, nargs="?", help=argparse.SUPPRESS, **kwargs)
        self.hint = hint

    def __call__(self, parser, namespace, values, option_string=None):
        parser.error(f"{option_string} is gone: {self.hint}")


def add_retired_flag(parser: argparse.ArgumentParser, flag: str, hint: str) -> None:
    """Refuse ``flag`` (hidden from --help) with ``hint``, saying what replaced it."""
    parser.add_argument(flag, action=_RetiredFlag, hint=hint, dest=argparse.SUPPRESS, default=argparse.SUPPRESS)


def dataclass_from_args(cls: type, args: argparse.Namespace, base: Any = None) -> Any:
    """Build ``cls`` from the flags given on the command line over ``base`` (default: ``cls()``)."""
    obj = base if base is not None else cls()
    given = vars(args)
    for dest, value in given.items():
        parts = dest.split(".")
        target = obj
        for p in parts[:-1]:
            if not hasattr(target, p):
                break
            target = getattr(target, p)
        else:
            if dataclasses.is_dataclass(target) and parts[-1] in {f.name for f in dataclasses.fields(target)}:
                setattr(target, parts[-1], value)
    return obj
