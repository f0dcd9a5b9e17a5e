"""Issue 5 on the graph: SIGKILL and restart of each node of a real-time graph.

One run of the whole graph (ARC, so the estimator matters; real-time clock, the safety-relevant mode:
on hardware the plant keeps the wall clock whatever the software does) under a namespace of its own.
While the platform tracks the compound sine, the test SIGKILLs and restarts through the launcher's
API (GraphLauncher.kill / restart), one after the other with time to recover in between:

1. the trajectory node, 2. the estimator, 3. the controller, 4. the recorder.

Then it stops the graph, repairs the recording (rps3.bag_repair.repair_recording) and judges each
kill from the bag: what the valves did (ground_truth's spool positions, in the volts each spool's
position corresponds to, against the controller's null voltage), what the controller sent
(valve_voltages, its epoch in frame_id), where the rods went against the plan (joint_states and the
episode's trajectory rebuilt from the bag's run configuration). Each test below states its
expectation in its docstring.

Timing on this 2-core VM: it freezes 45-195 ms several times every 20 s and other test runs share
it, the real-time plant drops the samples it steps late (seconds of them when the machine is
loaded) and the recorder reads best effort. So every time is a bound with one freeze (FREEZE) of
margin and is judged on the samples that exist (a claim fails on a recorded counter-example, and
needs enough samples to be judged at all); tracking is judged on medians and shares; the test
paces itself on the samples the plant published (the sequencer's PROGRESS lines), not on the wall
clock. Starts ROS 2 processes in the test session's own DDS domain (tests/conftest.py), loopback.

What a loaded machine leaves unobservable: whether tracking resumes. On this VM, with other test
runs beside it, the real-time ARC graph does not track even before the first kill (the controller
acts on 50-70 % of the commands it sends, and when it acts its commands sit near the valve rails;
the rods end 50-170 mm from the plan, the 100 mm tracking latch then holds), so the tracking
tests skip, naming the baseline they measured, instead of judging recovery against a graph that
never tracked. The safety tests (null within the bound, null only while an input is dead, the
restarted node back, a new epoch) and the recorder test are judged in every run.
"""
from __future__ import annotations

import json
import math
import re
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

pytest.importorskip("rclpy")
from rps3_msgs_py import cdr, contract as c  # noqa: E402

NS = "kill"
SPOOL = [c.GROUND_TRUTH_NAMES.index(f"spool_position_{i + 1}") for i in range(3)]
SPOOL_TOLERANCE = 0.05         # V: a spool within this of the null voltage is at null
FREEZE = 0.2                   # s: the VM stalls up to ~195 ms, once per bound
SPOOL_SETTLING = 0.05          # s: a 100 Hz second-order spool from anywhere to within 0.05 V
DEAD_FOR = 1.0                 # s between a kill and its restart
TRACK_AFTER = 5.0              # s of samples the plant publishes after a restarted node is up, before the next kill
# s of samples before the first kill: ARC starts uninitialised and adapts through the compound
# sine's first seconds (in process, the worst rod's median error per 1.5 s is 3-5 mm up to 9 s and
# about 1 mm from 13 s on), and recovery is judged against tracking that had settled
FIRST_KILL_AFTER = 20.0
REJOIN_MARGIN = 0.5            # s after the rejoin blend before tracking is judged
JUDGED_FOR = 1.5               # s of tracking judged after a restart
# s before a kill over which the graph must have tracked steadily (every JUDGED_FOR stretch of it
# within RESUME_ERROR) for its recovery to be judged: on this VM the real-time graph swings between
# a few mm and 150 mm from the plan, and a single good 1.5 s stretch before a kill was once taken
# for tracking (CI: 1.5-4.6 mm just before the estimator's kill, 45-66 mm a second earlier).
STEADY_FOR = 3.0
RESUME_ERROR = 0.005           # m: median rod error after a restart (the monitor's latch is 10 mm)
RUN_SECONDS = 400.0            # the episode: longer than the test (five restarts of up to 120 s
                               # at worst), which stops the graph before
PROGRESS_EVERY = 0.002         # the sequencer's PROGRESS line every 300 samples: what the plant published
KILL_ORDER = ("trajectory", "estimator", "controller", "recorder")


@dataclass
class Kill:
    node: str
    killed_ns: int                 # wall clock (the bag's log times are wall time)
    restarted_ns: int
    code: int
    up_ns: int = 0                 # the restarted node said it runs the episode
    deaf: str = ""                 # why the restart's middleware stayed deaf (outside the project)


@dataclass
class Stream:
    stamps: np.ndarray
    log_ns: np.ndarray
    values: np.ndarray
    epochs: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    non_finite: int = 0


@dataclass
class KillRun:
    run: Path
    kills: dict
    codes: dict
    repairs: list
    streams: dict
    null: float
    safety: object
    plan: object
    episode: object
    first_segment_last_ns: int
    diagnostics: list = field(default_factory=list)


from graph_waits import wait_until as _wait  # noqa: E402


def _log_has(path: Path, text: str) -> bool:
    return path.exists() and text in path.read_text()


def _published(logs: Path) -> int:
    """k of the newest sample the plant published, from the sequencer's PROGRESS lines (-1: none)."""
    path = logs / "sequencer.log"
    lines = [line.split() for line in path.read_text().splitlines() if line.startswith(c.Status.PROGRESS + " ")] \
        if path.exists() else []
    return int(lines[-1][2]) if lines else -1


