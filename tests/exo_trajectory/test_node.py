"""The trajectory node in-process: the reference ahead in chunks, the limits it enforces."""
import pytest
from rclpy.parameter import Parameter
from trajectory_msgs.msg import JointTrajectory

from exo_common.ros import REFERENCE_QOS, StartRefused
from exo_trajectory.buffer import reference_samples
from exo_trajectory.node import TrajectoryNode
from exo_trajectory.profiles import CgaPaper
from tests.rosutil import DT_NS, collect

pytestmark = pytest.mark.ros


def test_trajectory_sends_the_profile_ahead_in_chunks(graph):
    graph.add(TrajectoryNode(context=graph.context, parameter_overrides=[
        Parameter("chunk_duration", value=0.25), Parameter("lookahead", value=0.5)]))
    test = graph.node("tester")
    chunks = collect(test, JointTrajectory, "/exo/reference", REFERENCE_QOS)
    assert graph.spin_until(lambda: len(chunks) == 2)
    assert not graph.spin_until(lambda: len(chunks) > 2, timeout=0.3)
    start, samples = reference_samples(chunks[1], DT_NS)
    assert start == 250 and len(samples) == 250
    assert samples[10] == pytest.approx(CgaPaper().sample(0.26), abs=1e-15)


def test_trajectory_refuses_a_profile_that_leaves_enforced_limits(graph):
    with pytest.raises(StartRefused, match="leaves the enforced limits: knee"):
        TrajectoryNode(context=graph.context,
                       parameter_overrides=[Parameter("limits.enforce", value=True)])
