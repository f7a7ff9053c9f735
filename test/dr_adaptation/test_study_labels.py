"""The study's cases: drawing, the physical values, spectral labels and the schedule."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml
from dr_adaptation.spectrum import correction_interval, coupled_spectrum, settling_time
from dr_adaptation.study.config import INPUT_NAMES, StudyConfig, load_study
from dr_adaptation.study.execute import batch_chunks, plan_chunk
from dr_adaptation.study.family import draw_case
from dr_adaptation.study.labels import MARGINAL, STABLE, UNSTABLE, plan_case, spectral_label
from dr_adaptation.tuning import tuned_pair
from dr_plant_sim.config import AbsorberConfig, PrimaryConfig

CONFIG = Path(__file__).resolve().parents[2] / 'config'
BASE = yaml.safe_load((CONFIG / 'paper_sim.yaml').read_text())
PRIMARY_HZ = math.sqrt(8000.0 / 2.0) / (2.0 * math.pi)


def paper_family(**inaccuracy: float) -> StudyConfig:
    """Build a study whose every case is the paper's plant, with the given inaccuracies."""
    return StudyConfig.model_validate({
        'base_scenario': 'paper_sim.yaml',
        'plant': {
            'primary_mass': 2.0, 'primary_frequency_hz': PRIMARY_HZ, 'primary_damping': 4.0,
            'mass_ratio': 0.25,
            'absorber_tuning': math.sqrt(800.0 / 0.5) / (2.0 * math.pi * 7.5),
            'absorber_damping': 1.5, 'ground_stiffness_ratio': 50.0 / 800.0,
            'ground_damping': 0.3, 'excitation_amplitude': 2.0,
            'excitation_ratio': 7.5 / PRIMARY_HZ, 'sample_rate_hz': 1000.0,
        },
        'inaccuracy': inaccuracy,
    })


def independent_abscissas(gain_scale: float, extra_delay: float) -> tuple[float, float]:
    """Compute sigma of the desired and the realised nominal pair from the paper's numbers."""
    primary = PrimaryConfig(mass=2.0, stiffness=8000.0, damping=4.0)
    absorber = AbsorberConfig(mass=0.5, stiffness=800.0, damping=1.5, ground_stiffness=50.0,
                              ground_damping=0.3)
    gain, delay = tuned_pair(0.5, 850.0, 1.8, 7.5)  # (8): nominal = real here
    desired = coupled_spectrum(primary, absorber, gain, delay).spectral_abscissa
    realised = coupled_spectrum(primary, absorber, gain_scale * gain,
                                delay + extra_delay + 0.5e-3).spectral_abscissa
    return desired, realised


@pytest.mark.parametrize(('gain_scale', 'extra_delay', 'label'), [
    (1.0, 0.0, STABLE), (1.0, 0.003, MARGINAL), (1.0, 0.02, UNSTABLE), (1.5, 0.0, UNSTABLE)])
def test_labels_agree_with_the_spectrum_computed_independently(gain_scale, extra_delay, label):
    config = paper_family(gain_scale=gain_scale, extra_delay=extra_delay)
    plan = plan_case(config, BASE, 0)
    desired, realised = independent_abscissas(gain_scale, extra_delay)
    assert plan['desired_abscissa'] == pytest.approx(desired, abs=1e-6)
    assert plan['realised_nominal_abscissa'] == pytest.approx(realised, abs=1e-6)
    assert spectral_label(desired, realised, -0.3) == label
    assert plan['label'] == label
    assert plan['realised_nominal_pair'][0] == pytest.approx(
        gain_scale * plan['nominal_pair'][0], rel=1e-12)


def test_spectral_label_thresholds():
    assert spectral_label(-1.0, -0.5, -0.3) == STABLE
    assert spectral_label(-0.2, -0.5, -0.3) == MARGINAL  # the desired pair too close
    assert spectral_label(-1.0, -0.1, -0.3) == MARGINAL
    assert spectral_label(-1.0, 0.01, -0.3) == UNSTABLE
    assert spectral_label(0.5, 0.0, -0.3) == MARGINAL  # sigma = 0 is not above 0


