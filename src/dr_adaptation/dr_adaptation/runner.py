"""The offline runner: plant, controller and supervisor in one loop, no ROS.

The loop is the one the node graph runs, sample by sample: the plant is read at t_k,
the controller pushes x_a and computes u_k with the pair in force, the plant holds u_k
until t_{k+1}. When the supervisor asks for sample k it decides from the samples up to
k, and a new pair applies from sample k + 1.
"""

from __future__ import annotations

import heapq
import math
import os
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from dr_controller.feedback_controller import DelayedFeedbackController
from dr_controller.feedback_law import (
    InvalidPairError,
    check_pair,
    delayed_feedback,
    saturate,
    split_delay,
)
from dr_plant_sim.batch import BatchSampledPlant
from dr_plant_sim.sampled import SampledPlant
from numpy.typing import NDArray

from .config import TrackingMode, TrackingReference
from .scenario import Scenario, ScenarioError
from .supervisor import Decision, Supervisor

FloatArray = NDArray[np.float64]
#: Called now and then with (sample, n_samples, the latest decision or None).
Progress = Callable[[int, int, Decision | None], None]


class RunRecord(NamedTuple):
    """Everything one run produced, per sample and per decision."""

    sample_rate_hz: float
    time: FloatArray  #: t_k [s]
    x_p: FloatArray  #: measured x_p(t_k) [m]
    x_a: FloatArray  #: measured x_a(t_k) [m]
    excitation: FloatArray  #: f(t_k) [N]
    u: FloatArray  #: commanded u_k [N]
    gain: FloatArray  #: g in force at sample k [N/m]
    delay: FloatArray  #: tau in force at sample k [s]
    decisions: list[Decision]


#: Bytes a whole-run record keeps per sample (RunRecord's seven float64 arrays, and
#: the monitor's flags), rounded up.
RECORD_BYTES_PER_SAMPLE = 64


def check_record_fits(scenario: Scenario, fraction: float = 0.5) -> None:
    """Refuse, before allocating, a run whose whole record would not fit in memory.

    The offline runner and the experiment's monitor keep every sample of the run
    (:data:`RECORD_BYTES_PER_SAMPLE` each); more than ``fraction`` of this machine's
    physical memory is refused with the longest ``plant_sim.duration`` that fits.

    Raises
    ------
    ScenarioError
        Naming ``plant_sim.duration``, the memory needed and the limit.
    """
    plant = scenario.plant
    try:
        memory = os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES')
    except (ValueError, OSError):  # not on this platform: no check
        return
    budget = fraction * memory
    needed = plant.n_samples * RECORD_BYTES_PER_SAMPLE
    if needed > budget:
        longest = budget / RECORD_BYTES_PER_SAMPLE / plant.sample_rate_hz
        msg = (f'{scenario.source}: plant_sim.duration = {plant.duration:g} s at '
               f"{plant.sample_rate_hz:g} Hz is {plant.n_samples:,} samples; the run's record "
               f"needs {needed / 2**30:.1f} GiB, more than {fraction:.0%} of this machine's "
               f'{memory / 2**30:.1f} GiB: plant_sim.duration must be at most {longest:.0f} s '
               'here (run longer experiments in pieces, or on the rig with the recorder, '
               'which streams)')
        raise ScenarioError(msg)


def run_scenario(scenario: Scenario, progress: Progress | None = None,
                 progress_every: int = 1000) -> RunRecord:
    """Run one scenario's schedule (passive, nominal DR, corrections) to its end.

    Parameters
    ----------
    scenario : Scenario
        The validated scenario.
    progress : callable, optional
        Called every ``progress_every`` samples with (sample, n_samples, last decision).
    """
    check_record_fits(scenario)
    plant = SampledPlant(scenario.plant)
    controller = DelayedFeedbackController(
        scenario.controller.sample_rate_hz, scenario.controller.max_delay,
        scenario.controller.max_force)
    controller.set_pair(scenario.controller.gain, scenario.controller.delay)
    controller.enabled = scenario.controller.enabled
    supervisor = Supervisor(scenario.supervisor)
    n = plant.n_samples
    x_p, x_a, force, u, gain, delay = (np.empty(n) for _ in range(6))
    decisions: list[Decision] = []
    next_event = supervisor.next_event_sample
    last: Decision | None = None
    for k in range(n):
        sample = plant.read()
        x_p[k], x_a[k], force[k] = sample.x_p, sample.x_a, sample.excitation
        controller.push(k, sample.x_a)
        if k == next_event:
            start = max(0, k + 1 - supervisor.history_length)
            last = supervisor.on_event(k, x_p[start:k + 1], x_a[start:k + 1],
                                       force[start:k + 1])
            if last.pair_changed:
                try:
                    controller.set_pair(last.gain, last.delay, from_sample=k + 1,
                                        enabled=last.enabled)
                except InvalidPairError as err:  # as dr_controller refuses it: hold
                    last = supervisor.refuse(last, str(err))
            decisions.append(last)
            next_event = last.next_event_sample
        command = controller.command(k)
        u[k], gain[k], delay[k] = command.u, command.gain, command.delay
        plant.write(command.u)
        if progress is not None and k % progress_every == 0:
            progress(k, n, last)
    time = np.arange(n) / plant.sample_rate_hz
    return RunRecord(scenario.plant.sample_rate_hz, time, x_p, x_a, force, u, gain, delay,
                     decisions)


