"""What every control law of the controller is: its interface and its parameter helper.

A law turns the observers' estimates, the measured angles and the reference sample into a
torque request for both joints. The controller (exo_controller.adrc) owns the observers,
the b0 conversion, the torque limit and the switch between laws; a law owns only its own
equations and states (integrals), which start at zero whenever it becomes active.

``acceleration`` laws (the ADRC ones) return v, the acceleration asked for, which the
controller turns into torque by ``b0_mode``; the others return torque directly.
``dt`` is the period the observers advanced by at this sample (0 at the first sample, when
they start at the measurement): a law integrates over it. ``shortfall`` and ``clipped``
are the anti-windup's signals per joint [hip, knee], N m (exo_controller.adrc): the torque
the leg got at the sample before less what the law asked for (with a switch's handover),
and the part of that difference the controller's own clamp made; (0, 0) at a law's first
sample. A law with an integral uses one of them; the others ignore both.

With ``linear`` a law computes its equivalent linear part instead (exo_controller.adrc's
``linear_part``): a non-smooth term is replaced by a linear one, and
:meth:`Law.linear_description` says how, for the report of the analysis.
"""
from __future__ import annotations

from exo_common.ops import SCALAR
from exo_common.params import ParamSpec

NO_SHORTFALL = (0.0, 0.0)  # the anti-windup's signals when nothing fell short


def pair_spec(name, default, description, low=0.0, low_open=True, high=1e9,
              read_only=False) -> ParamSpec:
    """A [hip, knee] double_array parameter."""
    return ParamSpec(name, "double_array", default, description, low=low,
                     low_open=low_open, high=high, length=2, read_only=read_only)


class Law:
    """Base of the laws: no state, nothing replaced in its linear part."""

    name = ""
    acceleration_law = True  # returns v (converted by b0_mode) rather than torque

    def __init__(self, gains, nominal, linear: bool = False):
        """``gains``: the controller's AdrcGains (the controller sets a retuned one);
        ``nominal``: its nominal ExoskeletonModel (None for a law that needs none), whose
        ``ops`` (exo_common.ops) the law computes with: floats, or arrays of many legs."""
        self.gains = gains
        self.nominal = nominal
        self.ops = SCALAR if nominal is None else nominal.ops
        self.linear = linear

    def reset(self) -> None:
        """Forget the law's own states (it is becoming active)."""

    def state(self) -> tuple[float, ...]:
        """The law's own states, for the controller's state()."""
        return ()

    def set_state(self, values) -> None:
        """Take :meth:`state` back; refuses a tuple of another length."""
        if len(values):
            raise ValueError(f"{self.name} has no state of its own, got {len(values)} values")

    def linear_description(self) -> str:
        """What its linear part replaces, as a clause after "<law> without torque limit"
        ('' when nothing)."""
        return ""
