"""The ``dr_controller`` node in-process, fed by a test node that plays plant and supervisor.

Launch-free: a :class:`~dr_controller.controller_node.ControllerNode` and a peer node
share a private rclpy ``Context`` and one EventsExecutor. The peer publishes
``DisplacementSample`` messages (rclpy message objects, so the node's raw decoding is
checked against rclpy's serialisation on the way), publishes ``AdaptationStatus``,
calls the node's ``set_parameters_atomically`` service the way the supervisor does,
and records every ``ActuationCommand``.

Expected commands are computed here from the law as written in the physics reference,
u_k = g ((1 - alpha) x_a[k - n] + alpha x_a[k - n - 1]) with n = floor(tau f_s),
alpha = tau f_s - n and x_a = 0 before the first sample, not with
:mod:`dr_controller.delay_law`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import pytest

rclpy = pytest.importorskip('rclpy')

from dr_common.ros.topics import (  # noqa: E402
    ACTUATION,
    ADAPTATION_STATUS,
    DISPLACEMENTS,
    SAFETY_STOP_PENDING,
    SAMPLE_QOS,
    STATUS_QOS,
    STOP_PENDING_QOS,
)
from dr_controller.controller_node import ControllerNode  # noqa: E402
from dr_controller.delay_law import DelayBufferError  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParametersAtomically  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from dr_interfaces.msg import (  # noqa: E402
    ActuationCommand,
    AdaptationStatus,
    DisplacementSample,
    SafetyStopPending,
)

pytestmark = pytest.mark.ros

RATE = 1000.0
# Discovery inside one process takes milliseconds; 10 s only bounds a broken middleware.
TIMEOUT_S = 10.0
# u is computed with a handful of roundings (tau f_s, 1 - alpha, two products, a sum);
# 1e-13 relative is far below any wrong sample (neighbouring x_a differ by > 1e-2).
REL = 1e-13


def x_a_known(j: int) -> float:
    """Return a known x_a [m]: distinct, non-monotonic values, 0 before sample 0."""
    if j < 0:
        return 0.0
    return 1e-3 * math.sin(0.37 * j) + 2e-5 * j + 1e-4


def expected_u(k: int, gain: float, delay: float, x: Callable[[int], float]) -> float:
    """u_k = g ((1 - a) x[k - n] + a x[k - n - 1]), n = floor(tau f_s), by hand."""
    d = delay * RATE
    n = math.floor(d)
    a = d - n
    return gain * ((1.0 - a) * x(k - n) + a * x(k - n - 1))


def _value(value: float | bool | int) -> ParameterValue:
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))


class Harness:
    """A ControllerNode and a peer node on one EventsExecutor in a private context."""

    def __init__(self, **parameters: Any) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.nodes: list[Any] = []
        self.executor: EventsExecutor | None = None
        try:
            overrides = [Parameter(name, value=value) for name, value in parameters.items()]
            self.controller = ControllerNode(context=self.context,
                                             parameter_overrides=overrides)
            self.nodes.append(self.controller)
            self.peer = rclpy.create_node('controller_test_peer', context=self.context)
            self.nodes.append(self.peer)
            self.commands: list[ActuationCommand] = []
            self.arrivals: list[float] = []
            self.samples = self.peer.create_publisher(DisplacementSample, DISPLACEMENTS,
                                                      SAMPLE_QOS)
            self.status = self.peer.create_publisher(AdaptationStatus, ADAPTATION_STATUS,
                                                     STATUS_QOS)
            self.stop_pending = self.peer.create_publisher(
                SafetyStopPending, SAFETY_STOP_PENDING, STOP_PENDING_QOS)
            self.peer.create_subscription(ActuationCommand, ACTUATION, self._on_command,
                                          SAMPLE_QOS)
            self.client = self.peer.create_client(
                SetParametersAtomically, '/dr_controller/set_parameters_atomically')
            self.executor = EventsExecutor(context=self.context)
            for node in self.nodes:
                self.executor.add_node(node)
            actuation = next(p for p in self.controller.publishers
                             if p.topic_name == f'/{ACTUATION}')
            assert self.spin_until(lambda: self.samples.get_subscription_count() >= 1
                                   and actuation.get_subscription_count() >= 1
                                   and self.stop_pending.get_subscription_count() >= 1
                                   and self.client.service_is_ready()), 'no discovery'
        except BaseException:
            self.close()
            raise

    def _on_command(self, msg: ActuationCommand) -> None:
        self.commands.append(msg)
        self.arrivals.append(time.monotonic())

    def close(self) -> None:
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=1.0)
        for node in self.nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    # ---------------------------------------------------------------- driving
    def spin_until(self, done: Callable[[], bool], timeout: float = TIMEOUT_S) -> bool:
        assert self.executor is not None
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
        return done()

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, timeout=seconds)

    def publish(self, sample: int, x_a: float, x_p: float = 0.0) -> None:
        msg = DisplacementSample(sample=sample, x_p=x_p, x_a=x_a, excitation=0.0)
        self.samples.publish(msg)

    def feed(self, samples: Sequence[int], x: Callable[[int], float],
             expect: int | None = None) -> None:
        """Publish ``samples`` with x_a = x(k); wait for ``expect`` commands in total."""
        for k in samples:
            self.publish(k, x(k))
            self.executor.spin_once(timeout_sec=0.0)  # type: ignore[union-attr]
        if expect is not None:
            assert self.spin_until(lambda: len(self.commands) >= expect), (
                f'{len(self.commands)} commands, {expect} expected')

    def set_atomically(self, **values: float | bool | int) -> Any:
        """Call the node's set_parameters_atomically service; the SetParametersResult."""
        request = SetParametersAtomically.Request(parameters=[
            ParameterMsg(name=name, value=_value(value)) for name, value in values.items()])
        future = self.client.call_async(request)
        assert self.spin_until(future.done), 'no answer from set_parameters_atomically'
        return future.result().result

    def publish_status(self, next_event_sample: int, sample: int = 0) -> None:
        self.status.publish(AdaptationStatus(sample=sample, next_event_sample=next_event_sample,
                                             event=AdaptationStatus.EVENT_MONITOR))


