"""The delayed-resonator feedback law u = g x_a(t - tau) (eq. 2), sampled.

Shared by the offline runners and the ``dr_controller`` node (no ROS imports).

The command for sample k uses the measured absorber displacement delayed by tau,
interpolated linearly between samples. With the delay in samples d = tau f_s
(f_s = sample_rate_hz), n = floor(d) and alpha = d - n,

    x_a(t_k - tau) ~ (1 - alpha) x_a[k - n] + alpha x_a[k - n - 1],
    u_k = g x_a(t_k - tau),

where samples before the first one pushed count as 0. :func:`split_delay`,
:func:`interpolate_delayed` and :func:`delayed_feedback` are the one place the law is
written; :class:`DelayBuffer` (one loop) and :class:`BatchDelayBuffer` (S loops, arrays of
shape (S,)) both call them.
"""

from __future__ import annotations

import itertools
import math
import numbers
from collections import deque
from typing import NamedTuple, TypeVar, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
Value = TypeVar('Value', float, FloatArray)


class DelayLawError(Exception):
    """Base of the errors of the controller law."""


class SampleOrderError(DelayLawError, ValueError):
    """Samples pushed or commanded out of order."""


class DelayBufferError(DelayLawError, LookupError):
    """A delayed value needs a sample that is not (or no longer) in the buffer."""


class InvalidPairError(DelayLawError, ValueError):
    """A (gain, delay) pair outside the allowed range; the pair in force is unchanged."""


def check_pair(gain: float, delay: float, max_delay: float) -> None:
    """Raise :class:`InvalidPairError` unless g is finite and 0 <= tau <= max_delay [s].

    The rule every user of the law applies to a new pair (the controller node, the
    offline runners), so that a pair one refuses the others refuse too.
    """
    if not (_is_real(gain) and math.isfinite(gain)):
        msg = f'gain must be a finite number of N/m (got {gain!r})'
        raise InvalidPairError(msg)
    if not (_is_real(delay) and 0.0 <= delay <= max_delay):
        msg = f'delay must be in [0, max_delay = {max_delay}] s (got {delay!r})'
        raise InvalidPairError(msg)


# -- the law --------------------------------------------------------------------------


@overload
def split_delay(delay_samples: float) -> tuple[int, float]: ...
@overload
def split_delay(delay_samples: FloatArray) -> tuple[NDArray[np.int64], FloatArray]: ...
def split_delay(delay_samples: float | FloatArray) -> tuple[object, object]:
    """Whole and fractional part of a delay in samples: d = n + alpha, 0 <= alpha < 1.

    Parameters
    ----------
    delay_samples : float or ndarray
        d = tau f_s [samples], >= 0.

    Returns
    -------
    (n, alpha) : int and float, or integer and float arrays
    """
    if isinstance(delay_samples, np.ndarray):
        whole = np.floor(delay_samples)
        return whole.astype(np.int64), delay_samples - whole
    whole_int = math.floor(delay_samples)
    return whole_int, delay_samples - whole_int


def interpolate_delayed(newer: Value, older: Value, alpha: Value | float) -> Value:
    """Linear interpolation ``(1 - alpha) newer + alpha older`` (x_a[k-n], x_a[k-n-1])."""
    return (1.0 - alpha) * newer + alpha * older


def delayed_feedback(gain: Value | float, x_a_delayed: Value) -> Value:
    """Compute the delayed-resonator force u = g x_a(t - tau) (eq. 2) [N].

    Parameters
    ----------
    gain : float or ndarray
        g [N/m].
    x_a_delayed : float or ndarray
        x_a(t - tau) [m].
    """
    return gain * x_a_delayed


@overload
def saturate(u: float, max_force: float) -> tuple[float, bool]: ...
@overload
def saturate(
    u: FloatArray, max_force: float | FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]: ...
