"""Which command goes out when: the controller's sample-side logic, without ROS.

:class:`CommandSequencer` sits between the samples and :class:`DelayedFeedbackController`
(ros2_control style: the ``dr_controller`` node is the adapter for parameters, topics
and timers, this class is what it calls):

* every sample is pushed into the law's delay buffer, indexed by its sample number; NaN
  or absurd values are rejected and counted, and the last valid x_a is held in their
  place; a gap in the sample numbers (samples lost on the way) is filled with that value;
* realtime (:meth:`take_sample`): the command for sample k answers sample k;
* lockstep (:meth:`send_ready_commands`): the command for k needs x_a only up to
  k - floor(tau f_s), so commands are sent as far ahead as the data allow, but not past
  the supervisor's next event (:meth:`set_horizon`) until its decision is in, nor past
  the run's last sample;
* a sample number that goes back (a restarted plant) is a new experiment: the buffer is
  reset and the pair goes back to the configured start;
* the newest sample again, with the same values, is a repeat, not a restart: a lockstep
  plant that got no command for it publishes it again (``plant_sim``'s
  ``lockstep.start_retry``), and the commands sent from that sample on go out again;
* :meth:`watch` (called by a timer): in realtime a zero command when samples stop for
  ``watchdog_timeout``; in lockstep the supervisor is given up after
  ``supervisor_timeout`` of holding at its horizon (the last pair is kept).

What the node logs or publishes it learns through :class:`SequencerEvents`, whose
methods do nothing here. Wall time comes from ``clock`` (``time.monotonic``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

from .feedback_controller import Command, DelayedFeedbackController
from .feedback_law import DelayBufferError


class StartPair(NamedTuple):
    """The pair a run starts with (and a restarted run starts with again)."""

    gain: float  #: g [N/m]
    delay: float  #: tau [s]
    enabled: bool


class SequencerEvents:
    """What :class:`CommandSequencer` reports; every method does nothing here."""

    def send(self, command: Command) -> None:
        """Publish a lockstep command (called in order of samples)."""

    def sample_rejected(self, sample: int, x_p: float, x_a: float, held_x_a: float) -> None:
        """Report a non-finite or absurd sample; ``held_x_a`` [m] is used in its place."""

    def sample_repeated(self, sample: int, resent: int) -> None:
        """Report the newest sample received again; ``resent`` commands went out again."""

    def samples_resumed(self, sample: int) -> None:
        """Report the first sample after the watchdog tripped."""

    def restarted(self, sample: int, previous: int) -> None:
        """Report ``sample`` after ``previous``: buffer reset, start pair queued.

        Called after the reset (in lockstep the horizon is then -1: no command until a
        status of the restarted supervisor, or a :meth:`CommandSequencer.set_horizon`
        from here).
        """

    def command_skipped(self, sample: int, error: DelayBufferError) -> None:
        """Report a lockstep command not computed (the buffer ran past it)."""

    def past_event_announced(self, horizon: int, last_sent: int) -> None:
        """Report an event announced at a sample already commanded."""

    def watchdog_tripped(self, command: Command) -> None:
        """Publish ``command``, the zero for samples that stopped (realtime)."""

    def supervisor_given_up(self, horizon: float) -> None:
        """Report no decision at the horizon for ``supervisor_timeout`` (going on)."""


class CommandSequencer:
    """Samples in, commands out, in order (see the module docstring).

    Parameters
    ----------
    law : DelayedFeedbackController
        The law (its pair is set elsewhere too, e.g. by a node's parameter callbacks).
    start : StartPair
        The pair queued again after a restart.
    lockstep : bool
        True: commands run ahead up to the horizon (:meth:`send_ready_commands`);
        False: each sample is answered by its own command (:meth:`take_sample`).
    max_abs_displacement : float
        Larger |x_a| [m] is rejected.
    last_sample : int
        No command past this sample; < 0: no limit.
    watchdog_timeout, supervisor_timeout : float
        [s] of wall time, see :meth:`watch`.
    events : SequencerEvents, optional
    clock : callable, optional
        Wall time [s], monotonic.
    """

    def __init__(self, law: DelayedFeedbackController, start: StartPair, *, lockstep: bool,
                 max_abs_displacement: float, last_sample: int, watchdog_timeout: float,
                 supervisor_timeout: float, events: SequencerEvents | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.law = law
        self.start = start
        self.lockstep = bool(lockstep)
        self.max_abs_displacement = max_abs_displacement
        self.watchdog_timeout = watchdog_timeout
        self.supervisor_timeout = supervisor_timeout
        self.events = events if events is not None else SequencerEvents()
        self._clock = clock
        self.rejected_samples = 0
        self.restarts = 0
        self.watchdog_trips = 0
        self.skipped_commands = 0
        self.repeated_samples = 0  #: the newest sample received again, same values
        #: (x_p, x_a) of the newest sample as received, to tell a repeat from a restart.
        self._newest_values: tuple[float, float] | None = None
        #: Lockstep: the commands sent since the newest sample came (a repeat resends them).
        self._sent_since_newest: list[Command] = []
        self.held_x_a = 0.0  #: the last valid x_a [m] (what a rejected sample reads as)
        self.newest: int | None = None  #: newest sample stored
        self.next_command = 0  #: the next sample to command
        self.last_sample_wall = clock()
        self.watchdog_tripped = False
        #: Lockstep: commands up to this sample may be computed (inf: no limit).
        self.horizon: float = -1 if self.lockstep else math.inf
        self.blocked_since: float | None = None  #: wall time the hold at the horizon began
        #: No command past the run's last sample (when known).
        self.last_sample: float = math.inf if last_sample < 0 else last_sample

    # ---------------------------------------------------------------- samples
    def take_sample(self, sample: int, x_p: float, x_a: float) -> Command | None:
        """Store one sample and return the realtime command answering it (None: none due)."""
        if not self.store(sample, x_p, x_a):
            return None
        if sample >= self.next_command and sample <= self.last_sample:
            command = self.law.command(sample)
            self.next_command = sample + 1
            return command
        return None

    def store(self, sample: int, x_p: float, x_a: float) -> bool:
        """Push one sample into the delay buffer (checks, restarts and gaps as documented).

        Returns False for a repeat of the newest sample (nothing stored; in lockstep the
        commands sent since it came are sent again).
        """
        self.last_sample_wall = self._clock()
        if self.watchdog_tripped:
            self.watchdog_tripped = False
            self.events.samples_resumed(sample)
        if sample == self.newest and (x_p, x_a) == self._newest_values:
            self._repeat(sample)
            return False
        if self.newest is not None and sample <= self.newest:
            self._restart(sample, self.newest)
        raw_x_a = x_a
        limit = self.max_abs_displacement
        if not (math.isfinite(x_a) and abs(x_a) <= limit and math.isfinite(x_p)):
            self.rejected_samples += 1
            self.events.sample_rejected(sample, x_p, x_a, self.held_x_a)
            x_a = self.held_x_a
        if self.newest is not None and sample > self.newest + 1:
            # Samples lost on the way (realtime): hold the last value over the gap.
            for missing in range(self.newest + 1, sample):
                self.law.push(missing, self.held_x_a)
        self.law.push(sample, x_a)
        self.held_x_a = x_a
        self.newest = sample
        self._newest_values = (x_p, raw_x_a)
        if self._sent_since_newest:  # lockstep only: the realtime path sends none here
            self._sent_since_newest.clear()
        return True

    def _repeat(self, sample: int) -> None:
        """Take the newest sample again: resend what was sent since it came (lockstep)."""
        self.repeated_samples += 1
        resent = list(self._sent_since_newest) if self.lockstep else []
        for command in resent:
            self.events.send(command)
        self.events.sample_repeated(sample, len(resent))

    def _restart(self, sample: int, previous: int) -> None:
        """Start a new experiment from the configured start: the plant started again.

        Every sample is forgotten (never act on stale ones), and the pair goes back to
        the start pair, as the restarted supervisor starts its schedule over.
        """
        self.restarts += 1
        law, start = self.law, self.start
        law.reset()
        law.set_pair(start.gain, start.delay, enabled=start.enabled)
        self.newest = None
        self._newest_values = None
        self._sent_since_newest.clear()
        self.next_command = sample
        self.held_x_a = 0.0
        if self.lockstep:
            self.horizon = -1  # wait for the (restarted) supervisor's status
        # Last, so that a horizon the listener sets here (a status that came first) holds.
        self.events.restarted(sample, previous)

    # ---------------------------------------------------------------- lockstep
    def set_horizon(self, next_event_sample: int) -> None:
        """Take the supervisor's next event (< 0: none) and send what it allows."""
        horizon = int(next_event_sample)
        if 0 <= horizon < self.next_command - 1:
            # A supervisor that (re)started while the run went on announces an event
            # already past: it cannot decide there, so holding for it would only stall
            # the loop until supervisor_timeout.
            self.events.past_event_announced(horizon, self.next_command - 1)
            return
        self.horizon = math.inf if horizon < 0 else horizon
        self._end_hold()
        if self.newest is not None:
            self.send_ready_commands()

    def _end_hold(self) -> None:
        """End a hold at the horizon: its time does not count for the watchdog."""
        if self.blocked_since is not None:
            self.last_sample_wall = max(self.last_sample_wall, self._clock())
        self.blocked_since = None

    def send_ready_commands(self) -> None:
        """Send every command the data allow, up to the horizon and the last sample."""
        law, horizon = self.law, min(self.horizon, self.last_sample)
        k = self.next_command
        while k <= horizon and law.ready(k):
            try:
                command = law.command(k)
                self.events.send(command)
                self._sent_since_newest.append(command)
                self.next_command = command.sample + 1
            except DelayBufferError as err:
                # The source ran past what the buffer keeps while this node held at the
                # horizon (a plant that does not wait): skip, never fake, the command.
                self.skipped_commands += 1
                self.next_command = k + 1
                self.events.command_skipped(k, err)
            k = self.next_command
        if k > horizon and k <= self.last_sample and self.blocked_since is None:
            self.blocked_since = self._clock()

    # ---------------------------------------------------------------- watchdogs
    def watch(self) -> None:
        """Check the realtime watchdog and the lockstep supervisor timeout (a timer calls it)."""
        now = self._clock()
        # Realtime only: in lockstep the plant would apply a zero as the command of a
        # sample (and samples also stop while this node holds at the horizon); a
        # lockstep plant has its own command timeout.
        if (self.newest is not None and not self.watchdog_tripped and not self.lockstep
                and self.newest < self.last_sample
                and now - self.last_sample_wall > self.watchdog_timeout):
            self.watchdog_tripped = True
            self.watchdog_trips += 1
            # A zero for the plant; it takes no command's place (the ones owed are sent
            # when samples resume).
            sample = max(self.next_command, self.newest + 1)
            self.events.watchdog_tripped(
                Command(sample, 0.0, self.law.gain, self.law.delay, False, False))
        if (self.lockstep and self.blocked_since is not None and self.newest is not None
                and self.next_command > self.horizon
                and now - self.blocked_since > self.supervisor_timeout):
            self.events.supervisor_given_up(self.horizon)
            self.horizon = math.inf
            self._end_hold()
            self.send_ready_commands()
