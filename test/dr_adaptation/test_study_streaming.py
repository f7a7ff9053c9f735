"""The streaming batch runner: run_batch's loop, its decisions, statistics in bounded memory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from dr_adaptation.correction import rms
from dr_adaptation.runner import run_batch
from dr_adaptation.scenario import apply_overrides, load_scenario, scenario_from_document
from dr_adaptation.streaming import StatisticsSink, peak_ratio, run_batch_statistics
from dr_adaptation.study.config import load_study
from dr_adaptation.study.family import case_scenario
from dr_adaptation.study.labels import plan_case, plan_timing
from dr_adaptation.supervisor import EventKind

CONFIG = Path(__file__).resolve().parents[2] / 'config'


def study_cases(count: int, duration: float) -> list:
    """``count`` cases of the shipped family at 1 kHz, all ``duration`` s long."""
    study = load_study(CONFIG / 'study_robustness.yaml')
    config = study.config.model_copy(update={'overrides': (
        f'plant_sim.duration={duration}', 'plant_sim.sample_rate_hz=1000.0',
        'dr_controller.sample_rate_hz=1000.0', 'adaptation_supervisor.sample_rate_hz=1000.0',
        'plant_sim.sensor.noise_std=1e-8')})
    scenarios = []
    for index in range(count):
        plan = plan_case(config, study.base_document, index)
        scenarios.append(case_scenario(study.base_document, config, plan['inputs'],
                                       plan['noise_seed'], plan_timing(plan), index))
    return scenarios


def paper_variants() -> list:
    base = load_scenario(CONFIG / 'paper_sim.yaml', ['plant_sim.duration=24.0'])
    return [base, *(scenario_from_document(apply_overrides(base.document, items)) for items in (
        ['plant_sim.actuator.gain_scale=1.05', 'plant_sim.absorber.stiffness=820.0'],
        ['adaptation_supervisor.correction.strategy=single_step',
         'plant_sim.sensor.noise_std=1e-7', 'plant_sim.seed=7'],
        ['adaptation_supervisor.nominal.frequency_hz=0.0', 'dr_controller.max_delay=0.05'],
        ['plant_sim.actuator.extra_delay=0.02']))]


@pytest.mark.parametrize('scenarios', [paper_variants, lambda: study_cases(5, 24.0)],
                         ids=['paper_variants', 'study_cases'])
def test_streaming_runner_gives_run_batch_decisions_and_the_statistics_of_its_samples(
        scenarios):
    scenarios = scenarios()
    full = run_batch(scenarios)
    streamed = run_batch_statistics(scenarios, passive_window=1.0, monitor_decisions=True)
    fs = scenarios[0].plant.sample_rate_hz
    for i, stats in enumerate(streamed):
        assert repr(stats.decisions) == repr(full.decisions[i])  # NaN fields compare by text
        x = full.x_p[i]
        bounds = [0, *stats.change_samples, x.size]
        assert stats.segment_peaks == [float(np.abs(x[a:b]).max()) if b > a else 0.0
                                       for a, b in zip(bounds, bounds[1:], strict=False)]
        changes = [d for d in full.decisions[i] if d.pair_changed]
        assert stats.change_samples == [d.sample + 1 for d in changes]
        if changes:
            end = changes[0].sample + 1
            assert stats.passive_peak == float(np.abs(x[end - round(fs):end]).max())
        assert stats.peak_ratio == peak_ratio(stats.passive_peak, stats.segment_peaks) or (
            np.isnan(stats.peak_ratio))
        assert stats.final_rms == rms(x[-stats.final_window:])
        assert repr(stats.last_decision) == repr(full.decisions[i][-1])


def test_without_monitor_decisions_only_the_events_that_matter_are_kept():
    scenarios = paper_variants()[:2]
    full = run_batch(scenarios)
    for stats, decisions in zip(run_batch_statistics(scenarios), full.decisions, strict=True):
        kept = [d for d in decisions if d.kind is not EventKind.MONITOR or d.pair_changed]
        assert stats.decisions == kept
        assert stats.monitor_events == len(decisions) - len(kept)


def test_peak_ratio_is_the_worst_growth_over_the_pair_changes():
    # passive 1, nominal DR 0.5, step 1: 2 (4x the segment before, 2x passive), step 2: 1.
    assert peak_ratio(1.0, [0.9, 0.5, 2.0, 1.0]) == 2.0
    assert peak_ratio(1.0, [0.9, 3.0]) == 3.0
    assert np.isnan(peak_ratio(1.0, [0.9]))


def test_ring_buffer_does_not_grow_with_the_duration():
    shapes = []
    for duration in (12.0, 36.0):
        sink = StatisticsSink()
        scenarios = [load_scenario(CONFIG / 'paper_sim.yaml', [f'plant_sim.duration={duration}'])]
        from dr_adaptation.runner import run_batch_loop

        run_batch_loop(scenarios, sink)
        shapes.append((sink.ring_p.shape, sink.pending_p.shape))
    assert shapes[0] == shapes[1]
