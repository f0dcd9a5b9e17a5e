"""A run starts only when the whole graph hears itself (contract.NodeStatus, node_status).

The test process plays every other node of the graph against a real sequencer process: the
sequencer says on node_status which of its inputs still lack publishers (node_status itself needs
one per node of its platform), prints contract.Status.CONNECTED once none does, and announces the
first episode only after every expected node has said it is connected; until then its diagnostics
name the node it waits for. A follower of episodes that has not taken up the announced episode
within takeup_timeout is named once (contract.Status.LAGGING, for the launcher to restart it) and
in the diagnostics until it has; a lockstep episode standing at one sample for stall_timeout is
named once per sample (contract.Status.STALLED). A malformed status is refused and counted, and the node runs on.
Starts ROS 2 processes in the test session's own DDS domain (tests/conftest.py), loopback only.
"""
import json
import threading

import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

rclpy = pytest.importorskip("rclpy")
from rps3_msgs_py import contract as c  # noqa: E402

from graph_waits import node_beside_test, wait_until  # noqa: E402

OTHERS = [s.node_name for s in c.GRAPH_NODES if s is not c.SEQUENCER_NODE]
QUIET = 3.0          # s without an episode while a node is not connected
TAKEUP = 2.0         # s: the sequencer's takeup_timeout here
STALL = 4.0          # s: its stall_timeout


