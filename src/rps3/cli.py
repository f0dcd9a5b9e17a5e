"""The ``rps3`` command line: one entry point with subcommands, as ``ros2`` has verbs.

Each subcommand lives in its own module under ``rps3.commands`` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (called with the parsed
arguments, returning an exit code). Modules are imported lazily by name so that ``rps3 --help``
stays fast and a subcommand's heavy imports (numba, rclpy) load only when it runs.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# Order of appearance in `rps3 --help`.
COMMAND_MODULES = ("simulate", "experiment", "montecarlo", "demo", "launch", "estop", "analyze", "bag", "cueing", "faults",
                   "bench")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rps3",
        description="Control stack for pneumatic 3-RPS motion platforms (Tao et al. 2017): "
                    "simulate the platform, run the paper's experiments, bring up the ROS 2 "
                    "graph, analyse recorded bags.")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"rps3.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"rps3.commands.{name}":
                continue  # subcommand not built yet
            raise
        module.register(sub)
    return parser


def _version() -> str:
    from rps3 import __version__
    return f"rps3 {__version__}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("rps3: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
