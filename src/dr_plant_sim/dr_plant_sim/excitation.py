"""The excitation's instantaneous frequency and phase: a piecewise-linear profile (no ROS).

The force on the primary is f(t) = a sin(phi(t)) with phi(t) = 2 pi int_0^t f_i(s) ds,
f_i the instantaneous frequency [Hz]. Every scenario's f_i is piecewise linear in t and
is written here one way, as segments j = 0, 1, ... starting at t_j (t_0 = 0):

    f_i(t) = f_j + r_j (t - t_j),                      t_j <= t < t_{j+1},
    phi(t) = 2 pi (C_j + f_j (t - t_j) + r_j (t - t_j)^2 / 2),

with C_j = int_0^{t_j} f_i [cycles], so the phase is continuous everywhere (a frequency
step is two knots close together: a steep ramp between them). What the configuration
says (:class:`~dr_plant_sim.config.ExcitationConfig`) maps to segments as follows:

* constant: one segment, f_0 = ``frequency_hz``, r_0 = 0;
* ``sweep_rate_hz_per_s`` = rho (the shorthand of Appendix A): one segment, f_0 =
  ``frequency_hz``, r_0 = rho, for ever (f may cross zero: the phase is still defined);
* ``frequency_profile`` with knots (T_1, F_1), ..., (T_n, F_n): the knots
  (0, ``frequency_hz``), (T_1, F_1), ..., (T_n, F_n) joined by straight lines, and
  F_n constant after T_n. So the profile starts from ``frequency_hz`` at t = 0 and
  ``frequency_hz`` is always the frequency at t = 0.

:func:`frequency_profile` builds the segments of a configuration; the entry points for
the rest of the code are :func:`instantaneous_frequency_hz` (the true f_i at given times,
the ground truth of a frequency estimate) and :func:`excitation_phase`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .config import ExcitationConfig

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]


class PhaseDerivatives(NamedTuple):
    """phi, phi' and phi'' at some times (arrays of the times' shape)."""

    phase: FloatArray  #: phi [rad]
    rate: FloatArray  #: phi' = 2 pi f_i [rad/s]
    acceleration: FloatArray  #: phi'' = 2 pi df_i/dt [rad/s^2]


class FrequencyProfile:
    """A piecewise-linear instantaneous frequency and its continuous phase.

    Parameters
    ----------
    starts : array_like, (J,)
        t_j [s], segment start times: t_0 = 0, strictly increasing.
    frequencies_hz : array_like, (J,)
        f_j [Hz], the frequency at the start of each segment.
    rates_hz_per_s : array_like, (J,)
        r_j [Hz/s], the slope of each segment (the last one holds for ever).
    """

    def __init__(self, starts: ArrayLike, frequencies_hz: ArrayLike,
                 rates_hz_per_s: ArrayLike) -> None:
        t = np.array(starts, dtype=float).reshape(-1)
        f = np.array(frequencies_hz, dtype=float).reshape(-1)
        r = np.array(rates_hz_per_s, dtype=float).reshape(-1)
        if not (t.size >= 1 and t.size == f.size == r.size):
            msg = ('starts, frequencies_hz and rates_hz_per_s must have one entry per '
                   f'segment, at least one (got {t.size}, {f.size}, {r.size})')
            raise ValueError(msg)
        if t[0] != 0.0 or not (np.diff(t) > 0.0).all():
            msg = f'segment starts must begin at 0 s and strictly increase (got {t.tolist()})'
            raise ValueError(msg)
        if not (np.isfinite(t).all() and np.isfinite(f).all() and np.isfinite(r).all()):
            msg = 'segment starts, frequencies and rates must be finite'
            raise ValueError(msg)
        self.starts = t
        self.frequencies_hz = f
        self.rates_hz_per_s = r
        # C_j: cycles completed at t_j, by the trapezoid (exact for a linear f_i).
        h = np.diff(t)
        ends = f[:-1] + r[:-1] * h
        self.cycles = np.concatenate([[0.0], np.cumsum(0.5 * (f[:-1] + ends) * h)])
        for array in (self.starts, self.frequencies_hz, self.rates_hz_per_s, self.cycles):
            array.setflags(write=False)

    @property
    def n_segments(self) -> int:
        """J, the number of segments."""
        return int(self.starts.size)

    @property
    def is_constant(self) -> bool:
        """True when f_i is one constant (one segment, zero slope)."""
        return self.n_segments == 1 and self.rates_hz_per_s[0] == 0.0

    @property
    def knots(self) -> FloatArray:
        """t_1 .. t_{J-1} [s]: where the slope changes (f_i'' is a delta there)."""
        return self.starts[1:]

    def segment(self, times: ArrayLike) -> IndexArray:
        """Index j of the segment holding each time (t < 0 counts as segment 0)."""
        t = np.asarray(times, dtype=float)
        index = np.searchsorted(self.starts, t, side='right') - 1
        return np.maximum(index, 0).astype(np.intp)

    def frequency_hz(self, times: ArrayLike, segment: ArrayLike | None = None) -> FloatArray:
        """f_i(t) [Hz]; ``segment`` (optional) forces the segment each time is taken in."""
        t = np.asarray(times, dtype=float)
        j = self.segment(t) if segment is None else np.asarray(segment, dtype=np.intp)
        result: FloatArray = self.frequencies_hz[j] + self.rates_hz_per_s[j] * (t - self.starts[j])
        return result

    def derivatives(self, times: ArrayLike, segment: ArrayLike | None = None) -> PhaseDerivatives:
        """phi, phi', phi'' at ``times`` (in ``segment``: one-sided values at a knot).

        With ``segment`` the polynomial of that segment is evaluated even outside it:
        at a knot, the segment before gives the left-hand phi'', the one after the
        right-hand phi'' (phi and phi' are continuous, up to rounding).
        """
        t = np.asarray(times, dtype=float)
        j = self.segment(t) if segment is None else np.asarray(segment, dtype=np.intp)
        tau = t - self.starts[j]
        f = self.frequencies_hz[j]
        r = self.rates_hz_per_s[j]
        two_pi = 2.0 * math.pi
        phase = two_pi * (self.cycles[j] + f * tau + 0.5 * r * tau * tau)
        rate = two_pi * (f + r * tau)
        acceleration = np.broadcast_to(two_pi * r, phase.shape)
        return PhaseDerivatives(phase, rate, acceleration)

    def phase(self, times: ArrayLike) -> FloatArray:
        """phi(t) = 2 pi int_0^t f_i [rad]."""
        return self.derivatives(times).phase

    def __repr__(self) -> str:
        return (f'FrequencyProfile(starts={self.starts.tolist()}, '
                f'frequencies_hz={self.frequencies_hz.tolist()}, '
                f'rates_hz_per_s={self.rates_hz_per_s.tolist()})')


def frequency_profile(excitation: ExcitationConfig) -> FrequencyProfile:
    """Build the segments of a configuration's f_i (the rule: the module docstring)."""
    f0 = excitation.frequency_hz
    times = excitation.frequency_profile.times
    if not times:
        return FrequencyProfile([0.0], [f0], [excitation.sweep_rate_hz_per_s])
    knots_t = np.array([0.0, *times])
    knots_f = np.array([f0, *excitation.frequency_profile.frequencies_hz])
    rates = np.append(np.diff(knots_f) / np.diff(knots_t), 0.0)
    return FrequencyProfile(knots_t, knots_f, rates)


def instantaneous_frequency_hz(excitation: ExcitationConfig, times: ArrayLike) -> FloatArray:
    """Return the true instantaneous excitation frequency f_i(t) [Hz] at ``times`` [s].

    The same f_i the simulator and the rig emulator drive the plant with: the ground
    truth for a frequency estimate. ``times`` of any shape; the result has its shape.
    """
    return frequency_profile(excitation).frequency_hz(times)


def excitation_phase(excitation: ExcitationConfig, times: ArrayLike) -> FloatArray:
    """Return phi(t) [rad] of f(t) = a sin(phi(t)) at ``times`` [s]."""
    return frequency_profile(excitation).phase(times)
