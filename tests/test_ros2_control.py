"""config/ros2_control/controllers.yaml: the controller manager's file for a ros2_control
robot that exo_controller drives with command_interface: forward_effort."""
import yaml

from exo_common.commands import COMMAND_INTERFACE_SPECS
from exo_common.data import config_dir
from exo_common.params import default_of, period_spec
from exo_common.stamps import JOINTS


def _controllers():
    return yaml.safe_load((config_dir() / "ros2_control" / "controllers.yaml").read_text())


def test_the_controllers_file_names_the_broadcaster_and_the_effort_controller_at_1_khz():
    manager = _controllers()["controller_manager"]["ros__parameters"]
    assert manager["update_rate"] == round(1.0 / period_spec("").default) == 1000
    assert manager["joint_state_broadcaster"]["type"] == \
        "joint_state_broadcaster/JointStateBroadcaster"
    assert manager["effort_controller"]["type"] == \
        "effort_controllers/JointGroupEffortController"


def test_both_controllers_take_the_joints_hip_and_knee_in_exo_controllers_order():
    controllers = _controllers()
    for name in ("joint_state_broadcaster", "effort_controller"):
        assert controllers[name]["ros__parameters"]["joints"] == list(JOINTS) == ["hip", "knee"]
    assert controllers["joint_state_broadcaster"]["ros__parameters"]["interfaces"] == [
        "position", "velocity", "effort"]


def test_the_effort_controller_listens_where_forward_effort_publishes_by_default():
    """A JointGroupEffortController subscribes to ~/commands: /NAME/commands."""
    (name,) = [n for n, c in _controllers()["controller_manager"]["ros__parameters"].items()
               if isinstance(c, dict) and c["type"].startswith("effort_controllers/")]
    assert f"/{name}/commands" == default_of(COMMAND_INTERFACE_SPECS, "forward_effort.topic")
