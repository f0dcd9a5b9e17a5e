"""Issue 5 on the real graph in lockstep: the plant's gate state watched by the controller, and fault
scenarios applied by the plant node.

* E-stop and reset during a run of the real graph (PID): the plant reports its gate on
  ``valve_gate``; the controller holds while the plant holds, and after the reset re-initialises by
  itself (new epoch, rejoin from where the rods stand), so commands pass again with no restart.
* The plant node's ``fault_scenario`` parameter applies the in-process suite's scenario files
  (src/rps3/config/faults/) through the same seam; each run is judged from its bag against the
  expectation its scenario file states (rps3.fault_suite: safe_within / resume_within, resolved from
  safety.yaml), as tests/test_fault_suite.py judges the in-process runs.

Lockstep: every time is sample time, so the VM's stalls delay a run but change no figure. Starts
ROS 2 processes in the test session's own DDS domain (tests/conftest.py), loopback only.
"""
import json
import threading
import time

import numpy as np
import pytest

from rps3_msgs_py import contract as c

DURATION = 4.0               # s of tracking: the scenario files' faults act at 2-2.6 s of a 4 s run
SPOOL = [c.GROUND_TRUTH_NAMES.index(f"spool_position_{i + 1}") for i in range(3)]
ROD = [c.GROUND_TRUTH_NAMES.index(f"rod_position_{i + 1}") for i in range(3)]
ROD_SPEED = [c.GROUND_TRUTH_NAMES.index(f"rod_velocity_{i + 1}") for i in range(3)]


# ---- the core pieces (no processes) -------------------------------------------------------------

def test_gate_status_reports_why_the_valves_are_held():
    from rps3.safety import ValveGuard
    from rps3.supervisor import GateStatus
    guard = ValveGuard([5.0] * 3, 0.02)
    assert GateStatus.of(guard, 0.0, 0).change_key == ("holding", "watchdog", -1)
    guard.accept(0.001, 7)
    guard.output(0.001, [6.0] * 3)
    assert GateStatus.of(guard, 0.001, 1).change_key == ("passing", "", 7)
    guard.output(0.030, [6.0] * 3)                      # 29 ms without a command > 20 ms
    assert GateStatus.of(guard, 0.030, 2).change_key == ("holding", "watchdog", 7)
    guard.accept(0.031, 7)                              # commands again, same initialisation
    guard.output(0.031, [6.0] * 3)
    status = GateStatus.of(guard, 0.031, 3)
    assert status.change_key == ("holding", "awaiting_epoch", 7) and status.holds(7) and not status.holds(8)
    guard.trigger_estop("test")
    guard.output(0.032, [6.0] * 3)
    assert GateStatus.of(guard, 0.032, 4).reason == "estop"
    assert GateStatus.from_json(status.to_json()) == status


@pytest.mark.parametrize("watched", [False, True])
def test_a_plant_stall_the_controller_never_saw_strands_the_valves_unless_it_watches_the_gate(watched):
    """The real-time failure in sample time: the plant's command intake stalls for 100 ms while its
    loop goes on (this VM freezes 45-195 ms), the controller sees every sample and keeps its epoch.
    The ValveGuard trips and then refuses the same epoch for ever - unless the controller reads the
    gate's status and re-initialises, as the controller node does (on_valve_gate)."""
    from rps3.config.platform import load_platform_config
    from rps3.config.safety import load_safety_config
    from rps3.supervisor import GATE_AWAITING_EPOCH, ControllerGuard, GateStatus, ValveCommandGate
    platform, safety = load_platform_config(), load_safety_config()
    null = [platform.valve.null_voltage] * 3
    gate = ValveCommandGate(platform, safety.watchdog.command_timeout)
    guard = ControllerGuard(safety.watchdog, null, ("state", "trajectory"), initial_epoch=100)
    status, passing, reinitialised = None, [], []
    stall = range(1000, 1100)                      # samples whose commands the plant never takes in
    for k in range(2000):
        now = k * 1e-3
        if watched and status is not None and status.holds(guard.epoch) \
                and status.reason == GATE_AWAITING_EPOCH and guard.acting:
            guard.request_reinitialisation(status.message)
        guard.feed("state", now)
        guard.feed("trajectory", now)
        decision = guard.update(now)
        reinitialised.append(decision.reinitialise)
        command = guard.command(decision, [6.0, 6.0, 6.0])
        if k not in stall:
            assert gate.receive(now, command, now, decision.epoch)
        passing.append(gate.output(now) != null)
        status = GateStatus.of(gate.guard, now, k * 1_000_000)
    passing = np.array(passing)
    assert passing[:1000].all() and not passing[1021:1100].any()      # tripped after the timeout
    if watched:
        resumed = 1100 + int(np.argmax(passing[1100:]))
        assert passing[resumed:].all() and resumed - 1100 <= 2, resumed
        assert sum(reinitialised) == 2                                  # at the start and once after
    else:
        assert not passing[1100:].any(), "resumed on the old epoch"


