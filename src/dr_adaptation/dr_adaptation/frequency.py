"""Detection of the excitation frequency w^ from a measured response (Sec. 3, 4.6).

The nominal frequency f^ enters the tuning (8) and the Fourier coefficients (22). When it
is not given, it is detected from a window of a steady-state response (x_p or x_a), which
is dominated by the excitation frequency:

1. initial guess: the peak of the Hann-windowed, zero-padded FFT, interpolated by a
   parabola through the log magnitudes of the three bins around it (for a Hann window
   the main lobe is close to a Gaussian, so the log-parabola is nearly exact);
2. refinement: a nonlinear least-squares fit of x[n] ~ offset + a cos(2 pi f t_n)
   + b sin(2 pi f t_n) over (offset, a, b, f), whose covariance s^2 (J^T J)^{-1} gives
   the standard error of f (s^2 = RSS / (n - 4)). For white noise of standard deviation
   sigma on a sinusoid of amplitude A this is the Cramer-Rao bound
   sqrt(24) sigma f_s / (2 pi A sqrt(n (n^2 - 1))) (Kay 1993, Sec. 3.11).

The standard error is statistical only: another tone in the window biases the fit of
the dominant one (a tone of 0.3 of the amplitude, 3 to 80 bins away, by about 1e-3 to
1e-2 Hz over 2 s at 1 kHz), which the noise-like residual only partly shows.

Plain numerics (no ROS); frequencies in Hz.
"""

from __future__ import annotations

import math
from enum import StrEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: Fewest samples accepted.
MIN_SAMPLES = 8
#: Fewest periods of the detected frequency a window must hold.
MIN_CYCLES = 2.0
#: The FFT is zero-padded to at least this many times the window length.
ZERO_PADDING = 8


class FrequencyError(ValueError):
    """A signal from which no frequency can be detected, or a bad argument."""


class FrequencyMethod(StrEnum):
    """Which estimator produced a :class:`FrequencyEstimate`."""

    SINE_FIT = 'sine_fit'  #: least-squares sine fit started from the FFT peak
    FFT_PEAK = 'fft_peak'  #: the interpolated FFT peak alone (the fit did not converge)


class FrequencyEstimate(NamedTuple):
    """A detected frequency with its uncertainty."""

    frequency_hz: float  #: f^ [Hz]
    #: Standard error of f^ [Hz]: from the fit's covariance; for FFT_PEAK the bin
    #: spacing f_s / n, a conservative bound rather than a statistical error.
    std_error_hz: float
    amplitude: float  #: amplitude of the fitted sinusoid [unit of the signal]
    method: FrequencyMethod


def _samples(signal: ArrayLike) -> FloatArray:
    """Return the signal as a finite 1-D float array of at least MIN_SAMPLES samples."""
    try:
        x = np.asarray(signal, dtype=float)
    except (TypeError, ValueError) as err:
        msg = f'signal must be a 1-D sequence of numbers (got {type(signal).__name__})'
        raise FrequencyError(msg) from err
    if x.ndim != 1:
        msg = f'signal must be 1-D (got shape {x.shape})'
        raise FrequencyError(msg)
    if x.size < MIN_SAMPLES:
        msg = f'signal must have at least {MIN_SAMPLES} samples (got {x.size})'
        raise FrequencyError(msg)
    finite = np.isfinite(x)
    if not np.all(finite):
        first = int(np.flatnonzero(~finite)[0])
        msg = (f'signal must be finite (sample {first} is {x[first]}, '
               f'{int(np.count_nonzero(~finite))} non-finite samples)')
        raise FrequencyError(msg)
    return x


def _fft_peak(x: FloatArray, sample_rate_hz: float) -> tuple[float, float]:
    """Interpolated Hann-window FFT peak: (frequency [Hz], amplitude)."""
    n = x.size
    window = np.hanning(n + 2)[1:-1]  # no zero end points, so short windows keep n samples
    n_fft = 1 << max(ZERO_PADDING * n - 1, 1).bit_length()
    magnitude = np.abs(np.fft.rfft((x - x.mean()) * window, n_fft))
    # Skip the bins below one cycle per window, where the removed mean still leaks.
    first = max(1, int(math.ceil(n_fft / n)))
    if first >= magnitude.size - 1:
        msg = f'signal of {n} samples is too short for a spectral peak'
        raise FrequencyError(msg)
    peak = first + int(np.argmax(magnitude[first:-1]))
    shift = 0.0
    left, centre, right = np.log(np.maximum(magnitude[peak - 1:peak + 2], 1e-300))
    curvature = left - 2.0 * centre + right
    if curvature < 0.0:  # a maximum: the parabola's vertex, within half a bin
        shift = float(np.clip(0.5 * (left - right) / curvature, -0.5, 0.5))
    frequency = (peak + shift) * sample_rate_hz / n_fft
    amplitude = 2.0 * float(magnitude[peak]) / float(window.sum())
    return frequency, amplitude


