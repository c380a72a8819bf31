"""The plant's rules for stepping a run, sample by sample: the node and the offline engine
both obey them.

Both modes publish sample 0 at ``start``; every advance gives the simulator the command
for one period (the simulator's StateDivergedError passes through, the state unchanged).
``applied`` is the torque that acted up to the current sample: the simulator's actuator
output (the command itself when the actuator is ideal), which /joint_states reports.

Lockstep (:class:`LockstepRules`): the command for the sample published last advances the
plant, and ``command`` says what follows: ``PUBLISH`` the new sample, ``HOLD`` at it, or
``FINISHED`` (the command answers the run's last sample: nothing more is integrated; what
follows the run is the node's safe torque off). A command for a later sample, or for the
sample held at (not published yet), is ``AHEAD``; one older than the sample before it
``BACKWARDS`` (an answer to the sample before is the controller answering a resent sample
again: ``IGNORED``); one that says no sample (index None: an unstamped forward_effort
command) is ``UNSTAMPED``, refused, since the handshake cannot tell what it answers. While
it waits, ``watch(now)`` says ``RESEND`` after ``resend_period`` without publishing, and
``GIVE_UP`` after ``command_timeout`` without an advance. ``hold_index`` = H (set by
``hold_at(T)``: the first sample at or after T) holds the run when sample H is reached,
before it is published, until :meth:`LockstepRules.resume`.

Realtime (:class:`RealtimeRules`): sample k is due at its schedule's ``deadline(k)``; a
wake-up at ``now`` integrates every due sample (``due(now)`` of them, a catch-up after a
stall), each with the newest command unless the watchdog, judging at that sample's due
time, cuts the torque to zero (safe torque off: the actuator's output is zero at once,
whatever its lag or delay line held; ``step`` says how the torque changed; ``finished``
whether the run is over: the wake-up due after the run's last sample integrates nothing).
An unstamped command (index None: a Float64MultiArray from a publisher that does not
stamp, as a real robot's JointGroupEffortController gets them) is taken as the newest on
arrival, as that controller takes it: it counts as answering the sample published last,
so the watchdog judges it by its arrival time alone. A plant more than MAX_LAG_S behind
its schedule (``FELL_BEHIND``) ends the run instead of publishing the whole gap in one
burst.

Times are seconds on one monotonic clock, passed in: nothing here reads a clock or logs.
Codes are small ints; torques are (hip, knee) tuples.
"""
from __future__ import annotations

from exo_common.commands import JOINT_COMMAND_TOPIC
from exo_common.stamps import first_sample_at

from .simulator import PlantSimulator
from .timing import TickSchedule, TimingStats
from .watchdog import CommandWatchdog

# realtime: a plant this far behind its schedule (a stopped or starved process) ends the run
MAX_LAG_S = 1.0

ZERO_TORQUE = (0.0, 0.0)

# what follows a command, a wake-up or an advance
IGNORED = 0
PUBLISH = 1
HOLD = 2
FINISHED = 3
AHEAD = 4
BACKWARDS = 5
ACCEPTED = 6
RESEND = 7
GIVE_UP = 8
UNSTAMPED = 9
FELL_BEHIND = -1

# realtime: how the torque of a sample changed from the sample before
KEPT = 0
OFF_SILENT = 1  # no command for more than the watchdog's timeout
OFF_LAGGING = 2  # the newest command answers a sample more than the timeout old
RESTORED = 3


class LockstepRules:
    """A lockstep run of ``samples`` samples of ``sim`` (see the module docstring)."""

    def __init__(self, sim: PlantSimulator, samples: int, topic: str = JOINT_COMMAND_TOPIC):
        self.sim = sim
        self.samples = samples
        self.topic = topic  # where the commands come from, for the reasons given
        self.hold_index = -1  # the sample to hold at (-1: none)
        self.applied = ZERO_TORQUE  # the torque that acted up to the current sample
        self.running = False  # from start to the end of the run, holds included
        self.finished = False
        self.held = False
        self.awaiting: int | None = None  # the sample whose command advances the plant
        self.waiting_since = 0.0  # when the awaited sample went out first
        self.resent_at = 0.0  # when a sample went out again last
        self.reason = ""  # why the run ended, after GIVE_UP
        self._step = sim.step

    def hold_at(self, time_s: float) -> None:
        """Hold at the first sample at or after ``time_s`` (negative: never)."""
        self.hold_index = -1 if time_s < 0.0 else first_sample_at(time_s, self.sim.dt)

    def start(self, now: float) -> None:
        """Sample 0 (the simulator's reset state) is published at ``now``."""
        self.running = True
        self.awaiting = self.sim.k
        self.waiting_since = now

    def command(self, index: int | None, torque: tuple[float, float], now: float) -> int:
        """A valid command for sample ``index`` (None: unstamped) arrived at ``now``."""
        if index is None:
            return UNSTAMPED
        if index == self.awaiting:
            k = index + 1  # the sample this command integrates
            if k >= self.samples:
                self.stop()
                return FINISHED
            self._step(torque[0], torque[1])
            self.applied = self.sim.applied
            if k == self.hold_index:
                self.held = True
                self.hold_index = -1
                self.awaiting = None
                return HOLD
            self.awaiting = k
            self.waiting_since = now
            return PUBLISH
        if not self.running:
            return IGNORED
        k = self.sim.k
        if index >= k:  # answers a sample not published yet (k itself only when held)
            return AHEAD
        if index < k - 1:
            return BACKWARDS
        return IGNORED

    def watch(self, now: float, resend_period: float, command_timeout: float) -> int:
        """A wake-up at ``now`` while the awaited command may be missing: RESEND, GIVE_UP
        (the run ends; ``reason`` says why) or IGNORED."""
        if self.awaiting is None:
            return IGNORED
        if now - self.waiting_since > command_timeout:
            self.stop()
            self.reason = (f"no {self.topic} for sample {self.sim.k} (t = "
                           f"{self.sim.time:.3f} s) within lockstep.command_timeout = "
                           f"{command_timeout:g} s")
            return GIVE_UP
        if now - max(self.waiting_since, self.resent_at) > resend_period:
            self.resent_at = now
            return RESEND
        return IGNORED

    def resume(self, now: float) -> bool:
        """Publish the sample held at, at ``now``; False if not holding."""
        if not self.held:
            return False
        self.held = False
        self.awaiting = self.sim.k
        self.waiting_since = now
        return True

    def stop(self) -> None:
        """The run ends here (its last sample, a give-up or a failure)."""
        self.running = False
        self.finished = True
        self.held = False
        self.awaiting = None


