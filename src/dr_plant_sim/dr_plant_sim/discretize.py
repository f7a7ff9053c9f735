"""Exact sampled-data map of the plant of eq. (1) over one sample period.

Between two samples t_k = k T and t_{k+1} the first-order plant of :mod:`.plant`,

    z' = A z + B_u F(t) + B_f f(t),        z = [q, q'],

is driven by the realised actuator force F (piecewise constant, see below) and the
excitation f(t) = a sin(phi(t)). Its solution is

    z_{k+1} = e^{A T} z_k + int_0^T e^{A (T - s)} (B_u F(t_k + s) + B_f f(t_k + s)) ds.

**Actuator force.** With the zero-order-held command and the extra delay
``extra_delay = m T + r`` (0 <= r < T) the force is F_a on [t_k, t_k + r) and F_b on
[t_k + r, t_{k+1}) (F_a from the command of sample k - m - 1, F_b from k - m). With
Psi(h) = int_0^h e^{A sigma} d sigma,

    int_r^T e^{A (T - s)} ds B_u = Psi(T - r) B_u                     =: Gamma_b
    int_0^r e^{A (T - s)} ds B_u = e^{A (T - r)} Psi(r) B_u           =: Gamma_a

and Van Loan's identity gives both from matrix exponentials:
``expm([[A, B], [0, 0]] h) = [[e^{A h}, Psi(h) B], [0, I]]``.

**Constant excitation frequency** (``ExcitationConfig.is_constant``). Over the interval
f(t_k + s) = a sin(phi_k + w s), the output of the oscillator v = [cos, sin] of the phase,
``v' = W v`` with W = [[0, -w], [w, 0]], v(0) = [cos phi_k, sin phi_k]. The augmented
system [z; v]' = [[A, a B_f e_2^T], [0, W]] [z; v] is linear and autonomous, so

    expm([[A, a B_f e_2^T], [0, W]] T) = [[Phi, Gamma_osc], [0, e^{W T}]]

is exact: Gamma_osc [cos phi_k, sin phi_k] is the excitation's exact contribution. The
phase phi_k = phi(t_k) is evaluated directly for every sample (no rotation recursion,
so no drift).

**Drifting frequency** (a sweep or a frequency profile: the piecewise-linear f_i of
:mod:`.excitation`, phi quadratic on each segment). The chirp is not the output of a
fixed linear oscillator, so over each interval f is replaced by its quintic Hermite
interpolant p(sigma), sigma = s / T in [0, 1], matching f, f' and f'' at both ends
(computed in closed form from the segment's phi, phi' = 2 pi f_i, phi'' = 2 pi r_j;
at a knot on the sample grid each interval takes the one-sided values of its own
segment). With p(sigma) = sum_i c_i sigma^i and c = H d, d = [f_k, T f'_k, T^2 f''_k,
f_{k+1}, T f'_{k+1}, T^2 f''_{k+1}] (H the inverse of the Hermite conditions), the
response to each monomial is exact from one Van Loan exponential with a nilpotent chain
v_i' = v_{i+1} / T (so v(0) = e_i gives v_0(s) = (s / T)^i / i!):

    expm([[A, B_f e_0^T], [0, J / T]] T) = [[Phi, X], [0, e^{J}]],
    int_0^T e^{A (T - s)} B_f sigma^i ds = i! X e_i,   Gamma_hermite = [i! X e_i]_i H.

An interval with a knot strictly inside (where f'' jumps and no polynomial fits f) is
split at its knots: its excitation response is the exact composition
``sum_j e^{A (t_{k+1} - s_{j+1})} Gamma_hermite(h_j) d_j`` over the sub-intervals
[s_j, s_{j+1}] of lengths h_j, each within one segment, computed once per configuration
(:func:`knot_interval_responses`); the sampled plant adds it to that one step, whose
Hermite inputs are zero.

The simulator then integrates exactly the plant driven by the piecewise quintic p. The
Hermite remainder bounds the force error on every (sub-)interval of length h:

    |f - p| <= (h / 2)^6 / 6! max |f^(6)|,
    |f^(6)| <= a (w^6 + 15 w^4 beta + 45 w^2 beta^2 + 15 beta^3),

with w = max |phi'| over the interval and beta = |phi''| = 2 pi |r_j| (the bound is the
6th Taylor coefficient of exp(w s + beta s^2 / 2), phi''' = 0 within a segment). For a
slow drift this is a relative force error of about (w T)^6 / 46080: 2.5e-13 at 7.5 Hz
and 1 kHz, 2e-8 at 50 Hz; a 2 % step of 7.5 Hz taken in 1 ms (beta = 942 rad/s^2)
still gives under 2e-12 of a. The state error is the plant's response to that input
error, so it is bounded by the same figure times the L1 norm of the plant's impulse
response.

All matrices are computed once per configuration. One step of the simulator is one
matrix-vector product with the augmented matrix ``[Phi, Gamma_f, Gamma_a, Gamma_b]``
applied to ``[z_k, inputs_k, F_a, F_b]``.
"""

