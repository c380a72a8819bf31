"""ST-ADRC: super-twisting sliding mode on the observer's estimates, per joint:

    e = yd - z1,   e' = yd' - z2,   s = e' + c e
    u0 = yd'' + c e' + k1 |s|^(1/2) sign(s) + w,   w' = k2 sign(s)
    v  = u0 - z3                       (b0_mode makes it torque)

w is integrated per sample over the period up to it, w(k) = w(k-1) + dt k2 sign(s(k)),
and starts at 0 when the law becomes active. The discontinuity is in w', not in u: the
torque is continuous (the paper's SM-ADRC with ``sign`` switches the torque itself).

Anti-windup by conditional integration (Astrom & Hagglund, Advanced PID Control, ISA 2006,
sec. 3.5): w(k) = w(k-1) while the controller's clamp cut the joint's answer at the sample
before in the direction w would move (``clipped`` of exo_controller.adrc, answer less
request, of the opposite sign to s). Held at a limit, w then stays where it was instead
of growing as k2 t. Torque per joint grows with w (dtau_i / dw_i is M_hat_ii > 0 in
inertia mode, 1 / b0_i in scalar mode), so the joint's own clamp is the one to look at.
The test is on the controller's clamp, which is exact (0 when nothing was cut), not on the
torque the plant reports, which a lagging or delayed actuator makes differ at every
sample: a drive limit below ``torque_limit`` therefore does not hold w; set
``torque_limit`` at or below the drive's.

Why it converges. With the ESO z1' = z2 + l1 (y - z1), z2' = z3 + v + l2 (y - z1), along
the law

    s' = -k1 |s|^(1/2) sign(s) - w + rho,   rho = -(l2 + c l1) (y - z1),

which with x2 = rho - w is the super-twisting algorithm s' = -k1 |s|^(1/2) sign(s) + x2,
x2' = -k2 sign(s) + rho' (Levant, "Sliding order and sliding accuracy in sliding mode
control", Int. J. Control 58(6), 1993). Gain rules:

- Levant, "Higher-order sliding modes, differentiation and output-feedback control",
  Int. J. Control 76(9-10), 2003: for |rho'| <= L, k1 = 1.5 sqrt(L), k2 = 1.1 L give
  s = s' = 0 after a finite time;
- Moreno & Osorio, "Strict Lyapunov functions for the super-twisting algorithm",
  IEEE Trans. Automatic Control 57(4), 2012: without perturbation (rho' = 0) any
  k1, k2 > 0 converges in finite time.

On s = 0 the error obeys e' = -c e. Sampled at dt, s does not stay at 0 but in a band of
order (k1 dt)^2 (the discrete super-twisting's accuracy, Levant 2003): about 1e-4 rad/s.

Defaults, per joint [hip, knee]:

- c = 24.5 1/s: the paper's closed-loop bandwidth wc (kp = wc^2 = 600, kd = 2 wc = 49),
  chosen when that was the PD-ADRC's default (the stable defaults moved PD-ADRC to
  wc = 40 and the observers to w0 = 160; these gains were kept: with them ST-ADRC passes
  exo stability on every paper and stride scenario, and is marginal, |z| <= 1.001, on
  the realistic leg);
- L = [30, 80] rad/s^3, re-measured at the default w0 = 160 rad/s (zero-order-hold
  observer: rho is its correction per sample, rho(k) = -(Lc2 + c Lc1) / dt (y(k) - zp1(k)),
  so on y - z1 the equivalent l1 = Lc1 / (dt beta^3) = 616 and l2 = 9.8e4, 28 % above
  3 w0 and 3 w0^2): along clinical_stride after the start-up (t >= 0.5 s), b0_mode inertia,
  |rho'| (differenced per 1 ms sample, unfiltered) is at most 22 (hip) and 67 (knee) under
  PD-ADRC with feedforward, 22 and 68 under ST-ADRC itself. Levant's rule asks
  k1 >= 1.5 sqrt(L) = [7.1, 12.3] and k2 >= 1.1 L = [24, 74]: the shipped k1 = [8.2, 13.4]
  and k2 = [33, 88] meet it on clinical_stride (they cover L up to [30, 80]). rho falls as
  the observer speeds up (about 3 f' / w0): the 26 / 77 first quoted here, at w0 = 98, left
  out c l1, and counted in full (38 / 112) these gains would not have met it.
  On the realistic leg (clinical_realistic, clinical_uncertain) no gain meets it: rho' is
  then the encoder's noise and quantisation differenced (4e4 rms, 1.5e5 to 1.7e5 at most),
  and with an ideal encoder the friction reversals still give 250 / 1100; s does not slide
  there (|s| 0.04 / 0.07 rad/s rms, against 4e-5 / 1e-4 on clinical_stride), and gains at
  Levant's values for the ideal encoder saturate the drives. The condition therefore does
  not choose the gains on the realistic leg: a study of the defaults across the population
  does, and has not been run yet. (With b0_mode scalar the
  hip/knee coupling the scalar b0 ignores makes |rho'| reach 2e4 / 7e4 on clinical_stride.)
  Measured on 2026-12-25 with the offline engine; the method is in
  docs/controllers.md.

Linear part (for the linear analysis only, ``st.boundary_layer`` phi; it plays no part in
the running law): the secant slopes over the boundary layer |s| <= phi,
k1 |s|^(1/2) sign(s) -> k1 s / sqrt(phi) and k2 sign(s) -> k2 s / phi. Then
(p + c)(p^2 + a p + b) e = 0 with a = k1 / sqrt(phi), b = k2 / phi; with Levant's ratio
of k1 to k2 its damping is 1.5 / (2 sqrt(1.1)) = 0.72 for every phi, its natural
frequency sqrt(1.1 L / phi). The defaults phi = 1.1 L / wc^2 = [0.055, 0.147] rad/s
put that frequency at wc: the analysis then describes the law after a perturbation of s
of that size; converged, |s| is far smaller and the law's slope far higher (the
chattering band above), which no linear analysis captures.
"""
from __future__ import annotations

