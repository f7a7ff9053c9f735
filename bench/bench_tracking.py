"""The tracking limit: both schemes on the same drifting and stepping runs (issue 13).

For the default plant (config/paper_sim_drift.yaml: the paper's scenario, the nominal DR
on at 5 s, corrections from 15 s every 5 s), each run is made twice on the same samples,
with ``adaptation_supervisor.tracking.mode`` off (the paper's scheme, the baseline) and
track:

(a) **Drift rates** 0.001 to 0.2 Hz/s: the excitation ramps from 7.5 Hz at 30 s (after
    the paper's three steps) to the end of the run at 50 s. Printed: RMS(x_p) over the
    last 10 s (``rms.tail``) as a percentage of the passive RMS (``rms.passive``), and
    the reduction 1 - tail / passive. Targets: <= 1 % at 0.05 Hz/s, <= 0.3 % at 0.01.
(b) **Steps** of +0.5 to +5 % at 30 s (in 1 ms), run to 60 s. Printed: the RMS from 10 s
    after the step on (target <= 1 % of the passive RMS at +2 %) and the recovery time:
    the first time after the step from which the 1 s sliding RMS(x_p) stays at or
    below 1 % of the passive RMS (inf: never within the run).
(c) **Speed**: the offline run time of the drifting run (0.05 Hz/s) against the
    constant-frequency run, per scheme, best of ``--repeats`` (target: no slower than
    2x).

The figure (``--figure``, default runs/bench_tracking.png) is the tracking limit curve:
the tail RMS against the drift rate, and the recovery time against the step, for both
schemes. Every figure is measured in this run; the baseline is the paper's scheme.

Usage::

    .venv/bin/python bench/bench_tracking.py [--quick] [--figure PATH] [--repeats N]
"""

from __future__ import annotations

import argparse
import math
import platform
import time
from pathlib import Path

import numpy as np
import scipy.optimize  # noqa: F401 -- before any timing: the core imports it on first use
from dr_adaptation.runner import run_scenario
from dr_adaptation.scenario import load_scenario
from dr_adaptation.spectrum import coupled_spectrum
from dr_adaptation.summary import experiment_summary
from dr_adaptation.tuning import tuned_pair

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'paper_sim_drift.yaml'
RATES = [0.001, 0.003, 0.01, 0.03, 0.05, 0.1, 0.2]
STEPS = [0.005, 0.01, 0.02, 0.03, 0.05]
MODES = ['off', 'track']
START = 30.0  # [s] the change starts after the paper's three steps


def _overrides(mode: str, times: list[float], frequencies: list[float],
               duration: float) -> list[str]:
    return [f'adaptation_supervisor.tracking.mode={mode}',
            f'plant_sim.excitation.frequency_profile.times={times}',
            f'plant_sim.excitation.frequency_profile.frequencies_hz={frequencies}',
            f'plant_sim.duration={duration}']


def _run(overrides: list[str]) -> tuple[dict, np.ndarray, float]:
    scenario = load_scenario(CONFIG, overrides)
    started = time.perf_counter()
    record = run_scenario(scenario)
    elapsed = time.perf_counter() - started
    summary = experiment_summary(scenario.plant, scenario.supervisor, record.x_p,
                                 record.decisions)
    return summary, np.asarray(record.x_p), elapsed


def _recovery(x_p: np.ndarray, fs: float, after: float, bound: float) -> float:
    """First time >= ``after`` from which the 1 s sliding RMS stays <= bound [s]."""
    window = int(fs)
    squares = np.concatenate([[0.0], np.cumsum(x_p * x_p)])
    level = np.sqrt((squares[window:] - squares[:-window]) / window)  # ends at k+window-1
    end_times = (np.arange(level.size) + window - 1) / fs
    above = np.flatnonzero((level > bound) & (end_times >= after))
    if above.size == 0:
        return after
    last = above[-1]
    return math.inf if last == level.size - 1 else float(end_times[last + 1])


def _desired_abscissa(frequency_hz: float) -> float:
    """Rightmost root of (5) on the real plant for the desired pair (8) at f [1/s]."""
    plant = load_scenario(CONFIG).plant
    absorber = plant.absorber
    pair = tuned_pair(absorber.mass, absorber.total_stiffness, absorber.total_damping,
                      frequency_hz)
    return float(coupled_spectrum(plant.primary, absorber, pair.gain,
                                  pair.delay + 0.5 / plant.sample_rate_hz,
                                  count=1).spectral_abscissa)