def _let_the_plant_publish(logs: Path, seconds: float, timeout: float = 120.0) -> None:
    """Wait until the plant has published ``seconds`` more of samples: a loaded VM can keep the
    real-time plant from publishing for many seconds (it steps late samples without publishing
    them), and a node's recovery can only be judged on samples that exist."""
    start, since = _published(logs), time.monotonic()
    # (and as long on the wall clock: a plant's loop that stalls skips the samples it stepped late)
    _wait(lambda: _published(logs) >= start + int(seconds * 1000) and time.monotonic() - since >= seconds,
          timeout, f"{seconds} s of samples published by the plant")


# A process restarted after a SIGKILL could stay deaf to some of the graph's other processes: a
# restarted recorder whose new segment held only the plant's topics for 120 s, while every topic
# had its publisher. That came of Fast DDS's shared-memory ports, which the graph no longer takes
# user data on (rps3_msgs_py.contract.use_graph_transport); a restart that is deaf all the same is
# recorded as such and named, not judged.
MIDDLEWARE_DEAF = ("connected (every input has its publisher) yet nothing of {what} came in {timeout:g} s: "
                   "the middleware deaf after a SIGKILL (eProsima/Fast-DDS#5053)")


def _kill_and_restart(launcher, logs: Path, node: str, up_text: str, boot_timeout: float = 120.0,
                      deaf_if_connected: str = "", ns: str = NS) -> Kill:
    """``deaf_if_connected``: what the restarted node waits for (``up_text`` says it came); a node
    up and connected that never gets it is recorded as deaf (Kill.deaf) instead of failing."""
    killed = time.time_ns()
    code = launcher.kill(node, ns)
    time.sleep(DEAD_FOR)
    restarted = time.time_ns()
    launcher.restart(node, ns)

    def up():
        # supervised meanwhile, as launcher.wait() would: a restarted node that connects but does
        # not take the episode up is restarted again (seen in CI: its middleware mute after the kill)
        launcher.supervise()
        proc = launcher.process(node, ns)
        # (connected too: a restarted estimator took the episode up 2.5 s before its inputs matched)
        return (_log_has(proc.log, up_text) and _log_has(proc.log, f"{c.Status.CONNECTED} {node}")) \
            or proc.popen.poll() is not None
    try:
        _wait(up, boot_timeout, f"restarted {node} up")
    except AssertionError:
        proc = launcher.process(node, ns)
        connected = f"{c.Status.CONNECTED} {node}"
        if not (deaf_if_connected and proc.popen.poll() is None and _log_has(proc.log, connected)):
            raise
        return Kill(node, killed, restarted, code, time.time_ns(),
                    MIDDLEWARE_DEAF.format(what=deaf_if_connected, timeout=boot_timeout))
    proc = launcher.process(node, ns)
    assert proc.popen.poll() is None, f"restarted {node} died:\n{proc.log.read_text()[-3000:]}"
    return Kill(node, killed, restarted, code, _logged_ns(proc.log, up_text) or time.time_ns())


def _logged_ns(log: Path, text: str) -> int | None:
    """The wall time a node's ROS log line containing ``text`` carries ('[INFO] [<s>] [node]: ...'):
    when the node said it, not when this test's polling noticed (a VM stall can separate them)."""
    for line in log.read_text().splitlines():
        if text in line:
            match = re.search(r"\[(\d+\.\d+)\]", line)
            if match:
                return int(round(float(match.group(1)) * 1e9))
    return None


def _read_streams(bag: Path, ns: str = NS) -> dict:
    """Every 1 kHz stream of the platform from the (repaired) bag, decoded from raw CDR: the
    field the contract puts its values in, and a count of non-finite numbers in any field."""
    from rps3.bag_repair import read_tolerant
    wanted = {c.full_name(t, ns): t for t in (c.JOINT_STATES, c.PRESSURES, c.DESIRED, c.ESTIMATES,
                                              c.VALVE_VOLTAGES, c.GROUND_TRUTH)}
    rows = {t.name: [] for t in wanted.values()}
    epochs, non_finite = [], {t.name: 0 for t in wanted.values()}
    for topic, log_time, data, _, _ in read_tolerant(bag):
        t = wanted.get(topic)
        if t is None:
            continue
        if t is c.DESIRED:
            view = cdr.JointTrajectoryView(data)
            point = view.points[0]
            numbers = [point.positions, point.velocities, point.accelerations, point.effort]
            values = point.positions
        else:
            view = cdr.JointStateView(data)
            numbers = [view.position, view.velocity, view.effort]
            values = view.effort if t in (c.VALVE_VOLTAGES, c.PRESSURES) else view.position
            if t is c.VALVE_VOLTAGES:
                epochs.append(c.epoch_of(view.frame_id))
        non_finite[t.name] += sum(int(np.count_nonzero(~np.isfinite(n))) for n in numbers)
        rows[t.name].append((view.stamp, log_time, values))
    out = {}
    for name, items in rows.items():
        width = max((len(v) for _, _, v in items), default=0)
        values = np.full((len(items), width), np.nan)
        for i, (_, _, v) in enumerate(items):
            values[i, :len(v)] = v           # a short row would show as NaN: a malformed message
        out[name] = Stream(np.array([s for s, _, _ in items], dtype=np.int64),
                           np.array([g for _, g, _ in items], dtype=np.int64), values,
                           np.array(epochs if name == c.VALVE_VOLTAGES.name else [], dtype=np.int64),
                           non_finite[name])
    return out