@pytest.mark.parametrize("text, field", [
    ('{"state": "open", "reason": "", "epoch": 1, "stamp_ns": 0}', "valve_gate.state"),
    ('{"state": "holding", "reason": "", "epoch": 1, "stamp_ns": 0}', "valve_gate.reason"),
    ('{"state": "passing", "reason": "estop", "epoch": 1, "stamp_ns": 0}', "valve_gate.reason"),
    ('{"state": "passing", "reason": "", "epoch": -2, "stamp_ns": 0}', "valve_gate.epoch"),
    ('{"state": "passing", "reason": "", "epoch": 1.5, "stamp_ns": 0}', "valve_gate.epoch"),
    ('{"state": "passing", "reason": "", "epoch": 1, "stamp_ns": 0, "extra": 1}', "valve_gate"),
    ('{"state": "passing", "reason": "", "epoch": 1}', "valve_gate"),
    ('not json', "valve_gate"),
])
def test_a_malformed_gate_status_is_refused_naming_the_field(text, field):
    from rps3.safety import InputRejected
    from rps3.supervisor import GateStatus
    with pytest.raises(InputRejected) as error:
        GateStatus.from_json(text)
    assert error.value.field == field


def test_plant_faults_refuse_what_the_plant_cannot_do():
    from rps3.config.schema import ConfigError
    from rps3.fault_suite import load_plant_faults
    assert [f.kind for f in load_plant_faults("supply_drop", lockstep=True)] == ["supply_drop"]
    assert [f.kind for f in load_plant_faults("position_dropout", lockstep=False)] == ["position_dropout"]
    with pytest.raises(ConfigError, match="position_dropout.*lockstep"):
        load_plant_faults("position_dropout", lockstep=True)
    with pytest.raises(ConfigError, match="node_kill"):
        load_plant_faults("controller_kill", lockstep=False)
    with pytest.raises(ConfigError, match="unknown"):
        load_plant_faults("no_such_fault", lockstep=True)


# ---- reading a run back -------------------------------------------------------------------------

class Run:
    """A finished tracking episode read back from its bag (times s from the episode's start)."""

    def __init__(self, bag, namespace):
        from rps3.bag import custom_data, read_messages
        config = custom_data(bag)["rps3_run"]
        episodes = [c.Episode.from_json(json.dumps(e)) for e in config["episodes"]]
        self.episode = episode = next(e for e in episodes if e.phase == "tracking")
        topics = {c.full_name(t, namespace): t for t in (c.VALVE_VOLTAGES, c.GROUND_TRUTH, c.VALVE_GATE,
                                                         c.ESTIMATES)}
        commands, truth, self.gate, self.finite = {}, {}, [], True
        for topic, _, msg in read_messages(bag, set(topics)):
            kind = topics[topic]
            if kind is c.VALVE_GATE:
                self.gate.append(json.loads(msg.data))
                continue
            stamp = c.stamp_to_ns(msg.header.stamp)
            k = episode.index_of(stamp)
            field = {c.VALVE_VOLTAGES: "effort", c.GROUND_TRUTH: "position", c.ESTIMATES: "position"}[kind]
            values = np.asarray(getattr(msg, field), float)
            self.finite &= bool(np.isfinite(values).all())
            if k is None:
                continue
            if kind is c.VALVE_VOLTAGES:
                commands[k] = (values, c.epoch_of(msg.header.frame_id))
            elif kind is c.GROUND_TRUTH:
                truth[k] = values
        n = episode.samples
        assert sorted(commands) == list(range(n)) and sorted(truth) == list(range(n)), "samples lost"
        self.time = np.arange(n) * 1e-3
        self.u = np.array([commands[k][0] for k in range(n)])
        self.epoch = np.array([commands[k][1] for k in range(n)])
        self.truth = np.array([truth[k] for k in range(n)])
        # the rods' plan, as every node derives it from the run's configuration (rps3_graph.run)
        from rps3_graph.run import RunOptions, scenario_of, settings_of, trajectory_of
        options = RunOptions(**config["options"])
        self.plan = trajectory_of(episode, scenario_of(options), settings_of(options))
        self.desired = self.plan.position
        from rps3.config.platform import load_platform_config
        self.null = load_platform_config().valve.null_voltage
        self.at_null = np.all(self.u == self.null, axis=1)
        self.gate.sort(key=lambda g: g["stamp_ns"])

    def rod_error(self, mask):
        return float(np.max(np.abs(self.truth[mask][:, ROD] - self.desired[mask])))


