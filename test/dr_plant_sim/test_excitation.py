"""The excitation frequency profile against closed forms and a fine-step integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from dr_common.parameters import ParameterError, validate
from dr_plant_sim.batch import BatchSampledPlant
from dr_plant_sim.config import (
    ExcitationConfig,
    FrequencyProfileConfig,
    PlantSimConfig,
)
from dr_plant_sim.discretize import knot_intervals
from dr_plant_sim.excitation import (
    FrequencyProfile,
    excitation_phase,
    frequency_profile,
    instantaneous_frequency_hz,
)
from dr_plant_sim.plant import second_order_model, state_space
from dr_plant_sim.sampled import SampledPlant
from scipy.integrate import solve_ivp

TWO_PI = 2.0 * math.pi


def profiled(f0: float, times: tuple[float, ...], freqs: tuple[float, ...],
             amplitude: float = 2.0) -> ExcitationConfig:
    return ExcitationConfig(amplitude=amplitude, frequency_hz=f0,
                            frequency_profile=FrequencyProfileConfig(times=times,
                                                                     frequencies_hz=freqs))


# -- validation -----------------------------------------------------------------------


def plant_error(excitation: dict) -> str:
    with pytest.raises(ParameterError) as info:
        validate(PlantSimConfig, {'excitation': excitation}, 'plant_sim.')
    return str(info.value)


def test_bad_profiles_are_refused_naming_the_field() -> None:
    message = plant_error({'frequency_profile': {'times': [1.0, 2.0],
                                                 'frequencies_hz': [7.5]}})
    assert 'plant_sim.excitation.frequency_profile' in message and 'same length' in message
    message = plant_error({'frequency_profile': {'times': [2.0, 2.0],
                                                 'frequencies_hz': [7.5, 7.6]}})
    assert 'strictly increase' in message and 'times[1]' in message
    message = plant_error({'frequency_profile': {'times': [0.0], 'frequencies_hz': [7.5]}})
    assert 'plant_sim.excitation.frequency_profile.times' in message and '0' in message
    message = plant_error({'frequency_profile': {'times': [1.0], 'frequencies_hz': [-1.0]}})
    assert 'plant_sim.excitation.frequency_profile.frequencies_hz' in message
    message = plant_error({'frequency_profile': {'times': [1.0], 'frequencies_hz': [math.nan]}})
    assert 'frequencies_hz' in message
    message = plant_error({'sweep_rate_hz_per_s': 0.1,
                           'frequency_profile': {'times': [1.0], 'frequencies_hz': [7.6]}})
    assert 'plant_sim.excitation' in message and 'sweep_rate_hz_per_s must be 0' in message


def test_empty_profile_is_the_constant_or_the_sweep() -> None:
    assert ExcitationConfig().is_constant
    assert not ExcitationConfig(sweep_rate_hz_per_s=0.1).is_constant
    assert not profiled(7.5, (3.0,), (7.5,)).is_constant
    with pytest.raises(ValueError, match='strictly increase'):
        FrequencyProfile([0.0, 0.0], [1.0, 1.0], [0.0, 0.0])
    with pytest.raises(ValueError, match='begin at 0'):
        FrequencyProfile([1.0], [1.0], [0.0])


# -- phase against closed forms -------------------------------------------------------


def test_ramp_phase_is_the_analytic_quadratic() -> None:
    f0, f1, t1, t2 = 7.5, 8.5, 25.0, 45.0
    excitation = profiled(f0, (t1, t2), (f0, f1))
    rate = (f1 - f0) / (t2 - t1)
    t = np.linspace(0.0, 60.0, 6001)
    cycles = np.where(
        t <= t1, f0 * t,
        np.where(t <= t2, f0 * t + 0.5 * rate * (t - t1) ** 2,
                 f0 * t2 + 0.5 * rate * (t2 - t1) ** 2 + f1 * (t - t2)))
    phase = excitation_phase(excitation, t)
    assert np.abs(phase - TWO_PI * cycles).max() < 1e-12 * TWO_PI * cycles.max()
    frequency = np.where(t <= t1, f0, np.where(t <= t2, f0 + rate * (t - t1), f1))
    np.testing.assert_allclose(instantaneous_frequency_hz(excitation, t), frequency,
                               rtol=1e-14, atol=0)
    # The shorthand: f_0 + rho t and 2 pi (f_0 t + rho t^2 / 2).
    sweep = ExcitationConfig(frequency_hz=f0, sweep_rate_hz_per_s=0.05)
    np.testing.assert_allclose(excitation_phase(sweep, t), TWO_PI * (f0 * t + 0.025 * t * t),
                               rtol=1e-15)
    assert sweep.frequency_at(20.0) == pytest.approx(8.5, rel=1e-15)


def test_step_phase_is_continuous_and_its_rate_is_the_frequency() -> None:
    f0, step_at, width = 7.5, 30.0004, 1e-3  # +2 %, knots off the 1 ms grid
    excitation = profiled(f0, (step_at, step_at + width), (f0, 1.02 * f0))
    profile = frequency_profile(excitation)
    for knot in profile.knots:
        eps = 1e-9
        before, after = excitation_phase(excitation, np.array([knot - eps, knot + eps]))
        # continuous: the jump over 2 eps is what the frequency allows, no more
        assert abs(after - before) <= TWO_PI * 1.02 * f0 * 2 * eps * (1 + 1e-3) + 1e-12
    # phi' = 2 pi f_i, by central differences of the phase (independent of `rate`)
    t = np.array([10.0, step_at + 0.3 * width, step_at + 0.7 * width, 40.0])
    h = 1e-6
    numeric = (excitation_phase(excitation, t + h) - excitation_phase(excitation, t - h)) / (2 * h)
    np.testing.assert_allclose(numeric / TWO_PI, instantaneous_frequency_hz(excitation, t),
                               rtol=1e-6)
    np.testing.assert_allclose(instantaneous_frequency_hz(excitation, [0.0, 29.0, 31.0, 1e4]),
                               [f0, f0, 1.02 * f0, 1.02 * f0], rtol=1e-15)
    # the step's cycles: the trapezoid over its width
    end = step_at + width
    expected = f0 * step_at + 0.5 * (f0 + 1.02 * f0) * width + 1.02 * f0 * (50.0 - end)
    assert excitation_phase(excitation, 50.0) == pytest.approx(TWO_PI * expected, rel=1e-14)


def test_knot_intervals_skip_knots_on_the_grid() -> None:
    profile = frequency_profile(profiled(7.5, (1.0, 1.0005, 2.0, 2.0001, 2.0003),
                                         (7.5, 7.6, 7.6, 7.7, 7.8)))
    assert knot_intervals(profile, 1e-3).tolist() == [1000, 2000]


# -- simulation against a fine-step integration ---------------------------------------


def reference_response(config: PlantSimConfig, n: int) -> np.ndarray:
    """x_p, x_a at t_k from DOP853 at rtol 1e-12, integrated piecewise between knots."""
    ss = state_space(second_order_model(config.primary, config.absorber))
    excitation = config.excitation
    profile = frequency_profile(excitation)
    t = np.arange(n) * config.sample_period

    def rhs(time: float, z: np.ndarray) -> np.ndarray:
        # the phase from the closed form of the segment holding `time`
        j = int(np.searchsorted(profile.starts, time, side='right') - 1)
        tau = time - profile.starts[j]
        cycles = (profile.cycles[j] + profile.frequencies_hz[j] * tau
                  + 0.5 * profile.rates_hz_per_s[j] * tau * tau)
        return ss.a @ z + ss.b_f * excitation.amplitude * math.sin(TWO_PI * cycles)

    edges = [0.0, *[k for k in profile.knots if k < t[-1]], t[-1]]
    z = np.zeros(ss.a.shape[0])
    out = np.empty((2, n))
    for left, right in zip(edges[:-1], edges[1:], strict=True):
        inside = (t >= left) & (t <= right)
        times = t[inside]
        if not times.size or times[-1] < right:
            times = np.append(times, right)
        sol = solve_ivp(rhs, (left, right), z, method='DOP853', t_eval=times,
                        rtol=1e-12, atol=1e-18)
        out[:, inside] = sol.y[:2, :int(inside.sum())]
        z = sol.y[:, -1]
    return out


def simulate(config: PlantSimConfig) -> np.ndarray:
    plant = SampledPlant(config)
    x = np.empty((2, plant.n_samples))
    for k in range(plant.n_samples):
        m = plant.read()
        x[:, k] = m.x_p, m.x_a
        plant.write(0.0)
    return x


@pytest.mark.parametrize('case', ['ramp', 'step'])
def test_profile_matches_fine_integration(case: str) -> None:
    # Steep enough to move the response: 7 -> 12 Hz over 0.6 s, or a 20 % step in
    # 0.4 ms, its knots inside sample intervals (the exact split of discretize).
    if case == 'ramp':
        excitation = profiled(7.0, (0.2003, 0.8003), (7.0, 12.0))
    else:
        excitation = profiled(7.0, (0.30025, 0.30065), (7.0, 8.4))
    config = PlantSimConfig(excitation=excitation, duration=1.2)
    x = simulate(config)
    reference = reference_response(config, x.shape[1])
    scale = np.abs(reference).max()
    # Hermite bound: (w T)^6 / 46080 ~ 1e-11 of the force at 12 Hz (2e-12 within the
    # step); DOP853 at rtol 1e-12 is good to ~1e-11 of the scale (seen: 2e-12 for both).
    # Without the split at the knots the step is 2e-6 off, the ramp 2e-9.
    assert np.abs(x - reference).max() < 1e-10 * scale


def test_profile_through_the_sweep_is_the_sweep() -> None:
    # One representation: knots on the line f_0 + rho t (one off the grid) give the
    # shorthand's run up to the rounding of the two phase formulas.
    rho, duration = 4.0, 1.0
    sweep = PlantSimConfig(excitation=ExcitationConfig(frequency_hz=6.0, sweep_rate_hz_per_s=rho),
                           duration=duration)
    knots = (0.41234, 2.0)
    same = PlantSimConfig(excitation=profiled(6.0, knots, tuple(6.0 + rho * t for t in knots)),
                          duration=duration)
    a, b = simulate(sweep), simulate(same)
    assert np.abs(a - b).max() < 1e-11 * np.abs(a).max()


def test_batch_runs_profiles_as_single_plants() -> None:
    configs = [
        PlantSimConfig(excitation=profiled(7.0, (0.1004, 0.1006), (7.0, 8.0)), duration=0.4),
        PlantSimConfig(excitation=ExcitationConfig(frequency_hz=7.0), duration=0.4),
        PlantSimConfig(excitation=profiled(7.0, (0.1004, 0.1006), (7.0, 8.0)), duration=0.4,
                       seed=3),
        PlantSimConfig(excitation=ExcitationConfig(frequency_hz=7.0, sweep_rate_hz_per_s=2.0),
                       duration=0.4),
        PlantSimConfig(excitation=profiled(9.0, (0.2, 0.3), (9.0, 6.0)), duration=0.4),
    ]
    batch = BatchSampledPlant(configs, chunk_size=64)
    singles = [SampledPlant(c, chunk_size=50) for c in configs]
    for _ in range(batch.n_samples):
        mb = batch.read()
        u = -100.0 * mb.x_a
        for s, plant in enumerate(singles):
            m = plant.read()
            assert m.excitation == pytest.approx(mb.excitation[s], rel=1e-15, abs=1e-15)
            assert m.x_p == pytest.approx(mb.x_p[s], rel=0, abs=1e-15)
            plant.write(u[s])
        batch.write(u)
    for s, plant in enumerate(singles):
        z = plant.true_state
        assert np.abs(batch.true_state[s] - z).max() <= 1e-12 * np.abs(z).max()


def test_chunking_does_not_change_a_profiled_run() -> None:
    # Chunks end inside and around the step's knot interval (k = 300).
    config = PlantSimConfig(excitation=profiled(7.0, (0.30025, 0.30065), (7.0, 8.4)),
                            duration=0.5)
    runs = []
    for chunk in (7, 300, 301, 4096):
        plant = SampledPlant(config, chunk_size=chunk)
        x = []
        for k in range(plant.n_samples):
            x.append(plant.read().x_p)
            plant.write(0.01 * math.sin(0.1 * k))
        runs.append(np.array(x))
    for run in runs[1:]:
        np.testing.assert_array_equal(run, runs[0])
