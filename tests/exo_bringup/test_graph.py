"""End to end through real processes: the four nodes started by the orchestrator."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from exo_analysis.bag import bag_metrics
from exo_analysis.series import read_series
from exo_bringup.orchestrator import GraphError, RunRequest, run_graph
from exo_bringup.request import DEFAULT_RT_PRIORITY
from exo_common.realtime import fifo_permitted
from exo_plant.kinematics import frame_transforms
from exo_sim.offline import Switch, run_offline
from exo_sim.robot import scenario_robot_description
from exo_sim.scenario import load_scenario
from tests.exo_bringup.graphutil import children_of, start_exo_run

pytestmark = pytest.mark.ros

PAPER = ("paper_nominal", "paper_hip_disturbance", "paper_knee_disturbance")
LAWS = ("pd_adrc", "sm_adrc")
NEW_LAWS = ("st_adrc", "computed_torque", "pid")


def _close(ours, theirs, rel=1e-9):
    for joint in ("hip", "knee"):
        for index, value in theirs[joint].items():
            assert ours[joint][index] == pytest.approx(value, rel=rel, abs=1e-300), \
                (joint, index)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One 8 s lockstep run of paper_nominal with SM-ADRC, recorded to a bag."""
    out = tmp_path_factory.mktemp("recorded")
    request = RunRequest(load_scenario("paper_nominal"), "sm_adrc", bag=out / "bag", out=out)
    return run_graph(request), out / "bag"


def _matrix(cases, kept):
    """The cases, those not in ``kept`` marked slow (make test-slow runs the full matrix)."""
    return [case if case in kept else pytest.param(*case, marks=pytest.mark.slow)
            for case in cases]


@pytest.mark.parametrize("scenario, law", _matrix(
    [(scenario, law) for law in LAWS for scenario in PAPER]
    + [("paper_nominal", law) for law in NEW_LAWS],
    kept={("paper_nominal", "sm_adrc"), ("paper_nominal", "pd_adrc")}))
def test_lockstep_run_equals_the_offline_engine(scenario, law, tmp_path, recorded):
    if (scenario, law) == ("paper_nominal", "sm_adrc"):
        document = recorded[0]  # the recorded run: recording must not change a number
    else:
        document = run_graph(RunRequest(load_scenario(scenario), law, out=tmp_path))
    offline = run_offline(load_scenario(scenario), law)
    assert document["samples"] == offline.samples == 8000
    assert document["lost_samples"] == 0
    assert document["saturated_ticks"] == dict(zip(("hip", "knee"), offline.saturated_ticks,
                                                   strict=True))
    _close(document["joints"], offline.joints)


def test_a_run_whose_torque_limits_bind_counts_them_as_offline_does(tmp_path):
    """clinical_stride: 60 / 30 N m actuators; SM-ADRC saturates the hip's."""
    request = RunRequest(load_scenario("clinical_stride"), "sm_adrc", duration=3.0,
                         out=tmp_path)
    document = run_graph(request)
    offline = run_offline(load_scenario("clinical_stride"), "sm_adrc", duration=3.0)
    assert offline.saturated_ticks[0] > 0
    assert document["saturated_ticks"] == dict(zip(("hip", "knee"), offline.saturated_ticks,
                                                   strict=True))
    assert document["safety_fault"] is offline.safety_fault is None
    _close(document["joints"], offline.joints)


@pytest.mark.parametrize("name, law", _matrix(
    [("clinical_realistic", law) for law in LAWS]
    + [("clinical_uncertain", law) for law in LAWS + NEW_LAWS],
    kept={("clinical_realistic", "pd_adrc"), ("clinical_uncertain", "st_adrc")}))
