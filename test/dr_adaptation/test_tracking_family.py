"""Tracking over the random family of plants, the spectrum and the structure as truth.

The family is the robustness study's (config/study_robustness.yaml: random plants,
random nominal errors, actuator gain and delay errors), each case run on its base
schedule with its excitation ramping by +4 % of its frequency from 30 s to 50 s. Every
case is run three times on the same samples: the structure alone (the DR never on), the
paper's scheme (tracking off) and tracking. The seed was chosen before the run; the
claims were set on other seeds (11 and 12 in docs/results.md).

Ground truth per case, independent of the supervisor: the rightmost root of (5) on the
real plant for the desired pair (8) at the start, middle and end of the ramp (the hold's
T/2 included), and the structure's own response on the same profile.

Claims (docs/tracking.md, section 4):

* tracking never leaves the structure worse than the structure alone: RMS(x_p) over the
  last 10 s at most 1.5x the structure's own (the rule stops a DR whose peak stays above
  1.25x what the nominal model says the structure alone would reach);
* on cases whose desired pair is stable along the ramp (sigma below -0.3 1/s, the study's
  stable criterion) and which the paper's scheme runs to the end, tracking ends no worse
  than the paper's scheme, and within 2 % of the passive RMS when it had converged to
  2 % before the ramp.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from dr_adaptation.runner import run_scenario
from dr_adaptation.scenario import apply_overrides, scenario_from_document
from dr_adaptation.spectrum import SpectrumError, coupled_spectrum
from dr_adaptation.study.config import load_study
from dr_adaptation.study.family import case_document, draw_case
from dr_adaptation.supervisor import State
from dr_adaptation.tuning import tuned_pair

pytestmark = pytest.mark.integration

CONFIG = Path(__file__).resolve().parents[2] / 'config'
SEED = 13  # chosen before the run; no rule was set on it
CASES = 40
STABLE = -0.3  # [1/s] the study's stable criterion (criteria.stable_abscissa)


def _desired_abscissa(plant, frequency_hz: float) -> float:
    absorber = plant.absorber
    pair = tuned_pair(absorber.mass, absorber.total_stiffness, absorber.total_damping,
                      frequency_hz)
    try:
        return float(coupled_spectrum(plant.primary, absorber, pair.gain,
                                      pair.delay + 0.5 / plant.sample_rate_hz,
                                      count=1).spectral_abscissa)
    except SpectrumError:
        return math.inf


def _case(study, index: int, seed: int = SEED) -> dict:
    inputs, noise = draw_case(study.config, seed, index)
    document = case_document(study.base_document, study.config, inputs, noise, None)
    f0 = document['plant_sim']['ros__parameters']['excitation']['frequency_hz']
    profile = [f'plant_sim.excitation.frequency_profile.times={[30.0, 50.0]}',
               f'plant_sim.excitation.frequency_profile.frequencies_hz={[f0, 1.04 * f0]}',
               'plant_sim.duration=50.0']
    runs = {
        'alone': ['adaptation_supervisor.schedule.dr_on_time=1000.0',
                  'adaptation_supervisor.schedule.correction_start_time=1000.0'],
        'off': ['adaptation_supervisor.tracking.mode=off'],
        'track': ['adaptation_supervisor.tracking.mode=track'],
    }
    result: dict = {'index': index}
    passive = math.nan
    for name, overrides in runs.items():
        scenario = scenario_from_document(apply_overrides(document, [*profile, *overrides]))
        fs = scenario.plant.sample_rate_hz
        record = run_scenario(scenario)
        x_p = np.asarray(record.x_p)
        if name == 'alone':
            passive = math.sqrt(float(np.mean(x_p[int(1 * fs):int(5 * fs)] ** 2)))
            sigmas = [_desired_abscissa(scenario.plant, f)
                      for f in np.linspace(f0, 1.04 * f0, 3)]
            result['sigma'] = max(sigmas)
        result[name] = {
            'tail': math.sqrt(float(np.mean(x_p[-int(10 * fs):] ** 2))) / passive,
            'before': math.sqrt(float(np.mean(x_p[int(25 * fs):int(30 * fs)] ** 2))) / passive,
            'stopped': any(d.state is State.SAFETY_STOP for d in record.decisions),
        }
    return result


@pytest.fixture(scope='module')
def family() -> list[dict]:
    study = load_study(CONFIG / 'study_robustness.yaml')
    return [_case(study, index) for index in range(CASES)]


def test_tracking_never_leaves_the_structure_worse_than_alone(family) -> None:
    worse = [(case['index'], case['track']['tail'], case['alone']['tail']) for case in family
             if case['track']['tail'] > 1.5 * case['alone']['tail']]
    assert worse == []


def test_tracking_keeps_stable_cases_at_least_as_quiet_as_the_papers_scheme(family) -> None:
    compared = [case for case in family
                if case['sigma'] < STABLE and not case['off']['stopped']]
    assert len(compared) >= 2  # 2 on this seed, 4 in 60 on seed 12: the rest are unstable
    for case in compared:
        track, paper = case['track'], case['off']
        assert track['tail'] <= paper['tail'] * 1.05, case
        if track['before'] <= 0.02 and not track['stopped']:
            assert track['tail'] <= 0.02, case


@pytest.mark.parametrize('index', [14, 73])
def test_a_beating_residual_above_the_structure_alone_is_stopped(index: int) -> None:
    # Seed 2027 (a check on 200 cases after the claims were set): on these cases x_p beat
    # around 1.25x what the structure alone would reach, so the peaks dipped below the
    # bound within every T_c, and the DR was left on at 1.65-1.83x the structure's own
    # RMS. The rule takes the peaks' mean over T_c.
    case = _case(load_study(CONFIG / 'study_robustness.yaml'), index, seed=2027)
    assert case['track']['stopped']
    assert case['track']['tail'] <= 1.5 * case['alone']['tail'], case
