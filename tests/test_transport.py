"""The graph's transport (rps3_msgs_py.contract.use_graph_transport): the processes of the graph
exchange their messages over UDP on loopback and open no Fast DDS shared-memory port, which a
SIGKILL would leave behind to stall and deafen their peers (docs/real-time.md, "Restarts and late
joiners"); a node process that ends leaves no shared-memory segment in /dev/shm."""
import os
import subprocess
import sys
import time
from pathlib import Path

from rps3.launcher import node_environment
from rps3_msgs_py import contract as c

SHM = Path("/dev/shm")

TALKER = r"""
import sys, time
import rclpy
from sensor_msgs.msg import JointState
from rps3_msgs_py import contract as c, ros
from rps3_graph.process import run_node
rclpy.init()
node = rclpy.create_node(sys.argv[1])
qos = ros.topic_qos(c.JOINT_STATES, "real_time")
if sys.argv[1] == "talker":
    pub = node.create_publisher(JointState, "transport_probe", qos)
    end = time.monotonic() + float(sys.argv[2])
    while time.monotonic() < end:
        pub.publish(JointState())
        time.sleep(0.002)
else:
    got = [0]
    node.create_subscription(JointState, "transport_probe", lambda _: got.__setitem__(0, got[0] + 1), qos)
    end = time.monotonic() + float(sys.argv[2])
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(got[0], flush=True)
"""

BRIEF_NODE = r"""
import rclpy.node, rclpy.task
from rps3_msgs_py import ros
from rps3_graph.process import run_node
class Brief(rclpy.node.Node):
    def __init__(self):
        super().__init__("brief")
        self.done = rclpy.task.Future()
        self.create_timer(0.5, lambda: self.done.done() or self.done.set_result(0))
    def close(self):
        pass
run_node(Brief)
"""


def _ports_of(domain: int) -> set[str]:
    """Fast DDS's shared-memory port files of a domain (their number is the port of the RTPS
    locator: 7400 + 250 x domain + offset)."""
    base = 7400 + 250 * domain
    return {p.name for p in SHM.glob("fastrtps_port*")
            if p.name[len("fastrtps_port"):].isdigit() and base <= int(p.name[len("fastrtps_port"):]) < base + 250}


def _environment(tmp_path, monkeypatch) -> dict:
    monkeypatch.delenv(c.PROFILES_FILE_VARIABLE, raising=False)
    env = node_environment(tmp_path, {"ROS_DOMAIN_ID": os.environ["ROS_DOMAIN_ID"]})
    assert env[c.PROFILES_FILE_VARIABLE] == str(c.TRANSPORT_PROFILE) and c.TRANSPORT_PROFILE.is_file()
    return env


def test_the_graphs_processes_talk_over_loopback_udp_without_shared_memory_ports(tmp_path, monkeypatch):
    env = _environment(tmp_path, monkeypatch)
    domain = int(env["ROS_DOMAIN_ID"])
    before = _ports_of(domain)
    listener = subprocess.Popen([sys.executable, "-c", TALKER, "listener", "8"], env=env, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    talker = subprocess.Popen([sys.executable, "-c", TALKER, "talker", "8"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    time.sleep(5.0)
    during = _ports_of(domain) - before
    out, err = listener.communicate(timeout=60)
    talker.communicate(timeout=60)
    assert listener.returncode == 0 and talker.returncode == 0, err
    assert int(out.split()[-1]) > 100, f"the listener got {out.strip()} messages over loopback UDP"
    assert not during, f"shared-memory ports opened by the graph's processes: {sorted(during)}"


def test_the_same_processes_on_fast_dds_defaults_do_open_shared_memory_ports(tmp_path, monkeypatch):
    """The check above can fail: without the graph's profile, the same pair opens its ports."""
    env = _environment(tmp_path, monkeypatch)
    plain = tmp_path / "plain.xml"
    plain.write_text('<?xml version="1.0" encoding="UTF-8" ?><profiles xmlns="http://www.eprosima.com/'
                     'XMLSchemas/fastRTPS_Profiles"><participant profile_name="plain" '
                     'is_default_profile="true"><rtps/></participant></profiles>')
    env[c.PROFILES_FILE_VARIABLE] = str(plain)
    domain = int(env["ROS_DOMAIN_ID"])
    before = _ports_of(domain)
    procs = [subprocess.Popen([sys.executable, "-c", TALKER, role, "6"], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL) for role in ("listener", "talker")]
    time.sleep(4.0)
    during = _ports_of(domain) - before
    for proc in procs:
        proc.wait(timeout=60)
    assert during, "Fast DDS's defaults opened no shared-memory port: the check above tells nothing"


def test_a_node_process_that_ends_leaves_no_shared_memory_segment(tmp_path, monkeypatch):
    """rps3_graph.process.run_nodes, the way every node process ends (the node's own ``done``)."""
    env = _environment(tmp_path, monkeypatch)
    before = {p.name for p in SHM.glob("fastrtps_*")}
    done = subprocess.run([sys.executable, "-c", BRIEF_NODE], env=env, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    left = {p.name for p in SHM.glob("fastrtps_*")} - before
    assert not left, f"a node process that ended left {sorted(left)} in /dev/shm"
