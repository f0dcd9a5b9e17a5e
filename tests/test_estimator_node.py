"""The estimator node's lockstep bookkeeping, in process (no graph, nothing spun): samples fed to
its subscriptions' callbacks as the DDS histories deliver them, estimates captured instead of sent.

Two stalls seen on the graph: (1) while configured for a non-adaptive episode the node cleared
its buffers, so a sample 0 of the next episode that came before that episode was configured was
lost and the controller waited for estimate(0) for ever; (2) a command SIGKILLed on its way (the
plant and the recorder got it, the estimator did not) left the estimator waiting for u(k-1) while
the next command was already in."""
import json

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from rps3_msgs_py import cdr, contract as c, ros  # noqa: E402
from rps3_graph.run import RunOptions, episodes, scenario_of, settings_of  # noqa: E402

SECONDS = 1.0


class _Estimator:
    def __init__(self, controllers, **parameters):
        args = ["--ros-args", "-p", f"duration:={SECONDS}"]
        for name, value in parameters.items():
            args += ["-p", f"{name}:={value}"]
        rclpy.init(args=args)
        from rps3_controller.estimator_node import EstimatorNode
        self.node = EstimatorNode()
        options = RunOptions(duration=SECONDS)
        self.schedule = episodes(scenario_of(options), settings_of(options), controllers)
        self.estimates: list[int] = []         # stamps of the estimates published, in order
        self.published: dict[int, np.ndarray] = {}      # stamp -> the estimate's 12 numbers
        self.node.pub = type("Capture", (), {"publish": lambda _, raw: self.capture(raw)})()
        self.rods, self.pressures, self.valves = (ros.state_encoder(n) for n in
                                                  (c.ROD_NAMES, c.PRESSURE_NAMES, c.VALVE_NAMES))

    def capture(self, raw: bytes) -> None:
        view = cdr.JointStateView(raw)
        self.estimates.append(view.stamp)
        self.published[view.stamp] = np.array(view.position)

    def announce(self, index: int) -> c.Episode:
        from std_msgs.msg import String
        episode = self.schedule[index]
        self.node.on_episode(String(data=episode.to_json()))
        return episode

    def deliver(self, topic: c.Topic, raw: bytes) -> None:
        """As the executor would: through the node's subscription callback (GraphNode's wrapper
        included)."""
        name = self.node.resolve_topic_name(topic.name)
        next(s for s in self.node.subscriptions if s.topic_name == name).callback(raw)

    def sample(self, episode: c.Episode, k: int) -> None:
        # a rod swinging about mid-stroke and pressures that follow it: something to learn from
        stamp, phase = episode.stamp_ns(k), 2 * np.pi * k / 400 + np.arange(3)
        self.deliver(c.JOINT_STATES, ros.encode_joint_states(self.rods, stamp, 0.02 * np.sin(phase)))
        self.deliver(c.PRESSURES, ros.encode_pressures(self.pressures, stamp, 4e5 + 1e5 * np.cos(phase),
                                                       3e5 - 1e5 * np.cos(phase), 7e5))

    def command(self, episode: c.Episode, k: int) -> None:
        u = 5.0 + 1.5 * np.cos(2 * np.pi * k / 400 + np.arange(3))
        self.deliver(c.VALVE_VOLTAGES, ros.encode_valve_voltages(self.valves, episode.stamp_ns(k), u, 1))

    def run(self, episode: c.Episode, ks) -> None:
        for k in ks:
            self.sample(episode, k)
            self.command(episode, k)

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown()


@pytest.fixture
def estimator():
    harness = _Estimator(["PID", "ARC"])
    yield harness
    harness.close()


def test_a_sample_of_the_next_episode_that_comes_before_its_announcement_is_kept(estimator):
    pid, arc = estimator.schedule
    assert (pid.controller, arc.controller) == ("PID", "ARC")
    estimator.announce(0)
    for k in range(3):                         # PID: nothing to estimate, nothing kept
        estimator.sample(pid, k)
        estimator.command(pid, k)
    assert estimator.estimates == [] and not estimator.node.rods
    estimator.sample(arc, 0)                   # the plant is already at the ARC episode's sample 0
    estimator.announce(1)
    # the initial estimate (t_-1), and sample 0 folded in at once (it needs no command)
    assert estimator.estimates == [arc.stamp_ns(-1), arc.stamp_ns(0)]
    estimator.command(arc, 0)
    estimator.sample(arc, 1)
    assert estimator.estimates == [arc.stamp_ns(k) for k in (-1, 0, 1)]


def test_a_command_lost_on_its_way_does_not_stop_the_estimates(estimator):
    arc = estimator.schedule[1]
    estimator.announce(1)
    for k in range(6):
        estimator.sample(arc, k)
        if k != 2:                             # u(2) died with its controller on the way here
            estimator.command(arc, k)
    assert estimator.estimates == [arc.stamp_ns(k) for k in range(-1, 6)]


# ---- the checkpoint a restart resumes from ------------------------------------------------------
def _estimator_run(ks, **parameters):
    """An ARC episode fed the samples ``ks``; returns the harness's published estimates."""
    harness = _Estimator(["PID", "ARC"], **parameters)
    try:
        arc = harness.announce(1)
        harness.run(arc, ks)
        return arc, harness.published
    finally:
        harness.close()


