"""The free response of the loop after a pair change, separated from the forced one.

After any change of the pair, x_p is the forced steady state at the excitation
frequency plus the free response of the coupled system, a sum of terms c_i e^{s_i t}
over the roots s_i of (5) with the pair the actuator realises. The free part decays at
least as fast as e^{sigma t} when the realised pair is stable (sigma < 0, the spectral
abscissa) and grows as e^{sigma t} when it is not, whatever the raw RMS does meanwhile
(a decaying free mode beating with the forced response makes the RMS dip and recover).

:class:`FreeResponseMonitor` splits x_p into blocks of one nominal period 1/f^ and fits
each block by least squares with an offset, the harmonic at f^ and the harmonic at f^
times the time from the block's centre::

    x(t) ~ a + (b_1 + b_2 t) cos(w^ t) + (b_3 + b_4 t) sin(w^ t)         (|t| <= T/2)

The last two terms absorb a small error of f^ (to first order in (w - w^) T) and a slow
change of the forced amplitude, so what is left, the block's residual RMS e, is the
free response away from the excitation frequency (plus noise and a residual of second
order in the frequency error). A free part that grows exponentially is one whose ln e
rises linearly in time: :meth:`FreeResponseMonitor.assess` fits ln e against time over
trailing spans of blocks and calls it growing when the slope is positive by more than
three standard errors and the fitted growth over the span reaches a factor. Only a free
part that matters is judged: e above ``floor`` times the reference peak (a free part of
1e-5 of the response beating at the level of round-off is no divergence).

A free mode close to the excitation frequency is absorbed by the fit; when it grows,
the whole response grows with it, so the block peaks are watched as well: a block peak
above the reference that grows significantly over the last few blocks, at a rate that
would carry it above ``max_amplification`` times the reference by the next decision,
is a divergence too.

The reference is the larger of the passive peak (before the DR was switched on) and the
peak of the segment before the pair change, as in the study's criterion.
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
#: A slope counts as positive when it is this many standard errors above zero.
SIGNIFICANCE = 3.0
#: Blocks of the amplitude test (the newest ones).
AMPLITUDE_BLOCKS = 3
#: At most this many blocks are kept per segment (the longest fitted span).
MAX_BLOCKS = 512
#: set_frequency rebuilds the blocks' basis when f^ moved by more than this fraction.
RETUNE_FRACTION = 1e-3


class FreeResponseAssessment(NamedTuple):
    """What the monitor concluded at one decision."""

    level: float  #: e of the newest block: residual RMS after the forced fit [m]
    #: fitted d(ln e)/dt [1/s] over the shortest span that shows growth, else over the
    #: shortest span; NaN if too few blocks or the free part is below the floor
    growth_rate: float
    growing: bool  #: significant growth over some span (a correction must wait)
    diverging: bool  #: growing by the factor, or the peak heading above the bound
    reason: str  #: why ``diverging`` (empty if not)


def block_basis(length: int, sample_rate_hz: float, frequency_hz: float) -> FloatArray:
    """Return the regressors of one block of ``length`` samples, shape (length, 5).

    Columns: 1, cos(w^ t), sin(w^ t), t cos(w^ t), t sin(w^ t), with t [s] measured from
    the block's centre.
    """
    omega = 2.0 * math.pi * frequency_hz
    t = (np.arange(length) - 0.5 * (length - 1)) / sample_rate_hz
    cos, sin = np.cos(omega * t), np.sin(omega * t)
    return np.column_stack([np.ones(length), cos, sin, t * cos, t * sin])


def orthonormal_basis(basis: FloatArray) -> FloatArray:
    """Orthonormal columns spanning the regressors ``basis`` (L, p)."""
    q, _ = np.linalg.qr(basis)
    return np.asarray(q, dtype=float)


def block_fit_residuals(blocks: FloatArray, orthonormal: FloatArray) -> FloatArray:
    """Return what the least-squares fit leaves of each row of ``blocks`` (B, L), per sample."""
    # x less its projection (not |x|^2 - |Q^T x|^2, which loses sqrt(eps) of x)
    residual: FloatArray = blocks - (blocks @ orthonormal) @ orthonormal.T
    return residual


def block_residuals(blocks: FloatArray, orthonormal: FloatArray) -> FloatArray:
    """Residual RMS of each row of ``blocks`` (shape (B, L)) after the least-squares fit.

    Parameters
    ----------
    blocks : ndarray
        B blocks of L consecutive samples [m].
    orthonormal : ndarray
        (L, p) orthonormal columns spanning the regressors (:func:`orthonormal_basis`
        of :func:`block_basis`).
    """
    residual = block_fit_residuals(blocks, orthonormal)
    energy = np.einsum('ij,ij->i', residual, residual)
    return np.asarray(np.sqrt(energy / blocks.shape[1]), dtype=float)


def free_part(x_p: FloatArray, sample_rate_hz: float, frequency_hz: float) -> float:
    """RMS of the free part of a window of x_p over RMS(x_p), sensor noise removed.

    The window is cut into whole blocks of one period 1/f^ (the newest samples), each
    fitted with :func:`block_basis` as the monitor does; what the fit leaves is the
    free response plus noise. A free response of the structure is smooth at the sample
    rate (its sample-to-sample differences are 2 sin(pi f / f_s) of it), white noise is
    not (its differences have twice its variance), so the noise variance is taken as
    half the mean squared difference of the residual and removed from its mean square.

    Returns
    -------
    float
        sqrt(max(mean(e^2) - mean(diff(e)^2) / 2, 0)) / RMS(x_p); 0 for a zero window,
        NaN for a window shorter than one block.
    """
    block = max(4, round(sample_rate_hz / frequency_hz))
    count = x_p.size // block
    if count < 1:
        return math.nan
    blocks = np.asarray(x_p[x_p.size - count * block:], dtype=float).reshape(count, block)
    scale = math.sqrt(float(np.mean(blocks * blocks)))
    if scale == 0:
        return 0.0
    left = block_fit_residuals(blocks, orthonormal_basis(block_basis(block, sample_rate_hz,
                                                                      frequency_hz)))
    noise = 0.5 * float(np.mean(np.diff(left, axis=1) ** 2))
    return math.sqrt(max(float(np.mean(left * left)) - noise, 0.0)) / scale


def log_slope(t: FloatArray, y: FloatArray) -> tuple[float, float]:
    """Least-squares slope of y against t and its standard error (inf for 2 points)."""
    n = t.size
    tc = t - t.mean()
    sxx = float(tc @ tc)
    slope = float(tc @ (y - y.mean())) / sxx
    if n <= 2:
        return slope, math.inf
    residual = y - y.mean() - slope * tc
    return slope, math.sqrt(float(residual @ residual) / (n - 2) / sxx)


class FreeResponseMonitor:
    """Blocks of one period since the last pair change, and the divergence test on them.

    Parameters
    ----------
    sample_rate_hz, frequency_hz : float
        f_s and f^ [Hz]; one block is round(f_s / f^) samples.
    growth_factor : float
        The fitted growth of the free part over a span that makes it a divergence.
    min_periods : int
        The shortest span of blocks the growth is fitted over.
    floor : float
        The free part is judged only above ``floor`` times the reference peak.
    max_amplification : float
        The block peak must not be heading above this times the reference peak.
    """

    def __init__(self, sample_rate_hz: float, frequency_hz: float, *, growth_factor: float,
                 min_periods: int, floor: float, max_amplification: float) -> None:
        self.sample_rate_hz = sample_rate_hz
        self.frequency_hz = frequency_hz  #: f^ the blocks are fitted at [Hz]
        self.block = max(4, round(sample_rate_hz / frequency_hz))
        self._basis = orthonormal_basis(block_basis(self.block, sample_rate_hz, frequency_hz))
        self.growth_factor = growth_factor
        self.min_periods = min_periods
        self.floor = floor
        self.max_amplification = max_amplification
        self.reference = 0.0  #: the larger of the passive peak and the previous segment's
        self._passive_peak = 0.0
        self._segment_peak = 0.0
        self._next_block: int | None = None  #: first sample of the next block to fit
        self._first_block = -1  #: first sample of the segment's first block
        #: End times [s] and ln e of the blocks after the first (the switch's own block
        #: carries the step of the pair), and of every block's ln peak.
        self._level_times: deque[float] = deque(maxlen=MAX_BLOCKS)
        self._log_level: deque[float] = deque(maxlen=MAX_BLOCKS)
        self._peak_times: deque[float] = deque(maxlen=AMPLITUDE_BLOCKS)
        self._log_peak: deque[float] = deque(maxlen=AMPLITUDE_BLOCKS)
        self._level = math.nan

    def set_frequency(self, frequency_hz: float) -> None:
        """Fit the next blocks at ``frequency_hz`` (tracking), keeping the segment.

        The blocks' basis is rebuilt only when f^ moved by more than
        ``RETUNE_FRACTION`` of itself since it was built: the fit's first-order terms
        absorb a smaller error (its residual is of second order in it).
        """
        if abs(frequency_hz - self.frequency_hz) <= RETUNE_FRACTION * self.frequency_hz:
            return
        self.frequency_hz = frequency_hz
        self.block = max(4, round(self.sample_rate_hz / frequency_hz))
        self._basis = orthonormal_basis(block_basis(self.block, self.sample_rate_hz,
                                                    frequency_hz))

    @property
    def history_needed(self) -> int:
        """Samples an update may reach back beyond the gap since the last one."""
        return 2 * self.block

    def set_passive_peak(self, peak: float) -> None:
        """Set the peak |x_p| of the passive structure [m], a floor for every reference."""
        self._passive_peak = peak

    def start_segment(self, first_sample: int) -> None:
        """Start a segment: a new pair applies from ``first_sample``.

        The reference becomes the larger of the passive peak and the peak of the segment
        that ends here. The first block's peak counts, its residual does not (the block
        holds the step from one pair to the other).
        """
        self.reference = max(self._passive_peak, self._segment_peak)
        self._segment_peak = 0.0
        self._next_block = self._first_block = first_sample
        self._level_times.clear()
        self._log_level.clear()
        self._peak_times.clear()
        self._log_peak.clear()
        self._level = math.nan

    def update(self, sample: int, x_p: FloatArray) -> None:
        """Fit the whole blocks that ended by ``sample``; ``x_p`` ends at ``sample``."""
        if self._next_block is None:
            return
        start = self._next_block
        count = (sample + 1 - start) // self.block
        if count <= 0:
            return
        offset = x_p.size - (sample + 1 - start)
        if offset < 0:  # older than the history: skip what was not seen
            skipped = -offset // self.block + (1 if -offset % self.block else 0)
            start += skipped * self.block
            count -= skipped
            offset += skipped * self.block
            if count <= 0:
                self._next_block = start
                return
        blocks = x_p[offset:offset + count * self.block].reshape(count, self.block)
        levels = block_residuals(blocks, self._basis)
        peaks = np.abs(blocks).max(axis=1)
        tiny = 1e-300
        ends = ((start - 1 + self.block * np.arange(1, count + 1)) / self.sample_rate_hz)
        self._peak_times.extend(ends.tolist())
        self._log_peak.extend(np.log(np.maximum(peaks, tiny)).tolist())
        # The switch's own block carries the step of the pair: its residual is not kept.
        first = 1 if start == self._first_block else 0
        if count > first:
            self._level_times.extend(ends[first:].tolist())
            self._log_level.extend(np.log(np.maximum(levels[first:], tiny)).tolist())
            self._level = float(levels[-1])
        self._segment_peak = max(self._segment_peak, float(peaks.max()))
        self._next_block = start + count * self.block

    def assess(self, seconds_to_next: float) -> FreeResponseAssessment:
        """Judge the blocks so far; ``seconds_to_next`` is the time to the next decision."""
        reference = self.reference
        if not reference > 0:
            return FreeResponseAssessment(self._level, math.nan, False, False, '')
        n = len(self._level_times)
        rate = math.nan
        growing = False
        if n >= self.min_periods and self._level > self.floor * reference:
            t = np.fromiter(self._level_times, float, n)
            level = np.fromiter(self._log_level, float, n)
            span = self.min_periods
            while True:
                m = min(span, n)
                slope, error = log_slope(t[-m:], level[-m:])
                significant = slope > 0 and slope > SIGNIFICANCE * error
                if m == self.min_periods:
                    rate = slope
                if significant and not growing:  # the shortest span that shows growth
                    rate, growing = slope, True
                grown = math.exp(slope * (t[-1] - t[-m])) if significant else 1.0
                if grown >= self.growth_factor:
                    return FreeResponseAssessment(
                        self._level, rate, True, True,
                        f'free response grew {grown:.3g}x in {t[-1] - t[-m]:.3g} s '
                        f'({slope:.3g} 1/s; {self._level / reference:.3g} of the reference '
                        'peak)')
                if m == n:
                    break
                span *= 2
        if len(self._log_peak) == AMPLITUDE_BLOCKS:
            peaks = np.fromiter(self._log_peak, float, AMPLITUDE_BLOCKS)
            peak = math.exp(peaks[-1])
            if peak > reference:  # already above the level before the change
                slope, error = log_slope(np.fromiter(self._peak_times, float,
                                                     AMPLITUDE_BLOCKS), peaks)
                heading = peak * math.exp(
                    slope * (seconds_to_next + self.block / self.sample_rate_hz))
                bound = self.max_amplification * reference
                if slope > SIGNIFICANCE * error and slope > 0 and heading > bound:
                    return FreeResponseAssessment(
                        self._level, rate, True, True,
                        f'|x_p| {peak:.3g} m, above the reference peak {reference:.3g} m, '
                        f'growing at {slope:.3g} 1/s towards {heading:.3g} m by the next '
                        f'decision (> {self.max_amplification:g}x the reference)')
        return FreeResponseAssessment(self._level, rate, growing, False, '')
