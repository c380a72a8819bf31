"""Computed torque: the model-based baseline the paper's introduction names.

    e = yd - q  (q measured),   e' = yd' - q_dot,   q_dot = z2 (the observers' estimate)
    a = yd'' + kp e + kd e'
    u = M_hat(q) a + C_hat(q, q_dot) q_dot + G_hat(q)

with the controller's nominal model (``nominal_model.*``, scaled by
``nominal_mismatch.*``). With the model exact the leg obeys q'' = a, so the error obeys
e'' + kd e' + kp e = 0: poles at the roots of s^2 + kd s + kp. The defaults kp = wc^2 =
600, kd = 2 wc = 49 put a double pole at -wc, wc = 24.5 rad/s (the paper's bandwidth;
PD-ADRC's defaults are at wc = 40 since the stable defaults).

The velocity is the observer's z2 rather than a measurement: a velocity from a quantised
encoder is a difference quotient, its noise the count size over dt (1 ms at 14 bit:
0.38 mrad / 1 ms = 0.38 rad/s per count), which kd would put into the torque. The
observers run under every law anyway, so that a switch finds them converged.

C_hat q_dot + G_hat is taken from the nominal model's own forward dynamics at zero
torque, a_free = M_hat^-1 (-C_hat q_dot - G_hat), as -M_hat a_free, so that

    u = M_hat(q) (a - a_free(q, q_dot))

uses the model's equations once, where they are written (exo_plant.model). The law is
smooth: its linear part is itself.
"""
from __future__ import annotations

from .law import NO_SHORTFALL, Law, pair_spec

SPECS = (
    pair_spec("ct.kp", [600.0, 600.0], "[hip, knee] computed torque proportional gain, "
              "1/s^2"),
    pair_spec("ct.kd", [49.0, 49.0], "[hip, knee] computed torque derivative gain, 1/s",
              low_open=False),
)
FIELDS = {"ct_kp": "ct.kp", "ct_kd": "ct.kd"}


class ComputedTorque(Law):
    """Computed torque (see module docstring)."""

    name = "computed_torque"
    acceleration_law = False

    def torque(self, q1: float, q2: float, hip, knee, reference, dt: float,
               shortfall=NO_SHORTFALL, clipped=NO_SHORTFALL) -> tuple[float, float]:
        yd1, dyd1, ddyd1, yd2, dyd2, ddyd2 = reference
        g = self.gains
        kp1, kp2 = g.ct_kp
        kd1, kd2 = g.ct_kd
        dq1, dq2 = hip.z2, knee.z2
        model = self.nominal
        free1, free2 = model.accel(q1, q2, dq1, dq2, 0.0, 0.0)
        a1 = ddyd1 + kp1 * (yd1 - q1) + kd1 * (dyd1 - dq1) - free1
        a2 = ddyd2 + kp2 * (yd2 - q2) + kd2 * (dyd2 - dq2) - free2
        m11, m12, m22 = model.inertia(q2)
        return m11 * a1 + m12 * a2, m12 * a1 + m22 * a2
