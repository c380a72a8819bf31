"""/exo/reference chunks read from their CDR bytes: the same samples and refusals as from
rclpy's message objects, on the fast path and off it."""
import math
import time

import pytest
from builtin_interfaces.msg import Duration
from rclpy.serialization import serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from exo_common.cdr import decode_joint_trajectory
from exo_trajectory import buffer
from exo_trajectory.buffer import MalformedReference, reference_samples, reference_samples_from_cdr
from exo_trajectory.messages import reference_message
from exo_trajectory.profiles import CgaStride

DT_NS = 1_000_000


def _chunk(count=3, frame_id="", names=("hip", "knee"), effort=(), value=0.25, step=DT_NS):
    msg = JointTrajectory(joint_names=list(names))
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1, 7 * DT_NS
    msg.points = [JointTrajectoryPoint(
        positions=[value + i, -value], velocities=[0.5, i * 0.1], accelerations=[-1.0, 2.0],
        effort=list(effort), time_from_start=Duration(sec=0, nanosec=i * step))
        for i in range(count)]
    return msg


def test_the_trajectory_nodes_chunk_reads_as_rclpys_message_does(monkeypatch):
    msg = reference_message(CgaStride(2.0, 0.5), 1500, 500, 0.001, DT_NS)
    expected = reference_samples(msg, DT_NS)

    def no_slow_path(_data):
        raise AssertionError("read point by point")

    monkeypatch.setattr(buffer, "decode_joint_trajectory", no_slow_path)
    assert reference_samples_from_cdr(serialize_message(msg), DT_NS) == expected
    assert expected[0] == 1500 and len(expected[1]) == 500


def _counting_slow_path(monkeypatch) -> list:
    """The calls of the point-by-point reader, counted."""
    calls = []

    def counted(data):
        calls.append(len(data))
        return decode_joint_trajectory(data)

    monkeypatch.setattr(buffer, "decode_joint_trajectory", counted)
    return calls


# "frame" moves the points to a payload offset of 0 mod 8, off the fast path's layout
@pytest.mark.parametrize("msg", [_chunk(frame_id="frame"), _chunk(effort=(1.0, 2.0))],
                         ids=["frame_id", "effort"])
def test_other_layouts_read_point_by_point_as_rclpys_message_does(msg, monkeypatch):
    slow = _counting_slow_path(monkeypatch)
    assert reference_samples_from_cdr(serialize_message(msg), DT_NS) == \
        reference_samples(msg, DT_NS)
    assert len(slow) == 1


def test_an_empty_chunk_reads_as_rclpys_message_does():
    msg = _chunk(count=0)
    assert reference_samples_from_cdr(serialize_message(msg), DT_NS) == \
        reference_samples(msg, DT_NS) == (1007, [])  # stamped 1.007 s


@pytest.mark.parametrize("frame_id", ["", "frame"], ids=["fast", "point_by_point"])
@pytest.mark.parametrize("msg, reason", [
    (dict(value=math.nan), "not finite"),
    (dict(value=math.inf), "not finite"),
    (dict(names=("knee", "hip")), "joint_names"),
    (dict(step=2 * DT_NS), "sample offset"),
], ids=["nan", "inf", "names", "off_grid"])
def test_a_malformed_chunk_is_refused_with_the_reason_rclpys_message_gets(msg, reason, frame_id):
    chunk = _chunk(frame_id=frame_id, **msg)
    with pytest.raises(MalformedReference, match=reason):
        reference_samples(chunk, DT_NS)
    with pytest.raises(MalformedReference, match=reason):
        reference_samples_from_cdr(serialize_message(chunk), DT_NS)


def test_a_chunk_of_the_wrong_size_is_refused():
    msg = _chunk()
    msg.points[1].velocities = [0.5]
    with pytest.raises(MalformedReference, match="2 positions, velocities"):
        reference_samples_from_cdr(serialize_message(msg), DT_NS)


@pytest.mark.parametrize("cut", [3, 20, 60, 200])
def test_truncated_bytes_are_refused_as_no_joint_trajectory(cut):
    data = serialize_message(_chunk())
    with pytest.raises(MalformedReference, match="not a JointTrajectory"):
        reference_samples_from_cdr(data[:cut], DT_NS)


def test_huge_finite_values_are_read_alike_on_both_paths():
    """Each value is checked, not their sum (which overflows)."""
    for frame_id in ("", "frame"):
        msg = _chunk(frame_id=frame_id, value=1e308)
        assert reference_samples_from_cdr(serialize_message(msg), DT_NS) == \
            reference_samples(msg, DT_NS)


def test_discarding_up_to_a_far_index_is_prompt_and_keeps_what_is_at_or_after_it():
    """A stamp of 2^31 - 1 s at 1 kHz is an index of ~2e12: one pass over the samples held,
    not one step per index skipped."""
    held = buffer.ReferenceBuffer()
    held.add(0, [(float(k),) * 6 for k in range(5)])
    held.discard_before(2)  # the usual step: what is below goes, the rest stays
    assert (held.get(1), held.get(2), len(held)) == (None, (2.0,) * 6, 3)
    far = (2**31 - 1) * 1000
    started = time.perf_counter()
    held.discard_before(far)
    assert time.perf_counter() - started < 0.1
    assert len(held) == 0
    held.add(far - 1, [(1.0,) * 6, (2.0,) * 6])  # below the new lowest: dropped
    assert (held.get(far - 1), held.get(far)) == (None, (2.0,) * 6)
