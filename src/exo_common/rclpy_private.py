"""Every use of rclpy's private API in exo-adrc, checked against the rclpy it was written for.

rclpy has no public wait set and no public way to take a message without its
executor; the 1 kHz wait loop (:class:`exo_common.ros.HotPath`) and the bag recorder
need both. They get them here, through the calls rclpy's own executor and
``wait_for_message`` make: rclpy's C module (``rclpy.impl.implementation_singleton``),
its ``WaitSet``, and the C handles behind the ``handle`` of a context, subscription or
timer (entered as a context manager so rcl does not destroy them while in use).

Written against rclpy 7.1.6 (ros-jazzy-rclpy==7.1.6, ROS 2 Jazzy). :func:`implementation`
checks, on first use, that the installed rclpy has every name used here, and otherwise
raises :class:`PrivateApiMissing` naming them.
"""
from __future__ import annotations

import functools
from contextlib import ExitStack
from importlib import metadata

from .errors import ExoError

WRITTEN_FOR = "7.1.6"
DISTRIBUTION = "ros-jazzy-rclpy"
# what this module uses of rclpy's C module: classes, and their methods after the dot
C_MODULE_NAMES = (
    "WaitSet", "WaitSet.clear_entities", "WaitSet.add_subscription", "WaitSet.add_timer",
    "WaitSet.wait", "WaitSet.is_ready",
    "Context", "Context.__enter__", "Context.__exit__",
    "Subscription", "Subscription.take_message", "Subscription.__enter__",
    "Subscription.__exit__",
    "Timer", "Timer.call_timer", "Timer.__enter__", "Timer.__exit__",
)


class PrivateApiMissing(ExoError, ImportError):
    """The installed rclpy lacks private names that exo-adrc uses."""


def missing_names(c_module) -> list[str]:
    """The names of C_MODULE_NAMES that ``c_module`` (rclpy's C module) does not have."""
    missing = []
    for name in C_MODULE_NAMES:
        owner, _, attribute = name.rpartition(".")
        if owner and f"_rclpy.{owner}" in missing:
            continue  # the class is missing: its methods are not listed one by one
        where = getattr(c_module, owner, None) if owner else c_module
        if where is None or not hasattr(where, attribute):
            missing.append(f"_rclpy.{name}")
    return missing


def check(c_module) -> None:
    """PrivateApiMissing, naming the rclpy this was written for and what is missing, if
    ``c_module`` lacks any of C_MODULE_NAMES."""
    missing = missing_names(c_module)
    if missing:
        raise PrivateApiMissing(
            f"exo_common.rclpy_private was written for rclpy {WRITTEN_FOR} ({DISTRIBUTION}=="
            f"{WRITTEN_FOR}); the installed rclpy ({_installed_version()}) lacks "
            f"{', '.join(missing)}: pin {DISTRIBUTION}=={WRITTEN_FOR} or port that module")


def _installed_version() -> str:
    try:
        return f"{DISTRIBUTION} {metadata.version(DISTRIBUTION)}"
    except metadata.PackageNotFoundError:
        return f"no {DISTRIBUTION} distribution"


@functools.cache
def implementation():
    """rclpy's C module, once :func:`check` has passed (checked on the first call)."""
    try:
        from rclpy.impl.implementation_singleton import rclpy_implementation
    except ImportError as err:
        raise PrivateApiMissing(
            f"exo_common.rclpy_private was written for rclpy {WRITTEN_FOR}; the installed "
            f"rclpy ({_installed_version()}) has no "
            f"rclpy.impl.implementation_singleton.rclpy_implementation: {err}") from None
    check(rclpy_implementation)
    return rclpy_implementation


class WaitSet:
    """A wait set of some subscriptions and timers of one context, as rclpy's executor
    builds one. Their handles are held (not destroyable) until :meth:`close`."""

    def __init__(self, context, subscriptions, timers):
        self._held = ExitStack()
        for entity in [context, *subscriptions, *timers]:
            self._held.enter_context(entity.handle)
        self._subscriptions = [s.handle for s in subscriptions]
        self._timers = [t.handle for t in timers]
        self._wait_set = implementation().WaitSet(len(subscriptions), 0, len(timers), 0, 0, 0,
                                                  context.handle)

    def wait(self, timeout_ns: int) -> None:
        """Until one of the entities is ready or ``timeout_ns`` has passed."""
        wait_set = self._wait_set
        wait_set.clear_entities()
        for handle in self._subscriptions:
            wait_set.add_subscription(handle)
        for handle in self._timers:
            wait_set.add_timer(handle)
        wait_set.wait(timeout_ns)

    def timer_ready(self, index: int) -> bool:
        """Whether timer ``index`` (in the order given) was ready at the last wait."""
        return self._wait_set.is_ready("timer", index)

    def close(self) -> None:
        self._held.close()

    def __enter__(self):
        return self

    def __exit__(self, *_exc) -> None:
        self.close()


def call_timer(timer) -> None:
    """Tell rcl that ``timer``'s period was served: it schedules the next one."""
    timer.handle.call_timer()


def take_all(subscription, deliver) -> int:
    """``deliver(message)`` for every message queued on ``subscription`` (its serialized
    bytes if the subscription is raw), without waiting; how many. The handle is held
    meanwhile."""
    handle = subscription.handle
    with handle:
        take, msg_type, raw = handle.take_message, subscription.msg_type, subscription.raw
        count = 0
        while True:
            taken = take(msg_type, raw)
            if taken is None:
                return count
            deliver(taken[0])
            count += 1
