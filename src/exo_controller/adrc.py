"""The controller of the 2-DOF leg: one ESO per joint under a switchable law.

Per joint i the plant is treated as y'' = f + b0 u (paper Eq. 7); the observers
(exo_controller.eso) estimate z = (y, y', f) under every law, so that a switch finds them
converged. The laws, each in its own module of exo_controller.laws with its equations:

    pd_adrc          PD-ADRC (paper Eq. 11-12), optionally with yd'' feedforward
    sm_adrc          SM-ADRC (paper Eq. 17-20)
    st_adrc          super-twisting sliding mode on the estimates (continuous torque)
    computed_torque  M_hat(q)(yd'' + kp e + kd e') + C_hat q_dot + G_hat, nominal model
    pid              independent joint PID with anti-windup by back-calculation

The ADRC laws ask for an acceleration v; ``b0_mode`` turns it into torque:

``scalar``   u_i = v_i / b0_i; the ESO input is b0_i u_i (paper's SISO form).
``inertia``  u = M_hat(q) v with the nominal model's inertia; the ESO input is
             (M_hat(q)^-1 u)_i, which decouples the hip/knee inertia coupling.

computed_torque and pid give torque directly; the ESO input is the same under every law.
Each law's torque is clamped to +-torque_limit (what it answers alone, its saturation
counted), and the last thing done to every answer is one clamp to +-torque_limit, after
the handover of a switch below. The ESO is always driven by the torque actually applied
(after the clamp; in the graph, the torque the plant reports it applied, which differs
when a command missed its tick or a drive limited it).

The nominal model (``nominal_model.*``) defaults to the plant's Table I values, so the
controller knows the leg exactly unless told otherwise; ``nominal_mismatch.mass``,
``.com`` and ``.inertia`` scale its [thigh, shank] m, r and I by a percentage, relative to
``nominal_model.*`` (so relative to the plant's values unless nominal_model is set).

A switch keeps the observers and starts the new law's own states (integrals) at zero. It
hands over bumplessly (the initial-offset method of bumpless transfer): at the first
sample k0 the new law answers, the old arrangement (the law in force, with the handover of
any switch before it) is computed once more, and the difference h = old - new of the two
answers alone, h0, is added to the new law's torque, shrinking to zero by a fixed
decrement per sample, delta = min(BUMPLESS_STEP, |h0| dt / T), T = ``switch.blend_time``:

    u(k) = clamp(u_new(k) + h(k)),   h(k) = h(k-1) moved towards 0 by delta, h(k0 - 1) = h0

so the handover lasts about T (a straight line from the old answer to the new law's) and
never moves the answer by more than BUMPLESS_STEP per sample of its own: with T = 0 it is
as fast as that bound allows. The step a switch itself causes at k0, the answer less the
old arrangement's, is at most delta <= BUMPLESS_STEP, however switches follow one another
(a switch during a handover starts from that handover's answer). A switch before the first
sample (nothing answered yet) chooses the starting law and causes no step; a switch back
to the law that answered last, before the next sample, cancels the pending one.

Anti-windup: each law is told, per joint, the ``shortfall`` of the torque the leg got
against what the law (with the handover) asked for at the sample before, applied(k) -
(u_law(k-1) + h(k-1)), and the part of it the controller's own clamp made, ``clipped``.
pid back-calculates on the shortfall (so a drive limit below torque_limit, or a handover,
cannot wind it up); st_adrc holds its integral while clipped (conditional integration).
Both are 0 at the first sample of a law.

compute() rules: the first call after reset() initialises each observer at
the measured position (zero velocity and disturbance estimates); dt > 0
advances the observers by dt; dt == 0 returns the previous torque and changes
nothing; dt < 0 raises TimeWentBackwardsError; a NaN or infinite measurement,
reference or dt raises NonFiniteInputError. Nothing is changed when those
raise. If the torque comes out non-finite (the observers diverged), DivergenceError is
raised instead of returning a torque; reset() is then required.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from exo_common.ops import SCALAR
from exo_common.params import (
    ParameterError,
    ParamsConfig,
    ParamSpec,
    default_of,
    period_spec,
    resolve,
)
from exo_plant.model import MODEL_PARAM_SPECS, ExoskeletonModel, PlantParams

from .errors import DivergenceError, NonFiniteInputError, TimeWentBackwardsError
from .eso import DISCRETIZATIONS, DiscreteESO
from .laws import CONTROLLER_TYPES, LAW_FIELDS, LAW_PARAM_SPECS, LAWS
from .laws.law import NO_SHORTFALL, pair_spec

B0_MODES = ("scalar", "inertia")
LIMITLESS = 1e9  # the torque limit of linear_part(): none that binds
# N m: the most a switch may move the answer by at one sample of its own (SPEC section 10's
# bumpless bound): 1/6 of the knee's 30 N m limit on clinical_stride
BUMPLESS_STEP = 5.0

GAIN_PARAM_SPECS = (
    # inertia: the stable default (exo stability); scalar, with b0 below, is the paper's
    # SISO form and the paper_match_* scenarios' (docs/reproduction.md)
    ParamSpec("b0_mode", "string", "inertia", "how v becomes torque", choices=B0_MODES,
              read_only=True),
    # 1/M_ii at the reference's q(0), textbook model: the interpretation study's choice
    pair_spec("b0", [0.313262, 3.495754], "[hip, knee] input gain b0 of y'' = f + b0 u, "
              "rad/s^2 per N m (scalar mode)"),
    # wc = 40 rad/s (the laws' kp = wc^2, kd = 2 wc; w0 = 4 wc): the paper's wc = 24.5 is
    # the paper_match_* scenarios' (docs/stability.md)
    pair_spec("eso.bandwidth", [160.0, 160.0], "[hip, knee] observer bandwidth w0, rad/s"),
    ParamSpec("eso.discretization", "string", "zoh", "zoh (current observer) or euler",
              choices=DISCRETIZATIONS, read_only=True),
) + LAW_PARAM_SPECS + (
    # read_only: a safety bound of the actuators, not a gain to tune live
    pair_spec("torque_limit", [500.0, 500.0], "[hip, knee] torque saturation, N m",
              read_only=True),
    # 0.1 s: 100 samples at 1 kHz, so a switch's own step is 1 % of the two laws'
    # difference; short beside a 2 s stride
    ParamSpec("switch.blend_time", "double", 0.1, "s over which the torque moves from the "
              "old law's to the new law's after a switch (0: at once)", low=0.0, high=10.0),
)
READ_ONLY_GAINS = frozenset(s.name for s in GAIN_PARAM_SPECS if s.read_only)
NOMINAL_MODEL_PARAM_SPECS = tuple(
    ParamSpec("nominal_" + s.name, s.type, s.default, "controller's nominal model "
              "(default: the plant's): " + s.description, low=s.low, high=s.high,
              low_open=s.low_open, choices=s.choices, read_only=True)
    for s in MODEL_PARAM_SPECS)
# nominal_mismatch.<name> -> the [thigh, shank] fields of PlantParams it scales
MISMATCHED = {"mass": ("m1", "m2"), "com": ("r1", "r2"), "inertia": ("I1", "I2")}
NOMINAL_MISMATCH_PARAM_SPECS = tuple(
    pair_spec(f"nominal_mismatch.{name}", [0.0, 0.0], f"[thigh, shank] % by which the "
              f"nominal model's {first}/{second} differ from nominal_model.{first}/{second}",
              low=-90.0, low_open=False, high=900.0, read_only=True)
    for name, (first, second) in MISMATCHED.items())
CONTROLLER_PARAM_SPECS = (
    ParamSpec("controller_type", "string", "pd_adrc", "control law", choices=CONTROLLER_TYPES),
    period_spec("control period, s"),
) + GAIN_PARAM_SPECS + NOMINAL_MODEL_PARAM_SPECS + NOMINAL_MISMATCH_PARAM_SPECS


# AdrcGains field -> parameter name (the name every message uses)
GAIN_PARAMETERS = {"b0_mode": "b0_mode", "b0": "b0", "eso_bandwidth": "eso.bandwidth",
                   "eso_discretization": "eso.discretization", **LAW_FIELDS,
                   "torque_limit": "torque_limit", "switch_blend_time": "switch.blend_time"}


def _gain_fields(resolved: dict) -> dict:
    """AdrcGains' fields from resolved gain parameters (a list becomes a tuple)."""
    return {field: tuple(resolved[name]) if isinstance(resolved[name], list)
            else resolved[name] for field, name in GAIN_PARAMETERS.items()}


