"""The controller's sample-side logic (dr_controller.command_sequencer), without rclpy.

Look-ahead up to the supervisor's horizon, the hold there, a gap filled with the last
value, a restart back to the configured start pair, the realtime watchdog and the
lockstep supervisor timeout. The expected commands are written out from eq. (2) by
hand: u_k = g x_a[k - n] for a delay of exactly n samples.
"""

from __future__ import annotations

import math

from dr_controller.command_sequencer import CommandSequencer, SequencerEvents, StartPair
from dr_controller.feedback_controller import Command, DelayedFeedbackController

FS = 1000.0
GAIN, DELAY = 100.0, 0.005  # tau f_s = 5 samples exactly: u_k = g x_a[k - 5]
N = 5
START = StartPair(GAIN, DELAY, True)  # the configured start pair


class Recorder(SequencerEvents):
    """Keeps what the sequencer reports."""

    def __init__(self) -> None:
        self.sent: list[Command] = []
        self.events: list[tuple[object, ...]] = []

    def send(self, command: Command) -> None:
        self.sent.append(command)

    def sample_rejected(self, sample: int, x_p: float, x_a: float, held_x_a: float) -> None:
        self.events.append(('rejected', sample, held_x_a))

    def samples_resumed(self, sample: int) -> None:
        self.events.append(('resumed', sample))

    def sample_repeated(self, sample: int, resent: int) -> None:
        self.events.append(('repeated', sample, resent))

    def restarted(self, sample: int, previous: int) -> None:
        self.events.append(('restarted', sample, previous))

    def past_event_announced(self, horizon: int, last_sent: int) -> None:
        self.events.append(('past_event', horizon, last_sent))

    def watchdog_tripped(self, command: Command) -> None:
        self.events.append(('watchdog', command))

    def supervisor_given_up(self, horizon: float) -> None:
        self.events.append(('given_up', horizon))


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def x_a(k: int) -> float:
    return 1e-4 * (k + 1)  # distinct, non-zero values: a wrong index shows


def sequencer(*, lockstep: bool, last_sample: int = -1,
              start: StartPair = START) -> tuple[
                  CommandSequencer, Recorder, Clock]:
    law = DelayedFeedbackController(FS, 0.1, gain=start.gain, delay=start.delay,
                                    enabled=start.enabled)
    events, clock = Recorder(), Clock()
    seq = CommandSequencer(law, start, lockstep=lockstep, max_abs_displacement=0.1,
                           last_sample=last_sample, watchdog_timeout=0.5,
                           supervisor_timeout=2.0, events=events, clock=clock)
    return seq, events, clock


def expected_u(k: int, gain: float = GAIN, x: object = x_a) -> float:
    return gain * x(k - N) if k >= N else 0.0  # type: ignore[operator]


# ------------------------------------------------------------------ lockstep
def test_lockstep_sends_nothing_before_the_supervisor_speaks() -> None:
    seq, events, _ = sequencer(lockstep=True)
    for k in range(10):
        seq.store(k, 0.0, x_a(k))
        seq.send_ready_commands()
    assert events.sent == []  # horizon -1: waiting for the first status


def test_lockstep_looks_ahead_up_to_the_horizon_and_holds_there() -> None:
    seq, events, _ = sequencer(lockstep=True)
    for k in range(10):
        seq.store(k, 0.0, x_a(k))
    seq.set_horizon(12)
    # Samples 0..9 give the commands up to 9 + 5 = 14; the horizon stops them at 12.
    assert [c.sample for c in events.sent] == list(range(13))
    assert [c.u for c in events.sent] == [expected_u(k) for k in range(13)]
    assert seq.blocked_since is not None
    seq.store(10, 0.0, x_a(10))
    seq.send_ready_commands()
    assert len(events.sent) == 13  # held at the event until its decision is in
    seq.set_horizon(-1)  # no further event: as far as the data allow (10 + 5)
    assert [c.sample for c in events.sent] == list(range(16))
    assert [c.u for c in events.sent] == [expected_u(k) for k in range(16)]
    assert seq.blocked_since is None


