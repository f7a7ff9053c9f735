"""The offline runner on the shipped scenarios: the release targets of the core.

The reference values of docs/physics.md, section 5, are this project's own earlier
computation, so here they are *regression values*: they catch a change of the results,
not an error both computations share. Tolerances follow the digits the page gives.
Where an independent check exists it is made as well: the pairs put jw on the DR
subsystem (7), checked with the characteristic function written out here.
"""

from __future__ import annotations

import cmath
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from dr_adaptation.runner import run_batch, run_scenario
from dr_adaptation.scenario import apply_overrides, load_scenario, scenario_from_document
from dr_adaptation.summary import experiment_summary
from dr_adaptation.supervisor import EventKind, State

CONFIG = Path(__file__).resolve().parents[2] / 'config'


@pytest.fixture(scope='module')
def paper():
    scenario = load_scenario(CONFIG / 'paper_sim.yaml')
    record = run_scenario(scenario)
    summary = experiment_summary(scenario.plant, scenario.supervisor, record.x_p,
                                 record.decisions)
    return scenario, record, summary


def test_desired_and_nominal_pairs_cancel_at_the_frequency_and_match_the_regression_values(
        paper):
    _, _, summary = paper
    # (7) at s = jw: m_a s^2 + c s + k - g e^{-s tau} = 0 with the real (desired) and the
    # nominal absorber totals of the scenario, at 7.5 Hz and 7.53 Hz.
    for key, (mass, stiffness, damping, frequency_hz) in (
            ('desired_pair', (0.5, 850.0, 1.8, 7.5)), ('nominal_pair', (0.52, 825.0, 1.55, 7.53))):
        s = 2j * math.pi * frequency_hz
        pair = summary[key]
        residual = mass * s * s + damping * s + stiffness - pair['gain'] * cmath.exp(
            -s * pair['delay'])
        assert abs(residual) <= 1e-12 * (abs(mass * s * s) + stiffness), key
    assert summary['desired_pair']['gain'] == pytest.approx(273.80, rel=5e-5)
    assert summary['desired_pair']['delay'] == pytest.approx(73.351e-3, rel=5e-5)
    assert summary['nominal_pair']['gain'] == pytest.approx(346.84, rel=5e-5)
    assert summary['nominal_pair']['delay'] == pytest.approx(70.904e-3, rel=5e-5)


def test_rms_levels_match_the_regression_values(paper):
    _, _, summary = paper
    levels = summary['rms']
    # Regression values (docs/physics.md, Sec. 5, 3 digits): 2.15e-4 and 1.27e-4 m.
    assert levels['passive'] == pytest.approx(2.15e-4, rel=5e-3)
    assert levels['nominal_dr'] == pytest.approx(1.27e-4, rel=1e-2)
    # About 7.9e-6 after step 1 and 2.3e-7 after step 3 (2 digits given).
    assert levels['after_step'][0] == pytest.approx(7.9e-6, rel=0.05)
    assert levels['after_step'][2] == pytest.approx(2.3e-7, rel=0.1)


def test_three_steps_reach_one_percent_and_every_step_shrinks_below_1e_8(paper):
    _, _, summary = paper
    levels = summary['rms']
    after = levels['after_step']
    assert after[2] <= 0.01 * levels['nominal_dr']
    assert all(b < a for a, b in zip([levels['nominal_dr'], *after], after[:-1], strict=False))
    assert min(after) < 1e-8


def test_realised_pair_converges_to_the_desired_one_less_half_a_sample(paper):
    scenario, record, summary = paper
    actuator = scenario.plant.actuator
    gain, delay = summary['final_pair']['gain'], summary['final_pair']['delay']
    desired = summary['desired_pair']
    assert actuator.gain_scale * gain == pytest.approx(desired['gain'], rel=1e-3)
    # The hold adds T/2: the realised delay converges to tau_c - T/2 (reference, Sec. 5).
    realised = delay + actuator.extra_delay
    assert realised == pytest.approx(desired['delay'] - 0.5 * scenario.plant.sample_period,
                                     rel=1e-3)