_DEFAULT = _gain_fields(resolve(GAIN_PARAM_SPECS, {}))


@dataclass(frozen=True)
class AdrcGains:
    """Every tuning value of the controller, [hip, knee] where per joint; the defaults
    are GAIN_PARAM_SPECS' (each law's from its module)."""

    b0_mode: str = _DEFAULT["b0_mode"]
    b0: tuple[float, float] = _DEFAULT["b0"]
    eso_bandwidth: tuple[float, float] = _DEFAULT["eso_bandwidth"]
    eso_discretization: str = _DEFAULT["eso_discretization"]
    kp: tuple[float, float] = _DEFAULT["kp"]
    kd: tuple[float, float] = _DEFAULT["kd"]
    pd_feedforward: bool = _DEFAULT["pd_feedforward"]
    sm_K: tuple[float, float] = _DEFAULT["sm_K"]
    sm_c: tuple[float, float] = _DEFAULT["sm_c"]
    sm_switching: str = _DEFAULT["sm_switching"]
    sm_boundary_layer: tuple[float, float] = _DEFAULT["sm_boundary_layer"]
    st_c: tuple[float, float] = _DEFAULT["st_c"]
    st_k1: tuple[float, float] = _DEFAULT["st_k1"]
    st_k2: tuple[float, float] = _DEFAULT["st_k2"]
    st_boundary_layer: tuple[float, float] = _DEFAULT["st_boundary_layer"]
    ct_kp: tuple[float, float] = _DEFAULT["ct_kp"]
    ct_kd: tuple[float, float] = _DEFAULT["ct_kd"]
    pid_kp: tuple[float, float] = _DEFAULT["pid_kp"]
    pid_ki: tuple[float, float] = _DEFAULT["pid_ki"]
    pid_kd: tuple[float, float] = _DEFAULT["pid_kd"]
    pid_tracking_time: tuple[float, float] = _DEFAULT["pid_tracking_time"]
    torque_limit: tuple[float, float] = _DEFAULT["torque_limit"]
    switch_blend_time: float = _DEFAULT["switch_blend_time"]

    def validate(self) -> "AdrcGains":
        """Raise ParameterError naming the first invalid gain; return self."""
        specs = {s.name: s for s in GAIN_PARAM_SPECS}
        for field in fields(self):
            value = getattr(self, field.name)
            specs[GAIN_PARAMETERS[field.name]].validate(
                list(value) if isinstance(value, tuple) else value)
        return self

    @classmethod
    def from_resolved(cls, r: dict) -> "AdrcGains":
        return cls(**_gain_fields(r))


