"""Pictures of a run's motion: the leg as a stick figure, measured and reference.

``exo plot`` writes a strip of poses every POSE_EVERY seconds and an animated GIF of the
run; ``exo paper`` the strip of its nominal runs. The leg is drawn in the sagittal plane
(x forward, z up, the hip at the origin) by :func:`exo_plant.kinematics.leg_points`. The
drawing functions take arrays (times, measured and reference joint angles, link lengths),
so they draw any run, recorded or not; :func:`run_pictures` and :func:`series_strip` take
them from a bag's :class:`~exo_analysis.series.RunSeries`.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib.animation import PillowWriter
from matplotlib.figure import Figure

from exo_common.errors import ExoError
from exo_common.ops import ARRAY
from exo_plant.kinematics import leg_points

from .plots import LABELS, save_figure

POSE_EVERY = 0.25       # s between the strip's poses
POSES_PER_ROW = 8       # 2 s a row: one stride of cga_stride per row
FRAME_EVERY = 0.04      # s of the run between the GIF's frames, played at 25 fps: real time
# a long run keeps these counts by spacing poses and frames wider (whole multiples of the
# periods above, said in the title): 16 s of poses and 30 s of frames at the periods;
# an hour's run would otherwise draw a strip past matplotlib's 2^16 px and hold 90,000
# frames (15 GB) in the GIF writer
MAX_POSES = 64
MAX_FRAMES = 750
STRIP_WIDTH = 10.0      # in
PAD = 0.06              # of the leg's length, around the drawn legs
GIF_SIZE = (3.0, 3.0)   # in, at GIF_DPI: 240 x 240 px
GIF_DPI = 80
# k dt and i * POSE_EVERY can differ in their last bits: a sample this close is on time
TIME_TOLERANCE = 1e-9   # s
MEASURED = dict(color="tab:blue", lw=2.0, marker="o", ms=3.5, solid_capstyle="round")
# wide and light behind the measured leg: a halo around it where the leg is on the
# reference, beside it where it is not
GHOST = dict(color="0.55", lw=6.0, alpha=0.35, marker="o", ms=8.0, mew=0.0,
             solid_capstyle="round", solid_joinstyle="round")


class MotionError(ExoError, ValueError):
    """Arrays a picture of the motion cannot be drawn from; one line."""


def _checked(times, q, reference, L1: float, L2: float):
    """``times`` (N,), ``q`` and ``reference`` (N, 2) as float arrays, or MotionError."""
    times = np.asarray(times, dtype=float)
    q, reference = np.asarray(q, dtype=float), np.asarray(reference, dtype=float)
    if times.ndim != 1 or times.size == 0:
        raise MotionError(f"times: expected a non-empty 1-D array, got shape {times.shape}")
    for name, values in (("q", q), ("reference", reference)):
        if values.shape != (times.size, 2):
            raise MotionError(f"{name}: expected shape ({times.size}, 2), hip and knee at each "
                              f"of the {times.size} times, got {values.shape}")
    for name, values in (("times", times), ("q", q), ("reference", reference)):
        if not np.all(np.isfinite(values)):
            raise MotionError(f"{name}: holds values that are not finite")
    if np.any(np.diff(times) <= 0.0):
        raise MotionError("times: expected strictly increasing sample times")
    for name, length in (("L1", L1), ("L2", L2)):
        if not (math.isfinite(length) and length > 0.0):
            raise MotionError(f"{name}: expected a link length > 0 m, got {length!r}")
    return times, q, reference


def _every(times: np.ndarray, period: float) -> np.ndarray:
    """Indices of the first sample at or after each multiple of ``period`` from the first
    sample (a sample missing from a bag moves its pose to the next one)."""
    count = int(math.floor((times[-1] - times[0] + TIME_TOLERANCE) / period)) + 1
    targets = times[0] + period * np.arange(count)
    return np.unique(np.searchsorted(times, targets - TIME_TOLERANCE))


def _period(times: np.ndarray, period: float, most: int) -> float:
    """``period``, or its smallest whole multiple that gives at most ``most`` poses over
    ``times``."""
    count = int(math.floor((times[-1] - times[0] + TIME_TOLERANCE) / period)) + 1
    return period * math.ceil(count / most)


def _legs(L1: float, L2: float, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, z), each (n, 3): hip, knee and foot of each of the n poses ``q`` (n, 2)."""
    knee_x, knee_z, foot_x, foot_z = leg_points(L1, L2, q[:, 0], q[:, 1], ops=ARRAY)
    hip = np.zeros(len(q))
    return np.stack([hip, knee_x, foot_x], axis=1), np.stack([hip, knee_z, foot_z], axis=1)


