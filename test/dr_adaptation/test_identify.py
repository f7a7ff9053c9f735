"""Plant identification from a passive sweep (dr_adaptation.identify, dr-identify)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from dr_adaptation.identify import (
    IdentificationError,
    SweepResponse,
    check_sweep_rate,
    equation_error_start,
    excitation_phase,
    fit_plant,
    frequency_response,
    identify,
    keyed,
    model_basis,
    nominal_overrides,
    passive_modes_hz,
    plant_from_vector,
    simulate_passive,
    swept_response,
    vector_from_keyed,
    vector_from_plant,
)
from dr_adaptation.scenario import load_scenario
from dr_plant_sim.config import AbsorberConfig, ChainConfig, PrimaryConfig

ROOT = Path(__file__).resolve().parents[2]
SWEEP = ROOT / 'config' / 'identify_sweep.yaml'
DEFAULT = vector_from_plant(PrimaryConfig(), AbsorberConfig())
MASSES_STIFFNESSES = [0, 1, 3, 4, 6]
DAMPINGS = [2, 5, 7]


def synthetic(theta: np.ndarray, alpha: float = 0.0, window: float = 1.0, n: int = 120,
              std: float = 1e-6, n_chain: int = 0) -> SweepResponse:
    """Noise-free windows of the model itself at 3..15 Hz (force 1 N)."""
    omega = 2 * math.pi * np.linspace(3.0, 15.0, n)
    alphas = np.full(n, alpha)
    hp, ha = swept_response(model_basis(n_chain), theta, omega, alphas, window)
    ones = np.ones(n, dtype=complex)
    return SweepResponse(np.arange(n, dtype=float), omega, alphas, ones, hp, ha,
                         np.full(n, std), np.full(n, std), window)


def test_the_closed_form_is_the_inverse_of_the_dynamic_stiffness_of_1():
    """H_p, H_a solve (K + i w C - w^2 M) q = b_f with the plant model's own matrices."""
    from dr_plant_sim.plant import second_order_model

    w = np.array([20.0, 45.0, 70.0])
    r = frequency_response(model_basis(0), DEFAULT, w)
    model = second_order_model(PrimaryConfig(), AbsorberConfig())
    for i, omega in enumerate(w):
        z = model.stiffness + 1j * omega * model.damping - omega ** 2 * model.mass
        q = np.linalg.solve(z, model.excitation_input)
        assert r.h_p[i] == pytest.approx(q[0], rel=1e-12)
        assert r.h_a[i] == pytest.approx(q[1], rel=1e-12)


def test_the_frequency_derivatives_match_finite_differences():
    basis = model_basis(1)
    theta = np.concatenate([DEFAULT, [1.0, 3000.0, 2.0]])
    w, h = np.array([40.0, 66.0]), 1e-2
    r = frequency_response(basis, theta, w)
    grid = [frequency_response(basis, theta, w + j * h).h_p for j in range(-2, 3)]
    second = (grid[3] - 2 * grid[2] + grid[1]) / h ** 2
    fourth = (grid[4] - 4 * grid[3] + 6 * grid[2] - 4 * grid[1] + grid[0]) / h ** 4
    np.testing.assert_allclose(r.h_p2, second, rtol=1e-4)
    np.testing.assert_allclose(r.h_p4, fourth, rtol=1e-2)


def test_equation_error_is_exact_on_a_noise_free_closed_form():
    np.testing.assert_allclose(equation_error_start(synthetic(DEFAULT)), DEFAULT, rtol=1e-9)


def test_the_fit_recovers_a_noise_free_closed_form_exactly():
    """From the equation-error start, and from a start 20 % off, with a sweep correction."""
    plain = fit_plant(synthetic(DEFAULT))
    np.testing.assert_allclose(plain.values, DEFAULT, rtol=1e-9)
    swept = synthetic(DEFAULT, alpha=0.3, window=1.0)
    off = fit_plant(swept, start=DEFAULT * np.array([1.2, 0.8, 1.2, 0.8, 1.2, 0.8, 1.2, 0.8]))
    np.testing.assert_allclose(off.values, DEFAULT, rtol=1e-8)


