"""PD-ADRC (paper Eq. 11-12), per joint on the observer's estimates:

    e = yd - z1,   e' = yd' - z2
    u0 = kp e + kd e'                  (pd.feedforward false: the paper's form)
    u0 = yd'' + kp e + kd e'           (pd.feedforward true: the usual LADRC tracking form)
    v  = u0 - z3                       (the acceleration asked for; b0_mode makes it torque)

With y'' = f + b0 u, z3 = f and b0 exact, the loop is y'' = u0: the paper's form tracks
with an error e'' + kd e' + kp e = yd''; with the feedforward the error obeys
e'' + kd e' + kp e = 0, poles at the roots of s^2 + kd s + kp (kp = wc^2, kd = 2 wc:
a double pole at -wc). The law is linear: its linear part is itself.
"""
from __future__ import annotations

from exo_common.params import ParamSpec

from .law import NO_SHORTFALL, Law, pair_spec

SPECS = (
    # wc = 40 rad/s: kp = wc^2, kd = 2 wc (the paper's wc = 24.5 lags the stride's knee out
    # of its range; the paper_match_* scenarios keep it)
    pair_spec("pd.kp", [1600.0, 1600.0], "[hip, knee] PD-ADRC proportional gain, 1/s^2"),
    pair_spec("pd.kd", [80.0, 80.0], "[hip, knee] PD-ADRC derivative gain, 1/s",
              low_open=False),
    ParamSpec("pd.feedforward", "bool", False,
              "PD-ADRC adds yd'' to u0 (false: the paper's form)"),
)
# AdrcGains field -> parameter name
FIELDS = {"kp": "pd.kp", "kd": "pd.kd", "pd_feedforward": "pd.feedforward"}


class PdAdrc(Law):
    """PD-ADRC (see module docstring)."""

    name = "pd_adrc"

    def acceleration(self, hip, knee, reference, dt: float, shortfall=NO_SHORTFALL,
                     clipped=NO_SHORTFALL) -> tuple[float, float]:
        yd1, dyd1, ddyd1, yd2, dyd2, ddyd2 = reference
        g = self.gains
        kp1, kp2 = g.kp
        kd1, kd2 = g.kd
        u1 = kp1 * (yd1 - hip.z1) + kd1 * (dyd1 - hip.z2)
        u2 = kp2 * (yd2 - knee.z1) + kd2 * (dyd2 - knee.z2)
        if g.pd_feedforward:
            u1 = u1 + ddyd1
            u2 = u2 + ddyd2
        return u1 - hip.z3, u2 - knee.z3
