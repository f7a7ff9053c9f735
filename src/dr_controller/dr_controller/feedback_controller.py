"""The sampled delayed-resonator controller: :class:`DelayedFeedbackController`.

u_k = g x_a(t_k - tau) (eq. 2) with the pair in force at sample k, then saturation;
pairs queued for a sample switch at that sample boundary. Shared by the offline runners
and the ``dr_controller`` node (no ROS imports).
"""

from __future__ import annotations

import itertools
import math
import numbers
from collections import deque
from typing import NamedTuple

from .delay_buffer import DelayBuffer
from .feedback_law import (
    InvalidPairError,
    SampleOrderError,
    check_pair,
    delayed_feedback,
    saturate,
    split_delay,
)


class Command(NamedTuple):
    """One actuator command (fields as in ``dr_interfaces/ActuationCommand``)."""

    sample: int  #: sample the command is for
    u: float  #: commanded force after saturation [N]
    gain: float  #: g in force [N/m]
    delay: float  #: tau in force [s]
    saturated: bool  #: u was clipped to max_force
    enabled: bool  #: false: u = 0 (passive absorber)


#: ``tuple.__new__(Command, values)``: the record at half the constructor's cost.
_new = tuple.__new__


class _PendingPair(NamedTuple):
    from_sample: int  # -1: at the next command
    order: int
    gain: float
    delay: float
    enabled: bool | None  # None: unchanged


class _PairInForce(NamedTuple):
    """The pair the commands use, with tau f_s split; replaced whole, never changed."""

    gain: float
    delay: float
    whole: int  # floor(tau f_s)
    alpha: float  # tau f_s - whole
    enabled: bool


