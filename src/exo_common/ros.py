"""rclpy helpers shared by the node modules (the only module here that imports rclpy).

* parameters declared from the cores' :class:`~exo_common.params.ParamSpec`
  schemas with a ``ParameterDescriptor`` each, the on-set callback registered
  first, so a bad value in a parameter file or a live ``ros2 param set`` is
  refused with the same reason the offline loader gives;
* stamps <-> sample indices;
* the exit path for a node refused at start (one line, status 2).
"""
from __future__ import annotations

import os
import sys
import threading
import time
import traceback

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.callback_groups import CallbackGroup
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from . import rclpy_private
from .errors import ExoError
from .params import ParameterError, ParamSpec
from .realtime import take_rt_priority

_ROS_TYPES = {"double": ParameterType.PARAMETER_DOUBLE,
              "int": ParameterType.PARAMETER_INTEGER,
              "bool": ParameterType.PARAMETER_BOOL,
              "string": ParameterType.PARAMETER_STRING,
              "double_array": ParameterType.PARAMETER_DOUBLE_ARRAY}
START_REFUSED = 2

# QoS of the graph's topics, in one place so every endpoint matches.
# Writers are reliable and transient-local with seconds of history: a reader that
# drops a packet on a busy machine gets it resent from there, and one that the
# writer matches a moment late (matching is not symmetric: a reader can see a
# writer before the writer sees it) still receives every sample.


def _kept(depth: int) -> QoSProfile:
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


STATE_QOS = _kept(5000)      # /joint_states
COMMAND_QOS = _kept(5000)    # /joint_command, /exo/eso
REFERENCE_QOS = _kept(64)    # /exo/reference, in chunks
CLOCK_QOS = _kept(500)       # /clock
REPORT_QOS = _kept(500)      # /exo/metrics, /diagnostics
PACING_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)  # latest /clock only
# the plant's forward_effort commands: reliable and volatile, what ros2_controllers'
# forward controllers subscribe with (SystemDefaultsQoS), so that any publisher matches
# (a transient-local reader matches no volatile writer: ros2 topic pub's); a command lost
# before matching is asked for again by the lockstep resend
EFFORT_COMMAND_QOS = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.VOLATILE)
# /robot_description: latched, as robot_state_publisher offers it
DESCRIPTION_QOS = _kept(1)


def hot_publisher(node, msg_type, topic, qos):
    """A publisher on the 1 kHz path, without rclpy's default QoS-event handlers:
    each is one more entity the executor scans on every wake-up."""
    return node.create_publisher(msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(
        use_default_callbacks=False))


class StartRefused(ExoError, ValueError):
    """A node cannot start with its parameters; the message is one line."""


class StopNode(ExoError, RuntimeError):
    """Raised from a callback to end the node's process with ``exit_code``."""

    def __init__(self, exit_code: int, reason: str):
        super().__init__(reason)
        self.exit_code = exit_code


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    d = ParameterDescriptor(name=spec.name, type=_ROS_TYPES[spec.type],
                            description=spec.description, read_only=spec.read_only,
                            additional_constraints=spec.allowed())
    # A descriptor range is closed and scalar-only: it shows tools (ros2 param describe)
    # the bounds and rclpy checks them first; an open bound (e.g. dt > 0) and arrays are
    # checked by the on-set callback, whose reason says which.
    if spec.type == "double" and spec.low is not None and spec.high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                     to_value=float(spec.high))]
    if spec.type == "int" and spec.low is not None and spec.high is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high))]
    return d


def _plain(value):
    """rclpy gives arrays as array.array; the cores want lists."""
    return list(value) if hasattr(value, "typecode") else value


