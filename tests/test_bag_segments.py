"""Recording across a recorder restart (issue 5), without ROS: bag segments, the run configuration
surviving a SIGKILLed writer, repairing only the dead segments, and the launcher's kill/restart API
on plain processes. The graph version (real nodes killed and restarted) is tests/test_graph_kill.py.
"""
import functools
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from rps3.bag import (BagError, BagWriter, custom_data, next_segment, qos_profile_dict, read_recording,
                      recording_segments, segment_path)
from rps3.bag_repair import repair_recording, writer_finished

STRING = "std_msgs/msg/String"
T0 = 1_700_000_000_000_000_000


@functools.lru_cache(maxsize=1)
def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _serialize(text):
    store = _typestore()
    return store.serialize_cdr(store.types[STRING](data=text), STRING)


def _write(path, first, count, close=True, **custom):
    writer = BagWriter(path, chunk_size=4096)
    writer.custom_data.update(custom)
    writer.add_topic("/note", STRING, [qos_profile_dict("reliable", "volatile", 10)])
    for k in range(first, first + count):
        writer.write("/note", T0 + k * 1_000_000, _serialize(f"sample {k}"))
    if close:
        writer.close()
    return writer


def test_segments_follow_the_first_bag_and_read_as_one_recording(tmp_path):
    bag = tmp_path / "bag"
    assert next_segment(bag) == (bag, 0) and recording_segments(bag) == []
    _write(bag, 0, 300)
    assert next_segment(bag) == (tmp_path / "bag.1", 1)
    _write(segment_path(bag, 1), 300, 200)
    assert next_segment(bag) == (tmp_path / "bag.2", 2)
    assert recording_segments(bag) == [bag, tmp_path / "bag.1"]
    texts = [msg.data for _, _, msg in read_recording(bag, {"/note"})]
    assert texts == [f"sample {k}" for k in range(500)]
    with pytest.raises(BagError, match="no such directory"):
        list(read_recording(tmp_path / "other"))


def test_run_configuration_survives_a_sigkilled_writer_and_only_dead_segments_are_repaired(tmp_path):
    """The writer records custom_data into the file when it is set (record_custom_data), so a
    writer killed before close leaves it for the repair; a closed segment is left as it is."""
    bag = tmp_path / "bag"
    config = {"options": {"clock_mode": "real_time"}, "episodes": [{"index": 0}]}
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        from test_bag_segments import _write
        writer = _write({str(bag)!r}, 0, 2000, close=False)
        writer.custom_data["rps3_run"] = {config!r}
        writer.record_custom_data()
        for k in range(2000, 4000):
            writer.write("/note", {T0} + k * 1_000_000, b"\\x00\\x01\\x00\\x00" + bytes(12))
        writer._writer.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == -signal.SIGKILL, done.stderr
    _write(segment_path(bag, 1), 4000, 100, rps3_run=config, rps3_segment={"index": 1, "first": str(bag)})
    assert not writer_finished(bag) and writer_finished(segment_path(bag, 1))
    before = (segment_path(bag, 1) / "metadata.yaml").read_text()
    reports = repair_recording(bag)
    assert [r.path for r in reports] == [bag]
    assert reports[0].messages["/note"] == 4000                # everything up to the last flush
    assert custom_data(bag)["rps3_run"] == config
    assert writer_finished(bag)
    assert (segment_path(bag, 1) / "metadata.yaml").read_text() == before
    assert repair_recording(bag) == []                          # nothing left to repair
    with pytest.raises(BagError, match="no such file"):
        repair_recording(tmp_path / "missing")


def _launcher(tmp_path, platforms=()):
    from rps3.launcher import GraphLauncher
    from rps3_graph.run import RunOptions
    return GraphLauncher(RunOptions(), [], tmp_path / "run", list(platforms), progress=lambda _: None)


