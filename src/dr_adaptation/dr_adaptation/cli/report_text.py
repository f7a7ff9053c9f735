"""Results of a run, shared by dr-simulate and dr-experiment: summary, figures, text."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dr_plant_sim.config import PlantSimConfig
from numpy.typing import ArrayLike

from ..runner import RunRecord
from ..scenario import Scenario
from ..supervisor import Decision
from .common import write_json


def print_summary(summary: dict[str, Any]) -> None:
    """Print the pairs, the RMS after each step and the spectrum in a few lines."""
    desired, nominal = summary['desired_pair'], summary['nominal_pair']
    print(f'desired pair (8), real values:    g = {desired["gain"]:.5g} N/m, '
          f'tau = {desired["delay"] * 1e3:.5g} ms')
    print(f'nominal pair (8), nominal values: g = {nominal["gain"]:.5g} N/m, '
          f'tau = {nominal["delay"] * 1e3:.5g} ms')
    levels = summary['rms']
    print(f'RMS(x_p): passive {levels["passive"]:.3e} m, nominal DR '
          f'{levels["nominal_dr"]:.3e} m')
    for index, (step, level) in enumerate(
            zip([s for s in summary['steps'] if s['state'] == 'correcting'],
                levels['after_step'], strict=False), start=1):
        print(f'  step {index} at {step["time"]:6.2f} s: k^ = {step["k_hat"]:.6g} N/m, '
              f'c^ = {step["c_hat"]:.6g} N s/m, g = {step["gain"]:.6g} N/m, '
              f'tau = {step["delay"] * 1e3:.6g} ms -> RMS(x_p) {level:.3e} m')
    spectrum = summary['spectrum']
    print(f'rightmost root of (5), desired pair: {spectrum["rightmost_root_re"]:.4g} '
          f'+/- {spectrum["rightmost_root_im"]:.4g}j 1/s, T_s = '
          f'{spectrum["settling_time"]:.3g} s, T_c = {spectrum["correction_interval"]:.3g} s')
    if 'tail' in levels:
        from ..summary import TAIL_SECONDS

        print(f'RMS(x_p) over the last {TAIL_SECONDS:g} s of the run: {levels["tail"]:.3e} m')
    print(f'final state: {summary["final_state"]}')


def write_figures(out: Path, plant: PlantSimConfig, summary: dict[str, Any], time: ArrayLike,
                  x_p: ArrayLike, x_a: ArrayLike, gain: ArrayLike, delay: ArrayLike,
                  decisions: Sequence[Decision]) -> list[Path]:
    """Write ``spectra.png`` and ``time_histories.png`` into ``out``."""
    from ..plots import plot_spectra, plot_time_histories
    from ..summary import effective_pair, summary_window

    desired = summary['desired_pair']
    final = summary['final_pair']
    nominal = summary['nominal_pair']
    pairs = [('desired pair', desired['gain'], desired['delay']),
             ('nominal pair, realised', *effective_pair(plant, nominal['gain'],
                                                        nominal['delay']))]
    if final['gain'] != 0:
        pairs.append(('final pair, realised', *effective_pair(plant, final['gain'],
                                                              final['delay'])))
    window = summary_window(plant.sample_rate_hz, summary['frequency_hz'])
    return [
        plot_spectra(out / 'spectra.png', plant, pairs),
        plot_time_histories(out / 'time_histories.png', time, x_p, x_a, gain, delay,
                            decisions, window),
    ]


def write_results(out: Path, scenario: Scenario, record: RunRecord, run: dict[str, Any],
                  plots: bool = True) -> dict[str, Any]:
    """Write ``summary.json`` (with ``run`` added) and the figures; print the summary."""
    from ..summary import experiment_summary

    summary = experiment_summary(scenario.plant, scenario.supervisor, record.x_p,
                                 record.decisions)
    summary['run'] = run
    write_json(out / 'summary.json', summary)
    print_summary(summary)
    if plots:
        for path in write_figures(out, scenario.plant, summary, record.time, record.x_p,
                                  record.x_a, record.gain, record.delay, record.decisions):
            print(f'wrote {path}')
    print(f'wrote {out / "summary.json"}')
    return summary