def test_lockstep_stops_at_the_last_sample() -> None:
    seq, events, _ = sequencer(lockstep=True, last_sample=7)
    seq.set_horizon(-1)
    for k in range(10):
        seq.store(k, 0.0, x_a(k))
        seq.send_ready_commands()
    assert [c.sample for c in events.sent] == list(range(8))


def test_an_event_already_past_is_not_held_for() -> None:
    seq, events, _ = sequencer(lockstep=True)
    seq.set_horizon(-1)
    for k in range(10):
        seq.store(k, 0.0, x_a(k))
        seq.send_ready_commands()
    sent = len(events.sent)
    seq.set_horizon(3)
    assert events.events == [('past_event', 3, sent - 1)]
    assert seq.horizon == math.inf


def test_a_silent_supervisor_is_given_up_after_its_timeout() -> None:
    seq, events, clock = sequencer(lockstep=True)
    for k in range(10):
        seq.store(k, 0.0, x_a(k))
    seq.set_horizon(4)
    assert len(events.sent) == 5
    clock.now += 1.9
    seq.watch()
    assert len(events.sent) == 5 and events.events == []
    clock.now += 0.2  # 2.1 s > supervisor_timeout at the horizon
    seq.watch()
    assert events.events == [('given_up', 4)]
    assert [c.sample for c in events.sent] == list(range(15))
    assert [c.u for c in events.sent] == [expected_u(k) for k in range(15)]


# ------------------------------------------------------------------ realtime
def test_realtime_answers_each_sample_with_its_command() -> None:
    seq, _, _ = sequencer(lockstep=False)
    commands = [seq.take_sample(k, 0.0, x_a(k)) for k in range(12)]
    assert [c.sample for c in commands if c] == list(range(12))
    assert [c.u for c in commands if c] == [expected_u(k) for k in range(12)]


def test_a_gap_is_filled_with_the_last_value() -> None:
    seq, _, _ = sequencer(lockstep=False)
    commands = [seq.take_sample(k, 0.0, x_a(k)) for k in range(5)]
    commands += [seq.take_sample(k, 0.0, x_a(k)) for k in range(8, 16)]  # 5..7 lost

    def held(k: int) -> float:
        return x_a(4) if 5 <= k <= 7 else x_a(k)

    assert [c.sample for c in commands if c] == [*range(5), *range(8, 16)]
    assert [c.u for c in commands if c] == [expected_u(k, x=held)
                                           for k in [*range(5), *range(8, 16)]]
    assert seq.law.delay_buffer.newest == 15


def test_a_rejected_sample_reads_as_the_last_valid_one() -> None:
    seq, events, _ = sequencer(lockstep=False)
    for k in range(4):
        seq.take_sample(k, 0.0, x_a(k))
    seq.take_sample(4, 0.0, math.nan)
    seq.take_sample(5, 0.0, 1.0)  # |x_a| > max_abs_displacement
    assert seq.rejected_samples == 2
    assert events.events == [('rejected', 4, x_a(3)), ('rejected', 5, x_a(3))]
    assert seq.law.delay_buffer.delayed(5, 0.0) == x_a(3)


def test_a_restart_resets_the_buffer_and_the_pair_to_the_start() -> None:
    seq, events, _ = sequencer(lockstep=False)
    for k in range(20):
        seq.take_sample(k, 0.0, x_a(k))
    seq.law.set_pair(250.0, 0.002, enabled=True)  # as a supervisor would
    seq.take_sample(20, 0.0, x_a(20))
    assert seq.law.pair == (250.0, 0.002, True)

    def second(k: int) -> float:
        return -3e-4 * (k + 2)

    commands = [seq.take_sample(k, 0.0, second(k)) for k in range(10)]  # 0 after 20
    assert seq.restarts == 1 and events.events == [('restarted', 0, 20)]
    assert seq.law.pair == (GAIN, DELAY, True)
    # The first run's samples are gone: the first N commands read zeros.
    assert [c.u for c in commands if c] == [expected_u(k, x=second) for k in range(10)]


