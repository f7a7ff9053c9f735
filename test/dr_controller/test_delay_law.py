"""The sampled delayed-feedback law: buffers, controller, vectorised forms."""

from __future__ import annotations

import importlib
import math
import sys

import numpy as np
import pytest
from dr_controller.delay_law import (
    BatchDelayBuffer,
    Command,
    DelayBuffer,
    DelayBufferError,
    DelayedFeedbackController,
    InvalidPairError,
    SampleOrderError,
    batch_command,
    delayed_feedback,
    saturate,
    split_delay,
)
from hypothesis import given
from hypothesis import strategies as st

RATE = 1000.0


def x_a(j: int) -> float:
    """Known measured sequence: x_a[j] = (j + 1) * 1e-3 for j >= 0, 0 before."""
    return (j + 1) * 1e-3 if j >= 0 else 0.0


def expected_delayed(k: int, d: float) -> float:
    """(1 - alpha) x_a[k - n] + alpha x_a[k - n - 1], by hand."""
    n = math.floor(d)
    alpha = d - n
    return (1 - alpha) * x_a(k - n) + alpha * x_a(k - n - 1)


def filled_buffer(capacity: int, count: int) -> DelayBuffer:
    buffer = DelayBuffer(capacity)
    for j in range(count):
        buffer.push(j, x_a(j))
    return buffer


@pytest.mark.parametrize('d', [0.0, 1.0, 3.0, 0.25, 2.5, 7.75])
def test_delayed_values_integer_and_fractional(d: float) -> None:
    buffer = DelayBuffer(16)
    for k in range(40):
        buffer.push(k, x_a(k))
        assert buffer.delayed(k, d) == pytest.approx(expected_delayed(k, d), rel=1e-15)


def test_closed_forms() -> None:
    buffer = filled_buffer(16, 10)  # x_a[j] = (j + 1) mm, newest 9
    assert buffer.delayed(9, 0.0) == 10e-3  # tau = 0: the current sample, exactly
    assert buffer.delayed(9, 2.0) == 8e-3
    assert buffer.delayed(9, 2.5) == pytest.approx(7.5e-3, rel=1e-15)
    # Start-up: samples before 0 read as 0.
    assert buffer.delayed(9, 9.0) == 1e-3
    assert buffer.delayed(9, 9.5) == pytest.approx(0.5e-3, rel=1e-15)
    assert buffer.delayed(9, 12.0) == 0.0


def test_first_push_at_any_sample_and_zeros_before_it() -> None:
    buffer = DelayBuffer(8)
    buffer.push(100, 1.0)
    buffer.push(101, 2.0)
    assert buffer.first == 100 and buffer.newest == 101
    assert buffer.delayed(101, 1.5) == pytest.approx(0.5)  # 0.5 * 1 + 0.5 * 0


def test_push_order_and_values() -> None:
    buffer = filled_buffer(8, 3)
    with pytest.raises(SampleOrderError, match='expected 3'):
        buffer.push(4, 0.0)
    with pytest.raises(SampleOrderError, match='expected 3'):
        buffer.push(2, 0.0)
    with pytest.raises(ValueError, match='x_a of sample 3 must be finite'):
        buffer.push(3, math.nan)
    buffer.push(3, 0.0)  # the refused pushes changed nothing
    with pytest.raises(SampleOrderError, match='>= 0'):
        DelayBuffer(4).push(-1, 0.0)
    buffer.reset()
    assert buffer.newest is None
    buffer.push(0, 5.0)
    assert buffer.delayed(0, 0.0) == 5.0


