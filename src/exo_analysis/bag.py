"""Indices recomputed from a recorded bag alone (``exo bag-metrics``).

Reads /joint_states and /exo/reference with rosbags and feeds them, in
recorded order, to the same :class:`~exo_metrics.stream.MetricsStream` the
metrics node uses, so the numbers equal the live ones for the same samples.
"""
from __future__ import annotations

import contextlib
import json
import math
import struct
from pathlib import Path

import yaml
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from exo_common.errors import ExoError, UsageError
from exo_common.guard import MessageGuard
from exo_common.stamps import dt_to_ns
from exo_metrics.stream import MetricsStream, take_state_message
from exo_trajectory.buffer import MalformedReference, reference_samples


class BagError(ExoError, ValueError):
    """A bag this project cannot read: damaged, or not recorded by exo run; one line."""


class NotABag(UsageError, BagError):
    """The path given is not a rosbag2 bag at all."""


def custom_data(path: Path) -> dict[str, str]:
    """The custom_data of a bag's metadata.yaml (what exo run recorded about the run)."""
    info = yaml.safe_load((path / "metadata.yaml").read_text()) or {}
    return (info.get("rosbag2_bagfile_information") or {}).get("custom_data") or {}


def recorded_dt(path: Path, custom: dict[str, str]) -> float | None:
    """The sample period in s that exo run recorded in the custom data (None if absent)."""
    text = custom.get("exo.dt")
    if text is None:
        return None
    try:
        dt = float(text)
    except ValueError:
        dt = math.nan
    if not (math.isfinite(dt) and dt_to_ns(dt) > 0):
        raise BagError(f"{path}: exo.dt {text!r} in the custom data is not a sample period")
    return dt


def recorded_parameters(path: Path, custom: dict[str, str]) -> dict:
    """Every node's parameters, as exo run recorded them in the custom data."""
    if "exo.parameters" not in custom:
        raise BagError(f"{path}: not recorded by exo run --bag (no exo.parameters)")
    try:
        return json.loads(custom["exo.parameters"])
    except json.JSONDecodeError as err:
        raise BagError(f"{path}: exo.parameters in the custom data is not JSON: {err}") from None


def _dt_ns(path: Path, reader: Reader, typestore) -> int:
    """The sample period: recorded in the bag's custom data, else the reference's spacing."""
    dt = recorded_dt(path, custom_data(path))
    if dt is not None:
        return dt_to_ns(dt)
    for connection, _, data in reader.messages(
            [c for c in reader.connections if c.topic == "/exo/reference"]):
        msg = typestore.deserialize_cdr(data, connection.msgtype)
        if len(msg.points) > 1:
            t = msg.points[1].time_from_start
            spacing = t.sec * 1_000_000_000 + t.nanosec
            if spacing > 0:
                return spacing
    raise BagError(f"{path}: cannot tell the sample period: no exo.dt and no /exo/reference "
                   "with two points")


@contextlib.contextmanager
def reading(path: Path):
    """What the readers raise on a damaged bag (rosbags' ReaderError and SerdeError, a
    YAMLError from metadata.yaml) becomes one BagError line; anything else is a bug and
    keeps its traceback."""
    if not (path / "metadata.yaml").is_file():
        raise NotABag(f"{path}: not a rosbag2 bag (no metadata.yaml)")
    try:
        yield
    except (ReaderError, SerdeError, yaml.YAMLError) as err:
        raise BagError(f"{path}: cannot read the bag: {_first_line(err)}") from None


@contextlib.contextmanager
def open_reader(path: Path):
    """A rosbags Reader of ``path``, open in the block. A damaged storage file can make
    rosbags fail in its own decoding while it opens (UnicodeDecodeError, struct.error):
    that is a damaged bag too, one BagError line; the same errors later, in our code, keep
    their traceback."""
    reader = Reader(path)
    try:
        reader.open()
    except (UnicodeDecodeError, struct.error) as err:
        raise BagError(f"{path}: cannot read the bag: damaged storage ({err})") from None
    try:
        yield reader
    finally:
        reader.close()


def _first_line(err: Exception) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def bag_metrics(path: Path) -> dict:
    """{"samples", "first_sample", "lost_samples", "dt", "joints": {...}} from a bag."""
    with reading(path):
        return _bag_metrics(path)


def _bag_metrics(path: Path) -> dict:
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with open_reader(path) as reader:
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
