"""The benchmarks' messaging floors measure what they say (rps3.benchmarks.messaging_floor).

Not a speed test (``rps3 bench graph`` prints the figures; no threshold on them here): the floors
must count every cycle they ran, pair each controller answer with the sample it answers (an answer
never precedes its sample), and keep their shares within the cycles run, or the figures the README
quotes beside the graph's would compare unlike things. Starts ROS 2 processes in the test session's
own DDS domain (tests/conftest.py), loopback only.
"""
import math

import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

pytest.importorskip("rclpy")
from rps3.benchmarks import messaging_floor  # noqa: E402


def test_real_time_floor_pairs_answers_with_their_samples():
    result = messaging_floor.real_time_floor(seconds=3.0)
    assert result["cycles"] == 3000
    assert 0 < result["published"] <= result["cycles"]
    # the answering controller was heard: most published samples came back, causally
    assert 0.0 < result["round_trip_share"] <= result["published"] / result["cycles"]
    assert 0.0 < result["round_trip_p50_us"] <= result["round_trip_p99_us"]
    assert 0.0 < result["bare_loop_share"] <= 1.0
    # every node's stand-in ran and was charged: the plant's loop and the controller's answers
    # cost CPU on the threads that do them, and no role's share exceeds the two cores' budget
    cpu = result["cpu_per_sample"]
    assert set(cpu) == set(messaging_floor.MIRROR_ROLES)
    assert cpu["plant"][1] > 0.0 and cpu["controller"][0] > 0.0
    assert all(0.0 <= us <= 2000.0 for pair in cpu.values() for us in pair), cpu


def test_lockstep_floor_counts_the_round_trips_it_timed():
    result = messaging_floor.measure(cycles=1200, passive_readers=1)
    assert result["cycles"] == 1200 - messaging_floor.WARMUP
    assert math.isfinite(result["round_trips_per_s"]) and result["round_trips_per_s"] > 0
