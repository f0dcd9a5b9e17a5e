"""Helpers for tests that run graph processes: poll a condition, failing with what did not
happen; run one node's process beside a test node that plays its peers."""
import contextlib
import os
import signal
import subprocess
import threading
import time


def wait_until(condition, timeout: float, what: str, poll: float = 0.05) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(poll)
    raise AssertionError(f"{what}: not within {timeout} s")


@contextlib.contextmanager
def node_beside_test(args: list[str], env: dict, log_path, test_node: str, make):
    """One graph node's process (output in ``log_path``) and, in this test process, an rclpy node
    ``test_node`` with ``make(node)`` built on it (the test's fake peers), spun by an
    EventsExecutor in a background thread. Yields (process, node, made); on exit the test node is
    shut down and the process stopped (SIGINT, then SIGKILL of its process group)."""
    import rclpy
    import rclpy.task
    from rclpy.experimental import EventsExecutor
    log = open(log_path, "w")
    proc = subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    rclpy.init()
    node = rclpy.create_node(test_node)
    made = make(node)
    executor = EventsExecutor()
    executor.add_node(node)
    stop = rclpy.task.Future()

    def spin():
        while not stop.done():
            executor.spin_until_future_complete(stop, timeout_sec=0.1)
    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        yield proc, node, made
    finally:
        stop.set_result(True)
        spinner.join(timeout=5)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
        log.close()