def test_a_lockstep_run_on_the_realistic_leg_equals_the_offline_engine(name, law, tmp_path):
    """clinical_realistic (a 1-sample delay, torque lag, rate and torque limits, friction,
    noisy 14-bit encoders, seeded) and clinical_uncertain (with it, a mismatched nominal
    model), every law: the graph carries the measured state and the applied torque on
    /joint_states, and the offline engine gives the same numbers."""
    scenario = load_scenario(name)
    document = run_graph(RunRequest(scenario, law, duration=1.0, out=tmp_path))
    offline = run_offline(scenario, law, duration=1.0)
    assert document["samples"] == offline.samples == 1000
    assert document["lost_samples"] == 0
    assert document["saturated_ticks"] == dict(zip(("hip", "knee"), offline.saturated_ticks,
                                                   strict=True))
    assert document["safety_fault"] == offline.safety_fault
    _close(document["joints"], offline.joints)


def test_a_safety_fault_in_the_graph_latches_where_offline_does(tmp_path):
    """clinical_stride enforces the limits; an 80 N m push on the knee makes it leave them."""
    pushed = {"exo_plant": {"disturbance.type": "step_torque", "disturbance.joint": "knee",
                            "disturbance.start_time": 1.0, "disturbance.magnitude": -80.0}}
    scenario = load_scenario("clinical_stride", pushed)
    document = run_graph(RunRequest(scenario, "pd_adrc", duration=3.0, out=tmp_path))
    offline = run_offline(scenario, "pd_adrc", duration=3.0)
    assert offline.safety_fault is not None
    assert document["safety_fault"] == offline.safety_fault
    _close(document["joints"], offline.joints)


def test_a_diverging_graph_run_ends_with_the_plants_reason(tmp_path):
    diverging = {"exo_controller": {"b0_mode": "scalar", "b0": [0.000001, 0.000001],
                                    "torque_limit": [1.0e9, 1.0e9]}}
    request = RunRequest(load_scenario("paper_nominal", diverging), "pd_adrc", duration=2.0,
                         out=tmp_path)
    with pytest.raises(GraphError, match="exo_plant exited with status 1: .*non-finite"):
        run_graph(request)
    assert children_of(tmp_path) == []


def test_what_exo_run_sets_for_each_run_is_what_a_scenario_file_may_not_set():
    from exo_bringup.request import run_file_parameters
    from exo_sim.scenario import SET_BY_EXO_RUN

    request = RunRequest(load_scenario("paper_nominal"), "pd_adrc", bag=Path("unused"))
    run_file = {(node, key) for node, body in run_file_parameters(request, 8.0).items()
                for key in body["ros__parameters"]}
    # the two a scenario gives as defaults, which the run's options override
    defaults = {("exo_trajectory", "duration"), ("exo_controller", "controller_type")}
    assert run_file - defaults == set(SET_BY_EXO_RUN)


def test_the_bag_holds_8000_joint_states_1_ms_apart_then_the_safe_torque_off(recorded):
    _, bag = recorded
    (path,) = bag.glob("*.mcap")
    stamps, efforts, torques = [], [], 0
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, msg in reader.iter_decoded_messages(
                topics=["/joint_states", "/joint_command"]):
            if channel.topic == "/joint_states":
                stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
                efforts.append(tuple(msg.effort))
                assert list(msg.name) == ["hip", "knee"] and len(msg.effort) == 2
            else:
                torques += 1
    # the run's 8000 samples, and sample 8000: the plant's way out, a period without torque
    assert stamps == list(range(0, 8001 * 1_000_000, 1_000_000)) and torques == 8000
    assert efforts[-1] == (0.0, 0.0) and efforts[-2] != (0.0, 0.0)
    assert recorded[0]["bag_complete"] and recorded[0]["bag_messages"]["/exo/eso"] == 8000
    assert recorded[0]["bag_messages"]["/joint_states"] == 8001
    # each of the run's samples published once and recorded once, on every per-sample topic
    assert recorded[0]["published_samples"] == recorded[0]["bag_samples"] == {
        "/joint_states": 8000, "/joint_command": 8000, "/exo/eso": 8000}


def test_the_bag_is_rosbag2_version_9_in_mcap(recorded):
    _, bag = recorded
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (info["version"], info["storage_identifier"]) == (9, "mcap")
    topics = {t["topic_metadata"]["name"]: t["message_count"]
              for t in info["topics_with_message_count"]}
    assert topics["/joint_states"] == 8001  # the run's samples and the safe torque off
    assert {"/exo/reference", "/joint_command", "/exo/metrics", "/clock"} <= set(topics)


