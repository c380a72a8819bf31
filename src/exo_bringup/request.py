"""What one graph run is asked to do (:class:`RunRequest`), and what it sets on top of the
scenario: the generated parameter file and the critical path's scheduling."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from exo_common.errors import UsageError
from exo_common.realtime import fifo_permitted
from exo_sim.offline import Switch, by_sample
from exo_sim.scenario import Scenario

DEFAULT_RT_PRIORITY = 50  # ros2_control's controller manager takes SCHED_FIFO 50 too


@dataclass(frozen=True)
class RunRequest:
    scenario: Scenario
    controller: str
    mode: str = "lockstep"
    duration: float | None = None
    switches: tuple[Switch, ...] = ()
    bag: Path | None = None
    out: Path = Path("results/run")
    # SCHED_FIFO priority (1-99) of the critical path, the plant and the controller; 0 for
    # normal scheduling; None: in realtime mode DEFAULT_RT_PRIORITY where it is permitted,
    # else (and in lockstep) 0
    realtime_priority: int | None = None
    # serve the run live to Foxglove on this port (0: any free one), bound to foxglove_host
    foxglove_port: int | None = None
    foxglove_host: str = "127.0.0.1"
    # what a browser's page connects with (ws_guard.Admission): the run's token in the
    # URL (None: none does) or one of these origins; a native client needs neither
    foxglove_token: str | None = field(default=None, repr=False)
    foxglove_origins: tuple[str, ...] = ()
    # whether live-view clients may set exo_controller's parameters (else read-only)
    foxglove_allow_set: bool = False
    # a Fast DDS profile in place of the shipped host-only one (fastdds.xml); the run is
    # refused when it makes a process listen beyond this host (network.py)
    fastdds_profile: Path | None = None


def run_parameters(request: RunRequest, duration: float) -> dict:
    """Every node's resolved parameters for this run: the scenario's and the run's."""
    merged = {node: dict(values) for node, values in request.scenario.parameters.items()}
    for node, body in run_file_parameters(request, duration).items():
        merged[node].update(body["ros__parameters"])
    return merged


def run_file_parameters(request: RunRequest, duration: float) -> dict:
    """The generated parameter file: what this run sets on top of the scenario.

    No node runs on sim time, in either mode: every message is stamped with its sample and
    no node reads its clock, and a sim-time clock is one more /clock subscription each
    node's executor thread serves, taking the GIL from the thread that answers the
    samples (8 s lockstep runs took 8.2 s of CPU with it, 7.1-7.3 s without)."""
    lockstep = request.mode == "lockstep"
    groups = by_sample(request.switches, request.scenario.plant.dt)
    first_switch = groups[0][0] * request.scenario.plant.dt if groups else -1.0
    run = {
        # the plant holds at the first switch (lockstep) so that it lands on its sample
        "exo_plant": {"mode": request.mode, "duration": duration,
                      "lockstep.hold_at": first_switch if lockstep else -1.0,
                      "use_sim_time": False},
        "exo_trajectory": {"duration": duration, "use_sim_time": False},
        # a bag is the whole record of a run: it includes the observer's state
        "exo_controller": {"controller_type": request.controller,
                           # a live view shows the observer's state as a bag records it
                           "publish_observer": (request.bag is not None
                                                or request.foxglove_port is not None),
                           "use_sim_time": False},
        "exo_metrics": {"use_sim_time": False},
    }
    # the scenario's own overrides first (they were validated with it), then the run's
    return {node: {"ros__parameters": dict(request.scenario.overrides.get(node, {}), **values)}
            for node, values in run.items()}


def default_rt_priority() -> int:
    """The critical path's priority when none is asked for: DEFAULT_RT_PRIORITY where
    this process may take it, else 0 (normal scheduling)."""
    return DEFAULT_RT_PRIORITY if fifo_permitted(DEFAULT_RT_PRIORITY) else 0


def realtime_priority(request: RunRequest) -> int:
    """The SCHED_FIFO priority of the critical path for this run, 0 for none."""
    if request.realtime_priority is not None:
        if not 0 <= request.realtime_priority <= 99:
            raise UsageError(f"--rt-priority: expected an integer in 0..99, got "
                             f"{request.realtime_priority!r}")
        return request.realtime_priority
    # lockstep runs as fast as it can: under SCHED_FIFO the plant and the controller then
    # starve the recorder and the metrics node on a busy machine (a bag lost 184 of 8000
    # samples so), so lockstep asks for it only when told to
    return default_rt_priority() if request.mode == "realtime" else 0