def test_a_restart_in_lockstep_waits_for_the_new_supervisor() -> None:
    seq, events, _ = sequencer(lockstep=True)
    seq.set_horizon(-1)
    for k in range(10):
        seq.store(k, 0.0, x_a(k))
        seq.send_ready_commands()
    sent = len(events.sent)
    seq.store(0, 0.0, x_a(0))
    seq.send_ready_commands()
    assert seq.horizon == -1 and seq.next_command == 0 and len(events.sent) == sent


def test_a_repeat_of_the_newest_sample_resends_its_commands_in_lockstep() -> None:
    # A plant that got no command for sample 0 publishes it again (plant_sim's
    # lockstep.start_retry): the same sample, the same values.
    seq, events, _ = sequencer(lockstep=True)
    seq.set_horizon(-1)
    seq.store(0, 2e-5, x_a(0))
    seq.send_ready_commands()
    first = list(events.sent)
    assert [c.sample for c in first] == list(range(N + 1))  # x_a up to 0 gives up to 5
    seq.store(0, 2e-5, x_a(0))
    seq.send_ready_commands()
    assert seq.restarts == 0 and seq.repeated_samples == 1
    assert events.events == [('repeated', 0, N + 1)]
    assert events.sent == first + first  # the same commands again, in order
    # The run goes on from there as if nothing had happened.
    seq.store(1, 0.0, x_a(1))
    seq.send_ready_commands()
    assert events.sent[-1].sample == N + 1
    assert events.sent[-1].u == expected_u(N + 1)


def test_a_repeat_in_realtime_is_not_answered_again_nor_a_restart() -> None:
    seq, events, _ = sequencer(lockstep=False)
    commands = [seq.take_sample(k, 0.0, x_a(k)) for k in range(8)]
    assert seq.take_sample(7, 0.0, x_a(7)) is None
    assert seq.restarts == 0 and events.events == [('repeated', 7, 0)]
    command = seq.take_sample(8, 0.0, x_a(8))
    assert command is not None and command.u == expected_u(8)
    assert [c.u for c in commands if c] == [expected_u(k) for k in range(8)]


def test_the_newest_sample_with_other_values_is_a_restart() -> None:
    seq, events, _ = sequencer(lockstep=False)
    for k in range(3):
        seq.take_sample(k, 0.0, x_a(k))
    seq.take_sample(2, 0.0, x_a(2) + 1e-9)  # x_a differs
    seq.take_sample(2, 1e-9, x_a(2) + 1e-9)  # x_p differs
    assert seq.restarts == 2 and seq.repeated_samples == 0
    assert [e[0] for e in events.events] == ['restarted', 'restarted']


def test_the_watchdog_sends_one_zero_when_samples_stop() -> None:
    seq, events, clock = sequencer(lockstep=False)
    for k in range(10):
        seq.take_sample(k, 0.0, x_a(k))
    clock.now += 0.4
    seq.watch()
    assert events.events == []
    clock.now += 0.2  # 0.6 s > watchdog_timeout
    seq.watch()
    seq.watch()  # once per stop
    assert seq.watchdog_trips == 1
    assert events.events == [('watchdog', Command(10, 0.0, GAIN, DELAY, False, False))]
    command = seq.take_sample(10, 0.0, x_a(10))
    assert events.events[-1] == ('resumed', 10)
    assert command is not None and command.u == expected_u(10)


def test_no_watchdog_in_lockstep() -> None:
    seq, events, clock = sequencer(lockstep=True)
    seq.set_horizon(-1)
    for k in range(10):
        seq.store(k, 0.0, x_a(k))
        seq.send_ready_commands()
    clock.now += 10.0
    seq.watch()
    assert seq.watchdog_trips == 0 and events.events == []
