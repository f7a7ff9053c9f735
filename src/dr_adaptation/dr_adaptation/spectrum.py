"""Rightmost roots of retarded delay equations (physics reference Sec. 4.5, Fig. 3).

For the delay equation z' = A0 z + A1 z(t - tau) (real matrices, one delay tau >= 0) the
characteristic roots are the zeros of the quasi-polynomial::

    det Delta(s) = 0,   Delta(s) = s I - A0 - A1 exp(-s tau)

The closed loop of eq. (5) and the DR subsystem (7) are of this form
(:func:`coupled_spectrum`, :func:`dr_subsystem_spectrum`); the real part of the rightmost
root, the spectral abscissa sigma, decides stability and the settling time of (29).

Method (:func:`rightmost_roots`)
--------------------------------
1. Discretise the infinitesimal generator of the solution semigroup on a Chebyshev grid
   of N + 1 nodes over [-tau, 0] (pseudospectral collocation, Breda, Maset & Vermiglio,
   SIAM J. Sci. Comput. 27, 2005). Only the delayed part of the state is stored: with
   A1 = U V^T of rank r, the grid carries w(theta) = V^T z(t + theta), so the matrix is
   (d + r N) square (d + N for the DR, whose A1 has rank 1). Its eigenvalues are the
   eigenvalues of the full (d (N + 1)) collocation minus the spurious ones that the
   full grid adds in the null space of V^T.
2. Refine every eigenvalue that may approximate a root by Newton's method on
   det Delta(s), with the Jacobi formula d det / ds = det tr(Delta^{-1} Delta'), so the
   step is 1 / tr(Delta(s)^{-1} (I + tau A1 exp(-s tau))). Candidates that do not
   converge or have a large residual are dropped, duplicates merged, and the complex
   roots are completed with their conjugates (the matrices are real).
3. Choose N adaptively. Every root with Re s >= sigma lies in a disk |s| <= R(sigma),
   R = min(||A0^|| + ||A1^|| E, sqrt(||A0^2|| + ||A0^ A1^ + A1^ A0^|| E + ||A1^2|| E^2)),
   E = exp(-sigma tau) (from s v = (A0^ + A1^ exp(-s tau)) v, applied once and twice;
   A0^, A1^ the balanced, diagonally similar matrices). The collocation resolves an
   eigenvalue s when the degree-N Chebyshev interpolant of exp(s theta) on [-tau, 0] is
   accurate, i.e. for N well above e |s| tau / 4 (the Bernstein-ellipse bound); we require
   N >= 0.75 R(sigma_count) tau + 16, sigma_count the real part of the count-th root, so
   that no root right of sigma_count is missed, and also that the ``count`` rightmost
   roots agree, to 1e-8 relative, with those of the previous, coarser pass.

Accuracy reached: the discretisation only supplies starting points; each reported root
is a converged Newton iterate (last step below 1e-11 (|s| + rho), rho = ||A0^|| + ||A1^||,
applied, so the error is about the square of that): in the tests the roots match closed
forms (Lambert W, tau = 0) to 1e-12 relative or better, agree with a 400-node
collocation to 1e-10, and have normwise backward errors (:attr:`Spectrum.residuals`)
below 1e-14. A multiple root converges linearly, to about the square root of the
working precision, and is reported once. Large ``count`` values cost more: R grows
like exp(-sigma tau / 2) as the roots move left.
"""

from __future__ import annotations

import functools
import math
import operator
import warnings
from typing import NamedTuple

import numpy as np
from dr_plant_sim.config import AbsorberConfig, PrimaryConfig
from dr_plant_sim.plant import delay_system, second_order_model
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