def mismatched_model(model: PlantParams, mismatch: dict[str, list[float]]) -> PlantParams:
    """``model`` with each [thigh, shank] field of MISMATCHED scaled by (1 + p / 100),
    p the percentage of ``mismatch[name]``; a result outside the model's range is refused
    naming the mismatch parameter."""
    scaled = {}
    for name, pair in MISMATCHED.items():
        for field, percent in zip(pair, mismatch[name], strict=True):
            scaled[field] = getattr(model, field) * (1.0 + percent / 100.0)
    try:
        return replace(model, **scaled)
    except ParameterError as err:
        name = next(n for n, pair in MISMATCHED.items()
                    if err.name.removeprefix("model.") in pair)
        raise ParameterError(f"nominal_mismatch.{name}", f"makes nominal_{err.name} "
                             f"leave its range: {err.reason}") from None


@dataclass(frozen=True)
class ControllerConfig(ParamsConfig):
    """The controller's resolved parameters: the law at start, its period, the gains and
    the nominal model (``nominal_model.*`` with ``nominal_mismatch.*`` applied)."""

    controller_type: str
    dt: float
    gains: AdrcGains
    nominal_model: PlantParams

    SPECS = CONTROLLER_PARAM_SPECS

    @classmethod
    def from_resolved(cls, r: dict) -> "ControllerConfig":
        gains = AdrcGains.from_resolved(r)
        check_discrete_stability(gains, r["dt"])
        nominal = PlantParams(**{s.name.removeprefix("nominal_model."): r[s.name]
                                 for s in NOMINAL_MODEL_PARAM_SPECS})
        mismatch = {name: r[f"nominal_mismatch.{name}"] for name in MISMATCHED}
        return cls(r["controller_type"], r["dt"], gains, mismatched_model(nominal, mismatch))


