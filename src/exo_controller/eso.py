"""Linear extended state observer (ESO) for y'' = f + v, one joint.

State z = [z1, z2, z3] estimates [y, y', f]; ``v`` is the effective
acceleration input (``b0 u`` in scalar mode, ``(M_hat^-1 u)_i`` in inertia
mode), always computed from the torque actually applied.

Continuous form (paper Eq. 8-9)::

    z' = A z + B v + L (y - z1),   L = [3 w0, 3 w0^2, w0^3],  poles at -w0

Two discretisations with period T (``discretization`` parameter):

``zoh`` (default) - exact ZOH model, "current" observer
    (Miklosovic, Radke & Gao, 2006). With v held over the period::

        prediction  zp = Phi z(k-1) + Gamma v(k-1),
                    Phi = [[1, T, T^2/2], [0, 1, T], [0, 0, 1]],
                    Gamma = [T^2/2, T, 0]
        correction  z(k) = zp + Lc (y(k) - zp1),
                    Lc = [1 - beta^3, 1.5 (1 - beta)^2 (1 + beta) / T,
                          (1 - beta)^3 / T^2],   beta = exp(-w0 T)

    The estimation error obeys e(k) = (I - Lc C) Phi e(k-1), whose three
    eigenvalues are all beta: the continuous poles -w0 mapped by z = e^{sT}.
    The estimate at sample k uses y(k), so the control law adds no delay.

``euler`` - forward Euler of the continuous observer::

        z(k) = z(k-1) + T (A z(k-1) + B v(k-1) + L (y(k-1) - z1(k-1)))

    One sample of measurement delay; its error poles are at 1 - w0 T (triple): stable
    for w0 T < 2, oscillating beyond 1.
"""
from __future__ import annotations

import math

DISCRETIZATIONS = ("zoh", "euler")


class DiscreteESO:
    """One joint's third-order linear ESO (see module docstring)."""

    def __init__(self, bandwidth: float, discretization: str):
        if discretization not in DISCRETIZATIONS:
            raise ValueError("eso.discretization: expected one of "
                             f"{', '.join(DISCRETIZATIONS)}, got {discretization!r}")
        self.discretization = discretization
        self._zoh = discretization == "zoh"  # the hot path tests a bool, not a string
        self.bandwidth = math.nan
        self._l1 = self._l2 = self._l3 = 0.0
        self.retune(bandwidth)
        self.reset(0.0)

    def retune(self, bandwidth: float) -> None:
        """Use bandwidth w0 from the next update; the state is kept."""
        if not (bandwidth > 0.0 and math.isfinite(bandwidth)):
            raise ValueError(f"eso.bandwidth: expected a number > 0, got {bandwidth!r}")
        if bandwidth != self.bandwidth:
            self.bandwidth = bandwidth
            self._gain_dt = math.nan

    @property
    def delayed_measurement(self) -> float:
        """Euler's y(k-1), the measurement its next update uses (zoh keeps none)."""
        return self._y_prev

    @delayed_measurement.setter
    def delayed_measurement(self, y: float) -> None:
        self._y_prev = y

    def reset(self, y: float, dy: float = 0.0, f: float = 0.0) -> None:
        """Start from estimates (y, y', f); Euler's delayed measurement is y."""
        self.z1, self.z2, self.z3 = y, dy, f
        self._y_prev = y

    def gains(self, dt: float) -> tuple[float, float, float]:
        """Observer gains used for period dt (Lc for zoh, T*L for euler)."""
        if dt != self._gain_dt:
            w0 = self.bandwidth
            if self._zoh:
                beta = math.exp(-w0 * dt)
                one_minus = 1.0 - beta
                self._l1 = 1.0 - beta ** 3
                self._l2 = 1.5 * one_minus * one_minus * (1.0 + beta) / dt
                self._l3 = one_minus ** 3 / (dt * dt)
            else:
                self._l1, self._l2, self._l3 = 3.0 * w0 * dt, 3.0 * w0 * w0 * dt, w0 ** 3 * dt
            self._gain_dt = dt
        return self._l1, self._l2, self._l3

    def update(self, y: float, v_prev: float, dt: float) -> None:
        """Advance one period dt > 0 to sample y, input v_prev held over it."""
        if dt != self._gain_dt:
            self.gains(dt)
        l1, l2, l3 = self._l1, self._l2, self._l3
        z1, z2, z3 = self.z1, self.z2, self.z3
        if self._zoh:
            half_t2 = 0.5 * dt * dt
            p1 = z1 + dt * z2 + half_t2 * (z3 + v_prev)
            p2 = z2 + dt * (z3 + v_prev)
            innovation = y - p1
            self.z1 = p1 + l1 * innovation
            self.z2 = p2 + l2 * innovation
            self.z3 = z3 + l3 * innovation
        else:
            innovation = self._y_prev - z1
            self.z1 = z1 + dt * z2 + l1 * innovation
            self.z2 = z2 + dt * (z3 + v_prev) + l2 * innovation
            self.z3 = z3 + l3 * innovation
            self._y_prev = y