def test_the_bag_holds_the_urdf_and_the_frames_of_every_sample(recorded):
    """Read back by the independent mcap reader: /robot_description once (offered
    transient local), and per /joint_states sample a /tf with its stamp and its frames."""
    _, bag = recorded
    (path,) = bag.glob("*.mcap")
    descriptions, frames, positions = [], {}, {}
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, msg in reader.iter_decoded_messages(
                topics=["/robot_description", "/tf", "/joint_states"]):
            if channel.topic == "/robot_description":
                descriptions.append(msg.data)
            elif channel.topic == "/tf":
                stamps = {t.header.stamp.sec * 10**9 + t.header.stamp.nanosec
                          for t in msg.transforms}
                assert stamps == {message.log_time}
                frames[message.log_time] = msg.transforms
            else:
                positions[message.log_time] = tuple(msg.position)
    assert descriptions == [scenario_robot_description(load_scenario("paper_nominal"))]
    assert sorted(frames) == sorted(positions) and len(frames) == 8001
    params = load_scenario("paper_nominal").plant.model.params
    for stamp in (0, 4_000_000_000, 8_000_000_000):
        expected = frame_transforms(params.L1, params.L2, *positions[stamp])
        got = frames[stamp]
        assert [(t.header.frame_id, t.child_frame_id) for t in got] == \
            [(e.parent, e.child) for e in expected]
        for t, e in zip(got, expected, strict=True):
            rotation = t.transform.rotation
            assert (rotation.x, rotation.y, rotation.z, rotation.w) == e.rotation
            translation = t.transform.translation
            assert (translation.x, translation.y, translation.z) == e.translation
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    (description,) = [t["topic_metadata"] for t in info["topics_with_message_count"]
                      if t["topic_metadata"]["name"] == "/robot_description"]
    assert description["offered_qos_profiles"][0]["durability"] == "transient_local"


def _dds_threads() -> int:
    """Threads of Fast DDS participants in this process (each has its "dds.ev" thread)."""
    names = (Path(f"/proc/self/task/{task}/comm").read_text() for task in os.listdir(
        "/proc/self/task"))
    return sum(name.startswith("dds.ev") for name in names)


def test_a_recorded_run_leaves_no_dds_participant_behind(tmp_path):
    """exo paper runs 18 recorded graphs in one process: a participant left alive by each
    (its threads spinning) made every run slower than the one before."""
    before = _dds_threads()
    for i in range(2):
        out = tmp_path / str(i)
        run_graph(RunRequest(load_scenario("paper_nominal"), "pd_adrc", duration=0.3,
                             out=out, bag=out / "bag"))
        assert _dds_threads() == before, f"after run {i + 1}"


def test_bag_metrics_equal_the_live_metrics(recorded):
    document, bag = recorded
    summary = bag_metrics(bag)
    assert summary["samples"] == document["samples"]
    assert summary["joints"] == document["joints"]


def test_a_lockstep_switch_lands_on_its_sample_and_equals_offline(tmp_path):
    """Through SetParameters, at the sample offline switches at, with the same numbers."""
    switch = Switch(1.0, "sm_adrc")
    request = RunRequest(load_scenario("paper_nominal"), "pd_adrc", duration=3.0,
                         switches=(switch,), out=tmp_path)
    environment = dict(os.environ)
    document = run_graph(request)
    assert dict(os.environ) == environment  # the run's domain does not leak into the caller
    (entry,) = document["switches"]
    assert entry["accepted"] and entry["to"] == "sm_adrc" and entry["time"] == 1.0
    offline = run_offline(load_scenario("paper_nominal"), "pd_adrc", duration=3.0,
                          switches=(switch,))
    (offline_switch,) = offline.switches
    assert entry["torque_step"] == pytest.approx(offline_switch["torque_step"], rel=1e-9)
    assert document["samples"] == 3000 and document["lost_samples"] == 0
    _close(document["joints"], offline.joints)


