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
    result = messaging_floor.real_time_floor(seconds=2.0, passive_readers=1)
    assert result["cycles"] == 2000
    assert 0 < result["published"] <= result["cycles"]
    # the answering controller was heard: most published samples came back, causally
    assert 0.0 < result["round_trip_share"] <= result["published"] / result["cycles"]
    assert 0.0 < result["round_trip_p50_us"] <= result["round_trip_p99_us"]
    assert 0.0 < result["bare_loop_share"] <= 1.0


def test_lockstep_floor_counts_the_round_trips_it_timed():
    result = messaging_floor.measure(cycles=1200, passive_readers=1)
    assert result["cycles"] == 1200 - messaging_floor.WARMUP
    assert math.isfinite(result["round_trips_per_s"]) and result["round_trips_per_s"] > 0