IDENTIFICATION = 10.0        # s of excitation before an ARCPI run (as tests/test_graph.py)


def _graph_run(tmp_path, namespace, duration=DURATION, plant_parameters=None, during=None, controller="PID"):
    """One lockstep run of the whole graph under ``controller`` (ARCPI: after identification
    under PID); ``during(launcher)`` runs while it goes."""
    from rps3.launcher import GraphLauncher, Platform
    from rps3_graph.run import RunOptions
    run = tmp_path / "run"
    options = RunOptions(duration=duration, identification_duration=IDENTIFICATION if controller == "ARCPI" else 0.0)
    launcher = GraphLauncher(options, [controller], run,
                             [Platform(namespace, run / "bag")],
                             node_parameters={c.PLANT_NODE.node_name: plant_parameters or {}},
                             progress=lambda text: None)
    failure = []
    try:
        launcher.start()
        if during is not None:
            helper = threading.Thread(target=lambda: _capture(failure, during, launcher), daemon=True)
            helper.start()
        launcher.wait(timeout=300)
        launcher.wait_recorded()
        if during is not None:
            helper.join(timeout=60)
    finally:
        launcher.shutdown()
    if failure:
        raise failure[0]
    # (clean shutdown is tests/test_graph.py's subject; a node dying during the run raised above)
    return Run(run / "bag", namespace)


def _capture(failure, during, launcher):
    try:
        during(launcher)
    except BaseException as exc:  # noqa: BLE001 - re-raised in the test's thread
        failure.append(exc)


# ---- A: e-stop, reset, the controller re-initialises by itself ---------------------------------

class GraphClient:
    """An rclpy node of the test process, in its own context: e-stop client, gate/status readers."""

    def __init__(self, namespace, key_file, tracking_episode=0):
        import rclpy
        from rclpy.experimental import EventsExecutor
        from std_msgs.msg import String
        from std_srvs.srv import SetBool
        from rps3_msgs_py import ros
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("faults_test", namespace=f"/{namespace}", context=self.context)
        self.lock = threading.Lock()
        self.k = -1                          # the tracking episode's newest sample
        self.tracking_episode, self.key_file, self.namespace = tracking_episode, key_file, namespace
        self.gate = []
        self.node.create_subscription(String, c.EPISODE_STATUS.name, self.on_status,
                                      ros.topic_qos(c.EPISODE_STATUS, "lockstep"))
        self.node.create_subscription(String, c.VALVE_GATE.name, self.on_gate,
                                      ros.topic_qos(c.VALVE_GATE, "lockstep"))
        self.estop = self.node.create_client(SetBool, c.ESTOP_SERVICE)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        import rclpy.task
        self.stop = rclpy.task.Future()
        self.spinner = threading.Thread(target=self.spin, daemon=True)
        self.spinner.start()

    def spin(self):
        # as tests/test_graph_safety.py: this rclpy's EventsExecutor.spin() stops after a timer event
        while not self.stop.done():
            self.executor.spin_until_future_complete(self.stop, timeout_sec=0.1)

    def on_status(self, msg):
        status = json.loads(msg.data)
        if status["episode"] == self.tracking_episode:
            with self.lock:
                self.k = status["k"]

    def on_gate(self, msg):
        with self.lock:
            self.gate.append(json.loads(msg.data))

    def wait(self, condition, timeout, what):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if condition(self):
                    return
            time.sleep(0.02)
        raise AssertionError(f"{what}: not within {timeout} s")

    def engage_estop(self) -> int:
        """Call the plant's e-stop service; the stamp of the first sample it acts on."""
        import re
        from std_srvs.srv import SetBool
        assert self.estop.wait_for_service(timeout_sec=30)
        future = self.estop.call_async(SetBool.Request(data=True))
        deadline = time.monotonic() + 10
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert future.done() and future.result().success
        return int(re.search(r"t_k = (\d+) ns", future.result().message).group(1))

    def reset_estop(self) -> int:
        """The signed reset (./rps3 estop reset); the stamp of the first sample it acts on."""
        from rps3_plant.estop import reset
        return reset(self.key_file, self.namespace, timeout=30).stamp_ns

    def close(self):
        self.stop.set_result(True)
        self.spinner.join(timeout=5)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.parametrize("controller", ["PID", "ARC", "ARCPI"])
