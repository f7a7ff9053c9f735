"""Tests of dr_adaptation.frequency: FFT-started least-squares sine fits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from dr_adaptation.frequency import (
    FrequencyError,
    FrequencyEstimate,
    FrequencyMethod,
    detect_frequency,
)

RATE = 1000.0  # f_s [Hz], as the default scenario


def _sine(frequency_hz: float, n: int, amplitude: float = 1.0, phase: float = 0.4,
          offset: float = 0.0) -> np.ndarray:
    t = np.arange(n) / RATE
    return offset + amplitude * np.sin(2.0 * math.pi * frequency_hz * t + phase)


@pytest.mark.parametrize(('frequency_hz', 'n'), [
    (7.5, 2000),  # the default excitation, 2 s window
    (7.53, 2000),  # not a whole number of periods
    (7.5, 267),  # just over two periods
    (123.456, 1000),
    (450.0, 100),  # near Nyquist, few samples
    (3.0, 8000),  # long window
])
def test_pure_sine(frequency_hz: float, n: int) -> None:
    estimate = detect_frequency(_sine(frequency_hz, n, amplitude=1.7, offset=0.3), RATE)
    assert isinstance(estimate, FrequencyEstimate)
    assert estimate.method is FrequencyMethod.SINE_FIT
    assert estimate.frequency_hz == pytest.approx(frequency_hz, rel=1e-6)  # the brief's bound
    assert abs(estimate.frequency_hz - frequency_hz) < 1e-10 * frequency_hz  # reached
    assert estimate.amplitude == pytest.approx(1.7, rel=1e-9)
    assert estimate.std_error_hz < 1e-10 * frequency_hz


def test_noisy_sine_error_matches_the_standard_error() -> None:
    frequency_hz, n, noise = 7.5, 2000, 0.1
    # Cramer-Rao bound of a real sinusoid's frequency in white noise (Kay 1993, 3.11).
    bound = math.sqrt(24.0) * noise * RATE / (2.0 * math.pi * math.sqrt(n * (n * n - 1.0)))
    z_scores, errors = [], []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        signal = _sine(frequency_hz, n, phase=rng.uniform(0.0, 2.0 * math.pi))
        estimate = detect_frequency(signal + noise * rng.standard_normal(n), RATE)
        assert estimate.method is FrequencyMethod.SINE_FIT
        errors.append(estimate.std_error_hz)
        z_scores.append((estimate.frequency_hz - frequency_hz) / estimate.std_error_hz)
    z = np.array(z_scores)
    # Each error within a few standard errors; over 40 seeds the RMS z-score is 1 with a
    # sampling spread of about 1/sqrt(80) = 0.11, so [0.7, 1.35] is a 3-sigma band.
    assert np.all(np.abs(z) < 4.0)
    assert 0.7 < float(np.sqrt(np.mean(z * z))) < 1.35
    # The fit's standard error is the bound (the estimator is efficient at this SNR).
    assert np.mean(errors) == pytest.approx(bound, rel=0.05)


def test_two_tones_find_the_dominant_one() -> None:
    n = 2000
    for other_hz in (9.0, 23.0, 50.0):
        signal = _sine(7.5, n) + _sine(other_hz, n, amplitude=0.3, phase=1.0)
        estimate = detect_frequency(signal, RATE)
        # The other tone biases the single-sine fit by at most ~1e-2 Hz here (measured
        # 1e-3 to 9e-3 Hz); 0.02 Hz is 4 % of the 0.5 Hz bin and 0.3 % of f.
        assert estimate.frequency_hz == pytest.approx(7.5, abs=0.02)
        assert estimate.amplitude == pytest.approx(1.0, abs=0.01)


def test_dominant_tone_wins_when_it_is_not_first() -> None:
    n = 2000
    signal = 0.2 * _sine(7.5, n) + _sine(31.0, n, phase=2.0)
    assert detect_frequency(signal, RATE).frequency_hz == pytest.approx(31.0, abs=0.02)


@pytest.mark.parametrize(('signal', 'rate', 'match'), [
    (np.ones(100), RATE, 'flat'),
    (np.zeros(100), RATE, 'flat'),
    (np.full(100, 0.1), RATE, 'flat'),
    (_sine(7.5, 7), RATE, 'at least 8 samples'),
    (_sine(7.5, 200), RATE, 'too short'),  # 1.5 periods
    (np.where(np.arange(500) == 17, np.nan, _sine(7.5, 500)), RATE, 'sample 17'),
    (np.append(_sine(7.5, 500), np.inf), RATE, 'finite'),
    (np.ones((10, 10)), RATE, '1-D'),
    (_sine(7.5, 500), 0.0, 'sample_rate_hz'),
    (_sine(7.5, 500), math.nan, 'sample_rate_hz'),
    ('abc', RATE, 'signal'),
])
def test_bad_input(signal: object, rate: float, match: str) -> None:
    with pytest.raises(FrequencyError, match=match):
        detect_frequency(signal, rate)  # type: ignore[arg-type]
    assert issubclass(FrequencyError, ValueError)
