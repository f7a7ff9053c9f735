"""S sampled plants stepped together: :class:`SampledPlant` vectorised over scenarios.

Same semantics as :mod:`.sampled` (read / write cycle, noise stream of each scenario
from its own seed, actuator delay split and clipping, exact map), with every per-sample
quantity an array of shape (S,). The per-scenario augmented maps are stacked as
``(2n, width, S)`` and one ``numpy.einsum`` per sample advances all scenarios.

All scenarios must share ``sample_rate_hz``, the number of samples and the number of
degrees of freedom; everything else (plant, excitation, actuator, sensors, seed) may
differ. When some scenarios sweep and others do not, the buffer holds both kinds of
excitation inputs and each scenario's map has zero columns for the kind it does not use.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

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
from .sampled import SimulationError

FloatArray = NDArray[np.float64]

#: Samples whose noise and excitation are computed at once.
DEFAULT_CHUNK = 1024


class BatchMeasurement(NamedTuple):
    """What the sensors of all scenarios report at one sample (arrays of shape (S,))."""

    sample: int  #: k
    time: float  #: t_k = k T [s]
    x_p: FloatArray  #: measured primary displacements [m]
    x_a: FloatArray  #: measured absorber displacements [m]
    excitation: FloatArray  #: true excitation forces f(t_k) [N]


class BatchRealisedForce(NamedTuple):
    """Actuator forces realised over the last interval [N], shape (S,)."""

    early: FloatArray  #: on [t_k, t_k + r_s)
    late: FloatArray  #: on [t_k + r_s, t_{k+1})


class BatchSampledPlant:
    """S scenarios of :class:`~dr_plant_sim.sampled.SampledPlant` in lockstep.

    Parameters
    ----------
    configs : sequence of PlantSimConfig
        The scenarios (S >= 1).
    chunk_size : int, optional
        Samples of noise and excitation computed at once (speed only).

    Raises
    ------
    ValueError
        If the scenarios differ in sample rate, number of samples or DOF count.
    """

    def __init__(self, configs: Sequence[PlantSimConfig], chunk_size: int = DEFAULT_CHUNK) -> None:
        configs = tuple(configs)
        if not configs:
            msg = 'at least one scenario is needed'
            raise ValueError(msg)
        if not chunk_size >= 1:
            msg = f'chunk_size must be >= 1 (got {chunk_size})'
            raise ValueError(msg)
        _check_compatible(configs)
        self._configs = configs
        self._chunk_size = int(chunk_size)
        self._maps = tuple(sampled_map(c) for c in configs)
        first = configs[0]
        self._period = first.sample_period
        self._n_samples = first.n_samples
        n_scen = len(configs)
        n = self._maps[0].transition.shape[0]
        self._n_states = n
        bases = [m.basis for m in self._maps]
        self._bases = tuple(b for b in ExcitationBasis if b in bases)
        offsets = {}
        offset = n
        for basis in self._bases:
            offsets[basis] = offset
            offset += basis.n_inputs
        self._offsets = offsets
        self._tail = offset
        width = offset + 2
        matrix = np.zeros((n, width, n_scen))
        for s, m in enumerate(self._maps):
            start = offsets[m.basis]
            matrix[:, :n, s] = m.transition
            matrix[:, start : start + m.basis.n_inputs, s] = m.excitation_input
            matrix[:, offset, s] = m.early_force_input
            matrix[:, offset + 1, s] = m.late_force_input
        self._matrix = matrix
        self._width = width
        self._columns = np.arange(n_scen)
        self._delay_samples = np.array([m.delay_samples for m in self._maps], dtype=np.int64)
        self._uniform_delay = bool((self._delay_samples == self._delay_samples[0]).all())
        self._history = int(self._delay_samples.max()) + 2
        # The excitation is evaluated once per distinct excitation: scenarios that share
        # it (the usual case) share its sines and cosines. One-segment ones (constant or
        # a sweep) are evaluated together, frequency profiles one by one.
        excitations = [c.excitation for c in configs]
        distinct = list(dict.fromkeys(excitations))
        column = {e: i for i, e in enumerate(distinct)}
        self._n_excitations = len(distinct)
        self._excitation_index: NDArray[np.intp] | None = None
        if 1 < len(distinct) < n_scen:
            self._excitation_index = np.array([column[e] for e in excitations], dtype=np.intp)
        single = [i for i, e in enumerate(distinct) if not e.frequency_profile.times]
        self._single_columns = np.array(single, dtype=np.intp)
        self._all_single = len(single) == len(distinct)
        self._amplitude = np.array([distinct[i].amplitude for i in single])
        self._frequency = np.array([distinct[i].frequency_hz for i in single])
        self._sweep = np.array([distinct[i].sweep_rate_hz_per_s for i in single])
        self._profiles = [(i, e.amplitude, frequency_profile(e))
                          for i, e in enumerate(distinct) if e.frequency_profile.times]
        # Intervals with a frequency knot strictly inside: their exact excitation
        # response is added after the step (their Hermite inputs are zero).
        knots: dict[int, list[tuple[int, FloatArray]]] = {}
        for s, config in enumerate(configs):
            if config.excitation.frequency_profile.times:
                for k, response in knot_interval_responses(config).items():
                    knots.setdefault(k, []).append((s, response))
        self._knot_responses = knots
        self._knot_samples = sorted(knots)
        self._gain_scale = np.array([c.actuator.gain_scale for c in configs])
        self._max_force = np.array([c.actuator.max_force for c in configs])
        self._limited = self._max_force > 0.0
        self._any_limited = bool(self._limited.any())
        self._limit = np.where(self._limited, self._max_force, np.inf)
        self._noise_std = np.array([c.sensor.noise_std for c in configs])
        self._resolution = np.array([c.sensor.resolution for c in configs])
        self._quantised = self._resolution > 0.0
        self._any_quantised = bool(self._quantised.any())
        self._safe_resolution = np.where(self._quantised, self._resolution, 1.0)
        self.reset()

    # -- life cycle -----------------------------------------------------------------

    def reset(self) -> None:
        """Back to sample 0, at rest, every noise stream restarted from its seed."""
        n_scen = len(self._configs)
        n = self._n_states
        self._buffers = (np.zeros((self._width, n_scen)), np.zeros((self._width, n_scen)))
        self._outputs = (self._buffers[1][:n], self._buffers[0][:n])
        self._current = 0
        self._sample = 0
        self._rngs = [np.random.default_rng(c.seed) for c in self._configs]
        self._forces = np.zeros((self._history, n_scen))
        self._early = np.zeros(n_scen)
        self._late = np.zeros(n_scen)
        self._saturations = np.zeros(n_scen, dtype=np.int64)
        self._chunk_start = 0
        self._chunk_end = 0
        self._knot_index = 0
        self._next_knot = self._knot_samples[0] if self._knot_samples else -1
        if self._n_samples > 0:
            self._load_chunk(0)
            self._set_inputs(0)

    def _load_chunk(self, first: int) -> None:
        """Noise and excitation of samples ``first .. first + chunk - 1``."""
        count = min(self._chunk_size, self._n_samples - first)
        n_scen = len(self._configs)
        parts = []
        forces = []
        for basis in self._bases:
            samples = excitation_samples(
                self._amplitude,
                self._frequency,
                self._sweep,
                basis,
                self._period,
                first,
                count,
                inputs_axis=1,
            )
            inputs, force = samples.inputs, samples.force
            if not self._all_single:
                # (count, n_inputs, distinct excitations): the profiles' columns apart
                whole = np.zeros((count, basis.n_inputs, self._n_excitations))
                whole_force = np.zeros((count, self._n_excitations))
                whole[:, :, self._single_columns] = inputs
                whole_force[:, self._single_columns] = force
                for index, amplitude, profile in self._profiles:
                    own = profile_excitation_samples(amplitude, profile, self._period,
                                                     first, count)
                    whole_force[:, index] = own.force
                    if basis is ExcitationBasis.HERMITE:  # zero in the oscillator's
                        whole[:, :, index] = own.inputs
                inputs, force = whole, whole_force
            parts.append(inputs)  # (count, n_inputs, distinct excitations)
            forces.append(force)
        self._inputs = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)
        force = forces[0]  # a sin(phi(t_k)): the same from every basis
        if self._excitation_index is not None:
            force = force[:, self._excitation_index]
        self._force = np.broadcast_to(force, (count, n_scen))
        noise_p = np.zeros((count, n_scen))
        noise_a = np.zeros((count, n_scen))
        for s, rng in enumerate(self._rngs):
            std = self._noise_std[s]
            if std > 0.0:
                noise = rng.normal(0.0, std, size=(count, 2))
                noise_p[:, s] = noise[:, 0]
                noise_a[:, s] = noise[:, 1]
        self._noise_p = noise_p
        self._noise_a = noise_a
        self._chunk_start = first
        self._chunk_end = first + count

    def _set_inputs(self, k: int) -> None:
        target = self._buffers[self._current][self._n_states : self._tail]
        inputs = self._inputs[k - self._chunk_start]  # (n_inputs, distinct excitations)
        if self._excitation_index is None:
            target[...] = inputs  # one per scenario, or one for all (broadcast)
        else:
            np.take(inputs, self._excitation_index, axis=1, out=target)

    # -- the read / write cycle -----------------------------------------------------

    def read(self) -> BatchMeasurement:
        """Measurements of the current sample (idempotent until the next write)."""
        k = self._sample
        if k >= self._n_samples:
            msg = f'the run is over: all {self._n_samples} samples were written'
            raise SimulationError(msg)
        i = k - self._chunk_start
        z = self._buffers[self._current]
        x_p = z[0] + self._noise_p[i]
        x_a = z[1] + self._noise_a[i]
        if self._any_quantised:
            res = self._safe_resolution
            q = self._quantised
            x_p = np.where(q, res * np.round(x_p / res), x_p)
            x_a = np.where(q, res * np.round(x_a / res), x_a)
        return BatchMeasurement(k, k * self._period, x_p, x_a, self._force[i].copy())

    def write(self, u: ArrayLike, sample: int | None = None) -> None:
        """Apply the commands u_k [N], shape (S,), and advance all scenarios one sample.

        Raises
        ------
        SimulationError
            After the last sample, or if ``sample`` is given and not the current one.
        ValueError
            If ``u`` has the wrong shape or a non-finite entry.
        """
        k = self._sample
        if k >= self._n_samples:
            msg = f'write after the end of the run (sample {k} of {self._n_samples})'
            raise SimulationError(msg)
        if sample is not None and sample != k:
            msg = f'command for sample {sample} written at sample {k}'
            raise SimulationError(msg)
        command = np.asarray(u, dtype=float)
        if command.shape != self._early.shape:
            msg = f'u must have shape {self._early.shape} (got {command.shape})'
            raise ValueError(msg)
        force = self._gain_scale * command
        if not np.isfinite(force).all():
            bad = np.flatnonzero(~np.isfinite(force)).tolist()
            msg = f'command u for sample {k} must be finite (not in scenarios {bad})'
            raise ValueError(msg)
        if self._any_limited:
            clipped = np.abs(force) > self._limit
            if clipped.any():
                force = np.where(clipped, np.copysign(self._limit, force), force)
                self._saturations += clipped
        history = self._history
        forces = self._forces
        forces[k % history] = force
        if self._uniform_delay:
            m = int(self._delay_samples[0])
            late = forces[(k - m) % history]
            early = forces[(k - m - 1) % history]
        else:
            rows = k - self._delay_samples
            late = forces[rows % history, self._columns]
            early = forces[(rows - 1) % history, self._columns]
        current = self._current
        w = self._buffers[current]
        tail = self._tail
        w[tail] = early
        w[tail + 1] = late
        # Views of the ring rows (or fresh gathers): valid until m + 1 more writes, and
        # realised_force copies them.
        self._early = early
        self._late = late
        np.einsum('nks,ks->ns', self._matrix, w, out=self._outputs[current])
        if k == self._next_knot:
            out = self._outputs[current]
            for s, response in self._knot_responses[k]:
                out[:, s] += response
            self._knot_index += 1
            knots = self._knot_samples
            self._next_knot = knots[self._knot_index] if self._knot_index < len(knots) else -1
        self._current = 1 - current
        k += 1
        self._sample = k
        if k < self._n_samples:
            if k >= self._chunk_end:
                self._load_chunk(k)
            self._set_inputs(k)

    # -- state ----------------------------------------------------------------------

    @property
    def configs(self) -> tuple[PlantSimConfig, ...]:
        """The scenarios."""
        return self._configs

    @property
    def sampled_maps(self) -> tuple[SampledMap, ...]:
        """The exact one-sample map of each scenario."""
        return self._maps

    @property
    def n_scenarios(self) -> int:
        """S."""
        return len(self._configs)

    @property
    def sample(self) -> int:
        """Index k of the current sample."""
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
        return self._configs[0].sample_rate_hz

    @property
    def n_samples(self) -> int:
        """Number of samples of the run."""
        return self._n_samples

    @property
    def true_state(self) -> FloatArray:
        """Copy of the true states z(t_k) [m, m/s], shape (S, 2n)."""
        return self._buffers[self._current][: self._n_states].T.copy()

    @property
    def realised_force(self) -> BatchRealisedForce:
        """Forces realised over the last interval [N] (copies)."""
        return BatchRealisedForce(self._early.copy(), self._late.copy())

    @property
    def saturation_count(self) -> NDArray[np.int64]:
        """Commands clipped by each scenario's actuator (copy), shape (S,)."""
        return self._saturations.copy()


def _check_compatible(configs: Sequence[PlantSimConfig]) -> None:
    """All scenarios share the sample rate, the number of samples and the DOF count."""
    first = configs[0]
    n_dof = len(first.primary.chain.masses)
    for index, config in enumerate(configs[1:], start=1):
        if config.sample_rate_hz != first.sample_rate_hz:
            msg = (
                f'all scenarios must share sample_rate_hz: scenario {index} has '
                f'{config.sample_rate_hz} Hz, scenario 0 has {first.sample_rate_hz} Hz'
            )
            raise ValueError(msg)
        if config.n_samples != first.n_samples:
            msg = (
                f'all scenarios must have the same number of samples: scenario {index} '
                f'has {config.n_samples}, scenario 0 has {first.n_samples} '
                '(duration times sample_rate_hz)'
            )
            raise ValueError(msg)
        if len(config.primary.chain.masses) != n_dof:
            msg = (
                f'all scenarios must have the same number of degrees of freedom: scenario '
                f'{index} has {2 + len(config.primary.chain.masses)}, scenario 0 has '
                f'{2 + n_dof}'
            )
            raise ValueError(msg)
