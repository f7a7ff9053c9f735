"""The matrix exponential e^A of a small dense real matrix, with numpy only.

The sampled map of the plant (:mod:`.discretize`) needs a handful of exponentials of
matrices of order 4-12, once per configuration. ``scipy.linalg.expm`` computes the
same, but importing ``scipy.linalg`` costs a plant process about 0.3 s of CPU at start
(scipy 1.17 with numpy 2.4: its array-API layer imports ``numpy.f2py`` and
``numpy.testing``), a tenth of what the main job's start-up spends on two cores
(docs/results.md, issue 11). This module is that one function, by the algorithm
scipy uses, and the tests compare it with ``scipy.linalg.expm`` and closed forms.

Method (A. H. Al-Mohy and N. J. Higham, "A new scaling and squaring algorithm for the
matrix exponential", SIAM J. Matrix Anal. Appl. 31(3), 2009, the algorithm of its
Section 5 as ``scipy.linalg.expm`` implements it, with exact 1-norms of the powers,
cheap at these orders): the diagonal Pade approximant r_m = (V - U)^-1 (V + U) of
degree m = 3, 5, 7, 9 or 13 (U the odd, V the even part of p_m(A) = sum_k b_k A^k) is
taken for the lowest m with

    eta_m <= theta_m  and  ell(A, m) = 0,      d_k = ||A^k||^(1/k),
    eta_3 = eta_5 = max(d_4, d_6),  eta_7 = eta_9 = max(d_6, d_8).

Bounds by the powers, not by ||A|| itself, take a lower degree or fewer squarings for
a matrix whose powers shrink faster than its norm (the plant's [[0, I], [-K/M, -C/M]] T
is one). Otherwise A is scaled by 2^-s, r_13 taken and squared s times:

    e^A = r_13(A / 2^s)^(2^s),   s = max(ceil(log2(eta_13 / theta_13)), 0) + ell(A / 2^s, 13),
    eta_13 = min(eta_9, max(d_8, d_10)),

where ell(A, m) counts the squarings still needed while the leading term of r_m's
backward error, |c_2m+1| || |A|^(2m+1) ||_1 / ||A||_1, is not below u = 2^-53.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: The numerator coefficients b_k of the [m/m] Pade approximant of e^x, k = 0..m.
PADE_COEFFICIENTS: dict[int, tuple[float, ...]] = {
    3: (120.0, 60.0, 12.0, 1.0),
    5: (30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0),
    7: (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0),
    9: (17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0,
        2162160.0, 110880.0, 3960.0, 90.0, 1.0),
    13: (64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
         1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
         33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0),
}
#: theta_m: the largest eta for which r_m has a backward error below 2^-53 (Higham
#: 2005, Table 2.3; theta_13 = 4.25 as Al-Mohy and Higham 2009 take it with ell).
THETA: dict[int, float] = {
    3: 1.495585217958292e-2,
    5: 2.539398330063230e-1,
    7: 9.504178996162932e-1,
    9: 2.097847961257068e0,
    13: 4.25,
}
#: The unit roundoff of IEEE double precision.
UNIT_ROUNDOFF = 2.0**-53


def expm(a: ArrayLike) -> FloatArray:
    """Return the matrix exponential e^A of a real square matrix.

    Parameters
    ----------
    a : array_like, (n, n)
        A real square matrix with finite entries.

    Returns
    -------
    ndarray, (n, n)
        e^A, to about the unit roundoff times the condition of the exponential
        (Al-Mohy and Higham 2009; see the module docstring).

    Raises
    ------
    ValueError
        If ``a`` is not a finite real square matrix.

    Examples
    --------
    >>> import numpy as np
    >>> rotation = expm([[0.0, 1.0], [-1.0, 0.0]])
    >>> bool(np.allclose(rotation, [[np.cos(1), np.sin(1)], [-np.sin(1), np.cos(1)]]))
    True
    """
    matrix = np.array(a, dtype=float)
    if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1]:
        msg = f'expm: a must be a square matrix, got shape {matrix.shape}'
        raise ValueError(msg)
    if not np.all(np.isfinite(matrix)):
        msg = 'expm: a must have finite entries'
        raise ValueError(msg)
    n = matrix.shape[0]
    if n == 0:
        return matrix
    identity = np.eye(n)
    a2 = matrix @ matrix
    a4 = a2 @ a2
    a6 = a2 @ a4
    d4, d6 = _root_norm(a4, 4), _root_norm(a6, 6)
    eta = max(d4, d6)
    for degree in (3, 5):
        if eta <= THETA[degree] and _ell(matrix, degree) == 0:
            return _pade_low(matrix, identity, degree)
    d8 = _root_norm(a4 @ a4, 8)
    eta = max(d6, d8)
    for degree in (7, 9):
        if eta <= THETA[degree] and _ell(matrix, degree) == 0:
            return _pade_low(matrix, identity, degree)
    eta = min(eta, max(d8, _root_norm(a4 @ a6, 10)))
    squarings = 0 if eta == 0.0 else max(0, math.ceil(math.log2(eta / THETA[13])))
    squarings += _ell(matrix / 2.0**squarings, 13)
    result = _pade_13(matrix / 2.0**squarings, identity)
    for _ in range(squarings):
        result = result @ result
    return result


def _root_norm(power: FloatArray, p: int) -> float:
    """||A^p||_1^(1/p), from A^p."""
    root: float = float(np.linalg.norm(power, 1)) ** (1.0 / p)
    return root


def _ell(a: FloatArray, degree: int) -> int:
    """Extra squarings for r_m on A (the ell function of Al-Mohy and Higham 2009).

    The leading term of r_m's backward error is c_2m+1 A^(2m+1), with
    1 / |c_2m+1| = (2m)! (2m+1)! / (m!)^2; its relative size is bounded by
    alpha = || |A|^(2m+1) ||_1 / (||A||_1 / |c_2m+1|), and each squaring divides it by
    2^(2m+1).
    """
    norm = float(np.linalg.norm(a, 1))
    magnitude = np.abs(a)
    power = np.linalg.matrix_power(magnitude, 2 * degree + 1)
    leading = float(np.linalg.norm(power, 1))
    if leading == 0.0 or norm == 0.0:
        return 0
    inverse_coefficient = (math.factorial(2 * degree) * math.factorial(2 * degree + 1)
                           / math.factorial(degree) ** 2)
    alpha = leading / (norm * inverse_coefficient)
    return max(0, math.ceil(math.log2(alpha / UNIT_ROUNDOFF) / (2 * degree)))


def _solve(u: FloatArray, v: FloatArray) -> FloatArray:
    """r_m = (V - U)^-1 (V + U)."""
    return np.asarray(np.linalg.solve(v - u, v + u), dtype=np.float64)


def _pade_low(a: FloatArray, identity: FloatArray, degree: int) -> FloatArray:
    """r_m(A) for m = 3, 5, 7, 9, from the even powers A^2k."""
    b = PADE_COEFFICIENTS[degree]
    square = a @ a
    power: FloatArray = identity
    odd: FloatArray = b[1] * identity
    even: FloatArray = b[0] * identity
    for k in range(1, degree // 2 + 1):
        power = power @ square  # A^(2k)
        odd = odd + b[2 * k + 1] * power
        even = even + b[2 * k] * power
    return _solve(a @ odd, even)


def _pade_13(a: FloatArray, identity: FloatArray) -> FloatArray:
    """r_13(A), evaluated with A^2, A^4, A^6 only (Higham 2005)."""
    b = PADE_COEFFICIENTS[13]
    a2 = a @ a
    a4 = a2 @ a2
    a6 = a2 @ a4
    u = a @ (a6 @ (b[13] * a6 + b[11] * a4 + b[9] * a2)
             + b[7] * a6 + b[5] * a4 + b[3] * a2 + b[1] * identity)
    v = (a6 @ (b[12] * a6 + b[10] * a4 + b[8] * a2)
         + b[6] * a6 + b[4] * a4 + b[2] * a2 + b[0] * identity)
    return _solve(u, v)
