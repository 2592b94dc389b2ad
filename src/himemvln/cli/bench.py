"""``himemvln bench ...``: benchmarks that print figures (speed and quality targets)."""

from __future__ import annotations

import argparse
import importlib
from typing import Any

from himemvln.cli.common import print_help

# Each module exposes ``register(subparsers)``, like the top-level commands.
BENCH_MODULES: tuple[str, ...] = (
    "himemvln.bench.eval",
    "himemvln.bench.agent",
    "himemvln.bench.memory",
    "himemvln.bench.prompt",
    "himemvln.bench.perception",
    "himemvln.bench.waypoints",
    "himemvln.bench.render",
    "himemvln.bench.render_mesh",
    "himemvln.bench.serve",
    "himemvln.bench.habitat",
    "himemvln.bench.executor",
)


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "bench",
        help="benchmarks: speed and quality figures",
        description="Benchmarks print measured figures and the targets they are held to.",
    )
    bench_sub = parser.add_subparsers(dest="bench", metavar="BENCH")
    for name in BENCH_MODULES:
        importlib.import_module(name).register(bench_sub)
    parser.set_defaults(func=lambda args: print_help(parser))