@pytest.fixture
def harness(closing: Callable[[Any], Any]) -> Callable[..., Harness]:
    def make(**parameters: Any) -> Harness:
        made: Harness = closing(Harness(**parameters))
        return made

    return make


def by_sample(commands: Sequence[ActuationCommand]) -> dict[int, list[ActuationCommand]]:
    table: dict[int, list[ActuationCommand]] = {}
    for msg in commands:
        table.setdefault(msg.sample, []).append(msg)
    return table


def assert_commands(commands: Sequence[ActuationCommand], samples: Sequence[int],
                    gain: float, delay: float, x: Callable[[int], float]) -> None:
    """One command per sample, in order, each with the pair and the u of that pair."""
    assert [c.sample for c in commands] == list(samples)
    for c in commands:
        assert (c.gain, c.delay, c.enabled, c.saturated) == (gain, delay, True, False), c
        assert c.u == pytest.approx(expected_u(c.sample, gain, delay, x), rel=REL, abs=0.0), c


# ------------------------------------------------------------------ delay buffer


@pytest.mark.parametrize(('gain', 'delay'), [
    (250.0, 0.0123),   # fractional: n = 12, alpha = 0.3
    (-80.0, 0.007),    # integer delay, negative gain
    (346.84, 0.0709),  # about the nominal pair of the paper scenario
    (10.0, 0.0),       # tau = 0: the current sample
])
def test_commands_are_the_delayed_feedback_of_the_samples(harness, gain, delay) -> None:
    h = harness(gain=gain, delay=delay, max_delay=0.1)
    h.feed(range(300), x_a_known, expect=300)
    # Samples before the first one count as 0: the first n commands are exactly 0.
    n = math.floor(delay * RATE)
    assert all(c.u == 0.0 for c in h.commands[:n])
    assert_commands(h.commands, range(300), gain, delay, x_a_known)
    assert h.controller.rejected_samples == 0


