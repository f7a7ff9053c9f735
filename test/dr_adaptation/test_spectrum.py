"""Tests of dr_adaptation.spectrum against closed forms and independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from dr_adaptation.spectrum import (
    Spectrum,
    SpectrumError,
    balancing_scale,
    correction_interval,
    coupled_spectrum,
    dr_subsystem_spectrum,
    rightmost_roots,
    settling_time,
)
from dr_adaptation.tuning import tuned_pair, tuned_pair_branches
from dr_plant_sim.config import AbsorberConfig, ChainConfig, PrimaryConfig
from scipy.special import lambertw

# The default real plant of the physics reference, Sec. 5.
M_P, K_P, C_P = 2.0, 8000.0, 4.0
M_A, K_A, C_A, K_G, C_G = 0.5, 800.0, 1.5, 50.0, 0.3
K_TOTAL, C_TOTAL = K_A + K_G, C_A + C_G
#: The desired pair of the physics reference (eq. 8 with the real values at 7.5 Hz).
G_DESIRED, TAU_DESIRED = 273.80, 73.351e-3


def _two_dof_determinant(s: np.ndarray, gain: float, delay: float) -> np.ndarray:
    """Evaluate det of the matrix of (3, 4), written from the physics reference."""
    e = np.exp(-s * delay)
    absorber = M_A * s**2 + C_TOTAL * s + K_TOTAL - gain * e
    coupling = C_A * s + K_A
    primary = M_P * s**2 + (C_P + C_A) * s + K_P + K_A
    return absorber * primary - (-coupling) * (gain * e - coupling)


def _winding_number(function, corners: list[complex],
                    steps: list[float]) -> tuple[float, float]:
    """Zeros of an analytic ``function`` inside a polygon (argument principle).

    ``steps[i]`` is the sample spacing on the edge from ``corners[i]``. Returns the
    winding number and the largest phase change between two samples, which must stay
    well below pi for the count to be trustworthy.
    """
    pieces = []
    for start, end, step in zip(corners, corners[1:] + corners[:1], steps, strict=True):
        n = int(abs(end - start) / step) + 2
        pieces.append(start + (end - start) * np.linspace(0.0, 1.0, n, endpoint=False))
    values = function(np.concatenate(pieces))
    phase_steps = np.angle(np.roll(values, -1) / values)
    return float(phase_steps.sum() / (2.0 * math.pi)), float(np.abs(phase_steps).max())


# --- no delay: the plant's eigenvalues --------------------------------------------------

def test_no_delay_equals_roots_of_the_hand_expanded_polynomial() -> None:
    gain = 120.0
    k_minus_g = K_TOTAL - gain
    c_primary, k_primary = C_P + C_A, K_P + K_A
    # (m_a s^2 + c s + k - g)(m_p s^2 + c_pp s + k_pp) + (c_a s + k_a)(g - c_a s - k_a)
    coefficients = [
        M_A * M_P,
        M_A * c_primary + C_TOTAL * M_P,
        M_A * k_primary + C_TOTAL * c_primary + k_minus_g * M_P - C_A**2,
        C_TOTAL * k_primary + k_minus_g * c_primary + gain * C_A - 2.0 * C_A * K_A,
        k_minus_g * k_primary + gain * K_A - K_A**2,
    ]
    expected = np.roots(coefficients)
    spectrum = coupled_spectrum(PrimaryConfig(), AbsorberConfig(), gain, 0.0, count=4)
    assert spectrum.n_nodes == 0
    assert spectrum.roots.size == 4
    for root in expected:
        # np.roots (companion matrix) and eig(A0 + A1) agree to ~1e-12 relative here.
        assert np.min(np.abs(spectrum.roots - root)) < 1e-10 * abs(root)
    assert np.all(np.diff(spectrum.roots.real) <= 0.0)
    assert spectrum.spectral_abscissa == pytest.approx(max(expected.real), rel=1e-10)
    assert np.all(spectrum.residuals < 1e-14)


def test_tiny_delay_approaches_the_no_delay_roots() -> None:
    # The collocation path with tau = 1e-7 s: the four plant roots move by O(g tau), the
    # infinitely many others sit near Re s = -ln(...)/tau, far to the left.
    at_zero = coupled_spectrum(PrimaryConfig(), AbsorberConfig(), G_DESIRED, 0.0, count=4)
    small = coupled_spectrum(PrimaryConfig(), AbsorberConfig(), G_DESIRED, 1e-7, count=4)
    assert np.allclose(small.roots, at_zero.roots, rtol=1e-4, atol=0.0)


# --- a scalar equation solved with the Lambert W function -------------------------------

LAMBERT_CASES = [
    # (a, b, tau): s = a + b exp(-s tau); what the rightmost root is
    (-0.5, -0.3, 2.0),  # stable complex pair
    (-1.0, -3.0, 1.0),  # unstable complex pair
    (-2.0, -10.0, 0.3),  # unstable complex pair, large b tau
    (-1.0, 0.5, 1.0),  # stable real root
    (0.2, 0.5, 1.0),  # unstable real root
    (1.0, -1.2, 0.5),  # stable real root next to another (b tau e^{-a tau} near -1/e)
]


def _lambert_roots(a: float, b: float, delay: float, branches: int = 60) -> np.ndarray:
    """Return s = a + W_k(b tau exp(-a tau)) / tau over branches k = -branches..branches."""
    argument = b * delay * math.exp(-a * delay)
    roots = np.array([a + lambertw(argument, k) / delay for k in range(-branches, branches + 1)])
    return roots[np.lexsort((-roots.imag, -roots.real))]


@pytest.mark.parametrize(('a', 'b', 'delay'), LAMBERT_CASES)
def test_rightmost_root_is_the_principal_lambert_branch(a: float, b: float,
                                                        delay: float) -> None:
    spectrum = rightmost_roots([[a]], [[b]], delay, count=8)
    closed_form = _lambert_roots(a, b, delay)
    principal = a + complex(lambertw(b * delay * math.exp(-a * delay), 0)) / delay
    # The principal branch is the rightmost one for real a, b (Shinozaki & Mori 2006).
    assert principal.real == pytest.approx(closed_form[0].real, rel=1e-12)
    # Newton-refined roots: 1e-12 relative is ~1e4 ulp, generous for |s| ~ 1..10.
    assert spectrum.spectral_abscissa == pytest.approx(principal.real, abs=1e-12 * abs(principal))
    assert np.min(np.abs(spectrum.roots[:2] - principal)) < 1e-12 * abs(principal)
    assert spectrum.is_stable == (principal.real < 0.0)
    # Every returned root is a Lambert root, and no Lambert root right of the last one
    # returned is missing (roots of the branches |k| > 60 lie far to the left).
    for root in spectrum.roots:
        assert np.min(np.abs(closed_form - root)) < 1e-11 * abs(root)
    expected = closed_form[closed_form.real > spectrum.roots[-1].real + 1e-9]
    for root in expected:
        assert np.min(np.abs(spectrum.roots - root)) < 1e-11 * abs(root)
    assert np.all(spectrum.residuals < 1e-13)


# --- the DR subsystem (7) with the tuned pair (8) ---------------------------------------

@pytest.mark.parametrize(('mass', 'stiffness', 'damping', 'frequency_hz'), [
    (M_A, K_TOTAL, C_TOTAL, 7.5),  # real values
    (0.52, 825.0, 1.55, 7.53),  # nominal values
    (0.2, 3000.0, 0.4, 21.0),
])
def test_tuned_dr_subsystem_has_its_rightmost_root_at_j_omega(
        mass: float, stiffness: float, damping: float, frequency_hz: float) -> None:
    gain, delay = tuned_pair(mass, stiffness, damping, frequency_hz)
    spectrum = dr_subsystem_spectrum(mass, stiffness, damping, gain, delay)
    omega = 2.0 * math.pi * frequency_hz
    assert abs(spectrum.spectral_abscissa) < 1e-9
    assert abs(spectrum.roots[0] - 1j * omega) < 1e-9 * omega
    assert abs(spectrum.roots[1] + 1j * omega) < 1e-9 * omega


def test_other_branches_keep_j_omega_on_the_dr_subsystem() -> None:
    omega = 2.0 * math.pi * 7.5
    for gain, delay in tuned_pair_branches(M_A, K_TOTAL, C_TOTAL, 7.5, 3):
        spectrum = dr_subsystem_spectrum(M_A, K_TOTAL, C_TOTAL, gain, delay, count=12)
        assert np.min(np.abs(spectrum.roots - 1j * omega)) < 1e-9 * omega
        assert spectrum.spectral_abscissa > -1e-9


# --- the coupled system (5) -------------------------------------------------------------

def test_coupled_spectrum_with_the_desired_pair_matches_the_reference() -> None:
    spectrum = coupled_spectrum(PrimaryConfig(), AbsorberConfig(), G_DESIRED, TAU_DESIRED)
    # The physics reference: rightmost root about -0.86 +/- 43.9j (given to 2-3 digits).
    assert spectrum.roots[0].real == pytest.approx(-0.86, abs=0.005)
    assert spectrum.roots[0].imag == pytest.approx(43.9, abs=0.05)
    assert spectrum.roots[1] == pytest.approx(spectrum.roots[0].conjugate(), rel=1e-14)
    assert spectrum.is_stable
    assert spectrum.roots.size == 8
    assert np.all(spectrum.residuals < 1e-14)
    values = _two_dof_determinant(spectrum.roots, G_DESIRED, TAU_DESIRED)
    scale = M_A * M_P * np.abs(spectrum.roots) ** 4  # the leading term
    assert np.all(np.abs(values) < 1e-10 * scale)


def test_no_root_is_missed_by_the_argument_principle() -> None:
    spectrum = coupled_spectrum(PrimaryConfig(), AbsorberConfig(), G_DESIRED, TAU_DESIRED,
                                count=10)
    # Every root with Re s >= x lies in |s| <= ||A0|| + ||A1|| exp(-x tau); with the
    # unbalanced first-order matrices of the default plant, ||A0|| < 4800 and
    # ||A1|| = g sqrt(1/m_a^2 + 1/m_p^2) < 570, so the rectangle below encloses them all.
    # The left edge, Re s = x, passes near roots and is sampled finely; the other edges
    # are far from every root.
    for line in (0.0, -10.0, -52.0):
        radius = 4800.0 + 570.0 * math.exp(-line * TAU_DESIRED)
        corners = [complex(line, -radius), complex(radius, -radius),
                   complex(radius, radius), complex(line, radius)]
        winding, largest_step = _winding_number(
            lambda s: _two_dof_determinant(s, G_DESIRED, TAU_DESIRED), corners,
            [1.0, 1.0, 1.0, 0.1])
        assert largest_step < 0.5  # sampled finely enough to count the winding
        assert winding == pytest.approx(round(winding), abs=1e-6)
        assert round(winding) == int(np.sum(spectrum.roots.real > line))


def test_argument_principle_for_an_unstable_coupled_loop() -> None:
    # The third branch of (8) (two periods more delay) destabilises the coupled loop.
    gain, delay = tuned_pair_branches(M_A, K_TOTAL, C_TOTAL, 7.5, 3)[2]
    spectrum = coupled_spectrum(PrimaryConfig(), AbsorberConfig(), gain, delay)
    assert not spectrum.is_stable
    radius = 4800.0 + 570.0
    corners = [complex(0.0, -radius), complex(radius, -radius),
               complex(radius, radius), complex(0.0, radius)]
    winding, largest_step = _winding_number(
        lambda s: _two_dof_determinant(s, gain, delay), corners, [1.0, 1.0, 1.0, 0.1])
    assert largest_step < 0.5
    assert round(winding) == int(np.sum(spectrum.roots.real > 0.0)) > 0


def test_mdof_roots_are_roots_of_an_independent_determinant() -> None:
    chain_mass, chain_stiffness, chain_damping = 1.0, 3000.0, 2.0
    primary = PrimaryConfig(chain=ChainConfig(masses=(chain_mass,),
                                              stiffnesses=(chain_stiffness,),
                                              dampings=(chain_damping,)))
    gain, delay = G_DESIRED, TAU_DESIRED
    spectrum = coupled_spectrum(primary, AbsorberConfig(), gain, delay, count=12)

    def matrix(s: complex) -> np.ndarray:
        # Q(s) = M s^2 + C s + K - g b_u e_a^T exp(-s tau), q = [x_p, x_a, x_1], by hand.
        e = np.exp(-s * delay)
        return np.array([
            [M_P * s**2 + (C_P + C_A + chain_damping) * s + K_P + K_A + chain_stiffness,
             gain * e - (C_A * s + K_A), -(chain_damping * s + chain_stiffness)],
            [-(C_A * s + K_A), M_A * s**2 + C_TOTAL * s + K_TOTAL - gain * e, 0.0],
            [-(chain_damping * s + chain_stiffness), 0.0,
             chain_mass * s**2 + chain_damping * s + chain_stiffness],
        ])

    def relative_determinant(s: complex) -> float:
        q = matrix(s)  # |det Q| / Hadamard's bound (product of row norms) is in [0, 1]
        return abs(np.linalg.det(q)) / float(np.prod(np.linalg.norm(q, axis=1)))

    assert spectrum.roots.size == 12
    assert np.all(spectrum.residuals < 1e-14)
    for root in spectrum.roots:
        assert relative_determinant(root) < 1e-11
        # ...and the check discriminates: 1e-4 relative away from a root it is large.
        assert relative_determinant(root * (1.0 + 1e-4)) > 1e-7
    # The adaptive node count agrees with a much finer fixed discretisation.
    fine = rightmost_roots(*_mdof_matrices(primary, gain), delay, count=12, n_nodes=400)
    assert np.allclose(fine.roots, spectrum.roots, rtol=1e-10, atol=0.0)


def _mdof_matrices(primary: PrimaryConfig, gain: float) -> tuple[np.ndarray, np.ndarray]:
    from dr_plant_sim.plant import delay_system, second_order_model

    return delay_system(second_order_model(primary, AbsorberConfig()), gain)


def test_explicit_node_count_is_used() -> None:
    spectrum = coupled_spectrum(PrimaryConfig(), AbsorberConfig(), G_DESIRED, TAU_DESIRED)
    assert spectrum.n_nodes >= 16
    a0, a1 = _mdof_matrices(PrimaryConfig(), G_DESIRED)
    coarse = rightmost_roots(a0, a1, TAU_DESIRED, count=4, n_nodes=20)
    assert coarse.n_nodes == 20
    assert np.allclose(coarse.roots, spectrum.roots[:4], rtol=1e-10, atol=0.0)


def test_spectrum_record() -> None:
    spectrum = rightmost_roots([[-1.0]], [[0.5]], 1.0, count=3)
    assert isinstance(spectrum, Spectrum)
    assert spectrum.roots.dtype == np.complex128
    assert spectrum.residuals.shape == spectrum.roots.shape == (3,)
    assert spectrum.spectral_abscissa == spectrum.roots[0].real
    assert spectrum.is_stable


# --- bad input --------------------------------------------------------------------------

@pytest.mark.parametrize(('kwargs', 'name'), [
    ({'delay': -1.0}, 'delay'),
    ({'delay': math.nan}, 'delay'),
    ({'count': 0}, 'count'),
    ({'count': 2.5}, 'count'),
    ({'n_nodes': 1}, 'n_nodes'),
    ({'a0': [[1.0, 0.0]]}, 'a0'),
    ({'a1': [[math.nan]]}, 'a1'),
    ({'a1': np.zeros((2, 2))}, 'same shape'),
])
def test_rightmost_roots_rejects_bad_input(kwargs: dict, name: str) -> None:
    arguments = {'a0': [[-1.0]], 'a1': [[0.5]], 'delay': 1.0, 'count': 4}
    arguments.update(kwargs)
    with pytest.raises(SpectrumError, match=name):
        rightmost_roots(**arguments)
    assert issubclass(SpectrumError, ValueError)


def test_dr_subsystem_spectrum_rejects_bad_mass() -> None:
    with pytest.raises(SpectrumError, match='mass'):
        dr_subsystem_spectrum(-0.5, K_TOTAL, C_TOTAL, G_DESIRED, TAU_DESIRED)
    with pytest.raises(SpectrumError, match='gain'):
        coupled_spectrum(PrimaryConfig(), AbsorberConfig(), math.nan, TAU_DESIRED)


# --- settling time and correction interval (29) -----------------------------------------

def test_settling_time() -> None:
    assert settling_time(-0.86) == pytest.approx(math.log(0.02) / -0.86, rel=1e-15)
    assert settling_time(-2.0, 0.05) == pytest.approx(-math.log(0.05) / 2.0, rel=1e-15)
    assert settling_time(0.0) == math.inf
    assert settling_time(0.3) == math.inf
    for fraction in (0.0, 1.0, -0.1, math.nan):
        with pytest.raises(SpectrumError, match='fraction'):
            settling_time(-1.0, fraction)
    with pytest.raises(SpectrumError, match='spectral_abscissa'):
        settling_time(math.nan)


def test_correction_interval() -> None:
    settle = settling_time(-0.86)
    assert correction_interval(settle, 3, 7.53) == pytest.approx(settle + 3 / 7.53, rel=1e-15)
    assert correction_interval(math.inf, 3, 7.53) == math.inf
    with pytest.raises(SpectrumError, match='settling_time'):
        correction_interval(-1.0, 3, 7.53)
    with pytest.raises(SpectrumError, match='cycles_per_window'):
        correction_interval(1.0, 0, 7.53)
    with pytest.raises(SpectrumError, match='frequency_hz'):
        correction_interval(1.0, 3, math.nan)


def test_node_limit_warns(monkeypatch: pytest.MonkeyPatch) -> None:
    from dr_adaptation import spectrum as module

    monkeypatch.setattr(module, 'MAX_NODES', 20)
    with pytest.warns(module.SpectrumAccuracyWarning, match='20 collocation nodes'):
        spectrum = rightmost_roots([[-1.0]], [[-3.0]], 1.0, count=30)
    assert spectrum.n_nodes == 20


def test_balancing_scale_equals_lapacks() -> None:
    """The numpy balancing is dgebal's scaling, as scipy's ``matrix_balance`` gives it.

    Random matrices whose rows and columns span 14 decades, some with zero entries.
    """
    import scipy.linalg

    rng = np.random.default_rng(11)
    for n in (1, 2, 3, 5, 8, 14):
        for trial in range(40):
            matrix = np.abs(rng.standard_normal((n, n))
                            * np.exp(rng.uniform(-8, 8, (n, 1)))
                            * np.exp(rng.uniform(-8, 8, (1, n))))
            if trial % 3 == 0:
                matrix[rng.random((n, n)) < 0.4] = 0.0
            _, (expected, _) = scipy.linalg.matrix_balance(matrix, permute=False,
                                                           separate=True)
            scale = balancing_scale(matrix)
            np.testing.assert_array_equal(scale, expected)
            assert np.all(np.log2(scale) == np.round(np.log2(scale)))  # powers of 2