#: Fewest collocation nodes of an adaptive pass.
MIN_NODES = 16
#: Most collocation nodes of an adaptive pass (beyond, a SpectrumAccuracyWarning).
MAX_NODES = 800
#: N >= NODES_PER_RADIAN R tau + NODE_MARGIN resolves every root in |s| <= R.
NODES_PER_RADIAN = 0.75
NODE_MARGIN = 16
#: Factor between the node counts of two adaptive passes.
NODE_GROWTH = 1.5

_NEWTON_MAX_ITERATIONS = 60
#: Newton has converged when its step is below this times (|s| + rho).
_NEWTON_TOLERANCE = 1e-11
#: A converged candidate is kept if its backward error is at most this.
_RESIDUAL_TOLERANCE = 1e-9
#: Two roots closer than this times (|s| + rho) are one root.
_SAME_ROOT = 1e-7
#: Two passes agree if each root of one is this close (times |s| + rho) to a root of the other.
_AGREEMENT = 1e-8
#: exp(-s tau) overflows for -Re(s) tau above about 709; candidates beyond are dropped.
_MAX_EXPONENT = 600.0


class SpectrumError(ValueError):
    """An argument of a spectrum function is outside its allowed range."""


class SpectrumAccuracyWarning(RuntimeWarning):
    """The adaptive discretisation hit :data:`MAX_NODES` before its checks passed."""


class Spectrum(NamedTuple):
    """The rightmost characteristic roots of a delay equation."""

    #: Roots s [1/s], rightmost first (ties: positive imaginary part first).
    roots: ComplexArray
    #: Normwise backward error of each root,
    #: sigma_min(Delta(s)) / (|s| + ||A0||_2 + ||A1||_2 |exp(-s tau)|) (dimensionless).
    residuals: FloatArray
    #: sigma = max Re s [1/s].
    spectral_abscissa: float
    #: Chebyshev collocation nodes N of the pass that gave the roots (0: no delay).
    n_nodes: int = 0

    @property
    def is_stable(self) -> bool:
        """True if every root lies in the open left half plane (sigma < 0).

        A marginal spectrum (a root on the imaginary axis, as for the tuned DR
        subsystem (7)) is decided by rounding; compare :attr:`spectral_abscissa` with a
        margin where that matters.
        """
        return self.spectral_abscissa < 0.0


# --- validation -------------------------------------------------------------------------

def _finite(name: str, value: float, unit: str) -> float:
    """``value`` as a float; :class:`SpectrumError` naming ``name`` unless finite."""
    try:
        number = float(value)
    except (TypeError, ValueError) as err:
        msg = f'{name} must be a finite number [{unit}] (got {value!r})'
        raise SpectrumError(msg) from err
    if not math.isfinite(number):
        msg = f'{name} must be a finite number [{unit}] (got {number})'
        raise SpectrumError(msg)
    return number


def _non_negative(name: str, value: float, unit: str) -> float:
    """``value`` as a float; :class:`SpectrumError` unless finite and >= 0."""
    number = _finite(name, value, unit)
    if not number >= 0.0:
        msg = f'{name} must be a finite number >= 0 [{unit}] (got {number})'
        raise SpectrumError(msg)
    return number


def _positive(name: str, value: float, unit: str) -> float:
    """``value`` as a float; :class:`SpectrumError` unless finite and > 0."""
    number = _finite(name, value, unit)
    if not number > 0.0:
        msg = f'{name} must be a finite number > 0 [{unit}] (got {number})'
        raise SpectrumError(msg)
    return number


def _integer(name: str, value: int, minimum: int) -> int:
    """``value`` as an int; :class:`SpectrumError` unless an integer >= minimum."""
    try:
        if isinstance(value, bool):
            raise TypeError(value)
        number = operator.index(value)
    except TypeError as err:
        msg = f'{name} must be an integer >= {minimum} (got {value!r})'
        raise SpectrumError(msg) from err
    if number < minimum:
        msg = f'{name} must be an integer >= {minimum} (got {number})'
        raise SpectrumError(msg)
    return number


