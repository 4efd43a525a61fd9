"""``guidenav bench teach|localize|repeat``: the benchmarks of bench/, from an installed package."""

from __future__ import annotations

import argparse
import importlib

from guidenav.arguments import add_parser

BENCHMARKS = {
    "teach": "teach map building: frames/s per descriptor and MB per keyframe",
    "localize": "per-frame cost of descriptor + filter + features + pose for 0.1/1/10 km maps",
    "repeat": "per-stage and end-to-end latency of the repeat loop at 320x240",
}


def register(sub) -> None:
    parser = add_parser(sub, "bench", "run a benchmark and print what it measured")
    parser.add_argument(
        "name",
        choices=sorted(BENCHMARKS),
        help="; ".join(f"{k}: {v}" for k, v in BENCHMARKS.items()),
    )
    parser.add_argument(
        "args",
        nargs=argparse.REMAINDER,
        help="arguments for the benchmark (see `guidenav bench NAME --help`)",
    )
    parser.set_defaults(func=_run)


def _run(args) -> int:
    module = importlib.import_module(f"guidenav.eval.benchmarks.{args.name}")
    return int(module.main(args.args) or 0)
