"""Container: several graph nodes in one process, on one EventsExecutor (ROS 2 composition).

``ros2 run rps3_graph container --nodes plant,trajectory,controller --ros-args ...`` builds the
named nodes (rps3_msgs_py.contract.GRAPH_NODES) in this process with the process's ROS arguments
(one parameters file, namespace and remappings for all of them) and spins them together
(rps3_graph.process.run_nodes). They exchange the same topics as separate processes do; Fast DDS
hands a message between two of them inside the process, without the shared-memory transport,
its receive thread or a wake-up of another process, which on this 2-core VM is most of what a
lockstep step costs (README, "Graph timing"). What composition gives up: a node that crashes,
or is killed, takes its container with it; the launcher supervises the container as one process.

Every node runs alone just as well with its own executable; which nodes share a process is the
launcher's choice (``containers`` in rps3/config/graph.yaml, ``rps3 launch --layout``).
"""
from __future__ import annotations

import argparse
import importlib
import sys

from rps3_msgs_py import contract as c
from .process import run_nodes


def node_factories(names: list[str]) -> list:
    """The node classes of ``names`` (graph node names), in the order given.

    The order matters: for a message several nodes of the container read, the readers created
    first are served first, so the launcher lists the most urgent node first (the controller
    before the estimator and the recorder: rps3.config.graph)."""
    specs = [c.node_spec(name) for name in names]
    if len(set(names)) != len(names):
        raise ValueError(f"--nodes {','.join(names)}: a node is named twice")
    return [getattr(importlib.import_module(spec.module), spec.node_class) for spec in specs]


def main(args=None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    parser = argparse.ArgumentParser(prog="container", description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", required=True,
                        help="comma-separated graph node names, e.g. plant,controller")
    options = parser.parse_args(argv[:len(argv) - len(ros_args)])
    try:
        factories = node_factories([n for n in options.nodes.split(",") if n])
        if not factories:
            raise ValueError("--nodes: no node named")
    except ValueError as exc:
        print(f"container: {exc}", file=sys.stderr)
        return 2
    return run_nodes(factories, ["container"] + ros_args)


if __name__ == "__main__":
    sys.exit(main())
