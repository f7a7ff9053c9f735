"""BatchSampledPlant against one SampledPlant per scenario."""

from __future__ import annotations

import numpy as np
import pytest
from dr_plant_sim.batch import BatchSampledPlant
from dr_plant_sim.config import (
    AbsorberConfig,
    ActuatorConfig,
    ChainConfig,
    ExcitationConfig,
    PlantSimConfig,
    PrimaryConfig,
    SensorConfig,
)
from dr_plant_sim.sampled import SampledPlant, SimulationError


def scenarios() -> list[PlantSimConfig]:
    """Scenarios that differ in every per-scenario parameter (and excitation kind)."""
    out = []
    for i in range(6):
        out.append(
            PlantSimConfig(
                primary=PrimaryConfig(mass=2.0 + 0.1 * i, stiffness=8000.0 - 300.0 * i),
                absorber=AbsorberConfig(mass=0.5 + 0.02 * i, stiffness=800.0 + 10.0 * i),
                excitation=ExcitationConfig(
                    amplitude=1.0 + 0.5 * i,
                    frequency_hz=6.0 + i,
                    sweep_rate_hz_per_s=0.8 if i % 2 else 0.0,
                ),
                actuator=ActuatorConfig(
                    gain_scale=0.9 + 0.03 * i,
                    extra_delay=0.7e-3 * i,
                    max_force=0.3 if i % 3 == 1 else 0.0,
                ),
                sensor=SensorConfig(noise_std=1e-7 * (i % 3), resolution=1e-8 * (i % 2)),
                duration=1.0,
                seed=100 + i,
            )
        )
    return out


def shared_scenarios(groups: int) -> list[PlantSimConfig]:
    """Build scenarios sharing the actuator delay, with ``groups`` distinct excitations."""
    excitations = [
        ExcitationConfig(amplitude=2.0, frequency_hz=7.5),
        ExcitationConfig(amplitude=1.0, frequency_hz=9.0, sweep_rate_hz_per_s=0.5),
    ]
    return [
        PlantSimConfig(
            absorber=AbsorberConfig(stiffness=780.0 + 10.0 * i),
            excitation=excitations[i % groups],
            actuator=ActuatorConfig(gain_scale=0.95, extra_delay=0.8e-3, max_force=0.2),
            sensor=SensorConfig(noise_std=1e-7),
            duration=1.0,
            seed=i,
        )
        for i in range(5)
    ]


SETS = {
    'all differ': scenarios,
    'shared excitation and delay': lambda: shared_scenarios(1),
    'two excitation groups': lambda: shared_scenarios(2),
}


@pytest.mark.parametrize('name', list(SETS))
def test_batch_agrees_with_single_plants(name: str) -> None:
    configs = SETS[name]()
    batch = BatchSampledPlant(configs)
    singles = [SampledPlant(c) for c in configs]
    assert batch.n_scenarios == len(configs)
    rng = np.random.default_rng(0)
    worst = 0.0
    for k in range(batch.n_samples):
        mb = batch.read()
        # A feedback through the measurement, so any disagreement would propagate.
        u = -200.0 * mb.x_a + 0.05 * rng.normal(size=len(configs))
        for s, plant in enumerate(singles):
            m = plant.read()
            assert m.sample == mb.sample == k and m.time == mb.time
            scale = 1e-3
            worst = max(worst, abs(m.x_p - mb.x_p[s]) / scale, abs(m.x_a - mb.x_a[s]) / scale)
            assert m.excitation == pytest.approx(mb.excitation[s], rel=1e-15, abs=1e-15)
            plant.write(u[s])
        batch.write(u)
        forces = batch.realised_force
        for s, plant in enumerate(singles):
            early, late = plant.realised_force
            assert forces.early[s] == pytest.approx(early, rel=1e-12, abs=1e-15)
            assert forces.late[s] == pytest.approx(late, rel=1e-12, abs=1e-15)
    # Only the summation order differs (einsum vs dot): rounding, ~1e-15 of the scale.
    assert worst < 1e-12
    states = batch.true_state
    for s, plant in enumerate(singles):
        z = plant.true_state
        assert np.abs(states[s] - z).max() <= 1e-12 * np.abs(z).max()
    np.testing.assert_array_equal(batch.saturation_count, [p.saturation_count for p in singles])
    assert batch.saturation_count.sum() > 0


def test_batch_of_chain_plants() -> None:
    chain = ChainConfig(masses=(1.0,), stiffnesses=(2000.0,), dampings=(1.0,))
    configs = [
        PlantSimConfig(primary=PrimaryConfig(chain=chain, mass=m), duration=0.3)
        for m in (1.5, 2.5)
    ]
    batch = BatchSampledPlant(configs)
    singles = [SampledPlant(c) for c in configs]
    for _ in range(batch.n_samples):
        batch.write(np.array([0.1, -0.1]))
        for s, plant in enumerate(singles):
            plant.write((0.1, -0.1)[s])
    for s, plant in enumerate(singles):
        assert batch.true_state[s] == pytest.approx(plant.true_state, rel=1e-12, abs=1e-18)


def test_mismatched_scenarios_are_refused() -> None:
    base = PlantSimConfig(duration=1.0)
    with pytest.raises(ValueError, match='sample_rate_hz'):
        BatchSampledPlant([base, base.model_copy(update={'sample_rate_hz': 2000.0})])
    with pytest.raises(ValueError, match='number of samples'):
        BatchSampledPlant([base, base.model_copy(update={'duration': 2.0})])
    chain = PrimaryConfig(chain=ChainConfig(masses=(1.0,), stiffnesses=(1.0,), dampings=(0.0,)))
    with pytest.raises(ValueError, match='degrees of freedom'):
        BatchSampledPlant([base, base.model_copy(update={'primary': chain})])
    with pytest.raises(ValueError, match='at least one'):
        BatchSampledPlant([])


def test_bad_commands_and_the_end_of_the_run() -> None:
    batch = BatchSampledPlant([PlantSimConfig(duration=0.002)] * 3)
    with pytest.raises(ValueError, match='shape'):
        batch.write(np.zeros(2))
    with pytest.raises(ValueError, match=r'scenarios \[1\]'):
        batch.write(np.array([0.0, np.nan, 0.0]))
    assert batch.sample == 0
    batch.write(np.zeros(3))
    with pytest.raises(SimulationError, match='written at sample 1'):
        batch.write(np.zeros(3), sample=0)
    batch.write(np.zeros(3))
    with pytest.raises(SimulationError, match='after the end'):
        batch.write(np.zeros(3))
    with pytest.raises(SimulationError, match='run is over'):
        batch.read()


def test_reset_restarts_every_scenario() -> None:
    configs = scenarios()[:3]
    batch = BatchSampledPlant(configs, chunk_size=17)
    u = np.array([0.1, -0.2, 0.3])
    first = []
    for _ in range(50):
        first.append(batch.read().x_a)
        batch.write(u)
    batch.reset()
    for k in range(50):
        np.testing.assert_array_equal(batch.read().x_a, first[k])
        batch.write(u)
