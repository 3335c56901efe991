"""``atloc info``: versions, threads, bf16 speed, GPUs."""

from __future__ import annotations

import argparse
import json

from atloc import environment
from atloc.command import Command


def info(as_json: bool = False, no_measure: bool = False) -> int:
    """Print the environment report (``atloc.environment.environment_info``), as a table or one JSON object."""
    report = environment.environment_info(measure=not no_measure)
    if as_json:
        print(json.dumps(report, indent=2))
        return 0
    for key, value in report.items():
        if isinstance(value, dict):
            value = ", ".join(f"{k} {v}" for k, v in value.items())
        elif isinstance(value, list):
            value = ", ".join(value) or "none"
        print(f"{key:18s} {value}")
    return 0


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The flags of ``info``."""
    parser.add_argument("--json", dest="as_json", action="store_true", help="print one JSON object")
    parser.add_argument("--no-measure", action="store_true", help="skip the short bf16 vs fp32 matmul timing")


COMMAND = Command(info, add_flags, description="Versions, torch threads, bf16 speed on this CPU, GPUs.")
