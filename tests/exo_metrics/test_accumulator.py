"""Golden values of the indices on analytic signals, with dt-aware tolerances."""
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from exo_metrics.accumulator import INDICES, MetricsAccumulator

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


# Four samples (e_hip, e_knee, u_hip, u_knee) every HAND_DT = 0.5 s, in binary fractions so that
# every sum below is exact. The joints differ in every index, the first torques are not zero
# (TV(u) counts from the second sample), and the hip's second error exceeds the knee's
# largest but not the hip's own.
HAND_DT = 0.5
HAND_SAMPLES = [(2.0, -0.5, 1.0, 2.0),
                (-1.0, 0.25, 3.0, 2.0),
                (0.5, 0.75, -1.0, 6.0),
                (0.0, -1.5, -1.0, 1.0)]
HAND_INDICES = {
    "hip": {"iae": (2 + 1 + 0.5 + 0) * HAND_DT,                   # 1.75
            "ise": (4 + 1 + 0.25 + 0) * HAND_DT,                  # 2.625
            "rmse": math.sqrt((4 + 1 + 0.25 + 0) / 4),            # sqrt(1.3125)
            "max_abs_error": 2.0,
            "iau": (1 + 3 + 1 + 1) * HAND_DT,                     # 3.0
            "tv_u": (2 + 4 + 0) / (4 * HAND_DT)},                 # 3.0
    "knee": {"iae": (0.5 + 0.25 + 0.75 + 1.5) * HAND_DT,          # 1.5
             "ise": (0.25 + 0.0625 + 0.5625 + 2.25) * HAND_DT,    # 1.5625
             "rmse": math.sqrt((0.25 + 0.0625 + 0.5625 + 2.25) / 4),  # sqrt(0.78125)
             "max_abs_error": 1.5,
             "iau": (2 + 2 + 6 + 1) * HAND_DT,                    # 5.5
             "tv_u": (0 + 4 + 5) / (4 * HAND_DT)},                # 4.5
}


def _hand_run(metrics=None):
    metrics = metrics or MetricsAccumulator(HAND_DT)
    for sample in HAND_SAMPLES:
        metrics.update(*sample)
    return metrics.result()


def test_the_hand_computed_case_covers_every_index_of_both_joints():
    assert set(_hand_run()) == set(HAND_INDICES)
    assert all(set(indices) == set(INDICES) for indices in HAND_INDICES.values())


@pytest.mark.parametrize("joint", ["hip", "knee"])
@pytest.mark.parametrize("index", INDICES)
def test_each_index_of_each_joint_equals_its_hand_computed_value(joint, index):
    assert _hand_run()[joint][index] == pytest.approx(HAND_INDICES[joint][index], rel=1e-15)


def test_reset_forgets_every_sum_the_sample_count_and_the_last_torque():
    metrics = MetricsAccumulator(HAND_DT)
    for _ in range(3):
        metrics.update(0.3, -7.0, 40.0, -90.0)
    metrics.reset()
    assert metrics.samples == 0
    assert _hand_run(metrics) == _hand_run()


@pytest.mark.parametrize("dt", [0.0, -0.001, math.inf, math.nan])
def test_a_period_that_is_not_a_positive_number_is_refused(dt):
    with pytest.raises(ValueError, match="dt: expected a number > 0"):
        MetricsAccumulator(dt)


_VALUE = st.floats(-100.0, 100.0, allow_nan=False)
_SAMPLES = st.lists(st.tuples(_VALUE, _VALUE, _VALUE, _VALUE), min_size=1, max_size=30)


def _indices(samples, dt=0.001):
    metrics = MetricsAccumulator(dt)
    for sample in samples:
        metrics.update(*sample)
    return metrics.result()


@given(_SAMPLES, _SAMPLES)
def test_the_indices_of_a_run_are_those_of_its_two_halves_combined(first, second):
    """Integrals add, the maximum is the larger, TV gains the jump between the halves."""
    dt = 0.001
    whole, a, b = _indices(first + second, dt), _indices(first, dt), _indices(second, dt)
    n_a, n_b = len(first), len(second)
    for i, joint in enumerate(("hip", "knee")):
        jump = abs(second[0][2 + i] - first[-1][2 + i])
        expected = {
            "iae": a[joint]["iae"] + b[joint]["iae"],
            "ise": a[joint]["ise"] + b[joint]["ise"],
            "iau": a[joint]["iau"] + b[joint]["iau"],
            "max_abs_error": max(a[joint]["max_abs_error"], b[joint]["max_abs_error"]),
            "rmse": math.sqrt((a[joint]["rmse"] ** 2 * n_a + b[joint]["rmse"] ** 2 * n_b)
                              / (n_a + n_b)),
            "tv_u": (a[joint]["tv_u"] * n_a * dt + b[joint]["tv_u"] * n_b * dt + jump)
            / ((n_a + n_b) * dt),
        }
        for index, value in expected.items():
            assert whole[joint][index] == pytest.approx(value, rel=1e-9, abs=1e-9), \
                (joint, index)


@given(_SAMPLES, st.randoms(use_true_random=False))
def test_each_joints_indices_depend_on_its_own_samples_only(samples, random):
    other = [(e1, random.uniform(-100, 100), u1, random.uniform(-100, 100))
             for e1, _, u1, _ in samples]
    assert _indices(samples)["hip"] == _indices(other)["hip"]
    swapped = [(e2, e1, u2, u1) for e1, e2, u1, u2 in samples]
    assert _indices(samples)["knee"] == _indices(swapped)["hip"]
