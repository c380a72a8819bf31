"""The plant node in-process: lockstep and realtime runs, parameters, refused commands."""
import contextlib
import math
import threading
import time

import pytest
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from exo_common.cdr import decode_joint_state
from exo_common.ros import CLOCK_QOS, COMMAND_QOS, REFERENCE_QOS, STATE_QOS, StartRefused, StopNode
from exo_plant.node import PlantNode
from exo_trajectory.messages import reference_message
from exo_trajectory.profiles import CgaPaper
from tests.rosutil import (
    DT_NS,
    call_trigger,
    collect,
    diagnostics,
    raw_state,
    stamp_ns,
    state_message,
)

pytestmark = pytest.mark.ros

PROFILE = CgaPaper()


def _lockstep_plant(graph, **parameters):
    """A lockstep plant started at rest at (0.3, -0.2), a tester, the raw /joint_states it
    receives and its /joint_command publisher."""
    overrides = {"initial_state": "explicit", "initial_position": [0.3, -0.2],
                 "duration": 0.01, **parameters}
    plant = graph.add(PlantNode(context=graph.context, parameter_overrides=[
        Parameter(name, value=value) for name, value in overrides.items()]))
    test = graph.node("tester")
    states = collect(test, JointState, "/joint_states", STATE_QOS, raw=True)
    commands = test.create_publisher(JointState, "/joint_command", COMMAND_QOS)
    assert call_trigger(graph, test, "/exo_plant/start").success
    assert graph.spin_until(lambda: len(states) == 1)
    if not plant.forward_effort:  # which listens on its effort topic instead
        graph.spin_until(lambda: commands.get_subscription_count() > 0)
    return plant, test, states, commands


def test_the_plant_model_cannot_be_changed_while_it_runs(graph):
    plant = graph.add(PlantNode(context=graph.context))
    (result,) = plant.set_parameters([Parameter("model.m1", value=20.0)])
    assert not result.successful
    assert plant.get_parameter("model.m1").value == plant.sim.model.params.m1 == 8.0


def test_descriptors_carry_the_range_and_an_open_bound_is_refused_with_a_reason(graph):
    plant = graph.add(PlantNode(context=graph.context))
    (bounds,) = plant.describe_parameter("command_timeout").floating_point_range
    assert (bounds.from_value, bounds.to_value) == (0.0, 10.0)
    (above, at_open_bound) = plant.set_parameters([Parameter("command_timeout", value=11.0),
                                                   Parameter("command_timeout", value=0.0)])
    assert not above.successful and not at_open_bound.successful
    assert "command_timeout" in at_open_bound.reason and "> 0" in at_open_bound.reason
    assert plant.watchdog.timeout == 0.02


def test_a_new_command_timeout_reaches_the_watchdog(graph):
    plant = graph.add(PlantNode(context=graph.context))
    (result,) = plant.set_parameters([Parameter("command_timeout", value=0.005)])
    assert result.successful and plant.watchdog.timeout == 0.005


def test_a_wrongly_typed_override_refuses_the_start(graph):
    with pytest.raises(StartRefused, match="dt"):
        PlantNode(context=graph.context, parameter_overrides=[Parameter("dt", value=1)])


def test_plant_lockstep_advances_one_sample_per_command(graph):
    plant, test, states, commands = _lockstep_plant(graph)
    sec, nanosec, names, position, velocity, effort = decode_joint_state(states[0])
    assert (sec, nanosec, names, position, effort) == (0, 0, ["hip", "knee"], (0.3, -0.2),
                                                       (0.0, 0.0))
    commands.publish(state_message(5, (0.0, 0.0), (9.0, 9.0)))  # not the sample it waits for
    # while waiting, the plant publishes sample 0 again every resend_period (0.2 s)
    assert graph.spin_until(lambda: len(states) >= 3, timeout=1.0)
    assert {stamp_ns(data) for data in states} == {0}
    commands.publish(state_message(0, (0.0, 0.0), (3.0, -1.0)))
    assert graph.spin_until(lambda: stamp_ns(states[-1]) == DT_NS)
    _, _, _, _, _, effort = decode_joint_state(states[-1])
    assert effort == (3.0, -1.0) and plant.sim.k == 1