def test_capacity_and_look_ahead_errors() -> None:
    buffer = filled_buffer(8, 20)  # keeps samples 12 .. 19
    assert buffer.delayed(19, 7.0) == x_a(12)
    with pytest.raises(DelayBufferError, match='keeps only 8'):
        buffer.delayed(19, 7.5)  # needs sample 11
    with pytest.raises(DelayBufferError, match='keeps only 8'):
        buffer.delayed(19, 8.0)
    # Look-ahead: the command for sample 22 with a delay of 3 samples needs x_a[19].
    assert buffer.delayed(22, 3.0) == x_a(19)
    assert buffer.delayed(22, 3.5) == pytest.approx(expected_delayed(22, 3.5))
    with pytest.raises(DelayBufferError, match='newest pushed is 19'):
        buffer.delayed(22, 2.5)
    with pytest.raises(DelayBufferError, match='no sample pushed'):
        DelayBuffer(4).delayed(0, 0.0)
    with pytest.raises(ValueError, match='delay_samples'):
        buffer.delayed(19, -0.5)
    with pytest.raises(ValueError, match='capacity'):
        DelayBuffer(1)


def test_the_law_and_saturation_functions() -> None:
    assert delayed_feedback(300.0, 2e-3) == pytest.approx(0.6)
    gains = np.array([1.0, 2.0])
    np.testing.assert_allclose(delayed_feedback(gains, np.array([3.0, 4.0])), [3, 8])
    assert saturate(0.5, 0.0) == (0.5, False)
    assert saturate(0.5, 1.0) == (0.5, False)
    assert saturate(1.0, 1.0) == (1.0, False)
    assert saturate(-1.5, 1.0) == (-1.0, True)
    u, sat = saturate(np.array([0.5, -2.0, 3.0]), np.array([1.0, 1.0, 0.0]))
    np.testing.assert_array_equal(u, [0.5, -1.0, 3.0])
    np.testing.assert_array_equal(sat, [False, True, False])
    assert split_delay(70.904) == (70, pytest.approx(0.904))


def make_controller(**kwargs: object) -> DelayedFeedbackController:
    values: dict[str, object] = {'sample_rate_hz': RATE, 'max_delay': 0.02}
    values.update(kwargs)
    return DelayedFeedbackController(**values)  # type: ignore[arg-type]


def test_controller_commands_known_values() -> None:
    gain, delay = 300.0, 2.5e-3  # d = 2.5 samples
    controller = make_controller(gain=gain, delay=delay)
    for k in range(10):
        controller.push(k, x_a(k))
        command = controller.command(k)
        assert isinstance(command, Command)
        assert command.sample == k and command.gain == gain and command.delay == delay
        assert command.enabled and not command.saturated
        assert command.u == pytest.approx(gain * expected_delayed(k, 2.5), rel=1e-14)


def test_pair_switches_atomically_at_from_sample() -> None:
    controller = make_controller(gain=100.0, delay=1e-3)
    controller.set_pair(200.0, 3.5e-3, from_sample=5)
    for k in range(10):
        controller.push(k, x_a(k))
        command = controller.command(k)
        if k < 5:
            assert (command.gain, command.delay) == (100.0, 1e-3)
            assert command.u == pytest.approx(100.0 * expected_delayed(k, 1.0), rel=1e-14)
        else:
            assert (command.gain, command.delay) == (200.0, 3.5e-3)
            assert command.u == pytest.approx(200.0 * expected_delayed(k, 3.5), rel=1e-14)
    assert controller.pending == ()


def test_queued_pairs_in_order_and_next_command() -> None:
    controller = make_controller()
    controller.set_pair(3.0, 0.0, from_sample=8)
    controller.set_pair(2.0, 0.0, from_sample=4)
    controller.set_pair(1.0, 0.0)  # next command
    assert [p[0] for p in controller.pending] == [None, 4, 8]
    gains = []
    for k in range(10):
        controller.push(k, 1.0)
        gains.append(controller.command(k).gain)
    assert gains == [1.0] * 4 + [2.0] * 4 + [3.0] * 2
    # A from_sample already commanded takes effect at the next command.
    controller.set_pair(9.0, 0.0, from_sample=3)
    controller.push(10, 1.0)
    assert controller.command(10).gain == 9.0


