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

import json
import math
import threading
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

pytest.importorskip("rclpy")
from rps3_msgs_py import contract as c  # noqa: E402

SECONDS = 11.0                 # of tracking: Eq. 52 judges the last 10 s
ROUND_EVERY = 0.05             # s between two rounds of garbage over every topic (~2000 messages/s)
HOSTILE = "hostile"            # the node's name: its /diagnostics statuses carry it
NAMES = {c.JOINT_STATES: c.ROD_NAMES, c.PRESSURES: c.PRESSURE_NAMES, c.ESTIMATES: c.ESTIMATE_NAMES,
         c.VALVE_VOLTAGES: c.VALVE_NAMES, c.GROUND_TRUTH: c.GROUND_TRUTH_NAMES,
         c.INITIAL_PARAMETERS: c.INITIAL_PARAMETER_NAMES}


def _joint_states(topic, stamp_ns: int) -> list:
    """Malformed JointStates for ``topic``, about the current sample time ``stamp_ns``."""
    from sensor_msgs.msg import JointState
    from rps3_msgs_py import ros
    names = list(NAMES[topic])
    n = len(names)
    field = "effort" if topic in (c.VALVE_VOLTAGES, c.PRESSURES) else "position"
    on_grid = stamp_ns - stamp_ns % c.CONTROL_PERIOD_NS
    absurd = ABSURD.get(topic, 1e12)         # beyond anything its sensor or source can give
    command = 5.0 if topic is c.VALVE_VOLTAGES else absurd    # a valve command is judged by its seal
    cases = [
        (on_grid, names[:-1], [1.0] * (n - 1), ""),                 # one short
        (on_grid, ["x"] * n, [1.0] * n, ""),                        # wrong names
        (on_grid, names, [math.nan] * n, ""),                       # NaN
        (on_grid, names, [absurd] * n, ""),                         # absurd
        (on_grid, names, [1e12] * n, ""),
        (on_grid + 123_457, names, [command] * n, ""),              # off the 1 ms grid
        (on_grid + 3_000_000_000, names, [command] * n, ""),       # 3 s ahead
        (on_grid, names, [command] * n, "epoch:7;seal:" + "0" * 32),   # a forged seal
        (on_grid, [], [], ""),                                      # empty
    ]
    out = []
    for stamp, case_names, values, frame in cases:
        msg = JointState()
        ros.set_stamp(msg.header, stamp)
        msg.header.frame_id = frame
        msg.name = case_names
        setattr(msg, field, values)
        out.append(msg)
    return out


def _desired(stamp_ns: int) -> list:
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from rps3_msgs_py import ros
    out = []
    for names, values in ((list(c.DESIRED_NAMES), [math.nan] * len(c.DESIRED_NAMES)),
                          (["x"], [0.0]), (list(c.DESIRED_NAMES), [1e9] * len(c.DESIRED_NAMES))):
        msg = JointTrajectory()
        ros.set_stamp(msg.header, stamp_ns - stamp_ns % c.CONTROL_PERIOD_NS)
        msg.joint_names = names
        point = JointTrajectoryPoint(positions=values, velocities=values, accelerations=values, effort=values)
        msg.points = [point]
        out.append(msg)
    out.append(JointTrajectory())                                   # no point at all
    return out


# What no sensor reads: a 1 m rod on a 0.2 m stroke, a negative absolute pressure, 11 V on a
# 0-10 V valve. (A plausible measurement is not garbage but a forgery: measurements are not
# sealed, docs/design.md "Threat model".)
ABSURD = {c.JOINT_STATES: 1.0, c.PRESSURES: -1e5, c.VALVE_VOLTAGES: 11.0}
JSON_GARBAGE = ["{not json", "[1, 2, 3]", '{"index": "zero"}', "", json.dumps({"state": "open"}),
                json.dumps({"episode": -7, "k": "many", "samples": None, "done": 3})]


class Hostile:
    """Publishes a round of garbage on every topic every ROUND_EVERY s from its own thread."""

    def __init__(self, node):
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, String
        from trajectory_msgs.msg import JointTrajectory
        from rps3_msgs_py import ros
        types = {"sensor_msgs/msg/JointState": JointState, "std_msgs/msg/String": String,
                 "std_msgs/msg/Bool": Bool, "trajectory_msgs/msg/JointTrajectory": JointTrajectory,
                 "rosgraph_msgs/msg/Clock": Clock, "diagnostic_msgs/msg/DiagnosticArray": DiagnosticArray}
        self.publishers = {}
        for topic in c.TOPICS:
            msg_type = types[topic.type]
            if topic.kind == "stream":      # best effort reaches real-time readers and the recorder
                qos = ros.topic_qos(topic, "real_time")
            elif topic.kind in ("latched", "status"):
                qos = ros.topic_qos(topic, "real_time")
            else:                           # reliable volatile: matches every reader of the rest
                qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.VOLATILE)
            self.publishers[topic] = node.create_publisher(msg_type, topic.name, qos)
        self.types = types
        self.sent = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)

    def round(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Bool, String
        from rps3_msgs_py import ros
        now = time.time_ns()
        for topic, publisher in self.publishers.items():
            if topic.type == "sensor_msgs/msg/JointState":
                messages = _joint_states(topic, now)
            elif topic is c.DESIRED:
                messages = _desired(now)
            elif topic.type == "std_msgs/msg/String":
                messages = [String(data=text) for text in JSON_GARBAGE]
            elif topic is c.ESTOP:
                messages = [Bool(data=False)]                       # an unsigned reset
            elif topic is c.CLOCK:
                clock = Clock()
                clock.clock = ros.time_msg(now + 3_600_000_000_000)  # an hour from now
                messages = [clock]
            else:
                status = DiagnosticStatus(level=bytes([77]), name=f"{HOSTILE}/nonsense", message="\x00" * 3,
                                          values=[KeyValue(key="rejected_messages", value="NaN")])
                messages = [DiagnosticArray(status=[status])]
            for msg in messages:
                publisher.publish(msg)
                self.sent += 1

    def run(self) -> None:
        while not self.stop.is_set():
            self.round()
            self.stop.wait(ROUND_EVERY)


@pytest.fixture(scope="module")
def hostile_run(tmp_path_factory):
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rps3.launcher import GraphLauncher, Platform
    from rps3_msgs_py.run import RunOptions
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
    print(f"\nPID e_rms (% of amplitude): "
          + " / ".join(f"{errors[a]['e_rms_rel'] * 100:.2f}" for a in ("roll", "pitch", "heave"))
          + f"; analysis left out: {stats}")
