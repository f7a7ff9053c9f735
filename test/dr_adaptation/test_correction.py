"""The correction functions against closed forms of the physics reference."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from dr_adaptation.correction import (
    cycle_mismatch,
    fourier_coefficient,
    measured_transfer,
    recursive_step,
    rms,
    single_step,
)

FS = 1000.0


def sampled_cosine(amplitude, frequency_hz, phase, n, first=0):
    t = np.arange(first, first + n) / FS
    return amplitude * np.cos(2 * math.pi * frequency_hz * t + phase)


def test_fourier_coefficient_of_whole_cycles_is_half_the_phasor_times_n():
    # 8 Hz at 1 kHz: 125 samples a period; over whole periods the negative-frequency
    # image sums to zero exactly, leaving N/2 * A e^{j phi}.
    n = 3 * 125
    x = sampled_cosine(2.5, 8.0, 0.7, n)
    expected = n / 2 * 2.5 * cmath.exp(0.7j)
    assert fourier_coefficient(x, FS, 8.0) == pytest.approx(expected, rel=1e-12)


def test_measured_transfer_is_the_phasor_ratio_and_independent_of_the_time_origin():
    n = 3 * 125
    x_p = sampled_cosine(1e-4, 8.0, 0.2, n, first=5000)
    x_a = sampled_cosine(3e-3, 8.0, -1.1, n, first=5000)
    g = measured_transfer(x_a, x_p, FS, 8.0)
    assert g == pytest.approx(30.0 * cmath.exp(-1.3j), rel=1e-12)


def test_measured_transfer_without_excitation_is_nan_not_an_error():
    g = measured_transfer(np.zeros(10), np.zeros(10), FS, 8.0)
    assert math.isnan(g.real) and math.isnan(g.imag)


def test_recursive_step_is_exact_when_the_coupling_is_known():
    # (15): G = (k_a + j w c_a) / (Dk + j w Dc). With k^_a = k_a, c^_a = c_a the main
    # terms (28) are the exact solution: dk = Dk, dc = Dc.
    k_a, c_a, f = 800.0, 1.5, 7.5
    w = 2 * math.pi * f
    dk_true, dc_true = 37.0, -0.42
    g = complex(k_a, w * c_a) / complex(dk_true, w * dc_true)
    result = recursive_step(g, 825.0, 1.55, k_a, c_a, f)
    assert result.dk == pytest.approx(dk_true, rel=1e-12)
    assert result.dc == pytest.approx(dc_true, rel=1e-12)
    assert result.k_hat == pytest.approx(825.0 + dk_true, rel=1e-14)
    assert result.c_hat == pytest.approx(1.55 + dc_true, rel=1e-14)


def test_recursive_step_vanishes_at_complete_suppression():
    # G^ -> infinity (x_p -> 0) is the fixed point (27).
    result = recursive_step(complex(1e15, 1e15), 825.0, 1.55, 780.0, 1.3, 7.53)
    assert abs(result.dk) < 1e-10 and abs(result.dc) < 1e-12


def test_single_step_identifies_the_coupling_when_all_else_is_nominal():
    # G from (10) with the real coupling and the nominal everything else; (11) then
    # recovers k_a and c_a exactly.
    m, k_g, c_g, f = 0.52, 45.0, 0.25, 7.53
    k_a, c_a = 812.0, 1.7
    w = 2 * math.pi * f
    gain, delay = 346.84, 0.070904
    force = gain * cmath.exp(-1j * w * delay)
    g = complex(k_a, w * c_a) / (complex(k_a + k_g - m * w * w, w * (c_a + c_g)) - force)
    result = single_step(g, gain, delay, m, k_g, c_g, f)
    assert result.k_hat == pytest.approx(k_a + k_g, rel=1e-12)
    assert result.c_hat == pytest.approx(c_a + c_g, rel=1e-10)
    # dk, dc are measured from the totals the pair realises at w (eq. 12).
    assert result.dk == pytest.approx(k_a + k_g - (force.real + m * w * w), rel=1e-10)


def test_rms_of_a_sine_over_whole_cycles():
    assert rms(sampled_cosine(2.0, 8.0, 0.3, 250)) == pytest.approx(math.sqrt(2.0), rel=1e-12)
    assert math.isnan(rms([]))


def test_cycle_mismatch_of_a_steady_sine_is_small_for_a_non_integer_period():
    f = 7.53  # 132.8 samples a period
    x = sampled_cosine(1.0, f, 0.4, 400)
    # Linear interpolation error of a sine: at most (w T)^2 / 8 relative.
    assert cycle_mismatch(x, FS / f) < (2 * math.pi * f / FS) ** 2 / 8


def test_cycle_mismatch_of_a_decaying_sine_matches_its_decay_per_cycle():
    f, sigma = 8.0, -2.0
    t = np.arange(400) / FS
    x = np.exp(sigma * t) * np.cos(2 * math.pi * f * t)
    ratio = math.exp(sigma / f)  # amplitude ratio of consecutive cycles
    expected = abs(1 - ratio) / math.sqrt(0.5 * (1 + ratio**2))
    assert cycle_mismatch(x, FS / f) == pytest.approx(expected, rel=1e-3)


def test_cycle_mismatch_needs_two_periods():
    with pytest.raises(ValueError, match='two periods'):
        cycle_mismatch(np.ones(100), 60.0)


def test_steps_from_a_degenerate_transfer_are_nan_not_an_error():
    # G^ = 0 (x_a = 0) for (28) and G^ = 1 for (11): inoperable, never a crash.
    assert all(math.isnan(v) for v in recursive_step(0j, 825.0, 1.55, 780.0, 1.3, 7.53))
    assert all(math.isnan(v) for v in single_step(1 + 0j, 346.84, 0.0709, 0.52, 45.0, 0.25,
                                                  7.53))
