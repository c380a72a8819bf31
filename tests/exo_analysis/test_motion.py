"""Pictures of the motion: the strip's poses are the leg's points, the ghost is the
reference, the GIF has a frame every 40 ms, bad arrays are refused, exo plot writes both."""
import json
import math

import numpy as np
import pytest
from PIL import Image

from exo_analysis import motion
from exo_analysis.motion import MotionError, motion_gif, stick_strip, strip_figure
from exo_analysis.series import read_series
from exo_common.errors import ExoError
from exo_plant.kinematics import leg_points
from tests.cliutil import exo
from tests.exo_analysis.test_bag import _write_bag

L1, L2 = 0.5, 0.4
DT = 0.001


def _run(seconds: float, shift: float = 0.0):
    """(times, q, reference) of a run of ``seconds`` at DT: a swinging leg, and the
    reference ``shift`` rad off it on both joints."""
    times = np.arange(int(round(seconds / DT))) * DT
    q = np.column_stack([0.4 * np.sin(3.0 * times), -0.6 + 0.5 * np.cos(2.0 * times)])
    return times, q, q + shift


def _legs(fig, gid):
    return [line for ax in fig.axes for line in ax.lines if line.get_gid() == gid]


def _leg_of(line):
    """(knee_x, knee_z, foot_x, foot_z) of a drawn leg, relative to its hip."""
    x, z = line.get_xdata(), line.get_ydata()
    assert z[0] == 0.0  # the hip
    return x[1] - x[0], z[1], x[2] - x[0], z[2]


def test_the_strip_has_a_pose_every_quarter_second_at_the_leg_s_points():
    times, q, reference = _run(2.1, shift=0.05)  # 0 .. 2.099 s: poses at 0, 0.25, .. 2.0
    fig = strip_figure(times, q, reference, L1, L2)
    measured = _legs(fig, "measured")
    assert len(measured) == 9 and len(_legs(fig, "reference")) == 9
    assert len(fig.axes) == 2  # 8 poses a row, then the ninth
    for i, line in enumerate(measured):
        k = 250 * i
        assert _leg_of(line) == pytest.approx(leg_points(L1, L2, *q[k]), abs=1e-12), i
    labels = [text.get_text() for ax in fig.axes for text in ax.texts]
    assert labels == [f"{0.25 * i:.2f} s" for i in range(9)]


def test_an_hours_strip_keeps_64_poses_a_whole_multiple_of_the_period_apart():
    times = np.arange(0.0, 3600.0, 0.01)  # an hour (sampled at 100 Hz to keep the test light)
    q = np.column_stack([0.3 * np.sin(times), -0.5 + 0.2 * np.cos(times)])
    fig = strip_figure(times, q, q, L1, L2)
    measured = _legs(fig, "measured")
    assert len(measured) == 64 == motion.MAX_POSES
    labels = [float(text.get_text().split()[0]) for ax in fig.axes for text in ax.texts]
    assert labels[:3] == [0.0, 56.25, 112.5]  # 14401 quarter seconds: every 225th of them
    assert fig.get_figheight() * 110 < 2 ** 16  # save_figure's dpi: matplotlib's limit
    assert "the leg every 56.25 s" in fig.texts[0].get_text()


@pytest.mark.parametrize("seconds, every", [(8.0, 0.04), (30.0, 0.04), (30.04, 0.08),
                                            (3600.0, 4.8)])
def test_the_gif_keeps_at_most_750_frames_spaced_a_whole_multiple_of_40_ms(seconds, every):
    times = np.arange(int(round(seconds / 0.01))) * 0.01
    assert motion._period(times, motion.FRAME_EVERY, motion.MAX_FRAMES) == pytest.approx(every)
    assert len(motion._every(times, every)) <= motion.MAX_FRAMES


def test_times_summed_sample_by_sample_still_put_each_pose_on_its_sample():
    times, q, reference = _run(2.0)
    summed = np.cumsum(np.full(len(times), DT)) - DT  # off k DT in the last bits
    assert not np.array_equal(summed[::250], times[::250])
    fig = strip_figure(summed, q, reference, L1, L2)
    for i, line in enumerate(_legs(fig, "measured")):
        assert _leg_of(line) == pytest.approx(leg_points(L1, L2, *q[250 * i]), abs=1e-12), i


def test_the_poses_of_a_row_do_not_overlap():
    times, q, reference = _run(2.0, shift=0.3)
    fig = strip_figure(times, q, reference, L1, L2)
    lines = _legs(fig, "measured") + _legs(fig, "reference")
    spans = sorted((line.get_xdata().min(), line.get_xdata().max(), line.get_xdata()[0])
                   for line in lines)
    by_hip = {}
    for low, high, hip in spans:
        by_hip.setdefault(round(hip, 9), []).append((low, high))
    columns = sorted(by_hip)
    assert len(columns) == 8
    for left, right in zip(columns, columns[1:], strict=False):
        assert max(h for _, h in by_hip[left]) < min(lo for lo, _ in by_hip[right])