def check_discrete_stability(gains: AdrcGains, dt: float) -> None:
    """Refuse (ParameterError) gains whose discrete parts are unstable at period dt.

    A forward-Euler observer's estimation error obeys e(k) = (I + dt (A - L C)) e(k-1),
    whose three eigenvalues are 1 - w0 dt: stable for 0 < w0 dt < 2 (oscillating beyond 1);
    the ZOH observer's, exp(-w0 dt), are stable for every w0 > 0. PID's explicit
    back-calculation I(k) = I(k-1) + (dt / Tt) (applied - v(k-1)) has its pole at
    1 - dt / Tt while saturated: Tt >= dt keeps it in [0, 1) (no ringing).
    """
    largest = max(gains.eso_bandwidth) * dt
    if gains.eso_discretization == "euler" and largest >= 2.0:
        raise ParameterError("eso.bandwidth", "with eso.discretization euler, expected "
                             "w0 * dt < 2 (the observer's poles are at 1 - w0 dt), got "
                             f"w0 * dt = {largest:g}")
    if min(gains.pid_tracking_time) < dt:
        raise ParameterError("pid.tracking_time", f"expected >= the period {dt:g} s (the "
                             "back-calculation's pole is at 1 - dt / Tt), got "
                             f"{list(gains.pid_tracking_time)}")