from __future__ import annotations

import math
from enum import Enum
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .config import ExcitationConfig, PlantSimConfig
from .excitation import FrequencyProfile, PhaseDerivatives, frequency_profile
from .matrix_exponential import expm
from .plant import second_order_model, state_space

FloatArray = NDArray[np.float64]

#: Relative tolerance under which the extra delay counts as a whole number of samples.
_SPLIT_TOLERANCE = 1.0e-9


class ExcitationBasis(Enum):
    """How the excitation enters the sampled map."""

    #: Exact: inputs [cos phi_k, sin phi_k] (constant frequency only).
    OSCILLATOR = 'oscillator'
    #: Quintic Hermite interpolant: inputs [f, T f', T^2 f''] at t_k and t_{k+1}.
    HERMITE = 'hermite'

    @property
    def n_inputs(self) -> int:
        """Number of per-sample excitation inputs."""
        return 2 if self is ExcitationBasis.OSCILLATOR else 6


class SampledMap(NamedTuple):
    """``z_{k+1} = Phi z_k + Gamma_f e_k + Gamma_a F_a + Gamma_b F_b`` (one sample)."""

    transition: FloatArray  #: Phi = e^{A T}, (2n, 2n)
    excitation_input: FloatArray  #: Gamma_f, (2n, 2) or (2n, 6) (see ``basis``)
    early_force_input: FloatArray  #: Gamma_a [m/N, m/(N s)], (2n,): F on [t_k, t_k + r)
    late_force_input: FloatArray  #: Gamma_b, (2n,): F on [t_k + r, t_{k+1})
    basis: ExcitationBasis  #: meaning of the excitation inputs e_k
    delay_samples: int  #: m, whole samples of the actuator's extra delay
    delay_fraction: float  #: r [s], 0 <= r < T, the rest of the extra delay
    sample_period: float  #: T [s]

    @property
    def augmented(self) -> FloatArray:
        """``[Phi, Gamma_f, Gamma_a, Gamma_b]``, (2n, 2n + n_inputs + 2), C-contiguous."""
        return np.ascontiguousarray(
            np.column_stack(
                [
                    self.transition,
                    self.excitation_input,
                    self.early_force_input,
                    self.late_force_input,
                ]
            )
        )


def split_extra_delay(extra_delay: float, sample_period: float) -> tuple[int, float]:
    """Split the actuator's extra delay into ``m T + r`` with 0 <= r < T.

    Parameters
    ----------
    extra_delay : float
        Extra transport delay of the actuator [s], >= 0.
    sample_period : float
        T [s], > 0.

    Returns
    -------
    (m, r) : tuple of int and float
        Whole samples m and the remainder r [s]. A remainder within a relative 1e-9 of
        0 or T (rounding of ``extra_delay / T``) snaps to the whole number of samples.
    """
    if not extra_delay >= 0.0 or not math.isfinite(extra_delay):
        msg = f'extra_delay must be finite and >= 0 s (got {extra_delay!r})'
        raise ValueError(msg)
    ratio = extra_delay / sample_period
    whole = math.floor(ratio)
    if ratio - whole > 1.0 - _SPLIT_TOLERANCE:
        whole += 1
    remainder = extra_delay - whole * sample_period
    if abs(remainder) <= _SPLIT_TOLERANCE * sample_period:
        remainder = 0.0
    return whole, remainder


def _van_loan(a: FloatArray, b: FloatArray, c: FloatArray, h: float) -> FloatArray:
    """Top-right block of ``expm([[a, b], [0, c]] h)``: int_0^h e^{a (h-s)} b e^{c s} ds."""
    n, p = b.shape
    block = np.zeros((n + p, n + p))
    block[:n, :n] = a
    block[:n, n:] = b
    block[n:, n:] = c
    result: FloatArray = expm(block * h)[:n, n:]
    return result


