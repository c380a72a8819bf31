"""Real-time scheduling of a node process, asked for through the environment.

The priority has to be taken before rclpy and Fast DDS start their threads, so
that they inherit it; a ROS parameter is read too late for that. Linux. The
orchestrator sets ``EXO_RT_PRIORITY`` for the processes of the critical path.
"""
from __future__ import annotations

import argparse
import os

RT_PRIORITY_ENV = "EXO_RT_PRIORITY"


def take_rt_priority() -> str | None:
    """Run this process under SCHED_FIFO if RT_PRIORITY_ENV asks; the reason if refused."""
    value = os.environ.get(RT_PRIORITY_ENV)
    if not value:
        return None
    try:
        param = os.sched_param(int(value))
        # every thread there is already (numpy's BLAS pool starts at import), then the ones
        # rclpy and Fast DDS start inherit it from this one
        for thread in _threads():
            os.sched_setscheduler(thread, os.SCHED_FIFO, param)
    except (OSError, ValueError) as err:
        return (f"{RT_PRIORITY_ENV}={value}: SCHED_FIFO refused ({err}); it needs root, "
                "CAP_SYS_NICE or an RLIMIT_RTPRIO of at least the priority, and a real-time "
                "budget (kernel.sched_rt_runtime_us)")
    return None


def _threads() -> set[int]:
    return {int(tid) for tid in os.listdir("/proc/self/task")}


def fifo_permitted(priority: int) -> bool:
    """Whether this process may take SCHED_FIFO ``priority`` (tried on the calling thread,
    undone): root, CAP_SYS_NICE or an RLIMIT_RTPRIO of at least ``priority``."""
    try:
        with fifo_thread(priority):
            return True
    except OSError:
        return False


class fifo_thread:
    """``with fifo_thread(priority):`` the calling thread, and the threads started in the
    block, under SCHED_FIFO; on the way out the calling thread gets its scheduling back
    and the threads started in the block that still run get the same. Priority 0
    changes nothing."""

    def __init__(self, priority: int):
        self.priority = priority
        self._saved = None
        self._before: set[int] = set()

    def __enter__(self):
        if self.priority:
            self._saved = (os.sched_getscheduler(0), os.sched_getparam(0))
            self._before = _threads()
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
        return self

    def __exit__(self, *_exc) -> None:
        if self._saved is None:
            return
        for tid in (_threads() - self._before) | {0}:
            try:
                os.sched_setscheduler(tid, *self._saved)
            except ProcessLookupError:
                pass  # the thread ended meanwhile
        self._saved = None


def parse_rt_priority(text: str) -> int:
    """An ``--rt-priority`` option's value: a SCHED_FIFO priority, 0 (normal scheduling) to 99."""
    if not (text.isascii() and text.isdigit() and 0 <= int(text) <= 99):
        raise argparse.ArgumentTypeError(f"expected an integer in 0..99, got {text!r}")
    return int(text)
