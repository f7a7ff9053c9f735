"""The supervisor takes no correction step from a window with many missed commands.

A rig reports the commands its target missed over ranges of samples
(``Supervisor.note_missed_commands``); a window of (22) they put above
``safety.max_missed_fraction`` is not used. The responses are the closed forms of
test_supervisor.py (steady x_p, x_a = G x_p), so a step that is taken is the exact one.
"""

from __future__ import annotations

import pytest
from dr_adaptation.supervisor import EventKind, State, Supervisor

from .test_supervisor import K_REAL, config, drive

FIRST = 14_999  # the first correction attempt (correction_start_time 15 s)
WINDOW = 375  # N_c = 3 periods of 125 samples


def corrections(decisions):
    return [d for d in decisions if d.kind is EventKind.CORRECTION]


@pytest.mark.parametrize(('missed', 'taken'), [(0, True), (20, True), (50, True), (51, False),
                                               (400, False)])
def test_a_window_with_more_than_the_bound_missed_takes_no_step(missed, taken):
    # A report of 1000 samples that holds the window's 375: spread evenly, 0.375 of its
    # misses fall in the window; the bound, 5 % of 375 = 18.75, is passed above 50.
    sup = Supervisor(config())
    drive(sup, 13_999)
    sup.note_missed_commands(0, 13_999, 0)
    sup.note_missed_commands(14_000, 14_999, missed)
    first = corrections(drive(sup, FIRST))[0]
    assert first.sample == FIRST
    if taken:
        assert first.state is State.CORRECTING and first.pair_changed
        assert first.k_hat == pytest.approx(K_REAL, rel=1e-9)  # the exact step of (28)
    else:
        assert first.state is State.WAITING_STEADY_STATE and not first.pair_changed
        assert first.step == 0 and sup.k_hat == 780.0 + 45.0
        assert f'{missed * 0.375:.4g} of the 375 commands of the window' in first.reason
        assert 'safety.max_missed_fraction 5 %' in first.reason
        assert first.next_event_sample == FIRST + 125  # one period later


def test_the_refused_attempt_is_retried_each_period_until_the_window_is_clean():
    sup = Supervisor(config())
    drive(sup, 13_999)
    sup.note_missed_commands(0, 14_999, 0)
    sup.note_missed_commands(15_000, 15_099, 30)  # a burst in these 100 samples
    sup.note_missed_commands(15_100, 16_999, 0)
    attempts = corrections(drive(sup, 16_000))
    waiting = [d for d in attempts if d.state is State.WAITING_STEADY_STATE]
    step = next(d for d in attempts if d.state is State.CORRECTING)
    # The attempts at 14999 (before the burst) and after its window passed take the
    # step; here the first one is before it, so the step comes at once.
    assert step.sample == FIRST and not waiting
    # Now the same with the burst inside the first window.
    sup = Supervisor(config())
    drive(sup, 13_999)
    sup.note_missed_commands(0, 14_899, 0)
    sup.note_missed_commands(14_900, 14_999, 30)
    sup.note_missed_commands(15_000, 16_999, 0)
    attempts = corrections(drive(sup, 16_000))
    step = next(d for d in attempts if d.state is State.CORRECTING)
    waiting = [d.sample for d in attempts if d.sample < step.sample]
    # Refused while the window [k - 374, k] holds sample 14999; retried every period.
    assert waiting == [FIRST, FIRST + 125, FIRST + 250]
    assert step.sample == FIRST + 375 and step.sample - WINDOW + 1 > 14_999
    assert step.k_hat == pytest.approx(K_REAL, rel=1e-9)


