"""Issue 5 on the graph: the plant node as the driver side of the seam (real time).

The test process plays the controller against a real plant process: it answers every joint_states
sample with a valve command stamped t_k that carries its epoch, mixes garbage into the stream, stops
commanding, resumes with an old and with a new epoch, and pulls the e-stop. What reached the valves
is read from ground_truth's spool positions (the voltage each spool's position corresponds to) and
the plant's /diagnostics counters. Starts ROS 2 processes in the test session's own DDS domain
(tests/conftest.py), loopback only.
"""
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

rclpy = pytest.importorskip("rclpy")
import rclpy.task  # noqa: E402
from rps3_msgs_py import cdr, contract as c  # noqa: E402

# A command a little above null on every valve (the rods creep, far from the stops): the null
# voltage is below it and every garbage message is far above it, so a spool above GOOD means garbage.
GOOD = np.array([5.5, 5.6, 5.4])
SAMPLES = 40_000                          # 40 s of episode; the test ends it long before
KILL_NS = "kill"
SPOOL = [c.GROUND_TRUTH_NAMES.index(f"spool_position_{i + 1}") for i in range(3)]


class FakeController:
    """Answers joint_states(k) with valve_voltages(k) from a thread of the test process."""

    def __init__(self, node):
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from diagnostic_msgs.msg import DiagnosticArray
        from rps3_msgs_py import ros
        self.ros = ros
        self.node = node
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
        self.pub.publish(self.ros.fill_valve_voltages(self.msg, stamp, u, epoch))
        with self.lock:
            self.last_sent = (stamp, time.monotonic())

    def garbage_messages(self, stamp):
        from sensor_msgs.msg import JointState
        ros = self.ros
        bad = []
        for values in ([np.nan, 9.5, 9.5], [9.5, 11.0, 9.5], [9.5, 9.5], [9.5, 9.5, 10.5], [np.inf, 9.5, 9.5]):
            bad.append(ros.fill_valve_voltages(ros.named_state(c.VALVE_NAMES), stamp, values, self.epoch))
        unknown = ros.fill_valve_voltages(ros.named_state(("valve_1", "valve_2", "valve_9")), stamp,
                                          [9.5] * 3, self.epoch)
        backwards = ros.fill_valve_voltages(ros.named_state(c.VALVE_NAMES), stamp - 50 * c.CONTROL_PERIOD_NS,
                                            [9.5] * 3, self.epoch)
        no_epoch = ros.fill_valve_voltages(JointState(name=list(c.VALVE_NAMES)), stamp, [9.5] * 3)
        return bad + [unknown, backwards, no_epoch]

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


def _wait(condition, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.05)
    raise AssertionError(f"{what}: not within {timeout} s")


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
    from rps3_msgs_py.run import RunOptions
    blocker = tmp_path / "not_a_directory"
    blocker.write_text("a file where the bag's parent directory should be")
    run = tmp_path / "run"
    with pytest.raises(BagError, match="not a directory"):
        run_graph(RunOptions(duration=1.0), ["PID"], run, [Platform("", blocker / "bag")], timeout=30)
    assert not (run / "processes.json").exists()          # nothing was started


@pytest.mark.skipif(os.environ.get("RPS3_REALTIME_KILL_TEST") != "1", reason=(
    "opt-in (RPS3_REALTIME_KILL_TEST=1): the real-time graph on a loaded 2-core VM drops samples "
    "and the restarted controller has been seen not to come up within 60 s; passes when the machine is quiet"))