def declare_from_specs(node, specs: tuple[ParamSpec, ...], on_change=None,
                       on_refused=None) -> dict:
    """Declare every parameter and return {name: value}.

    The validating callback is registered before the declarations so parameter
    file overrides are checked too. ``on_change(name, value)`` is called for
    accepted run-time changes of writable parameters; it may raise
    ParameterError to refuse. ``on_refused(reason)`` is told every run-time change
    refused here (out of its spec, or by ``on_change``), with the reason the caller gets.
    """
    by_name = {spec.name: spec for spec in specs}
    declared = {"done": False}

    def check(parameters) -> SetParametersResult:
        try:
            accepted = [(p.name, by_name[p.name].validate(_plain(p.value)))
                        for p in parameters if p.name in by_name]
            if declared["done"] and on_change is not None:
                for name, value in accepted:
                    on_change(name, value)
        except ParameterError as err:
            if declared["done"] and on_refused is not None:
                on_refused(str(err))
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)
    try:
        for spec in specs:
            node.declare_parameter(spec.name, spec.default, descriptor(spec))
    except InvalidParameterTypeException as err:
        raise StartRefused(f"{node.get_name()}: {err}".splitlines()[0]) from None
    except (InvalidParameterValueException, ParameterException) as err:
        raise StartRefused(f"{node.get_name()}: {err}".splitlines()[0]) from None
    declared["done"] = True
    return {spec.name: _plain(node.get_parameter(spec.name).value) for spec in specs}


def set_stamp(stamp, index: int, dt_ns: int) -> None:
    """Write sample time index * dt into a builtin_interfaces/Time."""
    stamp.sec, stamp.nanosec = divmod(index * dt_ns, 1_000_000_000)


class _ServedByHotPath(CallbackGroup):
    """Entities in this group are never picked by an executor: a HotPath serves them."""

    def can_execute(self, entity) -> bool:
        return False


