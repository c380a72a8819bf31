"""Frozen-time linear stability of the whole closed loop along a scenario's reference.

At each analysed time t the loop is linearised about the reference, as if time stood still:

- **the plant**: the leg's continuous dynamics x' = F(x, u), x = (q1, q2, q1', q2'),
  with its joint friction (:meth:`PlantSimulator.acceleration`), differentiated by central
  differences at x* = (yd(t), yd'(t)) and the torque u* that makes the leg follow the
  reference there (F(x*, u*) = (yd', yd''): the inverse dynamics, with the scenario's
  disturbance when it acts at t), then discretised at the run's dt with the torque held
  over the period (scipy.signal.cont2discrete, ``zoh``);
- **the actuator**, when modelled: its command delay of n samples and its first-order
  lag a_(k+1) = alpha a_k + (1 - alpha) u_(k-n) (exo_plant.actuator), the torque a acting
  over the period and reported to the controller;
- **the controller**: its own per-sample rule, compute() of
  :class:`~exo_controller.adrc.AdrcController`, differentiated by central differences
  through its state (both discrete ESOs, the law's own states and the b0 conversion)
  with respect to that state, the measured positions and the applied torque. The
  operating state is on the reference: each observer at (yd, yd', f*) with f* the lumped
  disturbance the observer would see, f* = yd'' - v(u*). What is differentiated is the
  law's linear part (:meth:`AdrcController.linear_part`: no torque limit; a sliding law's
  switching function replaced by its boundary-layer slope), and the report says so.

One sample of the loop maps (x_k, a_k, the delay line, s_k) to the same at k + 1, s the
controller's state and a_k the torque that acted up to t_k: first
u_k = compute(s_k, q_k, a_k); the actuator turns the commands into a_(k+1) (u_k itself
without one); the plant integrates over [t_k, t_(k+1)) with a_(k+1) held. The frozen loop
at t is stable when the spectral radius rho(t), the largest |eigenvalue| of that map, is
below 1; an eigenvalue z of the largest modulus oscillates at |arg z| / (2 pi dt) Hz.
Frozen-time analysis is a necessary picture, not a proof, for a time-varying loop: a loop
unstable when frozen at t grows there while the reference lingers near t, which is how the
paper's PD-ADRC oscillates.

Not covered (they are not linear): the torque limits, the actuator's rate limit, the
encoder's quantisation and noise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import cont2discrete
from threadpoolctl import threadpool_limits

from exo_common.errors import UsageError
from exo_controller.adrc import AdrcController
from exo_plant.simulator import PlantSimulator

STEP = 1e-6  # relative central-difference step (the truncation error goes as its square)
UNSTABLE = 1.0 + 1e-9  # a radius above this is unstable (1 itself is marginal rounding)
DEFAULT_EVERY = 0.005  # s between analysed times: the reference changes slowly at that scale
# s between analysed times where many analyses run (exo compare, the study): enough to see
# a window of tens of ms, at half the cost
SURVEY_EVERY = 0.01


class NotLinearisable(UsageError):
    """The configuration has no linearisation at some analysed time; says where and why."""


@dataclass(frozen=True)
class Interval:
    """A stretch of time where the frozen loop is unstable."""

    start: float  # s, first analysed time with rho > 1
    end: float  # s, last one
    peak_radius: float
    peak_time: float
    frequency_hz: float  # of the largest-modulus mode at the peak

    def describe(self) -> str:
        return (f"{self.start:.3f}-{self.end:.3f} s: largest |z| {self.peak_radius:.4f} "
                f"at {self.peak_time:.3f} s, {self.frequency_hz:.1f} Hz")


@dataclass
class StabilityReport:
    scenario: str
    controller: str
    dt: float
    analysed: str  # what was linearised, in words
    times: np.ndarray
    radius: np.ndarray  # spectral radius at each time
    frequency_hz: np.ndarray  # of the largest-modulus mode at each time
    intervals: list[Interval] = field(default_factory=list)

    @property
    def stable(self) -> bool:
        return not self.intervals

    def verdict(self) -> str:
        return "stable" if self.stable else "UNSTABLE"

    @property
    def largest(self) -> tuple[float, float, float]:
        """(the largest |z| over the analysed times, the time it is at, its mode's
        frequency in Hz)."""
        worst = int(np.argmax(self.radius))
        return (float(self.radius[worst]), float(self.times[worst]),
                float(self.frequency_hz[worst]))

    def as_json(self) -> dict:
        radius, at, _ = self.largest
        return {
            "scenario": self.scenario, "controller": self.controller, "dt": self.dt,
            "analysed": self.analysed, "stable": self.stable,
            "largest_radius": radius,
            "largest_radius_time": at,
            "unstable_intervals": [
                {"start": i.start, "end": i.end, "peak_radius": i.peak_radius,
                 "peak_time": i.peak_time, "frequency_hz": i.frequency_hz}
                for i in self.intervals],
            "times": self.times.tolist(), "radius": self.radius.tolist(),
            "frequency_hz": self.frequency_hz.tolist(),
        }


def dominant_mode(matrix: np.ndarray, dt: float) -> tuple[float, float]:
    """(spectral radius, frequency in Hz of the eigenvalue of largest modulus)."""
    eigenvalues = np.linalg.eigvals(matrix)
    largest = eigenvalues[np.argmax(np.abs(eigenvalues))]
    return float(abs(largest)), float(abs(np.angle(largest)) / (2.0 * math.pi * dt))


def unstable_intervals(times: np.ndarray, radius: np.ndarray,
                       frequency_hz: np.ndarray) -> list[Interval]:
    """Every maximal run of analysed times with radius above 1."""
    intervals = []
    above = radius > UNSTABLE
    k, n = 0, len(times)
    while k < n:
        if not above[k]:
            k += 1
            continue
        end = k
        while end + 1 < n and above[end + 1]:
            end += 1
        peak = k + int(np.argmax(radius[k:end + 1]))
        intervals.append(Interval(float(times[k]), float(times[end]), float(radius[peak]),
                                  float(times[peak]), float(frequency_hz[peak])))
        k = end + 1
    return intervals


# -- the plant -------------------------------------------------------------------------
def plant_jacobians(acceleration, x, u) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of x' = F(x, u) at (x, u) by central differences, for
    ``acceleration(q1, q2, dq1, dq2, tau1, tau2) -> (q1'', q2'')``."""
    def flow(state, torque):
        q1, q2, v1, v2 = state
        a1, a2 = acceleration(q1, q2, v1, v2, torque[0], torque[1])
        return np.array([v1, v2, a1, a2])

    x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
    a = np.empty((4, 4))
    b = np.empty((4, 2))
    for j in range(4):
        h = STEP * max(1.0, abs(x[j]))
        dx = np.zeros(4)
        dx[j] = h
        a[:, j] = (flow(x + dx, u) - flow(x - dx, u)) / (2.0 * h)
    for j in range(2):
        h = STEP * max(1.0, abs(u[j]))
        du = np.zeros(2)
        du[j] = h
        b[:, j] = (flow(x, u + du) - flow(x, u - du)) / (2.0 * h)
    return a, b