class DelayedFeedbackController:
    """Sampled delayed-resonator controller: u_k = g x_a(t_k - tau), then saturation.

    Parameters
    ----------
    sample_rate_hz : float
        f_s [Hz], > 0.
    max_delay : float
        Largest delay accepted [s], > 0; sizes the buffer (floor(max_delay f_s) + 2).
    max_force : float, optional
        Command limit [N], >= 0 (0 = no limit).
    gain, delay : float, optional
        Pair in force at start: g [N/m] (finite, any sign), tau [s] in [0, max_delay].
    enabled : bool, optional
        Disabled controllers command u = 0.

    Threads: one thread computes the commands (:meth:`push`, :meth:`command`,
    :meth:`ready`, :meth:`reset`), e.g. a rig's receive thread; :meth:`set_pair` may be
    called from another one (a node's parameter callback) without a lock on the
    commanding side: a queued pair goes through a ``collections.deque`` (whose append
    and popleft are atomic), and the pair in force is one immutable record replaced by
    reference, so a reader always sees a gain, delay and enable that belong together.
    """

    def __init__(
        self,
        sample_rate_hz: float,
        max_delay: float,
        max_force: float = 0.0,
        *,
        gain: float = 0.0,
        delay: float = 0.0,
        enabled: bool = True,
    ) -> None:
        if not (sample_rate_hz > 0.0 and math.isfinite(sample_rate_hz)):
            msg = f'sample_rate_hz must be finite and > 0 Hz (got {sample_rate_hz!r})'
            raise ValueError(msg)
        if not (max_delay > 0.0 and math.isfinite(max_delay)):
            msg = f'max_delay must be finite and > 0 s (got {max_delay!r})'
            raise ValueError(msg)
        if not (max_force >= 0.0 and math.isfinite(max_force)):
            msg = f'max_force must be finite and >= 0 N (got {max_force!r})'
            raise ValueError(msg)
        self._rate = float(sample_rate_hz)
        self._max_delay = float(max_delay)
        self._max_force = float(max_force)
        self._buffer = DelayBuffer(math.floor(self._max_delay * self._rate) + 2)
        check_pair(gain, delay, self._max_delay)
        self._pair = self._in_force(float(gain), float(delay), bool(enabled))
        #: Queued by set_pair (any thread), taken by the commanding thread.
        self._inbox: deque[_PendingPair] = deque()
        self._pending: list[_PendingPair] = []  # the commanding thread's own
        self._order = itertools.count()
        self._last_command: int | None = None
        self._saturations = 0

    def _in_force(self, gain: float, delay: float, enabled: bool) -> _PairInForce:
        whole, alpha = split_delay(delay * self._rate)
        return _PairInForce(gain, delay, whole, alpha, enabled)

    def _take_queued(self) -> list[_PendingPair]:
        """Move the pairs queued by :meth:`set_pair` to the commanding side, in order."""
        pending, inbox = self._pending, self._inbox
        if inbox:
            while inbox:
                pending.append(inbox.popleft())
            pending.sort()
        return pending

    def set_pair(
        self,
        gain: float,
        delay: float,
        from_sample: int | None = None,
        enabled: bool | None = None,
    ) -> None:
        """Queue the pair (g [N/m], tau [s]) for the commands from ``from_sample`` on.

        Both values (and ``enabled`` if given; None keeps it) switch together at the
        first command for a sample >= ``from_sample`` (None: the next command computed;
        a sample already commanded also means the next command). Several queued pairs
        take effect in order of ``from_sample`` (then in the order queued).

        Raises
        ------
        InvalidPairError
            If gain is not finite, delay is outside [0, max_delay] or not finite, or
            from_sample is negative; nothing is changed or queued then.
        """
        check_pair(gain, delay, self._max_delay)
        if from_sample is not None and not (
            isinstance(from_sample, numbers.Integral) and from_sample >= 0
        ):
            msg = f'from_sample must be None or an int >= 0 (got {from_sample!r})'
            raise InvalidPairError(msg)
        start = -1 if from_sample is None else int(from_sample)
        flag = None if enabled is None else bool(enabled)
        self._inbox.append(_PendingPair(start, next(self._order), float(gain), float(delay),
                                        flag))

    def push(self, sample: int, x_a: float) -> None:
        """Store the measured x_a [m] of ``sample`` (see :meth:`DelayBuffer.push`)."""
        self._buffer.push(sample, x_a)

    def ready(self, sample: int) -> bool:
        """Whether :meth:`command` for ``sample`` can be computed now (look-ahead).

        The command for sample k needs x_a only up to k - floor(tau f_s) for the pair in
        force at k (the queued pairs included), so a loop that waits for commands can
        have them well before the plant reaches k. A command that does not depend on
        the data (g = 0 or disabled) may run ahead by up to the buffer's length,
        floor(max_delay f_s) samples.
        """
        newest = self._buffer.newest
        if newest is None:
            return False
        pair_in_force = self._pair
        whole, gain, enabled = pair_in_force.whole, pair_in_force.gain, pair_in_force.enabled
        for pair in self._take_queued():
            if pair.from_sample > sample:
                break
            whole, gain = split_delay(pair.delay * self._rate)[0], pair.gain
            if pair.enabled is not None:
                enabled = pair.enabled
        if not enabled or gain == 0:
            whole = self._buffer.capacity - 2
        return sample - whole <= newest

    def command(self, sample: int) -> Command:
        """Command for ``sample`` with the pair in force at that sample.

        Samples must be commanded in increasing order.

        Raises
        ------
        SampleOrderError
            If ``sample`` is not after the last commanded sample.
        DelayBufferError
            If x_a of a needed sample is not pushed yet (or beyond the buffer).
        """
        last = self._last_command
        if last is not None and sample <= last:
            msg = f'command for sample {sample} after the command for sample {last}'
            raise SampleOrderError(msg)
        pending = self._pending if not self._inbox else self._take_queued()
        pair = self._pair
        if pending and pending[0].from_sample <= sample:
            while pending and pending[0].from_sample <= sample:
                queued = pending.pop(0)
                pair = self._in_force(queued.gain, queued.delay,
                                      pair.enabled if queued.enabled is None else queued.enabled)
            self._pair = pair
        gain = pair.gain
        if pair.enabled and gain != 0.0:  # else u = 0, whatever the data
            x_delayed = self._buffer.delayed_split(sample, pair.whole, pair.alpha)
            u, saturated = saturate(delayed_feedback(gain, x_delayed), self._max_force)
            if saturated:
                self._saturations += 1
        else:
            u, saturated = 0.0, False
        self._last_command = sample
        return _new(Command, (sample, u, gain, pair.delay, saturated, pair.enabled))

    def reset(self) -> None:
        """Forget the samples, the last command, queued pairs and the saturation count.

        The pair in force and ``enabled`` are kept.
        """
        self._buffer.reset()
        self._inbox.clear()
        self._pending.clear()
        self._last_command = None
        self._saturations = 0

    @property
    def gain(self) -> float:
        """Gain g in force [N/m]."""
        return self._pair.gain

    @property
    def delay(self) -> float:
        """Delay tau in force [s]."""
        return self._pair.delay

    @property
    def pair(self) -> tuple[float, float, bool]:
        """(g [N/m], tau [s], enabled) in force, read at once (consistent from any thread)."""
        pair = self._pair
        return pair.gain, pair.delay, pair.enabled

    @property
    def pending(self) -> tuple[tuple[int | None, float, float, bool | None], ...]:
        """Queued (from_sample or None, gain, delay, enabled or None), in order of effect."""
        queued = sorted([*self._pending, *tuple(self._inbox)])
        return tuple(
            (None if p.from_sample < 0 else p.from_sample, p.gain, p.delay, p.enabled)
            for p in queued
        )

    @property
    def enabled(self) -> bool:
        """False: u = 0 (from the next command on when changed)."""
        return self._pair.enabled

    @enabled.setter
    def enabled(self, value: bool) -> None:
        self._pair = self._pair._replace(enabled=bool(value))

    @property
    def saturation_count(self) -> int:
        """Commands clipped to max_force since the start (or the last reset)."""
        return self._saturations

    @property
    def sample_rate_hz(self) -> float:
        """f_s [Hz]."""
        return self._rate

    @property
    def max_delay(self) -> float:
        """Largest delay accepted [s]."""
        return self._max_delay

    @property
    def max_force(self) -> float:
        """Command limit [N] (0 = none)."""
        return self._max_force

    @property
    def delay_buffer(self) -> DelayBuffer:
        """The buffer of measured x_a."""
        return self._buffer