def test_rightmost_root_of_the_desired_pair_matches_the_regression_value(paper):
    _, _, summary = paper
    assert summary['spectrum']['rightmost_root_re'] == pytest.approx(-0.86, abs=0.005)
    assert summary['spectrum']['rightmost_root_im'] == pytest.approx(43.9, abs=0.05)
    assert summary['spectrum']['settling_time'] == pytest.approx(
        math.log(0.02) / summary['spectrum']['rightmost_root_re'], rel=1e-12)


def test_schedule_is_followed(paper):
    scenario, record, _ = paper
    fs = scenario.plant.sample_rate_hz
    on = np.flatnonzero(record.gain != 0)[0]
    assert on == round(5.0 * fs)  # the nominal DR from t = 5 s
    steps = [d for d in record.decisions if d.kind is EventKind.CORRECTION]
    assert steps[0].sample + 1 == round(15.0 * fs)
    # Each applied pair is in force from the sample after its decision.
    for d in steps:
        if d.pair_changed and d.sample + 1 < record.gain.size:
            assert record.gain[d.sample] != d.gain and record.gain[d.sample + 1] == d.gain


def test_runs_are_bit_identical():
    scenario = load_scenario(CONFIG / 'paper_sim.yaml', ['plant_sim.duration=8.0',
                                                         'plant_sim.sensor.noise_std=1e-6'])
    first, second = run_scenario(scenario), run_scenario(scenario)
    assert np.array_equal(first.x_p, second.x_p) and np.array_equal(first.u, second.u)


def test_recursive_beats_single_step_on_the_default_scenario(paper):
    _, _, recursive = paper
    scenario = load_scenario(CONFIG / 'paper_sim.yaml',
                             ['adaptation_supervisor.correction.strategy=single_step'])
    record = run_scenario(scenario)
    single = experiment_summary(scenario.plant, scenario.supervisor, record.x_p,
                                record.decisions)
    assert len(single['rms']['after_step']) == 1
    # Single step: error (b) and the errors beyond k_a, c_a leave a residual vibration.
    assert single['rms']['after_step'][0] > 0.01 * single['rms']['nominal_dr']
    assert recursive['rms']['after_step'][-1] < 1e-3 * single['rms']['after_step'][0]
    # Remark 5/7: the first recursive step is, in its main terms, the single step.
    assert recursive['steps'][0]['k_hat'] == pytest.approx(single['steps'][0]['k_hat'],
                                                           rel=0.02)


def test_mdof_scenario_converges():
    scenario = load_scenario(CONFIG / 'paper_sim_mdof.yaml')
    record = run_scenario(scenario)
    summary = experiment_summary(scenario.plant, scenario.supervisor, record.x_p,
                                 record.decisions)
    assert summary['rms']['after_step'][2] <= 0.01 * summary['rms']['nominal_dr']
    assert summary['spectrum']['rightmost_root_re'] < 0


def test_sweep_scenario_detects_the_drifting_frequency():
    scenario = load_scenario(CONFIG / 'paper_sim_sweep.yaml')
    record = run_scenario(scenario)
    excitation = scenario.plant.excitation
    for d in record.decisions:
        if d.kind is not EventKind.MONITOR:
            # f^ is detected over the last detection window: about its middle's frequency.
            middle = d.time - 0.5 * scenario.supervisor.detection.window
            assert d.frequency_hz == pytest.approx(excitation.frequency_at(middle), abs=2e-3)
    summary = experiment_summary(scenario.plant, scenario.supervisor, record.x_p,
                                 record.decisions)
    # Appendix A: with slow drift the correction still helps, without reaching the floor.
    assert min(summary['rms']['after_step']) < 0.05 * summary['rms']['nominal_dr']