class AdrcController:
    """The two observers under a switchable law (see module docstring)."""

    def __init__(self, gains: AdrcGains,
                 controller_type: str = default_of(CONTROLLER_PARAM_SPECS, "controller_type"),
                 nominal_model: PlantParams | None = None, dt: float | None = None,
                 linear: bool = False, ops=SCALAR):
        """dt, when given, is the period the gains must stay stable at (retune checks it);
        ``linear`` makes every law compute its equivalent linear part (linear_part()).

        With ``ops`` ARRAY (exo_common.ops) the measurements, the applied torque and the
        nominal model's fields are arrays, one element per leg (exo_sim.batch), and so are
        the torque and ``saturated_ticks``; compute() then raises for no non-finite value
        but sets ``finite_torque``, which legs' law torque was finite before the clamp (a
        diverged leg's, which the batch engine tracks, was not). The handover of a switch
        is scalar only (a batch runs one law)."""
        self.gains = gains.validate()
        self.period = dt
        if dt is not None:
            check_discrete_stability(gains, dt)
        self.nominal = ExoskeletonModel(nominal_model, ops)
        self._checks_finite = not ops.array
        self._clip, self._isfinite = ops.clip, ops.isfinite
        self.finite_torque = True  # with ops ARRAY: per leg, at the last compute()
        self.linear = linear
        self._laws = {name: law(gains, self.nominal, linear) for name, law in LAWS.items()}
        self._zoh = gains.eso_discretization == "zoh"  # euler keeps y(k-1) in its state
        self.observers = (DiscreteESO(gains.eso_bandwidth[0], gains.eso_discretization),
                          DiscreteESO(gains.eso_bandwidth[1], gains.eso_discretization))
        self._inertia = gains.b0_mode == "inertia"
        self._started = False
        self._outgoing = None  # no handover before the first law (reset() says what these are)
        self.controller_type = self.law = None
        self.switch(controller_type)
        self.reset()

    @classmethod
    def from_config(cls, config: ControllerConfig) -> "AdrcController":
        return cls(config.gains, config.controller_type, config.nominal_model, config.dt)

    def reset(self) -> None:
        """Forget observer state, torque history and the law's own states; the law is
        kept, a handover in progress ends."""
        self._started = False
        self.torque = (0.0, 0.0)
        self._q2_previous = 0.0  # knee angle when the last torque began to act
        self.saturated_ticks = [0, 0]
        self.law.reset()
        self._end_handover()

    def _end_handover(self) -> None:
        self._outgoing = None  # the law a switch pending at the next sample moves away from
        self._handover = None  # (h1, h2): added to the law's torque while handing over
        self._decrement = (0.0, 0.0)  # |h| shrinks by this per sample
        self.outgoing_torque = None  # the old arrangement's answer alone, at a switch's k0
        self._intended = None  # (u_law + h) asked for at the last sample: the anti-windup's

    def retune(self, parameter: str, value) -> None:
        """Change one gain by its parameter name (e.g. ``pd.kp``) from the next tick.

        The observers and the laws' own states are kept; a new ``eso.bandwidth`` changes
        the observers' gains. Raises ParameterError (nothing changed) for an invalid
        value, gains unstable at the controller's period (check_discrete_stability), a
        read-only one (``b0_mode``, ``eso.discretization``, ``torque_limit``) or ``b0``
        with ``b0_mode: inertia`` (which does not use it).
        """
        fields_by_param = {p: f for f, p in GAIN_PARAMETERS.items()}
        if parameter in READ_ONLY_GAINS or parameter not in fields_by_param:
            raise ParameterError(parameter, "cannot be changed while running")
        if parameter == "b0" and self._inertia:
            raise ParameterError("b0", "is not used with b0_mode: inertia (the torque is "
                                 "M_hat(q) v); it takes effect only with b0_mode: scalar")
        field = fields_by_param[parameter]
        gains = replace(self.gains, **{field: tuple(value) if isinstance(value, list)
                                       else value}).validate()
        if self.period is not None:
            check_discrete_stability(gains, self.period)
        self.gains = gains
        for law in self._laws.values():
            law.gains = gains
        for observer, bandwidth in zip(self.observers, gains.eso_bandwidth, strict=False):
            observer.retune(bandwidth)

    def state(self) -> tuple[float, ...]:
        """The controller's dynamic state as floats, for :meth:`set_state` (and the linear
        analysis, which differentiates compute() through it): the hip and knee observers'
        (z1, z2, z3), the knee angle the last torque began to act at, the torque returned
        last, then the law's own states (pid: its [hip, knee] integrals; st_adrc: its
        [hip, knee] w; none for the others), with ``eso.discretization: euler`` the
        observers' delayed measurements y(k-1), and last the [hip, knee] torque the law
        asked for at the last sample (with a handover; the anti-windup compares the next
        applied torque with it; the torque returned last at a law's first sample). A
        handover in progress is not part of it."""
        hip, knee = self.observers
        delayed = (() if self._zoh else
                   (hip.delayed_measurement, knee.delayed_measurement))
        intended = self.torque if self._intended is None else self._intended
        return (hip.z1, hip.z2, hip.z3, knee.z1, knee.z2, knee.z3, self._q2_previous,
                *self.torque, *self.law.state(), *delayed, *intended)

    def set_state(self, state) -> None:
        """Take a :meth:`state` back; the observers count as started, a handover in
        progress ends."""
        hip, knee = self.observers
        own = 9 + len(self.law.state())
        self.law.set_state(state[9:own])
        if not self._zoh:
            hip.delayed_measurement, knee.delayed_measurement = state[own:own + 2]
        hip.z1, hip.z2, hip.z3, knee.z1, knee.z2, knee.z3, self._q2_previous = state[:7]
        self.torque = (state[7], state[8])
        self._started = True
        self._end_handover()
        self._intended = (state[-2], state[-1])

    def linear_part(self) -> tuple["AdrcController", str]:
        """A copy of this controller to linearise, and what it is in words.

        Without torque limit (so no anti-windup acts), each law computing its
        equivalent linear part: sm_adrc's switching function as s / phi, st_adrc's
        k1 |s|^(1/2) sign(s) and k2 sign(s) as their secant slopes over st.boundary_layer
        (see each law's module). The copy starts from this controller's state()."""
        limitless = replace(self.gains, torque_limit=(LIMITLESS, LIMITLESS))
        copy = AdrcController(limitless, self.controller_type, self.nominal.params,
                              self.period, linear=True)
        copy.set_state(self.state())
        return copy, (f"{self.controller_type} without torque limit"
                      + copy.law.linear_description())

    def switch(self, controller_type: str) -> bool:
        """Change the law from the next compute(); True if it changed (switching to the
        law in force changes nothing). The observers are kept, the new law's own states
        start at zero, and once the observers run the torque is handed over from the old
        arrangement's (module docstring)."""
        law = self._laws.get(controller_type)
        if law is None:
            raise ParameterError("controller_type", "expected one of "
                                 + ", ".join(repr(c) for c in CONTROLLER_TYPES)
                                 + f", got {controller_type!r}")
        self.outgoing_torque = None  # set again by the handover this switch starts
        if law is self.law:
            return False
        if law is self._outgoing:  # back to the law that answered last: nothing pending
            self._outgoing = None
        else:
            law.reset()
            if self._outgoing is None and self._started:
                self._outgoing = self.law
        self._intended = None  # the new law asked for nothing yet
        self.law = law
        # an ADRC law's v (converted by b0_mode in compute()), or None for a torque law
        self._acceleration = law.acceleration if law.acceleration_law else None
        self.controller_type = controller_type
        return True

    @property
    def blending(self) -> bool:
        """A switch's handover is pending or in progress."""
        return self._outgoing is not None or self._handover is not None

    def acceleration_input(self, u1: float, u2: float, q2: float) -> tuple[float, float]:
        """v, the ESO's input b0 u (scalar) or M_hat(q)^-1 u (inertia), for torque u
        acting at knee angle q2."""
        if self._inertia:
            m11, m12, m22 = self.nominal.inertia(q2)
            det = m11 * m22 - m12 * m12
            return (m22 * u1 - m12 * u2) / det, (m11 * u2 - m12 * u1) / det
        b0 = self.gains.b0
        return b0[0] * u1, b0[1] * u2

    def compute(self, q1: float, q2: float, reference, dt: float,
                applied: tuple[float, float] | None = None) -> tuple[float, float]:
        """Torque [hip, knee] (N m) for measured angles and reference.

        ``reference`` is (hip, hip', hip'', knee, knee', knee''). ``applied`` is
        the torque that acted over the period up to this sample, as the plant
        reports it; by default the torque this controller returned last (they
        differ when a command missed its tick). See the module docstring for
        the rules on dt, NaN, the first call, a switch and the anti-windup.
        """
        yd1, dyd1, ddyd1, yd2, dyd2, ddyd2 = reference
        a1, a2 = self.torque if applied is None else applied
        # One test for all eleven inputs: a sum is finite only if every term is
        # (a false alarm needs terms near 1e308, which are not valid input either).
        if self._checks_finite and not math.isfinite(q1 + q2 + dt + yd1 + dyd1 + ddyd1
                                                     + yd2 + dyd2 + ddyd2 + a1 + a2):
            raise NonFiniteInputError(
                f"non-finite input: q=({q1!r}, {q2!r}), dt={dt!r}, reference={reference!r}, "
                f"applied=({a1!r}, {a2!r})")
        if dt < 0.0:
            raise TimeWentBackwardsError(f"dt: expected >= 0, got {dt!r}")
        if dt == 0.0 and self._started:
            return self.torque
        hip, knee = self.observers
        if self._started:
            v1, v2 = self.acceleration_input(a1, a2, self._q2_previous)
            hip.update(q1, v1, dt)
            knee.update(q2, v2, dt)
        else:
            hip.reset(q1)
            knee.reset(q2)
            self._started = True
            dt = 0.0  # the observers took no step: the law integrates nothing
        g = self.gains
        lim1, lim2 = g.torque_limit
        clip = self._clip
        intended = self._intended
        if intended is None:
            shortfall = clipped = NO_SHORTFALL
        else:
            i1, i2 = intended
            t1, t2 = self.torque
            shortfall = (a1 - i1, a2 - i2)
            clipped = (t1 - i1, t2 - i2)
        # the law in force, as _law_torque does it, inline: a call is 7 % of a tick
        acceleration = self._acceleration
        if acceleration is not None:
            v1, v2 = acceleration(hip, knee, reference, dt, shortfall, clipped)
            if self._inertia:
                m11, m12, m22 = self.nominal.inertia(q2)
                u1, u2 = m11 * v1 + m12 * v2, m12 * v1 + m22 * v2
            else:
                b0 = g.b0
                u1, u2 = v1 / b0[0], v2 / b0[1]
        else:
            u1, u2 = self.law.torque(q1, q2, hip, knee, reference, dt, shortfall, clipped)
        if self._checks_finite:
            if not math.isfinite(u1 + u2):
                raise self._diverged(self.law)
        else:  # many legs: which legs' torque is finite before the clamp (exo_sim.batch)
            self.finite_torque = self._isfinite(u1 + u2)
        ticks = self.saturated_ticks
        alone1, alone2 = clip(u1, -lim1, lim1), clip(u2, -lim2, lim2)
        ticks[0] = ticks[0] + (alone1 != u1)  # a bool (or one per leg) counts 0 or 1
        ticks[1] = ticks[1] + (alone2 != u2)
        if self._outgoing is not None:
            self._start_handover(alone1, alone2, q1, q2, reference, dt)
        if self._handover is not None:
            self._shrink_handover()
        handover = self._handover
        if handover is None:
            self._intended = (u1, u2)
            answer = (alone1, alone2)  # the one clamp of the answer
        else:
            h1, h2 = handover
            self._intended = (u1 + h1, u2 + h2)
            # the one clamp of the answer, after the handover
            answer = (clip(alone1 + h1, -lim1, lim1), clip(alone2 + h2, -lim2, lim2))
        self._q2_previous = q2
        self.torque = answer
        return answer

    def _law_torque(self, law, q1: float, q2: float, reference,
                    dt: float) -> tuple[float, float]:
        """``law``'s torque alone (clamped; DivergenceError if it is not finite), for the
        old arrangement of a switch; compute() does the same inline for the law in force."""
        hip, knee = self.observers
        if law.acceleration_law:
            v1, v2 = law.acceleration(hip, knee, reference, dt)
            if self._inertia:
                m11, m12, m22 = self.nominal.inertia(q2)
                u1, u2 = m11 * v1 + m12 * v2, m12 * v1 + m22 * v2
            else:
                b0 = self.gains.b0
                u1, u2 = v1 / b0[0], v2 / b0[1]
        else:
            u1, u2 = law.torque(q1, q2, hip, knee, reference, dt)
        if not math.isfinite(u1 + u2):
            raise self._diverged(law)
        lim1, lim2 = self.gains.torque_limit
        return max(-lim1, min(lim1, u1)), max(-lim2, min(lim2, u2))

    def _diverged(self, law) -> DivergenceError:
        hip, knee = self.observers
        return DivergenceError(
            f"{law.name} torque is not finite (observer state hip z = "
            f"{(hip.z1, hip.z2, hip.z3)}, knee z = {(knee.z1, knee.z2, knee.z3)}); "
            "reset() is required")

    def _start_handover(self, new1: float, new2: float, q1: float, q2: float, reference,
                        dt: float) -> None:
        """At a switch's first sample: h0 = the old arrangement's answer alone less the new
        law's (``new``, clamped), and the decrement that brings it to 0 over the blend."""
        o1, o2 = self._law_torque(self._outgoing, q1, q2, reference, dt)
        lim1, lim2 = self.gains.torque_limit
        if self._handover is not None:  # switched during a handover: from its answer
            self._shrink_handover()
        if self._handover is not None:
            h1, h2 = self._handover
            o1, o2 = max(-lim1, min(lim1, o1 + h1)), max(-lim2, min(lim2, o2 + h2))
        self._outgoing = None
        self.outgoing_torque = (o1, o2)
        h1, h2 = o1 - new1, o2 - new2
        if h1 == 0.0 and h2 == 0.0:
            self._handover = None
            return
        blend_time = self.gains.switch_blend_time
        share = dt / blend_time if blend_time > 0.0 else math.inf
        self._handover = (h1, h2)
        self._decrement = (min(BUMPLESS_STEP, abs(h1) * share),
                           min(BUMPLESS_STEP, abs(h2) * share))

    def _shrink_handover(self) -> None:
        """h moves towards 0 by the decrement; the handover ends when both reach it."""
        (h1, h2), (d1, d2) = self._handover, self._decrement
        h1 = h1 - d1 if h1 > d1 else (h1 + d1 if h1 < -d1 else 0.0)
        h2 = h2 - d2 if h2 > d2 else (h2 + d2 if h2 < -d2 else 0.0)
        self._handover = None if h1 == 0.0 and h2 == 0.0 else (h1, h2)