def test_switches_on_one_sample_are_each_reported_and_the_last_one_wins(tmp_path):
    switches = (Switch(1.0, "sm_adrc"), Switch(1.0, "pd_adrc"), Switch(1.5, "sm_adrc"))
    request = RunRequest(load_scenario("paper_nominal"), "pd_adrc", duration=2.0,
                         switches=switches, out=tmp_path)
    document = run_graph(request)
    offline = run_offline(load_scenario("paper_nominal"), "pd_adrc", duration=2.0,
                          switches=switches)
    assert [(e["to"], e["time"]) for e in document["switches"]] == \
        [(e["to"], e["time"]) for e in offline.switches] == \
        [("sm_adrc", 1.0), ("pd_adrc", 1.0), ("sm_adrc", 1.5)]
    for ours, theirs in zip(document["switches"], offline.switches, strict=True):
        assert ours["torque_step"] == pytest.approx(theirs["torque_step"], rel=1e-9)
    _close(document["joints"], offline.joints)


def test_a_lockstep_run_through_every_law_equals_offline_with_small_switch_steps(tmp_path):
    """Every law in the graph, to 1e-9, and each switch's own step within 5 N m."""
    switches = (Switch(0.5, "sm_adrc"), Switch(1.0, "st_adrc"), Switch(1.5, "computed_torque"),
                Switch(2.0, "pid"), Switch(2.5, "pd_adrc"))
    request = RunRequest(load_scenario("stride_nominal"), "pd_adrc", duration=3.0,
                         switches=switches, out=tmp_path)
    document = run_graph(request)
    offline = run_offline(load_scenario("stride_nominal"), "pd_adrc", duration=3.0,
                          switches=switches)
    assert [e["to"] for e in document["switches"]] == [s.controller_type for s in switches]
    for ours, theirs in zip(document["switches"], offline.switches, strict=True):
        assert ours["time"] == theirs["time"]
        assert ours["torque_step"] == pytest.approx(theirs["torque_step"], rel=1e-9)
        assert max(abs(step) for step in ours["torque_step"].values()) <= 5.0
    assert document["saturated_ticks"] == dict(zip(("hip", "knee"), offline.saturated_ticks,
                                                   strict=True))
    _close(document["joints"], offline.joints)


def test_in_realtime_a_switchs_own_torque_step_stays_within_5_n_m(tmp_path):
    """exo run --scenario stride_nominal --mode realtime --switch ...=sm_adrc: 86.9 N m
    on the paper-matching configuration before the blend (the blended step is dt/T of the
    jump: tests/exo_sim/test_offline.py)."""
    request = RunRequest(load_scenario("stride_nominal"), "pd_adrc", mode="realtime",
                         duration=2.0, switches=(Switch(1.0, "sm_adrc"),), out=tmp_path)
    (entry,) = run_graph(request)["switches"]
    assert entry["accepted"]
    assert max(abs(step) for step in entry["torque_step"].values()) <= 5.0


def test_in_realtime_switches_on_one_sample_are_each_reported_in_turn(tmp_path):
    switches = (Switch(1.0, "sm_adrc"), Switch(1.0, "pd_adrc"), Switch(1.5, "sm_adrc"))
    request = RunRequest(load_scenario("paper_nominal"), "pd_adrc", mode="realtime",
                         duration=2.0, switches=switches, out=tmp_path)
    first, second, third = run_graph(request)["switches"]
    assert 1.0 <= first["time"] <= second["time"] < 1.5 <= third["time"] <= 1.7


def test_an_invalid_switch_is_refused_and_the_running_law_continues(tmp_path):
    request = RunRequest(load_scenario("paper_nominal"), "pd_adrc", duration=2.0,
                         switches=(Switch(0.5, "lqr"),), out=tmp_path)
    document = run_graph(request)
    (switch,) = document["switches"]
    assert not switch["accepted"]
    assert "controller_type" in switch["reason"] and "'sm_adrc'" in switch["reason"]
    plain = run_offline(load_scenario("paper_nominal"), "pd_adrc", duration=2.0)
    _close(document["joints"], plain.joints)


