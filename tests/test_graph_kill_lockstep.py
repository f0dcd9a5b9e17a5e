"""Issue 5 on the lockstep graph: SIGKILL and restart of the controller, the trajectory node and the estimator.

Lockstep (the simulation's default clock): the plant steps only on the command for its current
sample, so while the controller is dead, or the trajectory node or the estimator whose samples the
ARC controller waits for, simulated time stands still and no valve acts on a stale command: the lockstep form of the
safe state (the real-time form, null within the watchdog, is tests/test_graph_kill.py). The
restarted node picks the episode up from the latched ``episode`` and the transient-local samples,
the controller re-initialises under a new epoch, and tracking must come back to its normal
accuracy once the rejoin blend is over. Unlike the real-time graph on this VM, the lockstep graph
tracks, so recovery is judged in every run. Starts ROS 2 processes in the test session's own DDS
domain (tests/conftest.py), loopback only.
"""
from __future__ import annotations

import json
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

pytest.importorskip("rclpy")
from rps3_msgs_py import contract as c  # noqa: E402
from graph_waits import wait_until  # noqa: E402

NS = "lockkill"
SECONDS = 17.0                 # simulated tracking
# (node, simulated s at which it is killed), each judged in its own window. A restarted controller
# joins the loop at the sample the plant waits for: every older sample the writers' transient-local
# histories (5000 samples) replay is dropped uncomputed and unjudged, and it re-initialises there
# (new epoch, rejoin from where the rods stand; controller_node, "joining the loop"): at 2 s with
# the whole episode still in the history, at 8 s after sample 0 left it (before that join, a replay
# judged before its successor arrived tripped the 10 mm tracking latch in a CI run). The
# trajectory node republishes its window ahead from where the plant stands. The estimator's, at
# 14 s, finds sample 0 gone and starts from the oldest sample delivered, re-initialised there
# (nodes_common.EpisodeNode.lockstep_resume; before that fix it waited for sample 0 for ever). It
# comes last, more than 5 s after the controller's restart: it replays from the oldest rod sample
# held and needs u(k-1) for each, and a restarted controller publishes no commands before the
# sample it joined at, so an estimator restarted sooner waits for a command that never comes
# (README, "Safety and faults"). It resumes from the estimate its predecessor kept (the checkpoint,
# rps3_controller.estimator_node), so the rods are as close to the plan as in the undisturbed run
# at the same time (re-learning from theta_hat(0), as before the checkpoint, left them about 1 mm
# further for the rest of the run).
KILLS = (("controller", 2.0), ("trajectory", 5.0), ("controller", 8.0), ("estimator", 14.0))
DEAD_FOR = 1.0                 # wall s between a kill and its restart
RESUME_MARGIN = 0.5e-3         # m: beyond the undisturbed run's worst rod error in the same window


def _progress(logs):
    path = logs / "sequencer.log"
    if not path.exists():
        return -1
    lines = [line.split() for line in path.read_text().splitlines() if line.startswith(c.Status.PROGRESS + " ")]
    return int(lines[-1][2]) if lines else -1


def _wait(condition, timeout, what):
    wait_until(condition, timeout, what, poll=0.02)   # the kill lands close to its sample


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from rps3.bag import read_messages, custom_data
    from rps3.launcher import GraphLauncher, Platform
    from rps3_graph.run import RunOptions, scenario_of, settings_of, trajectory_of
    root = tmp_path_factory.mktemp("lockkill") / "run"
    launcher = GraphLauncher(RunOptions(duration=SECONDS), ["ARC"], root, [Platform(NS, root / "bag")],
                             node_parameters={c.SEQUENCER_NODE.node_name: {"progress_every": 0.002}},
                             progress=lambda _: None)
    logs = root / "logs" / NS
    progress_at_kill, progress_after_outage = {}, {}
    try:
        launcher.start()
        for node, at in KILLS:
            # (supervised meanwhile, as launcher.wait() would: a process that does not connect is restarted)
            _wait(lambda: launcher.supervise() or _progress(logs) >= int(at * 1000), 300, f"{at} s simulated")
            launcher.kill(node, NS)
            progress_at_kill[node, at] = _progress(logs)
            time.sleep(DEAD_FOR)
            progress_after_outage[node, at] = _progress(logs)
            launcher.restart(node, NS)
        launcher.wait(timeout=180)
        launcher.wait_recorded()
    finally:
        codes = launcher.shutdown()
    bag = root / "bag"
    config = custom_data(bag)["rps3_run"]
    options = RunOptions.from_parameters(config["options"])
    episode = c.Episode.from_json(json.dumps(config["episodes"][0]))
    plan = trajectory_of(episode, scenario_of(options), settings_of(options))
    rods, commands, non_finite = {}, {}, 0
    for topic, _, msg in read_messages(bag, {c.full_name(c.JOINT_STATES, NS), c.full_name(c.VALVE_VOLTAGES, NS),
                                             c.full_name(c.ESTIMATES, NS), c.full_name(c.PRESSURES, NS)}):
        stamp = c.stamp_to_ns(msg.header.stamp)
        values = np.concatenate([np.asarray(msg.position, float), np.asarray(msg.effort, float)])
        non_finite += int(np.count_nonzero(~np.isfinite(values)))
        if topic.endswith(c.JOINT_STATES.name):
            rods[stamp] = np.asarray(msg.position, float)
        elif topic.endswith(c.VALVE_VOLTAGES.name):
            commands.setdefault(stamp, []).append(c.epoch_of(msg.header.frame_id))
    from rps3.experiment import run_tracking
    scenario = scenario_of(options)
    undisturbed = run_tracking("ARC", settings_of(options), plan, scenario.load, scenario.seed, None, None)
    return dict(codes=codes, episode=episode, plan=plan, rods=rods, commands=commands,
                non_finite=non_finite, at_kill=progress_at_kill, after_outage=progress_after_outage,
                undisturbed=undisturbed)