# ------------------------------------------------------------------ parameters


def test_pair_set_atomically_switches_at_the_boundary_sample(harness) -> None:
    old = (200.0, 0.0105)  # 10.5 samples
    new = (300.0, 0.0207)  # 20.7 samples
    boundary = 120
    h = harness(gain=old[0], delay=old[1])
    h.feed(range(60), x_a_known, expect=60)
    result = h.set_atomically(gain=new[0], delay=new[1], pair_from_sample=boundary)
    assert result.successful, result.reason
    assert h.controller.get_parameter('gain').value == new[0]
    h.feed(range(60, 250), x_a_known, expect=250)
    assert_commands(h.commands[:boundary], range(boundary), *old, x_a_known)
    assert_commands(h.commands[boundary:], range(boundary, 250), *new, x_a_known)


def test_pair_from_the_next_sample_when_no_boundary_is_given(harness) -> None:
    h = harness(gain=100.0, delay=0.005)
    h.feed(range(40), x_a_known, expect=40)
    assert h.set_atomically(gain=150.0, delay=0.0085).successful  # pair_from_sample = -1
    h.feed(range(40, 80), x_a_known, expect=80)
    assert_commands(h.commands[:40], range(40), 100.0, 0.005, x_a_known)
    assert_commands(h.commands[40:], range(40, 80), 150.0, 0.0085, x_a_known)


@pytest.mark.parametrize(('update', 'field'), [
    ({'delay': 1.5}, 'delay'),                   # above max_delay = 1.0 s
    ({'gain': 999.0, 'delay': 1.5}, 'delay'),    # valid gain, invalid delay: neither set
    ({'gain': math.nan}, 'gain'),
    ({'gain': math.nan, 'delay': 0.02}, 'gain'),
    ({'gain': 2.0e7}, 'gain'),                   # beyond +-1e7 N/m
    ({'delay': -0.001}, 'delay'),
    ({'max_delay': 2.0}, 'max_delay'),           # read-only
    ({'sample_rate_hz': 2000.0}, 'sample_rate_hz'),
])
def test_rejected_update_names_the_field_and_changes_nothing(harness, update, field) -> None:
    gain, delay = 120.0, 0.0043
    h = harness(gain=gain, delay=delay)
    h.feed(range(30), x_a_known, expect=30)
    result = h.set_atomically(**update, pair_from_sample=35)
    assert not result.successful
    assert field in result.reason, result.reason
    for name, value in {'gain': gain, 'delay': delay, 'max_delay': 1.0,
                        'sample_rate_hz': RATE, 'pair_from_sample': -1}.items():
        assert h.controller.get_parameter(name).value == value, name
    assert (h.controller.law.gain, h.controller.law.delay) == (gain, delay)
    assert h.controller.law.pending == ()
    h.feed(range(30, 80), x_a_known, expect=80)
    assert_commands(h.commands, range(80), gain, delay, x_a_known)


@pytest.mark.parametrize('invalid', [
    {'delay': 1.5},            # above max_delay
    {'gain': math.nan},
    {'max_delay': 2.0},        # read-only
    {'no_such_parameter': 1.0},
])
def test_a_set_that_disables_the_output_is_never_refused(harness, invalid) -> None:
    """A safety stop must stop: the invalid rest is dropped, the disable applies."""
    gain, delay = 120.0, 0.0043
    h = harness(gain=gain, delay=delay)
    h.feed(range(30), x_a_known, expect=30)
    result = h.set_atomically(**{'gain': gain, **invalid}, enabled=False, pair_from_sample=40)
    assert result.successful, result.reason
    assert h.controller.get_parameter('enabled').value is False
    assert (h.controller.get_parameter('gain').value,
            h.controller.get_parameter('delay').value) == (gain, delay)
    h.feed(range(30, 60), x_a_known, expect=60)
    assert_commands(h.commands[:40], range(40), gain, delay, x_a_known)
    assert all(c.u == 0.0 and not c.enabled for c in h.commands[40:]), h.commands[40:]


