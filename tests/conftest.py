"""Test-session isolation: every process the tests start keeps DDS on loopback in its own domain.

Set at import time so that subprocesses (graph tests) inherit it. The domain id is derived from
the process id so that two test runs on one machine do not see each other.
"""
import os
import tempfile

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="rps3-test-roslog-"))
