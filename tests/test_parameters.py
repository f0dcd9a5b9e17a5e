"""Every gain and limit of control.yaml, estimation.yaml, pid.yaml and safety.yaml is a declared
ROS parameter of every node (``control.arc.robust_h2``): described with its unit and range, set
from the command line or a ROS ``--params-file``, validated on set by the config schema, and what
the node's core is then built from. In process (nothing spun)."""
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.parameter import Parameter  # noqa: E402

from rps3.config.control import load_control_config  # noqa: E402
from rps3.config.schema import parameters_of  # noqa: E402


@pytest.fixture
def controller_with():
    nodes = []

    def start(*args):
        rclpy.init(args=["--ros-args", *args])
        from rps3_controller.controller_node import ControllerNode
        nodes.append(ControllerNode())
        return nodes[-1]
    yield start
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown()


def test_every_control_field_is_a_described_parameter_with_its_yaml_default(controller_with):
    node = controller_with()
    packaged = load_control_config()
    for name, value, meta in parameters_of(packaged):
        full = f"control.{name}"
        assert node.has_parameter(full), full
        got = node.get_parameter(full).value
        assert (list(got) if isinstance(value, tuple) else got) == (list(value) if isinstance(value, tuple) else value)
    [descriptor] = node.describe_parameters(["control.arc.robust_h2"])
    assert "H_2" in descriptor.description and ">= 0.0" in descriptor.additional_constraints
    [descriptor] = node.describe_parameters(["safety.watchdog.command_timeout"])
    assert "[s]" in descriptor.description


def test_a_gain_given_on_the_command_line_is_what_the_controller_uses(controller_with):
    node = controller_with("-p", "control.arc.robust_h2:=70.0", "-p", "pid.proportional:=25.0")
    assert node.settings.control.arc.robust_h2 == 70.0
    assert node.settings.pid.proportional == 25.0


def test_a_ros_params_file_sets_gains(controller_with, tmp_path):
    params = tmp_path / "gains.yaml"
    params.write_text("controller:\n  ros__parameters:\n    control.arc.gamma1: [12.5, 13.0, 14.0]\n"
                      "    safety.watchdog.command_timeout: 0.03\n")
    node = controller_with("--params-file", str(params))
    assert node.settings.control.arc.gamma1 == (12.5, 13.0, 14.0)
    assert node.safety.watchdog.command_timeout == 0.03


def test_a_set_outside_the_schema_is_refused_naming_the_field_and_the_limit(controller_with):
    node = controller_with()
    [result] = node.set_parameters([Parameter("control.arc.robust_h2", value=-1.0)])
    assert not result.successful
    assert "control.arc.robust_h2" in result.reason and ">= 0" in result.reason, result.reason
    assert node.get_parameter("control.arc.robust_h2").value == load_control_config().arc.robust_h2
    [result] = node.set_parameters([Parameter("control.arc.robust_h2", value=90.0)])
    assert result.successful
    assert node.configuration["control"].arc.robust_h2 == 90.0     # the next episode's


def test_a_bad_value_at_start_up_stops_the_node_with_the_field_named():
    rclpy.init(args=["--ros-args", "-p", "estimation.identification.min_rows:=3"])
    try:
        from rps3_controller.controller_node import ControllerNode
        with pytest.raises(ValueError, match="estimation.identification.min_rows"):
            ControllerNode()
    finally:
        rclpy.try_shutdown()
