"""Tuning of the delayed resonator for complete suppression (physics reference Sec. 2.2).

With the control law u(t) = g x_a(t - tau) (2), the absorber alone (x_p = 0) has the
characteristic equation of the DR subsystem::

    m_a s^2 + c s + k - g exp(-s tau) = 0                                       (7)

with the absorber totals k = k_a + k_g, c = c_a + c_g. Complete suppression at the
excitation frequency w needs s = j w to be a root of (7); the pair that puts it there
is (8), :func:`tuned_pair`. The inverse map, from a realised pair to the equivalent
absorber stiffness and damping it stands for (13, 14), is
:func:`equivalent_stiffness_damping`.

All functions are plain numerics (no ROS); units are SI and frequencies are given in Hz
(w = 2 pi f).
"""

from __future__ import annotations

import math
import operator
from typing import NamedTuple


class TuningError(ValueError):
    """An argument of a tuning function is outside its allowed range."""


class TunedPair(NamedTuple):
    """A control pair (g, tau) of the delayed resonator, u(t) = g x_a(t - tau) (2)."""

    gain: float  #: g [N/m]
    delay: float  #: tau [s]


class EquivalentStiffnessDamping(NamedTuple):
    """The absorber totals a pair realises at one frequency (eqs. 13, 14)."""

    stiffness: float  #: k_eq [N/m]
    damping: float  #: c_eq [N s/m]


def _finite(name: str, value: float, unit: str) -> float:
    """``value`` as a float; :class:`TuningError` naming ``name`` unless finite."""
    try:
        number = float(value)
    except (TypeError, ValueError) as err:
        msg = f'{name} must be a finite number [{unit}] (got {value!r})'
        raise TuningError(msg) from err
    if not math.isfinite(number):
        msg = f'{name} must be a finite number [{unit}] (got {number})'
        raise TuningError(msg)
    return number


def _positive(name: str, value: float, unit: str) -> float:
    """``value`` as a float; :class:`TuningError` naming ``name`` unless finite and > 0."""
    number = _finite(name, value, unit)
    if not number > 0.0:
        msg = f'{name} must be a finite number > 0 [{unit}] (got {number})'
        raise TuningError(msg)
    return number


def _integer(name: str, value: int, minimum: int | None = None) -> int:
    """``value`` as an int; :class:`TuningError` naming ``name`` unless an int >= minimum."""
    allowed = 'an integer' if minimum is None else f'an integer >= {minimum}'
    try:
        if isinstance(value, bool):
            raise TypeError(value)
        number = operator.index(value)
    except TypeError as err:
        msg = f'{name} must be {allowed} (got {value!r})'
        raise TuningError(msg) from err
    if minimum is not None and number < minimum:
        msg = f'{name} must be {allowed} (got {number})'
        raise TuningError(msg)
    return number


def _phase(mass: float, stiffness: float, damping: float,
           frequency_hz: float) -> tuple[float, float, float]:
    """Validate the arguments; return (w, g_c, phi), phi = atan2(c w, k - m w^2) (eq. 8)."""
    mass = _positive('mass', mass, 'kg')
    stiffness = _finite('stiffness', stiffness, 'N/m')
    damping = _finite('damping', damping, 'N s/m')
    frequency_hz = _positive('frequency_hz', frequency_hz, 'Hz')
    omega = 2.0 * math.pi * frequency_hz
    real = stiffness - mass * omega * omega  # k - m w^2 (12)
    imag = damping * omega  # c w (12)
    return omega, math.hypot(real, imag), math.atan2(imag, real)


def _smallest_branch_of(phase: float) -> int:
    """Return the smallest l with 2 pi l - phase > 0 (eq. 8)."""
    return math.floor(phase / (2.0 * math.pi)) + 1


def smallest_branch(mass: float, stiffness: float, damping: float,
                    frequency_hz: float) -> int:
    """Return the smallest branch index l of (8) that gives a positive delay.

    It is 1 whenever c >= 0 (the phase atan2(c w, k - m w^2) is then in [0, pi]) and 0
    for a negative total damping.

    Parameters
    ----------
    mass, stiffness, damping, frequency_hz : float
        As for :func:`tuned_pair`.

    Returns
    -------
    int
        l_min, the default branch of :func:`tuned_pair`.
    """
    _, _, phase = _phase(mass, stiffness, damping, frequency_hz)
    return _smallest_branch_of(phase)


def tuned_pair(mass: float, stiffness: float, damping: float, frequency_hz: float,
               branch: int | None = None) -> TunedPair:
    """Compute the pair (g_c, tau_c) that puts s = j w on the DR subsystem (7), eq. (8).

    g_c = sqrt((k - m w^2)^2 + (c w)^2),
    tau_c = (-atan2(c w, k - m w^2) + 2 pi l) / w.

    Parameters
    ----------
    mass : float
        Absorber mass m_a [kg], > 0.
    stiffness : float
        Absorber total stiffness k = k_a + k_g [N/m], any finite value. Nominal totals
        corrected by (18) are equivalent values (Remark 3) and need not be physical,
        so neither a negative stiffness nor a negative damping is rejected.
    damping : float
        Absorber total damping c = c_a + c_g [N s/m], any finite value.
    frequency_hz : float
        Excitation frequency f [Hz], > 0 (w = 2 pi f).
    branch : int, optional
        The branch index l of (8). Default: the smallest l giving tau_c > 0 (the paper's
        convention, :func:`smallest_branch`; l = 1 for c >= 0).

    Returns
    -------
    TunedPair
        g_c [N/m] (>= 0) and tau_c [s] (> 0). If k = m w^2 and c = 0 the passive
        absorber is already tuned: g_c = 0 and the delay (2 pi l / w) is irrelevant.

    Raises
    ------
    TuningError
        If an argument is out of range, or ``branch`` gives tau_c <= 0.
    """
    omega, gain, phase = _phase(mass, stiffness, damping, frequency_hz)
    smallest = _smallest_branch_of(phase)
    if branch is None:
        index = smallest
    else:
        index = _integer('branch', branch)
        if index < smallest:
            msg = (f'branch must be an integer >= {smallest} for these parameters '
                   f'(got {index}, which gives a delay <= 0)')
            raise TuningError(msg)
    delay = (2.0 * math.pi * index - phase) / omega  # (8)
    return TunedPair(gain, delay)


