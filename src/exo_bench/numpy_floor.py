"""The numpy floor of ``exo bench``: the offline loop as a user would write it first.

The same closed loop as :func:`exo_sim.offline.run_offline` for PD-ADRC
with scalar b0 and the zoh observer, but with numpy arrays on every tick: the
plant's M, C and G from :class:`~exo_plant.model.ExoskeletonModel`'s numpy API
and ``np.linalg.solve`` in each RK4 stage, the two observers as one (3, 2)
state array, the metrics as array sums. It exists to be measured against; a
test checks that it computes the engine's indices, so the two time the same
work.
"""
from __future__ import annotations

import math
import time

import numpy as np

from exo_common.errors import ExoError
from exo_common.stamps import JOINTS
from exo_sim.offline import initial_state
from exo_sim.scenario import Scenario


class FloorUnsupported(ExoError, NotImplementedError):
    """The scenario uses something the floor loop does not implement."""


def _check(scenario: Scenario) -> None:
    gains = scenario.controller.gains
    if scenario.plant.disturbance.type == "payload":
        raise FloorUnsupported("the numpy floor implements step_torque disturbances only")
    if gains.b0_mode != "scalar" or gains.eso_discretization != "zoh":
        raise FloorUnsupported("the numpy floor implements b0_mode scalar with the zoh ESO")
    if scenario.trajectory.enforce_limits:
        raise FloorUnsupported("the numpy floor has no safety monitor")
    if scenario.plant.substeps != 1:
        raise FloorUnsupported("the numpy floor integrates one RK4 step per sample")


def run_numpy_floor(scenario: Scenario, duration: float | None = None) -> tuple[dict, float]:
    """({joint: {index: value}}, wall time of the loop in s) for PD-ADRC."""
    _check(scenario)
    dt = scenario.plant.dt
    duration = scenario.trajectory.duration if duration is None else duration
    samples = int(round(duration / dt))
    profile = scenario.trajectory.make_profile()
    gains = scenario.controller.gains
    model = scenario.plant.model
    disturbance = scenario.plant.disturbance

    kp, kd = np.array(gains.kp), np.array(gains.kd)
    b0 = np.array(gains.b0)
    limit = np.array(gains.torque_limit)
    beta = np.exp(-np.array(gains.eso_bandwidth) * dt)
    gain = np.array([1.0 - beta ** 3, 1.5 * (1.0 - beta) ** 2 * (1.0 + beta) / dt,
                     (1.0 - beta) ** 3 / dt ** 2])                    # (3, 2): Lc per joint
    phi = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    gamma = np.array([0.5 * dt * dt, dt, 0.0])
    d = np.zeros(2)
    if disturbance.type == "step_torque":
        d_active = np.zeros(2)
        d_active[JOINTS.index(disturbance.joint)] = disturbance.magnitude

    def dynamics(x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        q, v = x[:2], x[2:]
        rhs = tau - model.coriolis_matrix(q, v) @ v - model.gravity(q)
        return np.concatenate([v, np.linalg.solve(model.mass_matrix(q), rhs)])

    position, velocity = initial_state(scenario, profile)
    x = np.array([*position, *velocity], dtype=float)
    z = np.zeros((3, 2))
    applied = np.zeros(2)
    applied_before = np.zeros(2)
    abs_e, sq_e, abs_u, max_e, tv = (np.zeros(2) for _ in range(5))
    start_d = disturbance.start_time - 1e-9 * dt
    start = time.perf_counter()
    for k in range(samples):
        t = k * dt
        ref = np.array(profile.sample(t))
        yd, dyd = ref[[0, 3]], ref[[1, 4]]
        q = x[:2]
        e = yd - q
        abs_e += np.abs(e)
        sq_e += e * e
        abs_u += np.abs(applied)
        max_e = np.maximum(max_e, np.abs(e))
        if k:
            tv += np.abs(applied - applied_before)
        applied_before = applied
        if k == 0:
            z = np.vstack([q, np.zeros(2), np.zeros(2)])
        else:
            predicted = phi @ z + np.outer(gamma, b0 * applied)
            z = predicted + gain * (q - predicted[0])
        u = np.clip((kp * (yd - z[0]) + kd * (dyd - z[1]) - z[2]) / b0, -limit, limit)
        if disturbance.type == "step_torque" and t >= start_d:
            d = d_active
        k1 = dynamics(x, u - d)
        k2 = dynamics(x + 0.5 * dt * k1, u - d)
        k3 = dynamics(x + 0.5 * dt * k2, u - d)
        k4 = dynamics(x + dt * k3, u - d)
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        applied = u
    wall = time.perf_counter() - start
    joints = {joint: {"rmse": math.sqrt(sq_e[i] / samples), "iae": abs_e[i] * dt,
                      "ise": sq_e[i] * dt, "iau": abs_u[i] * dt,
                      "max_abs_error": float(max_e[i]), "tv_u": tv[i] / (samples * dt)}
              for i, joint in enumerate(JOINTS)}
    return {joint: {key: float(value) for key, value in indices.items()}
            for joint, indices in joints.items()}, wall
