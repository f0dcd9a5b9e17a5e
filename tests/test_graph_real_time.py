"""The paper's protocol on the wall clock, end to end: identification under PID on the samples
that came (best effort loses some), the switch to ARCPI, tracking, the tables from the bag, and
the plant's account of its own loop (host stalls, the watchdog trips they explain).

Short episodes and a generous tracking bound: the timing targets belong to ``rps3 bench graph``
(this machine is shared and stalls for tens of ms), the test checks that real time does the job.
Starts ROS 2 processes in the test session's own DDS domain (tests/conftest.py), loopback only."""
import json

import numpy as np
import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

pytest.importorskip("ament_index_python.packages")
from rps3_msgs_py.run import RunOptions  # noqa: E402

TRACKING = 12.0              # s: Eq. 52's last-10-s window fits
IDENTIFICATION = 14.0


def _run(tmp_path_factory, controllers, **options):
    from rps3.launcher import Platform, run_graph
    run = tmp_path_factory.mktemp("graph-real-time") / "run"
    outcome = run_graph(RunOptions(clock_mode="real_time", **options), controllers, run,
                        [Platform("", run / "bag")], timeout=400)
    return run, outcome


@pytest.fixture(scope="module")
def real_time_run(tmp_path_factory):
    return _run(tmp_path_factory, ["ARCPI"], duration=TRACKING, identification_duration=IDENTIFICATION)


@pytest.fixture(scope="module")
def pid_run(tmp_path_factory):
    return _run(tmp_path_factory, ["PID"], duration=8.0)


def test_the_protocol_completes_and_arcpi_tracks_on_the_wall_clock(real_time_run):
    from rps3.commands.analyze import analyze_bag
    run, outcome = real_time_run
    assert not outcome["failed"], outcome["failed"]
    result, stats = analyze_bag(run / "bag")
    identification = result.identification
    assert identification is not None and 30.0 <= identification.body.mass <= 110.0, \
        "the identification on the samples received gives the board and seat's mass"
    errors = result.controllers["ARCPI"].errors
    # generous (issue 12: the timing targets are the benchmark's): lockstep gives 0.2-0.3 % of the
    # amplitude (Eq. 52, the paper's basis), a run with a few holds on a loaded machine (each a
    # 1 s rejoin) up to 3.5 % (seen in a full suite); a platform that does not track (valves held
    # at null, a limit cycle) is at tens of %
    for axis in ("roll", "pitch", "heave"):
        assert errors[axis]["e_rms_rel"] < 0.10, (axis, errors[axis])


def _gate_reports(bag):
    from rps3.bag import read_recording
    from rps3.supervisor import GateStatus
    return [GateStatus.from_json(msg.data) for _, _, msg in read_recording(bag, {"/valve_gate"})]


def test_the_plant_accounts_for_every_watchdog_trip_and_the_controller_is_back_within_100_ms(pid_run):
    """The plant's closing summary counts the watchdog holds its valve_gate reports show (the
    bag), those right after a host stall say so; after every hold, once commands flow again (the
    gate awaits a new epoch: the cause has cleared), the controller's new epoch passes within
    100 ms of sample time."""
    from rps3.supervisor import GATE_AWAITING_EPOCH, GATE_PASSING, GATE_WATCHDOG
    run, outcome = pid_run
    assert not outcome["failed"], outcome["failed"]
    log = (run / "logs" / "root" / "plant.log").read_text()
    [summary] = [line for line in log.splitlines() if line.startswith("plant: real time:")]
    words = summary.split()
    trips = int(words[words.index("watchdog") - 1])
    explained = int(words[words.index("of") - 1])
    reports = _gate_reports(run / "bag")
    holds = [r for r in reports if r.holding and r.reason == GATE_WATCHDOG and r.stamp_ns]
    assert trips == len(holds), (summary, len(holds))
    assert explained == sum("after a host stall" in r.message for r in holds), summary
    for before, after in zip(reports, reports[1:]):
        if before.reason == GATE_AWAITING_EPOCH:       # left within 100 ms: passing, or a new hold
            assert after.state == GATE_PASSING or after.reason == GATE_WATCHDOG, (before, after)
            assert after.stamp_ns - before.stamp_ns <= 100_000_000, (before, after)
