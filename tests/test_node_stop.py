"""How a node process ends (rps3_graph.process.run_nodes, one node or a container of several).

Asked to stop (SIGINT, SIGTERM), a node finishes the callback it is in, closes and exits 0: the
recorder once took a SIGINT in the middle of writing a message, and close() then wrote the half
record into the bag. In a container, a node done with code 0 leaves the others running; one done
with another code ends the process with it, every node closed (as its own process would exit).
"""
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from graph_waits import wait_until

NODE = textwrap.dedent("""
    import sys, time
    import rclpy.node, rclpy.task
    from rps3_graph.process import run_node, run_nodes

    class SlowNode(rclpy.node.Node):
        def __init__(self):
            super().__init__("slow_callback_test_node")
            self.done = rclpy.task.Future()
            self.create_timer(0.05, self.work)

        def work(self):
            print("callback started", flush=True)
            time.sleep(1.5)          # the signal lands here
            print("callback finished", flush=True)

        def close(self):
            print("closed", flush=True)

    sys.exit(run_node(SlowNode))
""")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_lands_between_callbacks(tmp_path, sig):
    log = tmp_path / "node.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-c", NODE], stdout=out, stderr=subprocess.STDOUT,
                                env=dict(os.environ))
    try:
        wait_until(lambda: "callback started" in log.read_text(), 30.0, "node's first callback")
        time.sleep(0.2)
        proc.send_signal(sig)
        code = proc.wait(timeout=20.0)
    finally:
        proc.kill()
    text = log.read_text()
    assert code == 0, text
    assert "KeyboardInterrupt" not in text, text
    lines = text.splitlines()
    # the interrupted callback ran to its end, and close() came after it
    assert lines.index("callback finished") < lines.index("closed"), text


SEVERAL = textwrap.dedent("""
    import sys
    import rclpy.node, rclpy.task
    from rps3_graph.process import run_node, run_nodes

    class TimedNode(rclpy.node.Node):
        def __init__(self, name, finish_after, code):
            super().__init__(name)
            self.done = rclpy.task.Future()
            self.ticks = 0
            self.create_timer(0.05, lambda: self.tick(finish_after, code))

        def tick(self, finish_after, code):
            self.ticks += 1
            if self.ticks == 1:
                print(self.get_name(), "running", flush=True)
            if finish_after and self.ticks == finish_after and not self.done.done():
                self.done.set_result(code)

        def close(self):
            print(self.get_name(), "closed after", self.ticks, "ticks", flush=True)

    code = int(sys.argv[1])
    sys.exit(run_nodes([lambda: TimedNode("finishes_test_node", 4, code),
                            lambda: TimedNode("goes_on_test_node", 0, 0)]))
""")


def _several(tmp_path, code: int):
    log = tmp_path / "container.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-c", SEVERAL, str(code)], stdout=out,
                                stderr=subprocess.STDOUT, env=dict(os.environ))
    return proc, log


def _closed_ticks(text: str, name: str) -> int:
    line = next(l for l in text.splitlines() if l.startswith(f"{name} closed after"))
    return int(line.split()[3])


def test_a_node_done_with_code_0_leaves_the_others_of_its_process_running(tmp_path):
    proc, log = _several(tmp_path, 0)
    try:
        wait_until(lambda: "finishes_test_node closed" in log.read_text(), 30.0, "the first node's end")
        time.sleep(0.5)
        assert proc.poll() is None, log.read_text()          # the other node goes on
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=20.0)
    finally:
        proc.kill()
    text = log.read_text()
    assert code == 0, text
    assert _closed_ticks(text, "finishes_test_node") == 4
    # it ticked on after its neighbour was closed: ~0.5 s at 20 Hz
    assert _closed_ticks(text, "goes_on_test_node") >= 4 + 5, text


def test_a_node_done_with_another_code_ends_its_process_with_that_code(tmp_path):
    proc, log = _several(tmp_path, 3)
    try:
        code = proc.wait(timeout=30.0)
    finally:
        proc.kill()
    text = log.read_text()
    assert code == 3, text
    assert _closed_ticks(text, "finishes_test_node") == 4
    assert "goes_on_test_node closed" in text, text            # closed with it, not left half-done


GC_NODE = textwrap.dedent("""
    import gc, sys
    import numpy, scipy.linalg, rclpy.node, rclpy.task
    from rps3_graph.process import run_node, run_nodes

    class GcNode(rclpy.node.Node):
        def __init__(self):
            super().__init__("gc_test_node")
            print("oldest generation at start-up:", len(gc.get_objects(generation=2)), flush=True)
            self.done = rclpy.task.Future()
            self.create_timer(0.05, self.report)

        def report(self):
            print("oldest generation spinning:", len(gc.get_objects(generation=2)),
                  "frozen:", gc.get_freeze_count(), flush=True)
            self.done.set_result(0)

        def close(self):
            pass

    sys.exit(run_node(GcNode))
""")


def test_what_exists_at_start_up_is_out_of_the_collectors_reach_once_the_nodes_spin():
    """A full collection walks the oldest generation; on this VM one over the 100k+ objects of a
    node's imports took 60-330 ms and, on the real-time graph, stalled a controller past the
    plant's 20 ms watchdog. Once run_nodes spins, they are frozen (gc.freeze): the oldest
    generation a later collection would walk holds only what was made since."""
    done = subprocess.run([sys.executable, "-c", GC_NODE], capture_output=True, text=True, timeout=120,
                          env=dict(os.environ))
    assert done.returncode == 0, done.stdout + done.stderr
    numbers = {line.split(":")[0]: line.split(":")[1:] for line in done.stdout.splitlines() if ":" in line}
    at_start = int(numbers["oldest generation at start-up"][0])
    spinning, frozen = int(numbers["oldest generation spinning"][0].split()[0]), int(numbers["oldest generation spinning"][1])
    assert at_start > 20_000, done.stdout          # imports alone make tens of thousands
    assert frozen >= at_start and spinning < at_start / 20, done.stdout
