"""The correction functions against closed forms of the physics reference."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from dr_adaptation.correction import (
    cycle_mismatch,
    cycle_phasors,
    fourier_coefficient,
    harmonic_cycle_mismatch,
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


def test_cycle_phasors_are_the_complex_amplitude_at_the_start_of_the_last_cycle():
    f = 7.53
    period = FS / f
    n = 400
    x = sampled_cosine(2.0e-5, f, 0.9, n) + 3.0e-4  # a sensor offset is not part of X
    start = n - math.ceil(period)  # phase origin: the first sample of the last cycle
    expected = 2.0e-5 * cmath.exp(1j * (2 * math.pi * f * start / FS + 0.9))
    x_last, x_before = cycle_phasors(x, period)
    bound = 2.0e-5 * (2 * math.pi * f / FS) ** 2 / 8  # linear interpolation of "before"
    assert abs(x_last - expected) < 1e-12 * 2.0e-5
    assert abs(x_before - expected) < bound


def test_harmonic_mismatch_of_a_steady_sine_with_offset_is_small():
    f = 7.53
    x = sampled_cosine(1.0, f, 0.4, 400) + 0.3
    assert harmonic_cycle_mismatch(x, FS / f) < (2 * math.pi * f / FS) ** 2 / 8


@pytest.mark.parametrize('measure', [cycle_mismatch, harmonic_cycle_mismatch])
@pytest.mark.parametrize(('f', 'sigma'), [(8.0, -2.0), (7.53, -0.86), (7.53, 1.5)])
def test_both_measures_match_the_amplitude_ratio_of_consecutive_cycles(measure, f, sigma):
    # x(t) = e^{sigma t} cos(w t): x(t - T) = e^{-sigma T} x(t) exactly, so for both
    # measures the mismatch is |1 - r| / sqrt((1 + r^2) / 2), r = e^{-sigma T}.
    t = np.arange(400) / FS
    x = np.exp(sigma * t) * np.cos(2 * math.pi * f * t)
    ratio = math.exp(-sigma / f)
    expected = abs(1 - ratio) / math.sqrt(0.5 * (1 + ratio**2))
    assert measure(x, FS / f) == pytest.approx(expected, rel=2e-3)


def test_harmonic_mismatch_of_white_noise_is_sqrt_2pi_over_l_noise_over_amplitude():
    # Each least-squares cosine / sine coefficient of L samples carries noise of variance
    # 2 sigma^2 / L, so X_last - X_before is complex Gaussian with 4 sigma^2 / L per
    # part and |X_last - X_before| is Rayleigh with mean sqrt(2 pi / L) sigma. The
    # waveform measure reads about 2 sigma / A of the same noise (1.8 sigma / A here,
    # the interpolation of the cycle before averages neighbouring samples).
    f, sigma, trials = 7.53, 0.01, 400
    period = FS / f
    rng = np.random.default_rng(7)
    clean = sampled_cosine(1.0, f, 0.3, 400)
    harmonic = [harmonic_cycle_mismatch(clean + sigma * rng.standard_normal(400), period)
                for _ in range(trials)]
    waveform = [cycle_mismatch(clean + sigma * rng.standard_normal(400), period)
                for _ in range(trials)]
    expected = math.sqrt(2 * math.pi / math.ceil(period)) * sigma
    assert np.mean(harmonic) == pytest.approx(expected, rel=0.1)  # standard error 2.6 %
    assert 1.5 * sigma < np.mean(waveform) < 2.05 * sigma
    assert np.mean(waveform) / np.mean(harmonic) > 7


def test_harmonic_mismatch_sees_a_decaying_transient_near_the_excitation():
    # A 20 % transient at the rightmost root of (5) for the reference pair
    # (-0.86 +- 43.9j) beside the steady response at w^: the transient turns by
    # (43.9 - w^) T and decays by e^{-0.86 T} from one cycle to the next, so the
    # phasors differ by about 0.2 e^{sigma t} |1 - e^{-(sigma + j (43.9 - w^)) T}|.
    f = 7.53
    omega = 2 * math.pi * f
    t = np.arange(400) / FS
    x = np.cos(omega * t) + 0.2 * np.exp(-0.86 * t) * np.cos(43.9 * t)
    approx = 0.2 * math.exp(-0.86 * t[-1]) * abs(1 - cmath.exp((0.86 - 1j * (43.9 - omega)) / f))
    harmonic = harmonic_cycle_mismatch(x, FS / f)
    assert harmonic == pytest.approx(approx, rel=0.15)
    assert harmonic > 0.05  # the default threshold (30) waits for it to decay
    assert harmonic == pytest.approx(cycle_mismatch(x, FS / f), rel=0.05)


@pytest.mark.parametrize('measure', [cycle_mismatch, harmonic_cycle_mismatch])
def test_both_measures_of_a_zero_signal_are_zero(measure):
    assert measure(np.zeros(300), 132.8) == 0.0


@pytest.mark.parametrize('measure', [cycle_mismatch, harmonic_cycle_mismatch])
def test_both_measures_need_two_periods(measure):
    with pytest.raises(ValueError, match='two periods'):
        measure(np.ones(2 * 60), 60.0)


def test_steps_from_a_degenerate_transfer_are_nan_not_an_error():
    # G^ = 0 (x_a = 0) for (28) and G^ = 1 for (11): inoperable, never a crash.
    assert all(math.isnan(v) for v in recursive_step(0j, 825.0, 1.55, 780.0, 1.3, 7.53))
    assert all(math.isnan(v) for v in single_step(1 + 0j, 346.84, 0.0709, 0.52, 45.0, 0.25,
                                                  7.53))
