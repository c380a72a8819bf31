"""Real-time scheduling of a node process, asked for through the environment.

The priority has to be taken before rclpy and Fast DDS start their threads, so
that they inherit it; a ROS parameter is read too late for that. Linux. The
orchestrator sets ``EXO_RT_PRIORITY`` for the processes of the critical path.
"""
from __future__ import annotations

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
        for thread in os.listdir("/proc/self/task"):
            os.sched_setscheduler(int(thread), os.SCHED_FIFO, param)
    except (OSError, ValueError) as err:
        return (f"{RT_PRIORITY_ENV}={value}: SCHED_FIFO refused ({err}); it needs root or "
                "CAP_SYS_NICE and a real-time budget (kernel.sched_rt_runtime_us)")
    return None


def fifo_permitted() -> bool:
    """Whether this process may take SCHED_FIFO (tried on the calling thread, undone)."""
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, policy, param)
    return True


class fifo_thread:
    """``with fifo_thread(priority):`` the calling thread (and the threads it starts)
    under SCHED_FIFO, its scheduling restored after; priority 0 changes nothing."""

    def __init__(self, priority: int):
        self.priority = priority
        self._saved = None

    def __enter__(self):
        if self.priority:
            self._saved = (os.sched_getscheduler(0), os.sched_getparam(0))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
        return self

    def __exit__(self, *_exc) -> None:
        if self._saved is not None:
            os.sched_setscheduler(0, *self._saved)
            self._saved = None
