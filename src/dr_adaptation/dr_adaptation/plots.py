"""Figures of an experiment: the spectra (paper Fig. 3) and the time histories (Fig. 4).

Plain functions of arrays and decisions, so that the offline runner, the node graph
and the bag report draw the same figures. matplotlib with the Agg backend (no screen).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use('Agg')

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from dr_plant_sim.config import PlantSimConfig  # noqa: E402
from numpy.typing import ArrayLike  # noqa: E402

from .spectrum import coupled_spectrum, dr_subsystem_spectrum  # noqa: E402
from .supervisor import Decision  # noqa: E402


def sliding_rms(signal: ArrayLike, length: int) -> np.ndarray:
    """RMS over the last ``length`` samples at every sample (shorter at the start).

    Each window is summed on its own (a running sum of squares would lose the tiny
    late RMS values to cancellation against the large early ones).
    """
    x = np.asarray(signal, dtype=float)
    squares = x * x
    length = max(1, min(int(length), x.size))
    padded = np.concatenate([np.zeros(length - 1), squares])
    sums = np.lib.stride_tricks.sliding_window_view(padded, length).sum(axis=1)
    counts = np.minimum(np.arange(1, x.size + 1), length)
    rms: np.ndarray = np.sqrt(sums / counts)
    return rms


def plot_spectra(path: Path, plant: PlantSimConfig,
                 pairs: Sequence[tuple[str, float, float]], count: int = 12) -> Path:
    """Rightmost roots of (5) and (7) on the real plant for each labelled (g, tau)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    absorber = plant.absorber
    markers = {id(ax): iter(['o', 'x', '+', 's', '^', 'v'] * 4) for ax in axes}
    for label, gain, delay in pairs:
        coupled = coupled_spectrum(plant.primary, absorber, gain, delay, count)
        subsystem = dr_subsystem_spectrum(absorber.mass, absorber.total_stiffness,
                                          absorber.total_damping, gain, delay, count)
        for ax, spectrum in zip(axes, (coupled, subsystem), strict=True):
            roots = np.asarray(spectrum.roots)
            ax.plot(roots.real, roots.imag, next(markers[id(ax)]), mfc='none', label=label)
    for ax, title in zip(axes, ('coupled system (5)', 'DR subsystem (7)'), strict=True):
        ax.axvline(0.0, color='k', lw=0.8)
        ax.set_xlabel('Re s [1/s]')
        ax.set_ylabel('Im s [rad/s]')
        ax.set_title(f'Rightmost roots, {title}')
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_time_histories(path: Path, time: ArrayLike, x_p: ArrayLike, x_a: ArrayLike,
                        gain: ArrayLike, delay: ArrayLike, decisions: Sequence[Decision],
                        window_samples: int, title: str = '') -> Path:
    """x_p and x_a, RMS of x_p over the last cycles, k^ and c^, g and tau against time."""
    t = np.asarray(time, dtype=float)
    fig, axes = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    axes[0].plot(t, np.asarray(x_a) * 1e3, lw=0.5, label='x_a')
    axes[0].plot(t, np.asarray(x_p) * 1e3, lw=0.5, label='x_p')
    axes[0].set_ylabel('displacement [mm]')
    axes[0].legend(loc='upper right')
    level = sliding_rms(x_p, window_samples)
    axes[1].semilogy(t, np.maximum(level, 1e-16), lw=0.8)
    axes[1].set_ylabel('RMS(x_p), last 3 cycles [m]')
    steps = [d for d in decisions if d.kind.value == 'correction']
    events = [d for d in decisions if d.pair_changed]
    if events:
        times = [0.0] + [d.time for d in events] + [t[-1]]
        k_hat = [events[0].k_hat] + [d.k_hat for d in events] + [events[-1].k_hat]
        c_hat = [events[0].c_hat] + [d.c_hat for d in events] + [events[-1].c_hat]
        axes[2].step(times, k_hat, where='post', color='C0', label='k^ [N/m]')
        twin = axes[2].twinx()
        twin.step(times, c_hat, where='post', color='C1', label='c^ [N s/m]')
        twin.set_ylabel('c^ [N s/m]', color='C1')
    axes[2].set_ylabel('k^ [N/m]', color='C0')
    axes[3].plot(t, gain, color='C0', lw=1)
    axes[3].set_ylabel('g [N/m]', color='C0')
    twin = axes[3].twinx()
    twin.plot(t, np.asarray(delay) * 1e3, color='C1', lw=1)
    twin.set_ylabel('tau [ms]', color='C1')
    axes[3].set_xlabel('time [s]')
    for ax in axes:
        for d in steps:
            ax.axvline(d.time, color='0.6', lw=0.6, ls=':')
        ax.grid(True, alpha=0.3)
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
