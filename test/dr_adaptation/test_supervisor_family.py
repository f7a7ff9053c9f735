"""The supervisor's safety claims over a random family of plants, the spectrum as truth.

The family is the shipped study's (config/study_robustness.yaml) with a seed no rule
was tuned on. Each case is labelled from the rightmost roots of (5) alone, before and
independently of the supervisor (dr_adaptation.study.labels); the claims are those of
docs/supervisory-routine.md:

* a stable case is never stopped by the measured free response (the only stops of
  stable cases allowed are refusals at the switch-on, when the nominal model, which
  the supervisor must trust, calls the nominal pair unstable);
* an unstable case is stopped, and stopped before its peak since a pair change passes
  3x the reference, but for divergences slower than the run can show (sigma below
  0.05 1/s: e-folding 20 s or more) and the rare switch-on whose growth is hidden by
  beating (at most 1 % of the unstable cases);
* a stable case converges to 1 % of its nominal-DR RMS in four of five cases or more
  here (about 27 stable cases: 23 converge on this seed; a step undone because its
  transient passed the amplitude bound, a model refusal and two that end just above
  1 % make the rest). The 10,000-case figure is in docs/results.md.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from dr_adaptation.study.config import load_study
from dr_adaptation.study.execute import run_study

CONFIG = Path(__file__).resolve().parents[2] / 'config'
SEED = 20261216  # chosen before the run; no threshold was tuned on it


@pytest.fixture(scope='module')
def family(tmp_path_factory):
    study = load_study(CONFIG / 'study_robustness.yaml', cases=400, seed=SEED)
    run = run_study(study, tmp_path_factory.mktemp('family'), workers=2, progress=False)
    return study.config, run.outcomes


@pytest.mark.integration
def test_no_stable_case_is_stopped_by_the_measured_free_response(family):
    config, outcomes = family
    stable = [case for case in outcomes if case['label'] == 'stable']
    assert len(stable) >= 10  # about 6 % of the family
    dr_on = config.schedule.dr_on_time
    stopped = [case for case in stable
               if case['safety_stop'] and case['safety_stop_time'] > dr_on + 0.01]
    assert stopped == []
    refused = [case for case in stable if case['safety_stop']]
    assert len(refused) <= max(1, len(stable) // 50)


@pytest.mark.integration
def test_unstable_cases_are_stopped_before_three_times_the_reference(family):
    config, outcomes = family
    unstable = [case for case in outcomes if case['label'] == 'unstable']
    assert len(unstable) >= 100
    missed = [case for case in unstable if not case['safety_stop']]
    assert all(case['realised_nominal_abscissa'] < 0.05 for case in missed), missed
    assert all(case['peak_ratio'] is None or case['peak_ratio'] < 3.0 for case in missed)
    late = [case for case in unstable if case['safety_stop'] and case['peak_ratio']
            and case['peak_ratio'] > config.criteria.late_stop_peak_ratio]
    assert len(late) <= len(unstable) // 100


@pytest.mark.integration
def test_stable_cases_converge(family):
    _, outcomes = family
    stable = [case for case in outcomes if case['label'] == 'stable']
    converged = sum(case['converged'] for case in stable)
    assert converged >= 0.8 * len(stable)
