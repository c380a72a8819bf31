"""The four nodes in-process: topics, stamps, parameters, services."""
import contextlib
import json
import math

import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from exo_common.cdr import decode_joint_state
from exo_common.ros import COMMAND_QOS, REFERENCE_QOS, STATE_QOS, StartRefused
from exo_controller.adrc import AdrcController, ControllerConfig
from exo_controller.node import ControllerNode
from exo_metrics.accumulator import MetricsAccumulator
from exo_metrics.node import MetricsNode
from exo_plant.node import PlantNode
from exo_trajectory.buffer import reference_samples
from exo_trajectory.messages import reference_message
from exo_trajectory.node import TrajectoryNode
from exo_trajectory.profiles import CgaPaper
from tests.rosutil import Graph

pytestmark = pytest.mark.ros

DT_NS = 1_000_000
PROFILE = CgaPaper()


@pytest.fixture
def graph():
    g = Graph()
    yield g
    g.close()


def _state(index, q, effort=(0.0, 0.0)):
    msg = JointState(name=["hip", "knee"], position=list(q), velocity=[0.0, 0.0],
                     effort=list(effort))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(index * DT_NS, 1_000_000_000)
    return msg


def _call(graph, node, service):
    """Call a std_srvs/Trigger service from ``node``; the reply."""
    client = node.create_client(Trigger, service)
    assert graph.spin_until(client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert graph.spin_until(future.done)
    return future.result()


def _controller_rig(graph, **parameters):
    """A controller node, and a tester with /joint_states and /exo/reference publishers and
    the list of raw /joint_command messages it receives."""
    controller = graph.add(ControllerNode(context=graph.context, parameter_overrides=[
        Parameter(name, value=value) for name, value in parameters.items()]))
    test = graph.node("tester")
    states = test.create_publisher(JointState, "/joint_states", STATE_QOS)
    reference = test.create_publisher(JointTrajectory, "/exo/reference", REFERENCE_QOS)
    commands = _collect(test, JointState, "/joint_command", COMMAND_QOS, raw=True)
    return controller, test, states, reference, commands


def _collect(node, msg_type, topic, qos, raw=False):
    got = []
    node.create_subscription(msg_type, topic, got.append, qos, raw=raw)
    return got


def test_controller_answers_each_sample_with_the_cores_torque(graph):
    controller, test, states, reference, commands = _controller_rig(graph)
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    core = AdrcController.from_config(ControllerConfig.from_params({}))
    expected = []
    for k in range(5):
        q = (0.4 + 0.01 * k, -0.1)
        assert graph.spin_until(lambda: states.get_subscription_count() > 0)
        states.publish(_state(k, q))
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
    states.publish(_state(0, (0.5, -0.1)))
    assert not graph.spin_until(lambda: commands, timeout=0.5)
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    assert graph.spin_until(lambda: commands)


def test_an_invalid_controller_type_is_refused_with_a_reason(graph):
    controller = graph.add(ControllerNode(context=graph.context))
    (result,) = controller.set_parameters([Parameter("controller_type", value="pid")])
    assert not result.successful
    assert "controller_type" in result.reason and "'pd_adrc', 'sm_adrc'" in result.reason
    assert controller.get_parameter("controller_type").value == "pd_adrc"


def test_a_valid_controller_type_switches_at_the_next_sample_and_keeps_the_observers(graph):
    controller, test, states, reference, commands = _controller_rig(graph)
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    core = AdrcController.from_config(ControllerConfig.from_params({}))  # the same, offline
    assert graph.spin_until(lambda: states.get_subscription_count() > 0)
    for k in range(3):
        q = (0.4 + 0.01 * k, -0.1)
        if k == 2:
            (result,) = controller.set_parameters([Parameter("controller_type",
                                                             value="sm_adrc")])
            assert result.successful
            assert controller.controller.controller_type == "pd_adrc"  # until the next sample
            core.switch("sm_adrc")  # bumpless: the observers go on
        states.publish(_state(k, q))
        assert graph.spin_until(lambda k=k: len(commands) == k + 1), k
        expected = core.compute(*q, PROFILE.sample(k * 0.001), 0.001, (0.0, 0.0))
        assert decode_joint_state(commands[k])[5] == pytest.approx(expected, rel=1e-12)
    assert controller.controller.controller_type == "sm_adrc"


def test_structural_parameters_are_read_only(graph):
    controller = graph.add(ControllerNode(context=graph.context))
    (result,) = controller.set_parameters([Parameter("b0_mode", value="scalar")])
    assert not result.successful
    descriptor = controller.describe_parameter("b0_mode")
    assert descriptor.read_only and "'scalar'" in descriptor.additional_constraints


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


def test_a_gain_out_of_range_is_refused_at_run_time(graph):
    controller = graph.add(ControllerNode(context=graph.context))
    (result,) = controller.set_parameters([Parameter("pd.kp", value=[600.0, -5.0])])
    assert not result.successful and "pd.kp" in result.reason
    assert controller.controller.gains.kp == (600.0, 600.0)


def test_a_bad_parameter_override_refuses_the_start(graph):
    with pytest.raises(StartRefused, match="sm.switching"):
        ControllerNode(context=graph.context,
                       parameter_overrides=[Parameter("sm.switching", value="smooth")])


def test_a_wrongly_typed_override_refuses_the_start(graph):
    with pytest.raises(StartRefused, match="dt"):
        PlantNode(context=graph.context, parameter_overrides=[Parameter("dt", value=1)])


def test_plant_lockstep_advances_one_sample_per_command(graph):
    plant = graph.add(PlantNode(context=graph.context, parameter_overrides=[
        Parameter("initial_state", value="explicit"),
        Parameter("initial_position", value=[0.3, -0.2]), Parameter("duration", value=0.01)]))
    test = graph.node("tester")
    states = _collect(test, JointState, "/joint_states", STATE_QOS, raw=True)
    commands = test.create_publisher(JointState, "/joint_command", COMMAND_QOS)
    assert _call(graph, test, "/exo_plant/start").success
    assert graph.spin_until(lambda: len(states) == 1)
    sec, nanosec, names, position, velocity, effort = decode_joint_state(states[0])
    assert (sec, nanosec, names, position, effort) == (0, 0, ["hip", "knee"], (0.3, -0.2),
                                                       (0.0, 0.0))
    graph.spin_until(lambda: commands.get_subscription_count() > 0)
    commands.publish(_state(5, (0.0, 0.0), (9.0, 9.0)))  # not the sample it waits for
    # while waiting, the plant publishes sample 0 again every resend_period (0.2 s)
    assert graph.spin_until(lambda: len(states) >= 3, timeout=1.0)
    assert {_stamp_ns(data) for data in states} == {0}
    commands.publish(_state(0, (0.0, 0.0), (3.0, -1.0)))
    assert graph.spin_until(lambda: _stamp_ns(states[-1]) == DT_NS)
    _, _, _, _, _, effort = decode_joint_state(states[-1])
    assert effort == (3.0, -1.0) and plant.sim.k == 1


def _stamp_ns(data):
    sec, nanosec, *_ = decode_joint_state(data)
    return sec * 1_000_000_000 + nanosec


def test_plant_starts_on_the_first_reference_sample(graph):
    plant = graph.add(PlantNode(context=graph.context))
    test = graph.node("tester")
    reference = test.create_publisher(JointTrajectory, "/exo/reference", REFERENCE_QOS)
    start = test.create_client(Trigger, "/exo_plant/start")
    assert graph.spin_until(start.service_is_ready)
    future = start.call_async(Trigger.Request())
    assert graph.spin_until(future.done)
    assert not future.result().success and "reference" in future.result().message
    reference.publish(reference_message(PROFILE, 0, 5, 0.001, DT_NS))
    assert graph.spin_until(lambda: plant.start_point is not None)
    first = PROFILE.sample(0.0)
    assert plant.start_point == ((first[0], first[3]), (0.0, 0.0))


def test_trajectory_sends_the_profile_ahead_in_chunks(graph):
    graph.add(TrajectoryNode(context=graph.context, parameter_overrides=[
        Parameter("chunk_duration", value=0.25), Parameter("lookahead", value=0.5)]))
    test = graph.node("tester")
    chunks = _collect(test, JointTrajectory, "/exo/reference", REFERENCE_QOS)
    assert graph.spin_until(lambda: len(chunks) == 2)
    assert not graph.spin_until(lambda: len(chunks) > 2, timeout=0.3)
    start, samples = reference_samples(chunks[1], DT_NS)
    assert start == 250 and len(samples) == 250
    assert samples[10] == pytest.approx(PROFILE.sample(0.26), abs=1e-15)


def test_trajectory_refuses_a_profile_that_leaves_enforced_limits(graph):
    with pytest.raises(StartRefused, match="leaves the enforced limits: knee"):
        TrajectoryNode(context=graph.context,
                       parameter_overrides=[Parameter("limits.enforce", value=True)])


def test_metrics_node_accumulates_states_against_the_reference(graph):
    metrics = graph.add(MetricsNode(context=graph.context))
    test = graph.node("tester")
    states = test.create_publisher(JointState, "/joint_states", STATE_QOS)
    reference = test.create_publisher(JointTrajectory, "/exo/reference", REFERENCE_QOS)
    indices = test.create_client(Trigger, "/exo_metrics/indices")
    graph.spin_until(lambda: states.get_subscription_count() > 0)
    expected = MetricsAccumulator(0.001)
    for k in range(20):
        q, u = (0.5 + 0.001 * k, -0.1), (math.sin(k), 2.0)
        states.publish(_state(k, q, u))
        ref = PROFILE.sample(k * 0.001)
        expected.update(ref[0] - q[0], ref[3] - q[1], *u)
    states.publish(_state(19, (9.0, 9.0)))  # a repeat is ignored
    reference.publish(reference_message(PROFILE, 0, 30, 0.001, DT_NS))
    assert graph.spin_until(lambda: metrics.stream.accumulator.samples == 20)
    graph.spin_until(indices.service_is_ready)
    future = indices.call_async(Trigger.Request())
    assert graph.spin_until(future.done)
    reply = json.loads(future.result().message)
    assert reply["samples"] == 20 and reply["lost_samples"] == 0
    assert reply["joints"] == expected.result()


def _raw_state(index, names=("hip", "knee"), position=(0.5, -0.1), velocity=(0.0, 0.0),
               effort=(0.0, 0.0)):
    from exo_common.cdr import JointStateEncoder

    sec, nanosec = divmod(index * DT_NS, 1_000_000_000)
    return JointStateEncoder(names).encode(sec, nanosec, position, velocity, effort)


def _diagnostics(test, name):
    from diagnostic_msgs.msg import DiagnosticArray

    from exo_common.ros import REPORT_QOS

    got = []
    test.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda msg: got.extend(s for s in msg.status if s.name == name),
                             REPORT_QOS)
    return got