def test_a_valid_set_with_enabled_false_is_applied_whole(harness) -> None:
    h = harness(gain=120.0, delay=0.0043)
    result = h.set_atomically(gain=80.0, delay=0.002, enabled=False)
    assert result.successful, result.reason
    assert (h.controller.get_parameter('gain').value,
            h.controller.get_parameter('enabled').value) == (80.0, False)


def test_a_safety_stop_reported_not_applied_disables_the_output_here(harness) -> None:
    """The supervisor could not reach this node's parameter service; its status can."""
    h = harness(gain=120.0, delay=0.0043)
    h.feed(range(30), x_a_known, expect=30)
    h.status.publish(AdaptationStatus(
        sample=25, next_event_sample=400, event=AdaptationStatus.EVENT_MONITOR,
        state=AdaptationStatus.SAFETY_STOP, enabled=True,
        reason='safety stop: ...; NOT APPLIED (no answer)'))
    assert h.spin_until(lambda: not h.controller.get_parameter('enabled').value)
    assert h.controller.unapplied_stops == 1
    h.feed(range(30, 60), x_a_known, expect=60)
    assert all(c.u == 0.0 and not c.enabled for c in h.commands[30:])
    # An applied stop (enabled false in the status) is no reason to act again.
    h.status.publish(AdaptationStatus(sample=26, state=AdaptationStatus.SAFETY_STOP,
                                      enabled=False, next_event_sample=-1))
    h.spin_for(0.2)
    assert h.controller.unapplied_stops == 1


def announce_stop(h: Harness, sample: int, seconds: float) -> None:
    """Publish the supervisor's stop heartbeat every 0.1 s for ``seconds``."""
    deadline = time.monotonic() + seconds
    while True:
        h.stop_pending.publish(SafetyStopPending(sample=sample, reason='safety stop: test'))
        if time.monotonic() >= deadline:
            return
        h.spin_for(0.1)


def test_a_stop_announced_then_silence_disables_the_output_here(harness) -> None:
    """The stop watchdog: announced, never confirmed, the supervisor gone."""
    timeout = 1.0
    h = harness(gain=120.0, delay=0.0043, supervisor_timeout=timeout)
    h.feed(range(30), x_a_known, expect=30)
    announce_stop(h, 25, 2.5 * timeout)  # heard all along: the supervisor is alive
    assert h.controller.get_parameter('enabled').value
    assert h.controller.orphaned_stops == 0
    silent_from = time.monotonic()
    assert h.spin_until(lambda: not h.controller.get_parameter('enabled').value)
    assert time.monotonic() - silent_from >= timeout  # not before supervisor_timeout
    assert h.controller.orphaned_stops == 1 and h.controller.unapplied_stops == 0
    h.feed(range(30, 60), x_a_known, expect=60)
    assert not h.controller.law.enabled
    assert all(c.u == 0.0 and not c.enabled for c in h.commands[30:])
    assert_commands(h.commands[:30], range(30), 120.0, 0.0043, x_a_known)


def test_a_confirmed_stop_leaves_the_watchdog_nothing_to_do(harness) -> None:
    timeout = 0.5
    h = harness(gain=120.0, delay=0.0043, supervisor_timeout=timeout)
    h.feed(range(30), x_a_known, expect=30)
    announce_stop(h, 25, 0.2)
    assert h.set_atomically(enabled=False, pair_from_sample=26).successful
    h.spin_for(3 * timeout)
    assert h.controller.orphaned_stops == 0
    # The output was enabled by hand again afterwards: the old stop is not pending.
    assert h.set_atomically(enabled=True).successful
    h.spin_for(3 * timeout)
    assert h.controller.get_parameter('enabled').value and h.controller.orphaned_stops == 0


