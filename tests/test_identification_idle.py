"""The identification node listens to the 1 kHz streams only while it may need them (issue 4).

The test process plays the plant and the sequencer against a real identification process (lockstep
QoS): the node's joint_states and pressures readers exist at start-up (a plant whose first episode
is an identification one waits for them), go at a tracking episode's announcement (the plant does
not wait for them then, and a sample of another writer proves nothing), come back for a
later identification episode and receive it from k = 0 even when the samples were published before
they matched (transient local), go again after its last sample, and a solve over an episode with
samples missing is refused at once, naming them, instead of waiting for samples that cannot come.
Starts ROS 2 processes in the test session's own DDS domain (tests/conftest.py), loopback only.
"""
import json
import threading
from dataclasses import replace

import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

rclpy = pytest.importorskip("rclpy")
from rps3_msgs_py import contract as c  # noqa: E402
from rps3_graph.run import RunOptions, episodes, scenario_of, settings_of  # noqa: E402

from graph_waits import node_beside_test, wait_until  # noqa: E402

OPTIONS = RunOptions(duration=1.0, identification_duration=1.0)
SOLVE_TIMEOUT = 600.0          # far beyond every wait below: a solve that waits for it fails the test
MISSING_RODS = (10, 11, 12)


class FakeGraph:
    """Plant and sequencer of one test: the streams, the episodes, the identify service."""

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from std_srvs.srv import Trigger
        from rps3_msgs_py import ros
        self.ros = ros
        self.lock = threading.Lock()
        self.reports: list[dict] = []
        self.diagnostics: list[dict] = []
        self.pub_rods = node.create_publisher(JointState, c.JOINT_STATES.name,
                                              ros.topic_qos(c.JOINT_STATES, "lockstep"))
        self.pub_pressures = node.create_publisher(JointState, c.PRESSURES.name,
                                                   ros.topic_qos(c.PRESSURES, "lockstep"))
        self.pub_episode = node.create_publisher(String, c.EPISODE.name, ros.topic_qos(c.EPISODE, "lockstep"))
        self.msg_rods = ros.named_state(c.ROD_NAMES)
        self.msg_pressures = ros.named_state(c.PRESSURE_NAMES)
        node.create_subscription(String, c.IDENTIFICATION_REPORT.name, self.on_report,
                                 ros.topic_qos(c.IDENTIFICATION_REPORT, "lockstep"))
        node.create_subscription(DiagnosticArray, c.DIAGNOSTICS_TOPIC.name, self.on_diagnostics,
                                 ros.qos_profile(c.DIAGNOSTICS))
        self.client = node.create_client(Trigger, c.IDENTIFY_SERVICE)

    def on_report(self, msg):
        with self.lock:
            self.reports.append(json.loads(msg.data))

    def on_diagnostics(self, msg):
        for status in msg.status:
            if status.name.endswith(f"/{c.IDENTIFICATION_NODE.node_name}"):
                with self.lock:
                    self.diagnostics.append({kv.key: kv.value for kv in status.values})

    def readers(self) -> tuple[int, int]:
        return self.pub_rods.get_subscription_count(), self.pub_pressures.get_subscription_count()

    def announce(self, episode: c.Episode) -> None:
        from std_msgs.msg import String
        self.pub_episode.publish(String(data=episode.to_json()))

    def publish_samples(self, episode: c.Episode, ks, skip_rods=()) -> None:
        for k in ks:
            stamp = episode.stamp_ns(k)
            if k not in skip_rods:
                self.pub_rods.publish(self.ros.fill_joint_states(self.msg_rods, stamp, [0.0, 0.001, -0.001]))
            self.pub_pressures.publish(self.ros.fill_pressures(self.msg_pressures, stamp, [3e5] * 3,
                                                               [2.5e5] * 3, 6e5))

    def last_diagnostics(self, **match) -> dict | None:
        with self.lock:
            hits = [d for d in self.diagnostics if all(d.get(k) == v for k, v in match.items())]
        return hits[-1] if hits else None


@pytest.fixture
def graph(tmp_path):
    from rps3.launcher import find_executable, node_environment
    env = node_environment(tmp_path)                 # as the launcher starts a node
    args = find_executable(c.IDENTIFICATION_NODE) + [
        "--ros-args", "-p", "clock_mode:=lockstep", "-p", f"duration:={OPTIONS.duration}",
        "-p", f"identification_duration:={OPTIONS.identification_duration}",
        "-p", f"solve_timeout:={SOLVE_TIMEOUT}", "-p", "diagnostics_period:=0.2"]
    with node_beside_test(args, env, tmp_path / "identification.log", "identification_idle_test",
                          FakeGraph) as (proc, _, fake):
        yield proc, fake, tmp_path / "identification.log"


def test_stream_readers_exist_only_while_the_node_may_need_them(graph):
    from std_srvs.srv import Trigger
    proc, fake, log = graph
    identification, tracking = episodes(scenario_of(OPTIONS), settings_of(OPTIONS), ["ARCPI"])
    # this run's order is reversed on purpose: a tracking episode first, an identification after it
    tracking = replace(tracking, index=0, start_ns=identification.start_ns)
    identification = replace(identification, index=1, start_ns=tracking.end_ns + 1_000_000_000)

    # start-up: both readers match, as the gate of a plant whose first episode identifies expects
    wait_until(lambda: fake.readers() == (1, 1), 60.0, "the identification node's stream readers")
    fake.announce(tracking)
    wait_until(lambda: fake.readers() == (0, 0), 30.0, "readers gone at the tracking episode's announcement")
    fake.publish_samples(tracking, range(tracking.samples))     # nobody listens

    # a later identification episode: readers again; the samples go out before they can have
    # matched, and the deep transient-local history still brings them from k = 0
    fake.announce(identification)
    fake.publish_samples(identification, range(identification.samples), skip_rods=MISSING_RODS)
    wait_until(lambda: fake.last_diagnostics(announced="1", listening="False") is not None, 60.0,
               "readers gone after the identification episode's last sample")
    assert fake.readers() == (0, 0)
    collected = fake.last_diagnostics(announced="1", listening="False")
    assert int(collected["samples_pressures"]) == identification.samples
    assert int(collected["samples_rods"]) == identification.samples - len(MISSING_RODS)

    wait_until(fake.client.service_is_ready, 30.0, "the identify service")
    response = fake.client.call_async(Trigger.Request())
    wait_until(response.done, 30.0, "the identify response")
    assert response.result().success, response.result().message
    wait_until(lambda: fake.reports, 60.0, "the identification report (a refusal, not a wait)")
    error = fake.reports[-1]["error"]
    # the fake's samples stand still: refused for the data, with what came, in one line
    n = identification.samples
    assert (f"received {n - len(MISSING_RODS)} joint_states and {n} pressures of {n} samples, "
            f"{len(MISSING_RODS)} lost in 1 gaps, the longest {len(MISSING_RODS)} ms") in error
    assert error.startswith("identification refused: ") and "\n" not in error and len(error) < 400
    wait_until(lambda: fake.last_diagnostics(state="failed") is not None, 30.0, "state failed on /diagnostics")
    assert proc.poll() is None, log.read_text()
