"""``dr-report BAG [BAG2] --out DIR``: figures and a summary table from recorded runs.

Reads only the bag(s) (and the ``scenario.yaml`` stored in each bag directory, or
``--scenario``) and writes into DIR:

* ``summary.json`` and ``summary.md``: passive RMS, nominal-DR RMS, the RMS after each
  correction step, the reduction in % and dB (relative to the nominal DR and to the
  passive absorber) and the number of steps to 90 % and to 99 % reduction relative to
  the nominal DR (RMS over the last 3 excitation cycles, as ``summary.json`` of
  dr-simulate: :func:`dr_adaptation.summary.experiment_summary`);
* one bag: ``time_histories.png`` (x_p and x_a, RMS over the last 3 cycles, k^ and c^,
  g and tau; the figure of dr-simulate) and ``adaptation.png`` (k^, c^, g, tau, dk, dc
  and the supervisor state against time);
* two bags: ``overlay.png`` (x_p, x_a and the RMS of both) and ``adaptation.png`` with
  both runs.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from dr_plant_sim.excitation import instantaneous_frequency_hz

from ..recording.errors import BagError
from ..recording.provenance import SCENARIO_FILE
from ..recording.reader import BagRun, contiguous_samples, read_run
from .common import fail, output_dir, write_json


def _db(ratio: float) -> float:
    return 20.0 * math.log10(ratio) if ratio > 0 and math.isfinite(ratio) else math.nan


def reduction_table(summary: dict[str, Any]) -> dict[str, Any]:
    """RMS levels, reductions in % and dB, and the steps to 90 % / 99 % reduction.

    Reductions are ``1 - RMS / reference`` [%] and ``20 log10(RMS / reference)`` [dB]
    against the nominal DR (what the corrections achieve) and against the passive
    absorber. "Steps to 90 %": the first step after which RMS <= 0.1 RMS(nominal DR).
    """
    levels = summary['rms']
    passive, nominal = levels['passive'], levels['nominal_dr']

    def row(label: str, value: float) -> dict[str, Any]:
        return {
            'label': label, 'rms': value,
            'reduction_vs_nominal_pct': (100.0 * (1.0 - value / nominal)
                                         if nominal and math.isfinite(nominal) else math.nan),
            'reduction_vs_nominal_db': _db(value / nominal) if nominal else math.nan,
            'reduction_vs_passive_pct': (100.0 * (1.0 - value / passive)
                                         if passive else math.nan),
            'reduction_vs_passive_db': _db(value / passive) if passive else math.nan,
        }

    rows = [row('passive', passive), row('nominal DR', nominal)]
    rows += [row(f'after step {i}', value)
             for i, value in enumerate(levels['after_step'], start=1)]

    def steps_to(fraction: float) -> int | None:
        if not (nominal and math.isfinite(nominal)):
            return None
        return next((i for i, value in enumerate(levels['after_step'], start=1)
                     if value <= fraction * nominal), None)

    # The last 10 s (rms.tail) beside the rows: the level a drifting run ends at.
    tail = row('last 10 s', levels['tail']) if 'tail' in levels else None
    return {'rows': rows, 'tail': tail, 'steps_to_90pct': steps_to(0.1),
            'steps_to_99pct': steps_to(0.01)}


def _fmt(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return '-'
    return format(value, spec)


def default_labels(bags: Sequence[str]) -> list[str]:
    """Name each bag distinctly from its path.

    ``runs/a/bag`` is ``a`` (dr-experiment's layout, DIR/bag), else the directory's name;
    more of the path where two coincide.
    """
    paths = [Path(bag).resolve() for bag in bags]
    parts = [[part for part in (p.parts[:-1] if p.name == 'bag' else p.parts) if part != '/']
             for p in paths]
    for depth in range(1, max(len(x) for x in parts) + 1):
        labels = ['/'.join(x[-depth:]) for x in parts]
        if len(set(labels)) == len(labels):
            return labels
    return [f'{label} ({i + 1})' for i, label in enumerate(labels)]


def markdown(labels: Sequence[str], tables: Sequence[dict[str, Any]],
             summaries: Sequence[dict[str, Any]]) -> str:
    """Format the summary tables as Markdown, one section per run."""
    lines = ['# Experiment report', '']
    for label, table, summary in zip(labels, tables, summaries, strict=True):
        final = summary['final_pair']
        lines += [f'## {label}', '',
                  f'Final state: {summary["final_state"]}; final pair g = '
                  f'{final["gain"]:.6g} N/m, tau = {final["delay"] * 1e3:.6g} ms; '
                  f'steps to 90 % reduction: {_fmt(table["steps_to_90pct"], "d")}, '
                  f'to 99 %: {_fmt(table["steps_to_99pct"], "d")} '
                  '(relative to the nominal DR).', '',
                  '| | RMS(x_p) [m] | vs nominal DR [%] | [dB] | vs passive [%] | [dB] |',
                  '|---|---|---|---|---|---|']
        for row in [*table['rows'], *([table['tail']] if table.get('tail') else [])]:
            lines.append(f'| {row["label"]} | {_fmt(row["rms"], ".4e")} | '
                         f'{_fmt(row["reduction_vs_nominal_pct"], ".2f")} | '
                         f'{_fmt(row["reduction_vs_nominal_db"], ".2f")} | '
                         f'{_fmt(row["reduction_vs_passive_pct"], ".2f")} | '
                         f'{_fmt(row["reduction_vs_passive_db"], ".2f")} |')
        lines.append('')
    if len(labels) == 2:
        lines += ['## Comparison', '', f'| | {labels[0]} | {labels[1]} |', '|---|---|---|']
        width = max(len(t['rows']) for t in tables)
        for index in range(width):
            cells = []
            for table in tables:
                rows = table['rows']
                cells.append(_fmt(rows[index]['rms'], '.4e') if index < len(rows) else '-')
            label = next(t['rows'][index]['label'] for t in tables if index < len(t['rows']))
            lines.append(f'| {label} | {cells[0]} | {cells[1]} |')
        for key, name in (('steps_to_90pct', 'steps to 90 %'), ('steps_to_99pct',
                                                                 'steps to 99 %')):
            lines.append(f'| {name} | {_fmt(tables[0][key], "d")} | '
                         f'{_fmt(tables[1][key], "d")} |')
        lines.append('')
    return '\n'.join(lines)


def pair_history(run: BagRun, count: int) -> tuple[np.ndarray, np.ndarray]:
    """G [N/m] and tau [s] in force at samples 0 .. count - 1.

    From the recorded commands where there is one for a sample, otherwise from the
    decisions (a pair decided at sample k applies from k + 1).
    """
    gain = np.zeros(count)
    delay = np.zeros(count)
    initial = (0.0, 0.0)
    if run.scenario is not None:
        initial = (run.scenario.controller.gain, run.scenario.controller.delay)
    gain[:], delay[:] = initial
    for decision in run.decisions:
        if decision.pair_changed and decision.sample + 1 < count:
            gain[decision.sample + 1:] = decision.gain
            delay[decision.sample + 1:] = decision.delay
    if run.commands is not None and run.commands['sample'].size:
        index = run.commands['sample']
        keep = (index >= 0) & (index < count)
        gain[index[keep]] = run.commands['gain'][keep]
        delay[index[keep]] = run.commands['delay'][keep]
    return gain, delay


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``dr-report``."""
    from ..plots import plot_time_histories
    from ..report_plots import PlotRun, plot_adaptation, plot_overlay
    from ..summary import experiment_summary, summary_window

    parser = argparse.ArgumentParser(prog='dr-report', description=__doc__.splitlines()[0])
    parser.add_argument('bags', nargs='+', metavar='BAG', help='one or two bag directories')
    parser.add_argument('--out', required=True, help='output directory')
    parser.add_argument('--scenario', help='scenario file for bags that have none stored')
    parser.add_argument('--labels', nargs='+', help='names of the runs in the figures')
    parser.add_argument('--no-plots', action='store_true', help='summary files only')
    args = parser.parse_args(argv)
    if len(args.bags) > 2:
        fail(f'dr-report takes one or two bags (got {len(args.bags)})')
    labels = args.labels or default_labels(args.bags)
    if len(labels) != len(args.bags):
        fail(f'--labels needs one name per bag ({len(args.bags)})')
    runs: list[tuple[BagRun, int]] = []
    for bag in args.bags:
        try:
            run = read_run(bag, scenario_path=args.scenario if not (
                Path(bag) / SCENARIO_FILE).is_file() else None)
            count = contiguous_samples(run)
        except BagError as err:
            fail(str(err))
        if run.scenario is None:
            fail(f'{run.path}: no scenario.yaml in the bag directory; pass --scenario FILE')
        if count == 0:
            fail(f'{run.path}: the samples do not start at sample 0')
        runs.append((run, count))
    out = output_dir(args.out)
    summaries, tables, plot_runs, pairs = [], [], [], []
    for label, (run, count) in zip(labels, runs, strict=True):
        assert run.scenario is not None
        x_p, x_a = run.x_p[:count], run.x_a[:count]
        decisions = [d for d in run.decisions if d.sample < count]
        summary = experiment_summary(run.scenario.plant, run.scenario.supervisor, x_p,
                                     decisions)
        table = reduction_table(summary)
        summary['table'] = table
        summary['run'] = {'tool': 'dr-report', 'label': label, 'bag': str(run.path),
                          'samples': count, 'messages': run.counts,
                          'software_version': run.provenance.get('software_version'),
                          'scenario': run.scenario.source}
        summaries.append(summary)
        tables.append(table)
        window = summary_window(run.sample_rate_hz, summary['frequency_hz'])
        # The true excitation frequency, from the scenario the bag was recorded with.
        truth = instantaneous_frequency_hz(run.scenario.plant.excitation, run.time[:count])
        plot_runs.append(PlotRun(label, run.time[:count], x_p, x_a, decisions, window, truth))
        pairs.append(pair_history(run, count))
    document: dict[str, Any] = summaries[0] if len(runs) == 1 else {'runs': summaries}
    write_json(out / 'summary.json', document)
    (out / 'summary.md').write_text(markdown(labels, tables, summaries), encoding='utf-8')
    written = [out / 'summary.json', out / 'summary.md']
    if not args.no_plots:
        if len(runs) == 1:
            gain, delay = pairs[0]
            one = plot_runs[0]
            written.append(plot_time_histories(out / 'time_histories.png', one.time, one.x_p,
                                               one.x_a, gain, delay, one.decisions,
                                               one.window_samples, title=labels[0]))
        else:
            written.append(plot_overlay(out / 'overlay.png', plot_runs))
        written.append(plot_adaptation(out / 'adaptation.png', plot_runs))
    for label, table in zip(labels, tables, strict=True):
        rows = table['rows']
        print(f'{label}: RMS(x_p) passive {_fmt(rows[0]["rms"], ".3e")} m, nominal DR '
              f'{_fmt(rows[1]["rms"], ".3e")} m, after the last step '
              f'{_fmt(rows[-1]["rms"], ".3e")} m '
              f'({_fmt(rows[-1]["reduction_vs_nominal_pct"], ".1f")} %, '
              f'{_fmt(rows[-1]["reduction_vs_nominal_db"], ".1f")} dB vs the nominal DR); '
              f'steps to 90 %: {_fmt(table["steps_to_90pct"], "d")}, '
              f'to 99 %: {_fmt(table["steps_to_99pct"], "d")}'
              + (f'; last 10 s {_fmt(table["tail"]["rms"], ".3e")} m' if table.get('tail')
                 else ''))
    for path in written:
        print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
