"""The estimator node's lockstep bookkeeping, in process (no graph, nothing spun): samples fed to
its callbacks as the DDS histories deliver them, estimates captured instead of sent.

Two stalls seen on the graph: (1) while configured for a non-adaptive episode the node cleared
its buffers, so a sample 0 of the next episode that came before that episode was configured was
lost and the controller waited for estimate(0) for ever; (2) a command SIGKILLed on its way (the
plant and the recorder got it, the estimator did not) left the estimator waiting for u(k-1) while
the next command was already in."""
import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from rps3_msgs_py import cdr, contract as c, ros  # noqa: E402
from rps3_msgs_py.run import RunOptions, episodes, scenario_of, settings_of  # noqa: E402

SECONDS = 1.0


class _Estimator:
    def __init__(self, controllers):
        rclpy.init(args=["--ros-args", "-p", f"duration:={SECONDS}"])
        from rps3_controller.estimator_node import EstimatorNode
        self.node = EstimatorNode()
        options = RunOptions(duration=SECONDS)
        self.schedule = episodes(scenario_of(options), settings_of(options), controllers)
        self.estimates: list[int] = []         # stamps of the estimates published, in order
        self.node.pub = type("Capture", (), {"publish": lambda _, raw: self.estimates.append(cdr.stamp_ns(raw))})()
        self.rods, self.pressures, self.valves = (ros.state_encoder(n) for n in
                                                  (c.ROD_NAMES, c.PRESSURE_NAMES, c.VALVE_NAMES))

    def announce(self, index: int) -> c.Episode:
        from std_msgs.msg import String
        episode = self.schedule[index]
        self.node.on_episode(String(data=episode.to_json()))
        return episode

    def sample(self, episode: c.Episode, k: int) -> None:
        stamp = episode.stamp_ns(k)
        self.node.on_rods(ros.encode_joint_states(self.rods, stamp, np.full(3, 1e-3 * k)))
        self.node.on_pressures(ros.encode_pressures(self.pressures, stamp, np.full(3, 4e5), np.full(3, 3e5), 7e5))

    def command(self, episode: c.Episode, k: int) -> None:
        self.node.on_command(ros.encode_valve_voltages(self.valves, episode.stamp_ns(k), np.full(3, 5.2), 1))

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