def tuned_pair_branches(mass: float, stiffness: float, damping: float,
                        frequency_hz: float, count: int) -> list[TunedPair]:
    """Return the first ``count`` positive-delay branches of (8), in increasing delay.

    Parameters
    ----------
    mass, stiffness, damping, frequency_hz : float
        As for :func:`tuned_pair`.
    count : int
        Number of branches, >= 1.

    Returns
    -------
    list of TunedPair
        Branches l = l_min, l_min + 1, ...; all share the gain g_c, and consecutive
        delays differ by one period 2 pi / w.
    """
    omega, gain, phase = _phase(mass, stiffness, damping, frequency_hz)
    count = _integer('count', count, 1)
    smallest = _smallest_branch_of(phase)
    return [TunedPair(gain, (2.0 * math.pi * index - phase) / omega)  # (8)
            for index in range(smallest, smallest + count)]


def pair_from_phasor(phasor: complex, frequency_hz: float, *, negative: bool = False,
                     near_delay: float | None = None) -> TunedPair:
    """Return the pair (g, tau) with g exp(-j w tau) = ``phasor``, eq. (8) in phasor form.

    (8) asks for g e^{-j w tau} = (k - m w^2) + j w c. Two families of pairs give one
    phasor Z: the positive gain g = |Z| with w tau = -arg Z + 2 pi l (the paper's), and
    the negative gain g = -|Z| with the delay half a period away, w tau = pi - arg Z +
    2 pi l. Both put s = j w on (7); they differ in the rest of the spectrum (5).

    Parameters
    ----------
    phasor : complex
        Z [N/m], finite.
    frequency_hz : float
        f [Hz], > 0.
    negative : bool
        Take the negative-gain family.
    near_delay : float, optional
        Take the branch l whose delay is nearest this one [s] (tracking keeps tau
        continuous when arg Z wraps); by default the smallest positive delay.

    Returns
    -------
    TunedPair
        tau > 0 always (a branch with tau <= 0 is never returned).
    """
    frequency_hz = _positive('frequency_hz', frequency_hz, 'Hz')
    z = complex(phasor)
    if not (math.isfinite(z.real) and math.isfinite(z.imag)):
        msg = f'phasor must be a finite complex number [N/m] (got {z})'
        raise TuningError(msg)
    omega = 2.0 * math.pi * frequency_hz
    magnitude = abs(z)
    angle = -math.atan2(z.imag, z.real) + (math.pi if negative else 0.0)  # w tau mod 2 pi
    period = 2.0 * math.pi / omega
    smallest = (angle % (2.0 * math.pi)) / omega
    if smallest <= 0.0:
        smallest += period
    delay = smallest
    if near_delay is not None and math.isfinite(near_delay):
        delay = smallest + max(0, round((near_delay - smallest) / period)) * period
    return TunedPair(-magnitude if negative else magnitude, delay)


def equivalent_stiffness_damping(mass: float, gain: float, delay: float,
                                 frequency_hz: float) -> EquivalentStiffnessDamping:
    """Compute the absorber totals for which (8) gives the pair (g, tau), eqs. (13, 14).

    g exp(-j w tau) = (k_eq - m w^2) + j w c_eq, i.e.
    k_eq = g cos(w tau) + m w^2 and c_eq = -g sin(w tau) / w.

    Parameters
    ----------
    mass : float
        Absorber mass m_a [kg], > 0.
    gain : float
        Realised gain g [N/m], any finite value.
    delay : float
        Realised delay tau [s], finite and >= 0.
    frequency_hz : float
        The frequency f [Hz] at which the force is compared, > 0.

    Returns
    -------
    EquivalentStiffnessDamping
        k_eq [N/m] and c_eq [N s/m]. ``tuned_pair`` of these returns (g, tau) for g > 0
        (on the branch that contains tau).
    """
    mass = _positive('mass', mass, 'kg')
    gain = _finite('gain', gain, 'N/m')
    delay = _finite('delay', delay, 's')
    if not delay >= 0.0:
        msg = f'delay must be a finite number >= 0 [s] (got {delay})'
        raise TuningError(msg)
    frequency_hz = _positive('frequency_hz', frequency_hz, 'Hz')
    omega = 2.0 * math.pi * frequency_hz
    stiffness = gain * math.cos(omega * delay) + mass * omega * omega  # (13, 14), real part
    damping = -gain * math.sin(omega * delay) / omega  # (13, 14), imaginary part / w
    return EquivalentStiffnessDamping(stiffness, damping)