def drift(rates: list[float]) -> dict[str, list[float]]:
    print('\n(a) drift after convergence: ramp from 7.5 Hz at 30 s to the end at 50 s')
    print('  tail: RMS(x_p) over the last 10 s; passive: before the switch-on (7.5 Hz);')
    print('  passive tail: the same profile with the DR never on (the structure alone);')
    print('  sigma: the rightmost root of (5) on the real plant for the desired pair (8) at')
    print('  the end frequency, hold included: > 0 means no DR is stable there')
    print(f'{"rate [Hz/s]":>12} {"span [Hz]":>9} {"sigma [1/s]":>11} {"passive tail":>13} | '
          + ' | '.join(
        f'{m + ": tail/passive":>20}' for m in MODES))
    tails: dict[str, list[float]] = {m: [] for m in MODES}
    for rate in rates:
        end = 7.5 + rate * (50.0 - START)
        alone, _, _ = _run([*_overrides('off', [START, 50.0], [7.5, end], 50.0),
                            'adaptation_supervisor.schedule.dr_on_time=1000.0',
                            'adaptation_supervisor.schedule.correction_start_time=1000.0'])
        row = []
        passive = math.nan
        for mode in MODES:
            summary, _, _ = _run(_overrides(mode, [START, 50.0], [7.5, end], 50.0))
            passive = summary['rms']['passive']  # the same samples before the switch-on
            ratio = summary['rms']['tail'] / passive
            tails[mode].append(ratio)
            row.append(f'{100 * ratio:19.3f}%')
        structure = alone['rms']['tail'] / passive
        print(f'{rate:12.3f} {end - 7.5:9.3f} {_desired_abscissa(end):11.3f} '
              f'{100 * structure:12.1f}% | ' + ' | '.join(row))
    return tails


def steps(sizes: list[float]) -> dict[str, list[float]]:
    print('\n(b) steps at 30 s (in 1 ms), runs to 60 s')
    print(f'{"step":>6} | ' + ' | '.join(
        f'{m + ": RMS 10 s on / recovery":>30}' for m in MODES))
    recoveries: dict[str, list[float]] = {m: [] for m in MODES}
    for size in sizes:
        row = []
        for mode in MODES:
            summary, x_p, _ = _run(_overrides(mode, [START, START + 1e-3],
                                              [7.5, 7.5 * (1 + size)], 60.0))
            passive = summary['rms']['passive']
            fs = 1000.0
            late = x_p[int((START + 10.0) * fs):]
            after = math.sqrt(float(np.mean(late * late))) / passive
            recovery = _recovery(x_p, fs, START, 0.01 * passive) - START
            recoveries[mode].append(recovery)
            row.append(f'{100 * after:13.3f}% / {recovery:9.2f} s')
        print(f'{100 * size:5.1f}% | ' + ' | '.join(row))
    return recoveries


def speed(repeats: int) -> None:
    print(f'\n(c) offline run time, best of {repeats} (50 s at 1 kHz)')
    for mode in MODES:
        constant = drifting = math.inf
        for _ in range(repeats):
            constant = min(constant, _run(_overrides(mode, [], [], 50.0))[2])
            drifting = min(drifting, _run(_overrides(mode, [START, 50.0], [7.5, 8.5],
                                                     50.0))[2])
        print(f'{mode:>6}: constant {constant:6.2f} s, drifting (0.05 Hz/s) {drifting:6.2f} s,'
              f' ratio {drifting / constant:5.2f} (target <= 2)')


def figure(path: Path, rates: list[float], tails: dict[str, list[float]],
           sizes: list[float], recoveries: dict[str, list[float]]) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    for mode, marker in zip(MODES, ('s', 'o'), strict=True):
        label = "paper's scheme (tracking off)" if mode == 'off' else 'tracking'
        left.loglog(rates, [100 * v for v in tails[mode]], marker=marker, label=label)
        finite = [(100 * s, r) for s, r in zip(sizes, recoveries[mode], strict=True)
                  if math.isfinite(r)]
        if finite:
            right.plot(*zip(*finite, strict=True), marker=marker, label=label)
    left.axhline(1.0, color='k', lw=0.6, ls='--')
    left.set_xlabel('drift rate [Hz/s]')
    left.set_ylabel('RMS(x_p), last 10 s [% of passive]')
    left.set_title('tracking limit: ramp from 30 s to 50 s')
    right.set_xlabel('frequency step [%]')
    right.set_ylabel('recovery to 1 % of passive [s]')
    right.set_title('recovery after a step (missing: never)')
    for ax in (left, right):
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f'\nwrote {path}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='three rates, two steps')
    parser.add_argument('--figure', type=Path, default=Path('runs/bench_tracking.png'))
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args()
    print(f'bench_tracking: {platform.node()}, Python {platform.python_version()}')
    rates = [0.01, 0.05, 0.2] if args.quick else RATES
    sizes = [0.02, 0.05] if args.quick else STEPS
    tails = drift(rates)
    recoveries = steps(sizes)
    speed(1 if args.quick else args.repeats)
    figure(args.figure, rates, tails, sizes, recoveries)


if __name__ == '__main__':
    main()
