"""SampledPlant: sensors, actuator, the read / write cycle and its errors."""

from __future__ import annotations

import importlib
import math
import sys

import numpy as np
import pytest
from dr_plant_sim.config import (
    ActuatorConfig,
    ExcitationConfig,
    PlantSimConfig,
    SensorConfig,
)
from dr_plant_sim.sampled import SampledPlant, SimulationError


def config(**kwargs: object) -> PlantSimConfig:
    values: dict[str, object] = {'duration': 0.5}
    values.update(kwargs)
    return PlantSimConfig(**values)


def run(plant: SampledPlant, commands: np.ndarray | None = None) -> np.ndarray:
    """Read and write every sample; rows (x_p, x_a, excitation) of the measurements."""
    out = np.empty((plant.n_samples, 3))
    for k in range(plant.n_samples):
        m = plant.read()
        assert m.sample == k
        out[k] = m.x_p, m.x_a, m.excitation
        plant.write(0.0 if commands is None else commands[k])
    return out


def true_run(cfg: PlantSimConfig, commands: np.ndarray | None = None) -> np.ndarray:
    """Return the true (noise-free) x_p, x_a of the same scenario, via true_state."""
    noiseless = cfg.model_copy(update={'sensor': SensorConfig()})
    plant = SampledPlant(noiseless)
    out = np.empty((plant.n_samples, 2))
    for k in range(plant.n_samples):
        out[k] = plant.true_state[:2]
        plant.write(0.0 if commands is None else commands[k])
    return out


def test_noise_stream_is_the_per_sample_stream_whatever_the_chunk() -> None:
    std = 1e-6
    cfg = config(sensor=SensorConfig(noise_std=std), seed=42)
    truth = true_run(cfg)
    rng = np.random.default_rng(42)
    expected = np.array([[rng.normal(0.0, std), rng.normal(0.0, std)] for _ in truth])
    for chunk in (1, 7, 64, 4096):
        measured = run(SampledPlant(cfg, chunk_size=chunk))
        # Same draws, same additions: bit-identical.
        np.testing.assert_array_equal(measured[:, :2], truth + expected)


def test_quantisation() -> None:
    res = 1e-7
    cfg = config(sensor=SensorConfig(resolution=res))
    truth = true_run(cfg)
    measured = run(SampledPlant(cfg))[:, :2]
    steps = measured / res
    assert np.abs(steps - np.round(steps)).max() < 1e-6
    assert np.abs(measured - truth).max() <= 0.5 * res * (1 + 1e-9)
    np.testing.assert_array_equal(measured, res * np.round(truth / res))


def test_noise_then_quantisation() -> None:
    std, res = 3e-7, 1e-7
    cfg = config(sensor=SensorConfig(noise_std=std, resolution=res), seed=3)
    truth = true_run(cfg)
    rng = np.random.default_rng(3)
    noise = rng.normal(0.0, std, size=(len(truth), 2))
    expected = res * np.round((truth + noise) / res)
    np.testing.assert_array_equal(run(SampledPlant(cfg))[:, :2], expected)


def test_excitation_is_the_configured_sine() -> None:
    exc = ExcitationConfig(amplitude=1.5, frequency_hz=11.0, sweep_rate_hz_per_s=3.0)
    cfg = config(excitation=exc)
    measured = run(SampledPlant(cfg))[:, 2]
    times = [k * cfg.sample_period for k in range(len(measured))]
    expected = [1.5 * math.sin(exc.phase_at(t)) for t in times]
    assert measured == pytest.approx(expected, rel=0, abs=1e-12)


def test_realised_force_follows_the_delay_split_and_gain() -> None:
    # extra_delay = 2.4 T: m = 2, r = 0.4 T. F on [t_k, t_k + r) is from u_{k-3},
    # on [t_k + r, t_{k+1}) from u_{k-2}, both scaled by gain_scale.
    cfg = config(actuator=ActuatorConfig(gain_scale=0.9, extra_delay=2.4e-3))
    plant = SampledPlant(cfg)
    assert plant.sampled_map.delay_samples == 2
    assert plant.sampled_map.delay_fraction == pytest.approx(0.4e-3)
    commands = [float(k + 1) for k in range(10)]

    def u(j: int) -> float:
        return commands[j] if j >= 0 else 0.0

    for k, command in enumerate(commands):
        plant.write(command)
        early, late = plant.realised_force
        assert early == pytest.approx(0.9 * u(k - 3), rel=1e-15)
        assert late == pytest.approx(0.9 * u(k - 2), rel=1e-15)


