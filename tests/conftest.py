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
