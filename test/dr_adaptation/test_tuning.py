"""Tests of dr_adaptation.tuning: the tuned pair (8) and its inverse (13, 14)."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from dr_adaptation.tuning import (
    EquivalentStiffnessDamping,
    TunedPair,
    TuningError,
    equivalent_stiffness_damping,
    smallest_branch,
    tuned_pair,
    tuned_pair_branches,
)
from hypothesis import given, settings
from hypothesis import strategies as st


def _dr_residual(mass: float, stiffness: float, damping: float, frequency_hz: float,
                 pair: TunedPair) -> tuple[float, float]:
    """|m (jw)^2 + c jw + k - g exp(-jw tau)| of (7) at s = jw, and the terms' scale."""
    s = 2j * math.pi * frequency_hz
    force = pair.gain * cmath.exp(-s * pair.delay)
    residual = abs(mass * s * s + damping * s + stiffness - force)
    return residual, abs(mass * s * s) + abs(damping * s) + abs(stiffness) + abs(force)


def test_reference_desired_pair() -> None:
    # Real values of docs/physics.md, Sec. 5: m_a = 0.5, k = 800 + 50, c = 1.5 + 0.3,
    # 7.5 Hz -> g_c = 273.80 N/m, tau_c = 73.351 ms (the reference's 5 digits); the
    # pair puts jw on the DR subsystem (7), checked on its own below.
    pair = tuned_pair(0.5, 850.0, 1.8, 7.5)
    assert isinstance(pair, TunedPair)
    assert pair.gain == pytest.approx(273.80, rel=5e-5)  # 5 significant digits
    assert pair.delay == pytest.approx(73.351e-3, rel=5e-5)
    residual, scale = _dr_residual(0.5, 850.0, 1.8, 7.5, pair)
    assert residual <= 1e-13 * scale


def test_reference_nominal_pair() -> None:
    # Nominal values: m^_a = 0.52, k^ = 780 + 45, c^ = 1.3 + 0.25, f^ = 7.53 Hz.
    gain, delay = tuned_pair(0.52, 825.0, 1.55, 7.53)
    assert gain == pytest.approx(346.84, rel=5e-5)
    assert delay == pytest.approx(70.904e-3, rel=5e-5)


def test_default_branch_is_the_smallest_positive_delay() -> None:
    pair = tuned_pair(0.5, 850.0, 1.8, 7.5)
    period = 1.0 / 7.5
    assert 0.0 < pair.delay <= period
    assert smallest_branch(0.5, 850.0, 1.8, 7.5) == 1
    assert tuned_pair(0.5, 850.0, 1.8, 7.5, branch=1) == pair
    later = tuned_pair(0.5, 850.0, 1.8, 7.5, branch=3)
    assert later.gain == pair.gain
    assert later.delay == pytest.approx(pair.delay + 2.0 * period, rel=1e-14)
    with pytest.raises(TuningError, match='branch must be an integer >= 1'):
        tuned_pair(0.5, 850.0, 1.8, 7.5, branch=0)


def test_negative_total_damping_uses_branch_zero() -> None:
    # A corrected nominal damping can come out negative (it absorbs delay errors).
    assert smallest_branch(0.5, 850.0, -0.2, 7.5) == 0
    pair = tuned_pair(0.5, 850.0, -0.2, 7.5)
    assert 0.0 < pair.delay < 0.5 / 7.5
    residual, scale = _dr_residual(0.5, 850.0, -0.2, 7.5, pair)
    assert residual < 1e-13 * scale


def test_passive_absorber_already_tuned() -> None:
    frequency_hz = 7.5
    stiffness = 0.5 * (2.0 * math.pi * frequency_hz) ** 2  # k = m w^2, c = 0
    pair = tuned_pair(0.5, stiffness, 0.0, frequency_hz)
    assert pair.gain == pytest.approx(0.0, abs=1e-12)
    assert pair.delay == pytest.approx(1.0 / frequency_hz, rel=1e-14)


def test_branches() -> None:
    pairs = tuned_pair_branches(0.5, 850.0, 1.8, 7.5, 4)
    assert len(pairs) == 4
    assert pairs[0] == tuned_pair(0.5, 850.0, 1.8, 7.5)
    for index, pair in enumerate(pairs):
        assert pair == tuned_pair(0.5, 850.0, 1.8, 7.5, branch=1 + index)
    with pytest.raises(TuningError, match='count'):
        tuned_pair_branches(0.5, 850.0, 1.8, 7.5, 0)


masses = st.floats(0.01, 100.0)
stiffnesses = st.floats(-1e3, 1e6)
dampings = st.floats(-5.0, 500.0)
frequencies = st.floats(0.1, 500.0)


@settings(max_examples=200, deadline=None)
@given(masses, stiffnesses, dampings, frequencies, st.integers(0, 4))
def test_tuned_pair_puts_j_omega_on_the_dr_subsystem(mass: float, stiffness: float,
                                                     damping: float, frequency_hz: float,
                                                     extra_branches: int) -> None:
    branch = smallest_branch(mass, stiffness, damping, frequency_hz) + extra_branches
    pair = tuned_pair(mass, stiffness, damping, frequency_hz, branch=branch)
    assert pair.gain >= 0.0
    assert pair.delay > 0.0
    residual, scale = _dr_residual(mass, stiffness, damping, frequency_hz, pair)
    # Rounding of w tau (up to ~5 periods, ~30 rad) and of the terms: a few 1e-15
    # relative; 1e-12 leaves room without hiding a wrong sign or branch (O(1) errors).
    assert residual <= 1e-12 * scale