class FakeGraph:
    """The sequencer's peers: a publisher of each of its inputs, one node_status writer per node."""

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from rps3_msgs_py import ros
        self.node, self.ros, self.String = node, ros, String
        self.lock = threading.Lock()
        self.episodes, self.configs, self.statuses, self.diagnostics = [], [], [], []
        latched = ros.qos_profile(c.LATCHED)
        self.keep = [node.create_publisher(String, c.EPISODE_STATUS.name, latched),
                     node.create_publisher(JointState, c.INITIAL_PARAMETERS.name, latched),
                     node.create_publisher(String, c.IDENTIFICATION_REPORT.name, latched)]
        self.status_writers = {}
        node.create_subscription(String, c.EPISODE.name, lambda m: self._add(self.episodes, m.data), latched)
        node.create_subscription(String, c.RUN_CONFIG.name, lambda m: self._add(self.configs, m.data), latched)
        node.create_subscription(String, c.NODE_STATUS.name, self.on_status,
                                 ros.topic_qos(c.NODE_STATUS, "lockstep"))
        node.create_subscription(DiagnosticArray, c.DIAGNOSTICS_TOPIC.name, self.on_diagnostics,
                                 ros.qos_profile(c.DIAGNOSTICS))

    def _add(self, items, value):
        with self.lock:
            items.append(value)

    def on_status(self, msg):
        try:
            status = c.NodeStatus.from_json(msg.data)
        except ValueError:
            return                  # the malformed one this test sends itself
        if status.node == c.SEQUENCER_NODE.node_name:
            self._add(self.statuses, status)

    def on_diagnostics(self, msg):
        for status in msg.status:
            if status.name.endswith(f"/{c.SEQUENCER_NODE.node_name}"):
                self._add(self.diagnostics, {kv.key: kv.value for kv in status.values})

    def report(self, name: str, received: dict, sent: dict) -> None:
        """/diagnostics of node ``name`` with the newest stamps of the streams it received and sent."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        if not hasattr(self, "diagnostics_writer"):
            self.diagnostics_writer = self.node.create_publisher(DiagnosticArray, c.DIAGNOSTICS_TOPIC.name,
                                                                 self.ros.qos_profile(c.DIAGNOSTICS))
        values = ([KeyValue(key=f"{c.NEWEST_IN}{t}", value=str(v)) for t, v in received.items()]
                  + [KeyValue(key=f"{c.NEWEST_OUT}{t}", value=str(v)) for t, v in sent.items()])
        self.diagnostics_writer.publish(DiagnosticArray(status=[DiagnosticStatus(name=f"/{name}", values=values)]))

    def say(self, name: str, missing=(), raw: str | None = None, episode: int = -1):
        """node_status of node ``name``, from a writer of its own (as the real node would have)."""
        if name not in self.status_writers:
            self.status_writers[name] = self.node.create_publisher(
                self.String, c.NODE_STATUS.name, self.ros.topic_qos(c.NODE_STATUS, "lockstep"))
        text = raw if raw is not None else c.NodeStatus(name, tuple(missing), episode).to_json()
        self.status_writers[name].publish(self.String(data=text))

    def last(self, items):
        with self.lock:
            return items[-1] if items else None


def _sequencer_beside(tmp_path, *parameters):
    from rps3.launcher import find_executable, node_environment
    env = node_environment(tmp_path)                 # as the launcher starts a node
    args = find_executable(c.SEQUENCER_NODE) + [
        "--ros-args", "-p", "clock_mode:=lockstep", "-p", "duration:=1.0",
        "-p", "identification_duration:=1.0", "-p", "diagnostics_period:=0.2"]
    for parameter in parameters:
        args += ["-p", parameter]
    log = tmp_path / "sequencer.log"
    return node_beside_test(args, env, log, "connection_test", FakeGraph), log


@pytest.fixture
def sequencer(tmp_path):
    beside, log = _sequencer_beside(tmp_path, f"takeup_timeout:={TAKEUP}", f"stall_timeout:={STALL}",
                                    f"deaf_timeout:={10 * STALL}")
    with beside as (proc, _, fake):
        yield proc, fake, log


def test_the_first_episode_waits_until_every_node_of_the_platform_is_connected(sequencer):
    proc, fake, log = sequencer
    status_topic = c.full_name(c.NODE_STATUS)
    for name in OTHERS[:-1]:
        fake.say(name)
    # one node_status writer short: the sequencer itself is not connected, and says on what
    wait_until(lambda: fake.last(fake.statuses) is not None, 60, "the sequencer's node_status")
    assert fake.last(fake.statuses).missing == (status_topic,)
    assert c.Status.CONNECTED not in log.read_text()

    late = OTHERS[-1]
    fake.say(late, missing=[c.full_name(c.EPISODE)])
    wait_until(lambda: fake.last(fake.statuses).connected, 30, "the sequencer connected")
    wait_until(lambda: f"{c.Status.CONNECTED} {c.SEQUENCER_NODE.node_name}" in log.read_text(), 10,
               "its CONNECTED line")
    # connected itself, but one node of its platform is not: no run yet, and the diagnostics say who
    wait_until(lambda: (fake.last(fake.diagnostics) or {}).get("waiting_for") == "graph"
               and late in fake.last(fake.diagnostics)["protocol.message"], 10, "diagnostics naming it")
    threading.Event().wait(QUIET)
    assert fake.episodes == [] and fake.configs == []

    fake.say(late, raw="not a status")                     # refused, counted, and the node runs on
    wait_until(lambda: int((fake.last(fake.diagnostics) or {}).get("rejected_messages", 0)) >= 1, 10,
               "the malformed status counted")
    assert proc.poll() is None and "node_status.data" in log.read_text()
    fake.say(late)
    wait_until(lambda: fake.episodes, 10, f"the first episode {fake.last(fake.diagnostics)}")
    first = c.Episode.from_json(fake.episodes[0])
    assert first.index == 0 and first.phase == "identification"
    assert json.loads(fake.configs[0])["episodes"][0]["index"] == 0
    wait_until(lambda: (fake.last(fake.diagnostics) or {}).get("waiting_for") == "episode_status", 10,
               "the sequencer on to the episode")

    # every follower but one takes the episode up: that one is named once, after takeup_timeout
    followers = [s.node_name for s in c.EPISODE_FOLLOWERS]
    slow = c.ESTIMATOR_NODE.node_name
    for name in followers:
        if name != slow:
            fake.say(name, episode=0)
    lagging = f"{c.Status.LAGGING} {slow} 0"
    wait_until(lambda: lagging in log.read_text(), TAKEUP + 10, "the follower named")
    assert all(f"{c.Status.LAGGING} {n} " not in log.read_text() for n in followers if n != slow)
    wait_until(lambda: (fake.last(fake.diagnostics) or {}).get("not_taken_up_by") == slow, 10,
               "diagnostics naming it")
    # restarted, as the launcher would, it has takeup_timeout again from its first word
    fake.say(slow, missing=[c.full_name(c.EPISODE)])
    threading.Event().wait(TAKEUP / 2)
    assert log.read_text().count(lagging) == 1
    wait_until(lambda: log.read_text().count(lagging) == 2, TAKEUP + 10, "the restarted follower named again")
    fake.say(slow, episode=0)
    wait_until(lambda: (fake.last(fake.diagnostics) or {}).get("not_taken_up_by") == "-", 10,
               "every follower on the episode")
    threading.Event().wait(TAKEUP)
    assert log.read_text().count(lagging) == 2

    # the plant's status: the loop stands at sample 5, then moves on
    status = fake.keep[0]
    said = lambda k: status.publish(fake.String(data=json.dumps({"episode": 0, "k": k, "done": False})))
    said(5)
    stalled = f"{c.Status.STALLED} 0 5 "
    threading.Event().wait(STALL / 2)
    assert stalled not in log.read_text()
    wait_until(lambda: stalled in log.read_text(), STALL + 10, "the stall named")
    wait_until(lambda: (fake.last(fake.diagnostics) or {}).get("protocol.level") == "ERROR", 5,
               "diagnostics at ERROR")
    said(6)
    threading.Event().wait(STALL / 2)
    text = log.read_text()
    assert text.count(stalled) == 1 and f"{c.Status.STALLED} 0 6 " not in text


def test_a_reader_that_stopped_receiving_in_a_stalled_loop_is_named_for_a_restart(tmp_path):
    """Lockstep, the loop standing still for deaf_timeout: from the nodes' /diagnostics (newest
    stamps received and sent per stream), a reader whose report, taken after the loop stopped,
    lacks what its writer's, taken then too, says it sent, and has received nothing new over
    DEAF_CONFIRM s of its reports, is named once: DEAF <restart> <reader> <topic>,
    the reader itself, or the writer when the reader is the plant. A reader that has everything, or
    a writer's report from before the loop stopped, names nobody."""
    from rps3_controller.sequencer_node import DEAF_CONFIRM
    deaf_after = 3.0
    beside, log = _sequencer_beside(tmp_path, f"takeup_timeout:={TAKEUP}", "stall_timeout:=600.0",
                                    f"deaf_timeout:={deaf_after}")
    with beside as (_, _, fake):
        for name in OTHERS:
            fake.say(name)
        wait_until(lambda: fake.episodes, 30, "the first episode")
        for name in (s.node_name for s in c.EPISODE_FOLLOWERS):
            fake.say(name, episode=0)
        fake.keep[0].publish(fake.String(data=json.dumps({"episode": 0, "k": 5, "done": False})))
        ms = 1_000_000
        states, pressures, commands, desired = (c.full_name(t) for t in (c.JOINT_STATES, c.PRESSURES,
                                                                          c.VALVE_VOLTAGES, c.DESIRED))
        fake.report("trajectory", {}, {desired: 900 * ms})           # before the loop stopped: stale
        threading.Event().wait(1.5)                                  # the stop's margin for what was in flight
        taken_in = [0]

        def reports(seconds):                # nodes report periodically (diagnostics_period)
            for _ in range(int(seconds / 0.4)):
                fake.report("plant", {commands: 4 * ms}, {states: 5 * ms, pressures: 5 * ms})
                fake.report("controller", {states: 4 * ms, pressures: 5 * ms, desired: 5 * ms}, {commands: 5 * ms})
                # a reader still taking its samples in (a node just restarted): its gap moves
                taken_in[0] += 1
                fake.report("estimator", {states: 4 * ms + taken_in[0], pressures: 5 * ms, commands: 5 * ms}, {})
                threading.Event().wait(0.4)
        reports(deaf_after + DEAF_CONFIRM + 1.0)
        deaf_controller = f"{c.Status.DEAF} controller controller {states}"
        deaf_plant = f"{c.Status.DEAF} controller plant {commands}"
        wait_until(lambda: deaf_controller in log.read_text() and deaf_plant in log.read_text(),
                   10, "the deaf readers named")
        reports(1.0)
        wait_until(lambda: "controller on" in (fake.last(fake.diagnostics) or {}).get("deaf", ""), 5,
                   "diagnostics naming them")
        text = log.read_text()
        assert text.count(deaf_controller) == 1 and text.count(deaf_plant) == 1
        assert text.count(f"{c.Status.DEAF} ") == 2            # not the estimator, not the stale /desired