def test_an_mdof_chain_is_recovered_from_its_closed_form():
    theta = np.concatenate([DEFAULT, [1.0, 3000.0, 2.0]])
    response = synthetic(theta, n=200, n_chain=1)
    ident = fit_plant(response, n_chain=1, start=theta * np.linspace(0.9, 1.1, theta.size))
    np.testing.assert_allclose(ident.values, theta, rtol=1e-7)
    assert ident.names[8:] == ['primary.chain.masses[0]', 'primary.chain.stiffnesses[0]',
                               'primary.chain.dampings[0]']


def test_standard_errors_agree_with_monte_carlo():
    """Gaussian noise of known std on the closed form: the reported std is the spread."""
    rng = np.random.default_rng(3)
    clean = synthetic(DEFAULT, n=80)
    sigma = 2e-7
    estimates, reported = [], []
    for _ in range(150):
        noisy = clean._replace(
            x_p=clean.x_p + sigma * (rng.normal(size=80) + 1j * rng.normal(size=80)),
            x_a=clean.x_a + sigma * (rng.normal(size=80) + 1j * rng.normal(size=80)),
            std_p=np.full(80, sigma), std_a=np.full(80, sigma))
        ident = fit_plant(noisy)
        estimates.append(ident.values)
        reported.append(ident.std)
    spread = np.std(estimates, axis=0, ddof=1)
    ratio = np.mean(reported, axis=0) / spread
    # 150 draws: the sample std is within +-17 % (3 sigma of its own error) of the truth.
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio
    assert np.all(np.abs(np.mean(estimates, axis=0) - DEFAULT) < 4 * spread / math.sqrt(150))


def test_the_phase_of_a_linear_sweep_is_recovered():
    fs, t = 1000.0, np.arange(20000) / 1000.0
    force = 2.0 * np.sin(2 * math.pi * (4.0 * t + 0.5 * 0.1 * t * t))
    phase = excitation_phase(force, fs)
    np.testing.assert_allclose(phase.omega[1000:-1000] / (2 * math.pi),
                               4.0 + 0.1 * t[1000:-1000], atol=1e-3)
    np.testing.assert_allclose(phase.alpha[1000:-1000], 2 * math.pi * 0.1, rtol=1e-2)


def test_an_unknown_force_is_a_clear_error():
    force = np.full(10000, np.nan)
    with pytest.raises(IdentificationError, match='not known .*--force'):
        excitation_phase(force, 1000.0)
    with pytest.raises(IdentificationError, match='constant'):
        excitation_phase(np.ones(10000), 1000.0)


def test_the_sweep_rate_check_names_a_rate_that_would_do():
    primary, absorber = PrimaryConfig(), AbsorberConfig()
    fast = check_sweep_rate(1.0, primary, absorber)
    assert not fast.ok
    assert fast.max_rate_hz_per_s < 1.0
    assert f'{fast.max_rate_hz_per_s:.3g} Hz/s' in fast.warning(9.0)
    slow = check_sweep_rate(fast.max_rate_hz_per_s * 0.99, primary, absorber)
    assert slow.ok and slow.warning(9.0) == ''
    # eta = 2 pi rho / sigma^2 with sigma the slowest decay of the passive plant.
    assert fast.eta == pytest.approx(2 * math.pi / fast.sigma ** 2)


def test_names_and_overrides_round_trip():
    theta = np.concatenate([DEFAULT, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]])
    values = keyed(theta, 2)
    assert values['primary.chain.stiffnesses'] == [3.0, 4.0]
    np.testing.assert_array_equal(vector_from_keyed(values), theta)
    primary, absorber = plant_from_vector(theta)
    assert primary.chain == ChainConfig(masses=(1.0, 2.0), stiffnesses=(3.0, 4.0),
                                        dampings=(5.0, 6.0))
    scenario = load_scenario(ROOT / 'config' / 'paper_sim.yaml', nominal_overrides(values))
    nominal = scenario.supervisor.nominal
    np.testing.assert_array_equal(vector_from_plant(nominal.primary, nominal.absorber), theta)


@pytest.fixture(scope='module')
def default_sweep():
    scenario = load_scenario(SWEEP)
    record = simulate_passive(scenario.plant)
    return scenario, identify(*record, scenario.plant.sample_rate_hz)