MAX_LOST_AT_A_KILL = 3     # commands a SIGKILLed controller may take with it (see below)


PROGRESS_IN_FLIGHT = 300        # samples a progress report can lag the plant (as below)


def _controller_outages(run) -> list[tuple[int, int]]:
    """[first, last] sample of each controller kill: from the sample it was killed at to where the
    plant still stood after the outage (it cannot step without a command), as the sequencer's
    progress said then, plus what a report in flight may lag."""
    return [(int(at * 1000), run["after_outage"][node, at] + PROGRESS_IN_FLIGHT)
            for node, at in KILLS if node == "controller"]


def test_the_run_completes_after_every_restart_with_every_sample_and_no_nan(run):
    """Every sample recorded, and a command for each but what a SIGKILLed controller took with it:
    its last command can reach the plant (which steps on it) and not the recorder, whose copy its
    dead writer can no longer repair (seen: one sample at the 8 s kill in CI, one at the 2 s kill
    here, where the plant stepped on it only about 1 s after the kill)."""
    e = run["episode"]
    assert not {k: v for k, v in run["codes"].items() if v not in (0, -2)}, run["codes"]
    assert len(run["rods"]) == e.samples
    missing = [k for k in range(e.samples - 1) if e.stamp_ns(k) not in run["commands"]]
    outages = _controller_outages(run)
    unexplained = [k for k in missing if not any(lo <= k <= hi for lo, hi in outages)]
    assert not unexplained, f"samples without a command away from any controller kill: {unexplained[:10]}"
    for lo, hi in outages:
        lost = [k for k in missing if lo <= k <= hi]
        assert len(lost) <= MAX_LOST_AT_A_KILL, f"{len(lost)} commands missing at the kill at sample {lo}"
    assert run["non_finite"] == 0


TRAJECTORY_LEAD = 1000          # samples the trajectory node publishes ahead (its `lead` default)


def test_simulated_time_stands_still_while_a_node_is_dead(run):
    """The sequencer's progress (what the plant published) does not move during the outage, but
    for one progress report still in flight (300 samples) and, for the trajectory node, the window
    of desired samples it had already published ahead."""
    for node, at in KILLS:
        moved = run["after_outage"][node, at] - run["at_kill"][node, at]
        allowed = 300 + (TRAJECTORY_LEAD if node == "trajectory" else 0)
        assert moved <= allowed, f"{node} dead at {at} s, yet the plant published {moved} more samples"


def test_the_restarted_controller_takes_over_under_a_new_epoch(run):
    """The plant steps on the first valid command for its sample: up to the kill that is the old
    controller's, from the restart on the new one's, under a larger epoch, exactly once per restart
    (the restarted controller answers no replayed sample, save one the replay burst paused after,
    which the plant ignores: it then joins again)."""
    e, commands = run["episode"], run["commands"]
    answered = [k for k in range(e.samples - 1) if e.stamp_ns(k) in commands]   # see the test above
    epochs = {k: min(commands[e.stamp_ns(k)]) for k in answered}
    changes = [(before, k) for before, k in zip(answered, answered[1:]) if epochs[k] != epochs[before]]
    kills = [int(at * 1000) for node, at in KILLS if node == "controller"]
    for kill_k, next_kill_k in zip(kills, kills[1:] + [e.samples]):
        after = [(before, k) for before, k in changes if kill_k <= k < next_kill_k]
        assert len(after) == 1, f"the epoch changed at samples {after} after the restart at {kill_k} (once expected)"
        before, k = after[0]
        assert epochs[k] > epochs[before]
        assert k - kill_k < 1000, f"new epoch only at sample {k}"


