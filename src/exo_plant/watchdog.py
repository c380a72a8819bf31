"""The realtime plant's command watchdog: safe torque off without fresh commands.

Judged for each sample at its due time (a sample integrated late, in a catch-up,
gets what it would have had on time). The torque goes off when the newest command
arrived more than ``timeout`` before the due time (``silent``: a dead or stopped
controller), or answers a sample more than ``timeout`` older than the one due
(``lagging``: a controller that answers, but late).
"""
from __future__ import annotations


class CommandWatchdog:
    def __init__(self, timeout: float, dt: float):
        self.timeout = timeout  # s; writable while running (command_timeout)
        self.dt = dt

    def verdict(self, due_time: float, command_time: float, due_sample: int,
                answered_sample: int) -> str | None:
        """None when the newest command may be applied, else why not ('silent' or
        'lagging'). Times in s on one clock; samples by index."""
        if due_time - command_time > self.timeout:
            return "silent"
        if (due_sample - answered_sample) * self.dt > self.timeout:
            return "lagging"
        return None