def saturate(u: float | FloatArray, max_force: float | FloatArray) -> tuple[object, object]:
    """Clip a command to ``+-max_force``; ``max_force = 0`` means no limit.

    Parameters
    ----------
    u : float or ndarray
        Command [N].
    max_force : float or ndarray
        Limit [N], >= 0 (broadcasts with ``u`` for arrays).

    Returns
    -------
    (u_clipped, saturated) : float and bool, or arrays
        ``saturated`` is true where the command was clipped.
    """
    if isinstance(u, np.ndarray) or isinstance(max_force, np.ndarray):
        command = np.asarray(u, dtype=float)
        limit = np.asarray(max_force, dtype=float)
        if limit.ndim == 0 and limit == 0.0:
            return command, np.zeros(command.shape, dtype=bool)
        saturated = (limit > 0.0) & (np.abs(command) > limit)
        return np.where(saturated, np.copysign(limit, command), command), saturated
    if max_force > 0.0 and abs(u) > max_force:
        return math.copysign(max_force, u), True
    return u, False


# -- delay buffers --------------------------------------------------------------------


class DelayBuffer:
    """Ring buffer of the measured x_a of the last ``capacity`` samples.

    Samples are pushed in order (each exactly one after the previous one; the first
    push may be any sample >= 0). Samples before the first one pushed read as 0. The
    buffer keeps samples ``newest - capacity + 1 .. newest``; a delayed value that needs
    an older sample, or one not pushed yet, raises :class:`DelayBufferError`.

    Parameters
    ----------
    capacity : int
        Samples kept, >= 2. A delay of d samples needs ``capacity >= floor(d) + 2``
        when evaluated at the newest sample.
    """

    def __init__(self, capacity: int) -> None:
        if not isinstance(capacity, int) or capacity < 2:
            msg = f'capacity must be an int >= 2 (got {capacity!r})'
            raise ValueError(msg)
        self._capacity = capacity
        self.reset()

    def reset(self) -> None:
        """Forget every sample."""
        self._values = [0.0] * self._capacity
        self._first: int | None = None
        self._newest = -1

    @property
    def capacity(self) -> int:
        """Samples kept."""
        return self._capacity

    @property
    def first(self) -> int | None:
        """First sample pushed since the last reset (None if none)."""
        return self._first

    @property
    def newest(self) -> int | None:
        """Newest sample pushed (None if none)."""
        return None if self._first is None else self._newest

    def push(self, sample: int, x_a: float) -> None:
        """Store the measured x_a [m] of ``sample`` (exactly one after the newest).

        Raises
        ------
        SampleOrderError
            If ``sample`` is not the newest plus one (or negative for the first push).
        ValueError
            If ``x_a`` is not finite.
        """
        if self._first is None:
            if not sample >= 0:
                msg = f'sample must be >= 0 (got {sample})'
                raise SampleOrderError(msg)
            self._first = sample
        elif sample != self._newest + 1:
            msg = f'pushed sample {sample}, expected {self._newest + 1} (samples in order)'
            raise SampleOrderError(msg)
        if not math.isfinite(x_a):
            msg = f'x_a of sample {sample} must be finite (got {x_a!r})'
            raise ValueError(msg)
        self._values[sample % self._capacity] = x_a
        self._newest = sample

    def delayed(self, sample: int, delay_samples: float) -> float:
        """x_a(t_sample - tau) by linear interpolation, d = tau f_s samples [m].

        Parameters
        ----------
        sample : int
            Sample the delayed value is for (the newest pushed one, or later for a
            look-ahead as long as the samples needed are pushed).
        delay_samples : float
            d >= 0 [samples].

        Raises
        ------
        DelayBufferError
            If a needed sample is not pushed yet or is beyond the capacity.
        ValueError
            If ``delay_samples`` is negative or not finite.
        """
        if not (delay_samples >= 0.0 and math.isfinite(delay_samples)):
            msg = f'delay_samples must be finite and >= 0 (got {delay_samples!r})'
            raise ValueError(msg)
        whole, alpha = split_delay(float(delay_samples))
        return self.delayed_split(sample, whole, alpha)

    def delayed_split(self, sample: int, whole: int, alpha: float) -> float:
        """As :meth:`delayed` with d already split into ``whole + alpha``."""
        if self._first is None:
            msg = f'no sample pushed yet (delayed value for sample {sample} requested)'
            raise DelayBufferError(msg)
        newest = self._newest
        index = sample - whole
        if index > newest:
            msg = (
                f'x_a of sample {index} is needed for sample {sample} '
                f'(delay {whole + alpha} samples) but the newest pushed is {newest}'
            )
            raise DelayBufferError(msg)
        oldest_needed = index - 1 if alpha > 0.0 else index
        if oldest_needed <= newest - self._capacity:
            msg = (
                f'x_a of sample {oldest_needed} is needed for sample {sample} '
                f'(delay {whole + alpha} samples) but the buffer keeps only '
                f'{self._capacity} samples (back to {newest - self._capacity + 1})'
            )
            raise DelayBufferError(msg)
        values = self._values
        capacity = self._capacity
        older = values[(index - 1) % capacity] if alpha > 0.0 else 0.0
        return interpolate_delayed(values[index % capacity], older, alpha)