def test_bad_states_are_refused_counted_and_reported_by_the_controller(graph):
    from diagnostic_msgs.msg import DiagnosticStatus

    controller, test, states, reference, commands = _controller_rig(graph)
    reports = _diagnostics(test, "exo_controller: input")
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    graph.spin_until(lambda: states.get_subscription_count() > 0)
    for data in (_raw_state(0, position=(math.nan, 0.0)), _raw_state(0, names=("hip", "ankle")),
                 _raw_state(0, effort=(1.0,)), b"\x00\x01\x00\x00junk"):
        states.publish(data)
    states.publish(_raw_state(3))
    states.publish(_raw_state(1))  # older than the last answered: refused
    assert graph.spin_until(lambda: controller.guard.refused_total == 5)
    assert controller.guard.refused == {"malformed": 1, "unknown_joints": 1, "wrong_size": 1,
                                        "non_finite": 1, "stamp_backwards": 1,
                                        "stamp_ahead": 0}
    assert graph.spin_until(lambda: commands)
    assert not graph.spin_until(lambda: len(commands) > 1, timeout=0.3)
    assert [_stamp_ns(c) for c in commands] == [3 * DT_NS]  # nothing else was answered
    assert graph.spin_until(lambda: any(r.level == DiagnosticStatus.WARN for r in reports),
                            timeout=3.0)


