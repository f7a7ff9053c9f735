"""The supervisor state machine fed synthetic steady-state responses.

The responses are closed forms: x_p = A cos(w t), x_a = Re(G A e^{j w t}) with G from
(15) for the pair in force, so every decision can be checked against (8), (18), (28).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from dr_adaptation.config import SupervisorConfig
from dr_adaptation.supervisor import EventKind, State, Supervisor
from dr_adaptation.tuning import tuned_pair

FS = 1000.0
F_HAT = 8.0  # 125 samples a period: whole-cycle windows make (22) exact
W = 2 * math.pi * F_HAT
K_A, C_A = 780.0, 1.3  # nominal coupling, here equal to the real one
K_REAL, C_REAL = 870.0, 1.75  # the absorber totals the loop really has (incl. errors)


def config(**sections):
    base = {
        'sample_rate_hz': FS,
        'nominal': {'absorber_mass': 0.52, 'absorber_stiffness': K_A, 'absorber_damping': C_A,
                    'ground_stiffness': 45.0, 'ground_damping': 0.25, 'frequency_hz': F_HAT},
        'schedule': {'dr_on_time': 5.0, 'correction_start_time': 15.0},
        'correction': {'interval': 5.0, 'cycles_per_window': 3},
        # x_a = G x_p grows without bound as G^ -> inf in these synthetic responses.
        'safety': {'max_displacement': 0.0},
    }
    for name, values in sections.items():
        base.setdefault(name, {}).update(values)
    return SupervisorConfig.model_validate(base)


def transfer(k_hat, c_hat, coupling=(K_A, C_A)):
    """G of (15) when the controller is tuned with the totals k^, c^ (k_eq = k^)."""
    return complex(coupling[0], W * coupling[1]) / complex(K_REAL - k_hat, W * (C_REAL - c_hat))


def window(sup, sample, amplitude_p, g, frequency=F_HAT):
    n = min(sup.history_length, sample + 1)
    t = np.arange(sample + 1 - n, sample + 1) / FS
    phasor = amplitude_p * np.exp(1j * 2 * math.pi * frequency * t)
    return phasor.real, (g * phasor).real


def drive(sup, until, amplitude_p=lambda s, k_hat, c_hat: 1e-4, g=None, coupling=(K_A, C_A)):
    """Feed closed-form responses to every event up to sample ``until``."""
    decisions = []
    while 0 <= sup.next_event_sample <= until:
        k = sup.next_event_sample
        gk = transfer(sup.k_hat, sup.c_hat, coupling) if g is None else g
        if sup.gain == 0:
            gk = 1.0  # passive: the response does not matter for these checks
        decisions.append(sup.on_event(k, *window(sup, k, amplitude_p(k, sup.k_hat, sup.c_hat),
                                                  gk)))
    return decisions


def test_schedule_switches_on_at_dr_on_time_and_corrects_every_interval():
    sup = Supervisor(config())
    decisions = drive(sup, 30_000, coupling=(800.0, 1.5))
    on = [d for d in decisions if d.kind is EventKind.DR_ON]
    assert len(on) == 1 and on[0].sample == 4999 and on[0].pair_changed
    nominal = tuned_pair(0.52, K_A + 45.0, C_A + 0.25, F_HAT)
    assert (on[0].gain, on[0].delay) == pytest.approx((nominal.gain, nominal.delay), rel=1e-15)
    steps = [d for d in decisions if d.kind is EventKind.CORRECTION]
    assert [d.sample for d in steps] == [14999, 19999, 24999, 29999]
    assert all(d.pair_changed and d.state is State.CORRECTING for d in steps)
    # Monitoring events between them, one per data window, change nothing.
    monitors = [d for d in decisions if d.kind is EventKind.MONITOR]
    assert monitors and not any(d.pair_changed for d in monitors)


def test_first_recursive_step_is_the_closed_form_and_retunes_with_8():
    sup = Supervisor(config())
    step = next(d for d in drive(sup, 15_000) if d.kind is EventKind.CORRECTION)
    k0, c0 = K_A + 45.0, C_A + 0.25
    # With the nominal coupling equal to the real one, (28) gives Dk, Dc exactly.
    assert step.dk == pytest.approx(K_REAL - k0, rel=1e-9)
    assert step.dc == pytest.approx(C_REAL - c0, rel=1e-9)
    assert step.k_hat == pytest.approx(K_REAL, rel=1e-12)
    expected = tuned_pair(0.52, step.k_hat, step.c_hat, F_HAT)
    assert (step.gain, step.delay) == (expected.gain, expected.delay)
    assert step.g_measured == pytest.approx(transfer(k0, c0), rel=1e-9)


def test_noise_floor_holds_the_pair():
    sup = Supervisor(config(thresholds={'lower': 1e-3}))
    decisions = drive(sup, 16_000)
    step = next(d for d in decisions if d.kind is EventKind.CORRECTION)
    assert step.state is State.HOLDING_NOISE_FLOOR and not step.pair_changed
    assert '(32)' in step.reason
    on = next(d for d in decisions if d.kind is EventKind.DR_ON)
    assert (step.gain, step.delay) == (on.gain, on.delay)


def test_validity_check_31_holds_when_x_p_dominates():
    sup = Supervisor(config(thresholds={'upper': 0.5}))
    decisions = drive(sup, 16_000, g=complex(0.3, 0.1))
    step = next(d for d in decisions if d.kind is EventKind.CORRECTION)
    assert step.state is State.HOLDING and '(31)' in step.reason and not step.pair_changed


def test_steady_state_check_30_waits_one_period_at_a_time():
    # The growing response below is a divergence to the free-response test (which
    # test_free_response_* check); here only (30) is under test.
    sup = Supervisor(config(safety={'divergence_test': 'rms_trend'}))
    drive(sup, 14_000)
    # A response that grows by 20 % a cycle is not steady.
    growing = []
    while sup.next_event_sample <= 16_000:
        k = sup.next_event_sample
        n = min(sup.history_length, k + 1)
        t = np.arange(k + 1 - n, k + 1) / FS
        x = 1e-4 * np.exp(math.log(1.2) * F_HAT * (t - t[-1])) * np.cos(W * t)
        growing.append(sup.on_event(k, x, 30 * x))
    waits = [d for d in growing if d.kind is EventKind.CORRECTION]
    assert waits[0].sample == 14999 and waits[0].state is State.WAITING_STEADY_STATE
    assert waits[1].sample - waits[0].sample == 125  # one nominal period later
    assert not any(d.pair_changed for d in waits)


def test_no_excitation_makes_the_step_inoperable_and_holds():
    sup = Supervisor(config())
    decisions = drive(sup, 16_000, amplitude_p=lambda s, k, c: 0.0 if s > 10_000 else 1e-4)
    step = next(d for d in decisions if d.kind is EventKind.CORRECTION)
    assert step.state is State.INOPERABLE and not step.pair_changed
    assert sup.next_event_sample > 0  # it keeps monitoring


def rms_trend_stop():
    """Return a supervisor with the RMS-trend rule stopped by x_p growing 1.5x a window."""
    sup = Supervisor(config(safety={'growth_factor': 2.0, 'growth_windows': 4,
                                    'divergence_test': 'rms_trend'}))
    decisions = drive(sup, 12_000, amplitude_p=lambda s, k, c: (
        1e-4 * 1.5 ** ((s - 5000) / 375) if s > 5000 else 1e-4))
    return sup, decisions[-1]


def test_growth_over_consecutive_windows_stops_the_dr():
    _, stop = rms_trend_stop()
    assert stop.state is State.SAFETY_STOP and not stop.enabled and stop.pair_changed
    assert stop.next_event_sample == -1
    assert 5000 < stop.sample < 5000 + 6 * 375


def test_displacement_bound_stops_the_dr():
    sup = Supervisor(config(safety={'max_displacement': 1e-3}))
    decisions = drive(sup, 12_000, amplitude_p=lambda s, k, c: 2e-3 if s > 7000 else 1e-4)
    assert decisions[-1].state is State.SAFETY_STOP
    assert 'bound' in decisions[-1].reason


def test_strategy_off_never_corrects():
    sup = Supervisor(config(correction={'strategy': 'off'}))
    decisions = drive(sup, 30_000)
    assert not [d for d in decisions if d.kind is EventKind.CORRECTION]
    assert decisions[-1].state is State.OFF


def test_single_step_is_applied_once():
    sup = Supervisor(config(correction={'strategy': 'single_step'}))
    decisions = drive(sup, 40_000)
    steps = [d for d in decisions if d.kind is EventKind.CORRECTION]
    assert steps[0].pair_changed and steps[0].state is State.CORRECTING
    assert not any(d.pair_changed for d in steps[1:])
    # One more correction event checks the step (revert_growth), then none.
    kept = [d for d in steps if d.state is State.HOLDING]
    assert len(kept) == 1 and 'last step kept' in kept[0].reason and kept[0] is steps[-1]
    assert decisions[-1].state is State.HOLDING


def test_max_steps_limits_the_recursion():
    sup = Supervisor(config(correction={'max_steps': 2}))
    decisions = drive(sup, 40_000, coupling=(800.0, 1.5))
    assert sum(d.pair_changed for d in decisions if d.kind is EventKind.CORRECTION) == 2


def test_detected_frequency_is_used_when_the_nominal_one_is_zero():
    sup = Supervisor(config(nominal={'frequency_hz': 0.0}))
    true_f = 7.9
    decisions = []
    while sup.next_event_sample <= 5000:
        k = sup.next_event_sample
        decisions.append(sup.on_event(k, *window(sup, k, 1e-4, 1.0, frequency=true_f)))
    on = decisions[-1]
    assert on.kind is EventKind.DR_ON
    assert on.frequency_hz == pytest.approx(true_f, rel=1e-6)
    expected = tuned_pair(0.52, K_A + 45.0, C_A + 0.25, on.frequency_hz)
    assert on.gain == pytest.approx(expected.gain, rel=1e-12)


def test_event_contract_is_checked():
    sup = Supervisor(config())
    k = sup.next_event_sample
    with pytest.raises(ValueError, match='next event'):
        sup.on_event(k + 1, np.zeros(10), np.zeros(10))
    with pytest.raises(ValueError, match='newest'):
        sup.on_event(k, np.zeros(3), np.zeros(3))


def test_recursion_converges_geometrically_and_then_holds_as_converged():
    # With a real coupling (800, 1.5) unlike the nominal one (780, 1.3), the main terms
    # are not exact: each step shrinks |Dk|, |Dc| by a constant factor (19).
    sup = Supervisor(config(thresholds={'converged_step': 1e-9},
                            schedule={'dr_on_time': 1.0, 'correction_start_time': 2.0},
                            correction={'interval': 1.0}))
    decisions = drive(sup, 40_000, coupling=(800.0, 1.5))
    steps = [d for d in decisions if d.kind is EventKind.CORRECTION]
    errors = [abs(K_REAL - d.k_hat) for d in steps if d.state is State.CORRECTING]
    assert len(errors) >= 3
    ratios = [b / a for a, b in zip(errors, errors[1:], strict=False)]
    assert all(r < 0.1 for r in ratios)  # |1 - (780 + 8.2j)/(800 + 9.4j)| is about 0.03
    held = [d for d in steps if d.state is State.CONVERGED]
    assert held and not any(d.pair_changed for d in held)
    assert steps.index(held[0]) == len(errors)


def test_a_refused_pair_is_held_and_reported():
    sup = Supervisor(config())
    decisions = drive(sup, 14_998, coupling=(800.0, 1.5))
    on = next(d for d in decisions if d.kind is EventKind.DR_ON)
    k = sup.next_event_sample
    assert k == 14_999
    step = sup.on_event(k, *window(sup, k, 1e-4, transfer(sup.k_hat, sup.c_hat, (800.0, 1.5))))
    assert step.pair_changed and step.step == 1
    held = sup.refuse(step, 'the controller said no')
    assert held.state is State.HOLDING and not held.pair_changed
    assert 'the controller said no' in held.reason
    assert (held.gain, held.delay, held.k_hat, held.step) == (on.gain, on.delay, on.k_hat, 0)
    assert (sup.gain, sup.k_hat, sup.step) == (on.gain, on.k_hat, 0)
    assert sup.next_event_sample == step.next_event_sample  # the schedule goes on
    with pytest.raises(ValueError, match='only one that changed'):
        sup.refuse(held, 'twice')


def test_noise_floor_is_checked_before_the_steady_state():
    # A residual of pure noise never passes (30), but it is below the floor (32).
    sup = Supervisor(config(thresholds={'lower': 1e-5}))
    drive(sup, 14_000)
    rng = np.random.default_rng(3)
    k = sup.next_event_sample
    while k < 14_999:
        n = min(sup.history_length, k + 1)
        sup.on_event(k, 1e-6 * rng.standard_normal(n), 1e-3 * rng.standard_normal(n))
        k = sup.next_event_sample
    n = min(sup.history_length, k + 1)
    held = sup.on_event(k, 1e-6 * rng.standard_normal(n), 1e-3 * rng.standard_normal(n))
    assert held.kind is EventKind.CORRECTION and held.state is State.HOLDING_NOISE_FLOOR
    while True:  # the next attempt is T_c later, not one period as when waiting for (30)
        k = sup.next_event_sample
        n = min(sup.history_length, k + 1)
        later = sup.on_event(k, 1e-6 * rng.standard_normal(n), 1e-3 * rng.standard_normal(n))
        if later.kind is EventKind.CORRECTION:
            break
    assert later.sample == held.sample + 5000


@pytest.mark.parametrize(('measure', 'corrects'), [('waveform', False), ('harmonic', True)])
def test_harmonic_steady_state_measure_sees_through_sensor_noise(measure, corrects):
    # A steady residual of 8e-6 m RMS (step 1 on the rig) under 1e-6 m of white noise:
    # the waveform measure (30) reads about 2 sigma / A = 0.18 of noise and waits, the
    # harmonic one about sqrt(2 pi / L) sigma / A = 0.02 and takes the step.
    sup = Supervisor(config(thresholds={'steady_state_measure': measure}))
    drive(sup, 14_000)
    rng = np.random.default_rng(5)
    decision = None
    while sup.next_event_sample <= 15_500:
        k = sup.next_event_sample
        x_p, x_a = window(sup, k, 8e-6 * math.sqrt(2), transfer(sup.k_hat, sup.c_hat))
        decision = sup.on_event(k, x_p + 1e-6 * rng.standard_normal(x_p.size),
                                x_a + 1e-6 * rng.standard_normal(x_a.size))
        if decision.kind is EventKind.CORRECTION and decision.state is State.CORRECTING:
            break
    assert decision is not None
    if corrects:
        assert decision.state is State.CORRECTING and decision.sample == 14_999
    else:
        assert decision.state is State.WAITING_STEADY_STATE
        assert 'waveform cycle mismatch' in decision.reason and '(30)' in decision.reason


def test_a_step_that_leaves_a_larger_residual_is_undone():
    sup = Supervisor(config())
    decisions = drive(sup, 15_000)
    step = next(d for d in decisions if d.state is State.CORRECTING)
    nominal_pair = tuned_pair(0.52, 780.0 + 45.0, 1.3 + 0.25, F_HAT)
    # The steady residual after the step is 1.5 times the one it was computed from
    # (1e-4 m amplitude): the step did not shrink it, so it is undone at the next event.
    later = drive(sup, 20_000, amplitude_p=lambda s, k, c: 1.5e-4)
    undo = next(d for d in later if d.kind is EventKind.CORRECTION)
    assert undo.state is State.REVERTED and undo.pair_changed and undo.step == 0
    assert (undo.gain, undo.delay) == pytest.approx(nominal_pair, rel=1e-12)
    assert (undo.k_hat, undo.c_hat) == (780.0 + 45.0, 1.3 + 0.25)
    assert 'step 1 undone' in undo.reason and '1.5x' in undo.reason
    assert undo.sample == step.sample + 5000  # checked on the next steady window, T_c later
    # The next attempt starts from a fresh window and takes the step again.
    again = drive(sup, 25_000)
    retaken = next(d for d in again if d.kind is EventKind.CORRECTION)
    assert retaken.state is State.CORRECTING and retaken.step == 1
    assert retaken.k_hat == pytest.approx(step.k_hat, rel=1e-9)


def test_steps_undone_twice_in_a_row_stop_the_corrections():
    # A step that always leaves a larger residual: taken, undone, taken again, undone,
    # then no more steps (not an endless take-and-undo).
    sup = Supervisor(config())
    decisions = drive(sup, 14_999)
    bad = lambda s, k_hat, c_hat: 1e-4 if k_hat == 825.0 else 1.5e-4  # noqa: E731
    decisions += drive(sup, 60_000, amplitude_p=bad)
    events = [(d.state, d.step) for d in decisions if d.kind is EventKind.CORRECTION]
    assert events == [(State.CORRECTING, 1), (State.REVERTED, 0), (State.CORRECTING, 1),
                      (State.REVERTED, 0)]
    last_undo = [d for d in decisions if d.state is State.REVERTED][-1]
    assert '2 steps undone in a row: no more steps' in last_undo.reason
    assert decisions[-1].kind is EventKind.MONITOR and decisions[-1].state is State.HOLDING
    assert (sup.k_hat, sup.c_hat) == (825.0, 1.55)


def test_max_steps_counts_undone_steps_and_the_last_one_is_checked():
    sup = Supervisor(config(correction={'max_steps': 1}))
    decisions = drive(sup, 14_999)
    bad = lambda s, k_hat, c_hat: 1e-4 if k_hat == 825.0 else 1.5e-4  # noqa: E731
    decisions += drive(sup, 60_000, amplitude_p=bad)
    events = [(d.state, d.step) for d in decisions if d.kind is EventKind.CORRECTION]
    assert events == [(State.CORRECTING, 1), (State.REVERTED, 0)]
    assert 'no steps left' in next(d for d in decisions if d.state is State.REVERTED).reason


def test_a_refused_revert_keeps_the_step_under_check():
    sup = Supervisor(config())
    drive(sup, 14_999)
    later = drive(sup, 19_999, amplitude_p=lambda s, k, c: 1.5e-4)
    undo = next(d for d in later if d.state is State.REVERTED)
    held = sup.refuse(undo, 'controller busy')
    assert held.state is State.HOLDING and sup.step == 1 and sup.k_hat != 825.0
    again = drive(sup, 25_000, amplitude_p=lambda s, k, c: 1.5e-4)
    assert next(d for d in again if d.kind is EventKind.CORRECTION).state is State.REVERTED


@pytest.mark.parametrize(('revert_growth', 'amplitude', 'reverted'),
                         [(None, 1.15e-4, False), (None, 1.25e-4, True), (1.0, 0.9e-4, False),
                          (1.0, 1.1e-4, True), (2.0, 1.5e-4, False), (0.0, 5e-4, False)])
def test_revert_growth_sets_how_much_larger_a_residual_undoes_a_step(revert_growth, amplitude,
                                                                     reverted):
    # None: the default, 1.2 (a residual that merely did not shrink is kept).
    safety = {'max_displacement': 0.0}
    if revert_growth is not None:
        safety['revert_growth'] = revert_growth
    sup = Supervisor(config(safety=safety))
    drive(sup, 15_000)
    later = drive(sup, 20_000, amplitude_p=lambda s, k, c: amplitude)
    event = next(d for d in later if d.kind is EventKind.CORRECTION)
    assert (event.state is State.REVERTED) is reverted


def test_a_dead_absorber_sensor_and_an_undamped_nominal_do_not_crash():
    # x_a reads exactly 0: (31) fails (ratio infinite) and says so.
    sup = Supervisor(config(thresholds={'converged_step': 1e-9}))
    drive(sup, 14_998)
    k = sup.next_event_sample
    x_p, _ = window(sup, k, 1e-4, 1.0)
    held = sup.on_event(k, x_p, np.zeros_like(x_p))
    assert held.state is State.HOLDING and 'inf' in held.reason
    # c^ = 0 (no damping in the nominal model) with a convergence threshold set; the
    # nominal model of an undamped absorber calls the DR unstable, so no model check.
    undamped = Supervisor(config(nominal={'absorber_damping': 0.0, 'ground_damping': 0.0},
                                 thresholds={'converged_step': 1e-9},
                                 safety={'model_check': False}))
    steps = [d for d in drive(undamped, 16_000, coupling=(800.0, 1.5))
             if d.kind is EventKind.CORRECTION]
    assert steps and math.isfinite(steps[0].k_hat)


# ---------------------------------------------------------------- the free response
def drive_free(sup, until, free):
    """Steady responses (as ``drive``) plus a free part ``free(t, t_change)`` in x_p [m].

    ``t_change`` is the time the pair in force was set (the free part restarts there).
    """
    decisions, t_change = [], 0.0
    while 0 <= sup.next_event_sample <= until:
        k = sup.next_event_sample
        gk = transfer(sup.k_hat, sup.c_hat, (800.0, 1.5)) if sup.gain != 0 else 1.0
        x_p, x_a = window(sup, k, 1e-4, gk)
        n = x_p.size
        t = np.arange(k + 1 - n, k + 1) / FS
        if sup.gain != 0:
            x_p = x_p + np.where(t >= t_change, free(t, t_change), 0.0)
        decision = sup.on_event(k, x_p, x_a)
        if decision.pair_changed:
            t_change = (k + 1) / FS
        decisions.append(decision)
    return decisions


def mode(sigma, amplitude=2e-5, hz=13.0):
    return lambda t, t0: amplitude * np.exp(sigma * (t - t0)) * np.cos(2 * math.pi * hz * t)


def test_free_response_decaying_after_the_switch_on_is_no_divergence():
    decisions = drive_free(Supervisor(config()), 30_000, mode(-0.5, amplitude=1e-4))
    assert not any(d.state in (State.SAFETY_STOP, State.REVERTED) for d in decisions)
    assert sum(d.state is State.CORRECTING for d in decisions) >= 2  # (30) waits between


def test_free_response_growing_after_the_switch_on_stops_the_dr():
    decisions = drive_free(Supervisor(config()), 30_000, mode(0.5))
    stop = decisions[-1]
    assert stop.state is State.SAFETY_STOP and not stop.enabled and stop.pair_changed
    assert 'free response grew' in stop.reason
    # Before any correction step was computed from the growing windows.
    assert not any(d.state is State.CORRECTING for d in decisions)
    assert stop.sample < 14_999


def test_a_correction_waits_while_the_free_part_grows_and_gives_up_after_t_c():
    # growth_factor so large that only the correction gate sees the growth.
    sup = Supervisor(config(safety={'max_displacement': 0.0, 'growth_factor': 1e9}))
    decisions = drive_free(sup, 30_000, mode(0.1, amplitude=2e-5))
    waits = [d for d in decisions if d.kind is EventKind.CORRECTION
             and 'free response still growing' in d.reason]
    assert waits and waits[0].sample == 14_999 and not any(d.pair_changed for d in waits)
    assert not any(d.state is State.CORRECTING for d in decisions)  # no step from them
    stop = decisions[-1]
    assert stop.state is State.SAFETY_STOP and 'a whole correction interval' in stop.reason
    assert stop.sample - waits[0].sample >= 5_000  # T_c = correction.interval = 5 s


def test_a_step_followed_by_divergence_is_undone_and_no_more_are_taken():
    # Stable after the switch-on; a free part that grows after step 1 (at 15 s) only.
    sup = Supervisor(config())
    free = mode(0.8)
    decisions = drive_free(sup, 40_000, lambda t, t0: free(t, t0) * (14.9 < t0 < 15.1))
    step = next(d for d in decisions if d.state is State.CORRECTING)
    undo = next(d for d in decisions if d.state is State.REVERTED)
    assert step.sample == 14_999 and undo.sample > step.sample and undo.pair_changed
    assert 'step 1 undone' in undo.reason and 'no more steps' in undo.reason
    on = next(d for d in decisions if d.kind is EventKind.DR_ON)
    assert (undo.gain, undo.delay, undo.step) == (on.gain, on.delay, 0)
    assert not any(d.pair_changed for d in decisions if d.sample > undo.sample)


def test_the_nominal_dr_is_not_switched_on_when_the_nominal_model_calls_it_unstable():
    # An undamped nominal absorber: the nominal model's rightmost root of (5) for the
    # nominal pair is in the right half plane (computed independently below).
    from dr_adaptation.spectrum import coupled_spectrum

    cfg = config(nominal={'absorber_damping': 0.0, 'ground_damping': 0.0})
    pair = tuned_pair(0.52, K_A + 45.0, 0.0, F_HAT)
    sigma = coupled_spectrum(cfg.nominal.primary, cfg.nominal.absorber, pair.gain,
                             pair.delay + 0.5 / FS).spectral_abscissa
    assert sigma > 0
    decision = drive(Supervisor(cfg), 6_000)[-1]
    assert decision.sample == 4999 and decision.state is State.SAFETY_STOP
    assert not decision.enabled and decision.gain == 0 and 'not switched on' in decision.reason
    # Without the model check it is switched on.
    off = Supervisor(config(nominal={'absorber_damping': 0.0, 'ground_damping': 0.0},
                            safety={'model_check': False}))
    assert next(d for d in drive(off, 6_000) if d.kind is EventKind.DR_ON).gain == pair.gain


def test_an_interval_shorter_than_t_c_of_the_nominal_model_is_warned():
    sup = Supervisor(config(correction={'interval': 0.5}))
    on = next(d for d in drive(sup, 6_000) if d.kind is EventKind.DR_ON)
    assert len(sup.warnings) == 1 and 'correction.interval 0.5 s' in sup.warnings[0]
    assert 'warning: correction.interval 0.5 s' in on.reason


def test_a_refused_safety_stop_is_asked_again_until_it_is_applied():
    sup, stop = rms_trend_stop()
    assert stop.state is State.SAFETY_STOP and stop.next_event_sample == -1
    refused = sup.refuse(stop, 'the controller did not answer')
    # Still a stop, reported as not applied (the DR is still on), asked again a window on.
    assert refused.state is State.SAFETY_STOP and refused.enabled and not refused.pair_changed
    assert 'NOT APPLIED' in refused.reason and refused.next_event_sample == stop.sample + 375
    x_p, x_a = window(sup, refused.next_event_sample, 1e-3, 1.0)
    again = sup.on_event(refused.next_event_sample, x_p, x_a)
    assert again.state is State.SAFETY_STOP and again.pair_changed and not again.enabled
    assert again.next_event_sample == -1 and '(asked again)' in again.reason
    twice = sup.refuse(again, 'refused again')  # and again, for as long as it takes
    assert twice.next_event_sample == again.sample + 375


# ---------------------------------------------------------------- manual overrides
def test_a_manual_pair_pauses_adaptation_until_resumed() -> None:
    sup = Supervisor(config())
    before = drive(sup, 8000)
    assert before[-1].gain != 0  # the nominal DR is on (5 s)
    manual = sup.manual_pair(8000, 150.0, 0.05, True)
    assert manual.state is State.MANUAL and not manual.pair_changed
    assert (manual.gain, manual.delay, manual.enabled) == (150.0, 0.05, True)
    assert manual.next_event_sample > 8000
    # Well past the correction start (15 s) and several T_c: monitoring only, no step.
    paused = drive(sup, 40_000, g=1.0)
    assert paused and all(d.kind is EventKind.MONITOR and not d.pair_changed for d in paused)
    assert all(d.state is State.MANUAL and d.gain == 150.0 for d in paused)
    resumed = sup.resume(40_000)
    expected = tuned_pair(0.52, sup.k_hat, sup.c_hat, F_HAT)
    assert resumed.pair_changed and resumed.state is State.WAITING_STEADY_STATE
    assert (resumed.gain, resumed.delay) == pytest.approx((expected.gain, expected.delay))
    after = drive(sup, 45_000)  # one T_c (5 s) later: a step
    assert any(d.kind is EventKind.CORRECTION and d.state is State.CORRECTING for d in after)


def test_resume_only_when_paused() -> None:
    sup = Supervisor(config())
    drive(sup, 8000)
    with pytest.raises(ValueError, match='not paused'):
        sup.resume(8000)


def test_a_manual_pair_whose_free_response_diverges_is_stopped() -> None:
    """The safety routine judges the pair set by hand from its own change."""
    sup = Supervisor(config())
    drive_free(sup, 8000, mode(-0.5, amplitude=1e-5))
    t_change = 8001 / FS
    sup.manual_pair(8000, 150.0, 0.05, True)
    growing = mode(0.8)
    decisions = []
    while 0 <= sup.next_event_sample <= 30_000:
        k = sup.next_event_sample
        x_p, x_a = window(sup, k, 1e-4, 1.0)
        t = np.arange(k + 1 - x_p.size, k + 1) / FS
        x_p = x_p + np.where(t >= t_change, growing(t, t_change), 0.0)
        decisions.append(sup.on_event(k, x_p, x_a))
    stop = decisions[-1]
    assert stop.state is State.SAFETY_STOP and not stop.enabled and stop.pair_changed
    assert 'free response grew' in stop.reason


def test_a_refused_resume_leaves_adaptation_paused_with_the_manual_pair() -> None:
    sup = Supervisor(config())
    drive(sup, 8000)
    sup.manual_pair(8000, 150.0, 0.05, True)
    resumed = sup.resume(8000)
    held = sup.refuse(resumed, 'no answer')
    assert held.state is State.MANUAL and not held.pair_changed
    assert (held.gain, held.delay, sup.state) == (150.0, 0.05, State.MANUAL)
    assert 'resume not applied' in held.reason
