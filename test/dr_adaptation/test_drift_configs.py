"""The shipped drifting scenarios say what their headers say, and run offline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from dr_adaptation.runner import run_scenario
from dr_adaptation.scenario import load_scenario
from dr_adaptation.summary import TAIL_SECONDS, experiment_summary
from dr_plant_sim.excitation import instantaneous_frequency_hz

CONFIG = Path(__file__).resolve().parents[2] / 'config'


def section(name: str, node: str) -> dict:
    return yaml.safe_load((CONFIG / name).read_text())[node]


@pytest.mark.parametrize(('name', 'base'), [('paper_sim_drift.yaml', 'paper_sim.yaml'),
                                            ('paper_sim_step.yaml', 'paper_sim.yaml'),
                                            ('rig_emulated_drift.yaml', 'rig_emulated.yaml')])
def test_only_the_excitation_and_the_tracking_differ_from_the_base(name: str,
                                                                   base: str) -> None:
    assert section(name, 'dr_controller') == section(base, 'dr_controller')
    supervisor = section(name, 'adaptation_supervisor')['ros__parameters']
    reference = section(base, 'adaptation_supervisor')['ros__parameters']
    assert supervisor['tracking'].pop('mode') == 'track'
    assert reference['tracking'].pop('mode') == 'off'
    assert supervisor == reference
    plant, reference = section(name, 'plant_sim'), section(base, 'plant_sim')
    plant['ros__parameters'].pop('excitation')
    reference['ros__parameters'].pop('excitation')
    assert plant == reference


def test_the_drift_ramps_by_0_05_hz_per_s_over_1_hz_to_the_end_of_the_run() -> None:
    plant = load_scenario(CONFIG / 'paper_sim_drift.yaml').plant
    t = np.arange(plant.n_samples) / plant.sample_rate_hz
    f = instantaneous_frequency_hz(plant.excitation, t)
    moving = np.flatnonzero(np.abs(f - 7.5) > 1e-12)
    start = t[moving[0]]
    assert 25.0 <= start <= 30.0 + 1e-3  # after the paper's three steps
    rates = np.diff(f[moving]) * plant.sample_rate_hz
    assert rates == pytest.approx(0.05, rel=1e-9)
    assert f[-1] == pytest.approx(8.5, abs=0.05 / plant.sample_rate_hz + 1e-12)
    # the whole rms.tail window is inside the ramp
    assert t[-1] - TAIL_SECONDS > start


def test_the_step_is_2_percent_with_20_s_after_it() -> None:
    plant = load_scenario(CONFIG / 'paper_sim_step.yaml').plant
    t = np.arange(plant.n_samples) / plant.sample_rate_hz
    f = instantaneous_frequency_hz(plant.excitation, t)
    changing = np.flatnonzero(np.abs(np.diff(f)) > 0)
    assert t[changing[-1] + 1] - t[changing[0]] <= 2e-3  # one step, within 2 samples
    assert f[0] == 7.5 and f[-1] == pytest.approx(1.02 * 7.5, rel=1e-12)
    assert plant.duration - t[changing[-1] + 1] >= 20.0 - 1e-9


def test_the_rig_drift_is_slow_and_noisy() -> None:
    plant = load_scenario(CONFIG / 'rig_emulated_drift.yaml').plant
    assert plant.sensor.noise_std > 0 and plant.mode == 'realtime'
    f = instantaneous_frequency_hz(plant.excitation, [35.0, 45.0])
    assert (f[1] - f[0]) / 10.0 == pytest.approx(0.01, rel=1e-9)


@pytest.mark.parametrize('name', ['paper_sim_drift.yaml', 'paper_sim_step.yaml',
                                  'rig_emulated_drift.yaml'])
def test_drifting_scenarios_run_offline(name: str) -> None:
    scenario = load_scenario(CONFIG / name)
    record = run_scenario(scenario)
    summary = experiment_summary(scenario.plant, scenario.supervisor, record.x_p,
                                 record.decisions)
    # the recorded force is a sin(phi) of the profile's phase
    from dr_plant_sim.excitation import excitation_phase

    expected = scenario.plant.excitation.amplitude * np.sin(
        excitation_phase(scenario.plant.excitation, record.time))
    # (record.time is k / f_s, the plant takes k T: an ulp of t moves phi by ~1e-12)
    np.testing.assert_allclose(record.excitation, expected, rtol=0, atol=1e-10)
    assert 0.0 < summary['rms']['tail'] < 1e-3
