"""A node asked to stop (SIGINT, SIGTERM) finishes the callback it is in, closes and exits 0.

The recorder once took a SIGINT in the middle of writing a message; close() then wrote the half
record into the bag. rps3_msgs_py.ros.run must stop a node only between callbacks.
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
    from rps3_msgs_py import ros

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

    sys.exit(ros.run(SlowNode))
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
