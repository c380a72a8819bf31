"""Time series of a recorded run, and the quantities the paper's claims are about.

:func:`read_series` turns a bag written by ``exo run --bag`` into aligned numpy
arrays per sample k (t = k dt): the state, the reference, the torque u_k the
controller commanded for that sample (from /joint_command, or the forward_effort topic
of a run with ``command_interface: forward_effort``), and the ESO state
(from /exo/eso). The bag's metadata holds every node's parameters, so the true
lumped disturbance the ESO estimates can be recomputed from the plant model:

    f_i = q''_i - v_i,   q'' = M^-1 (u - C q' - G - d)   (the plant's own model),
    v_i = b0_i u_i (scalar mode)   or   v = M_hat(q)^-1 u (inertia mode).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

from exo_common.commands import JOINT_COMMAND_TOPIC, command_topic
from exo_common.guard import EffortCommandGuard, MessageGuard
from exo_common.stamps import dt_to_ns
from exo_controller.adrc import AdrcController, ControllerConfig
from exo_plant.simulator import Disturbance, PlantConfig
from exo_sim.scenario import Scenario
from exo_trajectory.buffer import MalformedReference, reference_samples
from exo_trajectory.params import TrajectoryConfig

from .bag import (
    BagError,
    custom_data,
    open_reader,
    reading,
    recorded_dt,
    recorded_parameters,
)

STARTUP_WINDOW = 0.5  # s from the start: the start-up transient the paper speaks of


@dataclass
class RunSeries:
    """One run, sample by sample; arrays have one row per sample."""

    scenario: str
    controller: str
    mode: str
    dt: float
    parameters: dict          # node -> resolved parameters
    t: np.ndarray             # (N,) s
    q: np.ndarray             # (N, 2) rad
    dq: np.ndarray            # (N, 2) rad/s
    reference: np.ndarray     # (N, 6): hip, hip', hip'', knee, knee', knee''
    torque: np.ndarray        # (N, 2) N m, u_k commanded for sample k
    applied: np.ndarray       # (N, 2) N m, the torque the plant applied from t_k (the
    #                           effort of sample k+1; the command for the last sample)
    eso: np.ndarray | None    # (N, 2, 3): z1, z2, z3 per joint, or None if not recorded

    @property
    def error(self) -> np.ndarray:
        """(N, 2) e = yd - y, rad."""
        return self.reference[:, [0, 3]] - self.q

    def plant(self) -> PlantConfig:
        """The plant's configuration in this run (from the recorded parameters)."""
        return PlantConfig.from_node_parameters(self.parameters["exo_plant"])

    def configuration(self) -> Scenario:
        """The run's scenario as recorded: every node's resolved parameters from the bag's
        metadata (so no parameter files, and no overrides on top of them)."""
        p = self.parameters
        return Scenario(self.scenario, (), p, self.plant(),
                        TrajectoryConfig.from_node_parameters(p["exo_trajectory"]),
                        ControllerConfig.from_node_parameters(p["exo_controller"]),
                        p["exo_metrics"], {})

    def true_lumped_disturbance(self) -> np.ndarray:
        """(N, 2) f_i = q''_i - v_i with the plant's model (see module docstring)."""
        plant = self.plant()
        controller = ControllerConfig.from_node_parameters(self.parameters["exo_controller"])
        model, disturbance = plant.model, plant.disturbance
        start = disturbance.acts_from(self.dt)
        core = AdrcController.from_config(controller)  # its v = b0 u or M_hat^-1 u
        f = np.empty_like(self.q)
        for k in range(len(self.t)):
            q1, q2 = self.q[k]
            u1, u2 = self.applied[k]  # what acted (realtime: held, stale or zeroed)
            d1, d2 = disturbance.torque(model, q1, q2) if self.t[k] >= start else (0.0, 0.0)
            a1, a2 = model.accel(q1, q2, self.dq[k, 0], self.dq[k, 1], u1 - d1, u2 - d2)
            v1, v2 = core.acceleration_input(u1, u2, q2)
            f[k] = (a1 - v1, a2 - v2)
        return f


def read_series(path: Path) -> RunSeries:
    """The run recorded in bag ``path`` (see module docstring); BagError if unreadable."""
    with reading(path):
        return _read_series(path)


