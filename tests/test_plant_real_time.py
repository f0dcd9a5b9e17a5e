"""The real-time plant node's loop on the wall clock, in process (no graph): each sample is
published at its stamp, so that a controller, which answers only samples younger than the command
timeout, can answer it."""
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from std_msgs.msg import String  # noqa: E402

from rps3_msgs_py import cdr, contract as c  # noqa: E402
from rps3_graph.run import RunOptions, episodes, scenario_of, settings_of  # noqa: E402

SECONDS = 1.0


def _on_a_thread_of_its_own(loop) -> None:
    """Run the loop as the node does, on a thread of its own: it puts its thread under SCHED_FIFO,
    and the test process's main thread under it would hand that to every process a later test
    starts."""
    thread = threading.Thread(target=loop)
    thread.start()
    thread.join()
LATE_MS = 200


def _run_plant(late_ms: int):
    """The plant node's real-time loop over one PID episode it takes ``late_ms`` after the
    episode's start: the episode and the (wall ns, stamp ns) of every joint_states sample of it
    the plant published."""
    rclpy.init(args=["--ros-args", "-p", "clock_mode:=real_time", "-p", f"duration:={SECONDS}"])
    try:
        from rps3_plant.plant_node import PlantNode
        node = PlantNode()
        node.idle_until = 0                           # the idle stream (another test's) ends at once
        node.idle_thread.join()
        options = RunOptions(duration=SECONDS, clock_mode="real_time")
        planned = episodes(scenario_of(options), settings_of(options), ["PID"])[-1]
        sent = []
        node.pub_rods = type("Capture", (), {"publish": lambda _, raw: sent.append(
            (time.time_ns(), cdr.stamp_ns(raw)))})()
        deliver = next(s for s in node.subscriptions
                       if s.topic_name == node.resolve_topic_name(c.EPISODE.name)).callback
        deliver(String(data=planned.to_json()))       # the plant built and warmed up, then:
        start_ns = (time.time_ns() // c.CONTROL_PERIOD_NS - late_ms) * c.CONTROL_PERIOD_NS
        node.episode = episode = replace(planned, start_ns=start_ns)
        _on_a_thread_of_its_own(node.real_time_loop)
        node.close()                                  # the idle stream it went back to, stopped
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    return episode, [(wall, stamp) for wall, stamp in sent if episode.index_of(stamp) is not None]


def test_an_episode_that_starts_late_publishes_each_sample_at_its_stamp():
    """The plant took the episode 200 ms after its announced start (a loaded machine: building
    the plant, the graph still matching): the samples it missed are stepped unpublished, valves at
    null, and every sample it publishes leaves within a few ms of its stamp, not 200 ms behind it
    for the whole episode (the controller then answered none of them: seen on a loaded machine)."""
    episode, sent = _run_plant(LATE_MS)
    published, stamps = np.array(sent, dtype=np.int64).T
    first = episode.index_of(int(stamps[0]))
    assert first >= LATE_MS, f"the first sample published is {first}, before the plant took the episode"
    assert stamps[-1] == episode.stamp_ns(episode.samples - 1)
    lag_ms = (published - stamps) * 1e-6
    assert np.median(lag_ms) < 10.0, f"samples leave {np.median(lag_ms):.1f} ms after their stamps (median)"
    assert np.all(lag_ms > -1.0), "a sample left before its stamp"


def test_an_episode_over_before_the_plant_took_it_is_not_run():
    """An episode whose start lies further back than its length (a clock that is not the system
    clock, an old latched episode) is refused at once, not stepped through unpublished."""
    began = time.monotonic()
    _, sent = _run_plant(round(SECONDS * 1e3) + 100)
    assert sent == [] and time.monotonic() - began < 30.0


def test_the_plant_publishes_from_start_up_and_hands_over_to_each_episode():
    """As a hardware driver does: from start-up, joint_states at 1 kHz of the system clock, the
    valves at null (the platform stands still at home); an episode takes over at its start (no
    stamp twice, none of the idle stream at or after it), and after the episode's last sample the
    stream goes on from where the episode left the platform."""
    rclpy.init(args=["--ros-args", "-p", "clock_mode:=real_time", "-p", f"duration:={SECONDS}",
                     "-p", "loop_priority:=0"])
    try:
        from rps3_plant.plant_node import PlantNode
        sent = []
        node = PlantNode()
        node.pub_rods = type("Capture", (), {"publish": lambda _, raw: sent.append(
            (time.time_ns(), cdr.stamp_ns(raw), cdr.JointStateView(raw).position))})()
        time.sleep(1.0)
        idle = list(sent)
        options = RunOptions(duration=SECONDS, clock_mode="real_time")
        planned = episodes(scenario_of(options), settings_of(options), ["PID"])[-1]
        start_ns = (time.time_ns() // c.CONTROL_PERIOD_NS + 300) * c.CONTROL_PERIOD_NS
        episode = replace(planned, start_ns=start_ns)
        deliver = next(s for s in node.subscriptions
                       if s.topic_name == node.resolve_topic_name(c.EPISODE.name)).callback
        deliver(String(data=episode.to_json()))
        _on_a_thread_of_its_own(node.real_time_loop)     # the episode, then the idle stream again
        time.sleep(0.3)
        after = [s for s in sent if s[1] > episode.end_ns]
        node.close()
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    stamps = np.array([s[1] for s in idle])
    assert len(idle) > 800, f"{len(idle)} idle samples in 1 s"
    assert np.all(stamps % c.CONTROL_PERIOD_NS == 0) and np.all(np.diff(stamps) > 0)
    rods = np.array([s[2] for s in idle])
    assert np.ptp(rods, axis=0).max() < 1e-3, "the valves at null: the rods stand still"
    everything = [s[1] for s in sent]
    assert len(everything) == len(set(everything)), "a stamp published twice"
    inside = [s for s in everything if episode.start_ns <= s <= episode.end_ns]
    assert len(inside) >= 0.9 * episode.samples, f"{len(inside)} of the episode's {episode.samples} samples"
    assert len(after) > 100, "the idle stream resumed after the episode"