class BatchRecord(NamedTuple):
    """Measured x_p of many scenarios [m], shape (S, n), and each one's decisions."""

    sample_rate_hz: float
    x_p: FloatArray
    x_a: FloatArray
    decisions: list[list[Decision]]


class SampleSink:
    """Where :func:`run_batch_loop` puts the measured samples of S scenarios.

    The loop hands over each sample of all scenarios (:meth:`record`), asks for the
    newest samples of one scenario when its supervisor is due (:meth:`window`) and
    reports each decision (:meth:`decided`). The samples are gathered time-major in a
    block of ``block`` samples and handed to :meth:`store` when it is full (writing one
    sample of S scenarios scenario-major touches S pages), so a window is the stored
    part (:meth:`stored`) followed by the block's column. Subclasses decide what to keep:
    :class:`FullRecordSink` every sample, :class:`dr_adaptation.streaming.StatisticsSink`
    a ring buffer and running statistics.

    Parameters
    ----------
    block : int
        Samples gathered before :meth:`store` is called (speed only).
    """

    def __init__(self, block: int = 256) -> None:
        if not block >= 1:
            msg = f'block must be >= 1 (got {block})'
            raise ValueError(msg)
        self.block = int(block)
        self.first = 0  #: the first sample not yet stored
        self.pending_p = np.zeros((0, 0))
        self.pending_a = np.zeros((0, 0))

    def start(self, supervisors: Sequence[Supervisor], n_samples: int,
              sample_rate_hz: float) -> None:
        """Prepare for a run of ``n_samples`` samples of the scenarios of ``supervisors``."""
        count = len(supervisors)
        self.first = 0
        self.pending_p = np.zeros((self.block, count))
        self.pending_a = np.zeros((self.block, count))

    def record(self, sample: int, x_p: FloatArray, x_a: FloatArray) -> None:
        """Take the measured x_p, x_a [m] of ``sample`` (shape (S,))."""
        row = sample - self.first
        self.pending_p[row] = x_p
        self.pending_a[row] = x_a
        if row + 1 == self.block:
            self.flush(sample + 1)

    def flush(self, upto: int) -> None:
        """Store the gathered samples ``first .. upto - 1``."""
        count = upto - self.first
        if count > 0:
            self.store(self.pending_p[:count], self.pending_a[:count])
            self.first = upto

    def store(self, x_p: FloatArray, x_a: FloatArray) -> None:
        """Keep the samples ``first ..`` of all scenarios, time-major (rows: samples)."""
        raise NotImplementedError

    def stored(self, index: int, start: int) -> tuple[FloatArray, FloatArray]:
        """x_p, x_a of scenario ``index``, stored samples ``start .. first - 1``."""
        raise NotImplementedError

    def window(self, index: int, start: int, stop: int) -> tuple[FloatArray, FloatArray]:
        """x_p, x_a of scenario ``index``, samples ``start .. stop - 1`` (contiguous)."""
        first = self.first
        newer = stop - first
        if start >= first:
            return (self.pending_p[start - first:newer, index].copy(),
                    self.pending_a[start - first:newer, index].copy())
        older_p, older_a = self.stored(index, start)
        if newer <= 0:
            return older_p, older_a
        return (np.concatenate((older_p, self.pending_p[:newer, index])),
                np.concatenate((older_a, self.pending_a[:newer, index])))

    def decided(self, index: int, decision: Decision) -> None:
        """Take a decision of scenario ``index`` (as the runner applies it)."""

    def finish(self, n_samples: int) -> None:
        """Store the last samples (after the last sample of the run)."""
        self.flush(n_samples)


