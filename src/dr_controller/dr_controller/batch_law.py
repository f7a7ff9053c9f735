"""The law for S loops at once from their recorded x_a (the batch runner's law).

No ROS imports.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .feedback_law import (
    DelayBufferError,
    FloatArray,
    delayed_feedback,
    interpolate_delayed,
    saturate,
    split_delay,
)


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