def test_the_default_sweep_identifies_within_the_targets(default_sweep):
    """1e-6 m noise: masses, stiffnesses within 1 %, dampings 10 %, all inside 3 sigma."""
    scenario, ident = default_sweep
    real = vector_from_plant(scenario.plant.primary, scenario.plant.absorber)
    error = np.abs(ident.values - real) / real
    assert np.all(error[MASSES_STIFFNESSES] < 0.01), error
    assert np.all(error[DAMPINGS] < 0.10), error
    assert np.all(np.abs(ident.values - real) < 3 * ident.std), (ident.values - real) / ident.std
    rate = check_sweep_rate(scenario.plant.excitation.sweep_rate_hz_per_s, *ident.plant)
    assert rate.ok


def _steps_to(target: float, after_step: list[float]) -> int:
    return next((i + 1 for i, level in enumerate(after_step) if level <= target), 10 ** 6)


def test_identified_values_reach_99_percent_in_fewer_steps(default_sweep):
    """Below 1 % of the default scenario's nominal-DR RMS, from identified vs shipped values."""
    from dr_adaptation.runner import run_scenario
    from dr_adaptation.spectrum import coupled_spectrum
    from dr_adaptation.summary import effective_pair, experiment_summary, nominal_pair

    _, ident = default_sweep
    values = keyed(ident.values, 0)
    summaries = {}
    for label, sets in (('shipped', []), ('identified', nominal_overrides(values))):
        scenario = load_scenario(ROOT / 'config' / 'paper_sim.yaml', sets)
        record = run_scenario(scenario)
        summaries[label] = experiment_summary(scenario.plant, scenario.supervisor, record.x_p,
                                              record.decisions)
        if label == 'identified':
            pair = effective_pair(scenario.plant,
                                  *nominal_pair(scenario.supervisor,
                                                scenario.supervisor.nominal.frequency_hz))
            sigma = coupled_spectrum(scenario.plant.primary, scenario.plant.absorber,
                                     *pair).spectral_abscissa
            assert sigma < 0, 'the realised nominal pair of identified values is unstable'
    target = 0.01 * summaries['shipped']['rms']['nominal_dr']
    steps = {k: _steps_to(target, s['rms']['after_step']) for k, s in summaries.items()}
    assert steps['identified'] < steps['shipped'] < 10 ** 6, steps


def _family_sweep(index: int):
    """Build a passive sweep of family case ``index``, designed from its nominal values."""
    from dr_adaptation.study.config import load_study
    from dr_adaptation.study.family import case_scenario, draw_case

    study = load_study(ROOT / 'config' / 'study_robustness.yaml')
    inputs, seed = draw_case(study.config, study.config.seed, index)
    case = case_scenario(study.base_document, study.config, inputs, seed, None, index)
    nominal = case.supervisor.nominal
    modes = passive_modes_hz(nominal.primary, nominal.absorber)
    low, high = modes[0], modes[-1]
    spread = high - low
    start, stop = max(0.5, low - 0.5 * spread), high + 0.5 * spread
    rate = 0.5 * check_sweep_rate(1.0, nominal.primary, nominal.absorber).max_rate_hz_per_s
    duration = (stop - start) / rate
    sets = [f'plant_sim.excitation.frequency_hz={start}',
            f'plant_sim.excitation.sweep_rate_hz_per_s={rate}', f'plant_sim.duration={duration}',
            'plant_sim.sensor.noise_std=1e-6']
    from dr_adaptation.scenario import apply_overrides, scenario_from_document

    return scenario_from_document(apply_overrides(case.document, sets), f'case {index}'), case


#: Family cases: of the first 16, ten have a sweep of at most 400 s at half the fastest
#: rate that would do (the bench runs all ten); 0, 2 and 7 of them. On most family plants
#: the realised pair of even the real values is unstable (the coupling to the primary
#: and the actuator's errors); case 50 is one of the few (of the first 60) where it is
#: stable with a sweep under 400 s.
FAMILY_CASES = [0, 2, 7, 50]


