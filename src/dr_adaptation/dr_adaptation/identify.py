"""Identification of the plant of (1) from a passive frequency sweep (paper Fig. 6).

The method (docs/identification.md has the equations):

1. **Phase.** The instantaneous phase phi(t) of the excitation is taken from the force
   samples (the angle of their analytic signal, smoothed by a polynomial in t), so a
   bag of a rig needs no sweep law: w(t) = phi'(t), alpha(t) = phi''(t).
2. **Frequency response.** The record is cut into windows of L samples. In each window
   x_p, x_a and f are fitted by least squares with ``Re((X + X' s) e^{i phi}) + offset``
   (s the time from the window's centre); the
   ratios H_p = X_p / F and H_a = X_a / F are the measured frequency responses at the
   window's frequency, and the residual of each fit gives their standard error.
3. **Model.** The closed-form frequency response of (1), G(w) = Z(w)^-1 b_f with
   Z(w) = K + i w C - w^2 M, corrected to first order for the sweep (a window of a
   linear sweep sees H(w) - (i alpha / 2) H''(w) + (alpha L)^2 / 24 H''(w)).
4. **Fit.** Weighted nonlinear least squares (scipy.optimize.least_squares) of the model
   to the measured H_p, H_a over every window, from a start given by the equation-error
   solution (the equations of (1) are linear in the parameters); standard errors from
   the Jacobian at the solution, scaled by the reduced chi-square.

Plain numpy/scipy: no ROS.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from dr_plant_sim.config import AbsorberConfig, ChainConfig, PlantSimConfig, PrimaryConfig
from dr_plant_sim.plant import second_order_model, state_space
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

#: The eight values of (1), in the order of the parameter vector, by scenario name.
BASE_NAMES = ('primary.mass', 'primary.stiffness', 'primary.damping', 'absorber.mass',
              'absorber.stiffness', 'absorber.damping', 'absorber.ground_stiffness',
              'absorber.ground_damping')
#: The chain's lists (Appendix B), by scenario name.
CHAIN_NAMES = ('primary.chain.masses', 'primary.chain.stiffnesses', 'primary.chain.dampings')

#: Largest dimensionless sweep rate eta = 2 pi |rho| / sigma^2 of the quasi-steady fit
#: (sigma: decay rate of the least damped mode): the frequency moves by at most 20 % of
#: the half-power half-width sigma within one time constant 1/sigma. On the default
#: plant eta = 0.16 identifies every value within 1.4 %, eta = 0.53 misses c_g by 70 %
#: (docs/identification.md).
MAX_SWEEP_ETA = 0.2

#: Cycles of the lowest swept frequency in a window (the default window length).
WINDOW_CYCLES = 4.0


class IdentificationError(ValueError):
    """The record cannot be identified (no force, not a sweep, too short, ...)."""


# --------------------------------------------------------------------------- names
def parameter_names(n_chain: int) -> list[str]:
    """Flat names of the parameter vector: the eight of (1), then ``chain.masses[i]`` ..."""
    names = list(BASE_NAMES)
    for list_name in CHAIN_NAMES:
        names += [f'{list_name}[{i}]' for i in range(n_chain)]
    return names


def vector_from_plant(primary: PrimaryConfig, absorber: AbsorberConfig) -> FloatArray:
    """Return the parameter vector of a plant (order of :func:`parameter_names`)."""
    chain = primary.chain
    return np.array([primary.mass, primary.stiffness, primary.damping, absorber.mass,
                     absorber.stiffness, absorber.damping, absorber.ground_stiffness,
                     absorber.ground_damping, *chain.masses, *chain.stiffnesses,
                     *chain.dampings], dtype=float)


def plant_from_vector(theta: ArrayLike) -> tuple[PrimaryConfig, AbsorberConfig]:
    """Return the plant of a parameter vector (inverse of :func:`vector_from_plant`)."""
    t = [float(v) for v in np.asarray(theta, dtype=float)]
    n = (len(t) - 8) // 3
    chain = ChainConfig(masses=tuple(t[8:8 + n]), stiffnesses=tuple(t[8 + n:8 + 2 * n]),
                        dampings=tuple(t[8 + 2 * n:8 + 3 * n]))
    primary = PrimaryConfig(mass=t[0], stiffness=t[1], damping=t[2], chain=chain)
    absorber = AbsorberConfig(mass=t[3], stiffness=t[4], damping=t[5], ground_stiffness=t[6],
                              ground_damping=t[7])
    return primary, absorber


def keyed(vector: ArrayLike, n_chain: int) -> dict[str, Any]:
    """Values by scenario name; the chain's as lists (``primary.chain.masses: [...]``)."""
    v = [float(x) for x in np.asarray(vector, dtype=float)]
    result: dict[str, Any] = dict(zip(BASE_NAMES, v[:8], strict=True))
    for i, list_name in enumerate(CHAIN_NAMES):
        result[list_name] = v[8 + i * n_chain:8 + (i + 1) * n_chain]
    return result