def force_inputs(
    a: FloatArray, b_u: FloatArray, sample_period: float, delay_fraction: float
) -> tuple[FloatArray, FloatArray]:
    """Gamma_a and Gamma_b of a force held on [0, r) and on [r, T).

    Parameters
    ----------
    a : ndarray, (N, N)
        State matrix A.
    b_u : ndarray, (N,)
        Actuator input vector B_u [1/kg].
    sample_period : float
        T [s].
    delay_fraction : float
        r [s], 0 <= r < T.

    Returns
    -------
    (gamma_a, gamma_b) : tuple of ndarray, (N,) each
        ``e^{A (T - r)} Psi(r) B_u`` and ``Psi(T - r) B_u`` (state per N of force).
    """
    column = b_u.reshape(-1, 1)
    zero = np.zeros((1, 1))
    late = _van_loan(a, column, zero, sample_period - delay_fraction)[:, 0]
    if delay_fraction == 0.0:
        return np.zeros_like(late), late
    early_start = _van_loan(a, column, zero, delay_fraction)[:, 0]
    early = expm(a * (sample_period - delay_fraction)) @ early_start
    return early, late


def oscillator_input(
    a: FloatArray, b_f: FloatArray, amplitude: float, omega: float, sample_period: float
) -> FloatArray:
    """Gamma_osc: exact response to ``amplitude sin(phi_k + omega s)``, s in [0, T].

    Returns
    -------
    ndarray, (N, 2)
        Multiplies ``[cos phi_k, sin phi_k]``.
    """
    b = np.zeros((a.shape[0], 2))
    b[:, 1] = amplitude * b_f
    w = np.array([[0.0, -omega], [omega, 0.0]])
    return _van_loan(a, b, w, sample_period)


#: Hermite conditions of p(sigma) = sum_i c_i sigma^i: rows give p(0), p'(0), p''(0),
#: p(1), p'(1), p''(1) (derivatives in sigma).
_HERMITE_CONDITIONS = np.array(
    [
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 2.0, 0.0, 0.0, 0.0],
        [1.0, 1.0, 1.0, 1.0, 1.0, 1.0],
        [0.0, 1.0, 2.0, 3.0, 4.0, 5.0],
        [0.0, 0.0, 2.0, 6.0, 12.0, 20.0],
    ]
)


def hermite_input(a: FloatArray, b_f: FloatArray, sample_period: float) -> FloatArray:
    """Gamma_hermite: exact response to the quintic Hermite interpolant of f.

    Returns
    -------
    ndarray, (N, 6)
        Multiplies ``[f_k, T f'_k, T^2 f''_k, f_{k+1}, T f'_{k+1}, T^2 f''_{k+1}]``
        (f in N, f' in N/s, f'' in N/s^2).
    """
    degree = 6
    b = np.zeros((a.shape[0], degree))
    b[:, 0] = b_f
    chain = np.diag(np.ones(degree - 1), 1) / sample_period
    x = _van_loan(a, b, chain, sample_period)
    factorials = np.array([math.factorial(i) for i in range(degree)], dtype=float)
    monomials = x * factorials
    result: FloatArray = monomials @ np.linalg.inv(_HERMITE_CONDITIONS)
    return result


def default_basis(excitation: ExcitationConfig) -> ExcitationBasis:
    """Exact oscillator for a constant frequency, Hermite for a sweep or a profile."""
    if excitation.is_constant:
        return ExcitationBasis.OSCILLATOR
    return ExcitationBasis.HERMITE