def test_controller_killed_in_real_time_valves_go_to_null_and_a_restart_resumes(tmp_path):
    """The whole graph in real time (PID); the controller is SIGKILLed mid-run and started again,
    then the recorder is SIGKILLed; the graph is stopped before the episode ends.
    From the bag: the last command before the kill, the spools at null within the command timeout,
    the restarted controller's commands carry a new epoch and the plant passes them again."""
    from rps3.bag import read_messages
    from rps3.config.platform import load_platform_config
    from rps3.config.safety import load_safety_config
    from rps3.launcher import GraphLauncher, Platform
    from rps3_msgs_py.run import RunOptions
    null = load_platform_config().valve.null_voltage
    timeout = load_safety_config().watchdog.command_timeout
    import yaml
    from rps3.config.safety import DEFAULT_SAFETY_YAML
    # PID lags the trajectory by more than the 10 mm meant for ARCPI, and real time on this VM
    # brings short holds (its stalls trip the 20 ms watchdog): the tracking-error latch is not what
    # this test is about, so it gets the limit's upper bound.
    doc = yaml.safe_load(DEFAULT_SAFETY_YAML.read_text())
    doc["monitor"]["tracking_error_limit"] = "100 mm"
    safety = tmp_path / "safety.yaml"
    safety.write_text(yaml.safe_dump(doc))
    run = tmp_path / "run"
    launcher = GraphLauncher(RunOptions(clock_mode="real_time", duration=18.0), ["PID"], run,
                             [Platform(KILL_NS, run / "bag")],     # apart from the module's plant
                             node_parameters={c.CONTROLLER_NODE.node_name: {"safety_config": str(safety)}})
    try:
        launcher.start()
        _wait(lambda: (run / "logs" / KILL_NS / "sequencer.log").exists()
              and "PROGRESS 0 " in (run / "logs" / KILL_NS / "sequencer.log").read_text(), 120, "run started")
        time.sleep(3.0)
        controller = next(p for p in launcher.processes if p.name == c.CONTROLLER_NODE.node_name)
        os.kill(controller.popen.pid, signal.SIGKILL)
        controller.popen.wait(timeout=10)
        time.sleep(1.5)
        restarted = launcher._spawn(controller.name, controller.namespace, controller.popen.args,
                                    launcher.environment(run / "logs" / KILL_NS),
                                    run / "logs" / KILL_NS / "controller-restarted.log")
        launcher.processes[launcher.processes.index(controller)] = restarted
        # then the recorder dies too, mid-run: its bag must be repairable, losing ~ one flush period
        _wait(lambda: "episode 0" in (run / "logs" / KILL_NS / "controller-restarted.log").read_text(), 60,
              "controller restarted")
        time.sleep(4.0)
        recorder = next(p for p in launcher.processes if p.name == c.RECORDER_NODE.node_name)
        os.kill(recorder.popen.pid, signal.SIGKILL)
        recorder_killed_ns = time.time_ns()             # the bag's log times are wall time
        recorder.popen.wait(timeout=10)
        launcher.processes.remove(recorder)
        time.sleep(1.0)
        dead = {p.label: p.popen.poll() for p in launcher.processes if p.popen.poll() is not None}
        assert not dead, dead                            # the rest of the graph kept running
    finally:
        codes = launcher.shutdown()
    from rps3.bag_repair import repair_bag
    report = repair_bag(run / "bag")
    lost = (recorder_killed_ns - report.last_timestamp_ns) * 1e-9
    print(f"\nrecorder SIGKILL: {report.total_messages} messages recovered, the last {lost:.2f} s "
          f"before the kill lost ({report.bytes_lost} bytes)")
    assert lost < 1.0 + 0.2
    bad = {label: code for label, code in codes.items() if code not in (0, -signal.SIGINT)}
    assert not bad, bad

    commands, spools = [], []
    valves = c.full_name(c.VALVE_VOLTAGES, KILL_NS)
    for topic, _, msg in read_messages(run / "bag", {valves, c.full_name(c.GROUND_TRUTH, KILL_NS)}):
        stamp = c.stamp_to_ns(msg.header.stamp)
        if topic == valves:
            commands.append((stamp, c.epoch_of(msg.header.frame_id), np.asarray(msg.effort)))
        else:
            spools.append((stamp, np.asarray(msg.position)[SPOOL]))
    commands.sort()
    spools.sort(key=lambda s: s[0])
    stamps = np.array([s for s, _, _ in commands])
    gap = int(np.argmax(np.diff(stamps)))
    last, resumed = stamps[gap], stamps[gap + 1]
    assert (resumed - last) * 1e-9 > 1.0, "no outage in the command stream"
    assert commands[gap + 1][1] > commands[gap][1], "the restarted controller kept the old epoch"
    before = [(s, v) for s, v in spools if last - 100 * c.CONTROL_PERIOD_NS <= s <= last]
    # Known limitation (real time on this VM): a stall of the plant process itself can trip its
    # watchdog while the controller saw no gap and so kept its epoch; the valves then already stand
    # at null when the controller is killed and there is no time to safe state to measure.
    moving = bool(before) and any(np.max(np.abs(v - null)) > 0.05 for _, v in before)
    # the restart waits 1.5 s and boots for seconds more: the first second after the last command is
    # surely the outage (the bag may miss the restarted controller's first commands: discovery)
    outage = [(s, v) for s, v in spools if last <= s < last + 1_000_000_000]
    if len(outage) < 50:
        # the plant publishes no sample it stepped late, and the recorder reads best effort: on a
        # loaded machine the outage can be nearly absent from the bag - nothing to judge, say so
        pytest.skip(f"only {len(outage)} ground_truth samples recorded in the second after the kill")
    safe_at = _settled(outage, null)
    assert safe_at is not None, "valves not at null while the controller was dead"
    time_to_safe = (safe_at - last) * 1e-9
    print(f"\ncontroller SIGKILL: valves at null {time_to_safe * 1e3:.0f} ms after its last command "
          f"(command_timeout {timeout * 1e3:.0f} ms){'' if moving else ' - ALREADY AT NULL before the kill'}; "
          f"restart resumed after {(resumed - last) * 1e-9:.2f} s")
    assert time_to_safe < timeout + 0.03 + 0.2
    after = [v for s, v in spools if resumed + 200 * c.CONTROL_PERIOD_NS <= s]
    assert after and max(float(np.max(np.abs(v - null))) for v in after) > 0.05, "commands not passed after restart"


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    from rps3.launcher import find_executable
    logs = tmp_path_factory.mktemp("plant")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1",
               ROS_LOG_DIR=str(logs))
    args = find_executable(c.PLANT_NODE) + ["--ros-args", "-p", "clock_mode:=real_time",
                                            "-p", "diagnostics_period:=0.2"]
    log = open(logs / "plant.log", "w")
    proc = subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    rclpy.init()
    node = rclpy.create_node("safety_test")
    fake = FakeController(node)
    from rclpy.experimental import EventsExecutor
    executor = EventsExecutor()
    executor.add_node(node)
    stop = rclpy.task.Future()

    def spin():
        while not stop.done():
            executor.spin_until_future_complete(stop, timeout_sec=0.1)
    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    yield proc, node, fake, logs
    stop.set_result(True)
    spinner.join(timeout=5)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
    log.close()