def test_launcher_kills_and_restarts_a_process_with_the_same_command_and_a_new_log(tmp_path):
    from rps3.launcher import LaunchError
    launcher = _launcher(tmp_path)
    (tmp_path / "run").mkdir()
    script = "import os, sys, time; print('up', os.environ['RPS3_MARK'], sys.argv[1], flush=True); time.sleep(60)"
    env = dict(os.environ, RPS3_MARK="marked")
    first = launcher._spawn("worker", "ns", [sys.executable, "-c", script, "arg"], env,
                            tmp_path / "run" / "worker.log", ("worker",))
    launcher.processes.append(first)
    try:
        _until(lambda: "up marked arg" in first.log.read_text())
        with pytest.raises(LaunchError, match="still running"):
            launcher.restart("worker", "ns")
        with pytest.raises(LaunchError, match="not started by this launcher"):
            launcher.kill("worker")                      # same name, other namespace
        assert launcher.kill("worker", "ns") == -signal.SIGKILL
        second = launcher.restart("worker", "ns")
        assert second.popen.pid != first.popen.pid and second.log.name == "worker.restart1.log"
        assert launcher.processes == [second] and launcher.process("worker", "ns") is second
        _until(lambda: "up marked arg" in second.log.read_text())
        assert "worker.log" != second.log.name and "up marked arg" in first.log.read_text()
        launcher.kill("worker", "ns")
        third = launcher.restart("worker", "ns")
        assert third.log.name == "worker.restart2.log"
        # up before it is stopped: a SIGINT during interpreter start-up exits 1, not -SIGINT
        _until(lambda: "up marked arg" in third.log.read_text())
    finally:
        codes = launcher.shutdown()
    assert codes == {"ns/worker": -signal.SIGINT}             # the restarted process is stopped too
    assert third.popen.poll() is not None


def test_a_process_that_does_not_come_up_in_time_ends_the_run_naming_it(tmp_path):
    """startup_timeout (graph.yaml): a process that has not printed contract.Status.UP in time is
    reported by name and log; one that has, however long it then runs, is not."""
    from dataclasses import replace
    from rps3.config.graph import load_graph_config
    from rps3.launcher import GraphLauncher, LaunchError
    from rps3_msgs_py import contract as c
    from rps3_graph.run import RunOptions
    launcher = GraphLauncher(RunOptions(), [], tmp_path / "run", [], progress=lambda _: None,
                             graph_config=replace(load_graph_config(), startup_timeout=1.0))
    (tmp_path / "run").mkdir()
    spawn = lambda name, script: launcher._spawn(name, "", [sys.executable, "-c", script], dict(os.environ),
                                                 tmp_path / "run" / f"{name}.log", (name,))
    ready = f"import time; print('{c.Status.UP} ready', flush=True); time.sleep(60)"
    hung = "import time; print('starting', flush=True); time.sleep(60)"
    launcher.processes += [spawn("ready", ready), spawn("hung", hung)]
    try:
        _until(lambda: launcher.processes[0].check_up())
        time.sleep(1.2)
        with pytest.raises(LaunchError, match=r"node hung \(pid \d+\) not up within 1 s") as failure:
            launcher.check_started()
        assert "starting" in str(failure.value)                  # its log's tail comes with it
        launcher.kill("hung")
        launcher.check_started()                                 # a dead process is wait()'s to judge
    finally:
        launcher.shutdown()