def sampled_map(config: PlantSimConfig, basis: ExcitationBasis | None = None) -> SampledMap:
    """Compute the sampled map of a scenario (once; a few matrix exponentials).

    Parameters
    ----------
    config : PlantSimConfig
        The scenario.
    basis : ExcitationBasis, optional
        Defaults to :func:`default_basis`. ``OSCILLATOR`` requires a constant frequency.

    Returns
    -------
    SampledMap
    """
    if basis is None:
        basis = default_basis(config.excitation)
    excitation = config.excitation
    if basis is ExcitationBasis.OSCILLATOR and not excitation.is_constant:
        msg = (
            'the oscillator basis is exact only for a constant frequency '
            f'(excitation.sweep_rate_hz_per_s = {excitation.sweep_rate_hz_per_s}, '
            f'excitation.frequency_profile.times = {list(excitation.frequency_profile.times)})'
        )
        raise ValueError(msg)
    ss = state_space(second_order_model(config.primary, config.absorber))
    period = config.sample_period
    whole, remainder = split_extra_delay(config.actuator.extra_delay, period)
    transition = expm(ss.a * period)
    early, late = force_inputs(ss.a, ss.b_u, period, remainder)
    if basis is ExcitationBasis.OSCILLATOR:
        omega = 2.0 * math.pi * excitation.frequency_hz
        gamma_f = oscillator_input(ss.a, ss.b_f, excitation.amplitude, omega, period)
    else:
        gamma_f = hermite_input(ss.a, ss.b_f, period)
    return SampledMap(transition, gamma_f, early, late, basis, whole, remainder, period)


class ExcitationSamples(NamedTuple):
    """Excitation at a run of samples (shapes ``(count,) + shape`` of the parameters)."""

    force: FloatArray  #: f(t_k) = a sin(phi(t_k)) [N]
    inputs: FloatArray  #: the map's per-sample excitation inputs, trailing axis n_inputs


def excitation_samples(
    amplitude: ArrayLike,
    frequency_hz: ArrayLike,
    sweep_rate_hz_per_s: ArrayLike,
    basis: ExcitationBasis,
    sample_period: float,
    first: int,
    count: int,
    inputs_axis: int = -1,
) -> ExcitationSamples:
    """Excitation force and map inputs for samples ``first .. first + count - 1``.

    The parameters broadcast (scalars for one scenario, ``(S,)`` arrays for a batch);
    the phase is that of :meth:`ExcitationConfig.phase_at` evaluated at t_k = k T.

    Parameters
    ----------
    amplitude, frequency_hz, sweep_rate_hz_per_s : array_like
        a [N], f_0 [Hz], rho [Hz/s].
    basis : ExcitationBasis
        Which inputs to produce.
    sample_period : float
        T [s].
    first, count : int
        First sample index and number of samples.
    inputs_axis : int, optional
        Axis of ``inputs`` that indexes the inputs (default last).

    Returns
    -------
    ExcitationSamples
        ``force`` of shape ``(count,) + shape`` and ``inputs`` of shape
        ``(count,) + shape + (n_inputs,)`` (with the default ``inputs_axis``).
    """
    amp = np.asarray(amplitude, dtype=float)
    f0 = np.asarray(frequency_hz, dtype=float)
    rho = np.asarray(sweep_rate_hz_per_s, dtype=float)
    shape = np.broadcast_shapes(amp.shape, f0.shape, rho.shape)
    extra = 1 if basis is ExcitationBasis.HERMITE else 0
    index = np.arange(first, first + count + extra, dtype=float)
    time = (index * sample_period).reshape((-1,) + (1,) * len(shape))
    phase = 2.0 * math.pi * (f0 * time + 0.5 * rho * time * time)
    sin = np.sin(phase)
    if basis is ExcitationBasis.OSCILLATOR:
        cos = np.cos(phase)
        force = amp * sin
        inputs = np.stack(np.broadcast_arrays(cos, sin), axis=inputs_axis)
        return ExcitationSamples(np.broadcast_to(force, (count,) + shape).copy(), inputs)
    cos = np.cos(phase)
    rate = 2.0 * math.pi * (f0 + rho * time)  # phi' [rad/s]
    accel = 2.0 * math.pi * rho  # phi'' [rad/s^2]
    value = amp * sin
    slope = sample_period * amp * rate * cos
    curve = sample_period * sample_period * amp * (accel * cos - rate * rate * sin)
    value, slope, curve = np.broadcast_arrays(value, slope, curve)
    inputs = np.stack(
        [value[:-1], slope[:-1], curve[:-1], value[1:], slope[1:], curve[1:]],
        axis=inputs_axis,
    )
    return ExcitationSamples(value[:-1].copy(), inputs)


