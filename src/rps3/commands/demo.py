"""``rps3 demo``: the paper's experiment on the ROS 2 graph with its defaults.

Identification on the excitation trajectory with the controller on PID, the ``identify``
service call, theta_0 to estimator and controller, the switch to ARCPI, tracking of the compound
sine with the 50 kg load; then Tables 3/4, tables.json and the figures from the recorded bag.
Same options as ``rps3 launch`` (add ``--controllers SMC ARC ARCPI`` for the paper's comparison).
"""
from __future__ import annotations


def register(subparsers) -> None:
    from .launch import add_run_arguments, main
    p = subparsers.add_parser("demo", help="the paper's experiment on the ROS 2 graph (defaults)",
                              description=__doc__,
                              formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    add_run_arguments(p)
    p.set_defaults(func=main)