def test_leaving_the_range_of_motion_latches_zero_torque_and_an_error(graph):
    from diagnostic_msgs.msg import DiagnosticStatus

    controller, test, states, reference, commands = _controller_rig(
        graph, **{"limits.enforce": True})
    reports = _diagnostics(test, "exo_controller: safety")
    reference.publish(reference_message(PROFILE, 0, 10, 0.001, DT_NS))
    graph.spin_until(lambda: states.get_subscription_count() > 0)
    states.publish(_raw_state(0))
    states.publish(_raw_state(1, position=(0.5, 0.5)))   # knee beyond +5 deg
    states.publish(_raw_state(2))                        # back in range: still latched
    assert graph.spin_until(lambda: len(commands) == 3)
    efforts = [decode_joint_state(c)[5] for c in commands]
    assert efforts[0] != (0.0, 0.0) and efforts[1:] == [(0.0, 0.0), (0.0, 0.0)]
    assert "knee" in controller.safety.fault
    assert graph.spin_until(lambda: any(r.level == DiagnosticStatus.ERROR for r in reports))


def test_the_plant_refuses_bad_commands_and_is_not_moved_by_them(graph):
    plant = graph.add(PlantNode(context=graph.context, parameter_overrides=[
        Parameter("initial_state", value="explicit"), Parameter("duration", value=0.01)]))
    test = graph.node("tester")
    commands = test.create_publisher(JointState, "/joint_command", COMMAND_QOS)
    assert _call(graph, test, "/exo_plant/start").success
    graph.spin_until(lambda: commands.get_subscription_count() > 0)
    for data in (_raw_state(0, effort=(math.nan, 0.0)), _raw_state(0, effort=(1.0, 2.0, 3.0)),
                 _raw_state(0, names=("a", "b")), _raw_state(4, effort=(5.0, 5.0))):
        commands.publish(data)
    assert graph.spin_until(lambda: plant.guard.refused_total == 4)
    assert plant.sim.k == 0 and plant.applied == (0.0, 0.0)
    assert plant.guard.refused["stamp_ahead"] == 1 and plant.guard.refused["non_finite"] == 1