def vector_from_keyed(values: Mapping[str, Any]) -> FloatArray:
    """Return the parameter vector of a :func:`keyed` mapping."""
    chain = [list(values.get(name, [])) for name in CHAIN_NAMES]
    return np.array([float(values[name]) for name in BASE_NAMES]
                    + [float(x) for part in chain for x in part])


# --------------------------------------------------------------------------- the model
class ModelBasis(NamedTuple):
    """M, C, K of (1) as linear functions of the parameter vector: M = sum theta_j M_j."""

    mass: FloatArray  #: (p, n, n)
    damping: FloatArray  #: (p, n, n)
    stiffness: FloatArray  #: (p, n, n)
    excitation_input: FloatArray  #: b_f, (n,)


def model_basis(n_chain: int) -> ModelBasis:
    """Every parameter's pattern in M, C and K (the plant model of :mod:`dr_plant_sim.plant`).

    (1) is linear in its parameters, so the pattern of parameter j is the difference of
    the matrices at theta = 1 + e_j and theta = 1.
    """
    p = 8 + 3 * n_chain
    ones = np.ones(p)
    base = second_order_model(*plant_from_vector(ones))
    patterns = []
    for j in range(p):
        theta = ones.copy()
        theta[j] += 1.0
        model = second_order_model(*plant_from_vector(theta))
        patterns.append((model.mass - base.mass, model.damping - base.damping,
                         model.stiffness - base.stiffness))
    mass, damping, stiffness = (np.array([pat[i] for pat in patterns]) for i in range(3))
    return ModelBasis(mass, damping, stiffness, base.excitation_input.copy())


class ModelResponse(NamedTuple):
    """Closed-form responses of x_p and x_a to f at each w (per newton) and their w-derivatives."""

    h_p: ComplexArray  #: H_p(w) [m/N]
    h_a: ComplexArray  #: H_a(w) [m/N]
    h_p2: ComplexArray  #: d^2 H_p / dw^2 [m s^2/N]
    h_a2: ComplexArray  #: d^2 H_a / dw^2 [m s^2/N]
    h_p4: ComplexArray  #: d^4 H_p / dw^4 [m s^4/N]
    h_a4: ComplexArray  #: d^4 H_a / dw^4 [m s^4/N]