def test_a_restarted_estimator_resumes_from_its_predecessors_last_checkpoint(tmp_path):
    from rps3_controller.estimator_node import EstimateCheckpoint
    checkpoint = tmp_path / "state" / "estimator_checkpoint.json"
    arc, before = _estimator_run(range(0, 260), checkpoint_file=checkpoint,
                                 checkpoint_every=100)
    kept = EstimateCheckpoint.from_json(checkpoint.read_text())
    assert (kept.episode, kept.start_ns, kept.controller, kept.k) == (arc.index, arc.start_ns, "ARC", 200)
    theta_kept = np.concatenate([np.ravel(kept.theta), kept.theta_b, kept.load])
    np.testing.assert_array_equal(theta_kept, before[arc.stamp_ns(200)])
    theta_0 = before[arc.stamp_ns(-1)]
    assert np.linalg.norm(theta_kept - theta_0) > 1.0          # it did learn: a checkpoint that tells

    # the restarted node joins at sample 300 (lockstep: the oldest sample its history delivers)
    _, resumed = _estimator_run(range(300, 303), checkpoint_file=checkpoint)
    _, afresh = _estimator_run(range(300, 303))
    first = arc.stamp_ns(300)
    assert set(resumed) == set(afresh)
    # from the checkpoint, not from theta_hat(0): one update away from the one, far from the other
    assert np.linalg.norm(resumed[first] - theta_kept) < 0.1 * np.linalg.norm(afresh[first] - theta_kept)


def test_a_node_that_starts_an_episode_from_sample_0_ignores_any_checkpoint(tmp_path):
    """An earlier lockstep run has the same episodes (same start, same controller): its checkpoint
    must not change a new run's numbers (the launcher also clears it when a run starts)."""
    checkpoint = tmp_path / "estimator_checkpoint.json"
    _estimator_run(range(0, 150), checkpoint_file=checkpoint, checkpoint_every=100)
    assert checkpoint.exists()
    _, again = _estimator_run(range(0, 50), checkpoint_file=checkpoint)
    _, plain = _estimator_run(range(0, 50))
    assert set(again) == set(plain)
    for stamp in plain:
        np.testing.assert_array_equal(again[stamp], plain[stamp])


@pytest.mark.parametrize("text, field", [
    ("{not json", "not JSON"),
    ('{"episode": 1, "start_ns": 0, "controller": "ARC", "k": "200", "theta": [], "theta_b": []}', "k:"),
    ('{"episode": 1, "start_ns": 0, "controller": "ARC", "k": 200, "theta": [[1, 2]], "theta_b": [0, 0, 0]}',
     "theta:"),
    ('{"episode": 1, "start_ns": 0, "controller": "ARC", "k": 200, "theta": [[1, 2, 3], [1, 2, 3], [1, 2, 3]],'
     ' "theta_b": [0, NaN, 0]}', "theta_b:"),
])
def test_a_malformed_checkpoint_is_refused_naming_the_field(text, field):
    from rps3_controller.estimator_node import EstimateCheckpoint
    with pytest.raises(ValueError, match=field):
        EstimateCheckpoint.from_json(text)


def test_a_restart_with_a_bad_checkpoint_starts_afresh_and_runs_on(tmp_path):
    """Outside B_theta (Eq. 16), or not a checkpoint at all: ignored with a warning, the
    estimates are those of a node with none."""
    checkpoint = tmp_path / "estimator_checkpoint.json"
    _, afresh = _estimator_run(range(300, 303))
    options = RunOptions(duration=SECONDS)
    arc = episodes(scenario_of(options), settings_of(options), ["PID", "ARC"])[1]
    outside = {"episode": arc.index, "start_ns": arc.start_ns, "controller": "ARC", "k": 200,
               "theta": [[1e9, 20.0, 10.0]] * 3, "theta_b": [0.0, 0.0, 0.0]}
    for text in (json.dumps(outside), "garbage"):
        checkpoint.write_text(text)
        _, got = _estimator_run(range(300, 303), checkpoint_file=checkpoint)
        assert set(got) == set(afresh)
        for stamp in afresh:
            np.testing.assert_array_equal(got[stamp], afresh[stamp])


# ---- fault injection: a lost input (rps3_graph.node.GraphNode, fault_lost_input) ----------------
def test_a_lost_input_drops_its_messages_once_per_run_and_a_bad_one_is_refused(tmp_path, monkeypatch):
    """fault_lost_input = 'joint_states@0': from sample time 0 of its episode on the node gets no
    rod sample (no estimate of a sample, only the initial one), and leaves its mark in ROS_LOG_DIR,
    so the next incarnation (a restart) receives again. A malformed value stops the node, naming
    the parameter."""
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path))
    lost = _Estimator(["PID", "ARC"], fault_lost_input=f"{c.JOINT_STATES.name}@0.0")
    try:
        arc = lost.announce(1)
        lost.run(arc, range(0, 5))
        assert lost.estimates == [arc.stamp_ns(-1)]
    finally:
        lost.close()
    assert (tmp_path / f"estimator.lost_input.{c.JOINT_STATES.name}").exists()
    again = _Estimator(["PID", "ARC"], fault_lost_input=f"{c.JOINT_STATES.name}@0.0")
    try:
        arc = again.announce(1)
        again.run(arc, range(0, 5))
        assert again.estimates == [arc.stamp_ns(k) for k in range(-1, 5)]
    finally:
        again.close()
    for bad in ("joint_states", "no_such_stream@1", "joint_states@soon", "joint_states@1+0", "joint_states@1+x"):
        with pytest.raises(ValueError, match="fault_lost_input"):
            _Estimator(["PID", "ARC"], fault_lost_input=bad)
        rclpy.shutdown()
