"""``rms.tail`` of summary.json against closed forms."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from dr_adaptation.scenario import load_scenario
from dr_adaptation.summary import TAIL_SECONDS, experiment_summary, tail_rms
from dr_plant_sim.plant import second_order_model
from dr_plant_sim.sampled import SampledPlant

CONFIG = Path(__file__).resolve().parents[2] / 'config'


def test_tail_rms_is_over_the_last_ten_seconds_only() -> None:
    fs, amplitude = 1000.0, 3e-6
    t = np.arange(50_000) / fs
    # 75 whole cycles of 7.5 Hz in the last 10 s: the RMS is amplitude / sqrt(2);
    # the 40 s before it are 1000x larger and must not count.
    x = np.where(t >= 40.0, amplitude * np.sin(2 * math.pi * 7.5 * t + 0.3), 3e-3)
    assert TAIL_SECONDS == 10.0
    assert tail_rms(x, fs) == pytest.approx(amplitude / math.sqrt(2.0), rel=1e-12)
    # a run shorter than 10 s: all of it; a constant: itself
    assert tail_rms(np.full(4000, -2e-5), fs) == pytest.approx(2e-5, rel=1e-15)
    # the last 10 s at another rate: round(10 f_s) samples
    ramp = np.arange(1.0, 501.0)  # RMS of 1..N = sqrt((N + 1)(2N + 1) / 6)
    assert tail_rms(np.concatenate([np.full(77, 1e9), ramp]), 50.0) == pytest.approx(
        math.sqrt(501 * 1001 / 6), rel=1e-14)
    assert math.isnan(tail_rms(np.array([]), fs))


def test_summary_tail_of_a_passive_run_is_the_steady_state_amplitude() -> None:
    scenario = load_scenario(CONFIG / 'paper_sim.yaml')
    plant = SampledPlant(scenario.plant)
    x_p = np.empty(plant.n_samples)
    for k in range(plant.n_samples):
        x_p[k] = plant.read().x_p
        plant.write(0.0)  # passive for the whole 50 s: the transient is gone by 40 s
    summary = experiment_summary(scenario.plant, scenario.supervisor, x_p, [])
    # |X_p| of the forced steady state of (1) with u = 0 (3)-(4)
    model = second_order_model(scenario.plant.primary, scenario.plant.absorber)
    w = 2 * math.pi * scenario.plant.excitation.frequency_hz
    dynamic = model.stiffness - w * w * model.mass + 1j * w * model.damping
    x = np.linalg.solve(dynamic, scenario.plant.excitation.amplitude * model.excitation_input)
    assert summary['rms']['tail'] == pytest.approx(abs(x[0]) / math.sqrt(2.0), rel=1e-6)
