"""The numpy matrix exponential against closed forms and scipy.linalg.expm.

Closed forms: a rotation generator, a Jordan block (a finite series), a diagonal
matrix, and symmetric matrices through their eigendecomposition (e^S = Q e^L Q^T, an
independent computation whose conditioning is that of the eigenvectors, 1). Random
matrices are compared with ``scipy.linalg.expm`` (the same algorithm, implemented
independently in C) at 1-norms on both sides of every Pade degree's threshold theta_m;
``test_the_comparison_takes_every_degree`` checks that every branch of :func:`expm` is
taken by it.
"""

from __future__ import annotations

import collections
import math
import re

import numpy as np
import pytest
import scipy.linalg
from dr_plant_sim.matrix_exponential import THETA, expm

from dr_plant_sim import matrix_exponential


@pytest.mark.parametrize('angle', [1e-6, 0.3, 2.0, 40.0])
def test_rotation_generator(angle: float) -> None:
    result = expm([[0.0, angle], [-angle, 0.0]])
    cos, sin = math.cos(angle), math.sin(angle)
    np.testing.assert_allclose(result, [[cos, sin], [-sin, cos]], rtol=0, atol=2e-14 * angle
                               + 1e-16)


@pytest.mark.parametrize('step', [1e-3, 0.5, 7.0])
def test_jordan_block_is_its_finite_series(step: float) -> None:
    # J = lambda I + h N with N nilpotent (N^3 = 0): e^J = e^lambda (I + h N + h^2 N^2 / 2).
    lam = -0.7
    nilpotent = np.diag([1.0, 1.0], k=1)
    result = expm(lam * np.eye(3) + step * nilpotent)
    expected = math.exp(lam) * (np.eye(3) + step * nilpotent
                                + step**2 / 2 * nilpotent @ nilpotent)
    np.testing.assert_allclose(result, expected, rtol=1e-13, atol=1e-16)


def test_diagonal_and_zero() -> None:
    values = np.array([-30.0, -1.0, 0.0, 1e-9, 2.5])
    expected = np.diag(np.exp(values))
    error = np.linalg.norm(expm(np.diag(values)) - expected, 1) / np.linalg.norm(expected, 1)
    assert error < 1e-14 * 30.0  # normwise: the tiny e^-30 is squared up from e^-30/2^s
    np.testing.assert_array_equal(expm(np.zeros((3, 3))), np.eye(3))
    assert expm(np.zeros((0, 0))).shape == (0, 0)


@pytest.mark.parametrize('norm', [1e-3, 0.5, 3.0, 20.0, 80.0])
def test_symmetric_matrices_equal_their_eigendecomposition(norm: float) -> None:
    rng = np.random.default_rng(7)
    for n in (2, 4, 9):
        base = rng.standard_normal((n, n))
        sym = base + base.T
        sym *= norm / np.linalg.norm(sym, 1)
        values, vectors = np.linalg.eigh(sym)
        expected = (vectors * np.exp(values)) @ vectors.T
        error = np.linalg.norm(expm(sym) - expected, 1) / np.linalg.norm(expected, 1)
        assert error < 1e-14 * max(1.0, norm), (n, norm, error)


def _branch_norms() -> list[float]:
    """1-norms just below and above every theta_m: each Pade degree is taken."""
    return [factor * theta for theta in THETA.values() for factor in (0.98, 1.02)] + [
        60.0, 700.0]


@pytest.mark.parametrize('norm', _branch_norms())
def test_random_matrices_agree_with_scipy(norm: float) -> None:
    rng = np.random.default_rng(int(norm * 1e6) % 2**32)
    for n in (1, 3, 6, 12):
        for triangular in (False, True):
            a = rng.standard_normal((n, n))
            if triangular:
                a = np.triu(a)
            a *= norm / np.linalg.norm(a, 1)
            ours, theirs = expm(a), scipy.linalg.expm(a)
            error = np.linalg.norm(ours - theirs, 1) / np.linalg.norm(theirs, 1)
            # Each is accurate to about u times the condition of e^A, at least ||A||
            # (over 40 seeds the difference stayed below 1.1e-13 ||A||).
            assert error < 3e-13 * max(1.0, norm), (n, triangular, norm, error)


def test_the_comparison_takes_every_degree(monkeypatch: pytest.MonkeyPatch) -> None:
    taken: collections.Counter[int] = collections.Counter()
    low, high = matrix_exponential._pade_low, matrix_exponential._pade_13

    def counted_low(a: np.ndarray, identity: np.ndarray, degree: int) -> np.ndarray:
        taken[degree] += 1
        return low(a, identity, degree)

    def counted_13(a: np.ndarray, identity: np.ndarray) -> np.ndarray:
        taken[13] += 1
        return high(a, identity)

    monkeypatch.setattr(matrix_exponential, '_pade_low', counted_low)
    monkeypatch.setattr(matrix_exponential, '_pade_13', counted_13)
    for norm in _branch_norms():
        test_random_matrices_agree_with_scipy(norm)
    assert set(taken) == set(THETA), taken


def test_the_oscillator_step_is_exact_to_about_an_ulp() -> None:
    # The plant's kind of matrix, [[0, T], [-w^2 T, 0]]: its 1-norm w^2 T is large, its
    # powers shrink as (w T)^k, so the powers' bound takes a low degree.
    period = 1e-3
    for w in (math.sqrt(1700.0), math.sqrt(4000.0)):
        result = expm([[0.0, period], [-w * w * period, 0.0]])
        cos, sin = math.cos(w * period), math.sin(w * period)
        exact = np.array([[cos, sin / w], [-w * sin, cos]])
        error = np.linalg.norm(result - exact, 1) / np.linalg.norm(exact, 1)
        assert error <= 2.0**-52, (w, error)  # two units of roundoff, normwise


def test_exponential_of_minus_a_is_the_inverse() -> None:
    rng = np.random.default_rng(3)
    a = rng.standard_normal((6, 6)) * 2.0
    forward, backward = expm(a), expm(-a)
    scale = np.linalg.norm(forward, 1) * np.linalg.norm(backward, 1)
    np.testing.assert_allclose(forward @ backward, np.eye(6), rtol=0, atol=1e-14 * scale)


@pytest.mark.parametrize(('value', 'words'), [
    (np.ones((2, 3)), 'square matrix, got shape (2, 3)'),
    (np.ones(3), 'square matrix, got shape (3,)'),
    ([[1.0, np.nan], [0.0, 1.0]], 'finite entries'),
    ([[np.inf]], 'finite entries'),
])
def test_bad_input_is_refused(value: object, words: str) -> None:
    with pytest.raises(ValueError, match=re.escape(words)):
        expm(value)  # type: ignore[arg-type]