def discretise(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Bd) of the continuous (A, B) with the input held over dt (ZOH)."""
    ad, bd, *_ = cont2discrete((a, b, np.eye(a.shape[0]), np.zeros_like(b)), dt,
                               method="zoh")
    return ad, bd


def _acceleration(plant: PlantSimulator, disturbed: bool):
    """The leg's q'' = F(q, q', u) with the scenario's disturbance acting or not."""
    def acceleration(q1, q2, dq1, dq2, tau1, tau2):
        return plant.acceleration(q1, q2, dq1, dq2, tau1, tau2, disturbed)

    return acceleration


def holding_torque(acceleration, x, ddq) -> np.ndarray:
    """The torque u* with F(x, u*) = (q', ddq): F is affine in u, so two evaluations of
    it and one 2x2 solve give it exactly."""
    q1, q2, v1, v2 = x
    free = np.array(acceleration(q1, q2, v1, v2, 0.0, 0.0))
    gain = np.column_stack([np.array(acceleration(q1, q2, v1, v2, 1.0, 0.0)) - free,
                            np.array(acceleration(q1, q2, v1, v2, 0.0, 1.0)) - free])
    return np.linalg.solve(gain, np.asarray(ddq, dtype=float) - free)


# -- the controller ----------------------------------------------------------------------
def controller_jacobians(controller: AdrcController, state, q, applied, reference, dt):
    """The controller's one-sample map s_(k+1), u_k = G(s_k, q_k, u_(k-1)) differentiated
    at (state, q, applied): (dS/ds, dS/dq, dS/da, du/ds, du/dq, du/da)."""
    state = np.asarray(state, dtype=float)
    point = np.concatenate([state, np.asarray(q, dtype=float), np.asarray(applied, float)])
    n = len(state)

    def step(p):
        p = p.tolist()
        controller.set_state(tuple(p[:n]))
        torque = controller.compute(p[n], p[n + 1], reference, dt, (p[n + 2], p[n + 3]))
        return np.array(controller.state()), np.array(torque)

    ds = np.empty((n, len(point)))
    du = np.empty((2, len(point)))
    for j in range(len(point)):
        h = STEP * max(1.0, abs(point[j]))
        plus, minus = point.copy(), point.copy()
        plus[j] += h
        minus[j] -= h
        s_plus, u_plus = step(plus)
        s_minus, u_minus = step(minus)
        ds[:, j] = (s_plus - s_minus) / (2.0 * h)
        du[:, j] = (u_plus - u_minus) / (2.0 * h)
    controller.set_state(tuple(state.tolist()))
    return (ds[:, :n], ds[:, n:n + 2], ds[:, n + 2:], du[:, :n], du[:, n:n + 2],
            du[:, n + 2:])