def test_pair_with_enabled_flag() -> None:
    controller = make_controller(gain=10.0)
    controller.set_pair(10.0, 0.0, from_sample=2, enabled=False)
    controller.set_pair(20.0, 0.0, from_sample=4, enabled=True)
    us = []
    for k in range(6):
        controller.push(k, 1.0)
        command = controller.command(k)
        us.append((command.u, command.enabled))
    assert us == [(10.0, True)] * 2 + [(0.0, False)] * 2 + [(20.0, True)] * 2


@pytest.mark.parametrize(
    ('gain', 'delay', 'field'),
    [
        (math.nan, 0.01, 'gain'),
        (math.inf, 0.01, 'gain'),
        (1.0, -1e-3, 'delay'),
        (1.0, 0.03, 'delay'),  # > max_delay = 0.02
        (1.0, math.nan, 'delay'),
        (1.0, math.inf, 'delay'),
    ],
)
def test_rejected_pairs_change_nothing(gain: float, delay: float, field: str) -> None:
    controller = make_controller(gain=50.0, delay=1e-3)
    with pytest.raises(InvalidPairError, match=field) as info:
        controller.set_pair(gain, delay)
    assert isinstance(info.value, ValueError)
    if field == 'delay':
        assert 'max_delay = 0.02' in str(info.value)
    assert controller.pending == ()
    controller.push(0, 1.0)
    controller.push(1, 1.0)
    command = controller.command(1)
    assert (command.gain, command.delay) == (50.0, 1e-3)
    with pytest.raises(InvalidPairError, match='from_sample'):
        controller.set_pair(1.0, 0.0, from_sample=-1)
    with pytest.raises(InvalidPairError, match='delay'):
        make_controller(delay=1.0)


def test_saturation_counting_and_disable() -> None:
    controller = make_controller(gain=1000.0, max_force=2.5)
    values = [1e-3, 3e-3, -4e-3, 2e-3, -2.6e-3]  # u = 1, 3, -4, 2, -2.6
    commands = []
    for k, value in enumerate(values):
        controller.push(k, value)
        commands.append(controller.command(k))
    assert [c.u for c in commands] == pytest.approx([1.0, 2.5, -2.5, 2.0, -2.5])
    assert [c.saturated for c in commands] == [False, True, True, False, True]
    assert controller.saturation_count == 3
    controller.enabled = False
    controller.push(5, 1.0)
    command = controller.command(5)
    assert command.u == 0.0 and not command.enabled and not command.saturated
    assert controller.saturation_count == 3


def test_controller_look_ahead_and_order_errors() -> None:
    controller = make_controller(gain=1.0, delay=3e-3)
    for k in range(5):
        controller.push(k, x_a(k))
        controller.command(k)
    # Newest pushed is 4; a delay of 3 samples allows commanding up to sample 7.
    assert controller.command(7).u == pytest.approx(x_a(4))
    with pytest.raises(DelayBufferError, match='newest pushed is 4'):
        controller.command(8)
    with pytest.raises(SampleOrderError, match='after the command for sample 7'):
        controller.command(6)
    controller.reset()
    controller.push(0, 1.0)
    assert controller.command(0).u == 0.0  # x_a before the first sample is 0


def test_max_delay_fits_the_buffer() -> None:
    controller = make_controller(gain=1.0, delay=0.02)  # exactly max_delay: 20 samples
    for k in range(60):
        controller.push(k, x_a(k))
        assert controller.command(k).u == pytest.approx(expected_delayed(k, 20.0))
    controller = make_controller(gain=1.0, max_delay=0.0205, delay=0.0205)  # 20.5 samples
    for k in range(60):
        controller.push(k, x_a(k))
        assert controller.command(k).u == pytest.approx(expected_delayed(k, 20.5))


