"""The delayed-resonator feedback law u = g x_a(t - tau) (eq. 2), sampled: one place.

The command for sample k uses the measured absorber displacement delayed by tau,
interpolated linearly between samples. With the delay in samples d = tau f_s
(f_s = sample_rate_hz), n = floor(d) and alpha = d - n,

    x_a(t_k - tau) ~ (1 - alpha) x_a[k - n] + alpha x_a[k - n - 1],
    u_k = g x_a(t_k - tau),

where samples before the first one pushed count as 0. :func:`split_delay`,
:func:`interpolate_delayed` and :func:`delayed_feedback` are the one place the law is
written; the buffers (:mod:`.delay_buffer`), the batch law (:mod:`.batch_law`) and the
controller (:mod:`.feedback_controller`) all call them. Also here: :func:`saturate`,
:func:`check_pair` (the rule for a new pair) and the errors of the law. No ROS imports.
"""

from __future__ import annotations

import math
import numbers
from typing import TypeVar, overload

import numpy as np
from numpy.typing import NDArray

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


def _is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)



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