def _extent(*coordinates: np.ndarray) -> tuple[float, float]:
    """(lowest, highest) of every coordinate given and the hip's 0."""
    return (min(0.0, *(float(c.min()) for c in coordinates)),
            max(0.0, *(float(c.max()) for c in coordinates)))


class _Poses(NamedTuple):
    """The legs to draw, one row per pose: x and z (n, 3) of hip, knee and foot."""

    times: np.ndarray      # (n,) s, each pose's sample time
    measured: tuple[np.ndarray, np.ndarray]
    reference: tuple[np.ndarray, np.ndarray]
    x: tuple[float, float]  # extent of every pose, measured and reference, and the hip
    z: tuple[float, float]
    pad: float             # m


def _poses(times, q, reference, L1: float, L2: float, period: float,
           most: int) -> tuple[_Poses, float]:
    """The poses every ``period`` s of a run, or every whole multiple of it that gives at
    most ``most`` (arguments as :func:`strip_figure`'s); and that period."""
    times, q, reference = _checked(times, q, reference, L1, L2)
    period = _period(times, period, most)
    at = _every(times, period)
    (mx, mz), (rx, rz) = _legs(L1, L2, q[at]), _legs(L1, L2, reference[at])
    return _Poses(times[at], (mx, mz), (rx, rz), _extent(mx, rx), _extent(mz, rz),
                  PAD * (L1 + L2)), period


def strip_figure(times, q, reference, L1: float, L2: float, title: str = "") -> Figure:
    """The strip: a pose every POSE_EVERY s from the first sample (at most MAX_POSES: a
    longer run's poses are a whole multiple of it apart), left to right, POSES_PER_ROW a
    row; the measured leg ``q`` solid, the ``reference`` ghosted behind it, each pose
    labelled with its sample's time. ``q`` and ``reference`` are (N, 2) hip and knee
    angles in rad at ``times`` (N,) s; L1, L2 the thigh and shank in m.

    Each pose's legs are Line2D of hip, knee and foot (gid "measured" or "reference"),
    offset along x by the column's spacing: wide enough that no two poses overlap."""
    poses, every = _poses(times, q, reference, L1, L2, POSE_EVERY, MAX_POSES)
    (mx, mz), (rx, rz), (low_x, high_x), (low_z, high_z), pad = poses[1:]
    spacing = high_x - low_x + 2.0 * pad
    label_room = 3.0 * pad  # above the highest point, for the time labels
    x_span = (POSES_PER_ROW - 1) * spacing + high_x - low_x + 2.0 * pad
    z_span = high_z - low_z + pad + label_room
    rows = math.ceil(len(poses.times) / POSES_PER_ROW)
    fig = Figure(figsize=(STRIP_WIDTH, STRIP_WIDTH * z_span / x_span * rows + 1.0))
    axes = fig.subplots(rows, 1, squeeze=False)[:, 0]
    for i, t in enumerate(poses.times):
        ax, offset = axes[i // POSES_PER_ROW], (i % POSES_PER_ROW) * spacing
        first = i == 0  # one legend entry each
        ax.plot(rx[i] + offset, rz[i], gid="reference",
                label="reference" if first else "_nolegend_", **GHOST)
        ax.plot(mx[i] + offset, mz[i], gid="measured",
                label="measured" if first else "_nolegend_", **MEASURED)
        ax.text(offset, high_z + pad, f"{t:.2f} s", ha="center", va="bottom", fontsize=8)
    for ax in axes:  # every row on the same scale, so columns line up
        ax.set_xlim(low_x - pad, low_x - pad + x_span)
        ax.set_ylim(low_z - pad, high_z + label_room)
        ax.set_aspect("equal")
        ax.axis("off")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=2, fontsize=8,
               frameon=False)
    fig.suptitle(f"{title}\nthe leg every {every:g} s, left to right, "
                 f"{POSES_PER_ROW * every:g} s a row (hip at the top, foot forward to "
                 f"the right; thigh {L1:g} m, shank {L2:g} m)".strip(), fontsize=9)
    return fig


