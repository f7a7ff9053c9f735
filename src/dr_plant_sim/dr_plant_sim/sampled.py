"""Sampled-data plant simulator with the ros2_control read / write cycle.

Sample k is at t_k = k T (T = 1 / sample_rate_hz), k = 0 .. n_samples - 1.

* :meth:`SampledPlant.read` returns the measurement of the current sample k: the true
  x_p(t_k), x_a(t_k) plus independent Gaussian noise N(0, noise_std) (x_p then x_a,
  drawn from ``numpy.random.default_rng(seed)`` in that order per sample), quantised to
  ``resolution * round(x / resolution)`` when ``resolution > 0``, and the true excitation
  f(t_k). Reading is idempotent: any number of reads of sample k give the same values,
  and the noise of sample k is the same whether or not earlier samples were read.
* :meth:`SampledPlant.write` takes the command u_k of the current sample, held on
  [t_k, t_{k+1}), and advances the plant exactly to t_{k+1} (see :mod:`.discretize`).
  The actuator realises ``F = clip(gain_scale * u(t - extra_delay), +-max_force)``;
  with ``extra_delay = m T + r`` the force on [t_k, t_k + r) comes from u_{k-m-1} and on
  [t_k + r, t_{k+1}) from u_{k-m} (commands before k = 0 are 0). Writing without a read
  in between is allowed (the loop need not look at every sample).

The plant starts at rest (z = 0) at t = 0.
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .config import PlantSimConfig
from .discretize import (
    ExcitationBasis,
    SampledMap,
    excitation_samples,
    knot_interval_responses,
    profile_excitation_samples,
    sampled_map,
)
from .excitation import frequency_profile

FloatArray = NDArray[np.float64]

#: Samples whose noise and excitation are computed at once.
DEFAULT_CHUNK = 4096


class SimulationError(RuntimeError):
    """The simulator was used outside its run (e.g. a write after the last sample)."""


class Measurement(NamedTuple):
    """What the sensors report at one sample."""

    sample: int  #: k
    time: float  #: t_k = k T [s]
    x_p: float  #: measured primary displacement [m]
    x_a: float  #: measured absorber displacement [m]
    excitation: float  #: true excitation force f(t_k) [N]


#: ``tuple.__new__(Measurement, values)`` builds the record at half the cost of the
#: keyword-capable constructor (it matters at one record per sample).
_new = tuple.__new__


class RealisedForce(NamedTuple):
    """The actuator force realised over one sample interval [N]."""

    early: float  #: on [t_k, t_k + r) (from the command of sample k - m - 1)
    late: float  #: on [t_k + r, t_{k+1}) (from the command of sample k - m)


class SampledPlant:
    """The plant of eq. (1), sampled, with sensors and actuator of a scenario.

    Parameters
    ----------
    config : PlantSimConfig
        The scenario (plant, excitation, actuator, sensors, rate, duration, seed).
    chunk_size : int, optional
        Samples of noise and excitation computed per chunk (speed only: the values do
        not depend on it).
    """

    def __init__(self, config: PlantSimConfig, chunk_size: int = DEFAULT_CHUNK) -> None:
        if not chunk_size >= 1:
            msg = f'chunk_size must be >= 1 (got {chunk_size})'
            raise ValueError(msg)
        self._config = config
        self._chunk_size = int(chunk_size)
        self._map = sampled_map(config)
        self._matrix = self._map.augmented
        self._n_states = self._map.transition.shape[0]
        self._n_inputs = self._map.basis.n_inputs
        self._period = config.sample_period
        self._n_samples = config.n_samples
        actuator = config.actuator
        self._gain_scale = actuator.gain_scale
        self._max_force = actuator.max_force
        self._noise_std = config.sensor.noise_std
        self._resolution = config.sensor.resolution
        self._tail = self._n_states + self._n_inputs
        self._profile = frequency_profile(config.excitation)
        # Intervals with a frequency knot strictly inside: their excitation response is
        # added after the step (their Hermite inputs are zero), see discretize.
        self._knot_responses = knot_interval_responses(config)
        self._knot_samples = sorted(self._knot_responses)
        self.reset()

    # -- life cycle -----------------------------------------------------------------

    def reset(self) -> None:
        """Back to sample 0, at rest, with the noise stream restarted from the seed."""
        n = self._n_states
        width = n + self._n_inputs + 2
        # Two buffers w = [z, excitation inputs, F_a, F_b]; each step maps the current
        # one into the state part of the other (no copy, no allocation).
        self._buffers = (np.zeros(width), np.zeros(width))
        # Typed views: setting one element through them is ~2x cheaper than via numpy.
        self._views = tuple(b.data.cast('B').cast('d') for b in self._buffers)
        self._outputs = (self._buffers[1][:n], self._buffers[0][:n])
        self._current = 0
        self._sample = 0
        self._rng = np.random.default_rng(self._config.seed)
        self._forces: deque[float] = deque([0.0] * (self._map.delay_samples + 2))
        self._early = 0.0
        self._late = 0.0
        self._saturations = 0
        self._chunk_start = 0
        self._chunk_end = 0
        self._knot_index = 0
        self._next_knot = self._knot_samples[0] if self._knot_samples else -1
        if self._n_samples > 0:
            self._load_chunk(0)
            self._set_inputs(self._buffers[0], 0)

    def _set_inputs(self, w: FloatArray, k: int) -> None:
        """Put the excitation inputs of sample k (in the current chunk) into ``w``."""
        n = self._n_states
        w[n : n + self._n_inputs] = self._inputs[k - self._chunk_start]

    def _load_chunk(self, first: int) -> None:
        """Noise and excitation of samples ``first .. first + chunk - 1``."""
        count = min(self._chunk_size, self._n_samples - first)
        exc = self._config.excitation
        if self._map.basis is ExcitationBasis.OSCILLATOR:
            samples = excitation_samples(exc.amplitude, exc.frequency_hz, 0.0,
                                         self._map.basis, self._period, first, count)
        else:
            samples = profile_excitation_samples(exc.amplitude, self._profile, self._period,
                                                 first, count)
        self._inputs = samples.inputs
        flat = np.ascontiguousarray(samples.inputs, dtype=np.float64).reshape(-1)
        # A float64 memoryview: a slice of it copies into the buffer's view in C.
        self._inputs_flat = flat.data.cast('B').cast('d')
        self._force = samples.force.tolist()
        if self._noise_std > 0.0:
            noise = self._rng.normal(0.0, self._noise_std, size=(count, 2))
            self._noise_p = noise[:, 0].tolist()
            self._noise_a = noise[:, 1].tolist()
        else:
            self._noise_p = self._noise_a = [0.0] * count
        self._chunk_start = first
        self._chunk_end = first + count

    # -- the read / write cycle -----------------------------------------------------

    def read(self) -> Measurement:
        """Measurement of the current sample (idempotent until the next write).

        Raises
        ------
        SimulationError
            If the run is over (all ``n_samples`` commands written).
        """
        k = self._sample
        if k >= self._n_samples:
            msg = f'the run is over: all {self._n_samples} samples were written'
            raise SimulationError(msg)
        i = k - self._chunk_start
        z = self._views[self._current]
        x_p = z[0] + self._noise_p[i]
        x_a = z[1] + self._noise_a[i]
        res = self._resolution
        if res > 0.0:
            x_p = res * round(x_p / res)
            x_a = res * round(x_a / res)
        return _new(Measurement, (k, k * self._period, x_p, x_a, self._force[i]))

    def write(self, u: float, sample: int | None = None) -> None:
        """Apply the command of the current sample and advance to the next sample.

        Parameters
        ----------
        u : float
            Commanded actuator force u_k [N], held on [t_k, t_{k+1}).
        sample : int, optional
            If given, the sample the command is meant for; it must be the current one.

        Raises
        ------
        SimulationError
            After the last sample, or if ``sample`` is not the current sample.
        ValueError
            If ``u`` is not a finite number.
        """
        k = self._sample
        if k >= self._n_samples:
            msg = f'write after the end of the run (sample {k} of {self._n_samples})'
            raise SimulationError(msg)
        if sample is not None and sample != k:
            msg = f'command for sample {sample} written at sample {k}'
            raise SimulationError(msg)
        force = self._gain_scale * float(u)
        if not math.isfinite(force):
            msg = (
                f'command u for sample {k} must be a finite number of newtons '
                f'(got u = {u!r}, gain_scale * u = {force!r})'
            )
            raise ValueError(msg)
        limit = self._max_force
        if limit > 0.0 and abs(force) > limit:
            force = math.copysign(limit, force)
            self._saturations += 1
        forces = self._forces
        forces.append(force)
        forces.popleft()
        early = forces[0]  # from u_{k-m-1}
        late = forces[1]  # from u_{k-m}
        self._early = early
        self._late = late
        current = self._current
        view = self._views[current]
        tail = self._tail
        view[tail] = early
        view[tail + 1] = late
        np.dot(self._matrix, self._buffers[current], out=self._outputs[current])
        if k == self._next_knot:
            out = self._outputs[current]
            out += self._knot_responses[k]
            self._knot_index += 1
            knots = self._knot_samples
            self._next_knot = knots[self._knot_index] if self._knot_index < len(knots) else -1
        current = 1 - current
        self._current = current
        k += 1
        self._sample = k
        if k < self._n_samples:
            if k >= self._chunk_end:
                self._load_chunk(k)
            view = self._views[current]
            inputs = self._inputs_flat
            if self._n_inputs == 2:
                i = 2 * (k - self._chunk_start)
                view[tail - 2] = inputs[i]
                view[tail - 1] = inputs[i + 1]
            else:  # the six Hermite inputs, one memoryview copy
                i = 6 * (k - self._chunk_start)
                view[tail - 6 : tail] = inputs[i : i + 6]

    # -- state ----------------------------------------------------------------------

    @property
    def config(self) -> PlantSimConfig:
        """The scenario."""
        return self._config

    @property
    def sampled_map(self) -> SampledMap:
        """The exact one-sample map in use."""
        return self._map

    @property
    def sample(self) -> int:
        """Index k of the current sample (the next one to be read and written)."""
        return self._sample

    @property
    def time(self) -> float:
        """t_k of the current sample [s]."""
        return self._sample * self._period

    @property
    def sample_period(self) -> float:
        """T [s]."""
        return self._period

    @property
    def sample_rate_hz(self) -> float:
        """f_s = 1 / T [Hz]."""
        return self._config.sample_rate_hz

    @property
    def n_samples(self) -> int:
        """Number of samples of the run."""
        return self._n_samples

    @property
    def true_state(self) -> FloatArray:
        """Copy of the true state z(t_k) = [q, q'] [m, m/s] at the current sample."""
        return self._buffers[self._current][: self._n_states].copy()

    @property
    def realised_force(self) -> RealisedForce:
        """Force realised over the last interval (zeros before the first write) [N]."""
        return RealisedForce(self._early, self._late)

    @property
    def saturation_count(self) -> int:
        """How many commands the actuator clipped to ``max_force``."""
        return self._saturations
