"""The free-response monitor on closed-form signals: a forced sinusoid plus e^{s t} terms.

Each signal is written out, so the expected residual and growth rate are known without
the code under test: a pure sinusoid at a frequency near f^ leaves (to second order) no
residual; a free mode c e^{sigma t} cos(w_d t) away from f^ leaves a residual whose log
grows at sigma exactly (whole periods, constant w_d); the decision follows its sign.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from dr_adaptation.free_response import (
    FreeResponseMonitor,
    block_basis,
    block_residuals,
    log_slope,
    orthonormal_basis,
)

FS = 1000.0
F_HAT = 8.0  # 125 samples a block


def monitor(**options):
    settings = {'growth_factor': 3.0, 'min_periods': 10, 'floor': 0.05,
                'max_amplification': 2.0}
    settings.update(options)
    return FreeResponseMonitor(FS, F_HAT, **settings)


def signal(n, forced=1e-4, free=0.0, sigma=0.0, free_hz=13.0, forced_hz=F_HAT):
    t = np.arange(n) / FS
    return (forced * np.cos(2 * math.pi * forced_hz * t + 0.3)
            + free * np.exp(sigma * t) * np.cos(2 * math.pi * free_hz * t))


def feed(mon, x, every=375, passive_peak=1e-4):
    """Feed x as events every ``every`` samples, from a pair change at sample 0."""
    mon.set_passive_peak(passive_peak)
    mon.start_segment(0)
    out = []
    for k in range(every - 1, x.size, every):
        mon.update(k, x[:k + 1][-(every + mon.history_needed):])
        out.append((k, mon.assess(every / FS)))
    return out


def test_the_basis_fit_leaves_nothing_of_the_forced_harmonic_and_its_frequency_error():
    q = orthonormal_basis(block_basis(125, FS, F_HAT))
    t = np.arange(125) / FS
    exact = 1e-4 * np.cos(2 * math.pi * F_HAT * t + 1.0) + 3e-6
    assert block_residuals(exact[None, :], q)[0] < 1e-12 * 1e-4  # round-off only
    # 0.8 % off in frequency: the first-order terms take the drift; what is left is of
    # second order, (dw T)^2 ~ (2 pi 0.008)^2 = 2.5e-3 of the amplitude at most.
    detuned = 1e-4 * np.cos(2 * math.pi * F_HAT * 1.008 * t + 1.0)
    assert block_residuals(detuned[None, :], q)[0] < 2.5e-3 * 1e-4
    # and it is of second order: half the error, a quarter of the residual.
    half = 1e-4 * np.cos(2 * math.pi * F_HAT * 1.004 * t + 1.0)
    ratio = block_residuals(half[None, :], q)[0] / block_residuals(detuned[None, :], q)[0]
    assert ratio == pytest.approx(0.25, abs=0.02)


def test_log_slope_is_the_least_squares_slope():
    t = np.linspace(0.0, 1.0, 11)
    slope, error = log_slope(t, 2.5 * t - 1.0)
    assert slope == pytest.approx(2.5, rel=1e-12) and error < 1e-12
    noisy = 2.5 * t + np.tile([0.1, -0.1], 6)[:11]
    slope, error = log_slope(t, noisy)
    reference = np.polyfit(t, noisy, 1)[0]  # numpy's own least squares
    assert slope == pytest.approx(reference, rel=1e-12) and error > 0


@pytest.mark.parametrize('sigma', [-0.8, -0.3])
def test_a_decaying_free_mode_is_never_a_divergence(sigma):
    x = signal(20_000, free=1e-4, sigma=sigma)
    decisions = feed(monitor(), x)
    assert not any(a.diverging for _, a in decisions)
    assert not any(a.growing for _, a in decisions)
    # The fitted rate over 10 blocks is the mode's decay rate: the residual of a mode
    # at 13 Hz is a fixed fraction of it when the blocks are whole periods of it too
    # (1000 / 13 is not whole, so a few per cent).
    rates = [a.growth_rate for _, a in decisions if math.isfinite(a.growth_rate)]
    assert rates and np.median(rates) == pytest.approx(sigma, abs=0.1)


@pytest.mark.parametrize('sigma', [0.3, 1.0])
def test_a_growing_free_mode_is_a_divergence_at_its_fitted_growth(sigma):
    x = signal(30_000, free=2e-5, sigma=sigma)
    decisions = feed(monitor(), x)
    first = next(k for k, a in decisions if a.diverging)
    a = dict(decisions)[first]
    assert a.growth_rate == pytest.approx(sigma, rel=0.15)
    # It is called when the fitted growth reached the factor 3: not before the free part
    # could have grown 3x over 10 blocks from where it was judged relevant.
    assert first / FS <= math.log(3.0) / sigma + 10 / F_HAT + 2 * 375 / FS + 1.0
    assert 'free response grew' in a.reason


def test_a_free_part_below_the_floor_is_not_judged():
    # Growing, but 1e-4 of the reference peak all along: beating at round-off level.
    x = signal(8000, free=1e-9, sigma=0.5)
    decisions = feed(monitor(), x)
    assert not any(a.growing or a.diverging for _, a in decisions)


def test_the_peak_heading_past_the_bound_stops_a_mode_at_the_excitation_frequency():
    # A growing mode at f^ itself leaves no residual; only the peaks show it.
    n = 6000
    t = np.arange(n) / FS
    x = 1e-4 * np.exp(0.8 * t) * np.cos(2 * math.pi * F_HAT * t)  # 3x in 1.4 s
    decisions = feed(monitor(), x)
    first = next(k for k, a in decisions if a.diverging)
    # Stopped before the peak exceeds 3x the reference (1e-4) at the next decision.
    assert np.abs(x[:first + 1]).max() < 3e-4
    assert 'towards' in dict(decisions)[first].reason


def test_a_steady_forced_response_near_the_reference_is_quiet():
    x = signal(20_000, forced=1.9e-4, forced_hz=F_HAT * 1.006)
    decisions = feed(monitor(), x)
    assert not any(a.growing or a.diverging for _, a in decisions)
