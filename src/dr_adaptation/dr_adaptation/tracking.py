"""Frequency tracking: an online chirp estimate and an absorber model valid across w.

The paper's scheme tunes (8) at one frequency f^ with corrected totals k^, c^ that hold
at that frequency only (physics reference Appendix A). Tracking needs two things more:

**1. The excitation frequency and its rate, online.** :func:`estimate_chirp` fits the
newest window of a measured signal (x_a, which carries the excitation while x_p is
cancelled) with a linear chirp::

    x(t) ~ o + a cos(theta(t)) + b sin(theta(t)),  theta = 2 pi (f t + r t^2 / 2)  (T1)

(t from the window's centre) by nonlinear least squares over (o, a, b, f, r). The
frequency at the window's end, f + r T/2, and its standard error come from the fit's
covariance s^2 (J^T J)^-1. A constant frequency is the case r = 0; a ramp of the
excitation is fitted without bias; a step is seen once the window has passed it.

**2. The absorber at every frequency.** With the pair (g, tau) commanded, the absorber's
own equation (1) gives, whatever the primary::

    X_a / X_p = (k_a + j w c_a) / (D(w) - P(w)),
    D(w) = k - m_a w^2 + j w c,   P(w) = g~ e^{-j w tau~}                      (T2)

with the real totals k = k_a + k_g, c = c_a + c_g and the pair the actuator realises.
An actuator with a gain error s (g~ = s g) and an extra delay d (tau~ = tau + d)
realises P = s e^{-j w d} Z for the commanded phasor Z = g e^{-j w tau}, so x_p is
cancelled at w when the commanded phasor is::

    Z*(w) = e^{j w d} (K - M w^2 + j w C),   K = k/s, M = m_a/s, C = c/s           (T3)

Four real numbers describe it at every frequency. The paper's scheme assumes M = m^_a
and d = 0 and corrects K = k^ and C = c^ at one frequency; its tuning (8) is Z = k^ -
m^_a w^2 + j w c^. Every correction step (28) measures, at the window's frequency w_i,
a better value of Z*(w_i): Z_i = Z(w_i) + (dk + j w_i dc) (the recursive step is a
fixed-point iteration on (T2), so each step's point is closer to Z*(w_i) than the
phasor it was measured with). :class:`PhasorModel` fits (T3) to the latest point per
frequency band by weighted nonlinear least squares, with the nominal values as a prior
on M (m^_a) and d (0): with points at one frequency only it reproduces the paper's
correction exactly there, and points at other frequencies separate M from K and d from
C (Re Z* is linear in K - M w^2 for d = 0; the phase e^{j w d} grows with w).

Plain numerics (no ROS); frequencies in Hz.
"""

from __future__ import annotations

import cmath
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .frequency import FrequencyError, detect_frequency

FloatArray = NDArray[np.float64]

#: Fewest periods of the guessed frequency a chirp window must hold.
MIN_CYCLES = 2.0
#: Gauss-Newton iterations before the general solver takes over.
GAUSS_NEWTON_ITERATIONS = 8


class ChirpEstimate(NamedTuple):
    """The excitation frequency at the newest sample of a window, from the fit (T1)."""

    frequency_hz: float  #: f at the window's last sample [Hz]
    rate_hz_per_s: float  #: r = df/dt over the window [Hz/s]
    std_error_hz: float  #: standard error of ``frequency_hz`` [Hz]
    std_rate_hz_per_s: float  #: standard error of ``rate_hz_per_s`` [Hz/s]
    amplitude: float  #: sqrt(a^2 + b^2) [unit of the signal]
    #: RMS of what the chirp leaves, less a slow change of its amplitude, over
    #: ``amplitude``: the share of the window that is not one chirp (a second tone, a
    #: free response, a step); the amplitude of a forced response may drift.
    residual: float