import math

from .law import NO_SHORTFALL, Law, pair_spec

SPECS = (
    pair_spec("st.c", [24.5, 24.5], "[hip, knee] ST-ADRC sliding surface slope c, 1/s"),
    pair_spec("st.k1", [8.2, 13.4], "[hip, knee] ST-ADRC gain k1 of k1 |s|^(1/2) sign(s), "
              "rad^(1/2)/s^(3/2) (Levant: 1.5 sqrt(L))"),
    pair_spec("st.k2", [33.0, 88.0], "[hip, knee] ST-ADRC gain k2 of w' = k2 sign(s), "
              "rad/s^3 (Levant: 1.1 L)"),
    pair_spec("st.boundary_layer", [0.055, 0.147], "[hip, knee] ST-ADRC phi of the linear "
              "analysis only (secant slopes over |s| <= phi), rad/s"),
)
FIELDS = {"st_c": "st.c", "st_k1": "st.k1", "st_k2": "st.k2",
          "st_boundary_layer": "st.boundary_layer"}


class StAdrc(Law):
    """ST-ADRC (see module docstring)."""

    name = "st_adrc"

    def __init__(self, gains, nominal, linear: bool = False):
        super().__init__(gains, nominal, linear)
        self.reset()

    def reset(self) -> None:
        self.w = [0.0, 0.0]

    def state(self) -> tuple[float, ...]:
        return tuple(self.w)

    def set_state(self, values) -> None:
        w1, w2 = values
        self.w = [w1, w2]

    def acceleration(self, hip, knee, reference, dt: float, shortfall=NO_SHORTFALL,
                     clipped=NO_SHORTFALL) -> tuple[float, float]:
        yd1, dyd1, ddyd1, yd2, dyd2, ddyd2 = reference
        return (self._u0(0, hip, yd1, dyd1, ddyd1, dt, clipped[0]) - hip.z3,
                self._u0(1, knee, yd2, dyd2, ddyd2, dt, clipped[1]) - knee.z3)

    def _u0(self, i: int, eso, yd: float, dyd: float, ddyd: float, dt: float,
            cut: float) -> float:
        g = self.gains
        c, k1, k2 = g.st_c[i], g.st_k1[i], g.st_k2[i]
        de = dyd - eso.z2
        s = de + c * (yd - eso.z1)
        if self.linear:
            phi = g.st_boundary_layer[i]
            root = k1 * s / math.sqrt(phi)
            w = self.w[i] + dt * k2 * s / phi
        else:
            ops = self.ops
            sign = ops.sign(s)
            root = k1 * ops.sqrt(abs(s)) * sign
            # held while the clamp cut the answer the way w would move it (module docstring)
            w = ops.where(cut * sign < 0.0, self.w[i], self.w[i] + dt * k2 * sign)
        self.w[i] = w
        return ddyd + c * de + root + w

    def linear_description(self) -> str:
        phi = list(self.gains.st_boundary_layer)
        return (f"; k1 |s|^(1/2) sign(s) analysed as k1 s / sqrt(phi) and k2 sign(s) as "
                f"k2 s / phi with phi = {phi} (secant slopes over the boundary layer, the "
                "equivalent linear part)")
