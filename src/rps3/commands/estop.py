"""``rps3 estop engage|reset``: latch the platform's e-stop, or reset it with the run's key
(rps3_plant.estop; the same as ``ros2 run rps3_plant estop``)."""
from __future__ import annotations


def register(subparsers) -> None:
    from rps3_plant.estop import __doc__ as doc, add_arguments
    parser = subparsers.add_parser("estop", help="latch the e-stop, or reset it with the run's key",
                                   description=doc)
    add_arguments(parser)
    parser.set_defaults(func=_run)


def _run(args) -> int:
    from rps3_plant.estop import run
    return run(args)