def closed_loop_matrix(ad: np.ndarray, bd: np.ndarray, jacobians, lag=(0.0, 0.0),
                       delay: int = 0) -> np.ndarray:
    """The one-sample map of (x, a, the delay line u_(k-1) .. u_(k-n), s) for the discrete
    plant (ad, bd), the controller's jacobians (:func:`controller_jacobians`) and an
    actuator of per-joint ``lag`` alpha and ``delay`` n samples."""
    s_s, s_q, s_a, u_s, u_q, u_a = jacobians
    n, line = s_s.shape[0], 2 * delay
    size = 4 + 2 + line + n
    x_, a_, d_, s_ = 0, 4, 6, 6 + line  # where each block starts
    u_row = np.zeros((2, size))  # u_k = u_q q_k + u_a a_k + u_s s_k, with q_k = x_k[:2]
    u_row[:, x_:x_ + 2] = u_q
    u_row[:, a_:a_ + 2] = u_a
    u_row[:, s_:] = u_s
    s_row = np.zeros((n, size))
    s_row[:, x_:x_ + 2] = s_q
    s_row[:, a_:a_ + 2] = s_a
    s_row[:, s_:] = s_s
    line_rows = np.zeros((line, size))  # the line shifts by one: u_k enters, u_(k-n) leaves
    if delay:
        line_rows[:2] = u_row
        line_rows[2:, d_:d_ + line - 2] = np.eye(line - 2)
        acting = np.zeros((2, size))
        acting[:, d_ + line - 2:d_ + line] = np.eye(2)  # u_(k-n)
    else:
        acting = u_row
    alpha = np.diag(lag)
    a_row = (np.eye(2) - alpha) @ acting  # a_(k+1) = alpha a_k + (1 - alpha) u_(k-n)
    a_row[:, a_:a_ + 2] += alpha
    x_row = bd @ a_row  # x_(k+1) = Ad x_k + Bd a_(k+1)
    x_row[:, x_:x_ + 4] += ad
    return np.vstack([x_row, a_row, line_rows, s_row])


def operating_state(controller: AdrcController, reference, torque) -> tuple:
    """The controller's state on the reference: each observer at (yd, yd', f*) with f* the
    disturbance it would estimate while the leg follows the reference under ``torque``
    (an Euler observer's delayed measurement at yd too), the law's request that torque."""
    yd1, dyd1, ddyd1, yd2, dyd2, ddyd2 = reference
    v1, v2 = controller.acceleration_input(torque[0], torque[1], yd2)
    state = list(controller.state())
    state[:9] = [yd1, dyd1, ddyd1 - v1, yd2, dyd2, ddyd2 - v2, yd2, torque[0], torque[1]]
    state[-2:] = torque  # what the law asked for: the torque, nothing falls short
    if controller.observers[0].discretization == "euler":  # y(k-1), before the request
        state[-4:-2] = [yd1, yd2]
    return tuple(state)


def state_is_complete(make_controller, state, q, applied, reference, dt) -> bool:
    """Whether compute() depends on the controller only through state(): two controllers
    from ``make_controller``, one of them first driven elsewhere, are given the same
    ``state`` and must answer alike. The linearisation differentiates through state(); a
    part of the state it misses would be held fixed, unseen, and the matrix be wrong."""
    answers = []
    for detour in (False, True):
        controller = make_controller()
        if detour:
            controller.set_state(state)
            controller.compute(q[0] + 0.1, q[1] - 0.1, reference, dt,
                               (applied[0] + 1.0, applied[1] - 1.0))
        controller.set_state(state)
        torque = controller.compute(q[0], q[1], reference, dt, applied)
        answers.append((tuple(torque), controller.state()))
    return answers[0] == answers[1]


