"""Frequency-domain check of the sampled-data loop (plant + delayed-feedback controller).

A fixed pair (g, tau) is run through :class:`SampledPlant` and
:class:`DelayedFeedbackController` from rest for a long time; the steady state of the
sampled x_p, x_a must match the frequency-domain solution of the sampled-data loop,
derived here independently of the simulator.

Derivation
----------
The 2DOF plant is written out by hand from eq. (1), ``z = [x_p, x_a, x_p', x_a']``,
``z' = A z + b_u F + b_f f``. Its matrix exponential and integrals come from the
eigendecomposition A = V diag(lambda) V^-1 (no ``expm``, no Van Loan):

    Phi      = V diag(e^{lambda T}) V^-1
    Gamma_b  = V diag((e^{lambda (T - r)} - 1) / lambda) V^-1 b_u      (F on [r, T))
    Gamma_a  = V diag((e^{lambda T} - e^{lambda (T - r)}) / lambda) V^-1 b_u   (on [0, r))

The excitation f(t) = a sin(w t) = Re(-j a e^{j w t}) contributes over [t_k, t_{k+1}]

    Re( e^{j w t_k} (-j a) V diag((e^{j w T} - e^{lambda T}) / (j w - lambda)) V^-1 b_f ).

The loop: x_a measured at t_k (no noise), d = tau f_s = n + alpha,
u_k = g ((1 - alpha) x_a[k - n] + alpha x_a[k - n - 1]) (eq. 2, interpolated); the
actuator realises F = gain_scale u delayed by extra_delay = m T + r, i.e. F on
[t_k, t_k + r) is gain_scale u_{k-m-1} and on [t_k + r, t_{k+1}) gain_scale u_{k-m}.

In steady state every sampled signal is Re(X e^{j w k T}). A delay of i samples
multiplies a phasor by e^{-j w i T}, so U = g D X_a with the interpolation factor
D = (1 - alpha) e^{-j w n T} + alpha e^{-j w (n + 1) T}, and the lifted plant gives

    (e^{j w T} I - Phi - s g D (e^{-j w (m+1) T} Gamma_a + e^{-j w m T} Gamma_b) e_a^T) Z
        = -j a V diag((e^{j w T} - e^{lambda T}) / (j w - lambda)) V^-1 b_f,

s = gain_scale, a 4x4 complex linear system for Z = [X_p, X_a, ...].

The simulator starts at rest, so the transient must die out first. Its decay is
checked, not assumed: the spectral radius rho of the lifted closed loop (state z_k plus
the m + n + 2 past samples of x_a) is computed and the run is long enough that
rho^k < 1e-12 at the start of the compared window.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from dr_controller.delay_law import DelayedFeedbackController
from dr_plant_sim.config import ActuatorConfig, ExcitationConfig, PlantSimConfig
from dr_plant_sim.sampled import SampledPlant

# The default scenario's real plant (physics reference, section 5).
M_P, K_P, C_P = 2.0, 8000.0, 4.0
M_A, K_A, C_A = 0.5, 800.0, 1.5
K_G, C_G = 50.0, 0.3
AMPLITUDE, FREQUENCY_HZ = 2.0, 7.5
RATE_HZ = 1000.0
GAIN_SCALE, EXTRA_DELAY = 0.95, 0.8e-3
NOMINAL_PAIR = (346.84, 0.070904)  # physics reference: g_n [N/m], tau_n [s]

#: Three excitation periods at 7.5 Hz and 1 kHz: exactly 400 samples.
WINDOW = 400


def hand_written_plant() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Write out A, b_u, b_f of eq. (1) for the 2DOF plant, z = [x_p, x_a, x_p', x_a']."""
    a = np.zeros((4, 4))
    a[0, 2] = a[1, 3] = 1.0
    # m_p x_p'' = f - u - (k_p + k_a) x_p + k_a x_a - (c_p + c_a) x_p' + c_a x_a'
    a[2] = [-(K_P + K_A) / M_P, K_A / M_P, -(C_P + C_A) / M_P, C_A / M_P]
    # m_a x_a'' = u + k_a x_p - (k_a + k_g) x_a + c_a x_p' - (c_a + c_g) x_a'
    a[3] = [K_A / M_A, -(K_A + K_G) / M_A, C_A / M_A, -(C_A + C_G) / M_A]
    b_u = np.array([0.0, 0.0, -1.0 / M_P, 1.0 / M_A])
    b_f = np.array([0.0, 0.0, 1.0 / M_P, 0.0])
    return a, b_u, b_f


def real(x: np.ndarray) -> np.ndarray:
    """Return the real part of a matrix that must be real (conjugate eigenpairs)."""
    assert np.max(np.abs(x.imag)) <= 1e-12 * np.max(np.abs(x))
    return x.real.copy()


