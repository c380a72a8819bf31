"""The search spaces of ``exo tune``: per law, the gains a study searches and how a trial's
parameters become ``exo_controller`` parameters (docs/tuning.md says why these ranges).

Part of a study's identity (exo_population.tune): a changed space is another study.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from exo_common.params import default_of
from exo_common.stamps import JOINTS
from exo_controller.laws import LAW_PARAM_SPECS


@dataclass(frozen=True)
class Dimension:
    """One searched value: a float in [low, high] (log-uniform by default) or a choice."""

    name: str
    low: float = 0.0
    high: float = 0.0
    log: bool = True
    choices: tuple = ()

    def suggest(self, trial):
        if self.choices:
            return trial.suggest_categorical(self.name, list(self.choices))
        return trial.suggest_float(self.name, self.low, self.high, log=self.log)

    def describe(self) -> str:
        if self.choices:
            return f"{self.name} in {{{', '.join(map(str, self.choices))}}}"
        return f"{self.name} in [{self.low:g}, {self.high:g}]{' (log)' if self.log else ''}"


def _per_joint(name: str, low: float, high: float) -> tuple[Dimension, Dimension]:
    return tuple(Dimension(f"{name}_{joint}", low, high) for joint in JOINTS)


def _pair(params: dict, name: str, scale: Callable[[float], float] = float) -> list[float]:
    return [float(scale(params[f"{name}_{joint}"])) for joint in JOINTS]


KEPT = ("b0_mode", "b0", "eso.discretization")  # every law's observer settings


@dataclass(frozen=True)
class SearchSpace:
    """A law's searched gains: ``dimensions`` are optuna's parameters, ``gains`` turns a
    trial's parameters into ``exo_controller`` parameters (``{name: value}``), and ``kept``
    names the unsearched parameters the gains depend on (the scenario's, as tuned with:
    the observer's b0 settings and discretisation, and the law's own unsearched options),
    which ``best.yaml`` repeats so that it means the same on any scenario. (Not part of
    the study's identity: the resolved parameters are.)"""

    law: str
    dimensions: tuple[Dimension, ...]
    gains: Callable[[dict], dict]
    kept: tuple[str, ...] = KEPT

    def suggest(self, trial) -> dict:
        """Every dimension suggested on ``trial``; its parameters."""
        return {dimension.name: dimension.suggest(trial) for dimension in self.dimensions}

    def describe(self) -> list[str]:
        return [dimension.describe() for dimension in self.dimensions]


# rad/s, every law's observer bandwidth. At the 1 kHz period w0 dt <= 0.8: forward Euler's
# error poles 1 - w0 dt (triple) are stable for w0 dt < 2, and below 1 also positive (no
# error alternating in sign)
W0 = (20.0, 800.0)


def _pd_gains(p: dict) -> dict:
    return {"pd.kp": _pair(p, "wc", lambda wc: wc * wc), "pd.kd": _pair(p, "wc", lambda wc: 2 * wc),
            "pd.feedforward": bool(p["feedforward"]), "eso.bandwidth": _pair(p, "w0")}


def _sm_gains(p: dict) -> dict:
    return {"sm.c": _pair(p, "c"), "sm.K": _pair(p, "K"),
            "sm.boundary_layer": _pair(p, "phi"), "eso.bandwidth": _pair(p, "w0")}


def _st_gains(p: dict) -> dict:
    c, k2 = _pair(p, "c"), _pair(p, "k2")
    # the linear analysis' phi where its natural frequency sqrt(k2 / phi) is c, as the
    # defaults put it at wc (docs/controllers.md)
    return {"st.c": c, "st.k1": _pair(p, "k1"), "st.k2": k2,
            "st.boundary_layer": [k / (s * s) for k, s in zip(k2, c, strict=True)],
            "eso.bandwidth": _pair(p, "w0")}


def _ct_gains(p: dict) -> dict:
    return {"ct.kp": _pair(p, "kp"), "ct.kd": _pair(p, "kd"), "eso.bandwidth": _pair(p, "w0")}


def tracking_time(kp: float, ki: float, kd: float, default: float) -> float:
    """PID's anti-windup tracking time for gains kp, ki, kd: Tt = sqrt(Ti Td), Ti = kp / ki,
    Td = kd / kp (Astrom & Hagglund, Advanced PID Control, ISA 2006, sec. 3.5, as the
    law's default follows it: exo_controller.laws.pid), which is sqrt(kd / ki). Without an
    integral (ki = 0, Ti infinite) or a derivative (kd = 0, Td = 0) the rule gives no Tt in
    (0, inf), and A&H's bound Td < Tt < Ti leaves it open: ``default`` is kept."""
    if ki == 0.0 or kd == 0.0:
        return default
    return math.sqrt((kp / ki) * (kd / kp))


def _pid_gains(p: dict) -> dict:
    kp, ki, kd = _pair(p, "kp"), _pair(p, "ki"), _pair(p, "kd")
    # Tt follows the sampled gains: a fixed Tt would leave the rule as the gains move 20x
    return {"pid.kp": kp, "pid.ki": ki, "pid.kd": kd,
            "pid.tracking_time": [tracking_time(*gains) for gains in
                                  zip(kp, ki, kd, PID_TRACKING_TIME, strict=True)],
            "eso.bandwidth": _pair(p, "w0")}


def _around_default(parameter: str, name: str, factor: float) -> tuple[Dimension, ...]:
    """Per joint, log-uniform from the default / factor to the default * factor."""
    default = default_of(LAW_PARAM_SPECS, parameter)
    return tuple(Dimension(f"{name}_{joint}", value / factor, value * factor)
                 for joint, value in zip(JOINTS, default, strict=True))


PID_FACTOR = 20.0  # the PID space: each gain from its default / 20 to its default * 20
PID_TRACKING_TIME = default_of(LAW_PARAM_SPECS, "pid.tracking_time")  # where no rule gives it
SPACES = {
    "pd_adrc": SearchSpace(
        "pd_adrc", (*_per_joint("wc", 5.0, 150.0), *_per_joint("w0", *W0),
                    Dimension("feedforward", choices=(False, True))), _pd_gains),
    "sm_adrc": SearchSpace(
        "sm_adrc", (*_per_joint("c", 1.0, 200.0), *_per_joint("K", 1.0, 1000.0),
                    *_per_joint("phi", 0.05, 10.0), *_per_joint("w0", *W0)), _sm_gains,
        kept=(*KEPT, "sm.switching")),
    "st_adrc": SearchSpace(
        "st_adrc", (*_per_joint("c", 1.0, 200.0), *_per_joint("k1", 0.5, 200.0),
                    *_per_joint("k2", 1.0, 5000.0), *_per_joint("w0", *W0)), _st_gains),
    "computed_torque": SearchSpace(
        "computed_torque", (*_per_joint("kp", 25.0, 40000.0), *_per_joint("kd", 1.0, 400.0),
                            *_per_joint("w0", *W0)), _ct_gains),
    "pid": SearchSpace(
        "pid", (*_around_default("pid.kp", "kp", PID_FACTOR),
                *_around_default("pid.ki", "ki", PID_FACTOR),
                *_around_default("pid.kd", "kd", PID_FACTOR), *_per_joint("w0", *W0)),
        _pid_gains),
}
CONTROLLERS = tuple(SPACES)