class FullRecordSink(SampleSink):
    """Keeps every sample, (S, n) arrays of x_p and x_a, and every decision."""

    def start(self, supervisors: Sequence[Supervisor], n_samples: int,
              sample_rate_hz: float) -> None:
        super().start(supervisors, n_samples, sample_rate_hz)
        count = len(supervisors)
        self.x_p = np.zeros((count, n_samples))
        self.x_a = np.zeros((count, n_samples))
        self.decisions: list[list[Decision]] = [[] for _ in range(count)]

    def store(self, x_p: FloatArray, x_a: FloatArray) -> None:
        upto = self.first + x_p.shape[0]
        self.x_p[:, self.first:upto] = x_p.T
        self.x_a[:, self.first:upto] = x_a.T

    def stored(self, index: int, start: int) -> tuple[FloatArray, FloatArray]:
        return self.x_p[index, start:self.first], self.x_a[index, start:self.first]

    def decided(self, index: int, decision: Decision) -> None:
        self.decisions[index].append(decision)


class _DelayLine:
    """The measured x_a of S loops for the delay law, read at t_k - tau (eq. 2).

    The values and the interpolation (1 - alpha) x_a[k - n] + alpha x_a[k - n - 1] of
    :class:`dr_controller.delay_buffer.BatchDelayBuffer`, read faster: every sample is
    written twice, at rows r = k mod C and r + C of a (2C, S) array, so that the rows
    of samples k - n and k - n - 1 (0 <= n <= C - 2) are r + C - n and r + C - n - 1
    without a modulo, and the flat gather offsets are computed once per pair change
    (:meth:`set_delays`), not per sample. Samples before 0 read as 0.
    """

    def __init__(self, capacity: int, count: int) -> None:
        self.capacity = capacity
        self.count = count
        self.values = np.zeros((2 * capacity, count))
        self.flat = self.values.reshape(-1)
        self.columns = np.arange(count)
        self.set_delays(0, np.zeros(count))

    def push(self, sample: int, x_a: FloatArray) -> None:
        """Store the measured x_a [m] of ``sample`` (the samples in order)."""
        if not np.isfinite(x_a).all():
            bad = np.flatnonzero(~np.isfinite(x_a))
            msg = f'x_a of sample {sample} must be finite (not in scenarios {bad.tolist()})'
            raise ValueError(msg)
        row = sample % self.capacity
        self.values[row] = x_a
        self.values[row + self.capacity] = x_a

    def set_delays(self, whole: int | NDArray[np.int64], alpha: FloatArray) -> None:
        """Set the delays d = n + alpha [samples]: ``whole`` n (an int, or (S,)), alpha (S,)."""
        largest = int(np.max(whole))
        if not (0 <= np.min(whole) and largest <= self.capacity - 2):
            msg = (f'delays of {largest} whole samples need a buffer of {largest + 2} '
                   f'samples (it keeps {self.capacity})')
            raise ValueError(msg)
        self.alpha = alpha
        self.keep = 1.0 - alpha
        self.common = isinstance(whole, (int, np.integer))
        if self.common:
            self.shift = self.capacity - int(whole)
        else:  # flat index of row (C - n) per loop; the sample's row r is added
            self.offsets = (self.capacity - whole) * self.count + self.columns

    def delayed(self, sample: int) -> FloatArray:
        """x_a(t_sample - tau) of every loop [m], for the newest pushed ``sample``."""
        row = sample % self.capacity
        if self.common:
            newer = self.values[row + self.shift]
            older = self.values[row + self.shift - 1]
        else:
            index = self.offsets + row * self.count
            newer = self.flat.take(index)
            older = self.flat.take(index - self.count)
        result: FloatArray = self.keep * newer + self.alpha * older
        return result


class _ExcitationHistory:
    """The newest samples of the excitation channel, for the supervisors that read it.

    Only a supervisor tracking the frequency from the excitation
    (``tracking.reference`` auto or excitation) is given it, as
    :func:`run_scenario` gives it; the others decide from x_p and x_a alone, so the
    loop keeps nothing for them. A ring of each reader's ``history_length`` samples.
    """

    def __init__(self, supervisors: Sequence[Supervisor]) -> None:
        self.readers = np.array([
            i for i, s in enumerate(supervisors)
            if s.config.tracking.mode is TrackingMode.TRACK
            and s.config.tracking.reference is not TrackingReference.X_A], dtype=np.int64)
        self.column = {int(i): j for j, i in enumerate(self.readers)}
        length = max((supervisors[i].history_length for i in self.column), default=1)
        self.length = length
        self.ring = np.zeros((length, self.readers.size))

    def push(self, sample: int, force: FloatArray) -> None:
        """Keep the excitation [N] of ``sample`` (all scenarios, shape (S,))."""
        if self.readers.size:
            self.ring[sample % self.length] = force[self.readers]

    def window(self, index: int, start: int, stop: int) -> FloatArray | None:
        """Return samples ``start .. stop - 1`` of scenario ``index`` (None: not a reader)."""
        column = self.column.get(index)
        if column is None:
            return None
        rows = np.arange(start, stop) % self.length
        window: FloatArray = self.ring[rows, column]
        return window