def test_schedule_follows_the_rule_and_the_fallback():
    config = paper_family()
    plan = plan_case(config, BASE, 0)
    settle = settling_time(plan['realised_nominal_abscissa'], 0.02)
    interval = correction_interval(settle, 3, 7.5)  # (29), f^ = f
    assert plan['interval_source'] == 'realised_nominal_pair'
    assert plan['correction_interval'] == pytest.approx(interval, rel=1e-12)
    assert plan['correction_start_time'] == pytest.approx(5.0 + interval + 3.0, rel=1e-12)
    end = 5.0 + interval + 3.0 + 5 * interval + 2 * 3 / 7.5
    assert plan['duration'] == math.ceil(end / 10.0) * 10.0 >= end
    # Unstable realised pair, stable desired pair: T_c of the desired pair.
    unstable = plan_case(paper_family(extra_delay=0.02), BASE, 0)
    desired = correction_interval(settling_time(unstable['desired_abscissa'], 0.02), 3, 7.5)
    assert unstable['interval_source'] == 'desired_pair'
    assert unstable['correction_interval'] == pytest.approx(desired, rel=1e-12)
    capped = plan_case(paper_family(extra_delay=0.02).model_copy(update={
        'schedule': config.schedule.model_copy(update={'fallback': 'max_interval'})}), BASE, 0)
    assert capped['interval_source'] == 'max_interval'
    assert capped['correction_interval'] == 15.0


def test_a_case_depends_only_on_seed_and_index():
    study = load_study(CONFIG / 'study_robustness.yaml')
    config = study.config
    inputs, noise = draw_case(config, 7, 3)
    assert draw_case(config, 7, 3) == (inputs, noise)
    assert draw_case(config, 7, 4)[0] != inputs and draw_case(config, 8, 3)[0] != inputs
    assert set(inputs) == set(INPUT_NAMES)
    common = {'study': config.model_dump(mode='json'), 'base_document': study.base_document}
    alone = plan_chunk({**common, 'indices': [3]})[0]
    among = plan_chunk({**common, 'indices': [1, 2, 3]})[2]
    assert alone == among
    # Changing one distribution leaves the other inputs' values alone.
    other = config.model_copy(update={'inaccuracy': config.inaccuracy.model_copy(
        update={'gain_scale': config.inaccuracy.gain_scale.model_copy(
            update={'relative': 0.2})})})
    changed, _ = draw_case(other, 7, 3)
    assert {k for k in inputs if inputs[k] != changed[k]} == {'inaccuracy.gain_scale'}


def test_drawn_values_stay_in_their_ranges_and_map_to_the_plant():
    study = load_study(CONFIG / 'study_robustness.yaml')
    for index in range(20):
        inputs, _ = draw_case(study.config, 0, index)
        assert 1.0 <= inputs['plant.primary_mass'] <= 3.0
        assert 0.7 <= inputs['plant.absorber_tuning'] <= 1.3
        assert inputs['plant.sample_rate_hz'] in (1000.0, 2000.0)
        assert 0.0 <= inputs['inaccuracy.extra_delay'] <= 0.003
        assert 0.99 <= inputs['inaccuracy.frequency'] * 1.0 <= 1.01
    plan = plan_case(study.config, study.base_document, 0)
    inputs = plan['inputs']
    from dr_adaptation.study.family import case_scenario
    from dr_adaptation.study.labels import plan_timing

    scenario = case_scenario(study.base_document, study.config, inputs, plan['noise_seed'],
                             plan_timing(plan), 0)
    plant, nominal = scenario.plant, scenario.supervisor.nominal
    f = inputs['plant.excitation_ratio'] * inputs['plant.primary_frequency_hz']
    assert plant.excitation.frequency_hz == pytest.approx(f, rel=1e-12)
    assert math.sqrt(plant.absorber.stiffness / plant.absorber.mass) == pytest.approx(
        2 * math.pi * f * inputs['plant.absorber_tuning'], rel=1e-12)
    assert nominal.absorber_stiffness == pytest.approx(
        plant.absorber.stiffness * inputs['inaccuracy.absorber_stiffness'], rel=1e-12)
    assert nominal.primary == plant.primary
    assert scenario.controller.max_delay >= 1.0 / nominal.frequency_hz + 2 / plant.sample_rate_hz
    assert scenario.supervisor.correction.max_steps == 5
    assert scenario.supervisor.correction.interval == plan['correction_interval']
    assert plant.sensor.noise_std == 0.0


