"""Test-session isolation: every process the tests start keeps DDS on loopback in its own domain.

Set at import time so that subprocesses (graph tests) inherit it. The domain id is derived from
the process id so that two test runs on one machine do not see each other, and stays in 1..100:
Fast DDS puts domain d's ports at 7400 + 250 d and up, and from d = 102 on they fall in Linux's
ephemeral port range (32768-60999), where any socket of the machine may take one first (the ROS 2
documentation's advice: 0..101). Domain 0, every ROS user's default, is left alone.
"""
import os
import tempfile

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="rps3-test-roslog-"))
# a node started without command_key_file makes its key under ROS_HOME (rps3.authentication):
# the tests' keys stay out of the user's ~/.ros
os.environ.setdefault("ROS_HOME", tempfile.mkdtemp(prefix="rps3-test-roshome-"))


import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _test_process_stays_time_shared():
    """A test that leaves the test process's main thread under SCHED_FIFO (a real-time loop run
    in process) would hand it to every process later tests start, each then real time whatever
    its node asks: such a test fails, and the thread goes back to time sharing."""
    yield
    if hasattr(os, "sched_getscheduler") and os.sched_getscheduler(0) != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        pytest.fail("the test left the test process's main thread under a real-time scheduling policy")