class HotPath:
    """Serves a node's 1 kHz subscriptions and timers in its own wait loop.

    rclpy's executor rebuilds and scans a wait set of every entity of the node
    (parameter services, event handlers, ...) in Python on each wake-up, which
    costs more than the work a 1 kHz message brings. Entities created through
    this class sit in a callback group no executor takes, and :meth:`spin` waits
    on them alone, taking every queued message per wake-up. ``run_node`` runs
    :meth:`spin` in the main thread and the standard executor, for everything
    else, in a second thread; node code shared by both holds ``node.lock``.

    With ``poll_period`` the loop does not wake per message: it sleeps that long
    and then takes everything queued (for observers off the critical path, whose
    queues are deep enough to hold a period's messages).

    A handler's exception ends :meth:`spin` (``run_node`` then ends the node with it):
    the handlers refuse and count bad input without raising, so an exception is a bug
    or a fault, and a node that went on after one would answer some samples and not
    others.

    The wait set and the takes are rclpy's private API (:mod:`exo_common.rclpy_private`),
    checked against the installed rclpy when the first HotPath is made.
    """

    def __init__(self, node, poll_period: float | None = None):
        rclpy_private.implementation()
        self.node = node
        self.group = _ServedByHotPath()
        self.poll_period = poll_period
        self.subscriptions = []   # (subscription, its handler)
        self.timers = []

    def subscribe(self, msg_type, topic: str, handler, qos):
        """A subscription whose messages go to handler as serialized bytes (decoding them
        into rclpy's message objects costs more than most handlers' work)."""
        subscription = self.node.create_subscription(
            msg_type, topic, handler, qos, raw=True, callback_group=self.group,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        self.subscriptions.append((subscription, handler))
        return subscription

    def timer(self, period: float, callback):
        """A timer on the steady clock (wall-time jumps do not move a 1 kHz schedule)."""
        from rclpy.clock import Clock, ClockType

        timer = self.node.create_timer(period, callback, callback_group=self.group,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.timers = self.timers + [timer]  # a new list: spin() notices the change
        return timer

    def cancel_timer(self, timer) -> None:
        """Stop serving ``timer`` (the node destroys it when it is destroyed)."""
        timer.cancel()
        self.timers = [t for t in self.timers if t is not timer]

    def spin(self, stop=None, timeout: float = 0.05) -> None:
        """Serve until the context shuts down or ``stop.is_set()`` (a StopRequest or a
        threading.Event; seen within ``timeout``, or the poll period); a handler's exception
        propagates, unless the context was shut down meanwhile (a publication then fails
        for that reason alone)."""
        context = self.node.context
        timeout_ns = int((self.poll_period or timeout) * 1e9)
        stop = stop or threading.Event()
        try:
            while context.ok() and not stop.is_set():
                timers = self.timers
                waited = [] if self.poll_period else [s for s, _ in self.subscriptions]
                # the set is rebuilt only when the timers change
                with rclpy_private.WaitSet(context, waited, timers) as wait_set:
                    while timers is self.timers and context.ok() and not stop.is_set():
                        if waited or timers:
                            wait_set.wait(timeout_ns)
                        else:  # polling: rcl refuses to wait on an empty set
                            time.sleep(self.poll_period)
                        if not context.ok() or stop.is_set():
                            return  # asked to stop while waiting: serve nothing more
                        # messages first: a command that came with the timer's wake-up is
                        # the one that tick is for (taken after, the tick applied the
                        # command before it: a stale-command tick)
                        self.take_all()
                        for i, timer in enumerate(timers):
                            if wait_set.timer_ready(i):
                                rclpy_private.call_timer(timer)
                                timer.callback()
        except Exception:
            if context.ok():
                raise

    def take_all(self) -> int:
        """Hand every queued message to its handler without waiting; return how many."""
        count = 0
        for subscription, deliver in self.subscriptions:
            count += rclpy_private.take_all(subscription, deliver)
        return count


# Set by `exo run` for its children: the node stops when that process is gone, so a
# kill -9 of `exo run` leaves no node publishing behind it.
PARENT_PID_ENV = "EXO_PARENT_PID"
ORPHAN_POLL_S = 0.25
# On the way out, how long a node waits for its reliable readers to acknowledge what it
# published (a reader of a killed process never does: this bounds the wait for it)
FLUSH_TIMEOUT_S = 0.5


class StopRequest:
    """Why a node's process is to end: the first reason given wins. Signal handlers and
    other threads only ask; the main thread acts (see :func:`run_node`), seeing it at its
    next wake-up. Asking only stores the reason: a signal handler runs between two
    bytecodes of the main thread, and one that took a lock (threading.Event.set) would
    deadlock where the main thread already holds it."""

    def __init__(self):
        self.reason: str | None = None

    def ask(self, reason: str) -> None:
        if self.reason is None:
            self.reason = reason

    def is_set(self) -> bool:
        return self.reason is not None


def _stop_when_orphaned(parent_pid: int, stop: StopRequest) -> None:
    import rclpy

    while rclpy.ok() and not stop.is_set():
        if os.getppid() != parent_pid:
            print(f"error: the parent process {parent_pid} is gone; stopping", file=sys.stderr)
            stop.ask(f"the parent process {parent_pid} is gone")
            return
        time.sleep(ORPHAN_POLL_S)


def flush_publishers(node, timeout: float = FLUSH_TIMEOUT_S) -> None:
    """Wait, at most ``timeout`` in all, until every reliable reader has acknowledged
    everything ``node`` published."""
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout
    for publisher in node.publishers:
        left = max(0.0, deadline - time.monotonic())
        publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))


