"""control_failures: the checks that make a finished run a success (issue 11, item 1).

Each failure is built from a genuine offline run by taking away the one thing it
checks (the commands, the decisions, the stop's application), so a check that cannot
fail would show here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from dr_adaptation.runner import RunRecord, run_scenario
from dr_adaptation.scenario import load_scenario
from dr_adaptation.supervisor import State
from dr_adaptation.verdict import SILENCE_MARGIN_S, control_failures, scheduled_dr_on_sample

CONFIG = Path(__file__).resolve().parents[2] / 'config'
#: The realised gain 1.6 x the nominal one: the nominal pair is unstable on this plant
#: (sigma ~ +0.8 1/s by (5)) although stable on the nominal model; stopped at ~5.8 s.
DIVERGING = ['plant_sim.actuator.gain_scale=1.6']


def run(*overrides: str, duration: float = 10.0) -> tuple[RunRecord, int | None]:
    scenario = load_scenario(CONFIG / 'paper_sim.yaml',
                             [f'plant_sim.duration={duration}', *overrides])
    return run_scenario(scenario), scheduled_dr_on_sample(scenario.supervisor,
                                                          scenario.plant.n_samples)


@pytest.fixture(scope='module')
def converging() -> tuple[RunRecord, int | None]:
    return run()


@pytest.fixture(scope='module')
def diverging() -> tuple[RunRecord, int | None]:
    return run(*DIVERGING)


def test_the_switch_on_sample_is_the_supervisors() -> None:
    scenario = load_scenario(CONFIG / 'paper_sim.yaml')
    assert scheduled_dr_on_sample(scenario.supervisor, 50_000) == 4999  # dr_on_time 5 s
    assert scheduled_dr_on_sample(scenario.supervisor, 4000) is None  # after the end


def test_a_run_that_controlled_as_configured_has_no_failure(converging, diverging) -> None:
    assert control_failures(*converging) == []
    record, dr_on = diverging
    stop = [d for d in record.decisions if d.state is State.SAFETY_STOP]
    assert stop and not stop[0].enabled  # an applied safety stop is control too
    assert control_failures(record, dr_on) == []


def test_no_decision_is_a_failure(converging) -> None:
    record, dr_on = converging
    assert control_failures(record._replace(decisions=[]), dr_on) == [
        'no decision of the supervisor was seen']


def test_a_dr_never_switched_on_is_a_failure(converging) -> None:
    record, dr_on = converging
    unchanged = [d._replace(pair_changed=False) for d in record.decisions]
    failures = control_failures(record._replace(decisions=unchanged), dr_on)
    assert len(failures) == 1 and 'never changed the pair' in failures[0]
    assert control_failures(record._replace(decisions=unchanged), None) == []  # not due


def test_a_pair_that_never_reached_the_commands_is_a_failure(converging) -> None:
    record, dr_on = converging
    first = next(d for d in record.decisions if d.pair_changed)
    failures = control_failures(record._replace(gain=np.zeros_like(record.gain)), dr_on)
    assert any(f'decided at sample {first.sample}' in f for f in failures), failures


def test_a_safety_stop_not_applied_is_a_loss_of_control(diverging) -> None:
    record, dr_on = diverging
    stop = next(d for d in record.decisions if d.state is State.SAFETY_STOP)
    # As the supervisor reports a refused stop: the DR still on, the pair unchanged.
    refused = [d._replace(enabled=True, pair_changed=False) if d is stop else d
               for d in record.decisions]
    on = record.u.copy()
    on[stop.sample + 1:] = 1.0
    failures = control_failures(record._replace(decisions=refused, u=on), dr_on)
    assert failures == [f'loss of control: the safety stop at sample {stop.sample} was not '
                        "applied through the controller's parameters (the output was still "
                        'on at the end)']
    off = control_failures(record._replace(decisions=refused), dr_on)
    assert len(off) == 1 and 'the controller disabled itself' in off[0]


def test_a_supervisor_silent_from_an_announced_event_is_a_failure(converging) -> None:
    record, dr_on = converging
    rate, n = record.sample_rate_hz, record.gain.size
    # Cut the decisions after one whose next event lies well inside the run.
    cut = next(i for i, d in enumerate(record.decisions)
               if d.pair_changed and 0 <= d.next_event_sample < n - 3 * rate)
    kept = record.decisions[:cut + 1]
    promised = kept[-1].next_event_sample
    failures = control_failures(record._replace(decisions=kept), dr_on)
    assert failures == [
        f'the supervisor fell silent: its last decision (sample {kept[-1].sample}) announced '
        f'an event at sample {promised}, and no decision came in the '
        f'{(n - promised) / rate:.3g} s of the run left after it']
    # Announced within the margin of the end: possibly only late, not a failure.
    late = kept[-1]._replace(next_event_sample=n - round(SILENCE_MARGIN_S * rate) + 1)
    assert control_failures(record._replace(decisions=[*kept[:-1], late]), dr_on) == []