def test_the_plant_publishes_the_measurement_and_the_applied_torque_and_resends_them(graph):
    """With encoders and an actuator: /joint_states carries the measured state and the
    actuator's output, and a resent sample is the same measurement, not a new draw."""
    plant, test, states, commands = _lockstep_plant(graph, **{
        "encoder.counts_per_revolution": 16384, "encoder.noise": [0.01, 0.01],
        "actuator.bandwidth": [50.0, 50.0]})
    assert graph.spin_until(lambda: len(states) >= 2, timeout=1.0)  # a resend of sample 0
    assert states[0] == states[1]
    _, _, _, position, velocity, _ = decode_joint_state(states[0])
    assert position == plant.sim.measured[:2] != (0.3, -0.2) and velocity == (0.0, 0.0)
    commands.publish(state_message(0, (0.0, 0.0), (3.0, -1.0)))
    assert graph.spin_until(lambda: stamp_ns(states[-1]) == DT_NS)
    _, _, _, position, velocity, effort = decode_joint_state(states[-1])
    lag = math.exp(-50.0 * 0.001)
    assert effort == pytest.approx(((1 - lag) * 3.0, (1 - lag) * -1.0), rel=1e-12)
    assert (position, velocity) == (plant.sim.measured[:2], plant.sim.measured[2:])


def test_a_lockstep_hold_stops_before_the_sample_until_resumed(graph):
    plant, test, states, commands = _lockstep_plant(graph, **{"lockstep.hold_at": 0.002})
    clocks = collect(test, Clock, "/clock", CLOCK_QOS)
    for k in range(2):
        commands.publish(state_message(k, (0.0, 0.0), (1.0, 1.0)))
        assert graph.spin_until(lambda k=k: plant.sim.k == k + 1)
    assert graph.spin_until(lambda: any(c.clock.nanosec == 2 * DT_NS for c in clocks))
    assert not graph.spin_until(lambda: stamp_ns(states[-1]) == 2 * DT_NS, timeout=0.5)
    assert call_trigger(graph, test, "/exo_plant/resume").success
    assert graph.spin_until(lambda: stamp_ns(states[-1]) == 2 * DT_NS)
    assert not call_trigger(graph, test, "/exo_plant/resume").success  # not holding now


def test_plant_starts_on_the_first_reference_sample(graph):
    plant = graph.add(PlantNode(context=graph.context))
    test = graph.node("tester")
    reference = test.create_publisher(JointTrajectory, "/exo/reference", REFERENCE_QOS)
    reply = call_trigger(graph, test, "/exo_plant/start")
    assert not reply.success and "reference" in reply.message
    reference.publish(reference_message(PROFILE, 0, 5, 0.001, DT_NS))
    assert graph.spin_until(lambda: plant.start_point is not None)
    first = PROFILE.sample(0.0)
    assert plant.start_point == ((first[0], first[3]), (0.0, 0.0))


def test_the_plant_refuses_bad_commands_and_is_not_moved_by_them(graph):
    plant, test, states, commands = _lockstep_plant(graph, initial_position=[0.0, 0.0])
    for data in (raw_state(0, effort=(math.nan, 0.0)), raw_state(0, effort=(1.0, 2.0, 3.0)),
                 raw_state(0, names=("a", "b")), raw_state(4, effort=(5.0, 5.0))):
        commands.publish(data)
    assert graph.spin_until(lambda: plant.guard.refused_total == 4)
    assert plant.sim.k == 0 and plant.rules.applied == (0.0, 0.0)
    assert plant.guard.refused["stamp_ahead"] == 1 and plant.guard.refused["non_finite"] == 1