def run_node(make_node, args=None) -> int:
    """Create a node and serve it until it is asked to stop; the exit status is returned.

    A refused start prints one line and gives 2; :class:`StopNode` from a callback prints
    its reason and gives its code, and so does any other exception of a callback (a bug:
    its traceback is printed first), as status 1. With ``EXO_RT_PRIORITY=N`` in the
    environment the process first takes SCHED_FIFO priority N; with ``EXO_PARENT_PID=P``
    it stops once process P is no longer its parent. The executor runs in a second
    thread; the main thread serves the node's ``hot_path`` if it has one.

    Whatever ends it (SIGINT, SIGTERM, the parent gone, StopNode, a failed callback), the
    main thread then calls the node's ``safe_stop(reason)`` if it has one (while the
    executor thread still serves services, unless it is what failed) and waits for the
    reliable readers to acknowledge what the node published (:func:`flush_publishers`),
    so that its last messages, and a recorder's copy of them, are not lost with the
    process. Only then is the context shut down and
    the node destroyed, after the executor thread has left.
    """
    import signal

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    refused = take_rt_priority()
    if refused:
        print(f"error: {refused}", file=sys.stderr)
        return START_REFUSED
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopRequest()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda number, _frame: stop.ask(signal.Signals(number).name))
    node = None
    thread = None
    stopped: list[StopNode] = []

    def failed(err: Exception) -> None:
        if not isinstance(err, StopNode):
            traceback.print_exc()  # to the node's log; its last line stays the one-line reason
            err = StopNode(1, f"{type(err).__name__}: {err}")
        stopped.append(err)
        stop.ask(str(err))

    def spin_executor(executor):
        try:
            executor.spin()
        except ExternalShutdownException:
            pass
        except Exception as err:  # StopNode, or a failed service, timer or parameter callback
            failed(err)

    parent = os.environ.pop(PARENT_PID_ENV, None)
    if parent:
        threading.Thread(target=_stop_when_orphaned, args=(int(parent), stop),
                         daemon=True).start()
    try:
        try:
            node = make_node()
        except (StartRefused, ParameterError) as err:  # ParameterError: a core's check
            print(f"error: {err}", file=sys.stderr)   # across parameters
            return START_REFUSED
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        thread = threading.Thread(target=spin_executor, args=(executor,), daemon=True)
        thread.start()
        hot_path = getattr(node, "hot_path", None)
        try:
            if hot_path is not None:
                hot_path.spin(stop)
            else:
                while rclpy.ok() and not stop.is_set():
                    time.sleep(0.05)
        except Exception as err:
            failed(err)
        if rclpy.ok():
            safe_stop = getattr(node, "safe_stop", None)
            try:
                if safe_stop is not None:
                    safe_stop(stop.reason or "the context was shut down")
            finally:
                flush_publishers(node)
    finally:
        rclpy.try_shutdown()
        if thread is not None:
            thread.join(timeout=5.0)
        name = node.get_name() if node is not None else "node"
        if node is not None and not (thread is not None and thread.is_alive()):
            node.destroy_node()
    if stopped:
        print(f"error: {name}: {stopped[0]}", file=sys.stderr)
        return stopped[0].exit_code
    return 0


def diagnostics_publisher(node, report):
    """The /diagnostics publisher of ``node``, and a timer calling ``report()`` every second
    on the steady clock (sim time may stop, the reports must not)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.clock import Clock, ClockType

    node.create_timer(1.0, report, clock=Clock(clock_type=ClockType.STEADY_TIME))
    return node.create_publisher(DiagnosticArray, "/diagnostics", REPORT_QOS)


def input_status(node_name: str, guard, extra: dict | None = None):
    """A DiagnosticStatus of a node's refused input (WARN once anything was refused)."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    refused = guard.refused_total
    values = [KeyValue(key="accepted", value=str(guard.accepted))]
    values += [KeyValue(key=f"refused_{reason}", value=str(count))
               for reason, count in guard.refused.items()]
    values += [KeyValue(key=key, value=str(value)) for key, value in (extra or {}).items()]
    return DiagnosticStatus(
        level=DiagnosticStatus.WARN if refused else DiagnosticStatus.OK,
        name=f"{node_name}: input", hardware_id=node_name,
        message=f"{refused} messages refused" if refused else "all messages accepted",
        values=values)
