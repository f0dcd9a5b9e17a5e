"""Issue 5 on the graph: the plant node as the driver side of the seam (real time).

The test process plays the controller against a real plant process: it answers every joint_states
sample with a valve command stamped t_k that carries its epoch, mixes garbage into the stream, stops
commanding, resumes with an old and with a new epoch, and pulls the e-stop. What reached the valves
is read from ground_truth's spool positions (the voltage each spool's position corresponds to) and
the plant's /diagnostics counters. (Nodes of the whole graph SIGKILLed and restarted in real time:
tests/test_graph_kill.py.) Starts ROS 2 processes in the test session's own DDS domain
(tests/conftest.py), loopback only.
"""
import os
import threading
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

rclpy = pytest.importorskip("rclpy")
from rps3_msgs_py import cdr, contract as c  # noqa: E402

# A command a little above null on every valve (the rods creep, far from the stops): the null
# voltage is below it and every garbage message is far above it, so a spool above GOOD means garbage.
GOOD = np.array([5.5, 5.6, 5.4])
SAMPLES = 40_000                          # 40 s of episode; the test ends it long before
SPOOL = [c.GROUND_TRUTH_NAMES.index(f"spool_position_{i + 1}") for i in range(3)]


class FakeController:
    """Answers joint_states(k) with valve_voltages(k) from a thread of the test process."""

    def __init__(self, node, key):
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from diagnostic_msgs.msg import DiagnosticArray
        from rps3_msgs_py import ros
        self.ros = ros
        self.node = node
        self.key = key                            # the plant's (rps3.authentication): seals every command
        self.lock = threading.Lock()
        self.latest_stamp = None
        self.sending = False
        self.epoch = 1
        self.u = GOOD.copy()
        self.garbage = False
        self.reinitialise_on_gaps = True          # as the real controller's guard does
        self.reinitialisations = 0
        self.last_sent = None                     # (stamp ns, wall s) of the last good command
        self.truth: list[tuple[int, np.ndarray]] = []
        self.diagnostics: dict = {}
        self.status = (None, "")                  # the plant's /diagnostics level and message
        self.pub = node.create_publisher(JointState, c.VALVE_VOLTAGES.name, ros.topic_qos(c.VALVE_VOLTAGES, "real_time"))
        self.msg = ros.named_state(c.VALVE_NAMES)
        self.pub_episode = node.create_publisher(String, c.EPISODE.name, ros.topic_qos(c.EPISODE, "real_time"))
        node.create_subscription(JointState, c.JOINT_STATES.name, self.on_rods,
                                 ros.topic_qos(c.JOINT_STATES, "real_time"), raw=True)
        node.create_subscription(JointState, c.GROUND_TRUTH.name, self.on_truth,
                                 ros.topic_qos(c.GROUND_TRUTH, "real_time", recorder=True), raw=True)
        node.create_subscription(DiagnosticArray, c.DIAGNOSTICS_TOPIC.name, self.on_diagnostics,
                                 ros.qos_profile(c.DIAGNOSTICS))

    def on_rods(self, raw):
        stamp = cdr.stamp_ns(raw)
        with self.lock:
            gap = None if self.latest_stamp is None else stamp - self.latest_stamp
            self.latest_stamp = stamp
            if self.reinitialise_on_gaps and gap is not None and gap > 10 * c.CONTROL_PERIOD_NS:
                self.epoch += 1                   # a stall (this VM freezes): the plant may have tripped
                self.reinitialisations += 1
            if not self.sending:
                return
            u, epoch, garbage = self.u.copy(), self.epoch, self.garbage
        k = stamp // c.CONTROL_PERIOD_NS
        if garbage and k % 2:
            # one message per sample (best effort, keep last 1: a burst would overwrite itself), a
            # garbage kind on odd samples, the valid command on even ones (held 2 ms < the timeout)
            kinds = self.garbage_messages(stamp)
            self.pub.publish(kinds[(k // 2) % len(kinds)])
            return
        self.pub.publish(self.ros.fill_valve_voltages(self.msg, stamp, u, epoch, self.key))
        with self.lock:
            self.last_sent = (stamp, time.monotonic())

    def garbage_messages(self, stamp):
        from sensor_msgs.msg import JointState
        ros = self.ros
        bad = []
        key = self.key                 # garbage from a key holder: each refused for what it is
        for values in ([np.nan, 9.5, 9.5], [9.5, 11.0, 9.5], [9.5, 9.5, 10.5], [np.inf, 9.5, 9.5]):
            bad.append(ros.fill_valve_voltages(ros.named_state(c.VALVE_NAMES), stamp, values, self.epoch, key))
        short = ros.fill_valve_voltages(ros.named_state(c.VALVE_NAMES), stamp, [9.5, 9.5], self.epoch)
        short.header.frame_id = c.epoch_frame_id(self.epoch, "0" * 32)     # no seal covers 2 voltages
        unknown = ros.fill_valve_voltages(ros.named_state(("valve_1", "valve_2", "valve_9")), stamp,
                                          [9.5] * 3, self.epoch, key)
        backwards = ros.fill_valve_voltages(ros.named_state(c.VALVE_NAMES), stamp - 50 * c.CONTROL_PERIOD_NS,
                                            [9.5] * 3, self.epoch, key)
        # and from a process without the key: well-formed, unsealed or with a forged seal
        unsealed = ros.fill_valve_voltages(ros.named_state(c.VALVE_NAMES), stamp, [9.5] * 3, self.epoch)
        forged = ros.fill_valve_voltages(ros.named_state(c.VALVE_NAMES), stamp, [9.5] * 3, self.epoch)
        forged.header.frame_id = c.epoch_frame_id(self.epoch, self.key.seal_command(stamp, self.epoch, GOOD))
        no_epoch = ros.fill_valve_voltages(JointState(name=list(c.VALVE_NAMES)), stamp, [9.5] * 3)
        # ahead of the plant's newest sample: applied, one would lock the genuine commands out as
        # "going backwards" until the plant's clock caught up with it (3 s: 3 s of lock-out). The
        # leads exceed the lag of this test process behind the plant (a 2 ms lead, sealed, fell
        # behind the plant's sample on a loaded machine and was rightly applied)
        ahead = [ros.fill_valve_voltages(ros.named_state(c.VALVE_NAMES), stamp + lead, [9.5] * 3, self.epoch, key)
                 for lead in (500 * c.CONTROL_PERIOD_NS, 3000 * c.CONTROL_PERIOD_NS)]
        return bad + [short, unknown, backwards, no_epoch, unsealed, forged] + ahead

    def on_truth(self, raw):
        view = cdr.JointStateView(raw)
        spools = np.asarray(view.position)[SPOOL]
        with self.lock:
            self.truth.append((view.stamp, spools))

    def on_diagnostics(self, msg):
        for status in msg.status:
            if status.name.endswith("/plant"):
                with self.lock:
                    self.diagnostics = {kv.key: kv.value for kv in status.values}
                    self.status = (status.level, status.message)

    def set(self, **changes):
        with self.lock:
            for key, value in changes.items():
                setattr(self, key, value)

    def spools_since(self, stamp_ns):
        with self.lock:
            return [(s, v) for s, v in self.truth if s >= stamp_ns]

    def now_stamp(self):
        with self.lock:
            return self.latest_stamp


from graph_waits import node_beside_test, wait_until as _wait  # noqa: E402


def _wait_samples(fake, count, timeout=20.0):
    """Let the plant advance ``count`` samples (its sample time lags the wall when the VM is loaded)."""
    start = fake.now_stamp()
    _wait(lambda: fake.now_stamp() - start >= count * c.CONTROL_PERIOD_NS, timeout, f"{count} samples")


def _settled(samples, target, tolerance=0.05):
    """Stamp of the first sample from which every spool stays within ``tolerance`` V of ``target``."""
    first = None
    for stamp, spools in samples:
        if np.all(np.abs(spools - target) <= tolerance):
            first = stamp if first is None else first
        else:
            first = None
    return first


def test_an_unwritable_bag_directory_is_refused_before_any_node_starts(tmp_path):
    from rps3.bag import BagError
    from rps3.launcher import Platform, run_graph
    from rps3_graph.run import RunOptions
    blocker = tmp_path / "not_a_directory"
    blocker.write_text("a file where the bag's parent directory should be")
    run = tmp_path / "run"
    with pytest.raises(BagError, match="not a directory"):
        run_graph(RunOptions(duration=1.0), ["PID"], run, [Platform("", blocker / "bag")], timeout=30)
    assert not (run / "processes.json").exists()          # nothing was started


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    from functools import partial
    from rps3.authentication import CommandKey
    from rps3.launcher import find_executable
    logs = tmp_path_factory.mktemp("plant")
    key = CommandKey.create(logs / "command.key")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1",
               ROS_LOG_DIR=str(logs))
    args = find_executable(c.PLANT_NODE) + ["--ros-args", "-p", "clock_mode:=real_time",
                                            "-p", "diagnostics_period:=0.2", "-p", f"command_key_file:={key.path}"]
    with node_beside_test(args, env, logs / "plant.log", "safety_test",
                          partial(FakeController, key=key)) as (proc, node, fake):
        yield proc, node, fake, logs


def test_plant_gate_watchdog_epoch_and_estop(plant):
    from std_msgs.msg import Bool, String
    from std_srvs.srv import SetBool
    from rps3_msgs_py import ros
    from rps3.config.platform import load_platform_config
    from rps3.config.safety import load_safety_config
    proc, node, fake, logs = plant
    null = load_platform_config().valve.null_voltage
    timeout = load_safety_config().watchdog.command_timeout
    freeze = 0.2                                 # the VM stalls up to ~195 ms
    episode = c.Episode(index=0, phase="tracking", controller="PID", load="50kg", seed=0,
                        samples=SAMPLES, start_ns=(time.time_ns() // 10**6 + 500) * 10**6)   # real time: on the system clock
    fake.pub_episode.publish(String(data=episode.to_json()))
    _wait(lambda: fake.now_stamp() is not None, 30, "plant publishes samples")

    # healthy: the valves follow the commands
    fake.set(sending=True, epoch=1)
    start = fake.now_stamp()
    _wait(lambda: _settled(fake.spools_since(start), GOOD) is not None, 5, "valves follow a valid command")

    # garbage beside every valid command: none of it reaches a spool
    garbage_from = fake.now_stamp()
    fake.set(garbage=True)
    _wait_samples(fake, 600)
    fake.set(garbage=False)
    during = fake.spools_since(garbage_from)
    assert len(during) > 50          # best effort: a loaded test process drops some truth samples
    worst = max(float(np.max(v - GOOD)) for _, v in during)
    assert worst < 0.05, f"a refused command pushed a spool {worst:.3f} V above the valid command"
    time.sleep(0.5)                              # a diagnostics period
    diag = fake.diagnostics
    for fieldname in ("valve_voltages.effort[0]", "valve_voltages.effort[1]", "valve_voltages.effort[2]",
                      "valve_voltages.effort", "valve_voltages.name", "valve_voltages.header.stamp",
                      "valve_voltages.header.frame_id", "valve_voltages.seal"):
        # best effort, keep last 1 (real time): a burst loses messages before the gate; each kind
        # that arrives is refused and counted under its field
        assert int(diag.get(f"valves.rejected.{fieldname}", 0)) >= 1, (fieldname, diag)
    print("\nrefused valve commands: " + ", ".join(f"{k[len('valves.rejected.'):]}={v}" for k, v in diag.items()
                                                 if k.startswith("valves.rejected.")))

    # the controller stops: null (not 0 V) within the command timeout (+ spool settling, a stall)
    fake.set(sending=False, reinitialise_on_gaps=False)   # the same initialisation when it comes back
    _wait_samples(fake, 300)
    last_stamp, _ = fake.last_sent
    safe_at = _settled(fake.spools_since(last_stamp), null)
    assert safe_at is not None, "valves not at null after the controller stopped"
    time_to_safe = (safe_at - last_stamp) * 1e-9
    print(f"\ntime to safe state after the last command: {time_to_safe * 1e3:.0f} ms "
          f"(command_timeout {timeout * 1e3:.0f} ms)")
    assert time_to_safe < timeout + 0.03 + freeze
    assert fake.diagnostics["valves.safe"] == "True"

    # commands return from the same initialisation: the plant keeps null (no jump)
    old = fake.now_stamp()
    fake.set(sending=True)
    _wait_samples(fake, 300)
    assert _settled(fake.spools_since(old), null) is not None, "resumed without a new epoch"
    # a re-initialised controller (new epoch): commands pass again
    fake.set(epoch=fake.epoch + 1, reinitialise_on_gaps=True)
    new = fake.now_stamp()
    _wait(lambda: _settled(fake.spools_since(new), GOOD) is not None, 5, "resume on a new epoch")

    # e-stop: null until an explicit reset, and then until a new epoch
    client = node.create_client(SetBool, c.ESTOP_SERVICE)
    assert client.wait_for_service(timeout_sec=10)
    stop_from = fake.now_stamp()
    fake.set(reinitialise_on_gaps=False)
    assert client.call(SetBool.Request(data=True), timeout_sec=5).success
    _wait_samples(fake, 200)
    assert _settled(fake.spools_since(stop_from), null) is not None, "e-stop did not reach null"
    # anyone may latch it; no one without the run's key may clear it: an unsigned reset (the
    # service's False, the topic's False), a forged one, a stale one and a replay are refused, the
    # valves stay at null and each is counted under its field
    from rps3.authentication import CommandKey, seal_reset
    from rps3_plant.estop import reset
    refusal = client.call(SetBool.Request(data=False), timeout_sec=5)
    assert not refusal.success and "./rps3 estop reset" in refusal.message, refusal.message
    reset_writer = node.create_publisher(String, c.ESTOP_RESET.name, ros.topic_qos(c.ESTOP_RESET, "real_time"))
    button = node.create_publisher(Bool, c.ESTOP.name, 1)
    _wait(lambda: reset_writer.get_subscription_count() >= 1 and button.get_subscription_count() >= 1, 10,
          "the plant's e-stop readers")
    button.publish(Bool(data=False))
    forger = CommandKey.create(logs / "forged.key")
    for text in (seal_reset(forger, "", time.time_ns()),                       # another key
                 seal_reset(fake.key, "", time.time_ns() - 60_000_000_000),     # a minute old
                 seal_reset(fake.key, "other_platform", time.time_ns()),        # another platform
                 '{"platform": "", "issued_ns": 1}', "not JSON"):
        reset_writer.publish(String(data=text))
    _wait_samples(fake, 300)
    assert _settled(fake.spools_since(stop_from), null) is not None, "an unsigned or forged reset cleared the e-stop"
    time.sleep(0.5)                              # a diagnostics period
    for fieldname, count in (("estop.data", 2), ("estop_reset.seal", 1), ("estop_reset.issued_ns", 1),
                             ("estop_reset.platform", 1), ("estop_reset", 2)):
        assert int(fake.diagnostics.get(f"valves.rejected.{fieldname}", 0)) >= count, (fieldname, fake.diagnostics)
    # the signed reset (./rps3 estop reset): taken; the valves stay at null until a new epoch
    reset_from = fake.now_stamp()
    gate = reset(fake.key.path, "", timeout=10)
    assert gate.holding and gate.reason == "awaiting_epoch", gate
    _wait_samples(fake, 200)
    assert _settled(fake.spools_since(reset_from), null) is not None, "resumed on reset without re-init"
    fake.set(epoch=fake.epoch + 1, reinitialise_on_gaps=True)
    again = fake.now_stamp()
    _wait(lambda: _settled(fake.spools_since(again), GOOD) is not None, 5, "resume after reset + new epoch")

    # the e-stop topic, with whatever QoS a tool publishes it: `ros2 topic pub`'s default
    # (reliable, volatile), best effort, latched
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    node.destroy_publisher(button)
    for reliability, durability in ((ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
                                    (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE),
                                    (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)):
        button = node.create_publisher(Bool, c.ESTOP.name, QoSProfile(
            depth=1, reliability=reliability, durability=durability))
        _wait(lambda: button.get_subscription_count() >= 1, 10, f"the plant's e-stop reader ({reliability.name})")
        pressed = fake.now_stamp()
        for _ in range(5):                       # a button repeats while pressed
            button.publish(Bool(data=True))
            time.sleep(0.02)
        _wait_samples(fake, 200)
        assert _settled(fake.spools_since(pressed), null) is not None, \
            f"e-stop by topic ({reliability.name}, {durability.name}) did not reach null"
        reset(fake.key.path, "", timeout=10)
        node.destroy_publisher(button)
        fake.set(epoch=fake.epoch + 1, reinitialise_on_gaps=True)
        resumed = fake.now_stamp()
        _wait(lambda: _settled(fake.spools_since(resumed), GOOD) is not None, 5, "resume after the topic's e-stop")
    assert proc.poll() is None, (logs / "plant.log").read_text()[-2000:]


def test_a_second_writer_on_valve_voltages_is_an_error_on_diagnostics_within_a_second(plant):
    """Any process of the host can publish well-formed commands: the plant says ERROR on
    /diagnostics, naming the count of writers, while a second one is there (checked at each
    report: within diagnostics_period of its discovery), and no ERROR once it is gone."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import JointState
    from rps3_msgs_py import ros
    proc, node, fake, logs = plant
    _wait(lambda: fake.diagnostics.get("valves.writers") == "1", 10, "the plant sees the fake controller")
    assert fake.status[0] != DiagnosticStatus.ERROR, fake.status
    intruder = node.create_publisher(JointState, c.VALVE_VOLTAGES.name, ros.topic_qos(c.VALVE_VOLTAGES, "real_time"))
    appeared = time.monotonic()
    _wait(lambda: fake.status[0] == DiagnosticStatus.ERROR, 5, "ERROR for a second writer")
    print(f"\nsecond writer reported after {time.monotonic() - appeared:.2f} s: {fake.status[1]}")
    assert "2 writers on valve_voltages" in fake.status[1] and fake.diagnostics["valves.writers"] == "2"
    node.destroy_publisher(intruder)
    _wait(lambda: fake.status[0] != DiagnosticStatus.ERROR, 10, "no ERROR once the second writer is gone")
    assert proc.poll() is None


def test_a_parameter_set_outside_its_declared_range_is_refused(plant):
    from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters
    _, node, _, _ = plant
    setter = node.create_client(SetParameters, f"/{c.PLANT_NODE.node_name}/set_parameters")
    getter = node.create_client(GetParameters, f"/{c.PLANT_NODE.node_name}/get_parameters")
    assert setter.wait_for_service(timeout_sec=10) and getter.wait_for_service(timeout_sec=10)

    def set_status_every(value):
        request = SetParameters.Request(parameters=[ParameterMsg(
            name="status_every", value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value))])
        return setter.call(request, timeout_sec=5).results[0]

    def status_every():
        return getter.call(GetParameters.Request(names=["status_every"]), timeout_sec=5).values[0].integer_value

    before = status_every()
    # declared range 1..250: from the trajectory's lead of 300 samples (real time) on, it would run
    # out of desired between two reports (lockstep: 1000, the loop stalled)
    for bad in (0, -5, 300, 1000, 100001):
        result = set_status_every(bad)
        assert not result.successful and result.reason, bad
        assert status_every() == before
    assert set_status_every(250).successful
    assert status_every() == 250
    # the plant owns the clock: use_sim_time is refused, saying why
    request = SetParameters.Request(parameters=[ParameterMsg(
        name="use_sim_time", value=ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=True))])
    result = setter.call(request, timeout_sec=5).results[0]
    assert not result.successful and "owns the clock" in result.reason, result.reason
    # a read-only parameter is refused whatever the value
    request = SetParameters.Request(parameters=[ParameterMsg(
        name="clock_every", value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=5))])
    assert not setter.call(request, timeout_sec=5).results[0].successful
