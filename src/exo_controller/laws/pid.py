"""PID: independent joint PID in torque units, with anti-windup by back-calculation.

Per joint, on the measured angle and the observer's velocity z2:

    e = yd - q,   e' = yd' - z2
    v = kp e + I + kd e'               (the torque asked for)
    I' = ki e + (u - v) / Tt           (Tt = pid.tracking_time, u the torque applied)

(Astrom & Hagglund, Advanced PID Control, ISA 2006, sec. 3.5: while the actuator
saturates, the integral is driven back at rate 1/Tt towards what the actuator delivers
instead of winding up; it settles where v exceeds u by ki e Tt.) u is the torque the leg
got, as the plant reports it (the measured actuator output that sec. 3.5 prefers to a
model of it), so the controller's clamp, a drive's own lower limit and a switch's
handover all count. I is kept in N m (ki folded in), so a retuned ki changes the
integral's rate, not its value: no bump. Discretised over the period up to sample k, with
the shortfall u(k) - v(k-1) that exo_controller.adrc gives (what the leg got over that
period less what the law, with a handover, asked for at k - 1):

    I(k) = I(k-1) + dt ki e(k) + (dt / Tt) (u(k) - v(k-1))

which is I(k) = I(k-1) + dt ki e(k) while nothing falls short. Held at a limit the
correction's pole is 1 - dt / Tt: the controller refuses Tt < dt (adrc's
check_discrete_stability). I starts at 0 when the law becomes active. The velocity is the
observer's, as for computed torque (a quantised encoder's difference quotient is noise).
A lagging or delayed actuator also makes u differ from v for a moment (clinical_realistic's
20 Hz lag and 1-sample delay against Tt = 70 ms), and the integral then takes part of the
command's change back, the price of measuring u instead of modelling it: on
clinical_realistic the RMSE rose from 0.00152 / 0.00362 rad (hip / knee, the previous
back-calculation on the law's own clip) to 0.00170 / 0.00409, TV(u) fell from 912 / 140 to
878 / 122 N m/s; on clinical_stride (no lag) they are unchanged within 0.4 %.

On m y'' = u (no gravity, no friction) the closed loop's characteristic polynomial is
m s^3 + kd s^2 + kp s + ki. The defaults place a triple pole at -wc, wc = 24.5 rad/s (the
paper's bandwidth, well below the observer's w0 = 160 that gives the velocity): kd = 3 m wc,
kp = 3 m wc^2, ki = m wc^3, with m the leg's inertia about each joint at the stride's mean
knee angle (-0.40 rad, Table I: hip M11 = 3.1 kg m^2, knee M22 = 0.286 kg m^2):
hip kp = 5580 N m/rad, ki = 45600 N m/(rad s), kd = 228 N m s/rad; knee 515, 4210, 21.0.
The integral takes the gravity torque (up to 38 N m at the hip), which a PD would leave
as a steady error. Tt = sqrt(Ti Td) = sqrt(3) / wc = 0.07 s (Astrom & Hagglund's rule of
thumb, Ti = kp / ki, Td = kd / kp).

Linear part: the law without the torque limit, itself linear: the back-calculation still
acts where the applied torque differs from the request (a lagging actuator), as it does
running.
"""
from __future__ import annotations

from .law import NO_SHORTFALL, Law, pair_spec

SPECS = (
    pair_spec("pid.kp", [5580.0, 515.0], "[hip, knee] PID proportional gain, N m/rad"),
    pair_spec("pid.ki", [45600.0, 4210.0], "[hip, knee] PID integral gain, N m/(rad s)",
              low_open=False),
    pair_spec("pid.kd", [228.0, 21.0], "[hip, knee] PID derivative gain, N m s/rad",
              low_open=False),
    pair_spec("pid.tracking_time", [0.07, 0.07], "[hip, knee] PID anti-windup tracking "
              "time Tt of the back-calculation, s", high=1e3),
)
FIELDS = {"pid_kp": "pid.kp", "pid_ki": "pid.ki", "pid_kd": "pid.kd",
          "pid_tracking_time": "pid.tracking_time"}


class Pid(Law):
    """Independent joint PID with anti-windup (see module docstring)."""

    name = "pid"
    acceleration_law = False

    def __init__(self, gains, nominal, linear: bool = False):
        super().__init__(gains, nominal, linear)
        self.reset()

    def reset(self) -> None:
        self.integral = [0.0, 0.0]

    def state(self) -> tuple[float, ...]:
        return tuple(self.integral)

    def set_state(self, values) -> None:
        i1, i2 = values
        self.integral = [i1, i2]

    def torque(self, q1: float, q2: float, hip, knee, reference, dt: float,
               shortfall=NO_SHORTFALL, clipped=NO_SHORTFALL) -> tuple[float, float]:
        yd1, dyd1, _, yd2, dyd2, _ = reference
        return (self._joint(0, yd1 - q1, dyd1 - hip.z2, dt, shortfall[0]),
                self._joint(1, yd2 - q2, dyd2 - knee.z2, dt, shortfall[1]))

    def _joint(self, i: int, e: float, de: float, dt: float, short: float) -> float:
        g = self.gains
        integral = (self.integral[i] + dt * g.pid_ki[i] * e
                    + (dt / g.pid_tracking_time[i]) * short)
        self.integral[i] = integral
        return g.pid_kp[i] * e + g.pid_kd[i] * de + integral