def test_the_ghost_is_the_reference_and_follows_it():
    times, q, reference = _run(1.0)
    same = strip_figure(times, q, reference, L1, L2)
    off = strip_figure(times, q, reference + [0.2, -0.3], L1, L2)
    for a, b in zip(_legs(same, "measured"), _legs(off, "measured"), strict=True):
        assert _leg_of(a) == _leg_of(b)  # at their hips (the spacing follows the reach)
    for i, (a, b) in enumerate(zip(_legs(same, "reference"), _legs(off, "reference"),
                                   strict=True)):
        k = 250 * i
        assert _leg_of(a) == pytest.approx(leg_points(L1, L2, *q[k]), abs=1e-12)
        assert _leg_of(b) == pytest.approx(
            leg_points(L1, L2, q[k, 0] + 0.2, q[k, 1] - 0.3), abs=1e-12)
        assert not np.allclose(_leg_of(a), _leg_of(b))


def test_a_missing_sample_moves_its_pose_to_the_next_sample():
    times, q, reference = _run(1.0)
    kept = np.flatnonzero(~np.isin(np.arange(len(times)), [500, 501]))
    fig = strip_figure(times[kept], q[kept], reference[kept], L1, L2)
    assert _leg_of(_legs(fig, "measured")[2]) == pytest.approx(
        leg_points(L1, L2, *q[502]), abs=1e-12)


def test_the_gif_has_a_frame_every_40_ms_at_25_fps(tmp_path):
    times, q, reference = _run(1.0, shift=0.1)  # 0 .. 0.999 s: frames at 0, 0.04, .. 0.96
    path = motion_gif(times, q, reference, L1, L2, tmp_path / "sub" / "run.gif", "a run")
    with Image.open(path) as gif:
        assert gif.format == "GIF" and gif.n_frames == 25
        assert gif.size == tuple(round(side * motion.GIF_DPI) for side in motion.GIF_SIZE)
        assert gif.info["duration"] == 40 and gif.info["loop"] == 0
        gif.seek(0)
        first = np.asarray(gif.convert("RGB"))
        gif.seek(12)
        assert not np.array_equal(first, np.asarray(gif.convert("RGB")))


def test_the_strip_is_written_as_a_png(tmp_path):
    times, q, reference = _run(1.0)
    path = stick_strip(times, q, reference, L1, L2, tmp_path / "strip.png", "a run")
    with Image.open(path) as image:
        assert image.format == "PNG" and min(image.size) > 100


BAD_INPUTS = [
    ("empty", lambda t, q, r: ([], np.zeros((0, 2)), np.zeros((0, 2))), "non-empty"),
    ("q shorter", lambda t, q, r: (t, q[:-1], r), r"q: expected shape \(1000, 2\)"),
    ("reference of one joint", lambda t, q, r: (t, q, r[:, 0]),
     r"reference: expected shape \(1000, 2\)"),
    ("a NaN", lambda t, q, r: (t, np.where(t[:, None] > 0.5, np.nan, q), r),
     "q: holds values that are not finite"),
    ("time running back", lambda t, q, r: (t[::-1], q, r), "strictly increasing"),
]


@pytest.mark.parametrize("draw", ["strip", "gif"])
@pytest.mark.parametrize("name, bad, message", BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_arrays_that_are_no_run_are_refused_in_one_line(tmp_path, draw, name, bad, message):
    times, q, reference = bad(*_run(1.0))
    with pytest.raises(MotionError, match=message) as caught:
        if draw == "strip":
            stick_strip(times, q, reference, L1, L2, tmp_path / "x.png")
        else:
            motion_gif(times, q, reference, L1, L2, tmp_path / "x.gif")
    assert isinstance(caught.value, ExoError) and isinstance(caught.value, ValueError)
    assert "\n" not in str(caught.value)
    assert not list(tmp_path.iterdir())  # nothing written


@pytest.mark.parametrize("lengths", [(0.0, L2), (L1, -0.4), (L1, math.nan)])
def test_a_link_that_is_no_length_is_refused(lengths):
    with pytest.raises(MotionError, match="expected a link length > 0 m"):
        strip_figure(*_run(1.0), *lengths)


def test_a_recorded_run_is_drawn_with_the_links_its_bag_recorded(tmp_path, monkeypatch):
    bag = _write_bag(tmp_path / "bag", samples=300, custom={"exo.parameters": json.dumps(
        {"exo_plant": {"model.L1": 0.45, "model.L2": 0.35}})})
    drawn = []
    monkeypatch.setattr(motion, "save_figure", lambda fig, path, bottom: drawn.append(fig))
    motion.series_strip(read_series(bag), tmp_path / "strip.png", "a run")
    knee_x, knee_z, foot_x, foot_z = _leg_of(_legs(drawn[0], "measured")[1])
    assert math.hypot(knee_x, knee_z) == pytest.approx(0.45)
    assert math.hypot(foot_x - knee_x, foot_z - knee_z) == pytest.approx(0.35)


@pytest.mark.e2e
def test_exo_plot_writes_the_strip_and_the_gif_beside_the_figures(tmp_path):
    bag = _write_bag(tmp_path / "bag", samples=600)  # 0.6 s: poses at 0, 0.25, 0.5 s
    result = exo("plot", str(bag))
    assert result.returncode == 0, result.stderr
    figures = tmp_path / "bag_figures"
    assert f"wrote {figures / 'motion_strip.png'}" in result.stdout.splitlines()
    assert result.stdout.splitlines()[-1] == f"wrote {figures / 'motion.gif'}"
    with Image.open(figures / "motion_strip.png") as strip:
        assert strip.format == "PNG" and min(strip.size) > 100
    with Image.open(figures / "motion.gif") as gif:
        assert gif.n_frames == 15  # 0, 0.04, .. 0.56 s