def test_estop_reset_the_controller_reinitialises_by_itself_and_rejoins(tmp_path, controller):
    from rps3.config.safety import load_safety_config
    from rps3.launcher import Platform
    safety = load_safety_config()
    namespace = f"gate_{controller.lower()}"
    engage_at, hold_for = 1500, 600            # samples: e-stop at 1.5 s, reset >= 0.6 s later
    marks = {}

    def estop_and_reset(launcher):
        key = launcher.command_key_file(Platform(namespace, tmp_path / "run" / "bag"))
        client = GraphClient(namespace, key, tracking_episode=1 if controller == "ARCPI" else 0)
        try:
            client.wait(lambda s: s.k >= engage_at, 240, "tracking under way")
            client.engage_estop()
            client.wait(lambda s: any(g["reason"] == "estop" for g in s.gate), 30, "plant reports the e-stop")
            with client.lock:
                held_from = client.k
            client.wait(lambda s: s.k >= held_from + hold_for, 60, "the run goes on under the e-stop")
            marks["reset_ns"] = client.reset_estop()
            estop_epoch = next(g["epoch"] for g in client.gate if g["reason"] == "estop")
            client.wait(lambda s: s.gate[-1]["state"] == "passing" and s.gate[-1]["epoch"] > estop_epoch,
                        60, "commands pass again after the reset (new epoch), with no controller restart")
            marks["gate"] = list(client.gate)
        finally:
            client.close()

    run = _graph_run(tmp_path, namespace, duration=8.0, during=estop_and_reset, controller=controller)
    assert run.finite, "a non-finite value in the bag"
    # the gate's story, as the plant told it: latched (reliable, keep last 1), so a reader as busy
    # as the recorder may miss a state that lasted a millisecond; the bag and this test's own
    # (idle) reader together hold every change
    told = {json.dumps(g, sort_keys=True) for g in run.gate + marks.get("gate", [])}
    gate = sorted((json.loads(g) for g in told), key=lambda g: (g["stamp_ns"], g["state"] == "passing"))
    story = [(g["state"], g["reason"]) for g in gate if g["stamp_ns"] >= run.episode.start_ns]
    compact = [s for i, s in enumerate(story) if i == 0 or s != story[i - 1]]
    # (awaiting_epoch lasts as long as the controller takes to answer, ~1 ms: a latched keep-last-1
    # topic may deliver only its successor to a busy reader, never lose the latest state)
    assert [s for s in compact if s != ("holding", "awaiting_epoch")][-3:] == [
        ("passing", ""), ("holding", "estop"), ("passing", "")], compact
    estop_g = next(g for g in gate[::-1] if g["reason"] == "estop")
    resumed_g = gate[-1]
    assert all(g["epoch"] == estop_g["epoch"] for g in gate if g["state"] == "holding"
               and g["stamp_ns"] > estop_g["stamp_ns"])      # the plant held the old initialisation
    k_estop = run.episode.index_of(estop_g["stamp_ns"])
    k_reset = run.episode.index_of(marks["reset_ns"])        # the step the reset acted on first
    k_resume = run.episode.index_of(resumed_g["stamp_ns"])
    assert k_estop < k_reset <= k_resume        # (the new epoch can pass on the reset's own sample)
    assert estop_g["epoch"] < resumed_g["epoch"]                              # a new initialisation
    # the controller followed the plant: it held null while the valves were held (no wind-up) ...
    lag = int(np.argmax(run.at_null[k_estop:])) if run.at_null[k_estop:].any() else None
    assert lag is not None and np.all(run.at_null[k_estop + lag:k_reset]), "controller acted under the e-stop"
    # ... and re-initialised by itself after the reset: new epoch, acting again to the end
    assert run.epoch[k_resume] == resumed_g["epoch"] > run.epoch[k_reset - 1]
    # (a PID re-initialised at rest where the rods stand may answer its first sample with exactly
    # the null voltage: no error, no integral yet; it acts from the samples after)
    assert not run.at_null[k_resume:k_resume + 20].all() and not run.at_null[-100:].all()
    # the first command is no jump: within twice the band of the commands that tracked in the
    # second before the e-stop, as after any hold (tests/test_rejoin.py); the e-stop shut the
    # supply, so the chambers lost air the controller must put back (rps3.safety.SupplyShutoff)
    tracking = (run.time > run.time[k_estop] - 1.0) & (run.time < run.time[k_estop])
    band = np.abs(run.u[tracking] - run.null).max()
    assert np.abs(run.u[k_resume] - run.null).max() <= 2 * band, "the first command after the reset jumped off null"
    # no jump: the reference restarts at rest where the rods stand and blends onto the trajectory
    # over rejoin_time (supervisor.RejoinReference, safety.yaml resume). Rebuilt here from the bag's
    # rods (at rest after the e-stop) and the plan, the rods must follow that blend within the
    # monitor's tracking-error limit; a controller that went for the trajectory at once would race
    # across the offset and leave the blend behind.
    from rps3.supervisor import RejoinReference
    rejoin = safety.resume.rejoin_time
    limit = safety.monitor.tracking_error_limit
    hold = run.truth[k_resume][ROD]
    offset = np.abs(run.desired[k_resume] - hold)
    blend = (run.time >= run.time[k_resume]) & (run.time < run.time[k_resume] + rejoin)
    reference = RejoinReference(rejoin, safety.resume.motion_time)
    reference.start(run.time[k_resume], run.plan.reference(k_resume), hold)
    blended = np.array([reference.apply(run.plan.reference(k), run.time[k]).position for k in np.flatnonzero(blend)])
    off_blend = float(np.max(np.abs(run.truth[blend][:, ROD] - blended)))
    speed = np.max(np.abs(run.truth[blend][:, ROD_SPEED]), axis=0)
    healthy = (run.time > 0.5) & (run.time < run.time[k_estop])
    # tracking resumed: after the blend, within the limit to the end, and the controller acting
    after = run.time >= run.time[k_resume] + rejoin
    assert after.sum() >= 500, "the run ended before tracking could be judged after the blend"
    before_error, after_error = run.rod_error(healthy), run.rod_error(after)
    print(f"\ne-stop at {run.time[k_estop]:.3f} s: controller at null {lag} ms later; reset seen at "
          f"{run.time[k_reset]:.3f} s, commands passing again at {run.time[k_resume]:.3f} s "
          f"({k_resume - k_reset} ms, epoch +{resumed_g['epoch'] - estop_g['epoch']}); offset at the "
          f"rejoin {np.round(offset * 1e3, 1)} mm; rods off the blend at most {off_blend * 1e3:.2f} mm "
          f"(limit {limit * 1e3:.0f}), peak rod speed in it {np.round(speed * 1e3)} mm/s; rod error "
          f"before the e-stop {before_error * 1e3:.2f} mm, after the blend {after_error * 1e3:.2f} mm")
    assert lag <= 20, "the controller saw the plant's hold late"
    # the reset opened the supply again: the controller's monitor sees it back (the supply sensor
    # read the atmosphere while it was shut) and acts after monitor.recovery_time
    assert k_resume - k_reset <= (safety.monitor.recovery_time + 0.02) * 1000, "the controller re-initialised late"
    assert np.max(offset) > limit, "the e-stop left no offset worth a blend: the rejoin was not exercised"
    assert off_blend < limit, "the rods left the blended reference (a jump towards the trajectory)"
    assert after_error < safety.monitor.tracking_error_limit


