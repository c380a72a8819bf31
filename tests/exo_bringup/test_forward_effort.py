"""command_interface: forward_effort end to end: the four nodes as processes, the torque on
/effort_controller/commands as a ros2_control robot's JointGroupEffortController takes it."""
import math

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from exo_analysis.series import read_series
from exo_bringup.domain import lease_domain
from exo_bringup.orchestrator import RunRequest, run_graph
from exo_sim.offline import run_offline
from exo_sim.scenario import load_scenario
from tests.rosutil import Bystander

pytestmark = pytest.mark.ros

TOPIC = "/effort_controller/commands"
FORWARD_EFFORT = {node: {"command_interface": "forward_effort"}
                  for node in ("exo_controller", "exo_plant")}


def test_a_forward_effort_lockstep_run_equals_offline_and_an_outside_node_reads_its_torques(
        tmp_path, monkeypatch):
    from std_msgs.msg import Float64MultiArray

    lease = lease_domain()
    domain = lease.domain_id
    lease.release()  # the run takes it from the environment and holds it
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    watcher = Bystander(domain)
    try:
        # what a robot's effort controller subscribes with (reliable, volatile), deep
        # enough that a slow test thread drops nothing
        seen = watcher.collect(Float64MultiArray, TOPIC, QoSProfile(
            depth=20_000, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE))
        scenario = load_scenario("paper_hip_disturbance", FORWARD_EFFORT)
        document = run_graph(RunRequest(scenario, "sm_adrc", duration=3.0, out=tmp_path,
                                        bag=tmp_path / "bag"))
    finally:
        watcher.close()
    offline = run_offline(load_scenario("paper_hip_disturbance"), "sm_adrc", duration=3.0,
                          trace=True)
    assert document["samples"] == offline.samples == 3000
    assert document["lost_samples"] == 0
    assert document["saturated_ticks"] == dict(zip(("hip", "knee"), offline.saturated_ticks,
                                                   strict=True))
    for joint in ("hip", "knee"):
        for index, value in offline.joints[joint].items():
            assert document["joints"][joint][index] == pytest.approx(value, rel=1e-9), (
                joint, index)
    assert sum(document["timing"]["refused_messages"].values()) == 0
    assert document["published_samples"][TOPIC] == 3000
    # the bag records the commands from the effort topic, every sample once
    assert document["bag_samples"][TOPIC] == 3000 and document["bag_complete"]
    series = read_series(tmp_path / "bag")  # what exo plot and exo paper --from-bags read
    assert len(series.t) == 3000
    np.testing.assert_allclose(series.torque[:-1], offline.torques[1:], rtol=1e-9, atol=1e-12)
    # the outside node: finite torques in joint order, [hip, knee], the offline engine's
    assert seen, "no Float64MultiArray reached the outside subscriber"
    for msg in seen:
        hip_knee, stamp = msg.layout.dim
        assert (hip_knee.label, hip_knee.size, msg.layout.data_offset) == ("hip,knee", 2, 0)
        assert len(msg.data) == 2 and all(math.isfinite(u) for u in msg.data)
        k = int(stamp.label.removeprefix("stamp_ns=")) // 1_000_000
        if k + 1 < offline.samples:  # the command for sample k acts up to sample k + 1
            assert tuple(msg.data) == pytest.approx(tuple(offline.torques[k + 1]), rel=1e-9)
    assert len({msg.layout.dim[1].label for msg in seen}) > 100  # many samples, not one
