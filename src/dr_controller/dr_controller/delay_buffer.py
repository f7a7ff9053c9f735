"""Buffers of the measured x_a, indexed by sample: one loop, or S loops as arrays.

:class:`DelayBuffer` (one loop) and :class:`BatchDelayBuffer` (S loops, arrays of shape
(S,)) read x_a(t_k - tau) with the interpolation of :mod:`.feedback_law`. No ROS imports.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .feedback_law import (
    DelayBufferError,
    FloatArray,
    SampleOrderError,
    interpolate_delayed,
    split_delay,
)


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