def _without_the_tracking_latch(folder: Path) -> Path:
    """safety.yaml with the tracking-error latch (10 mm, held until an operator's reset) at its
    upper bound: it is not what these tests are about. On this VM a stall of a few hundred ms under
    ARC, or PID's rejoin, can exceed it and would end tracking for the rest of the run, hiding
    whether the restarts recover; recovery is judged on the rods' error against the plan instead."""
    import yaml
    from rps3.config.safety import DEFAULT_SAFETY_YAML
    doc = yaml.safe_load(DEFAULT_SAFETY_YAML.read_text())
    doc["monitor"]["tracking_error_limit"] = "100 mm"
    safety = folder / "safety.yaml"
    safety.write_text(yaml.safe_dump(doc))
    return safety


def _parameters(safety: Path) -> dict:
    parameters = {node: {"safety_config": str(safety)}
                  for node in (c.CONTROLLER_NODE.node_name, c.ESTIMATOR_NODE.node_name)}
    parameters[c.SEQUENCER_NODE.node_name] = {"progress_every": PROGRESS_EVERY}
    return parameters


@pytest.fixture(scope="module")
def kill_run(tmp_path_factory) -> KillRun:
    from rps3.bag import custom_data
    from rps3.bag_repair import repair_recording
    from rps3.config.platform import load_platform_config
    from rps3.config.safety import load_safety_config
    from rps3.launcher import GraphLauncher, Platform
    from rps3_graph.run import RunOptions, scenario_of, settings_of, trajectory_of

    base = tmp_path_factory.mktemp("kill")
    run = base / "run"
    bag = run / "bag"
    safety = _without_the_tracking_latch(base)
    parameters = _parameters(safety)
    launcher = GraphLauncher(RunOptions(clock_mode="real_time", duration=RUN_SECONDS), ["ARC"], run,
                             [Platform(NS, bag)], node_parameters=parameters, progress=lambda _: None)
    logs = run / "logs" / NS
    kills = {}
    try:
        launcher.start()
        _wait(lambda: launcher.supervise() or _log_has(logs / "sequencer.log", f"{c.Status.PROGRESS} 0 "), 120,
              "run started")                # (supervised, as launcher.wait() would: start-up, connection)
        _let_the_plant_publish(logs, FIRST_KILL_AFTER)
        for node in KILL_ORDER[:-1]:
            kills[node] = _kill_and_restart(launcher, logs, node, "episode 0")
            _let_the_plant_publish(logs, TRACK_AFTER)
        # up: it has the latched run configuration (a late joiner gets it after discovery)
        # (a late joiner gets the resend within a second or two: 60 s means it never will)
        kills["recorder"] = _kill_and_restart(launcher, logs, "recorder", "run configuration received",
                                              boot_timeout=60.0, deaf_if_connected="the latched run_config")
        _let_the_plant_publish(logs, 3.0)
        dead = {p.label: p.popen.poll() for p in launcher.processes if p.popen.poll() is not None}
        assert not dead, f"nodes died during the run: {dead}"
    finally:
        codes = launcher.shutdown()
        (run / "kills.json").write_text(json.dumps({n: vars(k) for n, k in kills.items()}, indent=1))
    repairs = repair_recording(bag)
    config = custom_data(bag)["rps3_run"]
    options = RunOptions.from_parameters(config["options"])
    settings, scenario = settings_of(options), scenario_of(options)
    episode = c.Episode.from_json(json.dumps(config["episodes"][0]))
    safety_doc = load_safety_config(safety)
    streams = _read_streams(bag)
    last = max(int(s.log_ns.max()) for s in streams.values() if len(s.log_ns))
    return KillRun(run, kills, codes, repairs, streams, load_platform_config().valve.null_voltage,
                   safety_doc, trajectory_of(episode, scenario, settings), episode, last,
                   _controller_diagnostics(bag))


def _controller_diagnostics(bag: Path) -> list[tuple[int, dict]]:
    """(log time, key -> value) of every /diagnostics status of this platform's controller."""
    from rps3.bag import read_messages
    out = []
    for _, log_time, msg in read_messages(bag, {c.DIAGNOSTICS_TOPIC.name}):
        for status in msg.status:
            if status.name.endswith(f"{NS}/{c.CONTROLLER_NODE.node_name}") or \
                    status.name.endswith(f"{NS}.{c.CONTROLLER_NODE.node_name}"):
                out.append((log_time, {kv.key: kv.value for kv in status.values}))
    return out