def _sine(parameters: FloatArray, t: FloatArray) -> FloatArray:
    """Evaluate the model offset + a cos(2 pi f t) + b sin(2 pi f t)."""
    offset, a, b, frequency = parameters
    phase = 2.0 * math.pi * frequency * t
    model: FloatArray = offset + a * np.cos(phase) + b * np.sin(phase)
    return model


def _jacobian(parameters: FloatArray, t: FloatArray) -> FloatArray:
    """Return the Jacobian d model / d (offset, a, b, f), (n, 4)."""
    _, a, b, frequency = parameters
    phase = 2.0 * math.pi * frequency * t
    cos, sin = np.cos(phase), np.sin(phase)
    jacobian: FloatArray = np.column_stack([np.ones_like(t), cos, sin,
                                            2.0 * math.pi * t * (b * cos - a * sin)])
    return jacobian


def detect_frequency(signal: ArrayLike, sample_rate_hz: float) -> FrequencyEstimate:
    """Detect the dominant frequency of a sampled, nearly sinusoidal signal.

    Parameters
    ----------
    signal : array_like
        x[n], at least 8 uniformly spaced samples [any unit], holding at least two
        periods of the dominant frequency. A constant offset is allowed.
    sample_rate_hz : float
        f_s [Hz], finite and > 0.

    Returns
    -------
    FrequencyEstimate
        The frequency [Hz], its standard error [Hz], the amplitude and the method.

    Raises
    ------
    FrequencyError
        For fewer than 8 samples, NaN or infinite samples, a flat signal, a window with
        fewer than two periods of the detected frequency, or a bad sample rate.
    """
    try:
        rate = float(sample_rate_hz)
    except (TypeError, ValueError) as err:
        msg = f'sample_rate_hz must be a finite number > 0 [Hz] (got {sample_rate_hz!r})'
        raise FrequencyError(msg) from err
    if not (rate > 0.0 and math.isfinite(rate)):
        msg = f'sample_rate_hz must be a finite number > 0 [Hz] (got {rate})'
        raise FrequencyError(msg)
    x = _samples(signal)
    n = x.size
    spread = float(np.max(np.abs(x - x.mean())))
    if not spread > 8.0 * np.finfo(float).eps * float(np.max(np.abs(x))):
        msg = f'signal is flat (all {n} samples equal {x[0]}): no frequency to detect'
        raise FrequencyError(msg)
    guess, guess_amplitude = _fft_peak(x, rate)
    bin_hz = rate / n

    # Linear least squares at the guessed frequency starts the nonlinear fit; time is
    # centred on the window so that f and the phase are nearly uncorrelated.
    t: FloatArray = (np.arange(n, dtype=np.float64) - 0.5 * (n - 1)) / rate
    phase = 2.0 * math.pi * guess * t
    basis = np.column_stack([np.ones(n), np.cos(phase), np.sin(phase)])
    linear, *_ = np.linalg.lstsq(basis, x, rcond=None)
    start = np.array([*linear, guess])
    scale = np.array([spread, spread, spread, bin_hz])  # typical sizes of the parameters
    # Imported where it is used: its import (~0.4 s) was most of the supervisor node's
    # start-up, and a supervisor with a given f^ and no tracking never calls it (the
    # node imports it before its run when its configuration will: supervisor_node).
    import scipy.optimize

    fit = scipy.optimize.least_squares(
        lambda p: _sine(p, t) - x, start, jac=lambda p: _jacobian(p, t), method='lm',
        x_scale=scale, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    frequency = float(fit.x[3])
    usable = (fit.success and np.all(np.isfinite(fit.x)) and abs(frequency - guess) <= bin_hz
              and 0.0 < frequency < 0.5 * rate)
    if usable:
        residual_variance = 2.0 * float(fit.cost) / (n - 4)  # s^2 = RSS / (n - 4)
        _, singular, vt = np.linalg.svd(_jacobian(fit.x, t), full_matrices=False)
        if singular[-1] > singular[0] * 1e-12:
            covariance = (vt.T / singular**2) @ vt * residual_variance
            std_error = math.sqrt(max(float(covariance[3, 3]), 0.0))
            estimate = FrequencyEstimate(frequency, std_error, math.hypot(fit.x[1], fit.x[2]),
                                         FrequencyMethod.SINE_FIT)
        else:
            usable = False
    if not usable:
        estimate = FrequencyEstimate(guess, bin_hz, guess_amplitude, FrequencyMethod.FFT_PEAK)
    cycles = estimate.frequency_hz * n / rate
    if not cycles >= MIN_CYCLES:
        msg = (f'signal window is too short: {n} samples at {rate} Hz hold {cycles:.2f} '
               f'periods of the detected {estimate.frequency_hz:.6g} Hz; need at least '
               f'{MIN_CYCLES:g}')
        raise FrequencyError(msg)
    return estimate