def test_lockstep_ends_with_a_clear_error_when_no_command_comes(graph):
    graph.add(PlantNode(context=graph.context, parameter_overrides=[
        Parameter("initial_state", value="explicit"),
        Parameter("lockstep.command_timeout", value=0.3)]))
    test = graph.node("tester")
    assert call_trigger(graph, test, "/exo_plant/start").success
    with pytest.raises(StopNode, match="no /joint_command for sample 0"):
        graph.spin_until(lambda: False, timeout=3.0)


@contextlib.contextmanager
def _realtime_plant(graph, **parameters):
    """A realtime plant whose 1 kHz loop runs in a thread of its own, and a tester node;
    the context is shut down (ending the loop) before anything is destroyed."""
    overrides = {"mode": "realtime", "initial_state": "explicit", "duration": 5.0,
                 **parameters}
    plant = graph.add(PlantNode(context=graph.context, parameter_overrides=[
        Parameter(name, value=value) for name, value in overrides.items()]),
        serve_hot_path=False)
    failures = []

    def tick():
        try:
            plant.hot_path.spin()
        except Exception as err:  # a failed tick ends the loop: the test fails on it
            failures.append(err)

    ticking = threading.Thread(target=tick, daemon=True)
    ticking.start()
    try:
        yield plant, graph.node("tester")
    finally:
        graph.context.try_shutdown()
        ticking.join(timeout=2.0)
    assert not ticking.is_alive()
    # torque off and restored are logged without a failing tick (rclpy refuses a second
    # severity at one call site: such a tick integrated a sample it never published)
    assert failures == []


def test_the_realtime_watchdog_cuts_the_torque_without_fresh_commands(graph):
    with _realtime_plant(graph) as (plant, test):
        commands = test.create_publisher(JointState, "/joint_command", COMMAND_QOS)
        assert call_trigger(graph, test, "/exo_plant/start").success
        graph.spin_until(lambda: commands.get_subscription_count() > 0)
        # a command for the current sample, then silence
        commands.publish(state_message(plant.sim.k, (0.0, 0.0), (7.0, -3.0)))
        assert graph.spin_until(lambda: plant.rules.applied == (7.0, -3.0), timeout=2.0)
        assert graph.spin_until(lambda: plant.timing.watchdog_ticks > 50, timeout=3.0)
        assert plant.rules.applied == (0.0, 0.0)  # safe torque off
        assert plant.sim.k > 70  # the plant kept its schedule


def test_after_a_stall_the_realtime_plant_catches_up_with_wall_time(graph):
    with _realtime_plant(graph) as (plant, test):
        assert call_trigger(graph, test, "/exo_plant/start").success
        assert graph.spin_until(lambda: plant.sim.k > 50, timeout=2.0)
        with plant.lock:  # the plant's thread cannot tick for 200 ms
            time.sleep(0.2)
            stalled_at = plant.sim.k
        assert graph.spin_until(lambda: plant.sim.k > stalled_at + 150, timeout=1.0)
        with plant.lock:  # sample time is back with wall time
            behind = plant.rules.schedule.due(time.perf_counter()) - plant.sim.k
        # without the catch-up it stays about 200 behind; on a loaded machine the plant's
        # thread may simply not have run for the last few periods
        assert behind <= 50
    # the stalled samples were integrated late, not skipped (a timer that skips missed
    # periods would leave sample time about 200 samples behind wall time for good)
    assert plant.timing.summary("realtime", 0.001)["catch_up_ticks"] >= 150