def test_rig_scenario_reaches_the_noise_floor_offline_and_holds_there():
    # config/rig_emulated.yaml offline (dr-simulate's loop): 1e-6 m sensor noise,
    # 0.5e-6 m resolution. Issue target: RMS(x_p) at least 90 % below the nominal DR
    # within 4 steps, then held near the noise floor with corrections suspended by (32).
    scenarios = [load_scenario(CONFIG / 'rig_emulated.yaml', [f'plant_sim.seed={s}'])
                 for s in (1, 2, 3, 4)]
    batch = run_batch(scenarios)
    for i, scenario in enumerate(scenarios):
        summary = experiment_summary(scenario.plant, scenario.supervisor, batch.x_p[i],
                                     batch.decisions[i])
        nominal = summary['rms']['nominal_dr']
        after = summary['rms']['after_step']
        assert 1 <= len(after) <= 4
        assert after[-1] < 0.1 * nominal
        corrections = [d for d in batch.decisions[i] if d.kind is EventKind.CORRECTION]
        last_step = max(d.sample for d in corrections if d.state is State.CORRECTING)
        later = [d for d in corrections if d.sample > last_step]
        assert later and all(d.state is State.HOLDING_NOISE_FLOOR for d in later)
        # Held near the floor to the end: the last 3 cycles read little more than the
        # 1e-6 m of noise (no drift, no amplification).
        final = float(np.sqrt(np.mean(batch.x_p[i][-399:] ** 2)))
        assert final < scenario.supervisor.thresholds.lower


def test_a_pair_longer_than_max_delay_is_held_offline_by_single_and_batch_runs():
    # With f^ detected there is no scenario check of max_delay against the tuned delay:
    # here the nominal pair's 70.9 ms does not fit a 50 ms buffer. The offline runners
    # then hold the previous pair instead of failing (the node graph's counterpart, the
    # controller refusing the set, is tested in test_controller_node.py; this test does
    # not run the graph), each batch case with its own scenario's max_delay.
    overrides = ['adaptation_supervisor.nominal.frequency_hz=0.0',
                 'dr_controller.max_delay=0.05', 'plant_sim.duration=22.0']
    small = load_scenario(CONFIG / 'paper_sim.yaml', overrides)
    record = run_scenario(small)
    on = next(d for d in record.decisions if d.kind is EventKind.DR_ON)
    assert on.state is State.HOLDING and not on.pair_changed
    assert 'max_delay = 0.05' in on.reason and 'holding the previous pair' in on.reason
    assert not record.gain.any()  # the DR never switched on...
    # ...and no correction is computed from the passive response after 15 s.
    assert not any(d.kind is EventKind.CORRECTION for d in record.decisions)
    large = load_scenario(CONFIG / 'paper_sim.yaml', overrides[:1] + overrides[2:])
    batch = run_batch([small, large])
    assert [(d.sample, d.state, d.reason) for d in batch.decisions[0]] == [
        (d.sample, d.state, d.reason) for d in record.decisions]
    assert any(d.kind is EventKind.DR_ON and d.pair_changed for d in batch.decisions[1])