def frequency_response(basis: ModelBasis, theta: ArrayLike, omega: ArrayLike) -> ModelResponse:
    """G(w) = Z(w)^-1 b_f, Z = K + i w C - w^2 M (1), and its 2nd and 4th w-derivatives.

    Differentiating Z G = b_f (Z' = i C - 2 w M, Z'' = -2 M, Z''' = 0)::

        G'    = -Z^-1 Z' G
        G''   = -Z^-1 (Z'' G + 2 Z' G')
        G'''  = -Z^-1 (3 Z'' G' + 3 Z' G'')
        G'''' = -Z^-1 (6 Z'' G'' + 4 Z' G''')
    """
    t = np.asarray(theta, dtype=float)
    w = np.asarray(omega, dtype=float)[:, None, None]
    m = np.tensordot(t, basis.mass, axes=1)
    c = np.tensordot(t, basis.damping, axes=1)
    k = np.tensordot(t, basis.stiffness, axes=1)
    z = k + 1j * w * c - w * w * m
    z1 = 1j * c - 2.0 * w * m
    z2 = np.broadcast_to(-2.0 * m, z.shape)
    b = np.broadcast_to(basis.excitation_input.astype(complex), (z.shape[0], z.shape[1]))
    g = np.linalg.solve(z, b[..., None])
    g1 = -np.linalg.solve(z, z1 @ g)
    g2 = -np.linalg.solve(z, z2 @ g + 2.0 * (z1 @ g1))
    g3 = -np.linalg.solve(z, 3.0 * (z2 @ g1) + 3.0 * (z1 @ g2))
    g4 = -np.linalg.solve(z, 6.0 * (z2 @ g2) + 4.0 * (z1 @ g3))
    return ModelResponse(g[:, 0, 0], g[:, 1, 0], g2[:, 0, 0], g2[:, 1, 0], g4[:, 0, 0],
                         g4[:, 1, 0])


def swept_response(basis: ModelBasis, theta: ArrayLike, omega: ArrayLike, alpha: ArrayLike,
                   window: float) -> tuple[ComplexArray, ComplexArray]:
    """H_p, H_a as a window of length ``window`` [s] of a sweep at w, w' = alpha sees them.

    The response to e^{i phi(t)}, phi(t - s) = phi(t) - w s + alpha s^2 / 2, is
    e^{i phi(t)} int h(s) e^{-i w s} e^{i alpha s^2 / 2} ds, which the expansion of
    e^{i alpha s^2 / 2} makes H - (i alpha / 2) H'' - (alpha^2 / 8) H'''' + O(alpha^3);
    the window's average over the frequencies it spans adds (alpha L)^2 / 24 H''.
    """
    r = frequency_response(basis, theta, omega)
    a = np.asarray(alpha, dtype=float)
    second = -0.5j * a + (a * window) ** 2 / 24.0
    fourth = -0.125 * a * a
    return (r.h_p + second * r.h_p2 + fourth * r.h_p4,
            r.h_a + second * r.h_a2 + fourth * r.h_a4)


# --------------------------------------------------------------------------- estimation
class SweepResponse(NamedTuple):
    """The measured frequency responses of a sweep, one entry per window."""

    time: FloatArray  #: window centres [s]
    omega: FloatArray  #: w at the centre [rad/s]
    alpha: FloatArray  #: dw/dt at the centre [rad/s^2]
    force: ComplexArray  #: F, complex amplitude of f [N]
    x_p: ComplexArray  #: X_p, complex amplitude of x_p [m]
    x_a: ComplexArray  #: X_a [m]
    std_p: FloatArray  #: standard error of Re and of Im of H_p = X_p / F [m/N]
    std_a: FloatArray  #: standard error of Re and of Im of H_a [m/N]
    window: float  #: L [s]

    @property
    def h_p(self) -> ComplexArray:
        """H_p = X_p / F [m/N]."""
        return self.x_p / self.force

    @property
    def h_a(self) -> ComplexArray:
        """H_a = X_a / F [m/N]."""
        return self.x_a / self.force

    @property
    def frequency_hz(self) -> FloatArray:
        """Return w / 2 pi [Hz]."""
        return self.omega / (2.0 * math.pi)

    def select(self, keep: NDArray[np.bool_]) -> SweepResponse:
        """Return the windows where ``keep`` is true."""
        fields = {name: getattr(self, name)[keep] for name in self._fields[:-1]}
        return SweepResponse(**fields, window=self.window)


class Phase(NamedTuple):
    """The excitation's instantaneous phase, smoothed: phi(t_k), w(t_k), alpha(t_k)."""

    phi: FloatArray  #: [rad]
    omega: FloatArray  #: [rad/s]
    alpha: FloatArray  #: [rad/s^2]
    misfit: float  #: RMS of the raw phase about the polynomial [rad]


