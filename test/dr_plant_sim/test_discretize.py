"""The exact sampled map against independent computations.

The reference plant is :class:`NewtonModel`, the equations of motion written here force
by force for each mass (eq. (1) and Appendix B), not the code's ``second_order_model``;
``test_state_space_is_newtons_law`` compares the two.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from dr_plant_sim.config import (
    AbsorberConfig,
    ActuatorConfig,
    ExcitationConfig,
    PlantSimConfig,
    PrimaryConfig,
)
from dr_plant_sim.discretize import (
    ExcitationBasis,
    excitation_samples,
    sampled_map,
    split_extra_delay,
)
from dr_plant_sim.plant import second_order_model, state_space
from dr_plant_sim.sampled import SampledPlant
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

PERIOD = 1.0e-3


def default_config(extra_delay: float = 0.8e-3, **kwargs: object) -> PlantSimConfig:
    return PlantSimConfig(
        actuator=ActuatorConfig(gain_scale=0.95, extra_delay=extra_delay), **kwargs
    )


class NewtonModel:
    """z' = A z + b_u u + b_f f of the plant, from Newton's law for each mass.

    DOFs q = [x_p, x_a, x_1, ..., x_n], z = [q, q']. The primary is grounded by k_p, c_p;
    the absorber couples to it by k_a, c_a and is grounded by k_g, c_g; the actuator
    pushes +u on the absorber and -u on the primary; f acts on the primary; chain mass
    i hangs on the one before it (the primary for i = 1) by k_i, c_i (Appendix B).
    """

    def __init__(self, config: PlantSimConfig) -> None:
        self.primary, self.absorber, self.chain = (config.primary, config.absorber,
                                                   config.primary.chain)
        n = 2 + len(self.chain.masses)
        self.a = np.column_stack([self.derivative(np.eye(2 * n)[j], 0.0, 0.0)
                                  for j in range(2 * n)])
        self.b_u = self.derivative(np.zeros(2 * n), 1.0, 0.0)
        self.b_f = self.derivative(np.zeros(2 * n), 0.0, 1.0)

    def derivative(self, z: NDArray[np.float64], u: float, f: float) -> NDArray[np.float64]:
        n = z.size // 2
        x, v = z[:n], z[n:]
        pr, ab = self.primary, self.absorber
        force = np.zeros(n)
        force[0] = -pr.stiffness * x[0] - pr.damping * v[0] - u + f
        link = ab.stiffness * (x[1] - x[0]) + ab.damping * (v[1] - v[0])  # pulls p to a
        force[0] += link
        force[1] = -link - ab.ground_stiffness * x[1] - ab.ground_damping * v[1] + u
        masses = [pr.mass, ab.mass]
        previous = 0
        for i, (m_i, k_i, c_i) in enumerate(zip(self.chain.masses, self.chain.stiffnesses,
                                                 self.chain.dampings, strict=True)):
            dof = 2 + i
            link = k_i * (x[dof] - x[previous]) + c_i * (v[dof] - v[previous])
            force[previous] += link
            force[dof] -= link
            masses.append(m_i)
            previous = dof
        return np.concatenate([v, force / np.array(masses)])


def eigen_integrals(config: PlantSimConfig):
    """Phi, Gamma_a, Gamma_b, Gamma_osc from A = V diag(lambda) V^-1 (closed forms)."""
    ss = NewtonModel(config)
    lam, vec = np.linalg.eig(ss.a)
    inv = np.linalg.inv(vec)
    t = config.sample_period
    _, r = split_extra_delay(config.actuator.extra_delay, t)

    def through(diagonal: np.ndarray, b: np.ndarray) -> np.ndarray:
        return vec @ (diagonal * (inv @ b))

    phi = (vec * np.exp(lam * t)) @ inv
    # int_r^T e^{lambda (T - s)} ds and int_0^r e^{lambda (T - s)} ds
    late = through((np.exp(lam * (t - r)) - 1.0) / lam, ss.b_u)
    early = through((np.exp(lam * t) - np.exp(lam * (t - r))) / lam, ss.b_u)
    # a sin(phi_k + w s) = a Im(e^{j phi_k} e^{j w s}):
    # response = a (cos phi_k Im K + sin phi_k Re K), K = int e^{A (T - s)} e^{j w s} ds b_f
    w = 2.0 * math.pi * config.excitation.frequency_hz
    k = through((np.exp(1j * w * t) - np.exp(lam * t)) / (1j * w - lam), ss.b_f)
    osc = config.excitation.amplitude * np.column_stack([k.imag, k.real])
    return phi.real, early.real, late.real, osc


@pytest.mark.parametrize('extra_delay', [0.0, 0.8e-3, 2.3e-3])
def test_map_matches_eigendecomposition(extra_delay: float) -> None:
    config = default_config(extra_delay)
    m = sampled_map(config)
    phi, early, late, osc = eigen_integrals(config)
    # expm (Pade, scaling and squaring) and the eigendecomposition of this
    # well-conditioned A (cond(V) ~ 10) agree to rounding: 1e-12 relative.
    assert m.transition == pytest.approx(phi, rel=0, abs=1e-12 * np.abs(phi).max())
    assert m.late_force_input == pytest.approx(late, rel=0, abs=1e-12 * np.abs(late).max())
    scale = np.abs(late).max()
    assert m.early_force_input == pytest.approx(early, rel=0, abs=1e-12 * scale)
    assert m.excitation_input == pytest.approx(osc, rel=0, abs=1e-12 * np.abs(osc).max())
    whole, rest = split_extra_delay(extra_delay, PERIOD)
    assert (m.delay_samples, m.delay_fraction) == (whole, pytest.approx(rest, abs=1e-15))


def decoupled_config(**excitation: float) -> PlantSimConfig:
    """Absorber and primary not coupled, both undamped: two independent oscillators."""
    return PlantSimConfig(
        primary=PrimaryConfig(mass=2.0, stiffness=8000.0, damping=0.0),
        absorber=AbsorberConfig(
            mass=0.5, stiffness=0.0, damping=0.0, ground_stiffness=850.0, ground_damping=0.0
        ),
        excitation=ExcitationConfig(**excitation),
        duration=20.0,
    )


def chain_config() -> PlantSimConfig:
    """Return the default plant with a 2-mass chain behind the primary (Appendix B)."""
    from dr_plant_sim.config import ChainConfig

    chain = ChainConfig(masses=(1.0, 0.5), stiffnesses=(3000.0, 1000.0), dampings=(2.0, 1.0))
    return PlantSimConfig(primary=PrimaryConfig(chain=chain),
                          actuator=ActuatorConfig(extra_delay=0.3e-3))


@pytest.mark.parametrize('config', [default_config(0.0), default_config(0.8e-3),
                                    chain_config(), decoupled_config(amplitude=1.0)],
                         ids=['2dof', '2dof_extra_delay', 'chain', 'decoupled'])
def test_state_space_is_newtons_law(config: PlantSimConfig) -> None:
    ss = state_space(second_order_model(config.primary, config.absorber))
    newton = NewtonModel(config)
    assert ss.a == pytest.approx(newton.a, rel=0, abs=1e-12 * np.abs(newton.a).max())
    assert ss.b_u == pytest.approx(newton.b_u, rel=0, abs=1e-15)
    assert ss.b_f == pytest.approx(newton.b_f, rel=0, abs=1e-15)


@pytest.mark.parametrize('config', [default_config(0.0), default_config(0.8e-3),
                                    chain_config()],
                         ids=['2dof', '2dof_extra_delay', 'chain'])
def test_one_interval_matches_fine_runge_kutta(config: PlantSimConfig) -> None:
    """One sample interval of the map against DOP853 on Newton's equations (NewtonModel)."""
    m = sampled_map(config)
    ss = NewtonModel(config)
    n = ss.b_u.size // 2
    rng = np.random.default_rng(7)
    z0 = rng.normal(size=2 * n) * np.concatenate([np.full(n, 1e-3), np.full(n, 1e-1)])
    phase0 = 1.234
    f_early, f_late = 0.7, -0.4
    w = 2.0 * math.pi * config.excitation.frequency_hz
    a = config.excitation.amplitude

    def rhs(force: float):
        def f(s: float, z: np.ndarray) -> np.ndarray:
            return ss.derivative(z, force, a * math.sin(phase0 + w * s))

        return f

    r = m.delay_fraction
    z = z0
    # The force jumps at s = r: integrate the two pieces separately.
    for start, stop, force in ((0.0, r, f_early), (r, PERIOD, f_late)):
        if stop > start:
            sol = solve_ivp(
                rhs(force), (start, stop), z, method='DOP853', rtol=1e-13, atol=1e-18
            )
            z = sol.y[:, -1]
    inputs = np.concatenate([z0, [math.cos(phase0), math.sin(phase0), f_early, f_late]])
    z_map = m.augmented @ inputs
    # DOP853 at rtol 1e-13 over one short step: ~1e-12 relative per component.
    assert z_map == pytest.approx(z, rel=1e-10, abs=1e-16)


def test_free_undamped_oscillators_follow_cosines() -> None:
    config = decoupled_config(amplitude=0.0)
    phi = sampled_map(config).transition
    w_p = math.sqrt(8000.0 / 2.0)
    w_a = math.sqrt(850.0 / 0.5)
    z = np.array([1.0e-3, 2.0e-3, 0.0, 0.0])
    steps = 20_000
    x = np.empty((steps + 1, 2))
    x[0] = z[:2]
    for k in range(steps):
        z = phi @ z
        x[k + 1] = z[:2]
    t = np.arange(steps + 1) * PERIOD
    # Rounding accumulates as a phase error ~ k eps: below 1e-11 after 2e4 steps.
    assert x[:, 0] == pytest.approx(1.0e-3 * np.cos(w_p * t), rel=0, abs=1e-3 * 1e-11)
    assert x[:, 1] == pytest.approx(2.0e-3 * np.cos(w_a * t), rel=0, abs=2e-3 * 1e-11)


def test_forced_undamped_primary_from_rest() -> None:
    # m x'' + k x = a sin(w t), x(0) = x'(0) = 0:
    # x(t) = a / (m (w0^2 - w^2)) (sin w t - (w / w0) sin w0 t).
    amplitude, frequency = 2.0, 7.5
    config = decoupled_config(amplitude=amplitude, frequency_hz=frequency)
    plant = SampledPlant(config)
    n = plant.n_samples
    x_p = np.empty(n)
    for k in range(n):
        x_p[k] = plant.read().x_p
        plant.write(0.0)
    t = np.arange(n) * PERIOD
    w, w0 = 2.0 * math.pi * frequency, math.sqrt(8000.0 / 2.0)
    exact = amplitude / (2.0 * (w0**2 - w**2)) * (np.sin(w * t) - w / w0 * np.sin(w0 * t))
    assert x_p == pytest.approx(exact, rel=0, abs=1e-10 * np.abs(exact).max())


def test_sweep_matches_fine_runge_kutta() -> None:
    # A fast sweep, 5 Hz -> 25 Hz in 1 s, on the default passive plant.
    excitation = ExcitationConfig(amplitude=2.0, frequency_hz=5.0, sweep_rate_hz_per_s=20.0)
    config = PlantSimConfig(excitation=excitation, duration=1.0)
    plant = SampledPlant(config)
    assert plant.sampled_map.basis is ExcitationBasis.HERMITE
    n = plant.n_samples
    x = np.empty((n, 2))
    for k in range(n):
        m = plant.read()
        x[k] = m.x_p, m.x_a
        plant.write(0.0)
    ss = NewtonModel(config)

    def rhs(t: float, z: np.ndarray) -> np.ndarray:
        return ss.a @ z + ss.b_f * 2.0 * math.sin(excitation.phase_at(t))

    t = np.arange(n) * PERIOD
    sol = solve_ivp(
        rhs, (0.0, t[-1]), np.zeros(4), method='DOP853', t_eval=t, rtol=1e-12, atol=1e-18
    )
    scale = np.abs(sol.y[:2]).max()
    # Hermite bound at 25 Hz, 1 kHz: (w T)^6 / 46080 ~ 3e-10 of the force; the reference
    # integration is good to ~1e-11 of the scale. 1e-8 leaves room for both.
    assert np.abs(x.T - sol.y[:2]).max() < 1e-8 * scale


def _one_step_excitation_error(frequency_hz: float, period: float) -> tuple[float, float]:
    """Hermite vs exact oscillator, one step from z = 0: observed error and its bound."""
    config = PlantSimConfig(
        excitation=ExcitationConfig(amplitude=1.0, frequency_hz=frequency_hz),
        sample_rate_hz=1.0 / period,
    )
    exact = sampled_map(config, ExcitationBasis.OSCILLATOR)
    hermite = sampled_map(config, ExcitationBasis.HERMITE)
    worst = 0.0
    for first in range(0, 40, 3):
        args = (1.0, frequency_hz, 0.0)
        osc = excitation_samples(*args, ExcitationBasis.OSCILLATOR, period, first, 1)
        her = excitation_samples(*args, ExcitationBasis.HERMITE, period, first, 1)
        diff = hermite.excitation_input @ her.inputs[0] - exact.excitation_input @ osc.inputs[0]
        worst = max(worst, float(np.abs(diff).max()))
    # |z error| <= sup|f - p| * int_0^T |e^{A (T - s)} b_f| ds, sup|f - p| <= (wT)^6/46080,
    # and |e^{A s} b_f| <= e^{|A| s} |b_f| bounds the integral by T e^{|A| T} |b_f|.
    ss = NewtonModel(config)
    w = 2.0 * math.pi * frequency_hz
    force_bound = (w * period) ** 6 / 46080.0
    norm_a = np.linalg.norm(ss.a, 2)
    gain = period * math.exp(norm_a * period) * np.abs(ss.b_f).max()
    return worst, force_bound * gain


def test_hermite_error_is_within_its_bound_and_sixth_order() -> None:
    error, bound = _one_step_excitation_error(100.0, 1.0e-3)
    assert 0.0 < error <= bound
    finer, finer_bound = _one_step_excitation_error(100.0, 0.5e-3)
    assert finer <= finer_bound
    # One step's error scales as T^6 (force) times T (integral): 2^7 = 128.
    assert 90.0 < error / finer < 180.0


def test_split_extra_delay() -> None:
    assert split_extra_delay(0.0, 1e-3) == (0, 0.0)
    whole, rest = split_extra_delay(0.8e-3, 1e-3)
    assert whole == 0 and rest == pytest.approx(0.8e-3, rel=1e-15)
    assert split_extra_delay(2e-3, 1e-3) == (2, 0.0)
    assert split_extra_delay(0.3, 0.1) == (3, 0.0)  # 0.3 / 0.1 = 2.9999999999999996
    assert split_extra_delay(0.7, 0.1) == (7, 0.0)  # 0.7 / 0.1 = 6.999999999999999
    whole, rest = split_extra_delay(2.5e-3, 1e-3)
    assert whole == 2 and rest == pytest.approx(0.5e-3, rel=1e-12)
    with pytest.raises(ValueError, match='extra_delay'):
        split_extra_delay(-1e-3, 1e-3)


def test_oscillator_basis_refuses_a_sweep() -> None:
    config = PlantSimConfig(excitation=ExcitationConfig(sweep_rate_hz_per_s=0.1))
    with pytest.raises(ValueError, match='sweep_rate_hz_per_s'):
        sampled_map(config, ExcitationBasis.OSCILLATOR)


def test_chain_plant_map_matches_eigendecomposition() -> None:
    config = chain_config()
    m = sampled_map(config)
    phi, early, late, osc = eigen_integrals(config)
    assert m.transition.shape == (8, 8)
    assert m.transition == pytest.approx(phi, rel=0, abs=1e-11 * np.abs(phi).max())
    assert m.late_force_input == pytest.approx(late, rel=0, abs=1e-11 * np.abs(late).max())
    assert m.early_force_input == pytest.approx(early, rel=0, abs=1e-11 * np.abs(late).max())
    assert m.excitation_input == pytest.approx(osc, rel=0, abs=1e-11 * np.abs(osc).max())