def _chirp(parameters: FloatArray, t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Model (T1) and its Jacobian over (o, a, b, f, r)."""
    _, a, b, frequency, rate = parameters
    theta = 2.0 * math.pi * (frequency * t + 0.5 * rate * t * t)
    cos, sin = np.cos(theta), np.sin(theta)
    model: FloatArray = parameters[0] + a * cos + b * sin
    d_theta = 2.0 * math.pi * (b * cos - a * sin)  # d model / d theta
    jacobian: FloatArray = np.column_stack(
        [np.ones_like(t), cos, sin, d_theta * t, d_theta * 0.5 * t * t])
    return model, jacobian


def _gauss_newton(x: FloatArray, t: FloatArray, start: FloatArray) -> FloatArray | None:
    """Minimise |x - (T1)| by Gauss-Newton from ``start``; None if it does not settle.

    From a start within a fraction of a bin (the previous estimate) it settles in two or
    three iterations, several times cheaper than a general solver.
    """
    duration = float(t[-1] - t[0])
    parameters = start.copy()
    for _ in range(GAUSS_NEWTON_ITERATIONS):
        model, jacobian = _chirp(parameters, t)
        step = np.linalg.lstsq(jacobian, x - model, rcond=None)[0]
        parameters = parameters + step
        if not np.all(np.isfinite(parameters)):
            return None
        # Settled: the phase the frequency and rate steps move is far below a microradian.
        if abs(step[3]) * duration + abs(step[4]) * duration * duration < 1e-9:
            return parameters
    return None


def estimate_chirp(signal: ArrayLike, sample_rate_hz: float,
                   guess_hz: float | None = None,
                   guess_rate_hz_per_s: float = 0.0) -> ChirpEstimate:
    """Fit a linear chirp (T1) to a window; return f at its last sample and its rate.

    Parameters
    ----------
    signal : array_like
        x[n], uniformly spaced, the newest last; at least two periods of the frequency.
    sample_rate_hz : float
        f_s [Hz], > 0.
    guess_hz : float, optional
        A starting frequency within about one FFT bin (f_s / n) of the truth, e.g. the
        previous estimate; by default the window's own spectral peak
        (:func:`dr_adaptation.frequency.detect_frequency`).
    guess_rate_hz_per_s : float
        A starting rate [Hz/s] (the previous estimate); ``guess_hz`` is then read as the
        frequency at the window's last sample.

    Returns
    -------
    ChirpEstimate

    Raises
    ------
    FrequencyError
        For a signal :func:`detect_frequency` rejects (too short, flat, not finite), a
        window of fewer than two periods, or a fit that does not converge.
    """
    x = np.asarray(signal, dtype=float)
    if guess_hz is None or not (math.isfinite(guess_hz) and guess_hz > 0):
        guess_hz = detect_frequency(x, sample_rate_hz).frequency_hz
    elif x.ndim != 1 or x.size < 8 or not np.all(np.isfinite(x)):
        detect_frequency(x, sample_rate_hz)  # raises the error that names the problem
    n = x.size
    cycles = guess_hz * n / sample_rate_hz
    if cycles < MIN_CYCLES:
        msg = (f'chirp window of {n} samples holds {cycles:.2f} periods of {guess_hz:.6g} Hz; '
               f'need at least {MIN_CYCLES:g}')
        raise FrequencyError(msg)
    t: FloatArray = (np.arange(n, dtype=np.float64) - 0.5 * (n - 1)) / sample_rate_hz
    rate_guess = float(guess_rate_hz_per_s) if math.isfinite(guess_rate_hz_per_s) else 0.0
    centre_guess = guess_hz - rate_guess * float(t[-1])  # the fit's f is at the centre
    theta = 2.0 * math.pi * (centre_guess * t + 0.5 * rate_guess * t * t)
    basis = np.column_stack([np.ones(n), np.cos(theta), np.sin(theta)])
    linear, *_ = np.linalg.lstsq(basis, x, rcond=None)
    start = np.array([*linear, centre_guess, rate_guess])
    solution = _gauss_newton(x, t, start)
    status = 'Gauss-Newton'
    if solution is None:  # a poor start: the general solver
        spread = max(float(np.max(np.abs(x - x.mean()))), 1e-300)
        duration = n / sample_rate_hz
        scale = np.array([spread, spread, spread, 1.0 / duration, 1.0 / duration**2])
        import scipy.optimize  # where it is used: see detect_frequency

        fit = scipy.optimize.least_squares(
            lambda p: _chirp(p, t)[0] - x, start, jac=lambda p: _chirp(p, t)[1], method='lm',
            x_scale=scale, xtol=1e-12, ftol=1e-12, gtol=1e-12)
        solution = fit.x if fit.success else None
        status = f'status {fit.status}'
    frequency = float(solution[3]) if solution is not None else math.nan
    rate = float(solution[4]) if solution is not None else math.nan
    amplitude = (math.hypot(float(solution[1]), float(solution[2]))
                 if solution is not None else math.nan)
    if not (solution is not None and np.all(np.isfinite(solution)) and amplitude > 0
            and abs(frequency - centre_guess) <= 2.0 * sample_rate_hz / n):
        msg = (f'chirp fit did not converge near {guess_hz:.6g} Hz '
               f'(got {frequency:.6g} Hz, {status})')
        raise FrequencyError(msg)
    fitted, jacobian = _chirp(solution, t)
    residual_variance = float(np.sum((x - fitted) ** 2)) / max(n - 5, 1)  # RSS / (n - 5)
    _, singular, vt = np.linalg.svd(jacobian, full_matrices=False)
    if not singular[-1] > singular[0] * 1e-14:
        msg = f'chirp fit near {guess_hz:.6g} Hz is singular (no signal at that frequency?)'
        raise FrequencyError(msg)
    covariance = (vt.T / singular**2) @ vt * residual_variance
    # The amplitude of x_a changes along a ramp; its slow change (terms t^i cos, t^i sin,
    # i = 1, 2, which a frequency fit cannot include: t sin is d/df of cos) is not
    # what the residual should count.
    end = float(t[-1])  # the newest sample, from the window's centre [s]
    theta = 2.0 * math.pi * (frequency * t + 0.5 * rate * t * t)
    tau = t / max(end, 1e-300)
    drift = np.column_stack([tau * np.cos(theta), tau * np.sin(theta),
                             tau * tau * np.cos(theta), tau * tau * np.sin(theta)])
    left = x - fitted
    left = left - drift @ np.linalg.lstsq(drift, left, rcond=None)[0]
    var_end = covariance[3, 3] + end * end * covariance[4, 4] + 2.0 * end * covariance[3, 4]
    return ChirpEstimate(frequency + rate * end, rate, math.sqrt(max(float(var_end), 0.0)),
                         math.sqrt(max(float(covariance[4, 4]), 0.0)), amplitude,
                         math.sqrt(float(np.mean(left * left))) / amplitude)


class PhasorPoint(NamedTuple):
    """One measured value of the cancelling phasor Z*(w_i) (T3)."""

    frequency_hz: float  #: f_i [Hz]
    phasor: complex  #: Z_i [N/m]
    std: float  #: its standard uncertainty [N/m] (real and imaginary parts each)


class PhasorModel(NamedTuple):
    """The cancelling commanded phasor Z*(w) = e^{j w d} (K - M w^2 + j w C) (T3).

    Immutable: :meth:`with_point` returns the refitted model.
    """

    stiffness: float  #: K [N/m]
    mass: float  #: M [kg]
    damping: float  #: C [N s/m]
    delay: float  #: d [s], the actuator's extra delay as the data show it
    prior_mass: float  #: m^_a [kg], the prior of M
    mass_std: float  #: prior standard deviation of M [kg]
    delay_std: float  #: prior standard deviation of d [s]
    band: float  #: relative width of a frequency band: one point kept per band
    points: tuple[PhasorPoint, ...] = ()

    @classmethod
    def nominal(cls, stiffness: float, mass: float, damping: float, *, mass_std: float,
                delay_std: float, band: float) -> PhasorModel:
        """Return the paper's model before any correction: K = k^, M = m^_a, C = c^, d = 0."""
        return cls(stiffness, mass, damping, 0.0, mass, mass_std, delay_std, band)

    def phasor(self, frequency_hz: float) -> complex:
        """Z*(w) (T3) [N/m]."""
        omega = 2.0 * math.pi * frequency_hz
        return cmath.exp(1j * omega * self.delay) * complex(
            self.stiffness - self.mass * omega * omega, omega * self.damping)

    def equivalent_totals(self, frequency_hz: float, absorber_mass: float) -> tuple[float, float]:
        """(k^, c^) for which (8) with ``absorber_mass`` gives Z*(w) at this frequency."""
        omega = 2.0 * math.pi * frequency_hz
        z = self.phasor(frequency_hz)
        return z.real + absorber_mass * omega * omega, z.imag / omega

    def with_point(self, point: PhasorPoint) -> PhasorModel:
        """Add ``point`` (replacing the one in its band) and refit (T3)."""
        kept = tuple(p for p in self.points
                     if abs(p.frequency_hz - point.frequency_hz) > self.band * point.frequency_hz)
        return self._replace(points=(*kept, point))._fitted()

    def _fitted(self) -> PhasorModel:
        points = self.points
        omega = 2.0 * math.pi * np.array([p.frequency_hz for p in points])
        measured = np.array([p.phasor for p in points])
        weight = 1.0 / np.array([p.std for p in points])

        def residuals(theta: FloatArray) -> FloatArray:
            stiffness, mass, damping, delay = theta
            model = np.exp(1j * omega * delay) * (stiffness - mass * omega**2
                                                  + 1j * omega * damping)
            error = (model - measured) * weight
            return np.concatenate([error.real, error.imag,
                                   [(mass - self.prior_mass) / self.mass_std,
                                    delay / self.delay_std]])

        start = np.array([self.stiffness, self.mass, self.damping, self.delay])
        scale = np.array([max(abs(self.stiffness), 1.0), self.mass_std,
                          max(abs(self.damping), 1e-3), self.delay_std])
        import scipy.optimize  # where it is used: see detect_frequency

        fit = scipy.optimize.least_squares(residuals, start, x_scale=scale, method='lm',
                                           xtol=1e-14, ftol=1e-14, gtol=1e-14)
        stiffness, mass, damping, delay = (float(v) for v in fit.x)
        return self._replace(stiffness=stiffness, mass=mass, damping=damping, delay=delay)