def run_batch_loop(scenarios: Sequence[Scenario], sink: SampleSink) -> None:
    """Run the plant, controller law and supervisors of S scenarios together, no ROS.

    The plant and the controller law advance all scenarios with a few array operations
    per sample; each scenario's supervisor is called only at its own events (a heap of
    the next event samples), with the same windows as :func:`run_scenario`. What is
    kept of the samples and decisions is the ``sink``'s business. All scenarios must
    share the sample rate, the duration and the plant's number of DOFs.
    """
    if not scenarios:
        msg = 'run_batch needs at least one scenario'
        raise ValueError(msg)
    plant = BatchSampledPlant([s.plant for s in scenarios])
    n = plant.n_samples
    fs = plant.sample_rate_hz
    supervisors = [Supervisor(s.supervisor) for s in scenarios]
    gain = np.array([s.controller.gain for s in scenarios], dtype=float)
    delay = np.array([s.controller.delay for s in scenarios], dtype=float)
    enabled = np.array([s.controller.enabled for s in scenarios], dtype=bool)
    max_force = np.array([s.controller.max_force for s in scenarios], dtype=float)
    max_delays = [s.controller.max_delay for s in scenarios]
    capacity = max(2, max(math.floor(s.controller.max_delay * fs) + 2 for s in scenarios))
    line = _DelayLine(capacity, len(scenarios))
    events = [(s.next_event_sample, i) for i, s in enumerate(supervisors)
              if s.next_event_sample >= 0]
    heapq.heapify(events)
    next_due = events[0][0] if events else -1
    sink.start(supervisors, n, fs)
    excitation = _ExcitationHistory(supervisors)

    def split() -> tuple[int | np.ndarray, np.ndarray, np.ndarray]:
        """Split the delays into whole samples and fractions; say where u is not zero."""
        whole, alpha = split_delay(delay * fs)
        common = int(whole[0]) if whole.min() == whole.max() else whole
        return common, alpha, enabled & (gain != 0.0)  # as DelayedFeedbackController

    whole, alpha, active = split()
    line.set_delays(whole, alpha)
    limited = bool(max_force.any())
    for k in range(n):
        sample = plant.read()
        sink.record(k, sample.x_p, sample.x_a)
        excitation.push(k, sample.excitation)
        line.push(k, sample.x_a)
        u = delayed_feedback(gain, line.delayed(k))
        if limited:
            u, _ = saturate(u, max_force)
        u = np.where(active, u, 0.0)
        if k == next_due:  # their new pairs apply from k + 1
            changed = False
            while events and events[0][0] == k:
                i = heapq.heappop(events)[1]
                sup = supervisors[i]
                start = max(0, k + 1 - sup.history_length)
                x_p, x_a = sink.window(i, start, k + 1)
                decision = sup.on_event(k, x_p, x_a, excitation.window(i, start, k + 1))
                if decision.pair_changed:
                    try:  # each scenario's own controller limits, as run_scenario
                        check_pair(decision.gain, decision.delay, max_delays[i])
                    except InvalidPairError as err:
                        decision = sup.refuse(decision, str(err))
                if decision.pair_changed:
                    gain[i], delay[i] = decision.gain, decision.delay
                    enabled[i] = decision.enabled
                    changed = True
                sink.decided(i, decision)
                if decision.next_event_sample > k:
                    heapq.heappush(events, (decision.next_event_sample, i))
            if changed:
                whole, alpha, active = split()
                line.set_delays(whole, alpha)
            next_due = events[0][0] if events else -1
        plant.write(u)
    sink.finish(n)


def run_batch(scenarios: Sequence[Scenario], block: int = 256) -> BatchRecord:
    """Run many scenarios at once, vectorised over scenarios, keeping every sample.

    See :func:`run_batch_loop`; this is that loop with a :class:`FullRecordSink`.
    :func:`dr_adaptation.streaming.run_batch_statistics` is the same loop keeping only
    what a robustness study needs, in memory that does not grow with the duration.

    Parameters
    ----------
    scenarios : sequence of Scenario
        The scenarios (S of them).
    block : int
        Samples gathered time-major before they are stored per scenario (speed only:
        writing one sample of S scenarios into (S, n) arrays touches S pages).
    """
    sink = FullRecordSink(block)
    run_batch_loop(scenarios, sink)
    return BatchRecord(scenarios[0].plant.sample_rate_hz, sink.x_p, sink.x_a, sink.decisions)