def excitation_phase(force: FloatArray, sample_rate_hz: float, degree: int = 3) -> Phase:
    """Instantaneous phase of the force: angle of its analytic signal, fitted in t.

    The polynomial (degree 2 is exact for a linear sweep) leaves out the first and last
    2 % of the record, where the analytic signal has edge effects.

    Raises
    ------
    IdentificationError
        If the force is not finite everywhere, is constant, or is not a smooth sweep.
    """
    from scipy.signal import hilbert

    f = np.asarray(force, dtype=float)
    if not np.isfinite(f).all():
        bad = int(np.flatnonzero(~np.isfinite(f))[0])
        msg = (f'the excitation force is not known (NaN or inf from sample {bad}): a rig '
               'without a force sensor needs a force signal named with --force')
        raise IdentificationError(msg)
    centred = f - f.mean()
    if not np.any(centred):
        msg = 'the excitation force is constant: there is no sweep to identify from'
        raise IdentificationError(msg)
    raw = np.unwrap(np.angle(hilbert(centred)))
    n = f.size
    t = np.arange(n) / sample_rate_hz
    edge = max(1, n // 50)
    inner = slice(edge, n - edge)
    poly = np.polynomial.Polynomial.fit(t[inner], raw[inner], degree)
    misfit = float(np.sqrt(np.mean((raw[inner] - poly(t[inner])) ** 2)))
    if misfit > 0.5:
        msg = (f'the excitation is not a smooth sweep (its phase departs from a degree-'
               f'{degree} polynomial in t by {misfit:.2g} rad RMS)')
        raise IdentificationError(msg)
    d1 = poly.deriv()
    return Phase(poly(t), d1(t), d1.deriv()(t), misfit)


def estimate_response(x_p: ArrayLike, x_a: ArrayLike, force: ArrayLike, sample_rate_hz: float,
                      window: float | None = None) -> SweepResponse:
    """Measured H_p, H_a of a sweep by least-squares demodulation in windows.

    Parameters
    ----------
    x_p, x_a, force : array_like
        The measured displacements [m] and the excitation force [N] at t_k = k / f_s.
    window : float, optional
        Window length L [s]; default ``WINDOW_CYCLES`` cycles of the lowest frequency.
    """
    xp, xa, f = (np.asarray(v, dtype=float) for v in (x_p, x_a, force))
    if not xp.size == xa.size == f.size:
        msg = f'x_p, x_a and the force differ in length ({xp.size}, {xa.size}, {f.size})'
        raise IdentificationError(msg)
    for name, x in (('x_p', xp), ('x_a', xa)):
        if not np.isfinite(x).all():
            msg = f'{name} is not finite at sample {int(np.flatnonzero(~np.isfinite(x))[0])}'
            raise IdentificationError(msg)
    phase = excitation_phase(f, sample_rate_hz)
    lowest = float(np.min(np.abs(phase.omega))) / (2.0 * math.pi)
    if window is None:
        if not lowest > 0:
            msg = 'the sweep passes through 0 Hz: give the window length'
            raise IdentificationError(msg)
        window = WINDOW_CYCLES / lowest
    length = int(round(window * sample_rate_hz))
    count = xp.size // length
    if length < 16 or count < 8:
        msg = (f'too few samples: {xp.size} samples make {count} windows of {length} '
               '(at least 8 windows of 16 samples are needed)')
        raise IdentificationError(msg)
    used = count * length

    def blocks(v: FloatArray) -> FloatArray:
        return v[:used].reshape(count, length)

    phi = blocks(phase.phi)
    # cos, sin, and their slopes across the window (the envelope changes within it: left
    # in the residual it would pass for noise), and an offset.
    ramp = np.broadcast_to(np.linspace(-1.0, 1.0, length), phi.shape)
    cos, sin = np.cos(phi), np.sin(phi)
    basis = np.stack([cos, sin, ramp * cos, ramp * sin, np.ones_like(phi)], axis=-1)
    normal = np.einsum('wli,wlj->wij', basis, basis)
    data = np.stack([blocks(xp), blocks(xa), blocks(f)], axis=-1)  # (W, L, 3 channels)
    coef = np.linalg.solve(normal, np.einsum('wli,wlc->wic', basis, data))
    residual = data - np.einsum('wli,wic->wlc', basis, coef)
    variance = np.einsum('wlc,wlc->wc', residual, residual) / (length - basis.shape[-1])
    inverse = np.linalg.inv(normal)
    # x = a cos(phi) + b sin(phi) = Re((a - i b) e^{i phi}): X = a - i b.
    amplitude = coef[:, 0, :] - 1j * coef[:, 1, :]
    component = 0.5 * (inverse[:, 0, 0] + inverse[:, 1, 1])  # var of a and b per sigma^2
    force_amp = amplitude[:, 2]
    if np.any(np.abs(force_amp) == 0):
        msg = 'the force amplitude is zero in some window'
        raise IdentificationError(msg)
    std = np.sqrt(variance[:, :2] * component[:, None]) / np.abs(force_amp)[:, None]
    centre = np.arange(count) * length + 0.5 * (length - 1)
    index = np.arange(count) * length + length // 2
    return SweepResponse(
        time=np.asarray(centre / sample_rate_hz, dtype=float),
        omega=blocks(phase.omega).mean(axis=1),
        alpha=phase.alpha[index],
        force=force_amp, x_p=amplitude[:, 0], x_a=amplitude[:, 1],
        std_p=std[:, 0], std_a=std[:, 1], window=length / sample_rate_hz)


# --------------------------------------------------------------------------- the fit
class Identification(NamedTuple):
    """The fitted parameters of (1) with their standard errors."""

    names: list[str]  #: flat names (:func:`parameter_names`)
    values: FloatArray  #: the parameter vector
    std: FloatArray  #: standard errors
    covariance: FloatArray  #: (p, p)
    reduced_chi2: float  #: weighted residual sum of squares / (m - p)
    response: SweepResponse  #: the windows fitted
    start: FloatArray  #: where the fit started
    n_chain: int
    nfev: int  #: model evaluations of the fit

    @property
    def plant(self) -> tuple[PrimaryConfig, AbsorberConfig]:
        """The identified plant."""
        return plant_from_vector(self.values)


def equation_error_start(response: SweepResponse) -> FloatArray:
    """Solve (1), written at each w and linear in the eight values of a 2DOF plant.

    With H_p, H_a the responses to a unit force (u = 0)::

        absorber: -w^2 m_a H_a + (k_a + i w c_a)(H_a - H_p) + (k_g + i w c_g) H_a = 0
        primary:  -w^2 m_p H_p + (k_p + i w c_p) H_p + (k_a + i w c_a)(H_p - H_a) = 1

    solved by least squares (each equation weighted by 1 / |H_p|, the unit of its
    residual). Exact for noise-free responses of a 2DOF plant (and no sweep correction).
    """
    w = response.omega
    hp, ha = response.h_p, response.h_a
    zero = np.zeros_like(hp)
    iw = 1j * w
    d = hp - ha
    # columns: m_p, k_p, c_p, m_a, k_a, c_a, k_g, c_g
    absorber = np.stack([zero, zero, zero, -w * w * ha, -d, -iw * d, ha, iw * ha], axis=1)
    primary = np.stack([-w * w * hp, hp, iw * hp, zero, d, iw * d, zero, zero], axis=1)
    rows = np.concatenate([absorber, primary]) / np.abs(np.concatenate([hp, hp]))[:, None]
    rhs = np.concatenate([np.zeros_like(hp), np.ones_like(hp)]) / np.abs(
        np.concatenate([hp, hp]))
    matrix = np.concatenate([rows.real, rows.imag])
    target = np.concatenate([rhs.real, rhs.imag])
    scale = np.linalg.norm(matrix, axis=0)
    scale[scale == 0] = 1.0
    solution: FloatArray = np.linalg.lstsq(matrix / scale, target, rcond=None)[0] / scale
    return solution


def _residuals(basis: ModelBasis, theta: FloatArray, response: SweepResponse) -> FloatArray:
    hp, ha = swept_response(basis, theta, response.omega, response.alpha, response.window)
    rp = (response.h_p - hp) / response.std_p
    ra = (response.h_a - ha) / response.std_a
    return np.concatenate([rp.real, rp.imag, ra.real, ra.imag])


def fit_plant(response: SweepResponse, n_chain: int = 0,
              start: ArrayLike | None = None) -> Identification:
    """Fit the parameters of (1) to the measured responses by weighted least squares.

    Parameters
    ----------
    response : SweepResponse
        The measured windows (:func:`estimate_response`), start transient left out.
    n_chain : int
        Extra primary masses (Appendix B) of the model.
    start : array_like, optional
        Starting vector. Default: the equation-error solution (2DOF); an MDOF model
        needs a start for the chain (e.g. the scenario's nominal values), whose first
        eight entries are then replaced by the equation-error solution.
    """
    from scipy.optimize import least_squares

    p = 8 + 3 * n_chain
    if response.omega.size * 4 <= p:
        msg = f'{response.omega.size} windows cannot determine {p} parameters'
        raise IdentificationError(msg)
    if start is None and n_chain:
        msg = ("an MDOF model needs starting values for its chain (the scenario's "
               'adaptation_supervisor.nominal.primary.chain)')
        raise IdentificationError(msg)
    guess = equation_error_start(response)
    x0 = np.asarray(start, dtype=float).copy() if start is not None else guess.copy()
    if x0.size != p:
        msg = f'the start has {x0.size} values, the model {p}'
        raise IdentificationError(msg)
    basis = model_basis(n_chain)
    if start is None:
        x0[:8] = guess
    # Keep the start physical: a noisy equation-error value may come out <= 0.
    floor = 1e-9 * np.maximum(np.abs(x0), 1.0)
    if start is not None and n_chain == 0:
        # Use the better of the given start and the equation-error solution.
        candidates = [x0, np.maximum(guess, floor)]
        x0 = min(candidates, key=lambda x: float(np.sum(_residuals(basis, x, response) ** 2)))
    x0 = np.maximum(x0, floor)
    scale = np.abs(x0)
    lower = np.zeros(p)
    lower[[0, 3]] = 1e-9 * scale[[0, 3]]  # masses positive
    lower[8:8 + n_chain] = 1e-9 * scale[8:8 + n_chain]
    x0 = np.maximum(x0, lower * 2)
    result = least_squares(lambda x: _residuals(basis, x, response), x0, x_scale=scale,
                           bounds=(lower, np.full(p, np.inf)), method='trf', xtol=1e-12,
                           ftol=1e-12, gtol=1e-12, max_nfev=200 * p)
    m = result.fun.size
    chi2 = float(result.fun @ result.fun) / max(1, m - p)
    # The weights are estimated per window; a chi-square below 1 does not shrink the errors.
    scale_errors = max(chi2, 1.0)
    jac = result.jac
    covariance = np.linalg.pinv(jac.T @ jac) * scale_errors
    std = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    return Identification(parameter_names(n_chain), result.x, std, covariance, chi2, response,
                          x0, n_chain, int(result.nfev))


# --------------------------------------------------------------------------- checks
def slowest_decay(primary: PrimaryConfig, absorber: AbsorberConfig) -> float:
    """Return sigma [1/s], the decay rate of the least damped mode of the passive plant (1)."""
    a = state_space(second_order_model(primary, absorber)).a
    return float(-np.max(np.linalg.eigvals(a).real))


def passive_modes_hz(primary: PrimaryConfig, absorber: AbsorberConfig) -> FloatArray:
    """Damped natural frequencies of the passive plant [Hz], ascending."""
    a = state_space(second_order_model(primary, absorber)).a
    roots = np.linalg.eigvals(a)
    return np.sort(roots.imag[roots.imag > 0]) / (2.0 * math.pi)


class RateCheck(NamedTuple):
    """The sweep rate against the plant's settling."""

    rate_hz_per_s: float  #: |rho| of the record (mean)
    eta: float  #: 2 pi |rho| / sigma^2
    sigma: float  #: slowest decay of the plant [1/s]
    settling_time: float  #: 1/sigma ln(1/0.02) [s] (29)
    max_rate_hz_per_s: float  #: the fastest rate with eta <= MAX_SWEEP_ETA
    ok: bool

    def warning(self, band_hz: float) -> str:
        """Return the warning of a too-fast sweep ('' when it is slow enough)."""
        if self.ok:
            return ''
        return (f'the sweep is too fast for a quasi-steady fit: {self.rate_hz_per_s:.3g} Hz/s '
                f"against the plant's settling time {self.settling_time:.3g} s (slowest decay "
                f'{self.sigma:.3g} 1/s); a rate of at most {self.max_rate_hz_per_s:.3g} Hz/s '
                f'would do (over {band_hz:.3g} Hz: a sweep of '
                f'{band_hz / self.max_rate_hz_per_s:.0f} s); the values may be biased')


def check_sweep_rate(rate_hz_per_s: float, primary: PrimaryConfig,
                     absorber: AbsorberConfig, max_eta: float = MAX_SWEEP_ETA) -> RateCheck:
    """Check the sweep rate against the plant's settling (eta = 2 pi |rho| / sigma^2).

    Within one time constant 1/sigma of the least damped mode the frequency moves by
    2 pi |rho| / sigma [rad/s]; eta compares that with the half-power half-width sigma.
    The first-order sweep correction of :func:`swept_response` leaves a bias of order
    eta^2; eta <= ``max_eta`` keeps it below the accuracy targets.
    """
    sigma = slowest_decay(primary, absorber)
    rate = abs(float(rate_hz_per_s))
    eta = 2.0 * math.pi * rate / sigma ** 2 if sigma > 0 else math.inf
    max_rate = max_eta * sigma ** 2 / (2.0 * math.pi) if sigma > 0 else 0.0
    settling = math.log(1.0 / 0.02) / sigma if sigma > 0 else math.inf
    return RateCheck(rate, eta, sigma, settling, max_rate, eta <= max_eta)


def band_residuals(ident: Identification, bands: int = 8) -> list[dict[str, float]]:
    """Fit residual per frequency band: RMS of the weighted residual and relative misfit."""
    r = ident.response
    basis = model_basis(ident.n_chain)
    hp, ha = swept_response(basis, ident.values, r.omega, r.alpha, r.window)
    f = r.frequency_hz
    edges = np.linspace(f.min(), f.max(), bands + 1)
    result = []
    for i in range(bands):
        inside = (f >= edges[i]) & ((f < edges[i + 1]) if i < bands - 1 else (f <= edges[i + 1]))
        if not inside.any():
            continue
        wp = np.abs(r.h_p[inside] - hp[inside]) / r.std_p[inside]
        wa = np.abs(r.h_a[inside] - ha[inside]) / r.std_a[inside]
        result.append({
            'from_hz': float(edges[i]), 'to_hz': float(edges[i + 1]),
            'windows': int(inside.sum()),
            # |complex residual| / std: sqrt(2) on average for a fit down to the noise.
            'weighted_rms_x_p': float(np.sqrt(np.mean(wp ** 2) / 2.0)),
            'weighted_rms_x_a': float(np.sqrt(np.mean(wa ** 2) / 2.0)),
            'relative_rms_x_p': float(np.sqrt(np.mean(
                np.abs(r.h_p[inside] - hp[inside]) ** 2 / np.abs(hp[inside]) ** 2))),
            'relative_rms_x_a': float(np.sqrt(np.mean(
                np.abs(r.h_a[inside] - ha[inside]) ** 2 / np.abs(ha[inside]) ** 2))),
        })
    return result


# --------------------------------------------------------------------------- pipeline
def settle_skip(primary: PrimaryConfig, absorber: AbsorberConfig) -> float:
    """Time [s] the start transient of the plant takes to fall to 1e-3 (ln 1000 / sigma)."""
    sigma = slowest_decay(primary, absorber)
    return math.log(1000.0) / sigma if sigma > 0 else math.inf


def identify(x_p: ArrayLike, x_a: ArrayLike, force: ArrayLike, sample_rate_hz: float,
             n_chain: int = 0, start: ArrayLike | None = None, window: float | None = None,
             skip: float | None = None) -> Identification:
    """Measured responses, then the fit, in two passes (the start transient left out).

    ``skip`` [s]: the windows before it are left out; default: the settling of the start
    transient (:func:`settle_skip`) of the first pass's plant (which leaves out the
    first 10 % of the record).
    """
    response = estimate_response(x_p, x_a, force, sample_rate_hz, window)
    duration = np.asarray(x_p).size / sample_rate_hz
    first_skip = 0.1 * duration if skip is None else skip
    ident = fit_plant(response.select(response.time - 0.5 * response.window >= first_skip),
                      n_chain, start)
    if skip is None:
        try:
            later = settle_skip(*ident.plant)
        except (ValueError, np.linalg.LinAlgError):
            later = first_skip
        keep = response.time - 0.5 * response.window >= min(later, 0.5 * duration)
        ident = fit_plant(response.select(keep), n_chain, ident.values)
    return ident


def simulate_passive(plant: PlantSimConfig) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Measured x_p, x_a [m] and the excitation [N] of a scenario's plant with u = 0."""
    from dr_plant_sim.sampled import SampledPlant

    sim = SampledPlant(plant)
    n = sim.n_samples
    x_p, x_a, force = np.empty(n), np.empty(n), np.empty(n)
    read, write = sim.read, sim.write
    for k in range(n):
        m = read()
        x_p[k], x_a[k], force[k] = m.x_p, m.x_a, m.excitation
        write(0.0)
    return x_p, x_a, force


def nominal_overrides(values: Mapping[str, Any]) -> list[str]:
    """``adaptation_supervisor.nominal.*=value`` items of identified values (for --set)."""
    prefix = 'adaptation_supervisor.nominal.'
    items = {
        'absorber_mass': values['absorber.mass'],
        'absorber_stiffness': values['absorber.stiffness'],
        'absorber_damping': values['absorber.damping'],
        'ground_stiffness': values['absorber.ground_stiffness'],
        'ground_damping': values['absorber.ground_damping'],
        'primary.mass': values['primary.mass'],
        'primary.stiffness': values['primary.stiffness'],
        'primary.damping': values['primary.damping'],
        'primary.chain.masses': list(values.get('primary.chain.masses', [])),
        'primary.chain.stiffnesses': list(values.get('primary.chain.stiffnesses', [])),
        'primary.chain.dampings': list(values.get('primary.chain.dampings', [])),
    }
    return [f'{prefix}{name}={_yaml_value(value)}' for name, value in items.items()]


def _yaml_value(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(repr(float(v)) for v in value) + ']'
    return repr(float(value))


def nominal_section(values: Mapping[str, Any]) -> dict[str, Any]:
    """Return the ``adaptation_supervisor`` section with the identified nominal values."""
    nominal = {
        'absorber_mass': float(values['absorber.mass']),
        'absorber_stiffness': float(values['absorber.stiffness']),
        'absorber_damping': float(values['absorber.damping']),
        'ground_stiffness': float(values['absorber.ground_stiffness']),
        'ground_damping': float(values['absorber.ground_damping']),
        'primary': {
            'mass': float(values['primary.mass']),
            'stiffness': float(values['primary.stiffness']),
            'damping': float(values['primary.damping']),
            'chain': {key.rsplit('.', 1)[1]: [float(v) for v in values.get(key, [])]
                      for key in CHAIN_NAMES},
        },
    }
    return {'adaptation_supervisor': {'ros__parameters': {'nominal': nominal}}}


def read_identified(directory: str, sequence: Sequence[str] = ()) -> list[str]:
    """Return the --set items of ``DIRECTORY/identified.json``, then ``sequence`` (wins)."""
    import json
    from pathlib import Path

    path = Path(directory) / 'identified.json'
    if not path.is_file():
        msg = f'--nominal-from {directory}: no identified.json there (run dr-identify first)'
        raise IdentificationError(msg)
    try:
        document = json.loads(path.read_text(encoding='utf-8'))
        values = document['values']
        return [*nominal_overrides(values), *sequence]
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        msg = f'{path}: not an identified.json of dr-identify ({err})'
        raise IdentificationError(msg) from None