# ---- B: fault scenarios applied by the plant node ----------------------------------------------

def _expected(name):
    from rps3.config.safety import load_safety_config
    from rps3.fault_suite import load_fault_file, resolve_bound
    scenario = load_fault_file(name)
    safety = load_safety_config()
    period = c.CONTROL_PERIOD_NS * 1e-9
    expect = scenario.expect
    safe = resolve_bound(expect.safe_within, safety, period) if expect.safe_state else None
    resume = resolve_bound(expect.resume_within, safety, period) if expect.resume_within else None
    return scenario, safety, safe, resume


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.parametrize("name", ["supply_drop", "position_freeze"])
def test_a_fault_scenario_on_the_graph_meets_its_expectation(tmp_path, name):
    scenario, safety, safe_bound, resume_bound = _expected(name)
    assert scenario.duration <= DURATION and scenario.expect.safe_state
    run = _graph_run(tmp_path, f"fault_{name}", plant_parameters={"fault_scenario": name})
    start, end = scenario.start, scenario.end
    assert run.finite, "a non-finite value in the bag"
    if name == "supply_drop":                  # the plant applied it to the physics (truth)
        supply = c.GROUND_TRUTH_NAMES.index("supply_pressure")
        during = (run.time >= start + 0.002) & (run.time < end)
        assert np.all(run.truth[during, supply] < safety.monitor.supply_min)
        assert np.all(run.truth[run.time < start, supply] > safety.monitor.supply_min)
    before = run.time < start - 1e-9
    assert not run.at_null[before][1:].any(), "held before the fault"      # k = 0 is the start
    held = np.flatnonzero(run.at_null & (run.time >= start - 1e-9))
    assert held.size, "never reached the safe state (valves at null)"
    safe_time = run.time[held[0]] - start
    # the plant's gate never held: the controller's own monitor and guard chose null
    assert all(g["state"] == "passing" for g in run.gate if g["stamp_ns"] > run.episode.start_ns)
    line = f"\n{name}: valves at null {safe_time * 1e3:.1f} ms after the fault (bound {safe_bound * 1e3:.0f} ms)"
    assert safe_time <= safe_bound + 1e-9
    if scenario.expect.resumes:
        resumed = np.flatnonzero(~run.at_null & (run.time >= end - 1e-9) & (run.time > run.time[held[0]]))
        assert resumed.size, "tracking did not resume"
        resume_time = run.time[resumed[0]] - end
        assert run.epoch[resumed[0]] > run.epoch[held[0]]                  # re-initialised
        final = run.time >= run.time[-1] - 0.5
        error = run.rod_error(final)
        line += (f"; resumed {resume_time * 1e3:.0f} ms after it cleared (bound {resume_bound * 1e3:.0f} ms); "
                 f"rod error over the last 0.5 s {error * 1e3:.2f} mm")
        print(line)
        assert resume_time <= resume_bound + 1e-9
        assert not run.at_null[final].any() and error < safety.monitor.tracking_error_limit
    else:
        print(line + "; held to the end of the run (the fault latches)")
        assert run.at_null[held[0]:].all(), "resumed where the scenario expects the safe state to hold"