class BatchDelayBuffer:
    """:class:`DelayBuffer` for S loops at once (x_a and delays as arrays of shape (S,)).

    Parameters
    ----------
    capacity : int
        Samples kept, >= 2.
    n_scenarios : int
        S, >= 1.
    """

    def __init__(self, capacity: int, n_scenarios: int) -> None:
        if not isinstance(capacity, int) or capacity < 2:
            msg = f'capacity must be an int >= 2 (got {capacity!r})'
            raise ValueError(msg)
        if not n_scenarios >= 1:
            msg = f'n_scenarios must be >= 1 (got {n_scenarios!r})'
            raise ValueError(msg)
        self._capacity = capacity
        self._n = int(n_scenarios)
        self._columns = np.arange(self._n)
        self.reset()

    def reset(self) -> None:
        """Forget every sample."""
        self._values = np.zeros((self._capacity, self._n))
        self._first: int | None = None
        self._newest = -1

    @property
    def capacity(self) -> int:
        """Samples kept."""
        return self._capacity

    @property
    def newest(self) -> int | None:
        """Newest sample pushed (None if none)."""
        return None if self._first is None else self._newest

    def push(self, sample: int, x_a: ArrayLike) -> None:
        """Store the measured x_a [m], shape (S,), of ``sample`` (newest plus one)."""
        if self._first is None:
            if not sample >= 0:
                msg = f'sample must be >= 0 (got {sample})'
                raise SampleOrderError(msg)
            self._first = sample
        elif sample != self._newest + 1:
            msg = f'pushed sample {sample}, expected {self._newest + 1} (samples in order)'
            raise SampleOrderError(msg)
        row = self._values[sample % self._capacity]
        row[:] = x_a
        if not np.isfinite(row).all():
            bad = np.flatnonzero(~np.isfinite(row))
            row[:] = 0.0
            msg = f'x_a of sample {sample} must be finite (not in scenarios {bad.tolist()})'
            raise ValueError(msg)
        self._newest = sample

    def delayed(self, sample: int, delay_samples: ArrayLike) -> FloatArray:
        """x_a(t_sample - tau) per loop [m], shape (S,); d = tau f_s, shape (S,) or ()."""
        d = np.broadcast_to(np.asarray(delay_samples, dtype=float), (self._n,))
        if not (np.isfinite(d).all() and (d >= 0.0).all()):
            msg = f'delay_samples must be finite and >= 0 (got {d!r})'
            raise ValueError(msg)
        whole, alpha = split_delay(d)
        if whole.min() == whole.max():
            return self.delayed_split(sample, int(whole[0]), alpha)
        return self.delayed_split(sample, whole, alpha)

    def delayed_split(
        self, sample: int, whole: int | NDArray[np.int64], alpha: FloatArray
    ) -> FloatArray:
        """As :meth:`delayed` with d already split into ``whole + alpha``.

        ``whole`` is an integer array (S,), or one int when all loops share it (faster);
        ``alpha`` is an array (S,) in [0, 1).
        """
        if self._first is None:
            msg = f'no sample pushed yet (delayed value for sample {sample} requested)'
            raise DelayBufferError(msg)
        newest = self._newest
        capacity = self._capacity
        if isinstance(whole, (int, np.integer)):  # one delay split for all loops
            latest = sample - int(whole)
            oldest = latest - 1 if alpha.max() > 0.0 else latest
        else:
            index = sample - whole
            latest = int(index.max())
            oldest = int((index - (alpha > 0.0)).min())
        if latest > newest:
            msg = (
                f'x_a of sample {latest} is needed for sample {sample} '
                f'but the newest pushed is {newest}'
            )
            raise DelayBufferError(msg)
        if oldest <= newest - capacity:
            msg = (
                f'x_a of sample {oldest} is needed for sample {sample} but the buffer '
                f'keeps only {capacity} samples (back to {newest - capacity + 1})'
            )
            raise DelayBufferError(msg)
        if isinstance(whole, (int, np.integer)):
            newer = self._values[latest % capacity]
            older = self._values[(latest - 1) % capacity]
        else:
            flat = self._values.reshape(-1)
            row = index % capacity
            newer = flat[row * self._n + self._columns]
            older = flat[((row - 1) % capacity) * self._n + self._columns]
        return interpolate_delayed(newer, older, alpha)