@given(
    delays=st.lists(st.floats(min_value=0.0, max_value=12.0), min_size=1, max_size=6),
    first=st.integers(min_value=0, max_value=5),
)
def test_batch_buffer_and_batch_command_match_the_single_buffer(
    delays: list[float], first: int
) -> None:
    s = len(delays)
    d = np.array(delays)
    rng = np.random.default_rng(len(delays))
    values = rng.normal(size=(40, s))
    singles = [DelayBuffer(14) for _ in range(s)]
    batch = BatchDelayBuffer(14, s)
    history = np.zeros((s, 40))
    gain = np.linspace(1.0, 2.0, s)
    for k in range(first, 40):
        batch.push(k, values[k])
        history[:, k] = values[k]
        for i, buffer in enumerate(singles):
            buffer.push(k, float(values[k, i]))
        expected = np.array([buffer.delayed(k, d[i]) for i, buffer in enumerate(singles)])
        np.testing.assert_array_equal(batch.delayed(k, d), expected)
        u = batch_command(history, np.arange(s), k, gain, d, np.ones(s, bool), 0.0)
        np.testing.assert_array_equal(u, gain * expected)


def test_batch_errors_and_uniform_delay() -> None:
    batch = BatchDelayBuffer(4, 2)
    with pytest.raises(DelayBufferError, match='no sample pushed'):
        batch.delayed(0, np.zeros(2))
    for k in range(6):
        batch.push(k, np.array([k, -k], dtype=float))
    np.testing.assert_array_equal(batch.delayed(5, 1.5), [3.5, -3.5])
    with pytest.raises(DelayBufferError, match='keeps only 4'):
        batch.delayed(5, np.array([0.0, 3.5]))
    with pytest.raises(DelayBufferError, match='newest pushed is 5'):
        batch.delayed(7, np.array([1.0, 3.0]))
    with pytest.raises(SampleOrderError):
        batch.push(7, np.zeros(2))
    with pytest.raises(ValueError, match=r'scenarios \[1\]'):
        batch.push(6, np.array([0.0, np.inf]))
    history = np.ones((2, 10))
    u = batch_command(history, np.arange(2), 3, np.array([5.0, 5.0]), np.array([0.0, 1.0]),
                      np.array([True, False]), np.array([2.0, 0.0]))
    np.testing.assert_array_equal(u, [2.0, 0.0])
    with pytest.raises(ValueError, match='delay_samples'):
        batch_command(history, np.arange(2), 3, np.ones(2), np.array([-1.0, 0.0]),
                      np.ones(2, bool), 0.0)


def test_controller_module_imports_without_ros(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, 'rclpy', None)
    monkeypatch.delitem(sys.modules, 'dr_controller.delay_law', raising=False)
    importlib.import_module('dr_controller.delay_law')


def test_ready_tells_how_far_ahead_commands_can_be_computed() -> None:
    # At 1 kHz a delay of 70.4 ms needs x_a up to k - 70: with samples 0..9 pushed,
    # the commands of samples up to 79 are known (interpolation reaches back one more).
    ctrl = DelayedFeedbackController(1000.0, 0.5, gain=300.0, delay=0.0704)
    assert not ctrl.ready(0)  # nothing pushed yet
    for k in range(10):
        ctrl.push(k, 1e-3 * k)
    assert ctrl.ready(79) and not ctrl.ready(80)
    # A queued pair with a shorter delay from sample 50 on limits the look-ahead.
    ctrl.set_pair(300.0, 0.0204, from_sample=50)
    assert ctrl.ready(49)  # before the switch: whole = 70
    assert not ctrl.ready(50)  # from the switch on: needs x_a of sample 30
    # Data-independent commands (g = 0) run ahead by the buffer length at most.
    passive = DelayedFeedbackController(1000.0, 0.5)
    passive.push(0, 0.0)
    assert passive.ready(500) and not passive.ready(501)
    # ready() agrees with command(): every ready sample can be commanded.
    for k in range(50):
        assert ctrl.ready(k)
        ctrl.command(k)