def test_a_data_path_lost_mid_run_is_named_and_the_deaf_node_restarted(tmp_path):
    """The controller stops receiving joint_states at 2 s (fault_lost_input: every message dropped,
    as a data path lost after the start would; its subscription stays): the lockstep loop stands
    still, the sequencer finds in the nodes' /diagnostics that the controller lacks what the plant
    sent (deaf_timeout) and names it, the launcher restarts it, and the restarted controller (the
    fault happens once per run) rejoins: the run ends with every sample and a command for each."""
    from dataclasses import replace
    from rps3.config.graph import load_graph_config
    from rps3.launcher import GraphLauncher, Platform
    from rps3_graph.run import RunOptions
    namespace, run = "deaf", tmp_path / "run"
    launcher = GraphLauncher(RunOptions(duration=DURATION), ["PID"], run, [Platform(namespace, run / "bag")],
                             node_parameters={c.CONTROLLER_NODE.node_name: {
                                 "fault_lost_input": f"{c.JOINT_STATES.name}@2.0"}},
                             progress=lambda text: None,
                             graph_config=replace(load_graph_config(), deaf_timeout=3.0))
    try:
        launcher.start()
        launcher.wait(timeout=300)
        launcher.wait_recorded()
    finally:
        codes = launcher.shutdown()
    logs = run / "logs" / namespace
    said = (logs / "sequencer.log").read_text()
    assert f"{c.Status.DEAF} controller controller /{namespace}/{c.JOINT_STATES.name}" in said
    assert "fault injection" in (logs / "controller.log").read_text()
    assert (logs / "controller.restart1.log").exists(), "the deaf controller was not restarted"
    assert not {k: v for k, v in codes.items() if v not in (0, -2)}, codes
    r = Run(run / "bag", namespace)          # every sample and a command for each (it asserts so)
    assert len(r.time) == r.episode.samples and r.finite