def test_actuator_saturation() -> None:
    cfg = config(actuator=ActuatorConfig(gain_scale=2.0, max_force=1.0))
    plant = SampledPlant(cfg)
    for u, expected in ((0.3, 0.6), (0.6, 1.0), (-2.0, -1.0), (0.5, 1.0), (-0.25, -0.5)):
        plant.write(u)
        assert plant.realised_force.late == expected
    assert plant.saturation_count == 2  # 0.5 * 2 = 1.0 is at the limit, not beyond


def test_saturated_force_drives_the_plant_like_the_clipped_command() -> None:
    limited = config(actuator=ActuatorConfig(max_force=0.5))
    rng = np.random.default_rng(0)
    commands = rng.normal(size=config().n_samples)
    a = true_run(limited, commands)
    b = true_run(config(), np.clip(commands, -0.5, 0.5))
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_command_is_refused(bad: float) -> None:
    plant = SampledPlant(config())
    plant.write(0.1)
    before = plant.true_state
    with pytest.raises(ValueError, match='command u for sample 1'):
        plant.write(bad)
    assert plant.sample == 1
    np.testing.assert_array_equal(plant.true_state, before)


def test_write_after_the_end_and_read_after_the_end() -> None:
    plant = SampledPlant(config(duration=0.005))
    assert plant.n_samples == 5
    run(plant)
    with pytest.raises(SimulationError, match='after the end'):
        plant.write(0.0)
    with pytest.raises(SimulationError, match='run is over'):
        plant.read()


def test_write_for_the_wrong_sample() -> None:
    plant = SampledPlant(config())
    plant.write(0.0, sample=0)
    with pytest.raises(SimulationError, match='sample 0 written at sample 1'):
        plant.write(0.0, sample=0)


def test_read_is_idempotent_and_writes_need_no_read() -> None:
    cfg = config(sensor=SensorConfig(noise_std=1e-6), seed=5)
    a = SampledPlant(cfg)
    b = SampledPlant(cfg)
    for k in range(100):
        first = a.read()
        assert a.read() == first
        if k % 3 == 0:
            assert b.read() == first  # b skips reads, yet sees the same samples
        a.write(0.01 * k)
        b.write(0.01 * k)


def test_determinism_and_seeds() -> None:
    cfg = config(sensor=SensorConfig(noise_std=1e-6), seed=11)
    commands = np.sin(np.arange(cfg.n_samples))
    first = run(SampledPlant(cfg), commands)
    np.testing.assert_array_equal(first, run(SampledPlant(cfg), commands))
    other = run(SampledPlant(cfg.model_copy(update={'seed': 12})), commands)
    assert not np.array_equal(first, other)


def test_reset_restarts_the_run() -> None:
    cfg = config(
        sensor=SensorConfig(noise_std=1e-6),
        actuator=ActuatorConfig(extra_delay=1.5e-3, max_force=0.5),
        seed=2,
    )
    commands = np.cos(np.arange(cfg.n_samples))
    plant = SampledPlant(cfg)
    first = run(plant, commands)
    saturations = plant.saturation_count
    plant.reset()
    assert plant.sample == 0 and plant.time == 0.0
    assert plant.realised_force == (0.0, 0.0)
    np.testing.assert_array_equal(plant.true_state, np.zeros(4))
    np.testing.assert_array_equal(first, run(plant, commands))
    assert plant.saturation_count == saturations


def test_true_state_is_a_copy_and_properties() -> None:
    plant = SampledPlant(config())
    plant.write(1.0)
    state = plant.true_state
    state[:] = 99.0
    assert not np.array_equal(plant.true_state, state)
    assert plant.sample_period == 1e-3
    assert plant.sample_rate_hz == 1000.0
    assert plant.n_samples == 500
    assert plant.time == pytest.approx(1e-3)


def test_core_modules_import_without_ros(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, 'rclpy', None)  # any rclpy import would fail
    for name in ('dr_plant_sim.discretize', 'dr_plant_sim.sampled', 'dr_plant_sim.batch'):
        monkeypatch.delitem(sys.modules, name, raising=False)
        importlib.import_module(name)
