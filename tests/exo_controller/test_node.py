"""The controller node in-process: commands, stamps, parameters, safety, refused input."""
import math

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from exo_common.cdr import decode_joint_state
from exo_common.ros import COMMAND_QOS, REFERENCE_QOS, STATE_QOS, StartRefused, StopNode
from exo_controller.adrc import AdrcController, ControllerConfig
from exo_controller.node import ControllerNode
from exo_trajectory.messages import reference_message
from exo_trajectory.profiles import CgaPaper
from tests.rosutil import DT_NS, collect, diagnostics, raw_state, stamp_ns, state_message

pytestmark = pytest.mark.ros

PROFILE = CgaPaper()


def _controller_rig(graph, **parameters):
    """A controller node, and a tester with /joint_states and /exo/reference publishers and
    the list of raw /joint_command messages it receives."""
    controller = graph.add(ControllerNode(context=graph.context, parameter_overrides=[
        Parameter(name, value=value) for name, value in parameters.items()]))
    test = graph.node("tester")
    states = test.create_publisher(JointState, "/joint_states", STATE_QOS)
    reference = test.create_publisher(JointTrajectory, "/exo/reference", REFERENCE_QOS)
    commands = collect(test, JointState, "/joint_command", COMMAND_QOS, raw=True)
    return controller, test, states, reference, commands


def test_controller_answers_each_sample_with_the_cores_torque(graph):
    controller, test, states, reference, commands = _controller_rig(graph)
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    core = AdrcController.from_config(ControllerConfig.from_params({}))
    expected = []
    for k in range(5):
        q = (0.4 + 0.01 * k, -0.1)
        assert graph.spin_until(lambda: states.get_subscription_count() > 0)
        states.publish(state_message(k, q))
        assert graph.spin_until(lambda k=k: len(commands) == k + 1), k
        # the sample says no torque was applied: the observer must take that, not its own
        expected.append(core.compute(*q, PROFILE.sample(k * 0.001), 0.001, (0.0, 0.0)))
    for k, data in enumerate(commands):
        sec, nanosec, names, _, _, effort = decode_joint_state(data)
        assert sec * 1_000_000_000 + nanosec == k * DT_NS
        assert names == ["hip", "knee"]
        assert effort == pytest.approx(expected[k], rel=1e-12)
    assert controller.controller.controller_type == "pd_adrc"


def test_controller_waits_for_the_reference_of_a_sample(graph):
    _, test, states, reference, commands = _controller_rig(graph)
    graph.spin_until(lambda: states.get_subscription_count() > 0)
    states.publish(state_message(0, (0.5, -0.1)))
    assert not graph.spin_until(lambda: commands, timeout=0.5)
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    assert graph.spin_until(lambda: commands)


def test_a_repeated_sample_is_answered_with_the_same_command(graph):
    _, test, states, reference, commands = _controller_rig(graph)
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    graph.spin_until(lambda: states.get_subscription_count() > 0)
    states.publish(state_message(0, (0.5, -0.1)))
    assert graph.spin_until(lambda: len(commands) == 1)
    states.publish(state_message(0, (0.9, 0.9)))  # the plant asks again: not computed again
    assert graph.spin_until(lambda: len(commands) == 2)
    assert commands[1] == commands[0]


def test_an_invalid_controller_type_is_refused_with_a_reason(graph):
    controller = graph.add(ControllerNode(context=graph.context))
    (result,) = controller.set_parameters([Parameter("controller_type", value="lqr")])
    assert not result.successful
    assert "controller_type" in result.reason
    assert "'pd_adrc', 'sm_adrc', 'st_adrc', 'computed_torque', 'pid'" in result.reason
    assert controller.get_parameter("controller_type").value == "pd_adrc"


@pytest.mark.parametrize("law", ["sm_adrc", "st_adrc", "computed_torque", "pid"])
def test_a_valid_controller_type_switches_at_the_next_sample_and_keeps_the_observers(graph,
                                                                                      law):
    controller, test, states, reference, commands = _controller_rig(graph)
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    core = AdrcController.from_config(ControllerConfig.from_params({}))  # the same, offline
    assert graph.spin_until(lambda: states.get_subscription_count() > 0)
    for k in range(3):
        q = (0.4 + 0.01 * k, -0.1)
        if k == 2:
            (result,) = controller.set_parameters([Parameter("controller_type", value=law)])
            assert result.successful
            assert controller.controller.controller_type == "pd_adrc"  # until the next sample
            core.switch(law)  # the observers go on, the torque blends into the new law's
        states.publish(state_message(k, q))
        assert graph.spin_until(lambda k=k: len(commands) == k + 1), k
        expected = core.compute(*q, PROFILE.sample(k * 0.001), 0.001, (0.0, 0.0))
        assert decode_joint_state(commands[k])[5] == pytest.approx(expected, rel=1e-12)
    assert controller.controller.controller_type == law


