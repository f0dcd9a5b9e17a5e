"""The five ROS packages are installed where a Jazzy ``ros2 run PACKAGE EXECUTABLE`` finds them.

Checks the layout of the non-editable install that scripts/bootstrap performs (ament index
marker, share/<pkg>/package.xml, lib/<pkg>/<exe> executables, console scripts) through
ament_index_python, the library ``ros2 run`` itself uses, and runs one executable that way.
"""
import os
import subprocess
import sys
from pathlib import Path
from xml.etree import ElementTree

import pytest

ament = pytest.importorskip("ament_index_python.packages")
from rps3_msgs_py import contract as c  # noqa: E402

# the nodes' packages and the contract's, which has no executable
PACKAGES = sorted({spec.package for spec in c.GRAPH_NODES} | {"rps3_msgs_py"})


@pytest.fixture(autouse=True)
def ament_prefix(monkeypatch):
    paths = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in paths:
        monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join([sys.prefix] + paths))


def test_the_graph_is_five_packages():
    assert PACKAGES == ["rps3_controller", "rps3_graph", "rps3_identification", "rps3_msgs_py", "rps3_plant"]


@pytest.mark.parametrize("package", PACKAGES)
def test_package_is_indexed_with_its_manifest(package):
    prefix = Path(ament.get_package_prefix(package))
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / package).is_file()
    share = Path(ament.get_package_share_directory(package))
    manifest = ElementTree.parse(share / "package.xml").getroot()
    assert manifest.findtext("name") == package
    assert manifest.find("export/build_type").text == "ament_python"


@pytest.mark.parametrize("spec", c.GRAPH_NODES + (c.CONTAINER,), ids=lambda s: f"{s.package}/{s.executable}")
def test_every_node_has_a_ros2_run_executable_and_a_console_script(spec):
    prefix = Path(ament.get_package_prefix(spec.package))
    exe = prefix / "lib" / spec.package / spec.executable
    assert exe.is_file() and os.access(exe, os.X_OK), exe
    assert spec.module in exe.read_text()
    console = Path(sys.prefix) / "bin" / f"rps3-{spec.executable}"
    assert console.is_file() and os.access(console, os.X_OK), console
    module = __import__(spec.module, fromlist=["_"])
    if isinstance(spec, c.NodeSpec):           # what a container builds by name
        import rclpy.node
        assert issubclass(getattr(module, spec.node_class), rclpy.node.Node)


def _container(tmp_path, *args):
    exe = Path(ament.get_package_prefix("rps3_graph")) / "lib" / "rps3_graph" / "container"
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.run([str(exe), *args], env=env, capture_output=True, text=True, timeout=60)


def test_container_refuses_an_unknown_node_by_name(tmp_path):
    done = _container(tmp_path, "--nodes", "plant,pilot", "--ros-args")
    assert done.returncode == 2
    assert "'pilot': not a node of the graph" in done.stderr and "recorder" in done.stderr


def test_container_builds_its_nodes_with_the_process_ros_arguments(tmp_path):
    """The container hands its --ros-args to its nodes and ends with a node's own start-up error:
    here the recorder's, which refuses a missing bag_path by name (the sequencer beside it starts)."""
    done = _container(tmp_path, "--nodes", "sequencer,recorder", "--ros-args")
    assert done.returncode == 1
    assert "parameter bag_path: required" in done.stdout + done.stderr


def test_ros2_run_style_launch_reaches_the_node(tmp_path):
    """lib/rps3_graph/recorder runs the node, which refuses a missing bag_path by name."""
    exe = Path(ament.get_package_prefix("rps3_graph")) / "lib" / "rps3_graph" / "recorder"
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    done = subprocess.run([str(exe), "--ros-args"], env=env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 1
    assert "parameter bag_path: required" in done.stdout + done.stderr