def test_the_watchdog_releases_on_a_fresh_command_and_catches_a_lagging_one(graph):
    with _realtime_plant(graph) as (plant, test):
        commands = test.create_publisher(JointState, "/joint_command", COMMAND_QOS)
        assert call_trigger(graph, test, "/exo_plant/start").success
        graph.spin_until(lambda: commands.get_subscription_count() > 0)
        assert graph.spin_until(lambda: plant.timing.watchdog_ticks > 30, timeout=3.0)
        fresh = plant.sim.k
        commands.publish(state_message(fresh, (0.0, 0.0), (4.0, 1.0)))  # fresh: released
        assert graph.spin_until(lambda: plant.rules.applied == (4.0, 1.0), timeout=2.0)
        assert graph.spin_until(lambda: plant.sim.k > fresh + 60, timeout=2.0)
        # a lagging controller: newer than the last command, but answering a sample >20 ms
        # old
        commands.publish(state_message(fresh + 1, (0.0, 0.0), (9.0, 9.0)))
        assert graph.spin_until(lambda: plant.rules.latest_index == fresh + 1, timeout=2.0)
        ticks = plant.timing.watchdog_ticks
        assert graph.spin_until(lambda: plant.timing.watchdog_ticks > ticks + 10, timeout=2.0)
        assert plant.rules.applied == (0.0, 0.0)  # never the 9 N m meant for a state long gone


FORWARD_EFFORT = {"command_interface": "forward_effort"}


def _effort_command(data, stamp_ns=None):
    """A std_msgs/Float64MultiArray as rclpy builds it; stamped in the layout as
    exo_controller stamps it, or with no layout (as ros2 topic pub sends it)."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    msg = Float64MultiArray(data=list(data))
    if stamp_ns is not None:
        msg.layout.dim = [MultiArrayDimension(label="hip,knee", size=2, stride=2),
                          MultiArrayDimension(label=f"stamp_ns={stamp_ns}", size=1, stride=1)]
    return msg


def _effort_publisher(graph, test, topic="/effort_controller/commands"):
    """A publisher with rclcpp's SystemDefaultsQoS (reliable, volatile, depth 10), what a
    ros2_control user's tools publish with; once the plant subscribes to it."""
    from std_msgs.msg import Float64MultiArray

    publisher = test.create_publisher(Float64MultiArray, topic, 10)
    assert graph.spin_until(lambda: publisher.get_subscription_count() > 0)
    return publisher


def test_forward_effort_lockstep_advances_on_stamped_arrays_and_refuses_the_rest(graph):
    plant, test, states, joint_commands = _lockstep_plant(graph, **FORWARD_EFFORT)
    efforts = _effort_publisher(graph, test)
    assert joint_commands.get_subscription_count() == 0  # it listens on the effort topic only
    for msg in (_effort_command((9.0, 9.0)),                     # no stamp: what does it answer?
                _effort_command((9.0, 9.0, 9.0), stamp_ns=0),    # not one value per joint
                _effort_command((math.inf, 9.0), stamp_ns=0),
                _effort_command((9.0, 9.0), stamp_ns=5 * DT_NS)):  # ahead
        efforts.publish(msg)
    assert graph.spin_until(lambda: plant.guard.refused_total == 4)
    assert plant.sim.k == 0 and plant.rules.applied == (0.0, 0.0)
    assert {reason: n for reason, n in plant.guard.refused.items() if n} == dict.fromkeys(
        ("stamp_missing", "wrong_size", "non_finite", "stamp_ahead"), 1)
    efforts.publish(_effort_command((3.0, -1.0), stamp_ns=0))
    assert graph.spin_until(lambda: stamp_ns(states[-1]) == DT_NS)
    assert decode_joint_state(states[-1])[-1] == (3.0, -1.0) and plant.sim.k == 1


def test_forward_effort_listens_on_the_topic_it_is_given(graph):
    plant, test, states, _ = _lockstep_plant(graph, **FORWARD_EFFORT,
                                             **{"forward_effort.topic": "/leg/commands"})
    efforts = _effort_publisher(graph, test, "/leg/commands")
    efforts.publish(_effort_command((2.0, 1.0), stamp_ns=0))
    assert graph.spin_until(lambda: plant.sim.k == 1)