def _operating_point(acceleration, controller: AdrcController, ref):
    """(x*, u*, s*) on reference sample ``ref``: the leg on it, the torque that keeps it
    there, the controller's state there."""
    x = (ref[0], ref[3], ref[1], ref[4])
    torque = holding_torque(acceleration, x, (ref[2], ref[5]))
    return x, torque, operating_state(controller, ref, torque)


def _frozen_loop(acceleration, controller: AdrcController, ref, dt: float, actuator,
                 point) -> np.ndarray:
    """The closed loop's one-sample map frozen on reference sample ``ref`` at its operating
    ``point`` (:func:`_operating_point`)."""
    x, torque, state = point
    ad, bd = discretise(*plant_jacobians(acceleration, x, torque), dt)
    jacobians = controller_jacobians(controller, state, (ref[0], ref[3]), torque, ref, dt)
    return closed_loop_matrix(ad, bd, jacobians, actuator.lag, actuator.delay)


def analyse(scenario, controller_type: str | None = None, every: float = DEFAULT_EVERY,
            duration: float | None = None, progress=None) -> StabilityReport:
    """The frozen-time spectral radius of ``scenario``'s closed loop with law
    ``controller_type`` (default: the scenario's) every ``every`` s along its reference."""
    dt = scenario.plant.dt
    duration = scenario.trajectory.duration if duration is None else duration
    if not (every >= dt and math.isfinite(every)):
        raise UsageError(f"--every: expected a number >= dt ({dt:g} s), got {every!r}")
    law = controller_type or scenario.controller.controller_type
    config = scenario.controller
    full = AdrcController(config.gains, law, config.nominal_model, dt)
    controller, law_part = full.linear_part()
    plant = PlantSimulator.from_config(scenario.plant)
    actuator = plant.actuator
    leg = ("the plant (ZOH at dt)" if not any(actuator.lag) and not actuator.delay else
           f"the plant (ZOH at dt) behind its actuator (lag alpha {list(actuator.lag)}, "
           f"delay {actuator.delay} samples; its limits left out)")
    analysed = (f"{leg}, both ESOs ({config.gains.eso_discretization}), {law_part}, "
                f"b0_mode {config.gains.b0_mode}")
    start = plant.disturbance.acts_from(dt)
    times = np.arange(0.0, duration - 0.5 * dt, every)
    references = scenario.trajectory.make_profile().sample_many(times)
    radius = np.empty(len(times))
    frequency = np.empty(len(times))
    # one BLAS thread: the matrices are about 15 x 15, where more threads only spin, and
    # on two busy cores the spinning slowed exo paper --study to half its speed
    with threadpool_limits(limits=1, user_api="blas"):
        for k, (t, ref) in enumerate(zip(times, references.tolist(), strict=True)):
            acceleration = _acceleration(plant, t >= start)
            try:
                point = _operating_point(acceleration, controller, ref)
                matrix = _frozen_loop(acceleration, controller, ref, dt, actuator, point)
            except (np.linalg.LinAlgError, ArithmeticError, ValueError) as err:
                raise NotLinearisable(f"{scenario.name} with {law}: no linearisation at "
                                      f"t = {t:.3f} s: {err}") from None
            if not np.isfinite(matrix).all():
                raise NotLinearisable(f"{scenario.name} with {law}: the linearisation at "
                                      f"t = {t:.3f} s is not finite (a gain or model value "
                                      "too large for the loop's arithmetic)")
            if k == 0:  # checked once: which values state() holds is the same at every t
                _, torque, state = point
                if not state_is_complete(lambda: full.linear_part()[0], state,
                                         (ref[0], ref[3]), torque, ref, dt):
                    raise NotLinearisable(
                        f"{scenario.name} with {law} (ESO "
                        f"{config.gains.eso_discretization}): compute() depends on more "
                        "than the controller's state(), so a linearisation through "
                        "state() would be wrong")
            radius[k], frequency[k] = dominant_mode(matrix, dt)
            if progress is not None and k % 200 == 0:
                progress(t, duration)
    return StabilityReport(scenario.name, law, dt, analysed, times, radius, frequency,
                           unstable_intervals(times, radius, frequency))
