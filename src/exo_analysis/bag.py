"""Indices recomputed from a recorded bag alone (``exo bag-metrics``).

Reads /joint_states and /exo/reference with rosbags and feeds them, in
recorded order, to the same :class:`~exo_metrics.stream.MetricsStream` the
metrics node uses, so the numbers equal the live ones for the same samples.
"""
from __future__ import annotations

import contextlib
from pathlib import Path

import yaml
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.typesys import Stores, get_typestore

from exo_common.cdr import CdrError
from exo_common.guard import MessageGuard
from exo_common.stamps import dt_to_ns
from exo_metrics.stream import MetricsStream, take_state_message
from exo_trajectory.buffer import MalformedReference, reference_samples


class BagError(ValueError):
    """Not a bag this project can read; one line."""


def custom_data(path: Path) -> dict[str, str]:
    """The custom_data of a bag's metadata.yaml (what exo run recorded about the run)."""
    info = yaml.safe_load((path / "metadata.yaml").read_text()) or {}
    return (info.get("rosbag2_bagfile_information") or {}).get("custom_data") or {}


def _dt_ns(path: Path, reader: Reader, typestore) -> int:
    """The sample period: recorded in the bag's custom data, else the reference's spacing."""
    custom = custom_data(path)
    if "exo.dt" in custom:
        return dt_to_ns(float(custom["exo.dt"]))
    for connection, _, data in reader.messages(
            [c for c in reader.connections if c.topic == "/exo/reference"]):
        msg = typestore.deserialize_cdr(data, connection.msgtype)
        if len(msg.points) > 1:
            t = msg.points[1].time_from_start
            return t.sec * 1_000_000_000 + t.nanosec
    raise BagError("cannot tell the sample period: no exo.dt and no /exo/reference")


@contextlib.contextmanager
def reading(path: Path):
    """Whatever a damaged or foreign bag makes a reader raise becomes one BagError line."""
    if not (path / "metadata.yaml").is_file():
        raise BagError(f"{path}: not a rosbag2 bag (no metadata.yaml)")
    try:
        yield
    except BagError:
        raise
    except (ReaderError, CdrError, yaml.YAMLError, KeyError, IndexError, ValueError) as err:
        raise BagError(f"{path}: cannot read the bag: {err}") from None


def bag_metrics(path: Path) -> dict:
    """{"samples", "first_sample", "lost_samples", "dt", "joints": {...}} from a bag."""
    with reading(path):
        return _bag_metrics(path)


def _bag_metrics(path: Path) -> dict:
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(path) as reader:
        topics = {c.topic for c in reader.connections}
        for needed in ("/joint_states", "/exo/reference"):
            if needed not in topics:
                raise BagError(f"{path}: no {needed} recorded")
        dt_ns = _dt_ns(path, reader, typestore)
        stream = MetricsStream(dt_ns * 1e-9)
        guard = MessageGuard(dt_ns, need_position=True, need_effort=True)
        refused_references = 0
        wanted = [c for c in reader.connections if c.topic in ("/joint_states", "/exo/reference")]
        for connection, _, data in reader.messages(wanted):
            if connection.topic == "/joint_states":  # checked as the metrics node checks them
                take_state_message(stream, guard, data)
            else:
                try:  # checked as the nodes check them
                    stream.add_reference(*reference_samples(
                        typestore.deserialize_cdr(data, connection.msgtype), dt_ns))
                except MalformedReference:
                    refused_references += 1
    summary = stream.summary()
    if guard.refused_total:  # e.g. what a faulty node published into the recorded graph
        summary["refused_messages"] = dict(guard.refused)
    if refused_references:
        summary["refused_references"] = refused_references
    return summary