def test_batch_groups_share_rate_duration_and_dofs_and_keep_index_order():
    plans = [{'index': i, 'sample_rate_hz': 1000.0 * (1 + i % 2), 'n_samples': 1000 * (i % 3),
              'dofs': 2} for i in range(13)]
    chunks = batch_chunks(plans, 2)
    assert sorted(p['index'] for chunk in chunks for p in chunk) == list(range(13))
    for chunk in chunks:
        assert len({(p['sample_rate_hz'], p['n_samples']) for p in chunk}) == 1
        assert [p['index'] for p in chunk] == sorted(p['index'] for p in chunk)
        assert len(chunk) <= 2


def test_study_overrides_are_applied_to_every_case_last():
    study = load_study(CONFIG / 'study_robustness.yaml')
    config = study.config.model_copy(update={'overrides': (
        'adaptation_supervisor.correction.max_steps=2',
        'adaptation_supervisor.safety.revert_growth=0.0', 'plant_sim.duration=30.0')})
    from dr_adaptation.study.family import case_scenario
    from dr_adaptation.study.labels import plan_timing

    plan = plan_case(config, study.base_document, 1)
    assert plan['duration'] == 30.0  # the override wins over the schedule rule
    scenario = case_scenario(study.base_document, config, plan['inputs'], plan['noise_seed'],
                             plan_timing(plan), 1)
    assert scenario.supervisor.correction.max_steps == 2
    assert scenario.supervisor.safety.revert_growth == 0.0
    assert scenario.plant.duration == 30.0


def test_the_slack_lengthens_the_run_by_whole_intervals():
    from dr_adaptation.study.labels import case_timing

    plain = paper_family()
    slack = StudyConfig.model_validate({
        **plain.model_dump(mode='json'),
        'schedule': {**plain.schedule.model_dump(mode='json'), 'slack_intervals': 2.0,
                     'duration_bin': 0.001}})
    interval, frequency = 5.0, 7.53
    window = 3 / frequency
    timing = case_timing(slack, interval, frequency, 3)
    # first correction at 5 + T_c + 3 s; 5 steps, 2 T_c of slack, 2 windows.
    assert timing.correction_start_time == pytest.approx(5.0 + 5.0 + 3.0)
    assert timing.duration == pytest.approx(13.0 + 7 * 5.0 + 2 * window, abs=0.001)
    assert case_timing(plain, interval, frequency, 3).duration == pytest.approx(
        math.ceil((13.0 + 5 * 5.0 + 2 * window) / 10.0) * 10.0)


def test_a_case_is_harmonic_whatever_the_base_scenario_drifts():
    from dr_adaptation.study.family import case_scenario, draw_case

    config = paper_family()
    inputs, noise_seed = draw_case(config, 0, 0)
    drifting = yaml.safe_load((CONFIG / 'paper_sim.yaml').read_text())
    excitation = drifting['plant_sim']['ros__parameters']['excitation']
    excitation['frequency_profile'] = {'times': [25.0, 45.0], 'frequencies_hz': [7.5, 8.5]}
    scenario = case_scenario(drifting, config, inputs, noise_seed, None, 0)
    assert scenario.plant.excitation.is_constant
    assert scenario.plant.excitation.frequency_profile.times == ()
