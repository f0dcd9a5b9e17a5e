"""``rps3 bench <target>``: benchmarks that print figures (never timed unit tests).

Targets are modules under ``rps3.benchmarks`` that expose ``register(subparsers)``.
"""
from __future__ import annotations

import importlib

BENCH_MODULES = ("plant", "loop", "graph", "cueing")


def register(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="run a benchmark and print its figures",
                                   description=__doc__)
    targets = parser.add_subparsers(dest="target", metavar="TARGET")
    for name in BENCH_MODULES:
        try:
            module = importlib.import_module(f"rps3.benchmarks.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"rps3.benchmarks.{name}":
                continue
            raise
        module.register(targets)
    parser.set_defaults(func=lambda args: parser.print_help() or 2)