def stick_strip(times, q, reference, L1: float, L2: float, path: Path,
                title: str = "") -> Path:
    """:func:`strip_figure` written to ``path`` (a PNG, as the other figures)."""
    fig = strip_figure(times, q, reference, L1, L2, title)
    return save_figure(fig, path, bottom=0.3 / fig.get_figheight())  # the legend's line


def motion_gif(times, q, reference, L1: float, L2: float, path: Path,
               title: str = "") -> Path:
    """An animated GIF of the run: a frame every FRAME_EVERY s of it, played at that
    rate (at most MAX_FRAMES: a longer run's frames are a whole multiple of it apart, played
    faster than real time, which the title says), the measured leg solid over the reference
    ghosted, and the sample's time. Arguments as :func:`strip_figure`'s."""
    poses, every = _poses(times, q, reference, L1, L2, FRAME_EVERY, MAX_FRAMES)
    if every > FRAME_EVERY:
        title = f"{title} ({every / FRAME_EVERY:g}x real time)".strip()
    (mx, mz), (rx, rz), (low_x, high_x), (low_z, high_z), pad = poses[1:]
    fig = Figure(figsize=GIF_SIZE)
    ax = fig.subplots()
    ghost, = ax.plot(rx[0], rz[0], label="reference", **GHOST)
    leg, = ax.plot(mx[0], mz[0], label="measured", **MEASURED)
    clock = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=8)
    ax.set_xlim(low_x - pad, high_x + pad)
    ax.set_ylim(low_z - pad, high_z + 3.0 * pad)  # room for the time
    ax.set_aspect("equal")
    ax.axis("off")
    ax.legend(loc="upper right", fontsize=7, frameon=False)
    # fixed margins and a figure title: tight_layout and an axes title would each cost
    # a layout pass at every frame
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.9)
    fig.suptitle(title, fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    # each frame differs at least in its time label, so Pillow merges none of them
    writer = PillowWriter(fps=round(1.0 / FRAME_EVERY))
    with writer.saving(fig, path, GIF_DPI):
        for i, t in enumerate(poses.times):
            ghost.set_data(rx[i], rz[i])
            leg.set_data(mx[i], mz[i])
            clock.set_text(f"t = {t:.2f} s")
            writer.grab_frame()
    return path


def _angles(series) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(q, reference angles, L1, L2) of a RunSeries: the links of the plant parameters
    its bag recorded."""
    model = series.plant().model.params
    return series.q, series.reference[:, [0, 3]], model.L1, model.L2


def series_strip(series, path: Path, title: str) -> Path:
    """:func:`stick_strip` of a recorded run."""
    q, reference, L1, L2 = _angles(series)
    return stick_strip(series.t, q, reference, L1, L2, path, title)


def run_pictures(series, out: Path) -> list[Path]:
    """``exo plot``'s pictures of the motion: motion_strip.png and motion.gif in ``out``."""
    q, reference, L1, L2 = _angles(series)
    name = f"{series.scenario} {LABELS.get(series.controller, series.controller)}"
    return [series_strip(series, out / "motion_strip.png", f"{name} ({series.mode})"),
            motion_gif(series.t, q, reference, L1, L2, out / "motion.gif", name)]