def test_lockstep_a_stop_announced_at_the_horizon_applies_from_the_next_sample(harness) -> None:
    """Held at the event of a stop that never comes: off from the stop's sample + 1."""
    gain, delay = 100.0, 0.0102  # command k needs x_a up to k - 10
    h = harness(gain=gain, delay=delay, lockstep=True, watchdog_timeout=30.0,
                supervisor_timeout=1.0)
    h.publish_status(next_event_sample=40)
    h.feed(range(100), x_a_known)
    assert h.spin_until(lambda: len(h.commands) >= 41)
    announce_stop(h, 40, 0.0)  # the supervisor decides its stop at 40, then is gone
    assert h.spin_until(lambda: len(h.commands) >= 110)
    assert h.controller.orphaned_stops == 1 and not h.controller.law.enabled
    assert_commands(h.commands[:41], range(41), gain, delay, x_a_known)
    assert [c.sample for c in h.commands[41:110]] == list(range(41, 110))
    assert all(c.u == 0.0 and not c.enabled for c in h.commands[41:110])


def test_parameter_descriptors_say_meaning_unit_and_range(harness) -> None:
    """What `ros2 param describe /dr_controller gain` shows."""
    h = harness()
    gain = h.controller.describe_parameter('gain')
    assert '[N/m]' in gain.description and 'allowed: >= -1e+07 and <= 1e+07' in gain.description
    timeout = h.controller.describe_parameter('watchdog_timeout')
    assert '[s]' in timeout.description and timeout.read_only


@pytest.mark.parametrize('lockstep', [False, True], ids=['realtime', 'lockstep'])
def test_no_command_past_the_last_sample(harness, lockstep) -> None:
    """The look-ahead would answer samples that never come (72 of them in a 50 s run)."""
    h = harness(gain=100.0, delay=0.0102, last_sample=49, lockstep=lockstep,
                watchdog_timeout=0.2)
    if lockstep:
        h.publish_status(-1)  # no supervisor event: compute ahead freely
    h.feed(range(50), x_a_known, expect=50)
    h.spin_for(0.6)  # past the watchdog timeout: the run is over, not stalled
    assert [c.sample for c in h.commands] == list(range(50))
    assert h.controller.watchdog_trips == 0


# ------------------------------------------------------------------ watchdog


def test_watchdog_sends_one_zero_command_after_the_timeout(harness) -> None:
    timeout = 0.2
    h = harness(gain=100.0, delay=0.005, watchdog_timeout=timeout)
    h.feed(range(50), x_a_known, expect=50)
    last_sample_at = time.monotonic()
    assert h.spin_until(lambda: len(h.commands) > 50, timeout=5.0), 'no watchdog command'
    waited = h.arrivals[50] - last_sample_at
    zero = h.commands[50]
    assert (zero.sample, zero.u, zero.enabled, zero.saturated) == (50, 0.0, False, False)
    assert (zero.gain, zero.delay) == (100.0, 0.005)  # reports the pair kept
    # The timer checks every min(0.1, timeout / 4) s; 0.5 s of slack for a loaded machine.
    assert timeout <= waited < timeout + 0.5, waited
    h.spin_for(3 * timeout)
    assert len(h.commands) == 51, 'the zero is sent once, not repeatedly'
    assert h.controller.watchdog_trips == 1
    # Samples resume: the controller answers each, from sample 50 (the zero took no
    # command's place), with the pair it kept.
    h.feed(range(50, 80), x_a_known)
    assert h.spin_until(lambda: h.commands[-1].sample == 79)
    assert_commands(h.commands[51:], range(50, 80), 100.0, 0.005, x_a_known)


# ------------------------------------------------------------------ bad samples


