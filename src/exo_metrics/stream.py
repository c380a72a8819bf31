"""Indices from a stream of plant samples and reference chunks, in any arrival order.

Used by the metrics node (live) and by ``exo bag-metrics`` (from a bag), so
both compute the same numbers from the same samples: each /joint_states sample
k (q_k and the torque it carries) meets the reference sample k; samples are
taken in stamp order, a repeated stamp is ignored, a gap is counted, and a
sample with a non-finite value is refused and counted (never accumulated).
"""
from __future__ import annotations

import math
from collections import deque

from exo_common.guard import MessageGuard
from exo_trajectory.buffer import ReferenceBuffer

from .accumulator import MetricsAccumulator


class MetricsStream:
    """Feeds a :class:`MetricsAccumulator` from samples and reference chunks."""

    def __init__(self, dt: float, on_sample=None):
        self.accumulator = MetricsAccumulator(dt)
        self.reference = ReferenceBuffer()
        self.first_sample = None
        self.last_sample = -1
        self.lost_samples = 0
        self.rejected_samples = 0
        self._on_sample = on_sample  # called with the index of every sample accumulated
        self._queue: deque = deque()  # (index, q1, q2, u1, u2) waiting for their reference

    def add_reference(self, start: int, samples) -> None:
        self.reference.add(start, samples)
        self._drain()

    def add_state(self, index: int, q1: float, q2: float, u1: float, u2: float) -> bool:
        """Take sample ``index``; False if refused (a repeat, older than the last one,
        or not finite)."""
        if index <= self.last_sample:
            return False
        if not math.isfinite(q1 + q2 + u1 + u2):
            self.rejected_samples += 1
            return False
        if self.first_sample is None:
            self.first_sample = index
        elif index > self.last_sample + 1:
            self.lost_samples += index - self.last_sample - 1
        self.last_sample = index
        self._queue.append((index, q1, q2, u1, u2))
        self._drain()
        return True

    @property
    def waiting(self) -> int:
        """Samples held back until their reference arrives."""
        return len(self._queue)

    def _drain(self) -> None:
        queue, update, reference = self._queue, self.accumulator.update, self.reference
        while queue:
            index, q1, q2, u1, u2 = queue[0]
            ref = reference.get(index)
            if ref is None:
                return
            queue.popleft()
            update(ref[0] - q1, ref[3] - q2, u1, u2)
            reference.discard_before(index)
            if self._on_sample is not None:
                self._on_sample(index)

    def summary(self) -> dict:
        return {"samples": self.accumulator.samples, "first_sample": self.first_sample,
                "last_sample": self.last_sample,
                "lost_samples": self.lost_samples, "rejected_samples": self.rejected_samples,
                "waiting_for_reference": self.waiting,
                "dt": self.accumulator.dt, "joints": self.accumulator.result()}


def take_state_message(stream: MetricsStream, guard: MessageGuard, data: bytes) -> None:
    """One /joint_states message (CDR bytes), checked by ``guard`` and the stamp rule, into
    ``stream``: what the metrics node does live and ``exo bag-metrics`` does from a bag."""
    sample = guard.read(data)
    if sample is None:
        return  # refused and counted
    index, position, _velocity, effort = sample
    if index < stream.last_sample:
        guard.refuse("stamp_backwards")
    else:  # the same stamp again is a sample the plant published twice
        stream.add_state(index, position[0], position[1], effort[0], effort[1])