def test_a_forward_effort_topic_that_is_no_topic_name_refuses_the_start_naming_it(graph):
    with pytest.raises(StartRefused, match="forward_effort.topic"):
        PlantNode(context=graph.context, parameter_overrides=[
            Parameter("forward_effort.topic", value="effort commands")])


def test_in_realtime_an_unstamped_effort_array_is_applied_on_arrival_under_the_watchdog(graph):
    """As a robot's JointGroupEffortController takes it: the newest wins; silence cuts it."""
    # a command_timeout the test thread's polling cannot miss on a loaded machine
    with _realtime_plant(graph, **FORWARD_EFFORT, command_timeout=0.5) as (plant, test):
        efforts = _effort_publisher(graph, test)
        assert call_trigger(graph, test, "/exo_plant/start").success
        efforts.publish(_effort_command((7.0, -3.0)))
        efforts.publish(_effort_command((6.0, -2.0)))  # within one tick: still the newest
        assert graph.spin_until(lambda: plant.rules.applied == (6.0, -2.0), timeout=2.0)
        assert graph.spin_until(lambda: plant.timing.watchdog_ticks > 50, timeout=3.0)
        assert plant.rules.applied == (0.0, 0.0)  # safe torque off
        assert plant.guard.refused_total == 0


def _torque_reports(test):
    return diagnostics(test, "exo_plant: torque")


def test_the_safe_stop_publishes_a_zero_torque_sample_after_the_last_and_its_reason(graph):
    plant, test, states, commands = _lockstep_plant(graph, duration=1.0)
    reports = _torque_reports(test)
    for k in range(3):
        commands.publish(state_message(k, (0.0, 0.0), (5.0, -2.0)))
        assert graph.spin_until(lambda k=k: stamp_ns(states[-1]) == (k + 1) * DT_NS)
    plant.safe_stop("SIGINT")
    assert graph.spin_until(lambda: stamp_ns(states[-1]) == 4 * DT_NS and reports)
    *_, effort = decode_joint_state(states[-1])
    assert decode_joint_state(states[-2])[-1] == (5.0, -2.0) and effort == (0.0, 0.0)
    assert reports[0].message == "safe torque off: SIGINT"
    assert reports[0].level == reports[0].ERROR
    assert not plant.rules.running  # a command now moves nothing
    commands.publish(state_message(4, (0.0, 0.0), (5.0, -2.0)))
    assert not graph.spin_until(lambda: len(states) > 5, timeout=0.3)


def test_after_the_run_the_safe_stop_gives_the_end_of_the_run_as_its_reason(graph):
    plant, test, states, commands = _lockstep_plant(graph)  # 10 samples
    reports = _torque_reports(test)
    for k in range(10):
        commands.publish(state_message(k, (0.0, 0.0), (5.0, -2.0)))
    assert graph.spin_until(lambda: plant.rules.finished and stamp_ns(states[-1]) == 9 * DT_NS)
    assert plant.sim.k == 9  # the run's last sample; nothing integrated after it
    plant.safe_stop("SIGINT")
    assert graph.spin_until(lambda: stamp_ns(states[-1]) == 10 * DT_NS and reports)
    assert decode_joint_state(states[-1])[-1] == (0.0, 0.0)
    assert reports[0].message == "safe torque off: end of the run"
    assert reports[0].level == reports[0].OK


def test_a_plant_that_never_started_reports_its_safe_stop_without_a_sample(graph):
    plant = graph.add(PlantNode(context=graph.context))
    test = graph.node("tester")
    states = collect(test, JointState, "/joint_states", STATE_QOS, raw=True)
    reports = _torque_reports(test)
    graph.spin_until(lambda: plant.diagnostics_pub.get_subscription_count() > 0)
    plant.safe_stop("SIGTERM")
    assert graph.spin_until(lambda: reports)
    assert reports[0].message == "safe torque off: SIGTERM; the run had not started"
    assert states == []