@settings(max_examples=200, deadline=None)
@given(masses, stiffnesses, dampings, frequencies, st.integers(0, 3))
def test_equivalent_stiffness_damping_inverts_the_tuning(mass: float, stiffness: float,
                                                         damping: float, frequency_hz: float,
                                                         extra_branches: int) -> None:
    branch = smallest_branch(mass, stiffness, damping, frequency_hz) + extra_branches
    pair = tuned_pair(mass, stiffness, damping, frequency_hz, branch=branch)
    equivalent = equivalent_stiffness_damping(mass, pair.gain, pair.delay, frequency_hz)
    assert isinstance(equivalent, EquivalentStiffnessDamping)
    omega = 2.0 * math.pi * frequency_hz
    # Absolute errors relative to the size of the terms of (12).
    scale = mass * omega * omega + abs(stiffness) + pair.gain
    assert abs(equivalent.stiffness - stiffness) <= 1e-12 * scale
    assert abs(equivalent.damping - damping) * omega <= 1e-12 * scale


@settings(max_examples=100, deadline=None)
@given(masses, st.floats(1.0, 1e4), st.floats(1e-4, 0.5), frequencies)
def test_tuning_the_equivalent_values_returns_the_pair(mass: float, gain: float,
                                                       delay: float,
                                                       frequency_hz: float) -> None:
    stiffness, damping = equivalent_stiffness_damping(mass, gain, delay, frequency_hz)
    omega = 2.0 * math.pi * frequency_hz
    period = 2.0 * math.pi / omega
    pair = tuned_pair(mass, stiffness, damping, frequency_hz)
    # k - m w^2 cancels: the absolute error of g e^{-j w tau} is rounding of the terms.
    scale = mass * omega * omega + gain
    assert abs(pair.gain - gain) <= 1e-12 * scale
    # (8) returns the smallest positive delay of the branch family: tau mod period.
    wrapped = math.remainder(pair.delay - delay, period)
    assert abs(wrapped) * omega * gain <= 1e-12 * scale


def test_equivalent_values_are_what_a_time_domain_fit_of_the_delayed_force_gives() -> None:
    # The realised nominal pair of the default scenario (0.95 g_n, tau_n + 0.8 ms) seen
    # by the real absorber at 7.5 Hz, eqs. (13, 14): the lumped errors of Sec. 4.1.
    # Independent of the phasor formula: on x_a(t) = cos(w t) the absorber equation
    # m x'' + c x' + k x = g x(t - tau) must hold at every t; (k, c) are the least-squares
    # fit of that equation over one period of samples (x'' = -w^2 x, x' = -w sin(w t)).
    gain, delay = tuned_pair(0.52, 825.0, 1.55, 7.53)
    g, tau, mass, omega = 0.95 * gain, delay + 0.8e-3, 0.5, 2.0 * math.pi * 7.5
    t = np.linspace(0.0, 2.0 * math.pi / omega, 257)[:-1]
    x, velocity = np.cos(omega * t), -omega * np.sin(omega * t)
    force = g * np.cos(omega * (t - tau))  # the delayed feedback force on the absorber
    (k_fit, c_fit), *_ = np.linalg.lstsq(np.column_stack([x, velocity]),
                                         force + mass * omega**2 * x, rcond=None)
    k_eq, c_eq = equivalent_stiffness_damping(mass, g, tau, 7.5)
    assert k_eq == pytest.approx(k_fit, rel=1e-12)
    assert c_eq == pytest.approx(c_fit, rel=1e-12)
    assert c_eq > 0.0  # the delay is within half a period: the force adds damping


@pytest.mark.parametrize(('arguments', 'name'), [
    ((-0.5, 850.0, 1.8, 7.5), 'mass'),
    ((0.0, 850.0, 1.8, 7.5), 'mass'),
    ((math.nan, 850.0, 1.8, 7.5), 'mass'),
    ((0.5, math.nan, 1.8, 7.5), 'stiffness'),
    ((0.5, math.inf, 1.8, 7.5), 'stiffness'),
    ((0.5, 850.0, math.nan, 7.5), 'damping'),
    ((0.5, 850.0, 1.8, 0.0), 'frequency_hz'),
    ((0.5, 850.0, 1.8, -7.5), 'frequency_hz'),
    ((0.5, 850.0, 1.8, math.nan), 'frequency_hz'),
    ((0.5, 850.0, 1.8, 'fast'), 'frequency_hz'),
])
def test_bad_input_is_rejected_naming_the_field(arguments: tuple, name: str) -> None:
    with pytest.raises(TuningError, match=name):
        tuned_pair(*arguments)
    with pytest.raises(TuningError, match=name):
        tuned_pair_branches(*arguments, 2)
    assert issubclass(TuningError, ValueError)


def test_bad_branch_type() -> None:
    with pytest.raises(TuningError, match='branch'):
        tuned_pair(0.5, 850.0, 1.8, 7.5, branch=1.5)  # type: ignore[arg-type]
    with pytest.raises(TuningError, match='branch'):
        tuned_pair(0.5, 850.0, 1.8, 7.5, branch=True)  # type: ignore[arg-type]


@pytest.mark.parametrize(('arguments', 'name'), [
    ((-0.5, 273.8, 0.07, 7.5), 'mass'),
    ((0.5, math.nan, 0.07, 7.5), 'gain'),
    ((0.5, 273.8, -0.07, 7.5), 'delay'),
    ((0.5, 273.8, math.nan, 7.5), 'delay'),
    ((0.5, 273.8, 0.07, 0.0), 'frequency_hz'),
])
def test_equivalent_bad_input(arguments: tuple, name: str) -> None:
    with pytest.raises(TuningError, match=name):
        equivalent_stiffness_damping(*arguments)