def test_summary_leaves_undone_steps_out_of_after_step_and_reports_the_final_level(paper):
    # Piecewise-constant |x_p| (the RMS of a window is then that constant exactly):
    # passive 10, nominal DR 5, after step 1: 1, after step 2: 2 (worse), undone at 25 s
    # (back to step 1's pair): 1 to the end.
    scenario, record, _ = paper
    from dr_adaptation.supervisor import Decision

    def decision(sample, kind, state, step):
        return Decision(sample, sample / 1000.0, kind, state, '', step, 300.0, 0.07, True,
                        True, 825.0, 1.55, math.nan, math.nan, complex(math.nan, math.nan),
                        math.nan, math.nan, 7.53, sample + 1)

    x_p = np.concatenate([np.full(5000, 10.0), np.full(10000, -5.0), np.full(5000, 1.0),
                          np.full(5000, 2.0), np.full(5000, 1.0)])
    decisions = [decision(4999, EventKind.DR_ON, State.WAITING_STEADY_STATE, 0),
                 decision(14999, EventKind.CORRECTION, State.CORRECTING, 1),
                 decision(19999, EventKind.CORRECTION, State.CORRECTING, 2),
                 decision(24999, EventKind.CORRECTION, State.REVERTED, 1)]
    summary = experiment_summary(scenario.plant, scenario.supervisor, x_p, decisions)
    levels = summary['rms']
    assert (levels['passive'], levels['nominal_dr']) == (10.0, 5.0)
    assert levels['after_step'] == [1.0]  # step 2 was undone: not a step in force
    assert levels['final'] == 1.0
    assert summary['reduction']['final_vs_nominal_dr'] == pytest.approx(0.8, rel=1e-12)
    assert [d['state'] for d in summary['steps']] == ['correcting', 'correcting', 'reverted']
    # A run that ends before its first correction: no steps, the final level is the
    # nominal DR's (what a short rig run gives).
    early = experiment_summary(scenario.plant, scenario.supervisor, x_p[:12000], decisions[:1])
    assert early['rms']['after_step'] == [] and early['rms']['final'] == 5.0


def test_batch_runs_many_scenarios_like_single_runs():
    base = load_scenario(CONFIG / 'paper_sim.yaml', ['plant_sim.duration=26.0'])
    variants = [
        base,
        scenario_from_document(apply_overrides(base.document, [
            'plant_sim.actuator.gain_scale=1.05', 'plant_sim.absorber.stiffness=820.0'])),
        scenario_from_document(apply_overrides(base.document, [
            'adaptation_supervisor.correction.strategy=single_step',
            'plant_sim.sensor.noise_std=1e-7', 'plant_sim.seed=7'])),
    ]
    batch = run_batch(variants)
    for i, scenario in enumerate(variants):
        single = run_scenario(scenario)
        scale = np.max(np.abs(single.x_p))
        assert np.max(np.abs(batch.x_p[i] - single.x_p)) < 1e-9 * scale
        ours = [(d.sample, d.state) for d in batch.decisions[i]]
        assert ours == [(d.sample, d.state) for d in single.decisions]
        for a, b in zip(batch.decisions[i], single.decisions, strict=True):
            assert a.k_hat == pytest.approx(b.k_hat, rel=1e-9)
            assert a.gain == pytest.approx(b.gain, rel=1e-9)


def test_dr_simulate_writes_the_summary_and_figures(tmp_path, capsys):
    from dr_adaptation.cli.simulate import main

    assert main([str(CONFIG / 'paper_sim.yaml'), '--out', str(tmp_path),
                 '--set', 'plant_sim.duration=21.0']) == 0
    summary = json.loads((tmp_path / 'summary.json').read_text())
    for key in ('desired_pair', 'nominal_pair', 'rms', 'steps', 'spectrum'):
        assert key in summary
    assert set(summary['rms']) >= {'passive', 'nominal_dr', 'after_step'}
    assert {'time', 'state', 'k_hat', 'c_hat', 'dk', 'dc', 'gain', 'delay'} <= set(
        summary['steps'][0])
    assert set(summary['spectrum']) >= {'rightmost_root_re', 'rightmost_root_im',
                                        'settling_time', 'correction_interval'}
    assert (tmp_path / 'spectra.png').stat().st_size > 10_000
    assert (tmp_path / 'time_histories.png').stat().st_size > 10_000
    assert 'step 1' in capsys.readouterr().out


def test_dr_simulate_rejects_a_bad_value_naming_the_field(tmp_path, capsys):
    from dr_adaptation.cli.simulate import main

    with pytest.raises(SystemExit) as exit_info:
        main([str(CONFIG / 'paper_sim.yaml'), '--out', str(tmp_path),
              '--set', 'plant_sim.absorber.mass=-0.5'])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert 'plant_sim.absorber.mass' in err and 'greater than 0' in err
    assert not (tmp_path / 'summary.json').exists()


