"""Process priorities of the graph's nodes (rps3.scheduling, config/graph.yaml)."""
import subprocess
import sys

import pytest

from rps3.config.graph import LAYOUTS, NODE_NAMES, load_graph_config
from rps3.config.schema import ConfigError
from rps3.scheduling import apply_niceness

CHILD = r"""
import os, sys, threading
from rps3.scheduling import apply_niceness
ready, stop = threading.Event(), threading.Event()
ids = {}
def worker():
    ids["early"] = threading.get_native_id()
    ready.set()
    stop.wait()
early = threading.Thread(target=worker, daemon=True); early.start(); ready.wait()
report = apply_niceness(*(int(a) for a in sys.argv[1:]))
def late_worker():
    ids["late"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
late = threading.Thread(target=late_worker); late.start(); late.join()
print(report)
print(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()),
      os.getpriority(os.PRIO_PROCESS, ids["early"]), ids["late"])
stop.set(); early.join()
"""


def test_every_thread_of_the_process_gets_the_nice_value_and_new_threads_inherit_it():
    out = subprocess.run([sys.executable, "-c", CHILD, "7"], capture_output=True, text=True, check=True).stdout
    report, values = out.strip().splitlines()
    nice = [int(v) for v in values.split()]
    assert report.startswith("nice 7")
    assert nice == [7, 7, 7]       # the main thread, one that existed before, one created after


def test_the_middleware_threads_can_run_at_another_value_than_the_main_thread():
    """The recorder's receive threads run above its Python thread (graph.yaml
    recorder_middleware_niceness): threads that exist get the middleware value, the calling
    thread and what it creates later keep the node's."""
    out = subprocess.run([sys.executable, "-c", CHILD, "7", "3"], capture_output=True, text=True, check=True).stdout
    report, values = out.strip().splitlines()
    assert [int(v) for v in values.split()] == [7, 3, 7]
    assert report == "nice 7 (main thread), 3 (its 1 other threads)"


def test_a_value_outside_the_range_is_refused_naming_the_field():
    for bad in (-21, 20, 1.5, True):
        with pytest.raises(ValueError, match="niceness"):
            apply_niceness(bad)
        with pytest.raises(ValueError, match="middleware_niceness"):
            apply_niceness(0, bad)
    assert load_graph_config().recorder_middleware_niceness < load_graph_config().niceness.recorder
    with pytest.raises(ConfigError, match="recorder_middleware_niceness = 25: must be <= 19"):
        load_graph_config(overrides={"recorder_middleware_niceness": 25})


RECEIVERS = r"""
import os, rclpy
from rps3.scheduling import real_time_receive_threads
rclpy.init()
node = rclpy.create_node("receivers")
report = real_time_receive_threads(45)
for tid in sorted(os.listdir("/proc/self/task")):
    name = open(f"/proc/self/task/{tid}/comm").read().strip()
    print(name, os.sched_getscheduler(int(tid)) == os.SCHED_FIFO, os.sched_getparam(int(tid)).sched_priority)
print("report", repr(report))
"""


def test_only_the_middleware_receive_threads_go_under_fifo():
    """The controller's and the plant's message delivery (docs/real-time.md, "Priorities"): every
    Fast DDS receive thread of the process runs under SCHED_FIFO at the given priority, and no
    other thread does (the main thread, the middleware's event and watchdog threads stay
    time-shared: FIFO threads that spin in a wait starve a 2-core machine)."""
    pytest.importorskip("rclpy")
    from rps3.scheduling import RECEIVE_THREAD, real_time_receive_threads
    out = subprocess.run([sys.executable, "-c", RECEIVERS], capture_output=True, text=True, check=True,
                         env={**__import__("os").environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}).stdout
    *threads, report = out.strip().splitlines()
    if "refused" in report:
        pytest.skip(f"SCHED_FIFO needs CAP_SYS_NICE here: {report}")
    assert report == "report ''"
    threads = [line.rsplit(" ", 2) for line in threads]
    receivers = [(fifo, prio) for name, fifo, prio in threads if RECEIVE_THREAD.fullmatch(name)]
    assert receivers and all(r == ("True", "45") for r in receivers), threads
    assert all(fifo == "False" for name, fifo, _ in threads if not RECEIVE_THREAD.fullmatch(name)), threads
    assert {name for name, _, _ in threads} & {"dds.shm.wdog", "dds.ev.0"}, threads
    for bad in (0, 100, 1.5, True):
        with pytest.raises(ValueError, match="priority"):
            real_time_receive_threads(bad)


def test_the_packaged_graph_config_orders_the_critical_chain_first():
    nice = load_graph_config().niceness
    assert nice.plant <= nice.controller < nice.estimator <= nice.recorder <= nice.sequencer
    with pytest.raises(ConfigError, match="niceness.plant = -30: must be >= -20"):
        load_graph_config(overrides={"niceness": {"plant": -30}})


def test_containers_group_nodes_into_processes_and_refuse_what_cannot_run():
    graph = load_graph_config()
    assert graph.processes() == [(name,) for name in NODE_NAMES]       # default: a process per node
    split = load_graph_config(overrides={"containers": [["recorder", "controller", "estimator"]]})
    processes = split.processes()
    assert sorted(n for members in processes for n in members) == sorted(NODE_NAMES)   # each once
    # members in the urgency order of graph.yaml, whatever order the YAML lists them in
    assert ("controller", "estimator", "recorder") in processes
    assert split.niceness_of(("controller", "estimator", "recorder")) == graph.niceness.controller
    whole = graph.composed().processes()
    assert whole == [NODE_NAMES]
    for layout in LAYOUTS:                       # every named layout runs every node exactly once
        members = [n for process in graph.with_layout(layout).processes() for n in process]
        assert sorted(members) == sorted(NODE_NAMES), layout
    with pytest.raises(ValueError, match="layout 'fastest': must be one of separate"):
        graph.with_layout("fastest")
    for containers, message in (([["plant", "pilot"]], "'pilot' is not a node of the graph"),
                                ([["plant"], ["plant", "controller"]], "'plant' is in two containers"),
                                ([[]], r"containers\[0\]: empty")):
        with pytest.raises(ValueError, match=message):
            load_graph_config(overrides={"containers": containers})
