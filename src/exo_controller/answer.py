"""The controller's rules for one state sample: the node and the offline engine both obey them.

:meth:`AnswerRules.answer` takes the state of sample k (t = k dt) and says what the
controller does with it, in this order:

1. k is the sample answered last: ``REPEAT`` (the plant published it again in lockstep;
   the same command goes out again, nothing is computed);
2. k is older, or before sample 0: ``BACKWARDS`` (refused);
3. the reference for k has not arrived: ``WAIT`` (answer k again when it comes);
4. the safety monitor refuses torque: zero torque, ``FAULTED`` at the sample the fault
   latched at and ``SAFE_OFF`` at every later one (a pending law switch waits for ever);
5. a law switch is pending: the law changes, the torque is computed, ``SWITCHED``;
   ``torque_step`` is the step the switch itself caused: the torque answered less what the
   old arrangement alone would have answered at this sample (computed by the controller's
   handover: at most exo_controller.adrc.BUMPLESS_STEP per joint, |h0| dt / T with a
   ``switch.blend_time`` T). A switch before the first sample chooses the starting law
   and, like a switch to the law in force, causes no step;
6. otherwise the torque is computed: ``ANSWERED``.

The torque of an answer is ``torque``; the period of the computation is the time since
the sample answered before it (dt in lockstep). A computation that raises
NonFiniteInputError or DivergenceError gives ``FAILED``, the exception in ``error`` and
the sample unanswered (a repeated sample is computed again; a switch made stays pending,
so it is reported with the answer that succeeds). A non-finite measured velocity fails the
same way, before the safety monitor sees it (a NaN compares false with every limit).

Codes are small ints; from ``FAILED`` on the sample was new and its reference there.
Nothing here reads a clock, logs or allocates beyond the controller's own tuples.
"""
from __future__ import annotations

import math

from .adrc import AdrcController
from .errors import DivergenceError, NonFiniteInputError
from .safety import SafetyMonitor

WAIT = 0
REPEAT = 1
BACKWARDS = 2
FAILED = 3
ANSWERED = 4
SWITCHED = 5
SAFE_OFF = 6
FAULTED = 7

ZERO_TORQUE = (0.0, 0.0)


class AnswerRules:
    """What the controller answers to each state sample (see the module docstring)."""

    def __init__(self, controller: AdrcController, safety: SafetyMonitor, dt: float):
        self.controller = controller
        self.safety = safety
        self.dt = dt
        self.last_index = -1  # the sample answered last (-1: none yet)
        self.torque = ZERO_TORQUE  # the answer to last_index
        self.torque_step = ZERO_TORQUE  # of the last switch: the step it caused
        self.pending_law: str | None = None
        self._switched: bool | None = None  # a switch made, not yet reported: law changed
        self.error: Exception | None = None  # why the last FAILED failed
        self._latched = False
        # limits not enforced (a read-only parameter) never latch: nothing to check
        self._torque_allowed = safety.check if safety.enforce else None
        self._compute = controller.compute

    def switch_at_next_sample(self, controller_type: str) -> None:
        """Change the law at the next sample answered; of several requests the last wins."""
        self.pending_law = controller_type

    def answer(self, index: int, q1: float, q2: float, v1: float, v2: float, reference,
               applied: tuple[float, float]) -> int:
        """The rule for the state of sample ``index``: position (q1, q2), velocity (v1, v2),
        ``applied`` the torque the plant says acted up to it, ``reference`` the sample
        (hip, hip', hip'', knee, knee', knee'') at ``index`` or None if not there."""
        last = self.last_index
        if index <= last:  # last >= -1: every index < 0 lands here
            return REPEAT if index == last >= 0 else BACKWARDS
        if reference is None:
            return WAIT
        if not math.isfinite(v1 + v2):  # compute() checks every other input itself
            self.error = NonFiniteInputError(f"non-finite velocity ({v1!r}, {v2!r})")
            return FAILED
        dt = self.dt
        allowed = self._torque_allowed
        if allowed is not None and not allowed(index * dt, q1, q2, v1, v2):
            self.last_index = index
            self.torque = ZERO_TORQUE  # safe torque off, latched
            if self._latched:
                return SAFE_OFF
            self._latched = True
            return FAULTED
        law = self.pending_law
        if law is not None:
            changed = self.controller.switch(law)
            self.pending_law = None
            if self._switched is None or changed:  # (a failed sample's switch is kept)
                self._switched = changed
        try:
            # the first computation starts the observers at q and takes no step of dt
            torque = self._compute(q1, q2, reference, (index - last) * dt, applied)
        except (NonFiniteInputError, DivergenceError) as err:
            self.error = err
            self.pending_law = law  # made already; reported with the answer that succeeds
            return FAILED
        self.last_index = index
        self.torque = torque
        if law is None:
            return ANSWERED
        changed = self._switched
        self._switched = None
        alone = self.controller.outgoing_torque
        if not changed or alone is None:  # the law in force, or nothing answered before
            alone = torque
        self.torque_step = (torque[0] - alone[0], torque[1] - alone[1])
        return SWITCHED