def test_a_switch_is_reported_with_its_time_and_the_torque_step_it_caused(graph):
    controller, test, states, reference, commands = _controller_rig(graph)
    reports = diagnostics(test, "exo_controller: controller_type")
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    graph.spin_until(lambda: states.get_subscription_count() > 0)
    states.publish(state_message(0, (0.4, -0.1)))
    assert graph.spin_until(lambda: len(commands) == 1)
    controller.set_parameters([Parameter("controller_type", value="sm_adrc")])
    states.publish(state_message(1, (0.41, -0.1)))
    assert graph.spin_until(lambda: len(commands) == 2 and reports)
    after = decode_joint_state(commands[1])[5]
    pd_alone = AdrcController.from_config(ControllerConfig.from_params({}))  # not switched
    for k, q in enumerate(((0.4, -0.1), (0.41, -0.1))):
        alone = pd_alone.compute(*q, PROFILE.sample(k * 0.001), 0.001, (0.0, 0.0))
    values = {kv.key: kv.value for kv in reports[0].values}
    assert values["controller_type"] == "sm_adrc" and float(values["time"]) == 0.001
    # the step the switch caused: the answer less what the old law alone would answer
    assert float(values["torque_step_hip"]) == after[0] - alone[0]
    assert float(values["torque_step_knee"]) == after[1] - alone[1]


def test_structural_parameters_are_read_only(graph):
    controller = graph.add(ControllerNode(context=graph.context))
    (result,) = controller.set_parameters([Parameter("b0_mode", value="scalar")])
    assert not result.successful
    descriptor = controller.describe_parameter("b0_mode")
    assert descriptor.read_only and "'scalar'" in descriptor.additional_constraints


def test_a_gain_out_of_range_is_refused_at_run_time(graph):
    controller = graph.add(ControllerNode(context=graph.context))
    before = controller.controller.gains.kp
    (result,) = controller.set_parameters([Parameter("pd.kp", value=[600.0, -5.0])])
    assert not result.successful and "pd.kp" in result.reason
    assert controller.controller.gains.kp == before


@pytest.mark.parametrize("name, value, field", [
    ("pid.ki", [1.0, 2.0], "pid_ki"), ("st.k2", [5.0, 6.0], "st_k2"),
    ("pd.feedforward", True, "pd_feedforward"), ("switch.blend_time", 0.0, "switch_blend_time")])
def test_a_laws_gain_is_retuned_by_name_at_run_time(graph, name, value, field):
    controller = graph.add(ControllerNode(context=graph.context))
    (result,) = controller.set_parameters([Parameter(name, value=value)])
    assert result.successful
    assert getattr(controller.controller.gains, field) == (
        tuple(value) if isinstance(value, list) else value)


def test_the_nominal_models_mismatch_is_read_only(graph):
    controller = graph.add(ControllerNode(context=graph.context))
    (result,) = controller.set_parameters([Parameter("nominal_mismatch.mass",
                                                     value=[30.0, 30.0])])
    assert not result.successful
    assert controller.controller.nominal.params.m1 == 8.0


def test_a_bad_parameter_override_refuses_the_start(graph):
    with pytest.raises(StartRefused, match="sm.switching"):
        ControllerNode(context=graph.context,
                       parameter_overrides=[Parameter("sm.switching", value="smooth")])


def test_bad_states_are_refused_counted_and_reported_by_the_controller(graph):
    controller, test, states, reference, commands = _controller_rig(graph)
    reports = diagnostics(test, "exo_controller: input")
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    graph.spin_until(lambda: states.get_subscription_count() > 0)
    for data in (raw_state(0, position=(math.nan, 0.0)), raw_state(0, names=("hip", "ankle")),
                 raw_state(0, effort=(1.0,)), b"\x00\x01\x00\x00junk"):
        states.publish(data)
    states.publish(raw_state(3))
    states.publish(raw_state(1))  # older than the last answered: refused
    assert graph.spin_until(lambda: controller.guard.refused_total == 5)
    assert controller.guard.refused == {"malformed": 1, "unknown_joints": 1, "wrong_size": 1,
                                        "non_finite": 1, "stamp_backwards": 1,
                                        "stamp_ahead": 0}
    assert graph.spin_until(lambda: commands)
    assert not graph.spin_until(lambda: len(commands) > 1, timeout=0.3)
    assert [stamp_ns(c) for c in commands] == [3 * DT_NS]  # nothing else was answered
    assert graph.spin_until(lambda: any(r.level == DiagnosticStatus.WARN for r in reports),
                            timeout=3.0)