def test_realtime_run_reports_its_timing(tmp_path):
    request = RunRequest(load_scenario("paper_nominal"), "pd_adrc", mode="realtime",
                         duration=2.0, out=tmp_path)
    document = run_graph(request)
    timing = document["timing"]
    assert document["mode"] == "realtime" and document["samples"] == 2000
    assert document["lost_samples"] == 0
    for key in ("achieved_rate_hz", "tick_gap_ms", "latency_ms", "commands_missed_tick",
                "stale_command_ticks"):
        assert key in timing
    # one per sample after the first: the tick integrating sample k applies the command for
    # k - 1, and the last sample's command integrates nothing (the run is over)
    assert timing["ticks"] == 1999
    assert timing["latency_ms"]["p50"] <= timing["latency_ms"]["p99"] <= \
        timing["latency_ms"]["max"]
    # the schedule, not speed: late wake-ups catch up, so sample time keeps to wall time
    assert timing["achieved_rate_hz"] == pytest.approx(1000.0, rel=0.02)


def test_a_realtime_switch_acts_soon_after_its_time(tmp_path):
    request = RunRequest(load_scenario("paper_nominal"), "pd_adrc", mode="realtime",
                         duration=2.0, switches=(Switch(1.0, "sm_adrc"),), out=tmp_path)
    document = run_graph(request)
    (entry,) = document["switches"]
    assert entry["accepted"] and entry["to"] == "sm_adrc"
    # /clock at 40 Hz tells the orchestrator the time, then one SetParameters round trip
    assert 1.0 <= entry["time"] <= 1.2