def test_reports_that_lag_the_data_stand_in_for_the_samples_not_reported_yet():
    # The newest report ends before the window (reports lag the samples): its rate
    # stands for the window; far behind, the window is not used at all.
    sup = Supervisor(config())
    drive(sup, 13_999)
    sup.note_missed_commands(0, 13_999, 1000)  # 7.1 %, ending 626 samples before the window
    first = corrections(drive(sup, FIRST))[0]
    assert first.state is State.WAITING_STEADY_STATE
    assert '7.14 % by the reports up to sample 13999' in first.reason
    sup = Supervisor(config())
    drive(sup, 13_999)
    sup.note_missed_commands(0, 999, 0)
    first = corrections(drive(sup, FIRST))[0]
    assert first.state is State.WAITING_STEADY_STATE and not first.pair_changed
    assert 'not reported for the window' in first.reason


def test_reports_with_nothing_missed_decide_as_offline():
    plain, reported = Supervisor(config()), Supervisor(config())
    coupling = (800.0, 1.5)  # the nominal coupling wrong: a step per T_c
    expected = drive(plain, 40_000, coupling=coupling)
    decisions = []
    for end in range(999, 40_000, 1000):  # a report a second, as the bridge sends them
        decisions += drive(reported, end, coupling=coupling)
        reported.note_missed_commands(end - 999, end, 0)
    decisions += drive(reported, 40_000, coupling=coupling)
    assert [repr(d) for d in decisions] == [repr(d) for d in expected]  # bit for bit
    assert sum(d.state is State.CORRECTING for d in decisions) >= 3


def test_a_step_is_kept_only_on_a_clean_window_and_undone_on_any():
    # Step 1 at 14999 (clean). The next attempt (19999) sees a larger residual in a
    # window with many misses: the undo is judged anyway (back to a pair that held).
    sup = Supervisor(config())
    drive(sup, 14_999)
    sup.note_missed_commands(0, 18_999, 0)
    sup.note_missed_commands(19_000, 19_999, 100)
    later = corrections(drive(sup, 19_999, amplitude_p=lambda s, k, c: 1.5e-4))
    assert [d.state for d in later] == [State.REVERTED]
    # A residual that did not grow, in a window with many misses: the step is not
    # judged kept there; the attempt waits, and the next clean window keeps it.
    sup = Supervisor(config())
    coupling = (800.0, 1.5)  # step 1 not exact: a step 2 to take
    drive(sup, 14_999, coupling=coupling)
    sup.note_missed_commands(0, 18_999, 0)
    sup.note_missed_commands(19_000, 19_999, 1000)  # a second with every command missed
    sup.note_missed_commands(20_000, 30_000, 0)
    later = corrections(drive(sup, 20_500, amplitude_p=lambda s, k, c: 1e-4,
                              coupling=coupling))
    states = [d.state for d in later]
    assert states[0] is State.WAITING_STEADY_STATE and 'missed' in later[0].reason
    # Retried each period until the window is past 19999, then the step is kept and
    # the next one computed (step 2 here: the residual is not below the noise floor).
    assert states[-1] is State.CORRECTING and later[-1].step == 2
    assert later[-1].sample == 19_999 + 375


@pytest.mark.parametrize(('first', 'last', 'missed'),
                         [(-1, 5, 0), (10, 9, 0), (0, 9, 11), (0, 9, -1), (500, 600, 0)])
def test_a_report_that_does_not_fit_is_refused(first, last, missed):
    sup = Supervisor(config())
    sup.note_missed_commands(0, 999, 0)  # (500, 600) overlaps it
    if first < 500:
        sup = Supervisor(config())
    with pytest.raises(ValueError, match='missed commands'):
        sup.note_missed_commands(first, last, missed)


def test_max_missed_fraction_is_validated():
    for bad in (-0.1, 1.5, float('nan')):
        with pytest.raises(ValueError, match='max_missed_fraction'):
            config(safety={'max_missed_fraction': bad})
    # 1: never refused, even with every command missed.
    sup = Supervisor(config(safety={'max_missed_fraction': 1.0}))
    drive(sup, 13_999)
    sup.note_missed_commands(0, 14_999, 15_000)
    assert corrections(drive(sup, FIRST))[0].state is State.CORRECTING