def _hermite_data(amplitude: float, start: PhaseDerivatives, end: PhaseDerivatives,
                  length: ArrayLike) -> FloatArray:
    """Hermite data [f, h f', h^2 f''] at both ends of intervals of length h (axis -1: 6)."""
    h = np.asarray(length, dtype=float)
    columns = []
    for phase, rate, accel in (start, end):
        sin, cos = np.sin(phase), np.cos(phase)
        columns += [amplitude * sin, h * amplitude * rate * cos,
                    h * h * amplitude * (accel * cos - rate * rate * sin)]
    return np.stack(np.broadcast_arrays(*columns), axis=-1)


def knot_intervals(profile: FrequencyProfile, sample_period: float) -> NDArray[np.intp]:
    """Sample intervals k with a knot strictly inside (t_k, t_{k+1}), sorted, distinct.

    A knot within a relative 1e-9 of a sample time counts as on the grid (no split).
    """
    position = profile.knots / sample_period
    nearest = np.round(position)
    inside = np.abs(position - nearest) > _SPLIT_TOLERANCE * np.maximum(1.0, nearest)
    return np.unique(np.floor(position[inside]).astype(np.intp))


def interval_response(a: FloatArray, b_f: FloatArray, amplitude: float,
                      profile: FrequencyProfile, start: float, end: float) -> FloatArray:
    """int_start^end e^{A (end - s)} B_f f(s) ds, split at the profile's knots.

    Each sub-interval lies in one segment and is integrated through its quintic Hermite
    interpolant (the accuracy of the module docstring).

    Returns
    -------
    ndarray, (N,)
        The state the excitation alone puts into the plant over [start, end].
    """
    knots = profile.knots
    cuts = [start, *knots[(knots > start) & (knots < end)].tolist(), end]
    response = np.zeros(a.shape[0])
    for left, right in zip(cuts[:-1], cuts[1:], strict=False):
        h = right - left
        segment = np.full(2, profile.segment(0.5 * (left + right)))
        derivs = profile.derivatives(np.array([left, right]), segment)
        data = _hermite_data(amplitude, PhaseDerivatives(*(d[0] for d in derivs)),
                             PhaseDerivatives(*(d[1] for d in derivs)), h)
        response = expm(a * h) @ response + hermite_input(a, b_f, h) @ data
    return response


def knot_interval_responses(config: PlantSimConfig) -> dict[int, FloatArray]:
    """Exact excitation response of each sample interval with a knot strictly inside.

    Returns
    -------
    dict
        k -> ``int_{t_k}^{t_{k+1}} e^{A (t_{k+1} - s)} B_f f(s) ds`` (N,) for the
        intervals of :func:`knot_intervals` within the run (empty for a sweep or a
        constant frequency).
    """
    excitation = config.excitation
    profile = frequency_profile(excitation)
    period = config.sample_period
    intervals = [int(k) for k in knot_intervals(profile, period) if k < config.n_samples]
    if not intervals:
        return {}
    ss = state_space(second_order_model(config.primary, config.absorber))
    return {k: interval_response(ss.a, ss.b_f, excitation.amplitude, profile, k * period,
                                 (k + 1) * period)
            for k in intervals}


def profile_excitation_samples(amplitude: float, profile: FrequencyProfile,
                               sample_period: float, first: int,
                               count: int) -> ExcitationSamples:
    """Force and Hermite inputs of samples ``first .. first + count - 1`` of one profile.

    Interval k takes both ends' phi, phi', phi'' in its own segment (the one holding
    its midpoint). The inputs of an interval with a knot strictly inside
    (:func:`knot_intervals`) are zero: its response comes from
    :func:`knot_interval_responses`. For a one-segment profile (a sweep) the values are
    those of :func:`excitation_samples`, bit for bit.

    Returns
    -------
    ExcitationSamples
        ``force`` (count,) and ``inputs`` (count, 6).
    """
    index = np.arange(first, first + count + 1, dtype=float)
    time = index * sample_period
    if profile.n_segments == 1:
        segment = np.zeros(count, dtype=np.intp)
    else:
        segment = profile.segment(0.5 * (time[:-1] + time[1:]))
    start = profile.derivatives(time[:-1], segment)
    end = profile.derivatives(time[1:], segment)
    inputs = _hermite_data(amplitude, start, end, sample_period)
    force = amplitude * np.sin(start.phase)
    if profile.n_segments > 1:
        knots = knot_intervals(profile, sample_period)
        local = knots[(knots >= first) & (knots < first + count)] - first
        inputs[local] = 0.0
    return ExcitationSamples(force, inputs)