@contextlib.contextmanager
def _realtime_plant(graph):
    """A realtime plant whose 1 kHz loop runs in a thread of its own, and a tester node;
    the context is shut down (ending the loop) before anything is destroyed."""
    import threading

    plant = graph.add(PlantNode(context=graph.context, parameter_overrides=[
        Parameter("mode", value="realtime"), Parameter("initial_state", value="explicit"),
        Parameter("duration", value=5.0)]), serve_hot_path=False)
    ticking = threading.Thread(target=plant.hot_path.spin, daemon=True)
    ticking.start()
    try:
        yield plant, graph.node("tester")
    finally:
        graph.context.try_shutdown()
        ticking.join(timeout=2.0)
    assert not ticking.is_alive()


def test_the_realtime_watchdog_cuts_the_torque_without_fresh_commands(graph):
    with _realtime_plant(graph) as (plant, test):
        commands = test.create_publisher(JointState, "/joint_command", COMMAND_QOS)
        assert _call(graph, test, "/exo_plant/start").success
        graph.spin_until(lambda: commands.get_subscription_count() > 0)
        # a command for the current sample, then silence
        commands.publish(_state(plant.sim.k, (0.0, 0.0), (7.0, -3.0)))
        assert graph.spin_until(lambda: plant.applied == (7.0, -3.0), timeout=2.0)
        assert graph.spin_until(lambda: plant.timing.watchdog_ticks > 50, timeout=3.0)
        assert plant.applied == (0.0, 0.0)  # safe torque off
        assert plant.sim.k > 70  # the plant kept its schedule