def test_a_process_that_does_not_connect_is_restarted_then_the_run_ends_naming_what_it_lacks(tmp_path):
    """connect_timeout / connect_attempts (graph.yaml): a process that is up but has not printed
    contract.Status.CONNECTED in time is stopped and started again with the same command; one
    that connects on its second start is left alone from then on; one that never connects ends
    the run after connect_attempts starts, naming the topics its log says it has no publisher on."""
    from dataclasses import replace
    from rps3.config.graph import load_graph_config
    from rps3.launcher import GraphLauncher, LaunchError
    from rps3_msgs_py import contract as c
    from rps3_graph.run import RunOptions
    said = []
    launcher = GraphLauncher(RunOptions(), [], tmp_path / "run", [], progress=said.append,
                             graph_config=replace(load_graph_config(), connect_timeout=1.0, connect_attempts=2))
    (tmp_path / "run").mkdir()
    marker = tmp_path / "started-once"
    # connects only when the marker exists, i.e. on its second start
    second_time = (f"import pathlib, time; m = pathlib.Path({str(marker)!r}); print('{c.Status.UP} late', flush=True)\n"
                   f"if m.exists(): print('{c.Status.CONNECTED} late', flush=True)\n"
                   f"m.touch(); time.sleep(60)")
    deaf = (f"import time; print('{c.Status.UP} deaf', flush=True); "
            f"print('[WARN] [deaf]: waiting 5 s {c.WAITING_FOR_PUBLISHERS}/episode, /clock', flush=True); time.sleep(60)")
    spawn = lambda name, script: launcher._spawn(name, "", [sys.executable, "-c", script], dict(os.environ),
                                                 tmp_path / "run" / f"{name}.log", (name,))
    launcher.processes += [spawn("late", second_time), spawn("deaf", deaf)]
    first_late = launcher.processes[0]
    try:
        _until(lambda: all(p.check_up() for p in launcher.processes))
        launcher.check_connected()                       # within the timeout: nothing happens
        assert launcher.processes[0] is first_late and said == []
        time.sleep(1.2)
        launcher.check_connected()                       # both restarted once
        late, deaf_again = launcher.process("late"), launcher.process("deaf")
        assert late is not first_late and first_late.popen.poll() is not None
        assert late.log.name == "late.restart1.log" and deaf_again.log.name == "deaf.restart1.log"
        assert [line.split(":")[0] for line in said] == ["late", "deaf"]
        assert "no publisher on /episode, /clock" in said[1] and "start 2 of at most 2" in said[1]
        _until(lambda: late.check_up() and deaf_again.check_up())
        time.sleep(1.2)
        with pytest.raises(LaunchError, match=r"node deaf \(pid \d+\) not connected 1 s after it came up, "
                                              r"in 2 starts .*: no publisher on /episode, /clock"):
            launcher.check_connected()
        assert late.connected and launcher.process("late") is late     # connected: left alone
    finally:
        launcher.shutdown()


def test_a_node_the_sequencer_names_as_lagging_is_restarted_unless_it_shares_the_sequencers_process(tmp_path):
    """contract.Status.LAGGING from a sequencer: the process holding that node (in the sequencer's
    namespace) is restarted, as a process that does not connect; a node in the sequencer's own
    process cannot be, and the run ends naming it."""
    from rps3.launcher import LaunchError
    from rps3_msgs_py import contract as c
    said = []
    launcher = _launcher(tmp_path)
    launcher.progress = said.append
    (tmp_path / "run").mkdir()
    spawn = lambda name, nodes, script: launcher._spawn(name, "ns", [sys.executable, "-c", script], dict(os.environ),
                                                        tmp_path / "run" / f"{name}.log", nodes)
    names = lambda lagging: f"import time; print('{c.Status.LAGGING} {lagging} 1', flush=True); time.sleep(60)"
    idle = "import time; time.sleep(60)"
    worker = spawn("estimator", ("estimator",), idle)
    launcher.processes += [spawn("sequencer", ("sequencer",), names("estimator")), worker]
    try:
        _until(lambda: launcher.lagging)
        launcher.check_lagging()
        assert launcher.process("estimator", "ns") is not worker and worker.popen.poll() is not None
        assert launcher.process("estimator", "ns").log.name == "estimator.restart1.log"
        assert said and said[0].startswith("ns/estimator: estimator did not take up episode 1")
        launcher.shutdown()
        launcher.processes = [spawn("container", ("controller", "sequencer"), names("controller"))]
        _until(lambda: launcher.lagging)
        with pytest.raises(LaunchError, match="controller did not take up episode 1 within takeup_timeout; "
                                              "not restarted: it shares the sequencer's process"):
            launcher.check_lagging()
    finally:
        launcher.shutdown()