def _read_series(path: Path) -> RunSeries:
    custom = custom_data(path)
    parameters = recorded_parameters(path, custom)
    dt = recorded_dt(path, custom)
    if dt is None:
        raise BagError(f"{path}: not recorded by exo run --bag (no exo.dt)")
    dt_ns = dt_to_ns(dt)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    states, commands, observers, reference = {}, {}, {}, {}
    # bags from before command_interface existed have /joint_command
    commands_topic = command_topic({"command_interface": "joint_command",
                                    **parameters.get("exo_controller", {})})
    # what the nodes refuse is left out here too (a bag keeps what a faulty node published)
    guards = {"/joint_states": MessageGuard(dt_ns, need_position=True, need_effort=True),
              commands_topic: (MessageGuard(dt_ns, need_position=False, need_effort=True)
                               if commands_topic == JOINT_COMMAND_TOPIC
                               else EffortCommandGuard(dt_ns)),
              "/exo/eso": MessageGuard(dt_ns, need_position=True, need_effort=True)}
    with open_reader(path) as reader:
        for connection, _, data in reader.messages():
            topic = connection.topic
            if topic in guards:
                sample = guards[topic].read(data)
                if sample is None:
                    continue
                k, position, velocity, effort = sample
                if k is None:  # an effort command without a stamp answers no known sample
                    continue
                if topic == "/joint_states":
                    states.setdefault(k, (position, velocity, effort))
                elif topic == commands_topic:
                    commands.setdefault(k, effort)
                else:
                    observers.setdefault(k, (position, velocity, effort))
            elif topic == "/exo/reference":
                try:
                    start, chunk = reference_samples(
                        typestore.deserialize_cdr(data, connection.msgtype), dt_ns)
                except MalformedReference:
                    continue
                for i, sample in enumerate(chunk):
                    reference[start + i] = sample
    samples = [k for k in sorted(states) if k in commands and k in reference]
    if not samples:
        raise BagError(f"{path}: no sample has its state, command and reference recorded")
    eso = None
    if all(k in observers for k in samples):
        eso = np.array([[[observers[k][0][j], observers[k][1][j], observers[k][2][j]]
                         for j in (0, 1)] for k in samples])
    return RunSeries(
        scenario=custom.get("exo.scenario", "?"), controller=custom.get("exo.controller", "?"),
        mode=custom.get("exo.mode", "?"), dt=dt, parameters=parameters,
        t=np.array(samples) * dt, q=np.array([states[k][0] for k in samples]),
        dq=np.array([states[k][1] for k in samples]),
        reference=np.array([reference[k] for k in samples]),
        torque=np.array([commands[k] for k in samples]),
        applied=np.array([states[k + 1][2] if k + 1 in states else commands[k]
                          for k in samples]), eso=eso)


def describe_disturbance(disturbance: Disturbance) -> str:
    """The disturbance in words, e.g. "0.5 N m step torque on the hip from 2 s"."""
    if disturbance.type == "none":
        return "no disturbance"
    what = {"step_torque": f"{disturbance.magnitude:g} N m step torque on the",
            "payload": f"{disturbance.magnitude:g} kg payload at the end of the"}[
                disturbance.type]
    return f"{what} {disturbance.joint} from {disturbance.start_time:g} s"


def startup_peak(t: np.ndarray, error: np.ndarray,
                 window: float = STARTUP_WINDOW) -> tuple[float, float]:
    """max |e| per joint over the first ``window`` seconds: the start-up transient."""
    peak = np.max(np.abs(error[t < window]), axis=0)
    return float(peak[0]), float(peak[1])


def peak_error(t: np.ndarray, error: np.ndarray) -> tuple[tuple[float, float], ...]:
    """((time s, max |e| rad) of the hip, the same of the knee) over the whole run."""
    at = np.argmax(np.abs(error), axis=0)
    return tuple((float(t[k]), float(abs(error[k, joint]))) for joint, k in enumerate(at))


def error_total_variation(error: np.ndarray, dt: float) -> tuple[float, float]:
    """TV(e) per joint, rad/s: sum_{k>=1} |e_k - e_(k-1)| / (N dt).

    tv_u's definition (exo_metrics.accumulator) applied to the tracking error, so
    chattering can be read on the error signal as well as on the torque.
    """
    tv = np.sum(np.abs(np.diff(error, axis=0)), axis=0) / (len(error) * dt)
    return float(tv[0]), float(tv[1])


def disturbance_response(t: np.ndarray, disturbed: np.ndarray, nominal: np.ndarray, joint: int,
                         start: float, window: float = 0.5) -> tuple[float, float]:
    """(peak, half-decay time) of the disturbance's effect on the error of ``joint``.

    The effect is the disturbed run's error minus the nominal run's (same law;
    ``disturbed`` and ``nominal`` are (N, 2) errors at times ``t``), over
    ``window`` seconds from ``start``. The half-decay time is from ``start``
    to the first sample after the peak where the effect is below half the peak;
    inf if it does not get there within the window. (The effect does not decay
    to zero: a constant torque d acts through M(q)^-1 d, which moves with q.)
    """
    inside = np.flatnonzero((t >= start - 1e-12) & (t < start + window))
    if inside.size == 0:
        raise ValueError(f"the runs end before the disturbance at {start:g} s")
    effect = np.abs(disturbed[inside, joint] - nominal[inside, joint])
    peak_at = int(np.argmax(effect))
    peak = float(effect[peak_at])
    below = np.flatnonzero(effect[peak_at:] < 0.5 * peak)
    if peak == 0.0:
        return 0.0, 0.0
    if below.size == 0:
        return peak, float("inf")
    return peak, float(t[inside[peak_at + below[0]]] - start)
