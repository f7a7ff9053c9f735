"""Figures of recorded runs: overlays of several runs and the adaptation history.

Complements :mod:`dr_adaptation.plots` (which draws one run, as dr-simulate does) for
``dr-report``: :func:`plot_overlay` puts x_p, x_a and the sliding RMS of several runs on
one set of axes, :func:`plot_adaptation` the decisions (k^, c^, g, tau, dk, dc and the
state) of one or more runs against time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import matplotlib

matplotlib.use('Agg')

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from .plots import sliding_rms  # noqa: E402
from .supervisor import Decision, State  # noqa: E402


class PlotRun(NamedTuple):
    """One run as the figures need it."""

    label: str
    time: NDArray[np.float64]  #: [s]
    x_p: NDArray[np.float64]  #: [m]
    x_a: NDArray[np.float64]  #: [m]
    decisions: Sequence[Decision]
    window_samples: int  #: RMS window (3 excitation cycles) [samples]
    #: The true excitation frequency at each sample [Hz], when the scenario is known.
    excitation_hz: NDArray[np.float64] | None = None


def plot_overlay(path: Path, runs: Sequence[PlotRun]) -> Path:
    """x_p, x_a and RMS(x_p) over the last 3 cycles of each run, overlaid."""
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    for index, run in enumerate(runs):
        color = f'C{index}'
        axes[0].plot(run.time, run.x_p * 1e3, lw=0.5, color=color, label=run.label)
        axes[1].plot(run.time, run.x_a * 1e3, lw=0.5, color=color, label=run.label)
        level = sliding_rms(run.x_p, run.window_samples)
        axes[2].semilogy(run.time, np.maximum(level, 1e-16), lw=0.8, color=color,
                         label=run.label)
    axes[0].set_ylabel('x_p [mm]')
    axes[1].set_ylabel('x_a [mm]')
    axes[2].set_ylabel('RMS(x_p), last 3 cycles [m]')
    axes[2].set_xlabel('time [s]')
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper right', fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _steps(decisions: Sequence[Decision], end: float, name: str) -> tuple[list[float],
                                                                          list[float]]:
    """Return the value of a decision field in force over time (a step function)."""
    if not decisions:
        return [], []
    times = [0.0] + [d.time for d in decisions] + [end]
    values = [float(getattr(decisions[0], name))] + [float(getattr(d, name))
                                                     for d in decisions]
    values.append(values[-1])
    return times, values


def plot_adaptation(path: Path, runs: Sequence[PlotRun]) -> Path:
    """k^ and c^, g and tau, dk and dc of each correction, f^, and the state, against time.

    The frequency panel shows f^ of every decision (with +/- its standard error when
    it was tracked) and, when known, the true excitation frequency.
    """
    fig, axes = plt.subplots(7, 1, figsize=(10, 16), sharex=True)
    labels = [('k_hat', 'k^ [N/m]', 1.0), ('c_hat', 'c^ [N s/m]', 1.0),
              ('gain', 'g [N/m]', 1.0), ('delay', 'tau [ms]', 1e3)]
    twin = axes[4].twinx()
    for index, run in enumerate(runs):
        color = f'C{index}'
        end = float(run.time[-1]) if run.time.size else 0.0
        for ax, (name, _, scale) in zip(axes[:4], labels, strict=True):
            times, values = _steps(run.decisions, end, name)
            ax.step(times, np.asarray(values) * scale, where='post', color=color,
                    label=run.label)
        steps = [d for d in run.decisions if math.isfinite(d.dk) and math.isfinite(d.dc)]
        axes[4].plot([d.time for d in steps], [d.dk for d in steps], 'o', color=color,
                     mfc='none', label=f'{run.label}: dk [N/m]')
        twin.plot([d.time for d in steps], [d.dc for d in steps], 'x', color=color,
                  label=f'{run.label}: dc [N s/m]')
        estimated = [d for d in run.decisions if math.isfinite(d.frequency_hz)]
        frequency = np.array([d.frequency_hz for d in estimated])
        error = np.array([d.frequency_std_hz for d in estimated])
        at = [d.time for d in estimated]
        axes[5].plot(at, frequency, '.', ms=2, color=color, label=f'{run.label}: f^')
        if np.any(np.isfinite(error)):
            axes[5].fill_between(at, frequency - error, frequency + error, color=color,
                                 alpha=0.3, lw=0)
        if run.excitation_hz is not None and run.time.size:
            axes[5].plot(run.time, run.excitation_hz, '-', lw=0.8, color=color, alpha=0.6,
                         label=f'{run.label}: true f')
        times, values = _steps(run.decisions, end, 'state')
        axes[6].step(times, values, where='post', color=color, label=run.label)
    for ax, (_, label, _) in zip(axes[:4], labels, strict=True):
        ax.set_ylabel(label)
    axes[4].set_ylabel('dk [N/m] (o)')
    twin.set_ylabel('dc [N s/m] (x)')
    axes[5].set_ylabel('f^ [Hz]')
    axes[6].set_yticks([s.value for s in State], [s.name.lower() for s in State], fontsize=7)
    axes[6].set_ylabel('state')
    axes[6].set_xlabel('time [s]')
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper right', fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