@pytest.mark.parametrize('index', FAMILY_CASES)
def test_family_plants_identify_within_the_targets(index):
    from dr_adaptation.spectrum import coupled_spectrum
    from dr_adaptation.summary import effective_pair
    from dr_adaptation.tuning import tuned_pair

    sweep, case = _family_sweep(index)
    assert sweep.plant.duration <= 400.0
    record = simulate_passive(sweep.plant)
    ident = identify(*record, sweep.plant.sample_rate_hz)
    real = vector_from_plant(sweep.plant.primary, sweep.plant.absorber)
    error = np.abs(ident.values - real) / real
    assert np.all(error[MASSES_STIFFNESSES] < 0.01), error
    assert np.all(error[DAMPINGS] < 0.10), error
    assert np.all(np.abs(ident.values - real) < 3 * ident.std), (ident.values - real) / ident.std
    # The realised nominal pair of the identified values has the decay of that of the
    # real values (spectrum of (5)), so it is stable where that one is.
    _, absorber = ident.plant
    frequency = case.supervisor.nominal.frequency_hz

    def realised_sigma(a: AbsorberConfig) -> float:
        pair = tuned_pair(a.mass, a.total_stiffness, a.total_damping, frequency)
        g, tau = effective_pair(case.plant, float(pair.gain), float(pair.delay))
        return coupled_spectrum(case.plant.primary, case.plant.absorber, g, tau).spectral_abscissa

    real_sigma, identified_sigma = realised_sigma(case.plant.absorber), realised_sigma(absorber)
    assert abs(identified_sigma - real_sigma) < 0.02, (identified_sigma, real_sigma)
    if real_sigma < 0:
        assert identified_sigma < 0


# --------------------------------------------------------------------------- the tool
def test_dr_identify_writes_values_yaml_and_figure(tmp_path, capsys):
    from dr_adaptation.cli import identify as tool

    out = tmp_path / 'ident'
    assert tool.main([str(SWEEP), '--out', str(out), '--set', 'plant_sim.duration=120']) == 0
    document = json.loads((out / 'identified.json').read_text())
    assert set(document['values']) == set(document['std'])
    assert document['values']['primary.mass'] == pytest.approx(2.0, rel=0.01)
    assert (out / 'identification.png').stat().st_size > 10000
    section = yaml.safe_load((out / 'identified.yaml').read_text())
    nominal = section['adaptation_supervisor']['ros__parameters']['nominal']
    assert nominal['absorber_stiffness'] == document['values']['absorber.stiffness']
    assert len(document['bands']) == 8

    from dr_adaptation.cli import simulate

    assert simulate.main([str(ROOT / 'config' / 'paper_sim.yaml'), '--out', str(tmp_path / 's'),
                          '--nominal-from', str(out), '--no-plots',
                          '--set', 'plant_sim.duration=6']) == 0
    summary = json.loads((tmp_path / 's' / 'summary.json').read_text())
    from dr_adaptation.tuning import tuned_pair

    v = document['values']
    pair = tuned_pair(v['absorber.mass'], v['absorber.stiffness'] + v['absorber.ground_stiffness'],
                      v['absorber.damping'] + v['absorber.ground_damping'], 7.53)
    assert summary['nominal_pair']['gain'] == pytest.approx(float(pair.gain), rel=1e-12)


def test_a_too_fast_sweep_is_a_warning_with_a_rate(tmp_path, capsys):
    from dr_adaptation.cli import identify as tool

    out = tmp_path / 'fast'
    assert tool.main([str(SWEEP), '--out', str(out), '--no-plots', '--set',
                      'plant_sim.excitation.sweep_rate_hz_per_s=0.5', '--set',
                      'plant_sim.duration=18']) == 0
    printed = capsys.readouterr().out
    assert 'warning: the sweep is too fast' in printed
    assert 'a rate of at most' in printed
    assert json.loads((out / 'identified.json').read_text())['sweep']['slow_enough'] is False


def test_a_bag_without_force_needs_a_named_force_signal(tmp_path, capsys):
    from dr_adaptation.bag import write_run_record
    from dr_adaptation.cli import identify as tool
    from dr_adaptation.runner import run_scenario

    scenario = load_scenario(SWEEP, ['plant_sim.duration=40',
                                     'plant_sim.excitation.sweep_rate_hz_per_s=0.2'])
    record = run_scenario(scenario)
    assert not np.any(record.u)
    rig = record._replace(excitation=np.full_like(record.excitation, np.nan))
    bag = write_run_record(tmp_path / 'bag', rig, scenario)
    with pytest.raises(SystemExit) as exc:
        tool.main([str(bag), '--out', str(tmp_path / 'a'), '--no-plots'])
    assert exc.value.code == 2
    assert 'name a force signal' in capsys.readouterr().err
    assert tool.main([str(bag), '--out', str(tmp_path / 'b'), '--no-plots',
                      '--force', 'scenario']) == 0
    document = json.loads((tmp_path / 'b' / 'identified.json').read_text())
    assert document['values']['absorber.stiffness'] == pytest.approx(800.0, rel=0.01)
