"""The batch runner in bounded memory: a ring buffer and running statistics per scenario.

:func:`run_batch_statistics` is :func:`dr_adaptation.runner.run_batch_loop`, the loop
of :func:`~dr_adaptation.runner.run_batch`, with a :class:`StatisticsSink`: instead of
(S, n) arrays of x_p and x_a it keeps, per scenario, the newest samples a supervisor
event needs (a ring buffer of the longest ``history_length``, at least the passive
window and the final window) and these statistics of x_p:

* the passive peak: max |x_p| over the last ``passive_window`` seconds before the
  first pair change, the DR switch-on (the samples up to that event; the DR acts
  from the next one) or a safety stop that keeps it off,
* the peak |x_p| of every pair-change segment (segment 0 from the start to the first
  pair change, segment j from pair change j on; a pair applies from the sample after
  its decision),
* the peak ratio: max over the pair changes j of
  peak(segment j) / max(passive peak, peak(segment j - 1)), up to a safety stop (the
  segment after the stop, the DR off, is the passive structure ringing down from
  where the stop caught the loop: the stop cannot be late after it happened),
* the RMS of x_p over the final window of the run (N_c nominal periods, the
  supervisor's data window),
* the decisions (all of them, or all but the plain monitoring ones).

Memory: O(S (ring + block)), independent of the duration.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .correction import rms
from .runner import SampleSink, run_batch_loop
from .scenario import Scenario
from .supervisor import Decision, EventKind, State, Supervisor

FloatArray = NDArray[np.float64]


class CaseStatistics(NamedTuple):
    """What the streaming runner keeps of one scenario's run."""

    passive_peak: float  #: max |x_p| in the passive window before the DR switch-on [m]
    segment_peaks: list[float]  #: max |x_p| of each pair-change segment [m]
    change_samples: list[int]  #: first sample of segments 1, 2, ... (a pair in force)
    #: max_j peak_j / max(passive peak, peak_{j-1}) over the changes before any safety
    #: stop; NaN if no pair was ever in force (no change, or a stop at the switch-on)
    peak_ratio: float
    final_rms: float  #: RMS(x_p) over the last data window (N_c nominal periods) [m]
    final_window: int  #: samples of that window
    decisions: list[Decision]  #: the kept decisions, in order
    monitor_events: int  #: plain monitoring decisions (kept or not)
    last_decision: Decision | None  #: the last decision of the run (kept or not)


def peak_ratio(passive_peak: float, segment_peaks: Sequence[float]) -> float:
    """max_j peak_j / max(passive peak, peak_{j-1}) over the pair changes j >= 1.

    NaN without a pair change (a single segment).
    """
    ratios = []
    for before, after in zip(segment_peaks, segment_peaks[1:], strict=False):
        reference = max(passive_peak, before) if math.isfinite(passive_peak) else before
        ratios.append(after / reference if reference > 0 else math.inf)
    return max(ratios) if ratios else math.nan