def test_tracking_recovers_after_each_restart(run):
    """Once the rejoin blend is over, the rods are as close to the plan as the undisturbed run
    (the in-process runner, same seed) within half a millimetre: in the same window after each of
    the controller's restarts (re-initialised where the plant waited: its observer and model state
    start afresh, the estimate is the running estimator's), the trajectory node's (it has no
    state to lose) and the estimator's (it resumes from its checkpoint)."""
    from rps3.config.safety import load_safety_config
    rejoin = load_safety_config().resume.rejoin_time
    e, plan, rods, ref = run["episode"], run["plan"], run["rods"], run["undisturbed"]

    def undisturbed(window):
        return max(float(np.max(np.abs(ref.rod_measured[k] - ref.rod_desired[k]))) for k in window)
    for node, at in KILLS:
        start = int((at + 0.5 + rejoin + 0.3) * 1000)      # the kill lands within 0.5 s of `at`
        window = range(start, min(start + 1000, e.samples))
        error = max(float(np.max(np.abs(rods[e.stamp_ns(k)] - plan.position[k]))) for k in window)
        normal = undisturbed(window)
        print(f"\n{node} restart at {at} s: worst rod error {error * 1e3:.2f} mm over samples "
              f"{window.start}-{window.stop} (undisturbed run {normal * 1e3:.2f} mm)")
        assert error < normal + RESUME_MARGIN, f"{node} at {at} s: {error * 1e3:.2f} mm after the rejoin"


class _JoiningController:
    """A controller node in this process, fed by hand as a restart's replay burst feeds it: each
    stream's history in order, one stream after another (samples up to ``k`` per call), its
    valve commands captured as (k, epoch) instead of sent. Nothing else on the graph listens."""

    def __init__(self, seconds: float):
        import rclpy
        from rps3.experiment import trajectory_for
        from rps3_msgs_py import ros
        from rps3_graph.run import RunOptions, scenario_of, settings_of
        rclpy.init(args=["--ros-args", "-p", f"duration:={seconds}"])
        from rps3_controller.controller_node import ControllerNode
        self.node = ControllerNode()
        options = RunOptions(duration=seconds)
        settings, scenario = settings_of(options), scenario_of(options)
        self.plan = trajectory_for(settings, scenario.trajectory, scenario.duration)
        self.episode = c.Episode(0, "tracking", "ARC", scenario.load, scenario.seed, len(self.plan),
                                 1_000_000_000, initial_posture=tuple(float(v) for v in self.plan.posture[0]))
        self.sent = []
        self.node.pub_u = type("Capture", (), {"publish": lambda _, msg: self.sent.append(self._command(msg))})()
        from std_msgs.msg import String
        self.String = String
        self.node.on_episode(String(data=self.episode.to_json()))
        self.theta = (np.asarray(self.node.core.controller.initial_theta, float), np.zeros(3))
        air = settings.platform.air
        self.pressure = (np.full(3, 4e5), np.full(3, 3e5), air.supply_pressure)
        self.ros = ros
        self.fed = {"rods": -1, "pressures": -1, "estimates": -1, "desired": -1}

    def _command(self, msg):
        from rps3_msgs_py import cdr
        if isinstance(msg, (bytes, bytearray, memoryview)):
            view = cdr.JointStateView(bytes(msg))
            return self.episode.index_of(view.stamp), c.epoch_of(view.frame_id)
        return self.episode.index_of(c.stamp_to_ns(msg.header.stamp)), c.epoch_of(msg.header.frame_id)

    def feed(self, stream: str, up_to: int) -> None:
        ros, node, e = self.ros, self.node, self.episode
        for k in range(self.fed[stream] + 1, up_to + 1):
            stamp = e.stamp_ns(k)
            if stream == "rods":
                node.on_rods(ros.encode_joint_states(ros.state_encoder(c.ROD_NAMES), stamp, self.plan.position[k]))
            elif stream == "pressures":
                node.on_pressures(ros.encode_pressures(ros.state_encoder(c.PRESSURE_NAMES), stamp, *self.pressure))
            elif stream == "estimates":
                node.on_estimates(ros.encode_estimates(ros.state_encoder(c.ESTIMATE_NAMES), stamp, *self.theta))
            else:
                node.on_desired(ros.encode_desired(ros.desired_encoder(), stamp, k, self.plan.reference(k)))
        self.fed[stream] = max(self.fed[stream], up_to)

    def burst(self, up_to: int) -> None:
        for stream in ("desired", "rods", "pressures", "estimates"):
            self.feed(stream, min(up_to + 1000, self.episode.samples - 1) if stream == "desired" else up_to)

    def status(self, k: int) -> None:
        self.node.on_status(self.String(data=json.dumps({"episode": 0, "k": k, "samples": self.episode.samples,
                                                         "done": False})))

    def acknowledge(self, epoch: int, k: int) -> None:
        from rps3.supervisor import GateStatus
        self.node.on_valve_gate(self.String(data=GateStatus("passing", "", epoch, self.episode.stamp_ns(k)).to_json(self.node.key)))

    def close(self) -> None:
        import rclpy
        self.node.destroy_node()
        rclpy.shutdown()