def test_leaving_the_range_of_motion_latches_zero_torque_and_an_error(graph):
    controller, test, states, reference, commands = _controller_rig(
        graph, **{"limits.enforce": True})
    reports = diagnostics(test, "exo_controller: safety")
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    graph.spin_until(lambda: states.get_subscription_count() > 0)
    states.publish(raw_state(0))
    states.publish(raw_state(1, position=(0.5, 0.5)))   # knee beyond +5 deg
    states.publish(raw_state(2))                        # back in range: still latched
    assert graph.spin_until(lambda: len(commands) == 3)
    efforts = [decode_joint_state(c)[5] for c in commands]
    assert efforts[0] != (0.0, 0.0) and efforts[1:] == [(0.0, 0.0), (0.0, 0.0)]
    assert "knee" in controller.safety.fault
    assert graph.spin_until(lambda: any(r.level == DiagnosticStatus.ERROR for r in reports))


def test_a_non_finite_reference_is_refused_and_never_used(graph):
    controller, test, states, reference, commands = _controller_rig(graph)
    bad = reference_message(PROFILE, 0, 10, 0.001, DT_NS)
    bad.points[3].velocities = [math.nan, 0.0]
    reference.publish(bad)
    assert graph.spin_until(lambda: controller.references.refused == 1)
    graph.spin_until(lambda: states.get_subscription_count() > 0)
    states.publish(state_message(0, (0.5, -0.1)))
    assert not graph.spin_until(lambda: commands, timeout=0.3)  # no reference for sample 0


def test_a_diverging_observer_ends_the_node_naming_the_divergence(graph):
    # (the range-of-motion limits are not enforced by default: the state reaches the observer)
    _, _, states, reference, commands = _controller_rig(graph)
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    assert graph.spin_until(lambda: states.get_subscription_count() > 0)
    states.publish(state_message(0, (0.5, -0.1)))
    assert graph.spin_until(lambda: len(commands) == 1)
    states.publish(state_message(1, (1e306, -0.1)))  # finite; the observer overflows
    with pytest.raises(StopNode, match=r"sample 1 \(t = 0\.001 s\): DivergenceError: "):
        graph.spin_until(lambda: False, timeout=5.0)
    assert len(commands) == 1  # no command for the sample it could not compute


def test_forward_effort_answers_each_sample_on_the_effort_topic_in_joint_order(graph):
    """The same torques as on /joint_command, as a typed std_msgs/Float64MultiArray a
    JointGroupEffortController takes (data in joint order), the sample in the layout."""
    from std_msgs.msg import Float64MultiArray

    from exo_common.cdr import decode_effort_command

    plain = _controller_rig(graph)
    _, test, states, reference, joint_commands = _controller_rig(
        graph, command_interface="forward_effort")  # a second controller beside the first
    typed = collect(test, Float64MultiArray, "/effort_controller/commands", 10)
    raw = collect(test, Float64MultiArray, "/effort_controller/commands", COMMAND_QOS, raw=True)
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    for k in range(3):
        assert graph.spin_until(lambda: states.get_subscription_count() >= 2)
        states.publish(state_message(k, (0.4 + 0.01 * k, -0.1)))
        assert graph.spin_until(lambda k=k: len(typed) == len(raw) == k + 1
                                and len(plain[4]) == k + 1), k
    assert [decode_effort_command(data)[0] for data in raw] == [0, DT_NS, 2 * DT_NS]
    assert len(joint_commands) == 3  # the plain controller's: none from the effort one
    for msg, data in zip(typed, plain[4], strict=True):
        assert tuple(msg.data) == decode_joint_state(data)[-1]  # [hip, knee]
        assert msg.layout.data_offset == 0 and msg.layout.dim[0].label == "hip,knee"


def test_samples_without_velocities_get_speeds_from_positions_and_trip_the_speed_limit(graph):
    """A driver publishing positions only, its knee moving at 9 rad/s (limit 8): the node
    estimates the speed, the fault latches, and the samples are counted as estimated."""
    controller, test, states, reference, commands = _controller_rig(
        graph, **{"limits.enforce": True})
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    assert graph.spin_until(lambda: states.get_subscription_count() > 0)
    for k in range(3):
        msg = state_message(k, (0.4, -0.5 + 9.0 * k * 0.001))
        msg.velocity = []
        states.publish(msg)
        assert graph.spin_until(lambda k=k: len(commands) == k + 1), k
    assert "speed" in controller.safety.fault
    assert controller.speeds.estimated == 3


def test_a_refused_change_is_logged_reported_and_counted(graph):
    controller = graph.add(ControllerNode(context=graph.context,
                                          parameter_overrides=[Parameter("b0_mode",
                                                                         value="inertia")]))
    reports = diagnostics(graph.node("tester"), "exo_controller: parameters")
    assert graph.spin_until(lambda: controller.diagnostics_pub.get_subscription_count() > 0)
    (result,) = controller.set_parameters([Parameter("b0", value=[1.0, 2.0])])
    assert not result.successful and "b0_mode: inertia" in result.reason
    assert controller.refused_changes == 1 and "b0" in controller.last_refusal
    assert graph.spin_until(lambda: any("change refused: b0" in s.message for s in reports))