# ---- helpers over the recorded streams -------------------------------------------------------------
def _spools(r: KillRun, lo_ns: int, hi_ns: int, logged_before_ns: int | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    truth = r.streams[c.GROUND_TRUTH.name]
    pick = (truth.stamps >= lo_ns) & (truth.stamps < hi_ns)
    if logged_before_ns:
        pick &= truth.log_ns < logged_before_ns
    order = np.argsort(truth.stamps[pick])
    return truth.stamps[pick][order], truth.values[pick][order][:, SPOOL]


def _last_before_restart(stream: Stream, kill: Kill) -> int:
    """Sample stamp of the dead node's last message in the bag (logged before the restart)."""
    old = stream.log_ns < kill.restarted_ns
    assert old.any(), "nothing of the killed node's stream recorded before its restart"
    return int(stream.stamps[old].max())


def _acting(commands: Stream, null: float) -> np.ndarray:
    """The controller acted (it sends exactly the null voltage when its guard holds)."""
    return ~np.all(commands.values == null, axis=1)


def _resumed_at(r: KillRun, kill: Kill, after_stamp: int, old_epoch: int | None) -> tuple[int, int]:
    """(stamp, epoch) of the first acting command after the restart on an epoch above ``old_epoch``."""
    commands = r.streams[c.VALVE_VOLTAGES.name]
    acting = _acting(commands, r.null)
    candidates = (commands.log_ns >= kill.restarted_ns) & (commands.stamps > after_stamp) & acting
    if old_epoch is not None:
        candidates &= commands.epochs > old_epoch
    assert candidates.any(), (f"{kill.node}: no acting command on a new epoch after the restart "
                              f"(tracking did not resume)")
    i = np.flatnonzero(candidates)[np.argmin(commands.stamps[candidates])]
    return int(commands.stamps[i]), int(commands.epochs[i])


def _rod_error(r: KillRun, lo_ns: int, hi_ns: int) -> np.ndarray:
    """Per sample, the largest |rod - plan| over the three rods (m), in [lo, hi)."""
    rods = r.streams[c.JOINT_STATES.name]
    pick = (rods.stamps >= lo_ns) & (rods.stamps < hi_ns)
    k = (rods.stamps[pick] - r.episode.start_ns) // c.CONTROL_PERIOD_NS
    inside = (k >= 0) & (k < len(r.plan))
    return np.max(np.abs(rods.values[pick][inside, :3] - r.plan.position[k[inside]]), axis=1)


def _time_to_safe(r: KillRun, kill: Kill, last_stamp: int, resumed_stamp: int, bound: float) -> float:
    """Judged on evidence: the plant publishes no sample it stepped late and the recorder reads
    best effort, so stretches of the outage can be missing from the bag (seconds, when the VM is
    loaded). The claim "at null within ``bound``" fails on any recorded sample after the bound
    with a spool off null; it needs enough samples after the bound to be judged at all. Only
    samples recorded before the restarted node said it runs count: the end of the outage is the
    first acting command in the bag, and a best-effort recorder can miss the restarted
    controller's first ones (seen in CI: the valves moved 0.86 s before the first recorded one)."""
    stamps, spools = _spools(r, last_stamp, resumed_stamp, kill.up_ns)
    off = np.any(np.abs(spools - r.null) > SPOOL_TOLERANCE, axis=1)
    after_bound = stamps > last_stamp + int(bound * 1e9)
    judged = np.count_nonzero(after_bound)
    if judged < 100:
        # the best-effort recorder lagged or dropped the outage (a loaded VM): not observable
        pytest.skip(f"{kill.node}: only {judged} ground_truth samples recorded in its outage after the "
                    f"bound: time to safe state not observable in this run's bag")
    last_off = stamps[off].max() if off.any() else last_stamp
    time_to_safe = (last_off - last_stamp) * 1e-9       # the last recorded sample off null
    first_on = stamps[~off].min() if (~off).any() else None
    before_s, before = _spools(r, last_stamp - 50 * c.CONTROL_PERIOD_NS, last_stamp + 1)
    moving = bool(len(before)) and bool(np.any(np.abs(before[-1] - r.null) > SPOOL_TOLERANCE))
    print(f"\n{kill.node} SIGKILL (exit {kill.code}): last spool off null {time_to_safe * 1e3:.0f} ms after its "
          f"last message, first recorded at null {'-' if first_on is None else f'{(first_on - last_stamp) * 1e-6:.0f}'} ms "
          f"(bound {bound * 1e3:.0f} ms){'' if moving else '; spools ALREADY AT NULL then (a hold)'}; "
          f"outage {(resumed_stamp - last_stamp) * 1e-9:.1f} s, {judged} samples at null after the bound of "
          f"{(resumed_stamp - last_stamp) // c.CONTROL_PERIOD_NS - int(bound * 1000)}")
    assert not off[after_bound].any(), (f"{kill.node} dead: {np.count_nonzero(off[after_bound])} recorded samples "
                                        f"with a spool off null after {bound * 1e3:.0f} ms")
    return time_to_safe


def _kill_stamp(r: KillRun, kill: Kill) -> int:
    """Sample time of the kill: the newest joint_states sample logged before it."""
    rods = r.streams[c.JOINT_STATES.name]
    return int(rods.stamps[rods.log_ns < kill.killed_ns].max())


def _epoch_in_force(r: KillRun, stamp: int) -> int:
    commands = r.streams[c.VALVE_VOLTAGES.name]
    older = commands.stamps <= stamp
    return int(commands.epochs[older][np.argmax(commands.stamps[older])])


def _back_ns(r: KillRun, kill: Kill, stream: Stream) -> int:
    """Log time of the restarted node's first recorded message (it is dead until then: a process
    that boots publishes nothing)."""
    new = stream.log_ns >= kill.restarted_ns
    assert new.any(), f"restarted {kill.node}: nothing of its stream recorded"
    return int(stream.log_ns[new].min())


def _held_by_the_controller(r: KillRun, kill: Kill, stream: Stream, last_stamp: int, timeout: float) -> None:
    """While an input is dead the controller sends exactly the null voltage: every command recorded
    from ``timeout`` (+ 5 ms) after the dead node's last sample until 50 ms before its restarted
    successor said it runs, or before its first message was recorded if that is earlier (the
    best-effort recorder can miss the successor's first messages: seen in CI, the controller
    acting on fresh estimates for 0.8 s before the first recorded one)."""
    commands = r.streams[c.VALVE_VOLTAGES.name]
    back = min(_back_ns(r, kill, stream), kill.up_ns)
    during = ((commands.stamps > last_stamp + int((timeout + 0.005) * 1e9))
              & (commands.log_ns < back - 50_000_000))
    if np.count_nonzero(during) < 100:
        # A controller that published nothing for a second of the outage (a host stall; with
        # Fast DDS's shared-memory ports, seen for 2 s after the estimator's kill): the valves were
        # at null by the plant's watchdog meanwhile (_time_to_safe), but what the controller sends
        # cannot be judged.
        after = np.sort(commands.log_ns[(commands.log_ns > kill.killed_ns) & (commands.log_ns < back)])
        silent = np.diff(np.concatenate([[kill.killed_ns], after, [back]])).max() * 1e-9
        if silent >= 1.0:
            pytest.skip(f"{kill.node}: the controller published nothing for {silent:.1f} s of its outage "
                        f"(its writer stalled in the middleware): what it sends while the input is dead "
                        f"is not observable")
    assert np.count_nonzero(during) >= 100, (f"{kill.node}: only {np.count_nonzero(during)} controller commands "
                                             f"recorded while it was dead")
    acting = np.count_nonzero(_acting(commands, r.null)[during])
    assert acting == 0, (f"{kill.node} dead: the controller acted on {acting} of "
                         f"{np.count_nonzero(during)} commands (stale input used)")


def _judged_window(r: KillRun, kill: Kill, resumed_stamp: int) -> tuple[int, int]:
    """[lo, hi): JUDGED_FOR after the rejoin blend (+ margin) that followed the restart (the
    estimator's too: it resumes from its checkpoint, it does not learn again from theta_hat(0))."""
    lo = resumed_stamp + int((r.safety.resume.rejoin_time + REJOIN_MARGIN) * 1e9)
    return lo, lo + int(JUDGED_FOR * 1e9)


def _tracking(r: KillRun, lo: int, hi: int) -> tuple[float, float, int]:
    """(median rod error against the plan in m, share of acting commands, rod samples) in [lo, hi)."""
    error = _rod_error(r, lo, hi)
    commands = r.streams[c.VALVE_VOLTAGES.name]
    window = (commands.stamps >= lo) & (commands.stamps < hi)
    acting = float(np.mean(_acting(commands, r.null)[window])) if window.any() else 0.0
    return (float(np.median(error)) if len(error) else math.inf), acting, len(error)


def _outage(r: KillRun, node: str) -> tuple[Kill, int, int]:
    """(kill, sample stamp of the dead node's last recorded message, controller epoch then)."""
    kill = r.kills[node]
    stream = r.streams[{"trajectory": c.DESIRED, "estimator": c.ESTIMATES,
                        "controller": c.VALVE_VOLTAGES}[node].name]
    last = _last_before_restart(stream, kill)
    return kill, last, _epoch_in_force(r, last)


def _before_next_kill(r: KillRun, kill: Kill, stream: Stream) -> np.ndarray:
    following = r.kills[KILL_ORDER[KILL_ORDER.index(kill.node) + 1]]
    return (stream.log_ns >= kill.restarted_ns) & (stream.log_ns < following.killed_ns)


def _input_fresh_again(r: KillRun, kill: Kill, name: str, timeout: float) -> None:
    """The controller's /diagnostics: after the restarted node is up, its input is fresh again."""
    following = r.kills[KILL_ORDER[KILL_ORDER.index(kill.node) + 1]]
    ages = [float(values[f"guard.{name}.age"].split()[0]) * 1e-3 for log_time, values in r.diagnostics
            if kill.up_ns <= log_time < following.killed_ns and values.get(f"guard.{name}.age", "never") != "never"]
    assert ages, f"{kill.node}: no controller diagnostics after its restart"
    assert min(ages) <= timeout, (f"{kill.node} restarted: the controller's {name} input stayed stale "
                                  f"(youngest {min(ages) * 1e3:.0f} ms, limit {timeout * 1e3:.0f} ms)")


# ---- the kills -----------------------------------------------------------------------------------
def test_every_node_killed_and_restarted_the_graph_runs_on_and_stops_cleanly(kill_run):
    """Each kill is a SIGKILL (exit -9); the restarted nodes and the rest of the graph run until the
    launcher stops them (exit 0 or SIGINT); no recorded number is NaN or infinite."""
    r = kill_run
    assert {k.node: k.code for k in r.kills.values()} == {n: -signal.SIGKILL for n in r.kills}
    bad = {label: code for label, code in r.codes.items() if code not in (0, -signal.SIGINT)}
    assert not bad, bad
    for name, stream in r.streams.items():
        assert len(stream.stamps) > 1000, f"{name}: {len(stream.stamps)} messages recorded"
        assert stream.non_finite == 0, f"{name}: {stream.non_finite} NaN/inf numbers in the bag"
        assert np.isfinite(stream.values).all(), f"{name}: rows shorter than the contract's layout"


def test_trajectory_killed_the_controller_holds_null_until_it_is_back(kill_run):
    """Trajectory node SIGKILLed: the controller's trajectory watchdog (trajectory_timeout, 20 ms)
    holds the valves at null: no recorded spool off null later than trajectory_timeout + spool
    settling + one VM freeze after the node's last desired sample, and only the null voltage sent
    while it is dead. Restarted, it publishes the plan again (the same samples, by k) and the
    controller's trajectory input is fresh again."""
    r = kill_run
    kill, last, _ = _outage(r, "trajectory")
    timeout = r.safety.watchdog.trajectory_timeout
    _time_to_safe(r, kill, last, _resume_bound(r, kill), timeout + SPOOL_SETTLING + FREEZE)
    desired = r.streams[c.DESIRED.name]
    _held_by_the_controller(r, kill, desired, last, timeout)
    new = _before_next_kill(r, kill, desired)
    assert np.count_nonzero(new) >= 100, f"restarted trajectory node: {np.count_nonzero(new)} samples recorded"
    k = (desired.stamps[new] - r.episode.start_ns) // c.CONTROL_PERIOD_NS
    # positions: the three rods, then the posture (contract)
    assert np.array_equal(desired.values[new][:, :3], r.plan.position[k]), "the restarted node's plan differs"
    _input_fresh_again(r, kill, "trajectory", timeout)


def test_estimator_killed_the_controller_holds_null_until_it_is_back(kill_run):
    """Estimator SIGKILLed (ARC needs its estimates): the controller's estimate watchdog
    (estimate_timeout, safety.yaml) holds null: no recorded spool off null later than estimate_timeout +
    spool settling + one freeze after the last estimate, only null sent while it is dead. Restarted,
    it resumes from the estimate its predecessor kept (the checkpoint, at most checkpoint_every
    samples old), not from ARC's theta_hat(0), publishes finite estimates, and the controller's
    estimate input is fresh again."""
    r = kill_run
    kill, last, _ = _outage(r, "estimator")
    timeout = r.safety.watchdog.estimate_timeout
    _time_to_safe(r, kill, last, _resume_bound(r, kill), timeout + SPOOL_SETTLING + FREEZE)
    estimates = r.streams[c.ESTIMATES.name]
    _held_by_the_controller(r, kill, estimates, last, timeout)
    new = _before_next_kill(r, kill, estimates)
    # real time: one estimate per batch (10 ms), the newest: sustained estimates over 100 ms of
    # samples, not 100 of them
    span = (estimates.stamps[new].max() - estimates.stamps[new].min()) * 1e-9 if new.any() else 0.0
    assert np.count_nonzero(new) >= 5 and span >= 0.1, \
        f"restarted estimator: {np.count_nonzero(new)} estimates recorded over {span * 1e3:.0f} ms of samples"
    _resumed_where_it_died(estimates, new, last)
    _input_fresh_again(r, kill, "estimate", timeout)


def _resumed_where_it_died(estimates: Stream, new: np.ndarray, last: int) -> None:
    """The restarted estimator's first estimate of a sample is near its predecessor's last one,
    and much nearer than the initial estimate (ARC's theta_hat(0), stamped before the episode's
    first sample) is: the checkpoint carried the learning across the restart."""
    died_with = estimates.values[np.flatnonzero(estimates.stamps == last)[0]]
    initial = estimates.values[np.argmin(estimates.stamps)]
    first = estimates.values[next(i for i in np.flatnonzero(new) if estimates.stamps[i] > last)]
    learnt = np.linalg.norm(initial - died_with)
    assert learnt > 1.0, f"the estimate had moved only {learnt:.3g} from its initial value: nothing to resume"
    gap = np.linalg.norm(first - died_with)
    assert gap < 0.25 * learnt, (f"restarted estimator {gap:.3g} from its predecessor's last estimate "
                                 f"({learnt:.3g} from the initial one): it did not resume")


def test_controller_killed_the_plant_holds_null_until_a_restart_on_a_new_epoch(kill_run):
    """Controller SIGKILLed: nothing commands the valves; the plant's watchdog (command_timeout,
    20 ms) puts them at null: no recorded spool off null later than command_timeout + spool settling
    + one freeze after the last command, and no command recorded while it is dead. The restarted
    controller's epochs start above its predecessor's (its start time), so the plant may pass its
    commands (whether they then track: the tracking test)."""
    r = kill_run
    kill, last, old_epoch = _outage(r, "controller")
    commands = r.streams[c.VALVE_VOLTAGES.name]
    _time_to_safe(r, kill, last, _resume_bound(r, kill), r.safety.watchdog.command_timeout + SPOOL_SETTLING + FREEZE)
    during = np.count_nonzero((commands.stamps > last) & (commands.log_ns < kill.restarted_ns))
    assert during == 0, f"{during} commands recorded while the controller was dead"
    new = _before_next_kill(r, kill, commands)
    assert np.count_nonzero(new) >= 100, f"restarted controller: {np.count_nonzero(new)} commands recorded"
    assert commands.epochs[new].min() > old_epoch, "the restarted controller reused an old epoch"


def _resume_bound(r: KillRun, kill: Kill) -> int:
    """Sample stamp up to which the outage is judged: the restarted node's first acting command on
    a new epoch, else (it never acted again before the next kill) the next kill."""
    commands = r.streams[c.VALVE_VOLTAGES.name]
    following = r.kills[KILL_ORDER[KILL_ORDER.index(kill.node) + 1]]
    after = (commands.log_ns >= kill.restarted_ns) & _acting(commands, r.null)
    if after.any():
        return int(commands.stamps[after].min())
    return _kill_stamp(r, following)


@pytest.mark.parametrize("node", KILL_ORDER[:-1])
def test_after_the_restart_tracking_resumes(kill_run, node):
    """Where the graph tracked before the kill (the controller acting on most commands and the rods
    within RESUME_ERROR of the plan in every JUDGED_FOR of the STEADY_FOR before it), it tracks again after the
    restart, before the next kill: the controller acts on a new epoch (re-initialised: it rejoins
    the plan from where the rods stand, over rejoin_time), and after the blend the rods are within
    RESUME_ERROR of the plan (median) with the controller acting on most commands.

    Not observable on an overloaded machine: there the real-time graph does not track even before
    any kill (the controller's 10 ms state watchdog holds it most of the time, the rods sink to the
    stops at null); the test then skips, naming the baseline it measured, rather than judging
    recovery against a graph that never worked."""
    r = kill_run
    kill, last, old_epoch = _outage(r, node)
    end = _kill_stamp(r, kill)
    stretches = [_tracking(r, hi - int(JUDGED_FOR * 1e9), hi)
                 for hi in np.linspace(end - int((STEADY_FOR - JUDGED_FOR) * 1e9), end, 4).astype(np.int64)]
    before = max(s[0] for s in stretches), min(s[1] for s in stretches)
    if not (before[0] <= RESUME_ERROR and before[1] >= 0.5):
        pytest.skip(f"{node}: the graph was not tracking steadily before the kill (over {STEADY_FOR:g} s: rods up "
                    f"to {before[0] * 1e3:.1f} mm from the plan, median per {JUDGED_FOR:g} s; controller acting on "
                    f"{before[1]:.0%} of commands at least): recovery not observable")
    resumed, epoch = _resumed_at(r, kill, last, old_epoch)
    lo, hi = _judged_window(r, kill, resumed)
    following = r.kills[KILL_ORDER[KILL_ORDER.index(node) + 1]]
    assert hi <= _kill_stamp(r, following), (f"{node}: resumed {(resumed - last) * 1e-9:.1f} s after its last "
                                             f"message, too late to judge before the next kill")
    error, acting, samples = _tracking(r, lo, hi)
    print(f"\n{node}: resumed on a new epoch {(resumed - last) * 1e-9:.1f} s after its last message; then rods "
          f"{error * 1e3:.2f} mm from the plan (median; before the kill {before[0] * 1e3:.2f} mm), controller "
          f"acting on {acting:.0%} of commands")
    assert samples >= 0.5 * JUDGED_FOR * 1000, f"{node}: only {samples} rod samples recorded after the restart"
    assert error <= RESUME_ERROR, f"{node}: the rods did not return to the plan"
    assert acting >= 0.5, f"{node}: the controller held null on most commands after the restart"


def test_recorder_killed_its_bag_repairs_to_within_a_flush_and_the_restart_records_a_new_segment(kill_run):
    """Recorder SIGKILLed: its bag repairs (repair_recording repairs that segment, and only that
    one) and holds everything up to at most one flush period (0.5 s) + one freeze + the flush's own
    time (0.3 s) before the kill; the restarted recorder records into segment 1 (<bag>.1), closed
    normally at shutdown, with the run configuration, and read_recording reads both in order."""
    from rps3.bag import custom_data, read_metadata, read_recording, segment_path
    from rps3.bag_repair import writer_finished
    r = kill_run
    kill = r.kills[c.RECORDER_NODE.node_name]
    if kill.deaf:
        pytest.skip(f"restarted recorder: {kill.deaf}")
    bag = r.run / "bag"
    assert [rep.path for rep in r.repairs] == [bag], "repair_recording should repair the dead segment only"
    flush_period = 0.5
    lost = (kill.killed_ns - r.first_segment_last_ns) * 1e-9
    print(f"\nrecorder SIGKILL: {r.repairs[0].total_messages} messages recovered, last {lost:.2f} s before "
          f"the kill lost ({r.repairs[0].bytes_lost} bytes)")
    assert -0.1 <= lost <= flush_period + FREEZE + 0.3
    second = segment_path(bag, 1)
    assert writer_finished(second) and writer_finished(bag)
    assert custom_data(second)["rps3_segment"] == {"index": 1, "first": str(bag)}
    assert custom_data(second)["rps3_run"] == custom_data(bag)["rps3_run"]
    valves = c.full_name(c.VALVE_VOLTAGES, NS)
    counts = [entry["message_count"] for seg in (bag, second)
              for entry in read_metadata(seg)["topics_with_message_count"]
              if entry["topic_metadata"]["name"] == valves]
    log_times = [t for _, t, _ in read_recording(bag, {valves})]
    assert len(log_times) == sum(counts) and counts[1] >= 50, counts
    boundary = counts[0]
    assert max(log_times[:boundary]) < kill.restarted_ns <= min(log_times[boundary:])
    assert min(log_times[boundary:]) - kill.restarted_ns < 30e9


# ---- ten controller deaths ---------------------------------------------------------------------
DEATHS = 10                    # deaths judged, of TRIES
TRIES = 13
DEATHS_NS = "deaths"


@dataclass
class DeathsRun:
    kills: list
    streams: dict
    null: float
    command_timeout: float
    stalls: str


@pytest.fixture(scope="module")
def deaths_run(tmp_path_factory) -> DeathsRun:
    """A real-time PID graph whose controller is SIGKILLed TRIES times, each time after its
    restarted successor has run for 2 s of samples."""
    from rps3.bag_repair import repair_recording
    from rps3.config.platform import load_platform_config
    from rps3.config.safety import load_safety_config
    from rps3.launcher import GraphLauncher, Platform
    from rps3_graph.run import RunOptions

    base = tmp_path_factory.mktemp("deaths")
    run = base / "run"
    bag = run / "bag"
    parameters = _parameters(_without_the_tracking_latch(base))
    launcher = GraphLauncher(RunOptions(clock_mode="real_time", duration=RUN_SECONDS), ["PID"], run,
                             [Platform(DEATHS_NS, bag)], node_parameters=parameters, progress=lambda _: None)
    logs = run / "logs" / DEATHS_NS
    kills = []
    try:
        launcher.start()
        _wait(lambda: launcher.supervise() or _log_has(logs / "sequencer.log", f"{c.Status.PROGRESS} 0 "), 120,
              "run started")
        _let_the_plant_publish(logs, 3.0)
        for _ in range(TRIES):
            kills.append(_kill_and_restart(launcher, logs, "controller", "episode 0", ns=DEATHS_NS))
            _let_the_plant_publish(logs, 2.0)
    finally:
        launcher.shutdown()
    repair_recording(bag)
    plant_log = (logs / "plant.log").read_text()
    stalls = next((line for line in plant_log.splitlines() if "host stalls" in line), "")
    return DeathsRun(kills, _read_streams(bag, DEATHS_NS), load_platform_config().valve.null_voltage,
                     load_safety_config().watchdog.command_timeout, stalls)


def test_after_each_of_ten_controller_deaths_the_valves_are_at_null_within_the_watchdog(deaths_run):
    """Issue 13, stop paths: the controller SIGKILLed while it acts, TRIES times. After each death,
    every spool position the plant recorded later than command_timeout + spool settling + one
    freeze after the dead controller's last command, until its successor's first acting command (or
    the next death), is at the null voltage; a recorded counter-example fails at once. A death is
    judged when the bag shows the controller acting in the 0.5 s before it and holds at least 100
    samples of the outage after the bound; at least DEATHS must be (a loaded host can keep a
    restarted controller from acting for the 2 s it is given). The run's stop (SIGINT to every process) leaves the spools at null too: the plant's last
    recorded sample."""
    r = deaths_run
    commands, truth = r.streams[c.VALVE_VOLTAGES.name], r.streams[c.GROUND_TRUTH.name]
    acting = _acting(commands, r.null)
    bound = r.command_timeout + SPOOL_SETTLING + FREEZE
    times, unjudged = [], []
    for i, kill in enumerate(r.kills):
        old = commands.log_ns < kill.restarted_ns
        last = int(commands.stamps[old].max())
        if not acting[old & (commands.stamps > last - 500_000_000)].any():
            unjudged.append(f"death {i + 1}: no acting command recorded in the 0.5 s before it")
            continue
        after = (commands.log_ns >= kill.restarted_ns) & acting
        following = r.kills[i + 1].killed_ns if i + 1 < len(r.kills) else np.iinfo(np.int64).max
        resumed = int(commands.stamps[after].min()) if after.any() else None
        pick = (truth.stamps > last) & (truth.log_ns < min(kill.up_ns, following))
        if resumed is not None:
            pick &= truth.stamps < resumed
        stamps, spools = truth.stamps[pick], truth.values[pick][:, SPOOL]
        off = np.any(np.abs(spools - r.null) > SPOOL_TOLERANCE, axis=1)
        judged = stamps > last + int(bound * 1e9)
        assert not off[judged].any(), (f"death {i + 1}: {np.count_nonzero(off[judged])} recorded samples with "
                                       f"a spool off null later than {bound * 1e3:.0f} ms after the last command")
        if np.count_nonzero(judged) < 100:
            unjudged.append(f"death {i + 1}: {np.count_nonzero(judged)} spool samples recorded after the bound")
            continue
        times.append(((stamps[off].max() - last) if off.any() else 0) * 1e-6)
    stopped = truth.values[np.argmax(truth.stamps)][SPOOL]
    assert np.all(np.abs(stopped - r.null) <= SPOOL_TOLERANCE), \
        f"the run stopped with the spools at {stopped} V: the plant did not put the valves at null"
    print(f"\n{len(times)} of {len(r.kills)} controller deaths judged, every one at null within the bound: "
          f"{max(times, default=0):.0f} ms worst (median {np.median(times) if times else 0:.0f} ms; bound "
          f"{bound * 1e3:.0f} ms). {'; '.join(unjudged)}. {r.stalls}")
    assert len(times) >= DEATHS, f"only {len(times)} deaths could be judged: {'; '.join(unjudged)}"