def _matrices(a0: ArrayLike, a1: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """A0, A1 as finite real square float arrays of one size."""
    arrays = []
    for name, value in (('a0', a0), ('a1', a1)):
        try:
            array = np.array(value, dtype=float)
        except (TypeError, ValueError) as err:
            msg = f'{name} must be a real square matrix (got {value!r})'
            raise SpectrumError(msg) from err
        if array.ndim != 2 or array.shape[0] != array.shape[1] or array.shape[0] == 0:
            msg = f'{name} must be a non-empty square matrix (got shape {array.shape})'
            raise SpectrumError(msg)
        if not np.all(np.isfinite(array)):
            msg = f'{name} must have finite entries only'
            raise SpectrumError(msg)
        arrays.append(array)
    if arrays[0].shape != arrays[1].shape:
        msg = f'a0 and a1 must have the same shape (got {arrays[0].shape}, {arrays[1].shape})'
        raise SpectrumError(msg)
    return arrays[0], arrays[1]


# --- the characteristic matrix ----------------------------------------------------------

def _characteristic(s: ComplexArray, a0: FloatArray, a1: FloatArray,
                    delay: float) -> tuple[ComplexArray, ComplexArray]:
    """Delta(s) = s I - A0 - A1 exp(-s tau) and exp(-s tau), stacked over ``s``."""
    eye = np.eye(a0.shape[0])
    factor = np.exp(-s * delay)
    delta = s[:, None, None] * eye - a0 - factor[:, None, None] * a1
    return delta, factor


def backward_errors(roots: ArrayLike, a0: ArrayLike, a1: ArrayLike,
                    delay: float) -> FloatArray:
    """Normwise backward error of approximate roots of det Delta(s) = 0.

    Parameters
    ----------
    roots : array_like
        Approximate roots s [1/s].
    a0, a1 : array_like
        A0, A1 of z' = A0 z + A1 z(t - tau), (d, d).
    delay : float
        tau [s], >= 0.

    Returns
    -------
    ndarray
        sigma_min(Delta(s)) / (|s| + ||A0||_2 + ||A1||_2 |exp(-s tau)|): the smallest
        relative perturbation of (I, A0, A1) that makes s an exact root (Tisseur 2000).
    """
    a0, a1 = _matrices(a0, a1)
    delay = _non_negative('delay', delay, 's')
    s = np.atleast_1d(np.asarray(roots, dtype=complex))
    if s.size == 0:
        return np.zeros(0)
    with np.errstate(over='ignore', invalid='ignore'):
        delta, factor = _characteristic(s, a0, a1, delay)
        smallest = np.linalg.svd(delta, compute_uv=False)[:, -1]
        scale = (np.abs(s) + np.linalg.norm(a0, 2) + np.linalg.norm(a1, 2) * np.abs(factor))
        return np.asarray(smallest / scale, dtype=float)


def _newton_traces(delta: ComplexArray, derivative: ComplexArray) -> ComplexArray:
    """tr(Delta^{-1} Delta') per stacked matrix; inf where Delta is exactly singular."""
    try:
        return np.asarray(np.trace(np.linalg.solve(delta, derivative), axis1=1, axis2=2),
                          dtype=complex)
    except np.linalg.LinAlgError:
        traces = np.empty(delta.shape[0], dtype=complex)
        for index, (matrix, rhs) in enumerate(zip(delta, derivative, strict=True)):
            try:
                traces[index] = np.trace(np.linalg.solve(matrix, rhs))
            except np.linalg.LinAlgError:
                traces[index] = complex(math.inf, 0.0)  # s is an exact root: step 0
        return traces


def _newton(start: ComplexArray, a0: FloatArray, a1: FloatArray, delay: float,
            rho: float) -> tuple[ComplexArray, NDArray[np.bool_]]:
    """Newton on det Delta(s) from each start value; (iterates, converged mask)."""
    s = np.array(start, dtype=complex)
    eye = np.eye(a0.shape[0])
    converged = np.zeros(s.shape, dtype=bool)
    alive = np.ones(s.shape, dtype=bool)
    for _ in range(_NEWTON_MAX_ITERATIONS):
        index = np.flatnonzero(alive & ~converged)
        if index.size == 0:
            break
        current = s[index]
        with np.errstate(all='ignore'):
            delta, factor = _characteristic(current, a0, a1, delay)
            derivative = eye + (delay * factor)[:, None, None] * a1  # d Delta / ds
            step = 1.0 / _newton_traces(delta, derivative)  # det / (d det / ds), Jacobi
            new = current - step
        bad = ~np.isfinite(new) | (-new.real * delay > _MAX_EXPONENT)
        alive[index[bad]] = False
        s[index[~bad]] = new[~bad]
        small = np.abs(step) <= _NEWTON_TOLERANCE * (np.abs(new) + rho)
        converged[index[small & ~bad]] = True
    return s, converged & alive


def _unique_upper(candidates: ComplexArray, rho: float) -> ComplexArray:
    """Distinct roots, each pair represented by its member with Im >= 0, rightmost first."""
    upper = np.where(candidates.imag < 0.0, candidates.conj(), candidates)
    near_real = np.abs(upper.imag) <= _SAME_ROOT * (np.abs(upper) + rho)
    upper = np.where(near_real, upper.real + 0j, upper)
    upper = upper[np.lexsort((-upper.imag, -upper.real))]
    kept: list[complex] = []
    for value in upper:
        if all(abs(value - other) > _SAME_ROOT * (abs(value) + rho) for other in kept):
            kept.append(complex(value))
    return np.array(kept, dtype=complex)


def _with_conjugates(upper: ComplexArray) -> ComplexArray:
    """All roots from the Im >= 0 representatives, sorted rightmost first."""
    roots = np.concatenate([upper, upper[upper.imag > 0.0].conj()])
    return roots[np.lexsort((-roots.imag, -roots.real))]


# --- the collocation --------------------------------------------------------------------

@functools.lru_cache(maxsize=32)
def _chebyshev(n_nodes: int) -> FloatArray:
    """Chebyshev differentiation matrix on x_j = cos(pi j / N), j = 0..N (Trefethen)."""
    j = np.arange(n_nodes + 1)
    x = np.cos(np.pi * j / n_nodes)
    weight = np.where((j == 0) | (j == n_nodes), 2.0, 1.0) * (-1.0) ** j
    difference = x[:, None] - x[None, :] + np.eye(n_nodes + 1)
    matrix = np.outer(weight, 1.0 / weight) / difference
    matrix -= np.diag(matrix.sum(axis=1))  # negative-sum trick for the diagonal
    matrix.setflags(write=False)
    return matrix


class _Problem(NamedTuple):
    """A balanced delay equation with the low-rank factors of its delayed term."""

    a0: FloatArray  #: D^{-1} A0 D
    a1: FloatArray  #: D^{-1} A1 D
    left: FloatArray  #: U, (d, r): A1^ = U V^T
    right: FloatArray  #: V, (d, r)
    delay: float  #: tau [s]
    #: ||A0^||, ||A1^||, ||A0^2||, ||A0^ A1^ + A1^ A0^||, ||A1^2|| (2-norms).
    norms: tuple[float, float, float, float, float]

    @property
    def rho(self) -> float:
        """||A0^|| + ||A1^||, the natural scale of the roots [1/s]."""
        return self.norms[0] + self.norms[1]

    def radius(self, sigma: ArrayLike) -> FloatArray:
        """R(sigma): every root with Re s >= sigma has |s| <= R(sigma) [1/s].

        From s^p v = B(s)^p v, B(s) = A0^ + A1^ exp(-s tau), for p = 1 and 2:
        |s| <= ||A0^|| + ||A1^|| E and |s|^2 <= ||A0^2|| + ||A0^ A1^ + A1^ A0^|| E
        + ||A1^2|| E^2 with E = exp(-sigma tau). The second bound is the tighter one for
        mechanical systems (there A1^2 = 0, so |s| grows like sqrt(E), as the roots do).
        """
        exponent = np.minimum(-np.asarray(sigma, dtype=float) * self.delay, _MAX_EXPONENT)
        factor = np.exp(exponent)
        n0, n1, n00, n01, n11 = self.norms
        with np.errstate(over='ignore'):
            first = n0 + n1 * factor
            second = np.sqrt(n00 + n01 * factor + n11 * factor * factor)
        return np.minimum(first, second)

    def nodes_for(self, sigma: float) -> int:
        """Collocation nodes that resolve every root with Re s >= sigma."""
        needed = NODES_PER_RADIAN * float(self.radius(sigma)) * self.delay + NODE_MARGIN
        return MAX_NODES + 1 if not needed <= MAX_NODES else max(MIN_NODES, math.ceil(needed))


def balancing_scale(matrix: FloatArray) -> FloatArray:
    """Return the diagonal D (powers of 2) that balances ``matrix`` as LAPACK's dgebal.

    The scaling step of dgebal (``JOB = 'S'``, no permutation), as
    ``scipy.linalg.matrix_balance(matrix, permute=False, separate=True)`` returns it:
    sweeps over the indices, each multiplying row i by 1/f and column i by f (f a power
    of 2) when that lowers ||column i|| + ||row i|| (2-norms) by at least 5 %, until a
    sweep changes nothing. D^-1 M D is then exact in floating point. Written here
    with numpy so that the supervisor needs no ``scipy.linalg`` (its import costs a
    process about 0.3 s of CPU at start); the tests check it equals scipy's.

    Parameters
    ----------
    matrix : ndarray, (n, n)
        A real square matrix with finite entries.

    Returns
    -------
    ndarray, (n,)
        The diagonal of D.
    """
    a = np.array(matrix, dtype=float)
    n = a.shape[0]
    scale = np.ones(n)
    radix = 2.0
    sfmin1 = float(np.finfo(float).tiny) / (float(np.finfo(float).eps) / 2)  # dlamch S / P
    sfmax1 = 1.0 / sfmin1
    sfmin2 = sfmin1 * radix
    sfmax2 = 1.0 / sfmin2
    converged = False
    while not converged:
        converged = True
        for i in range(n):
            c = float(np.linalg.norm(a[:, i]))
            r = float(np.linalg.norm(a[i, :]))
            ca = float(np.max(np.abs(a[:, i])))
            ra = float(np.max(np.abs(a[i, :])))
            if c == 0.0 or r == 0.0:
                continue
            f, s, g = 1.0, c + r, r / radix
            while c < g and max(f, c, ca) < sfmax2 and min(r, g, ra) > sfmin2:
                f, c, ca, r, g, ra = (f * radix, c * radix, ca * radix, r / radix,
                                      g / radix, ra / radix)
            g = c / radix
            while g >= r and max(r, ra) < sfmax2 and min(f, c, g, ca) > sfmin2:
                f, c, g, ca, r, ra = (f / radix, c / radix, g / radix, ca / radix,
                                      r * radix, ra * radix)
            if (c + r >= 0.95 * s
                    or (f < 1.0 and scale[i] < 1.0 and f * scale[i] <= sfmin1)
                    or (f > 1.0 and scale[i] > 1.0 and scale[i] >= sfmax1 / f)):
                continue
            scale[i] *= f
            converged = False
            a[i, :] /= f
            a[:, i] *= f
    return scale


def _problem(a0: FloatArray, a1: FloatArray, delay: float) -> _Problem:
    """Balance (A0, A1) by one diagonal similarity and factor A1^ = U V^T."""
    scale = balancing_scale(np.abs(a0) + np.abs(a1))
    b0 = a0 * scale[None, :] / scale[:, None]
    b1 = a1 * scale[None, :] / scale[:, None]
    u, singular, vt = np.linalg.svd(b1)
    rank = int(np.sum(singular > singular[0] * a1.shape[0] * np.finfo(float).eps))
    left = u[:, :rank] * singular[:rank]
    right = vt[:rank].T
    norms = (float(np.linalg.norm(b0, 2)), float(singular[0]),
             float(np.linalg.norm(b0 @ b0, 2)), float(np.linalg.norm(b0 @ b1 + b1 @ b0, 2)),
             float(np.linalg.norm(b1 @ b1, 2)))
    return _Problem(b0, b1, left, right, delay, norms)


def _generator(problem: _Problem, n_nodes: int) -> FloatArray:
    """Build the collocated infinitesimal generator, (d + r N) square.

    State [z(0); w(theta_1); ...; w(theta_N)], theta_j = tau (x_j - 1) / 2, w = V^T z:
    z(0)' = A0 z(0) + U w(-tau) and w'(theta_j) = (2 / tau) sum_k D_jk w(theta_k) with
    w(theta_0) = V^T z(0).
    """
    d, r = problem.left.shape
    derivative = _chebyshev(n_nodes) * (2.0 / problem.delay)
    size = d + r * n_nodes
    matrix = np.zeros((size, size))
    matrix[:d, :d] = problem.a0
    matrix[:d, size - r:] = problem.left
    matrix[d:, :d] = np.kron(derivative[1:, :1], problem.right.T)
    matrix[d:, d:] = np.kron(derivative[1:, 1:], np.eye(r))
    return matrix


def _pass(problem: _Problem, n_nodes: int, count: int) -> ComplexArray:
    """Refined distinct roots (Im >= 0 representatives) from one collocation.

    The eigenvalues are refined rightmost first, in batches, until ``count + 2`` roots
    (with conjugates) are found: far-left eigenvalues are irrelevant, and from there
    Newton only creeps right (by about 1 / tau a step, where exp(-s tau) dominates).
    """
    eigenvalues = np.linalg.eigvals(_generator(problem, n_nodes))
    eigenvalues = eigenvalues[np.isfinite(eigenvalues) & (eigenvalues.imag >= 0.0)]
    # A root approximation lies (nearly) in the disk |s| <= R(Re s); the large spurious
    # eigenvalues of the collocation do not.
    inside = np.abs(eigenvalues) <= 2.0 * problem.radius(eigenvalues.real)
    candidates = eigenvalues[inside & (-eigenvalues.real * problem.delay <= _MAX_EXPONENT)]
    candidates = candidates[np.argsort(-candidates.real, kind='stable')]
    found = np.zeros(0, dtype=complex)
    batch = count + 8
    for start in range(0, candidates.size, batch):
        refined, converged = _newton(candidates[start:start + batch], problem.a0, problem.a1,
                                     problem.delay, problem.rho)
        refined = refined[converged]
        residual = backward_errors(refined, problem.a0, problem.a1, problem.delay)
        found = _unique_upper(np.concatenate([found, refined[residual <= _RESIDUAL_TOLERANCE]]),
                              problem.rho)
        if found.size + np.count_nonzero(found.imag > 0.0) >= count + 2:
            break
    return found


def _agree(first: ComplexArray, second: ComplexArray, count: int, rho: float) -> bool:
    """Whether the ``count`` rightmost roots of two passes are the same roots."""
    if first.size < count or second.size < count:
        return False
    for head, pool in ((first[:count], second[:count + 2]), (second[:count], first[:count + 2])):
        distance = np.min(np.abs(head[:, None] - pool[None, :]), axis=1)
        if np.any(distance > _AGREEMENT * (np.abs(head) + rho)):
            return False
    return True


def _spectrum(roots: ComplexArray, a0: FloatArray, a1: FloatArray, delay: float,
              count: int, n_nodes: int) -> Spectrum:
    """Assemble a :class:`Spectrum` from sorted roots."""
    roots = np.asarray(roots[:count], dtype=complex)
    residuals = backward_errors(roots, a0, a1, delay)
    abscissa = float(roots[0].real) if roots.size else -math.inf
    return Spectrum(roots, residuals, abscissa, n_nodes)


def rightmost_roots(a0: ArrayLike, a1: ArrayLike, delay: float, count: int = 8, *,
                    n_nodes: int | None = None) -> Spectrum:
    """Compute the ``count`` rightmost characteristic roots of z' = A0 z + A1 z(t - tau).

    Parameters
    ----------
    a0, a1 : array_like
        Real (d, d) matrices A0 [1/s, 1/s^2 in the mechanical first-order form] and A1.
    delay : float
        tau [s], finite and >= 0. With tau = 0 (or A1 = 0) the roots are the d
        eigenvalues of A0 + A1.
    count : int
        Number of roots wanted, >= 1 (at most d without a delay). A complex pair may be
        split at the end of the list.
    n_nodes : int, optional
        Use exactly this many Chebyshev collocation nodes N (>= 2), one pass, no
        adaptive checks. Default: adaptive (see the module docstring); a
        :class:`SpectrumAccuracyWarning` is issued if :data:`MAX_NODES` does not suffice.

    Returns
    -------
    Spectrum
        The roots [1/s], rightmost first, their backward errors and the spectral
        abscissa sigma.

    Raises
    ------
    SpectrumError
        If an argument is out of range.
    """
    a0, a1 = _matrices(a0, a1)
    delay = _non_negative('delay', delay, 's')
    count = _integer('count', count, 1)
    if n_nodes is not None:
        n_nodes = _integer('n_nodes', n_nodes, 2)
    if delay == 0.0 or not np.any(a1):
        eigenvalues = np.asarray(np.linalg.eigvals(a0 + a1), dtype=complex)
        roots = eigenvalues[np.lexsort((-eigenvalues.imag, -eigenvalues.real))]
        return _spectrum(roots, a0, a1, delay, count, 0)
    problem = _problem(a0, a1, delay)
    if n_nodes is not None:
        return _spectrum(_with_conjugates(_pass(problem, n_nodes, count)), a0, a1, delay, count,
                         n_nodes)
    nodes = min(MAX_NODES, problem.nodes_for(0.0))  # resolves every root with Re s >= 0
    previous: ComplexArray | None = None
    while True:
        roots = _with_conjugates(_pass(problem, nodes, count))
        if roots.size >= count:
            needed = problem.nodes_for(float(roots[count - 1].real))
        else:
            needed = math.ceil(NODE_GROWTH * nodes)
        if previous is not None and nodes >= needed and _agree(previous, roots, count,
                                                               problem.rho):
            break
        if nodes >= MAX_NODES:
            msg = (f'rightmost_roots: {MAX_NODES} collocation nodes did not pass the '
                   f'accuracy checks for count = {count} (found {roots.size} roots, '
                   f'needed {needed} nodes); the roots may be incomplete')
            warnings.warn(msg, SpectrumAccuracyWarning, stacklevel=2)
            break
        previous = roots
        nodes = min(MAX_NODES, max(needed, math.ceil(NODE_GROWTH * nodes)))
    return _spectrum(roots, a0, a1, delay, count, nodes)


def coupled_spectrum(primary: PrimaryConfig, absorber: AbsorberConfig, gain: float,
                     delay: float, count: int = 8) -> Spectrum:
    """Rightmost roots of the coupled system's characteristic equation (5).

    det(M s^2 + C s + K - g b_u e_a^T exp(-s tau)) = 0 for the 2DOF plant or the MDOF
    plant with a chain of extra primary masses (Appendix B).

    Parameters
    ----------
    primary : PrimaryConfig
        m_p, k_p, c_p and the optional chain.
    absorber : AbsorberConfig
        m_a, k_a, c_a, k_g, c_g.
    gain : float
        g [N/m], finite.
    delay : float
        tau [s], finite and >= 0.
    count : int
        Number of roots wanted.

    Returns
    -------
    Spectrum
        See :func:`rightmost_roots`.
    """
    gain = _finite('gain', gain, 'N/m')
    a0, a1 = delay_system(second_order_model(primary, absorber), gain)
    return rightmost_roots(a0, a1, delay, count)


def dr_subsystem_spectrum(mass: float, stiffness: float, damping: float, gain: float,
                          delay: float, count: int = 8) -> Spectrum:
    """Rightmost roots of the DR subsystem (7), m_a s^2 + c s + k - g exp(-s tau) = 0.

    Parameters
    ----------
    mass : float
        m_a [kg], > 0.
    stiffness, damping : float
        The absorber totals k = k_a + k_g [N/m] and c = c_a + c_g [N s/m], finite.
    gain : float
        g [N/m], finite.
    delay : float
        tau [s], finite and >= 0.
    count : int
        Number of roots wanted.

    Returns
    -------
    Spectrum
        See :func:`rightmost_roots`.
    """
    mass = _positive('mass', mass, 'kg')
    stiffness = _finite('stiffness', stiffness, 'N/m')
    damping = _finite('damping', damping, 'N s/m')
    gain = _finite('gain', gain, 'N/m')
    a0 = np.array([[0.0, 1.0], [-stiffness / mass, -damping / mass]])  # (6) as z' = A0 z
    a1 = np.array([[0.0, 0.0], [gain / mass, 0.0]])  # + g x_a(t - tau) / m_a (2)
    return rightmost_roots(a0, a1, delay, count)


def settling_time(spectral_abscissa: float, fraction: float = 0.02) -> float:
    """T_s = ln(eps) / sigma, the time for a transient to decay to ``fraction`` (29).

    Parameters
    ----------
    spectral_abscissa : float
        sigma [1/s], the real part of the rightmost root.
    fraction : float
        eps, the fraction of the transient left, in (0, 1) (0.02: 98 % settled).

    Returns
    -------
    float
        T_s [s]; ``inf`` if sigma >= 0 (the transient never settles).
    """
    sigma = _finite('spectral_abscissa', spectral_abscissa, '1/s')
    fraction = _finite('fraction', fraction, '1')
    if not 0.0 < fraction < 1.0:
        msg = f'fraction must be in the open interval (0, 1) (got {fraction})'
        raise SpectrumError(msg)
    if not sigma < 0.0:
        return math.inf
    return math.log(fraction) / sigma  # (29)


def correction_interval(settling_time: float, cycles_per_window: float,
                        frequency_hz: float) -> float:
    """Return the shortest gap between two correction steps, T_c = T_s + T_d (29).

    Parameters
    ----------
    settling_time : float
        T_s [s], >= 0 (``inf`` allowed: then T_c is ``inf``).
    cycles_per_window : float
        N_c, the number of nominal periods in a data window, > 0.
    frequency_hz : float
        The nominal frequency f^ [Hz], > 0.

    Returns
    -------
    float
        T_c [s], with the data window T_d = N_c / f^.
    """
    try:
        settle = float(settling_time)
    except (TypeError, ValueError) as err:
        msg = f'settling_time must be a number >= 0 [s] (got {settling_time!r})'
        raise SpectrumError(msg) from err
    if not settle >= 0.0:
        msg = f'settling_time must be a number >= 0 [s] (got {settle})'
        raise SpectrumError(msg)
    cycles = _positive('cycles_per_window', cycles_per_window, '1')
    frequency_hz = _positive('frequency_hz', frequency_hz, 'Hz')
    return settle + cycles / frequency_hz  # (29): T_s + T_d