class RealtimeRules:
    """A realtime run of ``samples`` samples of ``sim`` on a timer of period dt (see the
    module docstring); tick and command events go to ``timing``."""

    def __init__(self, sim: PlantSimulator, samples: int, watchdog: CommandWatchdog,
                 timing: TimingStats, topic: str = JOINT_COMMAND_TOPIC):
        self.sim = sim
        self.samples = samples
        self.topic = topic  # where the commands come from, for the reasons given
        self.watchdog = watchdog
        self.timing = timing
        self.applied = ZERO_TORQUE
        self.running = False
        self.finished = False
        self.schedule: TickSchedule | None = None  # set at the first wake-up
        self.timer_origin = 0.0
        self.latest_index = -1  # the sample the newest command answers
        self.latest_torque = ZERO_TORQUE
        self.latest_time = 0.0  # when it arrived
        self.torque_off = False
        self.reason = ""  # why the run ended, after FELL_BEHIND

    def start(self, now: float) -> None:
        """Sample 0 is published and the timer created at ``now`` (it fires at now + j dt)."""
        self.running = True
        self.timer_origin = now

    def command(self, index: int | None, torque: tuple[float, float], now: float) -> int:
        """A valid command for sample ``index`` arrived at ``now``: ACCEPTED as the newest
        (applied from the next due sample), AHEAD or BACKWARDS (older than the newest);
        unstamped (None), ACCEPTED as answering the sample published last."""
        if not self.running:
            return IGNORED
        k = self.sim.k
        stamped = index is not None
        if not stamped:
            index = k
        elif index > k:
            return AHEAD
        self.timing.command(index, now, current=k)
        if stamped and index <= self.latest_index:
            return BACKWARDS
        self.latest_index = index
        self.latest_torque = torque
        self.latest_time = now
        return ACCEPTED

    def due(self, now: float) -> int:
        """How many samples are due at a wake-up at ``now`` (step each of them), or
        FELL_BEHIND (the run ends; ``reason`` says by how much)."""
        if not self.running:
            return 0
        schedule = self.schedule
        if schedule is None:
            # the wait loop may take up a new timer several periods after it was created
            schedule = self.schedule = TickSchedule.for_timer(self.timer_origin, now,
                                                              self.sim.dt)
            self.latest_time = now
        count = schedule.due(now) - self.sim.k
        if count * self.sim.dt > MAX_LAG_S:
            self.stop()
            self.reason = (f"the plant fell {count * self.sim.dt:.3f} s behind its realtime "
                           f"schedule at t = {self.sim.time:.3f} s (more than {MAX_LAG_S:g} s: "
                           "was the process stopped?)")
            return FELL_BEHIND
        return count

    def step(self, now: float) -> int:
        """Integrate the next due sample at ``now`` with the torque it gets at its due
        time; how that torque changed (KEPT, OFF_SILENT, OFF_LAGGING, RESTORED). Then
        ``finished`` says whether that was the run's last sample."""
        sim = self.sim
        answered = sim.k  # the command that answers the sample published last
        index = self.latest_index
        deadline = self.schedule.deadline(answered + 1)
        if answered + 1 >= self.samples:  # the run's last sample is out: no tick
            self.stop()
            return KEPT
        self.timing.tick(now, deadline, fresh=index == answered)
        why = self.watchdog.verdict(deadline, self.latest_time, answered, index)
        if why is None:
            torque = self.latest_torque
            change = RESTORED if self.torque_off else KEPT
            self.torque_off = False
        else:
            torque = ZERO_TORQUE
            sim.torque_off()
            self.timing.watchdog_ticks += 1
            change = KEPT if self.torque_off else (OFF_SILENT if why == "silent"
                                                   else OFF_LAGGING)
            self.torque_off = True
        sim.step(torque[0], torque[1])
        self.applied = sim.applied
        return change

    def describe(self, change: int) -> str:
        """What the torque change :meth:`step` reported for the sample it integrated means."""
        k = self.sim.k
        t = (k - 1) * self.sim.dt
        if change == RESTORED:
            return f"fresh {self.topic} at t = {t:.3f} s: torque restored"
        why = (f"no {self.topic} for {self.schedule.deadline(k) - self.latest_time:.3f} s"
               if change == OFF_SILENT else
               f"the newest {self.topic} answers sample {self.latest_index}")
        return (f"safe torque off at sample {k} (t = {t:.3f} s): {why}; "
                f"command_timeout = {self.watchdog.timeout:g} s")

    def stop(self) -> None:
        """The run ends here (its last sample, a fall behind schedule or a failure)."""
        self.running = False
        self.finished = True
