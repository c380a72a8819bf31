"""``exo run``: start the four nodes as processes, run a scenario, collect the results.

1. Lease a ROS_DOMAIN_ID (the environment's, else a free one), so parallel runs never
   mix, and give every process the host-only Fast DDS profile (fastdds.xml).
2. Start exo_plant, exo_trajectory, exo_controller and exo_metrics, each with
   ``--ros-args --params-file`` for the scenario's files (the defaults, the
   scenario's, then the user's ``--params-file`` ones) and one generated file
   of this run's settings (mode, duration, controller, use_sim_time).
3. Publish the scenario's leg on /robot_description (latched; exo_sim.robot). Wait until
   every publisher/subscriber pair of the graph is there, check that every process
   listens on this host only (network.py), then call ``/exo_plant/start``.
4. While it runs: progress on stderr, ``--switch T=C`` through the standard
   SetParameters service of exo_controller once the plant's /clock reaches T,
   the bag (``--bag``) fed from raw subscriptions, and with ``--foxglove`` the Foxglove
   server (exo_bringup.live_view) fed from raw subscriptions of its own.
5. When exo_metrics has every sample, fetch the indices (``/exo_metrics/indices``)
   and the plant's timing (``/exo_plant/timing``), stop every child (SIGINT, then
   SIGTERM, then SIGKILL), the plant last, and return the metrics.json document.
   The plant's way out is its safe torque off (a zero-torque sample and its reason on
   /diagnostics, exo_plant.node); the bag takes what every node publishes until it
   has exited.

Any failure (a node exits, the graph never connects, the run stalls) raises
:class:`GraphError` with a one-line reason, after the same clean stop.
"""
from __future__ import annotations

import contextlib
import json
import os
import time

import yaml

from exo_common.commands import command_topic
from exo_common.errors import ExoError
from exo_common.realtime import RT_PRIORITY_ENV
from exo_common.ros import PARENT_PID_ENV
from exo_common.stamps import dt_to_ns
from exo_sim.offline import Switch, by_sample, check_switches
from exo_trajectory.limits import check_limits

from .domain import lease_domain
from .environment import cleared, environment, ros_environment
from .processes import NodeProcess, StopSignals, stop_processes
from .recorder import OPTIONAL_TOPICS
from .request import RunRequest, realtime_priority, run_file_parameters, run_parameters

PLANT = "exo_plant"
NODE_MODULES = ((PLANT, "exo_plant.node"), ("exo_trajectory", "exo_trajectory.node"),
                ("exo_controller", "exo_controller.node"), ("exo_metrics", "exo_metrics.node"))
CRITICAL_PATH = ("exo_plant", "exo_controller")  # what --rt-priority raises
CONNECT_TIMEOUT = 60.0   # s of wall time for processes to start and discover each other
STALL_TIMEOUT = 30.0     # s of wall time without progress before a run is declared stuck
# realtime: after a node fails, the bag keeps this long of what the plant did next (its
# watchdog's safe torque off comes command_timeout after the last command)
AFTERMATH_S = 0.25
AFTERMATH_WALL_S = 2.0


class _FirstFailure:
    """``function()`` until it raises once; :meth:`raise_failure` raises that afterwards
    (a recorder that failed while the nodes stop must not keep them from being stopped)."""

    def __init__(self, function):
        self.function = function
        self.failure: BaseException | None = None

    def __call__(self) -> None:
        if self.function is not None and self.failure is None:
            try:
                self.function()
            except Exception as err:
                self.failure = err

    def raise_failure(self) -> None:
        if self.failure is not None:
            raise self.failure


class GraphError(ExoError, RuntimeError):
    """The graph could not run the scenario; the message is one line."""


class NoAnswer(GraphError, TimeoutError):
    """A service or parameter request got no reply in time."""