def test_nan_and_absurd_samples_are_rejected_counted_and_held(harness) -> None:
    bad = {20: math.nan, 30: 0.5, 31: -math.inf, 45: math.inf}  # limit 0.01 m
    gain, delay = 100.0, 0.0055  # 5.5 samples: u_k mixes x[k-5] and x[k-6]

    def sent(k: int) -> float:
        return bad.get(k, x_a_known(k))

    def held(k: int) -> float:
        """Return what the controller must use: the last valid x_a for a rejected one."""
        while k in bad:
            k -= 1
        return x_a_known(k)

    h = harness(gain=gain, delay=delay, max_abs_displacement=0.01)
    h.feed(range(100), sent, expect=100)
    assert h.controller.rejected_samples == len(bad)
    assert_commands(h.commands, range(100), gain, delay, held)
    assert all(math.isfinite(c.u) for c in h.commands)


def test_non_finite_x_p_rejects_the_sample(harness) -> None:
    h = harness(gain=100.0, delay=0.002)
    for k in range(20):
        h.publish(k, x_a_known(k), x_p=math.nan if k == 10 else 0.0)
    assert h.spin_until(lambda: len(h.commands) == 20)
    assert h.controller.rejected_samples == 1
    assert_commands(h.commands, range(20), 100.0, 0.002,
                    lambda j: x_a_known(9 if j == 10 else j))


# ------------------------------------------------------------------ restart


def test_restart_resets_the_buffer_and_the_pair_to_the_start(harness) -> None:
    gain, delay = 100.0, 0.0102  # 10.2 samples: the configured start
    later = (150.0, 0.0051)  # set during the first run (as a supervisor would)

    def second_run(j: int) -> float:
        return 0.0 if j < 0 else -2e-3 * math.cos(0.21 * j) + 3e-4

    h = harness(gain=gain, delay=delay)
    h.feed(range(50), x_a_known, expect=50)
    assert h.set_atomically(gain=later[0], delay=later[1], pair_from_sample=50).successful
    h.feed(range(50, 100), x_a_known, expect=100)
    h.feed(range(60), second_run, expect=160)
    assert h.controller.restarts == 1
    assert_commands(h.commands[:50], range(50), gain, delay, x_a_known)
    assert_commands(h.commands[50:100], range(50, 100), *later, x_a_known)
    # A new experiment: the start pair again (its parameters too), and the first 10
    # commands after the restart use zeros, not the first run's samples.
    assert (h.controller.get_parameter('gain').value,
            h.controller.get_parameter('delay').value) == (gain, delay)
    assert all(c.u == 0.0 for c in h.commands[100:110])
    assert_commands(h.commands[100:], range(60), gain, delay, second_run)


def test_lockstep_restart_seen_by_the_supervisor_first_holds_at_its_first_event(
        harness) -> None:
    """The restarted supervisor's START can arrive before the first sample of the new run."""
    gain, delay = 100.0, 0.0102  # command k needs x_a up to k - 10
    h = harness(gain=gain, delay=delay, lockstep=True, watchdog_timeout=30.0,
                supervisor_timeout=60.0)
    h.publish_status(next_event_sample=-1)
    h.feed(range(100), x_a_known)
    assert h.spin_until(lambda: len(h.commands) >= 110)  # runs ahead by floor(tau f_s)
    # The supervisor saw the plant restart first: its START for the new run (first
    # event at 40), in the old run's numbers an event long past.
    h.status.publish(AdaptationStatus(sample=0, next_event_sample=40,
                                      event=AdaptationStatus.EVENT_START))
    h.spin_for(0.3)
    h.feed(range(100), x_a_known)  # the new run
    assert h.spin_until(lambda: len(h.commands) >= 110 + 41)
    h.spin_for(0.3)
    assert [c.sample for c in h.commands[110:]] == list(range(41))  # held at 40
    h.publish_status(next_event_sample=-1, sample=40)
    assert h.spin_until(lambda: len(h.commands) >= 220)
    assert [c.sample for c in h.commands[110:]] == list(range(110))


