"""Reading bags: a damaged or foreign bag is one BagError line; a bug keeps its traceback."""
import json

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from exo_analysis import bag as bag_module
from exo_analysis import series as series_module
from exo_analysis.bag import BagError, NotABag, bag_metrics
from exo_analysis.series import read_series
from exo_common.cdr import JointStateEncoder
from exo_common.errors import UsageError

DT_NS = 1_000_000
SAMPLES = 5
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _reference(samples: int):
    """One /exo/reference message of ``samples`` samples from sample 0."""
    ts = TYPESTORE.types
    point = ts["trajectory_msgs/msg/JointTrajectoryPoint"]
    duration = ts["builtin_interfaces/msg/Duration"]
    points = [point(positions=np.array([0.1 * k, -0.1 * k]), velocities=np.zeros(2),
                    accelerations=np.zeros(2), effort=np.zeros(0),
                    time_from_start=duration(sec=0, nanosec=k * DT_NS)) for k in range(samples)]
    header = ts["std_msgs/msg/Header"](stamp=ts["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                       frame_id="")
    msg = ts["trajectory_msgs/msg/JointTrajectory"](header=header, joint_names=["hip", "knee"],
                                                    points=points)
    return TYPESTORE.serialize_cdr(msg, "trajectory_msgs/msg/JointTrajectory")


def _write_bag(path, custom=None, reference=None, samples=SAMPLES):
    """A bag as exo run --bag writes it: states, commands and the reference of ``samples``
    samples, and the custom data (``custom`` replaces entries)."""
    data = {"exo.dt": "0.001", "exo.scenario": "paper_nominal", "exo.controller": "pd_adrc",
            "exo.mode": "lockstep", "exo.parameters": json.dumps({"exo_plant": {}})}
    data.update(custom or {})
    encoder = JointStateEncoder(("hip", "knee"))
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for key, value in data.items():
            writer.set_custom_data(key, value)
        states = writer.add_connection("/joint_states", "sensor_msgs/msg/JointState",
                                       typestore=TYPESTORE)
        commands = writer.add_connection("/joint_command", "sensor_msgs/msg/JointState",
                                         typestore=TYPESTORE)
        references = writer.add_connection("/exo/reference",
                                           "trajectory_msgs/msg/JointTrajectory",
                                           typestore=TYPESTORE)
        writer.write(references, 0, reference if reference is not None else _reference(samples))
        for k in range(samples):
            writer.write(states, k * DT_NS, bytes(encoder.encode(
                0, k * DT_NS, (0.1 * k + 0.01, -0.1 * k), (0.0, 0.0), (1.0, 2.0))))
            writer.write(commands, k * DT_NS, bytes(encoder.encode(
                0, k * DT_NS, (), (), (1.0, 2.0))))
    return path


def test_bag_metrics_reads_a_recorded_bag(tmp_path):
    summary = bag_metrics(_write_bag(tmp_path / "bag"))
    assert summary["samples"] == SAMPLES
    assert summary["joints"]["hip"]["max_abs_error"] == pytest.approx(0.01)


def test_read_series_reads_a_recorded_bag(tmp_path):
    series = read_series(_write_bag(tmp_path / "bag"))
    assert len(series.t) == SAMPLES and series.reference[3][0] == pytest.approx(0.3)


@pytest.mark.parametrize("read", [bag_metrics, read_series])
def test_a_directory_that_is_no_bag_is_a_usage_error(tmp_path, read):
    with pytest.raises(NotABag, match="not a rosbag2 bag") as caught:
        read(tmp_path)
    assert isinstance(caught.value, UsageError) and isinstance(caught.value, BagError)


@pytest.mark.parametrize("read", [bag_metrics, read_series])
def test_a_damaged_bag_is_one_bag_error(tmp_path, read):
    path = _write_bag(tmp_path / "bag")
    (mcap,) = path.glob("*.mcap")
    mcap.write_bytes(mcap.read_bytes()[:100])
    with pytest.raises(BagError, match="cannot read the bag") as caught:
        read(path)
    assert not isinstance(caught.value, UsageError)


@pytest.mark.parametrize("read", [bag_metrics, read_series])
def test_a_reference_that_cannot_be_deserialized_is_one_bag_error(tmp_path, read):
    path = _write_bag(tmp_path / "bag", reference=_reference(SAMPLES)[:30])
    with pytest.raises(BagError, match="cannot read the bag"):
        read(path)


@pytest.mark.parametrize("read", [bag_metrics, read_series])
@pytest.mark.parametrize("dt", ["fast", "0", "-0.001", "nan"])
def test_a_recorded_period_that_is_not_one_is_a_bag_error(tmp_path, read, dt):
    with pytest.raises(BagError, match=f"exo.dt '{dt}'"):
        read(_write_bag(tmp_path / "bag", {"exo.dt": dt}))


def test_recorded_parameters_that_are_not_json_are_a_bag_error(tmp_path):
    with pytest.raises(BagError, match="exo.parameters .* not JSON"):
        read_series(_write_bag(tmp_path / "bag", {"exo.parameters": "{nodes"}))


@pytest.mark.parametrize("read, module, step", [
    (bag_metrics, bag_module, "take_state_message"),      # computing the indices
    (read_series, series_module, "reference_samples"),    # reading the series
])
@pytest.mark.parametrize("error", [KeyError(3), IndexError("list index out of range")])
def test_a_bug_while_reading_keeps_its_own_exception(tmp_path, monkeypatch, read, module, step,
                                                     error):
    path = _write_bag(tmp_path / "bag")

    def broken(*_args):
        raise error

    monkeypatch.setattr(module, step, broken)
    with pytest.raises(type(error)) as caught:
        read(path)
    assert not isinstance(caught.value, BagError)


@pytest.mark.parametrize("read", [bag_metrics, read_series])
@pytest.mark.parametrize("failure", [UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid"),
                                     __import__("struct").error("unpack requires 8 bytes")])
def test_a_storage_file_that_rosbags_cannot_decode_while_opening_is_one_bag_error(
        tmp_path, monkeypatch, read, failure):
    """rosbags decodes an MCAP's records while it opens; damaged bytes can fail there."""
    path = _write_bag(tmp_path / "bag")

    def damaged(self):
        raise failure

    monkeypatch.setattr(bag_module.Reader, "open", damaged)
    with pytest.raises(BagError, match="cannot read the bag: damaged storage") as caught:
        read(path)
    assert "\n" not in str(caught.value)


def test_a_malformed_metadata_file_is_one_line(tmp_path):
    path = _write_bag(tmp_path / "bag")
    (path / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: [9\n")
    with pytest.raises(BagError) as caught:
        bag_metrics(path)
    assert "\n" not in str(caught.value) and str(caught.value).startswith(f"{path}: ")