class _GraphRun:
    """One run: the children, this process's node (and recorder), the phases."""

    def __init__(self, request: RunRequest, progress, stop: StopSignals):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.request = request
        self.progress = progress
        self.stop = stop
        scenario = request.scenario
        self.dt = scenario.plant.dt
        self.dt_ns = dt_to_ns(self.dt)
        self.duration = request.duration or scenario.trajectory.duration
        self.samples = int(round(self.duration / self.dt))
        # the controller's torque topic, the plant's too (exo_sim.scenario checks they agree)
        self.command_topic = command_topic(scenario.parameters["exo_controller"])
        check_switches(request.switches, self.dt, self.samples)
        self.children: list[NodeProcess] = []
        self.started = False  # the plant has accepted ~/start
        self.realtime_priority = 0
        self.failed: str | None = None  # the child whose exit ended the run
        self.recorder = None
        self.closed_recorder = None
        self.live = None  # the Foxglove server (--foxglove) and what feeds it
        self.feed = None
        self.node = None
        self.executor = None
        self.context = None
        self._environment = contextlib.ExitStack()
        self.lease = lease_domain()
        try:
            out = request.out
            (out / "logs").mkdir(parents=True, exist_ok=True)
            if request.foxglove_port is not None:
                from .live_view import refusals_logged_to

                self._environment.enter_context(refusals_logged_to(out / "logs" /
                                                                   "foxglove.log"))
                # a port in use: before any node
                self.live = _live_view(request, self.dt_ns, self.samples, self.command_topic)
            run_file = out / "run_parameters.yaml"
            run_file.write_text(yaml.safe_dump(run_file_parameters(request, self.duration),
                                               sort_keys=False))
            ros_env = ros_environment(self.lease.domain_id, request.fastdds_profile)
            env = dict(cleared(os.environ), PYTHONUNBUFFERED="1", **ros_env,
                       **{PARENT_PID_ENV: str(os.getpid())})
            env.pop(RT_PRIORITY_ENV, None)  # only the critical path gets it, from this run
            self.launched = time.perf_counter()
            self.realtime_priority = realtime_priority(request)
            for name, module in NODE_MODULES:
                child_env = env
                if self.realtime_priority and name in CRITICAL_PATH:
                    # the child takes it before rclpy starts threads: they all inherit it
                    child_env = dict(env, **{RT_PRIORITY_ENV: str(self.realtime_priority)})
                self.children.append(NodeProcess(name, module, [*scenario.files, run_file],
                                            child_env, out / "logs"))
            self.context = Context()
            # This process joins the same domain, host only, with the same Fast DDS
            # profile: the variables are set while the run lasts (Fast DDS reads them when
            # it creates this process's participant) and restored by close().
            self._environment.enter_context(environment(ros_env))
            rclpy.init(context=self.context, domain_id=self.lease.domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)
            self.node = rclpy.create_node("exo_orchestrator", context=self.context)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
        except BaseException:
            self.close()
            raise

    # -- plumbing -------------------------------------------------------------
    def close(self) -> None:
        """Stop everything this run started; safe to call at any point, and twice.

        The nodes are stopped, the plant last (it takes the torque off on its way out,
        and no node is left to command it after), while the bag takes what they publish;
        then the bag is closed. A Ctrl-C or SIGTERM meanwhile does not interrupt this (see
        StopSignals): that would leave nodes running or the bag unfinished;
        stop_processes's escalation bounds it."""
        drain = _FirstFailure(self.recorder.drain if self.recorder is not None else None)
        try:
            stop_processes([c for c in self.children if c.name != PLANT], drain)
            stop_processes([c for c in self.children if c.name == PLANT], drain)
            drain.raise_failure()
            if self.recorder is not None:
                self.recorder.close()
                self.closed_recorder, self.recorder = self.recorder, None
        finally:
            stop_processes(self.children)
            if self.live is not None:
                self.live.close()
            # every node of this process destroyed, so that the context ends its participant
            if self.feed is not None:
                self.feed.node.destroy_node()
                self.feed = None
            if self.recorder is not None:  # a drain failed: the bag stays as it is
                self.recorder.node.destroy_node()
                self.recorder = None
            if self.executor is not None:
                self.executor.shutdown()
            if self.node is not None:
                self.node.destroy_node()
                self.node = None
            if self.context is not None:
                self.context.try_shutdown()
            self._environment.close()
            self.lease.release()

    def record_aftermath(self) -> None:
        """Realtime, a node other than the plant failed while running: record the others
        for AFTERMATH_S more of the plant's sample time (at most AFTERMATH_WALL_S of wall
        time), unchecked. Nothing here may replace the error being reported."""
        if (self.request.mode != "realtime" or self.recorder is None or not self.started
                or self.failed in (None, "exo_plant")):
            return
        with contextlib.suppress(Exception):
            until_ns = self.clock_ns + int(AFTERMATH_S * 1e9)
            deadline = time.perf_counter() + AFTERMATH_WALL_S
            while self.clock_ns < until_ns and time.perf_counter() < deadline:
                self.executor.spin_once(timeout_sec=0.01)
                self.recorder.drain()

    def check_children(self) -> None:
        for child in self.children:
            reason = child.failure()
            if reason:
                self.failed = child.name
                raise GraphError(reason)

    def spin(self, timeout: float = 0.01) -> None:
        self.executor.spin_once(timeout_sec=timeout)
        if self.recorder is not None:
            self.recorder.drain()
        if self.feed is not None:
            self.feed.drain()
        self.stop.check()  # here nothing is half done: every message taken is in the bag
        self.check_children()

    def wait(self, future, what: str, timeout: float = 10.0):
        """The result of ``future``, spinning meanwhile; GraphError after ``timeout``."""
        deadline = time.perf_counter() + timeout
        while not future.done():
            self.spin()
            if time.perf_counter() > deadline:
                raise NoAnswer(f"no answer from {what} within {timeout:g} s")
        return future.result()

    def trigger(self, client, timeout: float = 10.0):
        from std_srvs.srv import Trigger

        return self.wait(client.call_async(Trigger.Request()), client.srv_name, timeout)

    # -- phases -----------------------------------------------------------------
    def run(self) -> dict:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.parameter_client import AsyncParameterClient
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        from exo_common.ros import CLOCK_QOS, DESCRIPTION_QOS, REPORT_QOS
        from exo_sim.robot import scenario_robot_description

        from .recorder import BagRecorder

        request, scenario, node = self.request, self.request.scenario, self.node
        self.clock_ns = 0
        self.switch_reports = []
        # reliable: the /clock of a lockstep hold is how this loop learns of the hold
        node.create_subscription(Clock, "/clock", self._on_clock, CLOCK_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics,
                                 REPORT_QOS)
        description = scenario_robot_description(scenario)
        if request.bag is not None:
            self.recorder = BagRecorder(
                rclpy.create_node("exo_recorder", context=self.context), request.bag,
                {"exo.scenario": scenario.name, "exo.controller": request.controller,
                 "exo.mode": request.mode, "exo.dt": repr(self.dt),
                 "exo.parameters": json.dumps(run_parameters(request, self.duration))},
                self.samples, self.dt_ns, description,
                (scenario.plant.model.params.L1, scenario.plant.model.params.L2),
                forward_effort_topic=(None if self.command_topic == "/joint_command"
                                      else self.command_topic),
                tap=self.live.deliver if self.live is not None else None)
        self.start_client = node.create_client(Trigger, "/exo_plant/start")
        self.resume_client = node.create_client(Trigger, "/exo_plant/resume")
        self.timing_client = node.create_client(Trigger, "/exo_plant/timing")
        self.indices_client = node.create_client(Trigger, "/exo_metrics/indices")
        self.status_client = node.create_client(Trigger, "/exo_controller/status")
        self.controller_parameters = AsyncParameterClient(node, "exo_controller")
        self.plant_parameters = AsyncParameterClient(node, "exo_plant")
        if self.live is not None:
            from .live_view_ros import LiveViewFeed

            self.feed = LiveViewFeed(self.live, rclpy.create_node("exo_live_view",
                                                                  context=self.context),
                                     self.controller_parameters, self.executor,
                                     self.recorder.topics if self.recorder is not None else ())

        self._wait_connected()
        connected_unix = time.time()  # a client's clock: the live view's first-frame figure
        network = self._check_network()
        # the leg for viewers, latched: robot_state_publisher's role in a ROS 2 bring-up;
        # only now, as the patient's model must not leave a run the audit refuses
        node.create_publisher(String, "/robot_description", DESCRIPTION_QOS).publish(
            String(data=description))
        connected = time.perf_counter()
        self._start()
        self.started = True
        started = time.perf_counter()
        finished, summary, switches = self._run_to_end(started)
        timing = json.loads(self.trigger(self.timing_client).message)
        status = json.loads(self.trigger(self.status_client).message)
        if self.recorder is not None:
            # what is still in flight when the metrics are complete: the last commands
            deadline = time.perf_counter() + 2.0
            while time.perf_counter() < deadline and not self.recorder.complete(self.samples):
                self.spin()
        wall = finished - started
        timing.update({"startup_s": connected - self.launched, "wall_time_s": wall,
                       "real_time_factor": self.duration / wall if wall > 0 else None,
                       # SCHED_FIFO priority of the plant and the controller (0: none)
                       "realtime_priority": self.realtime_priority})
        violations = check_limits(scenario.trajectory.make_profile(),
                                  scenario.trajectory.limits, self.duration, self.dt)
        return {
            "scenario": scenario.name, "controller": request.controller, "mode": request.mode,
            "dt": self.dt, "duration": summary["samples"] * self.dt,
            "samples": summary["samples"], "joints": summary["joints"], "timing": timing,
            "saturated_ticks": status["saturated_ticks"],
            "safety_fault": status["safety_fault"],
            "refused_messages": {"exo_controller": status["refused_messages"],
                                 "exo_metrics": summary["refused_messages"]},
            "refused_changes": status["refused_changes"],
            "velocity_estimated_samples": status["velocity_estimated_samples"],
            # the run's samples each node published (once each), against which the bag's
            # and the metrics node's are counted
            "published_samples": {"/joint_states": timing.pop("published_samples"),
                                  self.command_topic: status["answered_samples"],
                                  "/exo/eso": status["observed_samples"]},
            "switches": switches, "lost_samples": summary["lost_samples"],
            "rejected_samples": summary["rejected_samples"],
            "ros_domain_id": self.lease.domain_id,
            "bag": str(request.bag) if request.bag is not None else None,
            "reference_limit_violations": [v.describe() for v in violations],
            "network": network,
            "foxglove": (dict(self.feed.summary(), host=request.foxglove_host,
                              graph_connected_unix=connected_unix)
                         if self.feed is not None else None),
        }

    def bag_summary(self) -> dict:
        """What the closed bag holds, for metrics.json: messages per topic (the plant's
        zero-torque sample after the run included), the run's samples recorded once each per
        per-sample topic, the messages without a stamp, complete."""
        recorder = self.closed_recorder
        if recorder is None:
            return {"bag_messages": None, "bag_samples": None, "bag_unstamped_messages": None,
                    "bag_complete": None}
        return {"bag_messages": dict(recorder.counts),
                "bag_samples": recorder.samples,
                "bag_unstamped_messages": {t: n for t, n in recorder.unstamped.items() if n},
                "bag_complete": recorder.complete(self.samples)}

    def _check_network(self) -> dict:
        """Where every process of the run listens (this one, with the recorder, included),
        refused with ExposedRun when beyond this host (network.py)."""
        from .environment import FASTDDS_PROFILE
        from .network import check_host_only, endpoints, is_loopback

        processes = {child.name: child.process.pid for child in self.children}
        processes["exo_orchestrator"] = os.getpid()
        found = endpoints(processes)
        # the live view's port, when --foxglove-host binds it beyond loopback on purpose
        opened = (frozenset({("exo_orchestrator", self.live.port)})
                  if self.live is not None
                  and not is_loopback(self.request.foxglove_host)
                  else frozenset())
        summary = check_host_only(found, self.request.fastdds_profile or FASTDDS_PROFILE,
                                  opened)
        return {"summary": summary, "endpoints": [str(e) for e in found]}

    def _on_clock(self, msg) -> None:
        self.clock_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if status.name == "exo_controller: controller_type":
                values = {kv.key: kv.value for kv in status.values}
                self.switch_reports.append({
                    "time": float(values["time"]), "to": values["controller_type"],
                    "torque_step": {"hip": float(values["torque_step_hip"]),
                                    "knee": float(values["torque_step_knee"])}})

    def _wait_connected(self) -> None:
        scenario, recorder, node = self.request.scenario, self.recorder, self.node
        reference_readers = {"exo_controller", "exo_metrics"}
        if scenario.plant.initial_state == "reference":
            reference_readers.add("exo_plant")  # it starts on the reference's first point
        # topic: (nodes that must publish it, nodes that must subscribe to it), by name so
        # that this process's own endpoints never stand in for a node's
        expected = {"/joint_states": ({"exo_plant"}, {"exo_controller", "exo_metrics"}),
                    self.command_topic: ({"exo_controller"}, {"exo_plant"}),
                    "/exo/reference": ({"exo_trajectory"}, reference_readers),
                    "/clock": ({"exo_plant"}, {"exo_trajectory"}),
                    "/diagnostics": ({"exo_plant", "exo_controller", "exo_metrics"}, set())}
        services = (self.start_client, self.resume_client, self.timing_client,
                    self.indices_client, self.status_client)
        deadline = self.launched + CONNECT_TIMEOUT
        while True:
            self.spin(0.05)
            missing = []
            for topic, (writers, readers) in expected.items():
                present = {i.node_name for i in node.get_publishers_info_by_topic(topic)}
                missing += [f"{name} does not publish {topic} yet"
                            for name in sorted(writers - present)]
                present = {i.node_name for i in node.get_subscriptions_info_by_topic(topic)}
                missing += [f"{name} does not subscribe to {topic} yet"
                            for name in sorted(readers - present)]
            missing += [f"service {c.srv_name} is not there" for c in services
                        if not c.service_is_ready()]
            for name, client in (("exo_controller", self.controller_parameters),
                                 ("exo_plant", self.plant_parameters)):
                if not client.services_are_ready():
                    missing.append(f"{name}'s parameter services are not there")
            if recorder is not None:
                missing += [f"the recorder has no publisher on {topic}"
                            for topic, count in recorder.matched().items()
                            if count == 0 and topic not in OPTIONAL_TOPICS]
            if not missing:
                return
            if time.perf_counter() > deadline:
                raise GraphError(f"graph never connected within {CONNECT_TIMEOUT:g} s: "
                                 f"{missing[0]}")

    def _start(self) -> None:
        """Call /exo_plant/start until it succeeds. Just after discovery a reply can be
        lost (the server may not yet see this client's reply reader), so a request that
        gets no answer within a second is sent again; start is idempotent.

        In realtime, the plant starts only once the controller holds the reference: its
        first chunk reaches a controller that has just matched the trajectory's writer
        a moment later (0.75 s was seen), and the plant would not wait for it."""
        if self.request.mode == "realtime":
            deadline = time.perf_counter() + CONNECT_TIMEOUT
            while True:
                try:  # a reply lost just after discovery is asked for again, as start's
                    status = json.loads(self.trigger(self.status_client, timeout=1.0).message)
                except NoAnswer:
                    status = {"reference_samples_held": 0}
                if status["reference_samples_held"]:
                    break
                if time.perf_counter() > deadline:
                    raise GraphError("exo_controller has no /exo/reference sample "
                                     f"{CONNECT_TIMEOUT:g} s after start-up")
                self.spin(0.01)
        deadline = time.perf_counter() + 10.0
        while True:
            try:
                reply = self.trigger(self.start_client, timeout=1.0)
            except NoAnswer:
                if time.perf_counter() > deadline:
                    raise
                continue
            if reply.success:
                return
            if time.perf_counter() > deadline:
                raise GraphError(f"/exo_plant/start refused: {reply.message}")
            self.spin(0.05)

    def _set(self, client, name: str, value, what: str):
        from rclpy.parameter import Parameter

        future = client.set_parameters([Parameter(name, value=value)])
        return self.wait(future, what).results[0]

    def _switch(self, switch: Switch, at_ns: int) -> dict:
        """Set controller_type as ``ros2 param set`` does; report the outcome."""
        result = self._set(self.controller_parameters, "controller_type",
                           switch.controller_type, "exo_controller's set_parameters")
        return {"requested_time": switch.time, "requested_at_clock": at_ns * 1e-9,
                "to": switch.controller_type, "accepted": result.successful,
                "reason": result.reason}

    def _run_to_end(self, started: float):
        """Run until exo_metrics holds the last sample; (finished, summary, switches)."""
        from std_srvs.srv import Trigger

        lockstep = self.request.mode == "lockstep"
        pending = by_sample(self.request.switches, self.dt)
        groups = []  # the switches set at one sample: the controller reports them once
        last_ns = (self.samples - 1) * self.dt_ns
        finished = None
        indices_future = None
        last_poll = last_progress = last_change = started
        last_clock = -1
        while True:
            self.spin()
            now = time.perf_counter()
            clock = self.clock_ns
            if clock != last_clock:
                last_clock, last_change = clock, now
                if finished is None and clock >= last_ns:
                    finished = now  # the plant has published its last sample
            elif now - last_change > STALL_TIMEOUT:
                raise GraphError(f"run stalled at t = {clock * 1e-9:.3f} s: no progress for "
                                 f"{STALL_TIMEOUT:g} s")
            if pending and clock >= pending[0][0] * self.dt_ns:
                # lockstep: the plant holds at this sample until resumed, so the new law
                # acts from exactly the sample offline switches at
                _, group = pending.pop(0)
                groups.append([self._switch(switch, clock) for switch in group])
                if lockstep:
                    next_hold = pending[0][0] * self.dt if pending else -1.0
                    self._set(self.plant_parameters, "lockstep.hold_at", next_hold,
                              "exo_plant's set_parameters")
                    reply = self.trigger(self.resume_client)
                    if not reply.success:
                        raise GraphError(f"/exo_plant/resume refused: {reply.message}")
            if self.progress is not None and now - last_progress > 0.25:
                self.progress(clock * 1e-9, self.duration, clock * 1e-9 / (now - started))
                last_progress = now
            if indices_future is None and now - last_poll > (0.02 if finished else 0.2):
                indices_future = self.indices_client.call_async(Trigger.Request())
                last_poll = now
            if indices_future is not None and indices_future.done():
                summary = json.loads(indices_future.result().message)
                indices_future = None
                if (summary["last_sample"] >= self.samples - 1
                        and summary["waiting_for_reference"] == 0):
                    break
        applied = list(self.switch_reports)
        # In lockstep the plant holds while a sample's switches are set: the controller
        # applies the last and reports once, and each entry gets that report, as offline
        # logs them. In realtime the plant goes on, and each switch is applied and
        # reported on its own.
        batches = groups if lockstep else [[entry] for group in groups for entry in group]
        for batch in batches:
            accepted = [entry for entry in batch if entry["accepted"]]
            if accepted and applied:
                report = applied.pop(0)
                for entry in accepted:
                    entry.update(time=report["time"], torque_step=report["torque_step"])
        return finished or time.perf_counter(), summary, [e for g in groups for e in g]


def _live_view(request: RunRequest, dt_ns: int, samples: int, command_topic: str):
    """The Foxglove server of ``request``'s run (``samples`` long, its commands on
    ``command_topic``), serving its leg."""
    from exo_sim.robot import scenario_robot_description

    from .live_view import LiveView

    model = request.scenario.plant.model.params
    return LiveView(request.foxglove_host, request.foxglove_port,
                    scenario_robot_description(request.scenario), model.L1, model.L2, dt_ns,
                    samples, command_topic, token=request.foxglove_token,
                    origins=request.foxglove_origins, allow_set=request.foxglove_allow_set)


def run_graph(request: RunRequest, progress=None) -> dict:
    """Run one scenario through the graph; return the metrics.json document.

    ``progress(t, duration, real_time_factor)`` is called about every 0.25 s.
    Whatever happens, every process the run started is stopped before this returns.
    """
    with StopSignals() as stop:
        run = _GraphRun(request, progress, stop)
        try:
            document = run.run()
        except GraphError:
            run.record_aftermath()
            raise
        finally:
            run.close()
        document.update(run.bag_summary())
        return document
