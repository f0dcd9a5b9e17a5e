"""The paper's protocol on the wall clock, end to end: identification under PID on the samples
that came (best effort loses some), the switch to ARCPI, tracking, the tables from the bag, and
the plant's account of its own loop (host stalls, the watchdog trips they explain).

Short episodes and a generous tracking bound: the timing targets belong to ``rps3 bench graph``
(this machine is shared and stalls for tens of ms), the test checks that real time does the job.
Starts ROS 2 processes in the test session's own DDS domain (tests/conftest.py), loopback only."""
import json

import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

pytest.importorskip("ament_index_python.packages")
from rps3_graph.run import RunOptions  # noqa: E402

TRACKING = 12.0              # s: Eq. 52's last-10-s window fits
IDENTIFICATION = 14.0


def _run(run, controllers, node_parameters=None, **options) -> dict:
    from rps3.launcher import Platform, run_graph
    return run_graph(RunOptions(clock_mode="real_time", **options), controllers, run,
                     [Platform("", run / "bag")], timeout=400, node_parameters=node_parameters)


STALLS = (3.0, 6.0, 9.0)         # s into tracking: when the controller's host stops
STALL = 0.1                      # s: a VM stall seen here (45-195 ms), well over command_timeout


def _stall_the_controller(run, started: list, resumed: list) -> None:
    """SIGSTOP the controller process for STALL at each of STALLS after its episode began (its
    own log line's wall time), as a host stall stops it; ``resumed`` gets the wall time (ns) of
    each SIGCONT. ``started`` gets the episode's start."""
    import os
    import re
    import signal
    import time
    processes, log = run / "processes.json", run / "logs" / "root" / "controller.log"
    deadline = time.monotonic() + 300.0
    begun = None
    while begun is None and time.monotonic() < deadline:
        time.sleep(0.05)
        if log.exists():
            match = re.search(r"\[(\d+\.\d+)\] \[controller\]: episode 1: ARCPI on tracking", log.read_text())
            begun = float(match.group(1)) if match else None
    if begun is None:
        return
    started.append(int(begun * 1e9))
    pid = json.loads(processes.read_text())["controller"]
    for at in STALLS:
        time.sleep(max(0.0, begun + at - time.time()))
        os.kill(pid, signal.SIGSTOP)
        time.sleep(STALL)
        resumed.append(time.time_ns())
        os.kill(pid, signal.SIGCONT)


@pytest.fixture(scope="module")
def real_time_run(tmp_path_factory):
    """The protocol, its controller stopped for STALL at each of STALLS into ARCPI's tracking."""
    import threading
    run = tmp_path_factory.mktemp("graph-real-time") / "run"
    started, resumed = [], []
    stopper = threading.Thread(target=_stall_the_controller, args=(run, started, resumed), daemon=True)
    stopper.start()
    outcome = _run(run, ["ARCPI"], duration=TRACKING, identification_duration=IDENTIFICATION)
    stopper.join(timeout=5.0)
    return run, outcome, started, resumed


COMMANDS_LOST = (4.0, 0.06)     # s into the episode, for s: the plant receives no valve command


@pytest.fixture(scope="module")
def pid_run(tmp_path_factory):
    """PID on the wall clock, the plant's commands lost for 60 ms at 4 s (fault_lost_input)."""
    run = tmp_path_factory.mktemp("graph-real-time") / "run"
    lost = {"plant": {"fault_lost_input": "valve_voltages@{:g}+{:g}".format(*COMMANDS_LOST)}}
    return run, _run(run, ["PID"], node_parameters=lost, duration=8.0)


def test_the_protocol_completes_and_arcpi_tracks_on_the_wall_clock(real_time_run):
    from rps3.commands.analyze import analyze_bag
    run, outcome, _, _ = real_time_run
    assert not outcome["failed"], outcome["failed"]
    result, stats = analyze_bag(run / "bag")
    identification = result.identification
    assert identification is not None and 30.0 <= identification.body.mass <= 110.0, \
        "the identification on the samples received gives the board and seat's mass"
    errors = result.controllers["ARCPI"].errors
    # generous (issue 12: the timing targets are the benchmark's): lockstep gives 0.2-0.3 % of the
    # amplitude (Eq. 52, the paper's basis), a run with a few holds on a loaded machine (each a
    # 1 s rejoin) up to 3.5 % (seen in a full suite); each of STALLS leaves the rods 10-20 mm off
    # the plan for about a second (4-6 % with all three, measured; 6-12 % with 150 ms stalls); a platform that does not
    # track (valves held at null, a limit cycle, the tracking latch) is at 50-110 %
    for axis in ("roll", "pitch", "heave"):
        assert errors[axis]["e_rms_rel"] < 0.20, (axis, errors[axis])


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