def test_after_a_stall_the_realtime_plant_catches_up_with_wall_time(graph):
    import time

    with _realtime_plant(graph) as (plant, test):
        assert _call(graph, test, "/exo_plant/start").success
        assert graph.spin_until(lambda: plant.sim.k > 50, timeout=2.0)
        with plant.lock:  # the plant's thread cannot tick for 200 ms
            time.sleep(0.2)
            stalled_at = plant.sim.k
        assert graph.spin_until(lambda: plant.sim.k > stalled_at + 150, timeout=1.0)
        with plant.lock:  # sample time is back with wall time
            behind = plant._schedule.due(time.perf_counter()) - plant.sim.k
        assert behind <= 2
    # the stalled samples were integrated late, not skipped (a timer that skips missed
    # periods would leave sample time about 200 samples behind wall time for good)
    assert plant.timing.summary("realtime", 0.001)["catch_up_ticks"] >= 150


def test_lockstep_ends_with_a_clear_error_when_no_command_comes(graph):
    from exo_common.ros import StopNode

    graph.add(PlantNode(context=graph.context, parameter_overrides=[
        Parameter("initial_state", value="explicit"),
        Parameter("lockstep.command_timeout", value=0.3)]))
    test = graph.node("tester")
    assert _call(graph, test, "/exo_plant/start").success
    with pytest.raises(StopNode, match="no /joint_command for sample 0"):
        graph.spin_until(lambda: False, timeout=3.0)


def test_a_failing_handler_is_logged_and_the_node_goes_on(graph):
    from exo_common.ros import HotPath

    node = graph.node("failing")
    node.hot_path = HotPath(node)
    seen = []

    def handler(data):
        seen.append(data)
        if len(seen) == 1:
            raise RuntimeError("bad message")

    node.hot_path.subscribe(JointState, "/joint_states", handler, STATE_QOS)
    test = graph.node("tester")
    states = test.create_publisher(JointState, "/joint_states", STATE_QOS)
    graph.spin_until(lambda: states.get_subscription_count() > 0)
    states.publish(_state(0, (0.0, 0.0)))
    states.publish(_state(1, (0.0, 0.0)))
    assert graph.spin_until(lambda: len(seen) == 2)
    assert node.hot_path.handler_errors == 1


def test_the_watchdog_releases_on_a_fresh_command_and_catches_a_lagging_one(graph):
    with _realtime_plant(graph) as (plant, test):
        commands = test.create_publisher(JointState, "/joint_command", COMMAND_QOS)
        assert _call(graph, test, "/exo_plant/start").success
        graph.spin_until(lambda: commands.get_subscription_count() > 0)
        assert graph.spin_until(lambda: plant.timing.watchdog_ticks > 30, timeout=3.0)
        fresh = plant.sim.k
        commands.publish(_state(fresh, (0.0, 0.0), (4.0, 1.0)))  # fresh: released
        assert graph.spin_until(lambda: plant.applied == (4.0, 1.0), timeout=2.0)
        assert graph.spin_until(lambda: plant.sim.k > fresh + 60, timeout=2.0)
        # a lagging controller: newer than the last command, but answering a sample >20 ms
        # old
        commands.publish(_state(fresh + 1, (0.0, 0.0), (9.0, 9.0)))
        assert graph.spin_until(lambda: plant._latest_command[0] == fresh + 1, timeout=2.0)
        ticks = plant.timing.watchdog_ticks
        assert graph.spin_until(lambda: plant.timing.watchdog_ticks > ticks + 10, timeout=2.0)
        assert plant.applied == (0.0, 0.0)  # never the 9 N m meant for a state long gone


def test_a_non_finite_reference_is_refused_and_never_used(graph):
    controller, test, states, reference, commands = _controller_rig(graph)
    bad = reference_message(PROFILE, 0, 10, 0.001, DT_NS)
    bad.points[3].velocities = [math.nan, 0.0]
    reference.publish(bad)
    assert graph.spin_until(lambda: controller.references.refused == 1)
    graph.spin_until(lambda: states.get_subscription_count() > 0)
    states.publish(_state(0, (0.5, -0.1)))
    assert not graph.spin_until(lambda: commands, timeout=0.3)  # no reference for sample 0