def test_a_connected_follower_that_prints_no_took_for_the_episode_is_restarted(tmp_path):
    """From the processes' own stdout (a node whose middleware went mute after a restart cannot
    tell the sequencer anything): the sequencer announced episode 1; a connected follower that has
    not printed TOOK for it takeup_timeout after the announcement (or its connection) is named for
    a restart, once per incarnation; one that took it up is left alone."""
    from dataclasses import replace
    from rps3_msgs_py import contract as c
    said = []
    launcher = _launcher(tmp_path)
    launcher.graph_config = replace(launcher.graph_config, takeup_timeout=1.0)
    launcher.progress = said.append
    (tmp_path / "run").mkdir()
    spawn = lambda name, script: launcher._spawn(name, "ns", [sys.executable, "-c", script], dict(os.environ),
                                                 tmp_path / "run" / f"{name}.log", (name,))
    lines = lambda *words: "import time; " + "".join(f"print('{w}', flush=True); " for w in words) + "time.sleep(60)"
    mute = spawn("estimator", lines(f"{c.Status.UP} estimator", f"{c.Status.CONNECTED} estimator"))
    took = spawn("controller", lines(f"{c.Status.UP} controller", f"{c.Status.CONNECTED} controller",
                                     f"{c.Status.TOOK} controller 1"))
    launcher.processes += [spawn("sequencer", lines(f"{c.Status.EPISODE} 1 tracking ARC 1000")), mute, took]
    try:
        _until(lambda: "ns" in launcher.announced and mute.check_up() and took.check_up())
        launcher.supervise()
        assert launcher.process("estimator", "ns") is mute            # within takeup_timeout
        time.sleep(1.2)
        launcher.supervise()
        assert launcher.process("estimator", "ns") is not mute and mute.popen.poll() is not None
        assert launcher.process("controller", "ns") is took
        assert said[-1].startswith("ns/estimator: estimator printed no TOOK for episode 1")
    finally:
        launcher.shutdown()


def test_the_node_the_sequencer_names_for_a_deaf_reader_is_restarted(tmp_path):
    """contract.Status.DEAF <restart> <reader> <topic>: the process of <restart> is restarted (the
    same budget as LAGGING), saying which reader stopped receiving what."""
    from rps3_msgs_py import contract as c
    said = []
    launcher = _launcher(tmp_path)
    launcher.progress = said.append
    (tmp_path / "run").mkdir()
    spawn = lambda name, script: launcher._spawn(name, "ns", [sys.executable, "-c", script], dict(os.environ),
                                                 tmp_path / "run" / f"{name}.log", (name,))
    deaf = f"import time; print('{c.Status.DEAF} controller plant /ns/valve_voltages', flush=True); time.sleep(60)"
    worker = spawn("controller", "import time; time.sleep(60)")
    launcher.processes += [spawn("sequencer", deaf), worker]
    try:
        _until(lambda: launcher.lagging)
        launcher.check_lagging()
        assert launcher.process("controller", "ns") is not worker and worker.popen.poll() is not None
        assert said and said[0].startswith("ns/controller: plant stopped receiving /ns/valve_voltages")
    finally:
        launcher.shutdown()


def test_a_stall_the_sequencer_names_ends_the_run_with_every_process_s_last_lines(tmp_path):
    from rps3.launcher import LaunchError
    from rps3_msgs_py import contract as c
    launcher = _launcher(tmp_path)
    (tmp_path / "run").mkdir()
    script = f"import time; print('{c.Status.STALLED} 1 2500 120', flush=True); time.sleep(60)"
    launcher.processes.append(launcher._spawn("sequencer", "p1", [sys.executable, "-c", script], dict(os.environ),
                                              tmp_path / "run" / "sequencer.log", ("sequencer",)))
    try:
        _until(lambda: launcher.stalled)
        with pytest.raises(LaunchError, match=r"the lockstep loop of platform p1 stood at sample 2500 of "
                                              r"episode 1 for 120 s \(graph.yaml stall_timeout\)\n p1/sequencer"):
            launcher.supervise()
    finally:
        launcher.shutdown()


def test_a_run_refuses_a_bag_that_already_exists_before_any_node_starts(tmp_path):
    from rps3.launcher import Platform
    _write(tmp_path / "bag", 0, 10)
    launcher = _launcher(tmp_path, [Platform("", tmp_path / "bag")])
    with pytest.raises(BagError, match="already exists"):
        launcher.start()
    assert launcher.processes == [] and not (tmp_path / "run").exists()


def _until(condition, timeout=20.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.05)