class LiftedLoop:
    """The sampled-data loop from the eigendecomposition of A (see module docstring)."""

    def __init__(self, gain: float, delay: float, extra_delay: float = EXTRA_DELAY) -> None:
        a, b_u, b_f = hand_written_plant()
        lam, vec = np.linalg.eig(a)
        inv = np.linalg.inv(vec)
        period = 1.0 / RATE_HZ
        self.period = period
        self.omega = 2.0 * math.pi * FREQUENCY_HZ
        self.whole_extra = int(math.floor(extra_delay / period + 1e-9))
        rest = extra_delay - self.whole_extra * period
        rest = 0.0 if abs(rest) < 1e-12 else rest

        def through(diagonal: np.ndarray, b: np.ndarray) -> np.ndarray:
            return vec @ (diagonal * (inv @ b))

        self.phi = real((vec * np.exp(lam * period)) @ inv)
        self.gamma_late = real(through((np.exp(lam * (period - rest)) - 1.0) / lam, b_u))
        self.gamma_early = real(
            through((np.exp(lam * period) - np.exp(lam * (period - rest))) / lam, b_u)
        )
        jw = 1j * self.omega
        self.excitation = -1j * AMPLITUDE * through(
            (np.exp(jw * period) - np.exp(lam * period)) / (jw - lam), b_f
        )
        d = delay * RATE_HZ  # the controller's delay in samples
        self.n = int(math.floor(d))
        self.alpha = d - self.n
        self.gain = gain

    def phasor(self) -> np.ndarray:
        """Z, the steady-state phasor of z_k (x_p = Re(Z[0] e^{j w k T}), ...)."""
        w, t, m = self.omega, self.period, self.whole_extra
        interp = (1.0 - self.alpha) * np.exp(-1j * w * self.n * t) + self.alpha * np.exp(
            -1j * w * (self.n + 1) * t
        )
        force = (
            GAIN_SCALE
            * self.gain
            * interp
            * (
                np.exp(-1j * w * (m + 1) * t) * self.gamma_early
                + np.exp(-1j * w * m * t) * self.gamma_late
            )
        )
        matrix = np.exp(1j * w * t) * np.eye(4) - self.phi - np.outer(force, np.eye(4)[1])
        return np.linalg.solve(matrix, self.excitation)

    def spectral_radius(self) -> float:
        """Largest |eigenvalue| of the lifted closed loop [z_k, x_a[k-1], .., x_a[k-L]]."""
        m, n, alpha = self.whole_extra, self.n, self.alpha
        g = GAIN_SCALE * self.gain
        # z_{k+1} = Phi z_k + sum_i taps[i] x_a[k - i]
        taps = {
            m + n: g * (1.0 - alpha) * self.gamma_late,
            m + n + 1: g * (alpha * self.gamma_late + (1.0 - alpha) * self.gamma_early),
            m + n + 2: g * alpha * self.gamma_early,
        }
        lags = m + n + 2
        size = 4 + lags
        lifted = np.zeros((size, size))
        lifted[:4, :4] = self.phi
        for lag, column in taps.items():
            if lag == 0:
                lifted[:4, 1] += column
            else:
                lifted[:4, 4 + lag - 1] += column
        lifted[4, 1] = 1.0  # x_a[k] becomes the newest past sample
        for i in range(1, lags):
            lifted[4 + i, 4 + i - 1] = 1.0
        return float(np.abs(np.linalg.eigvals(lifted)).max())


def simulate(gain: float, delay: float, duration: float, extra_delay: float = EXTRA_DELAY):
    """Run the plant and controller from rest; return the measured x_p, x_a arrays."""
    config = PlantSimConfig(
        excitation=ExcitationConfig(amplitude=AMPLITUDE, frequency_hz=FREQUENCY_HZ),
        actuator=ActuatorConfig(gain_scale=GAIN_SCALE, extra_delay=extra_delay),
        sample_rate_hz=RATE_HZ,
        duration=duration,
    )
    plant = SampledPlant(config)
    controller = DelayedFeedbackController(RATE_HZ, max_delay=0.2, gain=gain, delay=delay)
    n = plant.n_samples
    x_p = np.empty(n)
    x_a = np.empty(n)
    for k in range(n):
        measurement = plant.read()
        x_p[k] = measurement.x_p
        x_a[k] = measurement.x_a
        controller.push(k, measurement.x_a)
        plant.write(controller.command(k).u)
    return x_p, x_a


