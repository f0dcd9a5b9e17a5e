"""Garbage on every topic of the graph, from a process of the host, while a real-time run goes on:
the run completes, no node dies, the platform tracks, each node counts what it refused, and the
bag's analysis leaves the garbage out.

The hostile node publishes, with each topic's own type and QoS (so that it matches every reader),
what a buggy or hostile process could: wrong lengths and names, NaN, absurd values, stamps off the
1 ms grid or far ahead, unsealed commands, JSON that does not parse or has the wrong schema, an
unsigned e-stop reset, /clock from another time, diagnostics with garbage levels. It never sends a
well-formed sealed command (it has no key) and never latches the e-stop (anyone may: that is not
garbage). Real time: the mode hardware runs in (the nodes there use the wall clock, so /clock
carries nothing they read). Starts ROS 2 processes in the test session's own DDS domain
(tests/conftest.py), loopback only.
"""
from __future__ import annotations

import threading

import numpy as np
import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

pytest.importorskip("rclpy")
from rps3_msgs_py import contract as c  # noqa: E402
from rps3_plant.attacks import HOSTILE  # noqa: E402

SECONDS = 11.0                 # of tracking: Eq. 52 judges the last 10 s
ROUND_EVERY = 0.05             # s between two rounds of garbage over every topic (~2000 messages/s)


class Hostile:
    """One round of garbage on every topic (rps3_plant.attacks.Garbage) every ROUND_EVERY s, from
    its own thread."""

    def __init__(self, node):
        from rps3_plant.attacks import Garbage
        self.garbage = Garbage(node)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)

    @property
    def sent(self) -> int:
        return self.garbage.sent

    def run(self) -> None:
        while not self.stop.is_set():
            self.garbage.round()
            self.stop.wait(ROUND_EVERY)


@pytest.fixture(scope="module")
def hostile_run(tmp_path_factory):
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rps3.launcher import GraphLauncher, Platform
    from rps3_graph.run import RunOptions
    run = tmp_path_factory.mktemp("garbage") / "run"
    launcher = GraphLauncher(RunOptions(clock_mode="real_time", duration=SECONDS), ["PID"], run,
                             [Platform("", run / "bag")], progress=lambda _: None)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(HOSTILE, context=context)
    hostile = Hostile(node)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    try:
        launcher.start()
        hostile.thread.start()            # from before the run's first sample to after its last
        launcher.wait(timeout=300)        # LaunchError if a node dies or the run does not end
        launcher.wait_recorded()
    finally:
        hostile.stop.set()
        hostile.thread.join(timeout=5)
        codes = launcher.shutdown()
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
    return run, codes, hostile.sent


def _node_diagnostics(bag) -> dict:
    """Newest /diagnostics values per node of the graph (the hostile's own statuses left out)."""
    from rps3.bag import read_messages
    newest = {}
    for _, _, msg in read_messages(bag, {c.DIAGNOSTICS_TOPIC.name}):
        for status in msg.status:
            if HOSTILE in status.name:
                continue
            newest[status.name.split("/")[-1].split(".")[-1].split(":")[-1].strip()] = \
                {kv.key: kv.value for kv in status.values}
    return newest


def test_the_run_completes_under_garbage_on_every_topic_and_no_node_dies(hostile_run):
    run, codes, sent = hostile_run
    print(f"\n{sent} garbage messages sent over {len(c.TOPICS)} topics; exit codes {codes}")
    assert sent > 1000
    assert all(code == 0 for code in codes.values()), codes


def test_every_node_counts_what_it_refused(hostile_run):
    run, _, _ = hostile_run
    diagnostics = _node_diagnostics(run / "bag")
    refused = {}
    for node in ("plant", "controller", "trajectory", "estimator", "identification", "sequencer"):
        values = diagnostics.get(node)
        assert values is not None, f"no /diagnostics from {node} in the bag: {sorted(diagnostics)}"
        refused[node] = int(values.get("rejected_messages", 0))
    print("\nrefused per node: " + ", ".join(f"{n} {v}" for n, v in refused.items()))
    assert all(v > 0 for v in refused.values()), refused


def test_the_platform_tracks_and_the_tables_leave_the_garbage_out(hostile_run):
    from rps3.commands.analyze import analyze_bag
    run, _, _ = hostile_run
    result, stats = analyze_bag(run / "bag")
    errors = result.controllers["PID"].errors
    # generous: PID on the wall clock gives 5.1 / 5.5 / 6.4 % of the amplitude without garbage
    # (as in process); the flood costs the 2 cores and the controller a hold or two; a platform held
    # at null would be at about 70 %, one driven by garbage far beyond
    for axis in ("roll", "pitch", "heave"):
        assert errors[axis]["e_rms_rel"] < 0.25, (axis, errors[axis])
        assert np.isfinite(errors[axis]["e_F"])
    print("\nPID e_rms (% of amplitude): "
          + " / ".join(f"{errors[a]['e_rms_rel'] * 100:.2f}" for a in ("roll", "pitch", "heave"))
          + f"; analysis left out: {stats}")
