"""The study's figures (matplotlib, Agg): convergence map, reduction, steps to 99 %.

* ``convergence_map.png``: the cases over the two inputs of ``convergence_map``; the
  colour of a stable case is its reduction after 3 steps (RMS after step 3 / nominal-DR
  RMS, log scale); marginal and unstable cases have their own markers, and a square
  around a case marks a safety stop.
* ``reduction_histogram.png``: log10 of the reduction after 3 steps, by label.
* ``steps_to_99.png``: the steps to a 99 % reduction (``never`` for the rest), stable
  cases.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .config import StudyConfig
from .labels import MARGINAL, STABLE, UNSTABLE


def _value(case: dict[str, Any], name: str) -> float:
    value = case.get(name)
    return math.nan if value is None else float(value)


def write_figures(out: Path, outcomes: Sequence[dict[str, Any]],
                  config: StudyConfig) -> list[Path]:
    """Write the three figures into ``out``; return their paths."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    x_name, y_name = config.convergence_map
    paths = []
    reduction = np.array([_value(c, 'reduction_after_3_steps') for c in outcomes])
    labels = np.array([c['label'] for c in outcomes])
    stopped = np.array([bool(c['safety_stop']) for c in outcomes])
    x = np.array([_value(c, x_name) for c in outcomes])
    y = np.array([_value(c, y_name) for c in outcomes])

    fig, ax = plt.subplots(figsize=(7.5, 5.5), layout='constrained')
    stable = labels == STABLE
    # The unstable and marginal cases first, small and faint: in this family they are
    # most of the cases and would hide the stable ones the colour is about.
    for label, marker, colour in ((UNSTABLE, '.', 'tab:red'), (MARGINAL, '.', 'tab:orange')):
        chosen = labels == label
        ax.scatter(x[chosen], y[chosen], s=3, marker=marker, c=colour, alpha=0.25,
                   linewidths=0, label=f'{label} ({int(chosen.sum())})')
    coloured = stable & np.isfinite(reduction) & (reduction > 0)
    if coloured.any():
        low = max(float(reduction[coloured].min()), 1e-8)
        high = max(float(reduction[coloured].max()), low * 10)
        points = ax.scatter(x[coloured], y[coloured], c=reduction[coloured], s=18,
                            cmap='viridis', norm=LogNorm(low, high),
                            edgecolors='black', linewidths=0.3,
                            label=f'stable ({int(stable.sum())})')
        fig.colorbar(points, ax=ax, label='stable: RMS after 3 steps / nominal-DR RMS')
    other = stable & ~coloured
    ax.scatter(x[other], y[other], s=18, facecolors='none', edgecolors='grey',
               label='stable, < 3 steps')
    stopped_stable = stopped & stable
    ax.scatter(x[stopped_stable], y[stopped_stable], s=70, marker='s', facecolors='none',
               edgecolors='black', linewidths=1.0,
               label=f'stable, safety stop ({int(stopped_stable.sum())})')
    ax.set_xlabel(x_name)
    ax.set_ylabel(y_name)
    ax.set_title(f'Convergence map, {len(outcomes)} cases')
    ax.legend(fontsize='small', loc='best')
    paths.append(out / 'convergence_map.png')
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4.5), layout='constrained')
    finite = np.isfinite(reduction) & (reduction > 0)
    if finite.any():
        logs = np.log10(reduction[finite])
        bins = np.linspace(float(logs.min()), float(logs.max()) + 1e-9, 40)
        for label in (STABLE, MARGINAL, UNSTABLE):
            chosen = logs[labels[finite] == label]
            if chosen.size:
                ax.hist(chosen, bins=bins.tolist(), alpha=0.6, label=f'{label} ({chosen.size})')
        ax.axvline(math.log10(config.criteria.converged_ratio), color='k', ls='--',
                   label=f'{config.criteria.converged_ratio:g}')
        ax.legend(fontsize='small')
    ax.set_xlabel('log10(RMS after 3 steps / nominal-DR RMS)')
    ax.set_ylabel('cases')
    ax.set_title('Reduction after 3 steps')
    paths.append(out / 'reduction_histogram.png')
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4.5), layout='constrained')
    stable = [c for c in outcomes if c['label'] == STABLE]
    most = max([config.schedule.steps, *(len(c['rms_after_step']) for c in stable)])
    counts = [sum(c['steps_to_99'] == n for c in stable) for n in range(1, most + 1)]
    never = sum(c['steps_to_99'] is None for c in stable)
    ax.bar([str(n) for n in range(1, most + 1)] + ['never'], [*counts, never],
           color=['tab:blue'] * most + ['tab:grey'])
    ax.set_xlabel(f'steps to {100 * (1 - config.criteria.converged_ratio):g} % reduction')
    ax.set_ylabel('stable cases')
    ax.set_title(f'Steps to {100 * (1 - config.criteria.converged_ratio):g} % reduction '
                 f'({len(stable)} stable cases)')
    paths.append(out / 'steps_to_99.png')
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths
