"""The graph in lockstep, as separate processes and composed in one container process: bag
contents, stamps, tracking, equality with the in-process runner, every node's health report;
clean shutdown on Ctrl-C and on a crashed node. Starts ROS 2 processes in the test session's own
DDS domain (tests/conftest.py), loopback only."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytestmark = [pytest.mark.graph, pytest.mark.slow]

ament = pytest.importorskip("ament_index_python.packages")
from rps3_msgs_py import contract as c  # noqa: E402
from rps3_graph.run import RunOptions, scenario_of, settings_of  # noqa: E402

DURATION = 3.0
IDENTIFICATION = 10.0        # s of excitation: enough rows for the least squares, short for a test
NAMESPACE = "t1"


@pytest.fixture(scope="module", params=["separate", "composed"])
def lockstep_run(request, tmp_path_factory):
    from rps3.config.graph import load_graph_config
    from rps3.launcher import Platform, run_graph
    graph = load_graph_config()
    assert graph.containers == ()               # the packaged default: a process per node
    if request.param == "composed":
        graph = graph.composed()
    run = tmp_path_factory.mktemp(f"graph-{request.param}") / "run"
    options = RunOptions(duration=DURATION, identification_duration=IDENTIFICATION)
    outcome = run_graph(options, ["ARCPI"], run, [Platform(NAMESPACE, run / "bag")], timeout=400,
                        graph_config=graph)
    return run, options, outcome


def test_every_process_stopped_cleanly(lockstep_run):
    run, _, outcome = lockstep_run
    assert outcome["failed"] == {}
    layout = "composed" if "composed" in run.parent.name else "separate"
    expected = ({f"{NAMESPACE}/container"} if layout == "composed" else
                {f"{NAMESPACE}/{s.node_name}" for s in c.GRAPH_NODES})
    assert set(outcome["codes"]) == expected


def test_bag_holds_every_topic_every_sample_on_the_stamp_grid(lockstep_run):
    from rps3.bag import read_messages
    run, options, _ = lockstep_run
    from rps3.bag import custom_data
    config = custom_data(run / "bag")["rps3_run"]
    identification, episode = [c.Episode.from_json(json.dumps(e)) for e in config["episodes"]]
    assert (identification.phase, identification.controller, episode.controller) == ("identification", "PID", "ARCPI")
    n = episode.samples
    assert n == int(round(DURATION * 1000)) + 1
    stamps: dict[str, list[int]] = {}
    for topic, _, msg in read_messages(run / "bag"):
        if hasattr(msg, "header"):
            stamps.setdefault(topic, []).append(c.stamp_to_ns(msg.header.stamp))
        elif hasattr(msg, "clock"):
            stamps.setdefault(topic, []).append(c.stamp_to_ns(msg.clock))
        else:
            stamps.setdefault(topic, [])
    ident_grid = [identification.stamp_ns(k) for k in range(identification.samples)]
    grid = [episode.stamp_ns(k) for k in range(n)]
    for topic in (c.JOINT_STATES, c.PRESSURES, c.DESIRED, c.VALVE_VOLTAGES, c.GROUND_TRUTH):
        name = c.full_name(topic, NAMESPACE)
        assert sorted(stamps[name]) == ident_grid + grid, name    # each sample once, nothing lost
    # the estimator's initial estimate (t_-1) and one per sample
    assert sorted(stamps[c.full_name(c.ESTIMATES, NAMESPACE)]) == [episode.stamp_ns(-1)] + grid
    clock = sorted(stamps.get(f"/{NAMESPACE}/clock", []))
    assert clock and all(identification.start_ns <= s <= episode.end_ns for s in clock)
    assert clock == sorted(set(clock)) and clock[0] == identification.start_ns   # monotonic sim time
    # the identification result, latched, stamped at the end of its episode
    assert stamps[c.full_name(c.INITIAL_PARAMETERS, NAMESPACE)] == [identification.end_ns]
    for topic in (c.EPISODE, c.RUN_CONFIG, c.TRUE_PARAMETERS, c.EPISODE_STATUS, c.IDENTIFICATION_REPORT):
        assert c.full_name(topic, NAMESPACE) in stamps, topic.name


def test_graph_equals_the_in_process_runner_and_tracks(lockstep_run):
    from rps3.commands.analyze import ShortRun, analyze_bag
    from rps3.experiment import run_identification, run_tracking, trajectory_for
    run, options, _ = lockstep_run
    with pytest.raises(ShortRun) as short:          # 3 s < Eq. 52's 10 s window: records only
        analyze_bag(run / "bag")
    graph = short.value.records["ARCPI"]
    settings, scenario = settings_of(options), scenario_of(options)
    traj = trajectory_for(settings, scenario.trajectory, scenario.duration)
    identified = run_identification(settings, scenario)
    ref = run_tracking("ARCPI", settings, traj, scenario.load, scenario.seed, identified.body,
                       identified.theta0)
    for field in ("posture", "rod_measured", "voltage", "load_pressure", "pressure_a_measured",
                  "pressure_b_measured", "theta", "posture_desired"):
        assert np.array_equal(getattr(graph, field), getattr(ref, field)), field
    # it tracks: over the last second the rms error is a small fraction of the motion
    last = graph.time >= graph.time[-1] - 1.0
    rms = np.sqrt(np.mean(graph.error[last] ** 2, axis=0))
    span = np.ptp(graph.posture_desired[last], axis=0)
    assert np.all(rms < 0.2 * span), (rms, span)


def _split_into_segments(bag: Path, first: Path, overlap: int = 200) -> None:
    """Copy ``bag`` into two segments (``first`` and ``first.1``) as a recorder restarted halfway
    would leave it: the latched topics in both, the streams split at the middle of the run with
    ``overlap`` messages of each stream in both (a transient-local replay to the new recorder)."""
    from mcap.reader import make_reader
    from rps3.bag import BagWriter, custom_data, segment_path
    [mcap_file] = bag.glob("*.mcap")
    with open(mcap_file, "rb") as f:
        records = [(schema.name, channel.topic, yaml.safe_load(channel.metadata["offered_qos_profiles"]),
                    message.log_time, message.data) for schema, channel, message in make_reader(f).iter_messages()]
    streams = {c.full_name(t, NAMESPACE) for t in c.STREAMS}
    times = sorted(t for _, topic, _, t, _ in records if topic in streams)
    middle = times[len(times) // 2]
    per_stream = overlap * len(streams)
    low, high = times[len(times) // 2 - per_stream // 2], times[len(times) // 2 + per_stream // 2]
    for index, keep in enumerate((lambda t: t < high, lambda t: t >= low)):
        writer = BagWriter(segment_path(first, index), custom_data=custom_data(bag))
        for type_name, topic, qos, log_time, data in records:
            if topic not in streams or keep(log_time):
                writer.add_topic(topic, type_name, qos)
                writer.write(topic, log_time, data)
        writer.close()
    assert low < middle < high


def test_analysis_reads_every_segment_of_a_recording(lockstep_run, tmp_path):
    """A recorder restarted mid-run leaves its recording in segments (BAG, BAG.1): the analysis of
    the segmented copy equals the analysis of the original, samples both hold counted once."""
    from rps3.commands.analyze import ShortRun, analyze_bag
    run, _, _ = lockstep_run
    _split_into_segments(run / "bag", tmp_path / "bag")
    records = {}
    for name, bag in (("original", run / "bag"), ("segmented", tmp_path / "bag")):
        with pytest.raises(ShortRun) as short:
            analyze_bag(bag)
        records[name] = short.value.records["ARCPI"]
    for field in ("time", "posture", "rod_measured", "voltage", "theta", "posture_desired"):
        assert np.array_equal(getattr(records["segmented"], field), getattr(records["original"], field)), field
    from rps3.bag import read_messages        # and each segment alone holds only part of the run
    rods = c.full_name(c.JOINT_STATES, NAMESPACE)
    counts = [sum(1 for _ in read_messages(bag, {rods})) for bag in (run / "bag", tmp_path / "bag", tmp_path / "bag.1")]
    assert counts[1] < counts[0] and counts[2] < counts[0] and counts[1] + counts[2] > counts[0], counts


NODE_KEYS = {   # node-specific /diagnostics keys (besides the base report's) of each node
    c.PLANT_NODE: ("valves.safe", "valves.controller_epoch", "loop.cycles", "pressure_min"),
    c.TRAJECTORY_NODE: ("episode", "samples_published", "loop.mean_period", "loop.overruns",
                        "plan.level", "plan.min_stroke_clearance", "plan.max_condition"),
    c.ESTIMATOR_NODE: ("loop.cycles", "estimator.level"),
    c.CONTROLLER_NODE: ("guard.epoch", "monitor.accepted"),
    c.SEQUENCER_NODE: ("episode", "phase", "controller", "progress", "waiting_for", "protocol.level"),
    c.IDENTIFICATION_NODE: ("state", "samples_rods", "samples_pressures", "condition_number",
                            "last_error", "identification.level"),
    c.RECORDER_NODE: ("messages", "flushes"),
}


def test_every_node_reports_its_health_on_diagnostics(lockstep_run):
    from rps3.bag import read_messages
    run, _, _ = lockstep_run
    reports: dict[str, list[dict]] = {}
    for _, _, msg in read_messages(run / "bag", {c.DIAGNOSTICS_TOPIC.name}):
        for status in msg.status:
            reports.setdefault(status.name, []).append({kv.key: kv.value for kv in status.values})
    assert set(NODE_KEYS) == set(c.GRAPH_NODES)
    for spec, keys in NODE_KEYS.items():
        name = f"/{NAMESPACE}/{spec.node_name}"
        assert reports.get(name), f"{name}: no /diagnostics report in the bag"
        seen = set().union(*reports[name])
        missing = {"rejected_messages", "clock_mode", *keys} - seen
        assert not missing, (name, sorted(missing))
    node = lambda spec: reports[f"/{NAMESPACE}/{spec.node_name}"]
    # what the run did shows in the reports: the solve succeeded, the plan was checked, ARCPI ran
    limit = float(node(c.IDENTIFICATION_NODE)[-1]["condition_limit"])
    done = [r for r in node(c.IDENTIFICATION_NODE) if r["state"] == "done"]
    assert done and 1.0 <= float(done[-1]["condition_number"]) <= limit
    assert done[-1]["identification.level"] == "OK" and done[-1]["last_error"] == ""
    tracking = [r for r in node(c.TRAJECTORY_NODE) if r["episode"] == "1"]
    assert tracking and all(r["plan.level"] == "OK" for r in tracking)
    assert float(tracking[-1]["plan.min_stroke_clearance"].split()[0]) > 0.0
    assert any(r.get("controller") == "ARCPI" and r["waiting_for"] == "episode_status"
               for r in node(c.SEQUENCER_NODE))


def test_diagnostics_keep_the_newest_stamps_each_node_received_and_sent(lockstep_run):
    """Every node's reports hold the newest stamp of each 1 kHz stream it reads and writes
    (contract.NEWEST_IN / NEWEST_OUT, what the sequencer tells a deaf reader by), on the episodes'
    grid and never going back; and they obey the lockstep protocol: the plant publishes sample k+1
    only after the command for k, which the controller computed from joint_states(k), so a
    controller report never shows less of joint_states than a plant report taken before it showed
    sent, less one sample."""
    from rps3.bag import read_messages
    run, _, _ = lockstep_run
    reports: dict[str, list[tuple[int, dict]]] = {}
    for _, log_time, msg in read_messages(run / "bag", {c.DIAGNOSTICS_TOPIC.name}):
        for status in msg.status:
            reports.setdefault(status.name.rpartition("/")[2], []).append(
                (log_time, {kv.key: kv.value for kv in status.values}))
    states = c.full_name(c.JOINT_STATES, NAMESPACE)
    sent_key, received_key = f"{c.NEWEST_OUT}{states}", f"{c.NEWEST_IN}{states}"
    plant = [(t, int(r[sent_key])) for t, r in reports[c.PLANT_NODE.node_name] if sent_key in r]
    controller = [(t, int(r[received_key])) for t, r in reports[c.CONTROLLER_NODE.node_name] if received_key in r]
    assert len(plant) > 3 and len(controller) > 3
    for series in (plant, controller):
        stamps = [stamp for _, stamp in series]
        assert stamps == sorted(stamps) and all(stamp % c.CONTROL_PERIOD_NS == 0 for stamp in stamps)
    for read_at, received in controller:
        earlier = [sent for sent_at, sent in plant if sent_at < read_at]
        if earlier:
            assert received >= max(earlier) - c.CONTROL_PERIOD_NS
    for name in (c.ESTIMATOR_NODE.node_name, c.TRAJECTORY_NODE.node_name):
        assert any(key.startswith(c.NEWEST_OUT) for _, r in reports[name] for key in r), name


def test_the_run_started_only_once_every_node_was_connected(lockstep_run):
    """Every node of the platform said on node_status that it was connected (each input had a
    publisher; the bag holds the statuses), and each logged it before any node logged taking up
    the first episode, which the sequencer announces only then (log times: one machine's clock)."""
    import re
    from rps3.bag import read_messages
    run, _, outcome = lockstep_run
    last: dict[str, c.NodeStatus] = {}
    for _, _, msg in read_messages(run / "bag", {c.full_name(c.NODE_STATUS, NAMESPACE)}):
        status = c.NodeStatus.from_json(msg.data)
        last[status.node] = status
    assert set(last) == {s.node_name for s in c.GRAPH_NODES}
    assert all(status.connected for status in last.values()), last
    # and each follower of episodes said it took up the last one (the others follow none)
    assert {n: s.episode for n, s in last.items()} == {
        s.node_name: (1 if s in c.EPISODE_FOLLOWERS else -1) for s in c.GRAPH_NODES}
    line = lambda what: re.compile(r"\[(\d+\.\d+)\] \[[\w.]+\]: " + what)
    connected, first_episode = [], []
    for label in outcome["codes"]:                  # one log per process (a container's holds all)
        log = run / "logs" / NAMESPACE / f"{label.split('/')[-1]}.log"
        text = log.read_text()
        assert f"\n{c.Status.CONNECTED} " in text, log
        connected += [float(t) for t in line("connected: ").findall(text)]
        first_episode += [float(t) for t in line("episode 0[: ]").findall(text)]
    assert len(connected) == len(c.GRAPH_NODES) and len(first_episode) >= 4   # plant, trajectory, estimator, controller
    assert max(connected) < min(first_episode)


def _start_launch(tmp_path, duration):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    cmd = [sys.executable, "-m", "rps3.cli", "launch", "--controllers", "PID", "--duration", str(duration),
           "--bags", str(tmp_path), "--name", "run", "--no-figures"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _wait_for_progress(path: Path, episode: int, samples: int, timeout: float) -> int:
    """The sample index of the first ``PROGRESS <episode> <k>`` line with k >= samples."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists():
            for line in path.read_text().splitlines():
                words = line.split()
                if words[:2] == [c.Status.PROGRESS, str(episode)] and int(words[2]) >= samples:
                    return int(words[2])
        time.sleep(0.2)
    raise AssertionError(f"episode {episode} not at sample {samples} in {path} within {timeout} s")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().rsplit(")", 1)[1].split()[0] != "Z"


def _assert_clean(run: Path) -> None:
    """No orphan process, and a readable bag that holds every rod sample the plant published, in
    order from the episode's first (lockstep streams are reliable; the launcher stops the plant
    first and the recorder writes its backlog before it closes the bag)."""
    from rps3.bag import custom_data, read_messages
    pids = json.loads((run / "processes.json").read_text())
    assert not [label for label, pid in pids.items() if _alive(pid)], "orphan nodes"
    stamps = sorted({c.stamp_to_ns(msg.header.stamp)
                     for _, _, msg in read_messages(run / "bag", {c.full_name(c.JOINT_STATES)})})
    assert len(stamps) > 1, f"the interrupted run's bag holds {len(stamps)} rod samples"
    last = [int(line.rsplit(":", 1)[1]) for line in (run / "logs" / "root" / "plant.log").read_text().splitlines()
            if line.startswith("plant: last joint_states sample published:")]
    assert len(last) == 1, "the plant did not say what it published last"
    first = c.Episode.from_json(json.dumps(custom_data(run / "bag")["rps3_run"]["episodes"][0]))
    published = [first.stamp_ns(k) for k in range(first.samples) if first.stamp_ns(k) <= last[0]]
    assert stamps[0] == published[0], "the bag lacks the episode's first samples"
    assert stamps == published, (f"{len(published) - len(stamps)} of the {len(published)} rod samples "
                                 f"the plant published are not in the bag")


def _wait_for_nodes_to_end(run: Path, timeout: float) -> None:
    pids = json.loads((run / "processes.json").read_text())
    deadline = time.monotonic() + timeout
    while [pid for pid in pids.values() if _alive(pid)] and time.monotonic() < deadline:
        time.sleep(0.1)


@pytest.mark.parametrize("how", ["ctrl-c", "crashed-node", "killed-launcher"])
def test_interruption_stops_every_process_and_leaves_a_readable_bag(tmp_path, how):
    """Ctrl-C, a node that dies, or a launcher SIGKILLed (which can stop nothing: its nodes see
    their parent gone and stop themselves as on Ctrl-C) all end every process with the bag whole."""
    launcher = _start_launch(tmp_path, 60.0)
    run = tmp_path / "run"
    try:
        # past the start (the recorder matched, samples flowing), well before the end
        _wait_for_progress(run / "logs" / "root" / "sequencer.log", 0, 1000, 180)
        pids = json.loads((run / "processes.json").read_text())
        if how == "ctrl-c":
            os.kill(launcher.pid, signal.SIGINT)
        elif how == "crashed-node":
            os.kill(pids["controller"], signal.SIGKILL)
        else:
            os.kill(launcher.pid, signal.SIGKILL)
        out, err = launcher.communicate(timeout=60)
        if how == "killed-launcher":
            _wait_for_nodes_to_end(run, 30.0)
    finally:
        if launcher.poll() is None:
            os.killpg(launcher.pid, signal.SIGKILL)
            # the nodes run in sessions of their own: a launcher killed here leaves them behind
            listed = run / "processes.json"
            for pid in (json.loads(listed.read_text()).values() if listed.exists() else ()):
                try:
                    os.killpg(pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
    assert launcher.returncode == {"ctrl-c": 130, "crashed-node": 1, "killed-launcher": -9}[how], err[-2000:]
    if how == "crashed-node":
        assert "node controller exited with code -9" in err
    if how == "killed-launcher":
        plant_log = (run / "logs" / "root" / "plant.log").read_text()
        assert "supervisor (pid" in plant_log and "is gone: stopping" in plant_log, plant_log[-2000:]
    _assert_clean(run)


def test_a_failed_identification_ends_the_run_naming_its_cause(tmp_path):
    """An excitation too short for the solve: the identification node reports the failure, the
    sequencer ends the run (exit code 3) and the launcher says why, instead of the graph waiting
    for initial parameters that will never come (the launcher's timeout is below the node's
    120 s solve_timeout, so a wait would fail this test as "did not finish")."""
    from rps3.launcher import LaunchError, Platform, run_graph
    run = tmp_path / "run"
    options = RunOptions(duration=1.0, identification_duration=0.05)
    with pytest.raises(LaunchError) as failure:
        run_graph(options, ["ARCPI"], run, [Platform("", run / "bag")], timeout=100, progress=lambda _: None)
    text = str(failure.value)
    assert "sequencer exited with code 3" in text and "identification failed" in text, text
    assert "too short" in text, text


def test_two_platforms_run_side_by_side_each_on_its_own_clock_and_bag(tmp_path):
    """``--platforms 2``: one graph per namespace (composed here, one container each), each with
    its own /clock, its own connection barrier and its own bag. Both run the same scenario and seed
    in lockstep, so their rods must agree sample for sample: a command, a clock tick or an episode
    of one platform reaching the other would show as a difference."""
    from rps3.bag import read_messages
    from rps3.config.graph import load_graph_config
    from rps3.launcher import Platform, run_graph
    run = tmp_path / "run"
    platforms = [Platform(ns, run / f"bag_{ns}") for ns in ("p1", "p2")]
    outcome = run_graph(RunOptions(duration=1.0), ["PID"], run, platforms, timeout=300,
                        graph_config=load_graph_config().composed(), progress=lambda _: None)
    assert outcome["failed"] == {} and set(outcome["codes"]) == {"p1/container", "p2/container"}
    rods = {}
    for platform in platforms:
        ns, mine = platform.namespace, {}
        other = "p2" if ns == "p1" else "p1"
        topics = set()
        for topic, _, msg in read_messages(platform.bag):
            topics.add(topic)
            if topic == c.full_name(c.JOINT_STATES, ns):
                mine[c.stamp_to_ns(msg.header.stamp)] = tuple(msg.position)
            elif topic == c.full_name(c.NODE_STATUS, ns):
                assert c.NodeStatus.from_json(msg.data).node in {s.node_name for s in c.GRAPH_NODES}
        assert f"/{ns}/clock" in topics and not any(t.startswith(f"/{other}/") for t in topics), sorted(topics)
        assert len(mine) == 1001, (ns, len(mine))
        rods[ns] = mine
    assert rods["p1"] == rods["p2"]


def test_demo_refuses_a_bad_scenario_in_one_line_before_any_node_starts(tmp_path):
    """``rps3 demo`` is ``rps3 launch`` with its defaults and fewer options (no --cueing, no
    --fault-scenario): it gets as far as the configuration check, which refuses an unknown
    scenario in one line (it crashed on the options it lacks before)."""
    out = subprocess.run([sys.executable, "-m", "rps3.cli", "demo", "--scenario", "no_such_scenario",
                          "--bags", str(tmp_path / "bags")], capture_output=True, text=True, timeout=120)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and lines[0].startswith("rps3 launch:"), out.stderr
    assert "no_such_scenario" in lines[0]
    assert not (tmp_path / "bags").exists()
