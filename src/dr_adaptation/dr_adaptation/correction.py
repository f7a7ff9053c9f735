"""The correction of the nominal absorber values from measured responses (Sec. 4).

Plain functions of measured windows and nominal values: the Fourier coefficients (22),
the recursive step (28) with the updates (18), the single-step baseline (11), and the
checks (30)-(32). The supervisor (:mod:`dr_adaptation.supervisor`) decides when to call
them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike


class StepResult(NamedTuple):
    """One correction of the nominal absorber totals (k^, c^)."""

    k_hat: float  #: k^(i+1) [N/m], eq. (18)
    c_hat: float  #: c^(i+1) [N s/m], eq. (18)
    dk: float  #: dk(i) [N/m]
    dc: float  #: dc(i) [N s/m]


def fourier_coefficient(signal: ArrayLike, sample_rate_hz: float, frequency_hz: float,
                        first_sample: int = 0) -> complex:
    """F{x}(w) = sum_n x[n] exp(-j w t_n), with t_n = (first_sample + n) / f_s (eq. 22).

    Parameters
    ----------
    signal : array_like
        x[n] [m], consecutive samples.
    sample_rate_hz : float
        f_s [Hz].
    frequency_hz : float
        The analysis frequency f^ [Hz] (w = 2 pi f^).
    first_sample : int
        Sample index of ``signal[0]``, so that coefficients of windows taken at different
        times share one time origin. The ratio (22) does not depend on it.
    """
    x = np.asarray(signal, dtype=float)
    n = np.arange(first_sample, first_sample + x.size)
    omega = 2.0 * math.pi * frequency_hz
    return complex(np.sum(x * np.exp(-1j * omega * (n / sample_rate_hz))))


def measured_transfer(x_a: ArrayLike, x_p: ArrayLike, sample_rate_hz: float,
                      frequency_hz: float) -> complex:
    """G^ = F{x_a}(w^) / F{x_p}(w^) (eq. 22); NaN (not an error) if F{x_p} is 0."""
    numerator = fourier_coefficient(x_a, sample_rate_hz, frequency_hz)
    denominator = fourier_coefficient(x_p, sample_rate_hz, frequency_hz)
    if denominator == 0:
        return complex(math.nan, math.nan)
    return numerator / denominator


def recursive_step(g_measured: complex, k_hat: float, c_hat: float,
                   coupling_stiffness: float, coupling_damping: float,
                   frequency_hz: float) -> StepResult:
    """Compute the main terms of the updating step (28) and the updates (18).

    dk = Re[(k^_a + j w^ c^_a) / G^],  dc = Im[(k^_a + j w^ c^_a) / G^] / w^.

    Parameters
    ----------
    g_measured : complex
        G^ from (22).
    k_hat, c_hat : float
        The nominal absorber totals in force, k^(i) [N/m] and c^(i) [N s/m].
    coupling_stiffness, coupling_damping : float
        The nominal coupling values k^_a [N/m], c^_a [N s/m] (fixed, never updated).
    frequency_hz : float
        f^ [Hz].

    Returns
    -------
    StepResult
        NaN fields when G^ is not a usable number (the step is then inoperable).
    """
    omega = 2.0 * math.pi * frequency_hz
    if g_measured == 0:
        return StepResult(math.nan, math.nan, math.nan, math.nan)
    ratio = complex(coupling_stiffness, omega * coupling_damping) / g_measured
    dk = ratio.real
    dc = ratio.imag / omega
    return StepResult(k_hat + dk, c_hat + dc, dk, dc)


def single_step(g_measured: complex, gain: float, delay: float, absorber_mass: float,
                ground_stiffness: float, ground_damping: float,
                frequency_hz: float) -> StepResult:
    """Identify k_a and c_a in one step as Hosek and Olgac do (11).

    k_a + j w c_a = G^ (g e^{-j w tau} + m^_a w^2 - k^_g - j w c^_g) / (G^ - 1), with the
    pair (g, tau) in force; the returned totals are k_a + k^_g and c_a + c^_g, and dk, dc
    are measured from the totals that the pair in force was tuned for (eqs. 8, 12).
    """
    omega = 2.0 * math.pi * frequency_hz
    if g_measured == 1:
        return StepResult(math.nan, math.nan, math.nan, math.nan)
    force = gain * complex(math.cos(omega * delay), -math.sin(omega * delay))
    coupling = g_measured * (
        force + absorber_mass * omega * omega - complex(ground_stiffness, omega * ground_damping)
    ) / (g_measured - 1.0)
    k_total = coupling.real + ground_stiffness
    c_total = coupling.imag / omega + ground_damping
    # The totals the pair in force realises at w (eq. 12): k - m w^2 = g cos, c w = -g sin.
    k_in_force = force.real + absorber_mass * omega * omega
    c_in_force = force.imag / omega
    return StepResult(k_total, c_total, k_total - k_in_force, c_total - c_in_force)


def rms(signal: ArrayLike) -> float:
    """Root mean square of a window [same unit as the signal]."""
    x = np.asarray(signal, dtype=float)
    return math.sqrt(float(np.dot(x, x)) / x.size) if x.size else math.nan


def _last_two_cycles(signal: ArrayLike, period_samples: float,
                     caller: str) -> tuple[np.ndarray, np.ndarray]:
    """Return the last ``ceil(period)`` samples and the same instants one period earlier.

    The cycle before is read with linear interpolation, so a non-integer period in
    samples does not show up as a difference between the two.
    """
    x = np.asarray(signal, dtype=float)
    length = int(math.ceil(period_samples))
    if not period_samples > 1 or x.size < 2 * length + 1:
        msg = (f'{caller} needs more than two periods of {period_samples:.3f} samples '
               f'(got {x.size} samples)')
        raise ValueError(msg)
    last = x[-length:]
    positions = np.arange(x.size - length, x.size) - period_samples
    before = np.interp(positions, np.arange(x.size), x)
    return last, before


def cycle_mismatch(signal: ArrayLike, period_samples: float) -> float:
    """Compute the steady-state measure of (30): RMSE(last cycle, cycle before) / their RMS.

    This is the paper's waveform measure. Sensor noise adds to it: white noise of RMS
    sigma on a residual of RMS r gives about sqrt(2) sigma / r by itself, see
    :func:`harmonic_cycle_mismatch` for a measure that is nearly blind to it.

    Parameters
    ----------
    signal : array_like
        At least ``2 * ceil(period_samples) + 1`` samples, the newest last.
    period_samples : float
        One nominal period in samples, f_s / f^.
    """
    last, before = _last_two_cycles(signal, period_samples, 'cycle_mismatch')
    scale = math.sqrt(0.5 * (np.mean(last * last) + np.mean(before * before)))
    if scale == 0:
        return 0.0  # a signal that is zero throughout is perfectly periodic
    return float(np.sqrt(np.mean((last - before) ** 2)) / scale)


def cycle_phasors(signal: ArrayLike, period_samples: float) -> tuple[complex, complex]:
    """Phasors X at f^ of the last cycle and of the cycle before (least squares).

    Each cycle is fitted with ``Re(X e^{j theta}) + offset``, theta = 2 pi n /
    period_samples over the samples of the last cycle (the same instants one period
    earlier for the cycle before), so X is the complex amplitude [unit of the signal]
    of the component at f^, and a constant sensor offset does not enter it. The phase
    origin is the first sample of the last cycle.
    """
    last, before = _last_two_cycles(signal, period_samples, 'cycle_phasors')
    theta = 2.0 * math.pi * np.arange(last.size) / period_samples
    basis = np.column_stack((np.cos(theta), np.sin(theta), np.ones(last.size)))
    coefficients = np.linalg.lstsq(basis, np.column_stack((last, before)), rcond=None)[0]
    # a cos + b sin = Re((a - j b) e^{j theta})
    x_last = complex(coefficients[0, 0], -coefficients[1, 0])
    x_before = complex(coefficients[0, 1], -coefficients[1, 1])
    return x_last, x_before


def harmonic_cycle_mismatch(signal: ArrayLike, period_samples: float) -> float:
    """(30) on the component at f^ only.

    |X_last - X_before| / sqrt((|X_last|^2 + |X_before|^2) / 2), with the phasors X of
    :func:`cycle_phasors`.

    For two cycles that are sinusoids at f^ this equals :func:`cycle_mismatch` (RMSE
    of the difference over the RMS of the two). It asks what (22) needs: that the
    Fourier coefficient at f^ no longer changes from cycle to cycle. Noise enters only
    through its component at f^: white noise of RMS sigma gives a mean of about
    sqrt(2 pi / L) sigma / A (L samples a cycle, A the amplitude), where the waveform
    measure reads about 2 sigma / A: 8 times less at 133 samples a cycle. Transients
    far from f^ are not seen, and do not bias (22) much either; transients near f^ (the
    rightmost roots of (5)) are.
    """
    x_last, x_before = cycle_phasors(signal, period_samples)
    scale = math.sqrt(0.5 * (abs(x_last) ** 2 + abs(x_before) ** 2))
    if scale == 0:
        return 0.0  # no component at f^ in either cycle: nothing that changes
    return abs(x_last - x_before) / scale