def batch_command(
    x_a_history: FloatArray,
    rows: NDArray[np.intp],
    sample: int,
    gain: FloatArray,
    delay_samples: FloatArray,
    enabled: NDArray[np.bool_],
    max_force: float | FloatArray,
) -> FloatArray:
    """Commands u_k of S loops from their recorded x_a, vectorised (the batch runner's law).

    Same law as :class:`DelayedFeedbackController`: interpolation of x_a at t_k - tau,
    u = g x_a(t_k - tau), saturation, u = 0 where disabled.

    Parameters
    ----------
    x_a_history : ndarray, (S, n)
        Measured x_a [m]; column j is sample j (columns up to ``sample`` filled).
    rows : ndarray of int, (S,)
        Row of each loop in ``x_a_history`` (usually ``arange(S)``).
    sample : int
        k, the sample commanded.
    gain : ndarray, (S,)
        g [N/m].
    delay_samples : ndarray, (S,)
        d = tau f_s [samples], >= 0.
    enabled : ndarray of bool, (S,)
        False: u = 0.
    max_force : float or ndarray
        Command limit [N] (0 = none).

    Returns
    -------
    ndarray, (S,)
        u_k [N] (samples before 0 count as 0).

    Raises
    ------
    ValueError
        If a delay is negative or not finite, or a needed column is past ``sample``.
    """
    d = np.asarray(delay_samples, dtype=float)
    if not (np.isfinite(d).all() and (d >= 0.0).all()):
        msg = f'delay_samples must be finite and >= 0 (got {d!r})'
        raise ValueError(msg)
    if not sample < x_a_history.shape[1]:
        msg = f'x_a_history has {x_a_history.shape[1]} columns, sample {sample} is needed'
        raise DelayBufferError(msg)
    whole, alpha = split_delay(d)
    index = sample - whole
    newer = np.where(index >= 0, x_a_history[rows, np.maximum(index, 0)], 0.0)
    older = np.where(index >= 1, x_a_history[rows, np.maximum(index - 1, 0)], 0.0)
    u, _ = saturate(delayed_feedback(gain, interpolate_delayed(newer, older, alpha)), max_force)
    return np.where(enabled, u, 0.0)


# -- the controller -------------------------------------------------------------------


class Command(NamedTuple):
    """One actuator command (fields as in ``dr_interfaces/ActuationCommand``)."""

    sample: int  #: sample the command is for
    u: float  #: commanded force after saturation [N]
    gain: float  #: g in force [N/m]
    delay: float  #: tau in force [s]
    saturated: bool  #: u was clipped to max_force
    enabled: bool  #: false: u = 0 (passive absorber)


def _is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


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