def test_restart_at_a_later_sample_number_resets_too(harness) -> None:
    h = harness(gain=100.0, delay=0.0102)
    h.feed(range(100), x_a_known, expect=100)
    h.feed(range(50, 90), x_a_known, expect=140)  # sample 50 after 99: a restart

    def fresh(j: int) -> float:
        return x_a_known(j) if j >= 50 else 0.0

    assert h.controller.restarts == 1
    assert_commands(h.commands[100:], range(50, 90), 100.0, 0.0102, fresh)


# ------------------------------------------------------------------ lockstep


def test_lockstep_commands_stop_at_the_supervisor_horizon(harness) -> None:
    gain, delay = 100.0, 0.0102  # command k needs x_a up to k - 10
    h = harness(gain=gain, delay=delay, lockstep=True, watchdog_timeout=30.0,
                supervisor_timeout=60.0)
    h.feed(range(100), x_a_known)
    h.spin_for(0.3)
    assert h.commands == [], 'no command before the supervisor said where it stops'
    h.publish_status(next_event_sample=40)
    assert h.spin_until(lambda: len(h.commands) >= 41)
    h.spin_for(0.3)
    assert_commands(h.commands, range(41), gain, delay, x_a_known)  # 0..40, not 41
    h.publish_status(next_event_sample=70, sample=40)
    assert h.spin_until(lambda: len(h.commands) >= 71)
    h.spin_for(0.3)
    assert_commands(h.commands, range(71), gain, delay, x_a_known)
    # No further event: commands run ahead of the samples by floor(tau f_s) = 10.
    h.publish_status(next_event_sample=-1, sample=70)
    assert h.spin_until(lambda: len(h.commands) >= 110)
    h.spin_for(0.3)
    assert_commands(h.commands, range(110), gain, delay, x_a_known)
    h.feed(range(100, 120), x_a_known)
    assert h.spin_until(lambda: len(h.commands) >= 130)
    assert_commands(h.commands, range(130), gain, delay, x_a_known)


def test_lockstep_pair_applies_from_its_sample_while_held_at_the_horizon(harness) -> None:
    """The supervisor's sequence: decide at 40, set the pair from 41, then publish status."""
    h = harness(gain=0.0, delay=0.0, lockstep=True, watchdog_timeout=30.0,
                supervisor_timeout=60.0)
    h.publish_status(next_event_sample=40)
    h.feed(range(41), x_a_known)  # a lockstep plant stops at 40 + 1 until command 41
    assert h.spin_until(lambda: len(h.commands) >= 41)
    assert h.set_atomically(gain=200.0, delay=0.0153, enabled=True,
                            pair_from_sample=41).successful
    h.publish_status(next_event_sample=-1, sample=40)
    h.feed(range(41, 100), x_a_known)
    assert h.spin_until(lambda: len(h.commands) >= 115)
    assert_commands(h.commands[:41], range(41), 0.0, 0.0, x_a_known)
    assert_commands(h.commands[41:115], range(41, 115), 200.0, 0.0153, x_a_known)


def test_lockstep_watchdog_does_not_skip_commands_held_at_the_horizon(harness) -> None:
    """Held at the horizon, the stall is the controller's own: no zero, no skipped command.

    Found by this test (then an xfail): the watchdog's zero went through ``_send`` and
    moved past the command the plant waited for (fixed in a81766a).
    """
    h = harness(gain=100.0, delay=0.0102, lockstep=True, watchdog_timeout=0.2,
                supervisor_timeout=60.0)
    h.publish_status(next_event_sample=40)
    h.feed(range(42), x_a_known)  # the plant published 41 after command 40; it waits
    assert h.spin_until(lambda: len(h.commands) >= 41)
    h.spin_for(0.6)  # the supervisor takes longer than watchdog_timeout to decide
    h.publish_status(next_event_sample=-1, sample=40)
    h.spin_until(lambda: len(h.commands) >= 52, timeout=1.0)
    table = by_sample(h.commands)
    # Every sample the plant waits for gets exactly one command, that of the law (was:
    # no command for 41, a zero with enabled = False for 42, then the law from 43).
    counts = {k: len(table.get(k, [])) for k in range(52)}
    assert [k for k, count in counts.items() if count != 1] == []
    assert_commands(h.commands[:52], range(52), 100.0, 0.0102, x_a_known)


