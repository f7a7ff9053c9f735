"""The supervisor while tracking (tracking.mode track), on closed-form chirps.

The responses fed to the supervisor are written down here: x_a = A cos(theta(t)),
x_p = a cos(theta(t)) and the excitation F sin(theta(t)), with theta the phase of a
piecewise-linear frequency profile (a ramp, a step). The pair it must retune to is (8)
of the nominal values at the true frequency, from the paper's own formula
(:func:`dr_adaptation.tuning.tuned_pair`, tested against published values), and the
branch tuning.branch auto must pick is the one the spectrum (5) calls more stable.
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from dr_adaptation.config import SupervisorConfig
from dr_adaptation.spectrum import coupled_spectrum
from dr_adaptation.supervisor import EventKind, State, Supervisor
from dr_adaptation.tuning import tuned_pair

FS = 1000.0
F0 = 7.5
NOMINAL = {'absorber_mass': 0.52, 'absorber_stiffness': 780.0, 'absorber_damping': 1.3,
           'ground_stiffness': 45.0, 'ground_damping': 0.25, 'frequency_hz': F0}


def config(**sections) -> SupervisorConfig:
    base = {
        'sample_rate_hz': FS, 'nominal': dict(NOMINAL),
        # No correction within these runs: the pair follows f^ alone.
        'schedule': {'dr_on_time': 5.0, 'correction_start_time': 100.0},
        'safety': {'max_displacement': 0.0},
        'tracking': {'mode': 'track', 'reference': 'excitation'},
    }
    for name, values in sections.items():
        base.setdefault(name, {}).update(values)
    return SupervisorConfig.model_validate(base)


def ramp(rate: float, start: float):
    """f(t) = F0, then F0 + rate (t - start): the frequency and the phase theta(t)."""
    def frequency(t):
        return F0 + rate * np.maximum(np.asarray(t, dtype=float) - start, 0.0)

    def phase(t):
        t = np.asarray(t, dtype=float)
        late = np.maximum(t - start, 0.0)
        return 2 * math.pi * (F0 * t + 0.5 * rate * late * late)
    return frequency, phase


def step(size: float, at: float):
    """f(t) = F0, then F0 (1 + size) from ``at`` on (a phase-continuous step)."""
    def frequency(t):
        return np.where(np.asarray(t, dtype=float) < at, F0, F0 * (1 + size))

    def phase(t):
        t = np.asarray(t, dtype=float)
        return 2 * math.pi * (F0 * t + F0 * size * np.maximum(t - at, 0.0))
    return frequency, phase


def drive(sup: Supervisor, phase, until: float, excitation: bool = True,
          manual_at: float | None = None):
    decisions = []
    while 0 <= sup.next_event_sample <= until * FS:
        k = sup.next_event_sample
        n = min(sup.history_length, k + 1)
        t = np.arange(k + 1 - n, k + 1) / FS
        theta = phase(t)
        force = 2.0 * np.sin(theta) if excitation else np.full(n, math.nan)
        decisions.append(sup.on_event(k, 1e-6 * np.cos(theta), 1e-4 * np.cos(theta + 0.4),
                                      force))
        if manual_at is not None and k >= manual_at * FS and sup.state is not State.MANUAL:
            decisions.append(sup.manual_pair(k, 300.0, 0.07, True))
    return decisions


def _nominal_totals() -> tuple[float, float, float]:
    return 0.52, 780.0 + 45.0, 1.3 + 0.25


def test_the_pair_follows_a_ramp_as_8_at_the_true_frequency() -> None:
    rate = 0.05
    frequency, phase = ramp(rate, 10.0)
    sup = Supervisor(config())
    decisions = drive(sup, phase, 20.0)
    on = [d for d in decisions if d.kind is EventKind.DR_ON]
    assert len(on) == 1 and on[0].pair_changed
    checked = 0
    mass, stiffness, damping = _nominal_totals()
    for d in decisions:
        if d.time < 12.0 or not d.pair_changed:
            continue
        # The pair applies until the next event: it is tuned at the middle of that time,
        # its delay lengthened by r tau^2 / (2 f) for the chirp's lag over tau.
        middle = d.time + 0.5 * (d.next_event_sample - d.sample) / FS
        f = float(frequency(middle))
        pair = tuned_pair(mass, stiffness, damping, f)
        assert d.gain == pytest.approx(pair.gain, rel=2e-4)
        assert d.delay == pytest.approx(pair.delay + rate * pair.delay**2 / (2 * f), abs=2e-6)
        checked += 1
    assert checked > 40  # about one retune a period over the 8 s of ramp
    # The reported estimate is the true frequency at the decision, with its rate.
    late = [d for d in decisions if d.time > 12.0]
    assert max(abs(d.frequency_hz - float(frequency(d.time))) for d in late) < 2e-4
    assert all(d.frequency_rate_hz_per_s == pytest.approx(rate, abs=1e-3) for d in late)


def test_a_step_is_seen_within_a_quarter_window() -> None:
    frequency, phase = step(0.02, 10.0)
    sup = Supervisor(config())
    decisions = drive(sup, phase, 14.0)
    # tracking.window 4 s: the newest second holds the step's new frequency alone.
    after = [d for d in decisions if d.time >= 11.2]
    assert after and all(abs(d.frequency_hz - F0 * 1.02) < 1e-3 for d in after)
    # ... and the pair in force is (8) there, to within the retune tolerance of f^.
    tolerance = sup.config.tracking.retune_tolerance * F0 * 1.02
    low, high = (tuned_pair(*_nominal_totals(), F0 * 1.02 + e) for e in (-tolerance, tolerance))
    assert min(low.gain, high.gain) <= sup.gain <= max(low.gain, high.gain)
    assert min(low.delay, high.delay) <= sup.delay <= max(low.delay, high.delay)


def test_no_retune_while_adaptation_is_paused_by_hand() -> None:
    _, phase = ramp(0.05, 6.0)
    sup = Supervisor(config())
    decisions = drive(sup, phase, 16.0, manual_at=10.0)
    set_by_hand = next(d for d in decisions if d.state is State.MANUAL)
    paused = [d for d in decisions if d.sample > set_by_hand.sample]
    assert paused and all(d.state is State.MANUAL for d in paused)
    assert not any(d.pair_changed for d in paused)
    assert (sup.gain, sup.delay) == (300.0, 0.07)
    assert any(d.pair_changed and d.time < 10.0 and d.kind is EventKind.MONITOR
               for d in decisions)  # it did retune before the pause


def test_without_an_excitation_channel_x_a_is_tracked_or_nothing() -> None:
    frequency, phase = ramp(0.05, 6.0)
    # auto: NaN excitation, so x_a (a clean chirp here) is tracked, exactly once the
    # 4 s window has passed the ramp's corner at 6 s.
    decisions = drive(Supervisor(config(tracking={'reference': 'auto'})), phase, 12.0,
                      excitation=False)
    late = [d for d in decisions if d.time > 10.0]
    assert max(abs(d.frequency_hz - float(frequency(d.time))) for d in late) < 2e-4
    # excitation: nothing to track; f^ stays nominal, no retune, no estimate reported.
    decisions = drive(Supervisor(config()), phase, 12.0, excitation=False)
    late = [d for d in decisions if d.time > 5.0]
    assert all(d.frequency_hz == F0 and math.isnan(d.frequency_std_hz) for d in late)
    assert not any(d.pair_changed for d in late if d.kind is EventKind.MONITOR)


def test_tracking_off_is_the_papers_scheme_on_the_same_samples() -> None:
    _, phase = ramp(0.05, 6.0)
    decisions = drive(Supervisor(config(tracking={'mode': 'off'})), phase, 12.0)
    on = [d for d in decisions if d.kind is EventKind.DR_ON][0]
    pair = tuned_pair(*_nominal_totals(), F0)
    assert (on.gain, on.delay) == (pair.gain, pair.delay)
    assert all(d.frequency_hz == F0 for d in decisions)
    assert sum(d.pair_changed for d in decisions) == 1  # the switch-on only


def _abscissa(primary, absorber, gain: float, delay: float) -> float:
    return float(coupled_spectrum(primary, absorber, gain, delay + 0.5 / FS,
                                  count=1).spectral_abscissa)


@pytest.mark.parametrize(('absorber', 'frequency'), [
    # The issue's example: 0.42 kg, 407 N/m, 1.8 N s/m at 4.2 Hz (g = 124 N/m with
    # 223 ms, or g = -124 N/m with 104 ms), on a 10 Hz primary.
    ({'absorber_mass': 0.42, 'absorber_stiffness': 380.0, 'absorber_damping': 1.5,
      'ground_stiffness': 27.0, 'ground_damping': 0.3}, 4.2),
    ({}, F0),  # the default scenario's nominal values
])
def test_branch_auto_takes_the_family_the_spectrum_calls_more_stable(absorber, frequency):
    nominal = {**NOMINAL, **absorber, 'frequency_hz': frequency,
               'primary': {'mass': 2.0, 'stiffness': 8000.0, 'damping': 4.0}}
    cfg = config(nominal=nominal, tuning={'branch': 'auto'},
                 tracking={'mode': 'off'}, safety={'model_check': False})
    sup = Supervisor(cfg)
    on = [d for d in drive(sup, ramp(0.0, 100.0)[1], 5.1) if d.kind is EventKind.DR_ON][0]
    # The two tunings of (8), written out: g e^{-j w tau} = (k - m w^2) + j w c.
    n = cfg.nominal
    w = 2 * math.pi * frequency
    z = complex(n.absorber.total_stiffness - n.absorber_mass * w * w,
                w * n.absorber.total_damping)
    positive = (abs(z), (-cmath.phase(z)) % (2 * math.pi) / w)
    negative = (-abs(z), (math.pi - cmath.phase(z)) % (2 * math.pi) / w)
    sigma = {sign: _abscissa(n.primary, n.absorber, *pair)
             for sign, pair in ((1, positive), (-1, negative))}
    better = 1 if sigma[1] <= sigma[-1] else -1
    expected = positive if better == 1 else negative
    assert (on.gain, on.delay) == pytest.approx(expected, rel=1e-9)