class StatisticsSink(SampleSink):
    """Keeps a ring buffer of the newest samples and the running statistics.

    Parameters
    ----------
    passive_window : float
        Seconds before the DR switch-on over which the passive peak is taken.
    monitor_decisions : bool
        Keep the plain monitoring decisions too (every data window; default: only the
        switch-on, the corrections and the decisions that changed the pair).
    block : int
        Samples gathered time-major before they enter the ring (speed only).
    """

    def __init__(self, passive_window: float = 1.0, monitor_decisions: bool = False,
                 block: int = 512) -> None:
        super().__init__(block)
        if not passive_window > 0:
            msg = f'passive_window must be > 0 s (got {passive_window})'
            raise ValueError(msg)
        self.passive_window = float(passive_window)
        self.monitor_decisions = bool(monitor_decisions)

    def start(self, supervisors: Sequence[Supervisor], n_samples: int,
              sample_rate_hz: float) -> None:
        super().start(supervisors, n_samples, sample_rate_hz)
        count = len(supervisors)
        self.passive_samples = max(1, round(self.passive_window * sample_rate_hz))
        # The final window: N_c periods at the supervisor's f^ (its data window).
        self.final_windows = [
            max(1, round(s.config.correction.cycles_per_window * sample_rate_hz
                         / s.frequency_hz)) if s.frequency_hz > 0 else s.history_length
            for s in supervisors]
        keep = max(self.passive_samples, *self.final_windows,
                   *(s.history_length for s in supervisors))
        self.keep = keep
        self.ring_p = np.zeros((count, keep + max(keep, self.block)))
        self.ring_a = np.zeros_like(self.ring_p)
        self.filled = 0  #: ring columns in use: samples first - filled .. first - 1
        #: Peak |x_p| of the current segment over the samples before ``counted``.
        self.peak = np.zeros(count)
        self.counted = np.zeros(count, dtype=np.int64)  #: first sample not in ``peak``
        self.passive_peaks = np.full(count, math.nan)
        self.segment_peaks: list[list[float]] = [[] for _ in range(count)]
        #: Segments counted by the peak ratio (those before a safety stop), per scenario.
        self.judged_segments: list[int | None] = [None] * count
        self.change_samples: list[list[int]] = [[] for _ in range(count)]
        self.decisions: list[list[Decision]] = [[] for _ in range(count)]
        self.last_decisions: list[Decision | None] = [None] * count
        self.monitor_events = np.zeros(count, dtype=np.int64)
        self.final_rms = np.full(count, math.nan)

    def store(self, x_p: FloatArray, x_a: FloatArray) -> None:
        rows = x_p.shape[0]
        block_peak = np.abs(x_p).max(axis=0)
        # Scenarios whose segment began inside this block: only its samples count.
        for index in np.flatnonzero(self.counted > self.first).tolist():
            begin = int(self.counted[index]) - self.first
            block_peak[index] = np.abs(x_p[begin:, index]).max() if begin < rows else 0.0
        np.maximum(self.peak, block_peak, out=self.peak)
        self.counted[:] = self.first + rows
        width = self.ring_p.shape[1]
        if self.filled + rows > width:  # shift the newest ``keep`` samples to the front
            kept = min(self.filled, self.keep)
            self.ring_p[:, :kept] = self.ring_p[:, self.filled - kept:self.filled]
            self.ring_a[:, :kept] = self.ring_a[:, self.filled - kept:self.filled]
            self.filled = kept
        self.ring_p[:, self.filled:self.filled + rows] = x_p.T
        self.ring_a[:, self.filled:self.filled + rows] = x_a.T
        self.filled += rows

    def stored(self, index: int, start: int) -> tuple[FloatArray, FloatArray]:
        begin = self.filled - (self.first - start)
        if begin < 0:
            msg = (f'sample {start} is no longer in the ring buffer of {self.keep} samples '
                   f'(stored up to {self.first - 1})')
            raise IndexError(msg)
        return self.ring_p[index, begin:self.filled], self.ring_a[index, begin:self.filled]

    def _segment_peak(self, index: int, upto: int) -> float:
        """Peak |x_p| of scenario ``index``'s current segment, samples before ``upto``."""
        begin = int(self.counted[index]) - self.first
        peak = float(self.peak[index])
        if upto - self.first > begin:
            part = self.pending_p[begin:upto - self.first, index]
            peak = max(peak, float(np.abs(part).max()))
        return peak

    def decided(self, index: int, decision: Decision) -> None:
        self.last_decisions[index] = decision
        monitor = decision.kind is EventKind.MONITOR and not decision.pair_changed
        if monitor:
            self.monitor_events[index] += 1
        if self.monitor_decisions or not monitor:
            self.decisions[index].append(decision)
        if not decision.pair_changed:
            return
        upto = decision.sample + 1  # the new pair applies from here
        if math.isnan(self.passive_peaks[index]):  # the switch-on (or a stop before it)
            start = max(0, upto - self.passive_samples)
            x_p, _ = self.window(index, start, upto)
            self.passive_peaks[index] = float(np.abs(x_p).max())
        self.segment_peaks[index].append(self._segment_peak(index, upto))
        self.change_samples[index].append(upto)
        if decision.state is State.SAFETY_STOP and self.judged_segments[index] is None:
            self.judged_segments[index] = len(self.segment_peaks[index])
        self.peak[index] = 0.0
        self.counted[index] = upto

    def finish(self, n_samples: int) -> None:
        super().finish(n_samples)
        for index, length in enumerate(self.final_windows):
            self.segment_peaks[index].append(float(self.peak[index]))
            x_p, _ = self.stored(index, max(0, n_samples - length))
            self.final_rms[index] = rms(x_p)

    def statistics(self) -> list[CaseStatistics]:
        """Return the statistics of every scenario (after the run)."""
        return [
            CaseStatistics(float(self.passive_peaks[i]), self.segment_peaks[i],
                           self.change_samples[i],
                           peak_ratio(float(self.passive_peaks[i]),
                                      self.segment_peaks[i][:self.judged_segments[i]]),
                           float(self.final_rms[i]), self.final_windows[i], self.decisions[i],
                           int(self.monitor_events[i]), self.last_decisions[i])
            for i in range(len(self.decisions))]


def run_batch_statistics(scenarios: Sequence[Scenario], passive_window: float = 1.0,
                         monitor_decisions: bool = False,
                         block: int = 512) -> list[CaseStatistics]:
    """Run many scenarios at once, keeping only their statistics (bounded memory).

    The same loop as :func:`dr_adaptation.runner.run_batch` (so the same decisions),
    with a :class:`StatisticsSink`. All scenarios must share the sample rate, the
    duration and the plant's number of DOFs.

    Parameters
    ----------
    scenarios : sequence of Scenario
        The scenarios (S of them).
    passive_window : float
        Seconds before the DR switch-on over which the passive peak is taken.
    monitor_decisions : bool
        Keep the plain monitoring decisions too.
    block : int
        Samples gathered time-major before they enter the ring buffer (speed only).

    Returns
    -------
    list of CaseStatistics
        One per scenario, in order.
    """
    sink = StatisticsSink(passive_window, monitor_decisions, block)
    run_batch_loop(scenarios, sink)
    return sink.statistics()
