"""The mechanical plant of eq. (1): mass, damping and stiffness matrices, state space.

Degrees of freedom are ordered ``q = [x_p, x_a, x_1, ..., x_n]``: the primary, the
absorber, then the optional chain of extra primary masses (Appendix B). The state of the
first-order form is ``z = [q, dq/dt]``.

With the actuator force u (+u on the absorber, -u on the primary) and the excitation f
on the primary::

    M q'' + C q' + K q = b_u u + b_f f                                      (1a, 1b)

and with the delayed resonator u(t) = g x_a(t - tau) (2) the characteristic equation (5)
is ``det(M s^2 + C s + K - g b_u e_a^T exp(-s tau)) = 0``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .config import AbsorberConfig, PrimaryConfig

#: Index of x_p and x_a in q.
PRIMARY_DOF = 0
ABSORBER_DOF = 1

FloatArray = NDArray[np.float64]


class SecondOrderModel(NamedTuple):
    """``M q'' + C q' + K q = b_u u + b_f f`` (SI units)."""

    mass: FloatArray  #: M [kg], (n, n)
    damping: FloatArray  #: C [N s/m], (n, n)
    stiffness: FloatArray  #: K [N/m], (n, n)
    actuator_input: FloatArray  #: b_u, (n,): +1 on the absorber, -1 on the primary
    excitation_input: FloatArray  #: b_f, (n,): +1 on the primary


class StateSpaceModel(NamedTuple):
    """``z' = A z + B_u u + B_f f`` with ``z = [q, q']``; outputs x_p = z[0], x_a = z[1]."""

    a: FloatArray  #: A [1/s, 1/s^2], (2n, 2n)
    b_u: FloatArray  #: B_u [1/kg], (2n,)
    b_f: FloatArray  #: B_f [1/kg], (2n,)


def _couple(matrix: FloatArray, i: int, j: int, value: float) -> None:
    """Add a spring or damper of ``value`` between DOFs ``i`` and ``j``."""
    matrix[i, i] += value
    matrix[j, j] += value
    matrix[i, j] -= value
    matrix[j, i] -= value


def second_order_model(primary: PrimaryConfig, absorber: AbsorberConfig) -> SecondOrderModel:
    """Build M, C, K and the input vectors of eq. (1) for the passive plant (u free).

    Parameters
    ----------
    primary : PrimaryConfig
        m_p, k_p, c_p and the optional chain of extra masses.
    absorber : AbsorberConfig
        m_a, k_a, c_a (coupling) and k_g, c_g (grounded).

    Returns
    -------
    SecondOrderModel
        Matrices of size n = 2 + len(primary.chain.masses).
    """
    chain = primary.chain
    n = 2 + len(chain.masses)
    mass = np.zeros((n, n))
    damping = np.zeros((n, n))
    stiffness = np.zeros((n, n))
    p, a = PRIMARY_DOF, ABSORBER_DOF
    mass[p, p] = primary.mass
    mass[a, a] = absorber.mass
    stiffness[p, p] += primary.stiffness
    damping[p, p] += primary.damping
    _couple(stiffness, p, a, absorber.stiffness)
    _couple(damping, p, a, absorber.damping)
    stiffness[a, a] += absorber.ground_stiffness
    damping[a, a] += absorber.ground_damping
    previous = p
    for offset, (m_i, k_i, c_i) in enumerate(
        zip(chain.masses, chain.stiffnesses, chain.dampings, strict=True)
    ):
        dof = 2 + offset
        mass[dof, dof] = m_i
        _couple(stiffness, previous, dof, k_i)
        _couple(damping, previous, dof, c_i)
        previous = dof
    actuator_input = np.zeros(n)
    actuator_input[a] = 1.0
    actuator_input[p] = -1.0
    excitation_input = np.zeros(n)
    excitation_input[p] = 1.0
    return SecondOrderModel(mass, damping, stiffness, actuator_input, excitation_input)


def state_space(model: SecondOrderModel) -> StateSpaceModel:
    """First-order form of a :class:`SecondOrderModel` (M is diagonal and positive)."""
    n = model.mass.shape[0]
    inv_mass = np.diag(1.0 / np.diag(model.mass))
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -inv_mass @ model.stiffness
    a[n:, n:] = -inv_mass @ model.damping
    b_u = np.concatenate([np.zeros(n), inv_mass @ model.actuator_input])
    b_f = np.concatenate([np.zeros(n), inv_mass @ model.excitation_input])
    return StateSpaceModel(a, b_u, b_f)


def delay_system(model: SecondOrderModel, gain: float) -> tuple[FloatArray, FloatArray]:
    """Write the closed loop with u(t) = g x_a(t - tau) as ``z' = A0 z + A1 z(t - tau)``.

    Returns
    -------
    (A0, A1) : tuple of ndarray
        A0 is the passive plant's A; A1 = g B_u e_a^T (only the x_a column is non-zero).
    """
    ss = state_space(model)
    a1 = np.zeros_like(ss.a)
    a1[:, ABSORBER_DOF] = gain * ss.b_u
    return ss.a, a1
