"""Tests of dr_adaptation.tracking (the chirp fit (T1), the model (T3)) and pair_from_phasor.

References: closed-form chirps, the Cramer-Rao-consistent spread of a Monte Carlo run,
the steady state of the 2DOF plant (1) solved here as a 2x2 complex linear system, and
the two tunings of the issue's example (m_a = 0.42 kg, k_a = 407 N/m, c_a = 1.8 N s/m at
4.2 Hz: g = 124 N/m with tau = 223 ms, or g = -124 N/m with tau = 104 ms).
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from dr_adaptation.frequency import FrequencyError
from dr_adaptation.tracking import PhasorModel, PhasorPoint, estimate_chirp
from dr_adaptation.tuning import TuningError, pair_from_phasor, tuned_pair

FS = 1000.0


def _chirp(f0: float, rate: float, n: int, amplitude: float = 1e-4, phase: float = 0.3,
           offset: float = 2e-6) -> np.ndarray:
    t = np.arange(n) / FS
    return offset + amplitude * np.cos(2 * math.pi * (f0 * t + 0.5 * rate * t * t) + phase)


@pytest.mark.parametrize(('f0', 'rate'), [(7.5, 0.0), (7.5, 0.05), (12.0, -0.2), (3.0, 0.01)])
def test_chirp_fit_recovers_the_frequency_at_the_window_end(f0: float, rate: float) -> None:
    n = 4000
    estimate = estimate_chirp(_chirp(f0, rate, n), FS)
    end = f0 + rate * (n - 1) / FS  # the instantaneous frequency of the last sample
    assert estimate.frequency_hz == pytest.approx(end, abs=1e-9)
    assert estimate.rate_hz_per_s == pytest.approx(rate, abs=1e-9)
    assert estimate.residual < 1e-8
    assert estimate.amplitude == pytest.approx(1e-4, rel=1e-8)


def test_chirp_standard_error_matches_the_spread_of_noisy_fits() -> None:
    # 300 noisy windows: the reported standard error is the spread of the estimates.
    rng = np.random.default_rng(7)
    n, f0, rate, sigma = 2000, 7.5, 0.05, 1e-5
    clean = _chirp(f0, rate, n)
    errors, reported = [], []
    for _ in range(300):
        estimate = estimate_chirp(clean + rng.normal(0.0, sigma, n), FS, guess_hz=f0)
        errors.append(estimate.frequency_hz - (f0 + rate * (n - 1) / FS))
        reported.append(estimate.std_error_hz)
    spread = float(np.std(errors))
    assert abs(float(np.mean(errors))) < 3 * spread / math.sqrt(300) + 1e-12  # unbiased
    assert spread == pytest.approx(float(np.median(reported)), rel=0.2)


def test_chirp_fit_rejects_short_and_flat_windows() -> None:
    with pytest.raises(FrequencyError, match='periods'):
        estimate_chirp(_chirp(2.0, 0.0, 500), FS, guess_hz=2.0)  # one period
    with pytest.raises(FrequencyError, match='flat'):
        estimate_chirp(np.ones(1000), FS)
    bad = _chirp(7.5, 0.0, 1000)
    bad[10] = math.nan
    with pytest.raises(FrequencyError, match='finite'):
        estimate_chirp(bad, FS, guess_hz=7.5)


def _cancelling_phasor(k: float, m: float, c: float, scale: float, delay: float,
                       frequency_hz: float) -> complex:
    """Z* of (T3), written out from (T2): D(w) = s e^{-j w d} Z*."""
    w = 2 * math.pi * frequency_hz
    return complex(k - m * w * w, w * c) * cmath.exp(1j * w * delay) / scale


def _steady_x_p(pair: tuple[float, float], scale: float, extra_delay: float,
                frequency_hz: float) -> complex:
    """X_p / F of the default plant (1) with the DR (2) realised as (s g, tau + d).

    Solved independently of the tuning code: the two equations of motion at s = j w,
    [k_p + k_a - m_p w^2 + j w (c_p + c_a), -(k_a + j w c_a)] [X_p]   [F]
    [-(k_a + j w c_a), k - m_a w^2 + j w c - s g e^{-j w (tau + d)}] [X_a] = [0].
    """
    m_p, k_p, c_p, m_a, k_a, c_a, k_g, c_g = 2.0, 8000.0, 4.0, 0.5, 800.0, 1.5, 50.0, 0.3
    s = 2j * math.pi * frequency_hz
    gain, delay = pair
    coupling = k_a + s * c_a
    matrix = np.array([
        [k_p + m_p * s * s + c_p * s + coupling, -coupling],
        [-coupling, m_a * s * s + (c_a + c_g) * s + k_a + k_g
         - scale * gain * cmath.exp(-s * (delay + extra_delay))]])
    return complex(np.linalg.solve(matrix, np.array([1.0, 0.0]))[0])


@pytest.mark.parametrize('negative', [False, True])
@pytest.mark.parametrize('frequency_hz', [6.5, 7.5, 8.5])
def test_the_cancelling_phasor_cancels_x_p_with_actuator_errors(negative: bool,
                                                                frequency_hz: float) -> None:
    # (T3) with the default plant's real absorber and actuator errors s = 0.95,
    # d = 0.8 ms: the pair from Z* leaves no x_p at w, on either family of (8).
    scale, extra = 0.95, 0.8e-3
    z = _cancelling_phasor(850.0, 0.5, 1.8, scale, extra, frequency_hz)
    pair = pair_from_phasor(z, frequency_hz, negative=negative)
    passive = abs(_steady_x_p((0.0, 0.0), scale, extra, frequency_hz))
    assert abs(_steady_x_p(pair, scale, extra, frequency_hz)) < 1e-10 * passive
    # The same model through PhasorModel: K = k/s, M = m_a/s, C = c/s, d.
    model = PhasorModel(850.0 / scale, 0.5 / scale, 1.8 / scale, extra, 0.5, 0.05, 0.002, 0.002)
    assert model.phasor(frequency_hz) == pytest.approx(z, rel=1e-12)


def test_pair_from_phasor_gives_both_tunings_of_the_example() -> None:
    # The example: 0.42 kg, 407 N/m, 1.8 N s/m at 4.2 Hz.
    w = 2 * math.pi * 4.2
    z = complex(407.0 - 0.42 * w * w, w * 1.8)
    positive = pair_from_phasor(z, 4.2)
    negative = pair_from_phasor(z, 4.2, negative=True)
    assert positive.gain == pytest.approx(124.0, abs=0.5)
    assert positive.delay == pytest.approx(0.223, abs=5e-4)
    assert negative.gain == pytest.approx(-124.0, abs=0.5)
    assert negative.delay == pytest.approx(0.104, abs=5e-4)
    # g e^{-j w tau} = Z on both, and the positive family is (8) itself.
    for pair in (positive, negative):
        assert pair.gain * cmath.exp(-1j * w * pair.delay) == pytest.approx(z, rel=1e-12)
    assert tuple(positive) == pytest.approx(tuple(tuned_pair(0.42, 407.0, 1.8, 4.2)),
                                            rel=1e-12)


def test_pair_from_phasor_keeps_the_delay_continuous_across_a_wrap() -> None:
    # arg Z passes 0 downwards (w tau = -arg Z mod 2 pi goes from just below 2 pi to
    # just above 0): the smallest positive delay drops by a period, near_delay does not.
    frequency = 7.5
    period = 1 / frequency
    before = pair_from_phasor(cmath.rect(300.0, 1e-3), frequency)
    after = pair_from_phasor(cmath.rect(300.0, -1e-3), frequency)
    assert after.delay - before.delay == pytest.approx(-period, rel=1e-3)
    kept = pair_from_phasor(cmath.rect(300.0, -1e-3), frequency, near_delay=before.delay)
    assert kept.delay - before.delay == pytest.approx(2e-3 / (2 * math.pi * frequency),
                                                      rel=1e-6)
    with pytest.raises(TuningError, match='phasor'):
        pair_from_phasor(complex(math.nan, 0.0), frequency)
    with pytest.raises(TuningError, match='frequency_hz'):
        pair_from_phasor(1.0, 0.0)


def _nominal_model() -> PhasorModel:
    return PhasorModel.nominal(825.0, 0.52, 1.55, mass_std=0.052, delay_std=0.002,
                               band=0.002)


def test_one_point_is_the_papers_correction() -> None:
    # A point at one frequency: K and C move to it, M and d stay at the prior, so the
    # model's totals there are the point's, as the paper's step (18) makes them.
    w = 2 * math.pi * 7.5
    point = complex(850.0 - 0.52 * w * w, w * 1.9)
    model = _nominal_model().with_point(PhasorPoint(7.5, point, 1.0))
    assert model.phasor(7.5) == pytest.approx(point, rel=1e-9)
    assert model.mass == pytest.approx(0.52, rel=1e-9)
    assert model.delay == pytest.approx(0.0, abs=1e-12)
    assert model.equivalent_totals(7.5, 0.52) == pytest.approx((850.0, 1.9), rel=1e-9)


def test_points_at_several_frequencies_identify_mass_and_delay() -> None:
    # Exact points of (T3) for the default plant's errors at three frequencies:
    # the fit finds K = k/s, M = m_a/s, C = c/s and d, the prior notwithstanding.
    scale, extra = 0.95, 0.8e-3
    model = _nominal_model()
    for frequency in (7.0, 7.5, 8.0, 8.5):
        z = _cancelling_phasor(850.0, 0.5, 1.8, scale, extra, frequency)
        model = model.with_point(PhasorPoint(frequency, z, 1e-4 * abs(z)))
    assert model.stiffness == pytest.approx(850.0 / scale, rel=1e-4)
    assert model.mass == pytest.approx(0.5 / scale, rel=1e-4)
    assert model.damping == pytest.approx(1.8 / scale, rel=1e-3)
    assert model.delay == pytest.approx(extra, rel=1e-3)
    # ... and so predicts Z* at a frequency it has no point at.
    z = _cancelling_phasor(850.0, 0.5, 1.8, scale, extra, 9.0)
    assert abs(model.phasor(9.0) - z) < 1e-3 * abs(z)


def test_a_new_point_replaces_the_one_in_its_band() -> None:
    model = _nominal_model()
    model = model.with_point(PhasorPoint(7.5, complex(-300.0, 80.0), 1.0))
    model = model.with_point(PhasorPoint(7.505, complex(-290.0, 80.0), 1.0))  # 0.07 %
    assert len(model.points) == 1
    assert model.points[0].frequency_hz == 7.505
    model = model.with_point(PhasorPoint(7.6, complex(-320.0, 82.0), 1.0))
    assert len(model.points) == 2