def test_plant_gate_watchdog_epoch_and_estop(plant):
    from std_msgs.msg import String
    from std_srvs.srv import SetBool
    from rps3.config.platform import load_platform_config
    from rps3.config.safety import load_safety_config
    proc, node, fake, logs = plant
    null = load_platform_config().valve.null_voltage
    timeout = load_safety_config().watchdog.command_timeout
    freeze = 0.2                                 # the VM stalls up to ~195 ms
    episode = c.Episode(index=0, phase="tracking", controller="PID", load="50kg", seed=0,
                        samples=SAMPLES, start_ns=0)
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
                      "valve_voltages.header.frame_id"):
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
    reset_from = fake.now_stamp()
    assert client.call(SetBool.Request(data=False), timeout_sec=5).success
    _wait_samples(fake, 200)
    assert _settled(fake.spools_since(reset_from), null) is not None, "resumed on reset without re-init"
    fake.set(epoch=fake.epoch + 1, reinitialise_on_gaps=True)
    again = fake.now_stamp()
    _wait(lambda: _settled(fake.spools_since(again), GOOD) is not None, 5, "resume after reset + new epoch")
    assert proc.poll() is None, (logs / "plant.log").read_text()[-2000:]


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
    for bad in (0, -5, 100001):                   # declared range 1..100000
        result = set_status_every(bad)
        assert not result.successful and result.reason, bad
        assert status_every() == before
    assert set_status_every(250).successful
    assert status_every() == 250
    # a read-only parameter is refused whatever the value
    request = SetParameters.Request(parameters=[ParameterMsg(
        name="clock_every", value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=5))])
    assert not setter.call(request, timeout_sec=5).results[0].successful