def test_exo_run_command_line_writes_metrics_json(tmp_path):
    result = subprocess.run([sys.executable, "-m", "exo_cli", "run", "--scenario",
                             "paper_knee_disturbance", "--duration", "3.0", "--out",
                             str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    document = json.loads((tmp_path / "metrics.json").read_text())
    assert (document["mode"], document["samples"]) == ("lockstep", 3000)
    assert "RMSE" in result.stdout and "warning: reference leaves a limit" in result.stdout
    logs = list(tmp_path.glob("logs/*.log"))
    assert len(logs) == 4
    assert all("Traceback" not in log.read_text() for log in logs)


@pytest.mark.ros
def test_a_params_file_reaches_the_nodes_and_the_graph_equals_offline_with_it(tmp_path):
    """A controller gain and a plant disturbance from --params-file: the graph's indices are
    the offline run's with the file, not those without it."""
    params = tmp_path / "params.yaml"
    params.write_text("exo_controller:\n  ros__parameters:\n    pd: {kp: [400.0, 900.0]}\n"
                      "exo_plant:\n  ros__parameters:\n    disturbance: {type: step_torque, "
                      "joint: knee, start_time: 0.5, magnitude: 2.0}\n")
    result = subprocess.run([sys.executable, "-m", "exo_cli", "run", "--scenario",
                             "paper_nominal", "--controller", "pd_adrc", "--duration", "1.0",
                             "--params-file", str(params), "--out", str(tmp_path / "out")],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    document = json.loads((tmp_path / "out" / "metrics.json").read_text())
    tuned = run_offline(load_scenario("paper_nominal", params_files=(params,)), "pd_adrc", 1.0)
    plain = run_offline(load_scenario("paper_nominal"), "pd_adrc", 1.0)
    _close(document["joints"], tuned.joints)
    assert tuned.joints["hip"]["rmse"] != pytest.approx(plain.joints["hip"]["rmse"], rel=1e-3)
    assert tuned.joints["knee"]["rmse"] != pytest.approx(plain.joints["knee"]["rmse"],
                                                         rel=1e-3)


def test_two_runs_at_once_use_separate_domains_and_both_are_right(tmp_path):
    runs = [subprocess.Popen([sys.executable, "-m", "exo_cli", "run", "--scenario",
                              "paper_hip_disturbance", "--controller", law, "--duration", "3",
                              "--out", str(tmp_path / law)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True) for law in LAWS]
    for process in runs:
        _, stderr = process.communicate(timeout=120)
        assert process.returncode == 0, stderr
    documents = [json.loads((tmp_path / law / "metrics.json").read_text()) for law in LAWS]
    assert documents[0]["ros_domain_id"] != documents[1]["ros_domain_id"]
    for law, document in zip(LAWS, documents, strict=True):
        offline = run_offline(load_scenario("paper_hip_disturbance"), law, duration=3.0)
        _close(document["joints"], offline.joints)


def _joint_state_bytes(index, names=("hip", "knee"), position=(0.5, -0.1),
                       velocity=(0.0, 0.0), effort=(0.0, 0.0)):
    from exo_common.cdr import JointStateEncoder

    sec, nanosec = divmod(index * 1_000_000, 1_000_000_000)
    return JointStateEncoder(names).encode(sec, nanosec, position, velocity, effort)


# what a faulty or hostile node publishes into the graph, and the reason it must be refused
BAD_COMMANDS = {  # to the plant, on /joint_command
    "non_finite": _joint_state_bytes(0, position=(), velocity=(), effort=(float("nan"), 1.0)),
    "wrong_size": _joint_state_bytes(0, position=(), velocity=(), effort=(1.0, 2.0, 3.0)),
    "unknown_joints": _joint_state_bytes(0, names=("hip", "ankle"), effort=(1.0, 2.0)),
    "stamp_ahead": _joint_state_bytes(19999, position=(), velocity=(), effort=(50.0, 50.0)),
    "stamp_backwards": _joint_state_bytes(0, position=(), velocity=(), effort=(50.0, 50.0)),
    "malformed": b"\x00\x01\x00\x00junk",
}
BAD_STATES = {  # to the controller and the metrics node, on /joint_states
    "non_finite": _joint_state_bytes(0, position=(float("inf"), 0.0)),
    "wrong_size": _joint_state_bytes(0, effort=(1.0,)),
    "unknown_joints": _joint_state_bytes(0, names=("knee", "ankle")),
    "stamp_backwards": _joint_state_bytes(0),  # sample 0, published once the run is past it
    "malformed": b"\x00\x01\x00\x00junk",
}


def test_bad_messages_published_into_a_running_graph_are_refused_counted_and_never_applied(
        tmp_path, monkeypatch):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from exo_bringup.domain import lease_domain
    from exo_common.ros import CLOCK_QOS, COMMAND_QOS, REPORT_QOS, STATE_QOS

    lease = lease_domain()
    domain = lease.domain_id
    lease.release()  # exo run takes it from the environment and holds it
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("intruder", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    # 40 s of sample time: the run outlasts the injection and a 1 Hz /diagnostics report
    # at several times real time, even when the matching waited for takes 15 s of it on a
    # loaded machine (with 20 s, a make test on a fresh clone ended the run before the
    # metrics node's report of the last refusal)
    process = subprocess.Popen(
        [sys.executable, "-m", "exo_cli", "run", "--scenario", "paper_hip_disturbance",
         "--duration", "40", "--out", str(tmp_path), "--bag", str(tmp_path / "bag")],
        env=dict(os.environ,
                                                               ROS_DOMAIN_ID=str(domain)),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        clock = []
        warnings = {}
        node.create_subscription(Clock, "/clock", lambda m: clock.append(m.clock.sec), CLOCK_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: warnings.update(
            {s.name: s.message for s in m.status if s.level == DiagnosticStatus.WARN}),
            REPORT_QOS)
        commands = node.create_publisher(JointState, "/joint_command", COMMAND_QOS)
        states = node.create_publisher(JointState, "/joint_states", STATE_QOS)

        def spin_until(condition, timeout=60.0):
            deadline = time.monotonic() + timeout
            while not condition() and time.monotonic() < deadline and process.poll() is None:
                executor.spin_once(timeout_sec=0.01)
            return condition()

        # the run is past sample 1000 and every reader has matched this node's writers: the
        # plant (and the recorder) on /joint_command, the controller, the metrics node (and
        # the recorder) on /joint_states; without the recorder counted, 2 could be met first
        assert spin_until(lambda: clock and clock[-1] >= 1 and
                          commands.get_subscription_count() >= 2 and
                          states.get_subscription_count() >= 3)
        for data in BAD_COMMANDS.values():
            commands.publish(data)
        for data in BAD_STATES.values():
            states.publish(data)
        expected = {"exo_plant: input": f"{len(BAD_COMMANDS)} messages refused",
                    "exo_controller: input": f"{len(BAD_STATES)} messages refused",
                    "exo_metrics: input": f"{len(BAD_STATES)} messages refused"}
        assert spin_until(lambda: all(warnings.get(name) == message
                                      for name, message in expected.items())), (
            warnings, process.poll() is not None and process.communicate())
        _, stderr = process.communicate(timeout=60)
    finally:
        process.kill()
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
    assert process.returncode == 0, stderr
    document = json.loads((tmp_path / "metrics.json").read_text())
    assert document["timing"]["refused_messages"] == dict.fromkeys(BAD_COMMANDS, 1)
    for node_name in ("exo_controller", "exo_metrics"):
        assert document["refused_messages"][node_name] == dict.fromkeys(
            ("stamp_ahead",), 0) | dict.fromkeys(BAD_STATES, 1)
    # never applied: the run is the offline engine's to 1e-9
    offline = run_offline(load_scenario("paper_hip_disturbance"), "pd_adrc", duration=40.0)
    _close(document["joints"], offline.joints)
    # the bag recorded them too; exo bag-metrics refuses them as the metrics node did
    assert document["bag_unstamped_messages"] == {"/joint_states": 1, "/joint_command": 1}
    assert document["bag_complete"]  # the injected messages take no sample's place
    assert len(read_series(tmp_path / "bag").t) == 40000  # exo plot reads past them too
    recorded = bag_metrics(tmp_path / "bag")
    assert recorded["joints"] == document["joints"]
    live = dict(document["refused_messages"]["exo_metrics"])
    # a bag is read in stamp order: the late message for sample 0 sits beside sample 0 there,
    # a repeat rather than a step back
    assert live.pop("stamp_backwards") == 1
    assert recorded["refused_messages"] == dict(live, stamp_backwards=0)


@pytest.mark.skipif(not fifo_permitted(DEFAULT_RT_PRIORITY),
                    reason="SCHED_FIFO 50 is not permitted here")
@pytest.mark.parametrize("extra, critical_path", [
    (("--mode", "realtime"), (os.SCHED_FIFO, 50)),    # the default where permitted
    (("--mode", "lockstep"), (os.SCHED_OTHER, 0)),    # lockstep: only when asked for
    pytest.param(("--mode", "realtime", "--rt-priority", "10"), (os.SCHED_FIFO, 10),
                 marks=pytest.mark.slow),
    pytest.param(("--mode", "realtime", "--rt-priority", "0"), (os.SCHED_OTHER, 0),
                 marks=pytest.mark.slow),  # normal asked for
])
def test_the_plant_and_the_controller_run_under_their_rt_priority(tmp_path, extra,
                                                                  critical_path):
    # a priority left in the user's environment reaches no process: the run sets its own
    process = start_exo_run(tmp_path, *extra, env=dict(os.environ, EXO_RT_PRIORITY="30"))
    try:
        scheduling = {}
        for node in ("exo_plant", "exo_controller", "exo_metrics", "exo_trajectory"):
            (pid,) = subprocess.run(["pgrep", "-f", f"{node}.node.*{tmp_path}"],
                                    capture_output=True, text=True).stdout.split()
            # every thread: the node's own and those of numpy, rclpy and Fast DDS
            scheduling[node] = {(os.sched_getscheduler(int(task)),
                                 os.sched_getparam(int(task)).sched_priority)
                                for task in os.listdir(f"/proc/{pid}/task")}
    finally:
        process.send_signal(signal.SIGTERM)
        process.communicate(timeout=60)
    assert scheduling["exo_plant"] == scheduling["exo_controller"] == {critical_path}
    assert scheduling["exo_trajectory"] == {(os.SCHED_OTHER, 0)}
    assert scheduling["exo_metrics"] == {(os.SCHED_OTHER, 0)}