def _last_status(bag, node: str) -> dict:
    from rps3.bag import read_recording
    last = None
    for _, _, msg in read_recording(bag, {"/diagnostics"}):
        for status in msg.status:
            if status.name.split("/")[-1].endswith(node):
                last = {kv.key: kv.value for kv in status.values}
    return last


def test_a_stalled_controller_holds_then_rejoins_within_100_ms_and_tracks_on(real_time_run):
    """Issue 12: the controller's host stops for STALL (100 ms), three times during ARCPI's tracking. Each
    time the plant's watchdog holds null; once the controller runs again it is back under a new
    epoch within 100 ms, the rods' distance from the plan after the stall (the stall's, not the
    controller's) does not trip the tracking latch (the protocol test judges the tracking)."""
    from rps3.supervisor import GATE_PASSING, GATE_WATCHDOG
    run, outcome, started, resumed = real_time_run
    assert not outcome["failed"], outcome["failed"]
    assert started and len(resumed) == len(STALLS), "the controller was stalled at every time planned"
    reports = _gate_reports(run / "bag")
    for cont in resumed:
        holds = [r for r in reports if r.holding and r.reason == GATE_WATCHDOG
                 and cont - int(STALL * 1e9) <= r.stamp_ns <= cont]
        assert holds, f"the plant held null during the stall ending at {cont}"
        back = [r for r in reports if r.state == GATE_PASSING and r.stamp_ns > holds[0].stamp_ns]
        assert back and back[0].stamp_ns - cont <= 100_000_000, \
            (f"passing again {(back[0].stamp_ns - cont) / 1e6:.0f} ms after the controller resumed"
             if back else "never passing again")
    controller = _last_status(run / "bag", "controller")
    assert controller["monitor.trips.tracking_error"] == "0", controller["monitor.message"]


def test_lost_commands_hold_null_and_the_controller_is_back_within_100_ms_of_them_flowing(pid_run):
    """Issue 12: 60 ms of commands lost on the way to the plant (the controller runs on). The
    watchdog holds null within its timeout of the loss; the controller, told by valve_gate,
    re-initialises, and its new epoch passes within 100 ms of the first sample whose command was
    not lost (a command of the old epoch would be held: awaiting_epoch)."""
    from rps3.supervisor import GATE_PASSING, GATE_WATCHDOG
    run, outcome = pid_run
    assert not outcome["failed"], outcome["failed"]
    assert "fault injection" in (run / "logs" / "root" / "plant.log").read_text()
    from rps3.bag import read_recording
    from rps3_msgs_py import contract as c
    episodes = {e.index: e for e in (c.Episode.from_json(msg.data)
                                     for _, _, msg in read_recording(run / "bag", {"/episode"}))}
    [episode] = episodes.values()
    start = episode.start_ns
    loss_from, loss_to = (start + int(s * 1e9) for s in (COMMANDS_LOST[0], sum(COMMANDS_LOST)))
    reports = _gate_reports(run / "bag")
    holds = [r for r in reports if r.holding and r.reason == GATE_WATCHDOG and loss_from <= r.stamp_ns <= loss_to]
    assert holds, [(r.state, r.reason, (r.stamp_ns - start) / 1e9) for r in reports]
    assert holds[0].stamp_ns - loss_from <= 40_000_000, "the watchdog (20 ms) held within twice its timeout"
    back = [r for r in reports if r.state == GATE_PASSING and r.stamp_ns > holds[0].stamp_ns]
    assert back and back[0].stamp_ns - loss_to <= 100_000_000, \
        (f"passing {(back[0].stamp_ns - loss_to) / 1e6:.0f} ms after commands flowed again" if back
         else "never passing again")
    assert back[0].epoch > holds[0].epoch, "back under a new epoch"
    print(f"\nlost commands: held {(holds[0].stamp_ns - loss_from) / 1e6:.0f} ms after the loss began, passing "
          f"{(back[0].stamp_ns - loss_to) / 1e6:.0f} ms after it ended, epoch {holds[0].epoch} -> {back[0].epoch}")
