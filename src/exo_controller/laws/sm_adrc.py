"""SM-ADRC (paper Eq. 17-20), per joint on the observer's estimates:

    e = yd - z1,   e' = yd' - z2,   s = e' + c e
    u0 = (|yd''| + K + c |e'|) sw(s)
    sw = sign(s) (the paper), sat(s / phi) or tanh(s / phi)   (sm.switching, phi =
         sm.boundary_layer)
    v  = u0 - z3

``sign`` makes the torque switch between two levels every few samples (its total variation
grows as 1/dt); ``sat`` and ``tanh`` are continuous within the boundary layer |s| < phi.

Linear part: u0 = (|yd''| + K) s / phi for every switching function: sw(s) = s / phi (the
slope ``sat`` has, and ``tanh``'s at s = 0), and c |e'| sw(s) left out, as its derivative
is 0 on the surface e = e' = 0: the equivalent linear part of the law near its sliding
surface.
"""
from __future__ import annotations

from exo_common.params import ParamSpec

from .law import NO_SHORTFALL, Law, pair_spec

SWITCHING = ("sign", "sat", "tanh")
SPECS = (
    pair_spec("sm.K", [20.0, 100.0], "[hip, knee] SM-ADRC switching gain K = Delta_f, "
              "rad/s^2", low_open=False),
    # the paper's c = [0.1, 0.01], sign and phi 1 are the paper_match_* scenarios'; these
    # pass exo stability on every paper and stride scenario (docs/stability.md)
    pair_spec("sm.c", [40.0, 40.0], "[hip, knee] SM-ADRC sliding surface slope c, 1/s"),
    ParamSpec("sm.switching", "string", "sat", "SM-ADRC switching function",
              choices=SWITCHING),
    pair_spec("sm.boundary_layer", [0.5, 1.0], "[hip, knee] phi of sat/tanh switching, "
              "rad/s"),
)
FIELDS = {"sm_K": "sm.K", "sm_c": "sm.c", "sm_switching": "sm.switching",
          "sm_boundary_layer": "sm.boundary_layer"}


class SmAdrc(Law):
    """SM-ADRC (see module docstring)."""

    name = "sm_adrc"

    def acceleration(self, hip, knee, reference, dt: float, shortfall=NO_SHORTFALL,
                     clipped=NO_SHORTFALL) -> tuple[float, float]:
        yd1, dyd1, ddyd1, yd2, dyd2, ddyd2 = reference
        return (self._u0(0, hip, yd1, dyd1, ddyd1) - hip.z3,
                self._u0(1, knee, yd2, dyd2, ddyd2) - knee.z3)

    def _u0(self, i: int, eso, yd: float, dyd: float, ddyd: float) -> float:
        g = self.gains
        e = yd - eso.z1
        de = dyd - eso.z2
        c = g.sm_c[i]
        s = de + c * e
        if self.linear:
            return (abs(ddyd) + g.sm_K[i]) * s / g.sm_boundary_layer[i]
        ops = self.ops
        if g.sm_switching == "sign":
            sw = ops.sign(s)
        elif g.sm_switching == "sat":
            sw = ops.clip(s / g.sm_boundary_layer[i], -1.0, 1.0)
        else:
            sw = ops.tanh(s / g.sm_boundary_layer[i])
        return (abs(ddyd) + g.sm_K[i] + c * abs(de)) * sw

    def linear_description(self) -> str:
        g = self.gains
        return (f"; u0 = (|yd''| + K + c |e'|) {g.sm_switching}(s) analysed as "
                f"(|yd''| + K) s / phi with phi = {list(g.sm_boundary_layer)} (the "
                "equivalent linear part on the sliding surface)")