def fourier_phasor(x: np.ndarray, first: int, omega: float) -> complex:
    """X from samples of Re(X e^{j w k T}) over whole periods: (2/N) sum x_k e^{-j w t_k}."""
    k = np.arange(first, first + x.size)
    return complex(2.0 / x.size * np.sum(x * np.exp(-1j * omega * k / RATE_HZ)))


CASES = {
    # The physics reference's nominal pair with the default actuator errors.
    'nominal pair': (NOMINAL_PAIR[0], NOMINAL_PAIR[1], EXTRA_DELAY),
    # Short delays: a fraction of a sample (n = 0), and whole samples with a whole-sample
    # extra delay (alpha = 0, r = 0).
    'sub-sample delay': (200.0, 0.4e-3, EXTRA_DELAY),
    'whole-sample delays': (150.0, 3.0e-3, 2.0e-3),
}


@pytest.mark.parametrize('case', list(CASES))
def test_steady_state_matches_frequency_domain_solution(case: str) -> None:
    gain, delay, extra = CASES[case]
    loop = LiftedLoop(gain, delay, extra)
    rho = loop.spectral_radius()
    assert rho < 1.0, f'{case}: the chosen pair must give a stable loop (rho = {rho})'
    # Run until the transient (~ rho^k relative to the steady state) is below 1e-12.
    settle = math.ceil(math.log(1e-12) / math.log(rho))
    duration = max(20.0, (settle + WINDOW) / RATE_HZ + 1.0)
    assert duration <= 100.0, f'{case}: decays too slowly for a unit test ({settle} samples)'
    x_p, x_a = simulate(gain, delay, duration, extra)
    z = loop.phasor()
    first = x_p.size - WINDOW
    k = np.arange(first, x_p.size)
    rotation = np.exp(1j * loop.omega * k / RATE_HZ)
    # The release target is 1e-6 relative. Both sides are exact up to rounding
    # (expm / Van Loan in the simulator, eigendecomposition here) and were measured to
    # agree to about 2e-12, so the test holds them to 1e-9: a thousandfold margin for
    # other BLAS builds, still far below any modelling error (a misplaced half sample
    # of delay changes the phase by ~1e-2 rad).
    tolerance = 1e-9
    for name, measured, phasor in (('x_p', x_p, z[0]), ('x_a', x_a, z[1])):
        predicted = np.real(phasor * rotation)
        error = np.max(np.abs(measured[first:] - predicted)) / abs(phasor)
        assert error < tolerance, f'{case}, {name}: time-domain error {error:.2e}'
        fitted = fourier_phasor(measured[first:], first, loop.omega)
        assert abs(abs(fitted) / abs(phasor) - 1.0) < tolerance, f'{case}, {name}: amplitude'
        assert abs(np.angle(fitted / phasor)) < tolerance, f'{case}, {name}: phase'
    if case == 'nominal pair':
        # Physics reference, section 5: nominal DR, RMS(x_p) about 1.27e-4 m.
        rms = float(np.sqrt(np.mean(x_p[first:] ** 2)))
        assert rms == pytest.approx(1.27e-4, abs=0.006e-4)


def test_nominal_pair_is_stable_with_the_advertised_decay() -> None:
    # Physics reference: the rightmost root for the desired pair is about -0.86 1/s;
    # the nominal pair with the actuator's errors must be stable too, with a decay rate
    # of the same order (the steady-state test relies on it).
    loop = LiftedLoop(*NOMINAL_PAIR)
    sigma = math.log(loop.spectral_radius()) * RATE_HZ
    assert -5.0 < sigma < -0.3


def test_passive_absorber_rms_matches_reference() -> None:
    x_p, _ = simulate(0.0, 0.0, 30.0)
    rms = float(np.sqrt(np.mean(x_p[-WINDOW:] ** 2)))
    # Physics reference, section 5: RMS(x_p) about 2.15e-4 m (3 digits: +-0.5e-6).
    assert rms == pytest.approx(2.15e-4, abs=0.6e-6)
    # And exactly (g = 0: the sampled plant is exact) the continuous-time value
    # |X_p(j w)| / sqrt(2) from eqs. (3, 4) with g = 0.
    w = 2.0 * math.pi * FREQUENCY_HZ
    s = 1j * w
    matrix = np.array(
        [
            [M_A * s**2 + (C_A + C_G) * s + K_A + K_G, -(C_A * s + K_A)],
            [-(C_A * s + K_A), M_P * s**2 + (C_P + C_A) * s + K_P + K_A],
        ]
    )
    x_a_hat, x_p_hat = np.linalg.solve(matrix, [0.0, AMPLITUDE])
    del x_a_hat
    assert rms == pytest.approx(abs(x_p_hat) / math.sqrt(2.0), rel=1e-9)