def test_dr_design_prints_pairs_roots_and_intervals(capsys):
    from dr_adaptation.cli.design import main

    assert main([str(CONFIG / 'paper_sim.yaml'), '--json']) == 0
    design = json.loads(capsys.readouterr().out)
    assert design['desired']['gain'] == pytest.approx(273.80, rel=5e-5)
    assert design['desired']['spectral_abscissa'] == pytest.approx(-0.86, abs=0.005)
    assert design['desired']['correction_interval'] == pytest.approx(
        design['desired']['settling_time'] + 3 / 7.53, rel=1e-12)
    assert main([str(CONFIG / 'paper_sim.yaml')]) == 0
    out = capsys.readouterr().out
    assert 'T_c' in out
    # The warning is there exactly when the scenario's 5 s is below T_c (29) of the
    # realised nominal pair (on the default plant it is, by about 1 s).
    realised = design['nominal_realised']['correction_interval']
    assert realised == pytest.approx(design['nominal_realised']['settling_time'] + 3 / 7.53)
    assert bool(design['warnings']) == (realised > 5.0)
    assert ('warning: correction.interval 5 s' in out) == (realised > 5.0)


def test_dr_design_warns_of_an_interval_shorter_than_t_c(tmp_path, capsys):
    from dr_adaptation.cli.design import main

    path = tmp_path / 'short.yaml'
    document = yaml.safe_load((CONFIG / 'paper_sim.yaml').read_text())
    document['adaptation_supervisor']['ros__parameters']['correction']['interval'] = 2.0
    path.write_text(yaml.safe_dump(document))
    assert main([str(path), '--json']) == 0
    design = json.loads(capsys.readouterr().out)
    needed = design['nominal_realised']['correction_interval']
    assert needed > 2.0 and len(design['warnings']) == 1
    assert 'correction.interval 2 s' in design['warnings'][0]
    assert main([str(path)]) == 0
    assert 'warning: correction.interval 2 s' in capsys.readouterr().out


def test_all_states_are_names_in_the_summary(paper):
    _, _, summary = paper
    assert {s['state'] for s in summary['steps']} <= {s.name.lower() for s in State}


def test_batch_gives_tracking_supervisors_the_excitation_as_single_runs_do():
    # A tracking supervisor reading the excitation channel (reference auto: the force
    # when it is measured), beside one reading x_a and one not tracking, in one batch.
    drift = load_scenario(CONFIG / 'paper_sim_drift.yaml', [
        'plant_sim.duration=40.0', 'plant_sim.excitation.frequency_profile.times=[25.0, 45.0]'])
    from_x_a = scenario_from_document(apply_overrides(drift.document, [
        'adaptation_supervisor.tracking.reference=x_a']))
    steady = load_scenario(CONFIG / 'paper_sim.yaml', ['plant_sim.duration=40.0'])
    variants = [drift, from_x_a, steady]
    batch = run_batch(variants)
    for i, scenario in enumerate(variants):
        single = run_scenario(scenario)
        scale = np.max(np.abs(single.x_p))
        assert np.max(np.abs(batch.x_p[i] - single.x_p)) < 1e-9 * scale
        assert [(d.sample, d.state) for d in batch.decisions[i]] == [
            (d.sample, d.state) for d in single.decisions]
        for a, b in zip(batch.decisions[i], single.decisions, strict=True):
            assert a.frequency_hz == pytest.approx(b.frequency_hz, rel=1e-9)
            assert a.gain == pytest.approx(b.gain, rel=1e-9)
    # The two trackers differ: the excitation was really given to the first.
    ours = [d.frequency_hz for d in batch.decisions[0]]
    assert ours != [d.frequency_hz for d in batch.decisions[1]]
