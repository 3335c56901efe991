"""``atloc info``: versions, threads, bf16 speed, GPUs."""

from __future__ import annotations

import argparse
import json


def run(args: argparse.Namespace) -> int:
    from atloc.environment import environment_info

    info = environment_info(measure=not args.no_measure)
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    for key, value in info.items():
        if isinstance(value, dict):
            value = ", ".join(f"{k} {v}" for k, v in value.items())
        elif isinstance(value, list):
            value = ", ".join(value) or "none"
        print(f"{key:18s} {value}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("info", help="versions, torch threads, bf16 speed on this CPU, GPUs")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-measure", action="store_true", help="skip the short bf16 vs fp32 matmul timing")
    p.set_defaults(func=run)