def test_lockstep_no_watchdog_zero_right_after_a_hold_ends(harness) -> None:
    """No watchdog zero just after a hold at the horizon ends.

    Found by this test (then an xfail): the silence during the hold counted, and the
    next watch tick sent a spurious zero (fixed in 2f111c0).
    """
    h = harness(gain=100.0, delay=0.0102, lockstep=True, watchdog_timeout=0.2,
                supervisor_timeout=60.0)
    h.publish_status(next_event_sample=40)
    h.feed(range(42), x_a_known)
    assert h.spin_until(lambda: len(h.commands) >= 41)
    h.spin_for(0.6)  # held for longer than watchdog_timeout: no trip (a81766a)
    h.publish_status(next_event_sample=-1, sample=40)
    assert h.spin_until(lambda: len(h.commands) >= 52)
    # The plant answers 0.1 s after the hold ended: half the watchdog_timeout (the
    # watch timer ticks every 0.05 s).
    h.spin_for(0.1)
    h.feed(range(42, 60), x_a_known)
    h.spin_until(lambda: sum(c.sample >= 69 for c in h.commands) >= 1, timeout=1.0)
    zeros = [c.sample for c in h.commands if not c.enabled]
    assert zeros == [], f'watchdog zero(s) for samples {zeros} although samples never stopped'
    assert_commands(h.commands, range(70), 100.0, 0.0102, x_a_known)


def test_lockstep_samples_past_the_buffer_while_held_do_not_crash_the_node(harness) -> None:
    """Found by this test (then an xfail): DelayBufferError killed the node (d100923)."""
    h = harness(gain=100.0, delay=0.0102, max_delay=0.05, lockstep=True,
                watchdog_timeout=30.0, supervisor_timeout=60.0)  # buffer: 52 samples
    h.publish_status(next_event_sample=10)
    h.feed(range(200), x_a_known)  # a source that does not wait for the commands
    assert h.spin_until(lambda: len(h.commands) >= 11)
    try:
        h.publish_status(next_event_sample=-1, sample=10)
        h.spin_until(lambda: len(h.commands) > 11, timeout=1.0)
        h.feed(range(200, 210), x_a_known)
        h.spin_until(lambda: h.commands[-1].sample >= 219, timeout=1.0)
    except DelayBufferError as err:
        msg = f'a callback of the node raised {err!r}'
        raise AssertionError(msg) from err
    # Commands 11.. needed samples the buffer no longer had: skipped and counted, never
    # faked; from the first one it can compute (x_a[k - 11] still kept) the law goes on.
    assert h.controller.skipped_commands > 0
    after = h.commands[11:]
    assert after[0].sample == 11 + h.controller.skipped_commands
    assert_commands(after, range(after[0].sample, 220), 100.0, 0.0102, x_a_known)


@pytest.mark.parametrize(('executable', 'override', 'expected'), [
    # rclpy range-checks an override at declaration (inclusive bounds): named, exit 2
    ('dr_controller', 'max_delay:=-1.0', 'dr_controller.max_delay: -1.0 is outside the '
     'allowed range 0 to 60'),
    # a bound rclpy lets through (exclusive in the model): pydantic names it
    ('hardware_bridge', 'sample_rate_hz:=0.0', 'hardware_bridge.sample_rate_hz: Input '
     'should be greater than 0'),
])
def test_an_out_of_range_override_is_a_named_error_not_a_traceback(executable, override,
                                                                   expected):
    import subprocess
    import sys
    from pathlib import Path

    command = [str(Path(sys.executable).with_name(executable)), '--ros-args', '-p', override]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr
    assert expected in result.stderr and 'Traceback' not in result.stderr
