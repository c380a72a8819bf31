"""Golden values of the indices on analytic signals, with dt-aware tolerances."""
import math

import pytest

from exo_metrics.accumulator import MetricsAccumulator

DT = 0.001
T = 2.0
N = int(round(T / DT))


def _run(error, torque):
    metrics = MetricsAccumulator(DT)
    for k in range(N):
        t = k * DT
        metrics.update(error(t), -error(t), torque(t), 2.0 * torque(t))
    return metrics.result()


def test_error_indices_of_a_sine_over_whole_periods():
    a, w = 0.2, 2 * math.pi  # two full periods
    result = _run(lambda t: a * math.sin(w * t), lambda t: 0.0)
    for joint in ("hip", "knee"):
        r = result[joint]
        # Riemann sums of smooth periodic functions over whole periods are very accurate;
        # |sin| has kinks, so IAE is allowed O(a w dt^2) per kink
        assert r["iae"] == pytest.approx(a * T * 2 / math.pi, abs=4 * a * w * DT ** 2 * 4)
        assert r["ise"] == pytest.approx(a * a * T / 2, abs=1e-12)
        assert r["rmse"] == pytest.approx(a / math.sqrt(2), abs=1e-12)
        assert r["max_abs_error"] == pytest.approx(a, abs=a * (w * DT) ** 2)


def test_effort_indices_of_a_ramp():
    result = _run(lambda t: 0.0, lambda t: 3.0 * t)
    r = result["hip"]
    # left Riemann sum of 3t on [0, T): 3 T^2 / 2 - 3 T dt / 2, exactly
    assert r["iau"] == pytest.approx(1.5 * T * T - 1.5 * T * DT, rel=1e-12)
    assert result["knee"]["iau"] == pytest.approx(2 * r["iau"], rel=1e-12)
    # total variation of a monotone ramp is its rise, per second of run
    assert r["tv_u"] == pytest.approx(3.0 * (T - DT) / T, rel=1e-12)


def test_total_variation_counts_every_reversal():
    a = 5.0
    result = _run(lambda t: 0.0, lambda t: a * math.sin(2 * math.pi * t))
    # two periods of a sine: 4 a of variation each; the samples stop one dt
    # short of T, which loses up to a w dt of variation
    w = 2 * math.pi
    assert result["hip"]["tv_u"] == pytest.approx(8 * a / T, abs=2 * a * w * DT / T)
    assert result["hip"]["tv_u"] < 8 * a / T


def test_ise_equals_rmse_squared_times_duration():
    result = _run(lambda t: math.exp(-t) * math.cos(9 * t), lambda t: 1.0)
    r = result["hip"]
    assert r["ise"] == pytest.approx(r["rmse"] ** 2 * T, rel=1e-12)


def test_empty_accumulator_reports_zeros():
    result = MetricsAccumulator(DT).result()
    assert all(v == 0.0 for joint in result.values() for v in joint.values())


@pytest.mark.parametrize("sample", [(math.nan, 0.0, 0.0, 0.0), (0.0, 0.0, math.inf, 0.0)])
def test_non_finite_samples_are_refused(sample):
    metrics = MetricsAccumulator(DT)
    with pytest.raises(ValueError, match="non-finite"):
        metrics.update(*sample)


def test_the_stream_refuses_non_finite_samples_and_counts_them():
    from exo_metrics.stream import MetricsStream

    stream = MetricsStream(DT)
    stream.add_reference(0, [(0.0,) * 6] * 5)
    assert stream.add_state(0, 0.1, 0.2, 1.0, 2.0)
    assert not stream.add_state(1, math.nan, 0.2, 1.0, 2.0)
    assert not stream.add_state(1, 0.1, 0.2, math.inf, 2.0)
    assert stream.add_state(2, 0.1, 0.2, 1.0, 2.0)
    summary = stream.summary()
    assert (summary["samples"], summary["rejected_samples"], summary["lost_samples"]) == (2, 2, 1)


def test_the_stream_ignores_repeats_and_waits_for_the_reference():
    from exo_metrics.stream import MetricsStream

    stream = MetricsStream(DT)
    assert stream.add_state(0, 0.1, 0.2, 0.0, 0.0)
    assert not stream.add_state(0, 9.0, 9.0, 9.0, 9.0)
    assert stream.waiting == 1 and stream.accumulator.samples == 0
    stream.add_reference(0, [(0.5, 0.0, 0.0, 0.5, 0.0, 0.0)])
    assert stream.waiting == 0
    assert stream.summary()["joints"]["hip"]["max_abs_error"] == pytest.approx(0.4)


def test_the_reference_buffer_forgets_what_is_behind():
    from exo_trajectory.buffer import ReferenceBuffer

    buffer = ReferenceBuffer()
    buffer.add(0, [(float(k),) * 6 for k in range(10)])
    buffer.discard_before(4)
    assert buffer.get(3) is None and buffer.get(4) == (4.0,) * 6 and len(buffer) == 6
    buffer.add(0, [(1.0,) * 6])  # late, already behind: not kept
    assert buffer.get(0) is None