def test_a_restarted_controller_answers_only_the_sample_the_plant_waits_for():
    """No graph: the join protocol against a replay burst as the DDS histories deliver it. The
    plant waits at sample 2500; the burst pauses at 2450 (all four streams caught up there), so
    the controller answers 2450 (it cannot know better) once it has heard the plant's gate, and then nothing while only 2451 follows
    unacknowledged; once 2452 shows 2450 was a replay, it joins again at the newest sample only
    when the slowest stream reaches it (no answer to anything between), under a new epoch; it
    takes the next sample only once the plant acknowledged that epoch. A replay that ends one
    sample after the answered one is resolved by the acknowledgement's timeout instead."""
    harness = _JoiningController(3.0)
    try:
        harness.status(2400)
        harness.burst(2450)
        assert harness.sent == [], "answered before hearing the plant's gate, which acknowledges the answer"
        harness.acknowledge(1, 2400)               # the predecessor's epoch, latched, heard last
        assert [k for k, _ in harness.sent] == [2450], harness.sent
        first_epoch = harness.sent[0][1]
        harness.burst(2451)
        harness.node.on_join_timer()
        assert len(harness.sent) == 1, "answered while the plant may be stepping on its first answer"
        harness.status(2500)
        harness.burst(2500)
        assert [k for k, _ in harness.sent] == [2450, 2500], harness.sent
        epoch = harness.sent[1][1]
        assert epoch > first_epoch
        harness.feed("rods", 2501)                 # the plant stepped on it ...
        harness.feed("pressures", 2501)
        assert len(harness.sent) == 2, "went on before the plant acknowledged the epoch"
        harness.acknowledge(epoch, 2500)           # ... and says so
        assert harness.sent[2:] == [(2501, epoch)], harness.sent
        # the other way a paused burst shows: one more sample, then nothing
        harness.node.configure(harness.episode)
        harness.sent.clear()
        harness.node.join_ack_timeout = 0.05
        harness.fed = {"rods": 2899, "pressures": 2899, "estimates": 2898, "desired": 2899}
        harness.status(2800)
        harness.burst(2900)
        harness.burst(2901)
        time.sleep(0.1)
        harness.node.on_join_timer()
        assert [k for k, _ in harness.sent] == [2900, 2901] and harness.sent[1][1] > harness.sent[0][1], harness.sent
    finally:
        harness.close()


def test_the_rods_keep_near_the_plan_through_each_controller_rejoin(run):
    """A restarted controller joins while the rods still move with the plan (simulated time stood
    still): its rejoin starts from their velocity and acceleration (rps3.velocity.rod_motion), so
    through the blend the rods stay within the monitor's tracking-error limit plus the error they
    had before the kill (the blend inherits it). Measured: 8.6 mm (error before 5.1 mm) and 7.9 mm
    (3.0 mm); a rejoin from rest braked them to 31.5 and 14.3 mm behind the plan."""
    from rps3.config.safety import load_safety_config
    limit = load_safety_config().monitor.tracking_error_limit
    e, plan, rods = run["episode"], run["plan"], run["rods"]

    def worst(ks):
        return max(float(np.max(np.abs(rods[e.stamp_ns(k)] - plan.position[k]))) for k in ks)
    for node, at in KILLS:
        if node != "controller":
            continue
        k = int(at * 1000)
        before, through = worst(range(k - 1000, k)), worst(range(k, min(k + 2500, e.samples)))
        print(f"\ncontroller restart at {at} s: rods at most {through * 1e3:.2f} mm off the plan through the "
              f"rejoin (before the kill {before * 1e3:.2f} mm)")
        assert through < limit + before, (f"controller restart at {at} s: rods {through * 1e3:.1f} mm off the plan "
                                          f"through the rejoin")
