"""``dr-identify SOURCE --out DIR``: the plant's values of (1) from a passive sweep, offline.

SOURCE is a bag of a passive frequency sweep (simulated or from a rig) or a scenario
file, which is then simulated offline first with the DR off (u = 0). The measured
frequency responses of x_p and x_a to the excitation force are fitted with the model's
closed form by nonlinear least squares (docs/identification.md). Writes
``DIR/identified.json`` (``values`` and ``std`` by scenario parameter name),
``DIR/identified.yaml`` (the ``adaptation_supervisor`` ``nominal`` section, for a
scenario or ``--nominal-from DIR`` of dr-simulate and dr-experiment) and
``DIR/identification.png`` (the envelopes, paper Fig. 6). No ROS needed.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..identify import (
    Identification,
    IdentificationError,
    band_residuals,
    check_sweep_rate,
    keyed,
    model_basis,
    nominal_section,
    swept_response,
    vector_from_plant,
)
from ..scenario import Scenario, ScenarioError, load_scenario
from .common import fail, output_dir, write_json

#: Where a force signal can come from (--force).
FORCE_SOURCES = ('excitation', 'scenario')


class Record:
    """The samples to identify from, and where they came from."""

    def __init__(self, x_p: np.ndarray, x_a: np.ndarray, force: np.ndarray,
                 sample_rate_hz: float, scenario: Scenario | None, source: str,
                 simulated: bool) -> None:
        self.x_p, self.x_a, self.force = x_p, x_a, force
        self.sample_rate_hz = sample_rate_hz
        self.scenario, self.source, self.simulated = scenario, source, simulated


def scenario_force(scenario: Scenario, n_samples: int) -> np.ndarray:
    """f(t_k) = a sin(phi(t_k)) of the scenario's ``plant_sim.excitation`` [N]."""
    exc = scenario.plant.excitation
    t = np.arange(n_samples) / scenario.plant.sample_rate_hz
    phase = 2.0 * math.pi * (exc.frequency_hz * t + 0.5 * exc.sweep_rate_hz_per_s * t * t)
    return np.asarray(exc.amplitude * np.sin(phase))


def read_bag(path: Path, scenario_path: str | None, overrides: Sequence[str],
             force_source: str) -> Record:
    """Read the samples of a bag of a passive sweep (a clear error if the DR acted)."""
    from ..recording.errors import BagError
    from ..recording.reader import contiguous_samples, read_run

    try:
        run = read_run(path, scenario_path=scenario_path, overrides=overrides,
                       need_statuses=False)
        usable = contiguous_samples(run)
    except BagError as err:
        fail(str(err))
    if usable < 2:
        fail(f'{path}: the samples do not start at sample 0 (or there is only one)')
    if usable < run.sample.size:
        print(f'note: {path}: samples are contiguous only up to {usable - 1}; '
              'identifying from those')
    if not math.isfinite(run.sample_rate_hz):
        fail(f'{path}: the sample rate is unknown (no scenario.yaml and no time stamps); '
             'pass --scenario FILE')
    commands = run.commands
    if commands is not None and commands['u'].size:
        active = np.flatnonzero(commands['u'] != 0.0)
        if active.size:
            fail(f'{path}: not a passive sweep: the DR acted (u = {commands["u"][active[0]]:.3g} '
                 f'N at sample {int(commands["sample"][active[0]])}); identify from a run with '
                 'the DR off (e.g. config/identify_sweep.yaml)')
    force = run.excitation[:usable]
    if force_source == 'scenario':
        if run.scenario is None:
            fail(f'{path}: --force scenario needs the scenario (scenario.yaml in the bag '
                 'directory, or --scenario FILE)')
        force = scenario_force(run.scenario, usable)
    elif not np.isfinite(force).all():
        bad = int(np.flatnonzero(~np.isfinite(force))[0])
        fail(f'{path}: the excitation force of the samples is not known (NaN from sample '
             f'{bad}, as on a rig without a force sensor): name a force signal, e.g. '
             '--force scenario for the force law of plant_sim.excitation of the scenario')
    return Record(run.x_p[:usable], run.x_a[:usable], force, run.sample_rate_hz,
                  run.scenario, str(path), simulated=False)


def simulate_scenario(path: str, overrides: Sequence[str]) -> Record:
    """Simulate the scenario's plant offline with the DR off."""
    from ..identify import simulate_passive
    from ..runner import check_record_fits

    try:
        scenario = load_scenario(path, overrides)
        check_record_fits(scenario)
    except ScenarioError as err:
        fail(str(err))
    x_p, x_a, force = simulate_passive(scenario.plant)
    return Record(x_p, x_a, force, scenario.plant.sample_rate_hz, scenario, path,
                  simulated=True)


def nominal_vector(scenario: Scenario | None) -> np.ndarray | None:
    """Return the scenario's nominal values (adaptation_supervisor.nominal) as a vector."""
    if scenario is None:
        return None
    nominal = scenario.supervisor.nominal
    return vector_from_plant(nominal.primary, nominal.absorber)


def plot_identification(path: Path, ident: Identification, nominal: np.ndarray | None,
                        bands: list[dict[str, float]]) -> Path:
    """Plot the measured envelopes of x_p, x_a against the model (identified, nominal)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    r = ident.response
    basis = model_basis(ident.n_chain)
    f = r.frequency_hz
    order = np.argsort(f)
    amplitude = np.abs(r.force)
    fitted = swept_response(basis, ident.values, r.omega, r.alpha, r.window)
    curves = [('model, identified values', fitted, '-')]
    if nominal is not None and nominal.size == ident.values.size:
        curves.append(('model, nominal values',
                       swept_response(basis, nominal, r.omega, r.alpha, r.window), '--'))
    fig, axes = plt.subplots(3, 1, figsize=(9, 10), gridspec_kw={'height_ratios': [3, 3, 2]})
    for ax, label, measured, index in ((axes[0], 'x_p', r.x_p, 0), (axes[1], 'x_a', r.x_a, 1)):
        ax.semilogy(f[order], np.abs(measured)[order], '.', ms=3, color='k', label='measured')
        for name, model, style in curves:
            ax.semilogy(f[order], (np.abs(model[index]) * amplitude)[order], style, lw=1.2,
                        label=name)
        ax.set_ylabel(f'envelope of {label} [m]')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title('Passive sweep: measured envelopes and the model (paper Fig. 6)')
    centres = [(b['from_hz'] + b['to_hz']) / 2 for b in bands]
    width = 0.4 * (bands[0]['to_hz'] - bands[0]['from_hz']) if bands else 0.1
    axes[2].bar(np.array(centres) - width / 2, [b['relative_rms_x_p'] for b in bands], width,
                label='x_p')
    axes[2].bar(np.array(centres) + width / 2, [b['relative_rms_x_a'] for b in bands], width,
                label='x_a')
    axes[2].set_ylabel('relative fit residual (RMS)')
    axes[2].set_xlabel('frequency [Hz]')
    axes[2].grid(True, alpha=0.3)
    axes[2].legend(fontsize=8)
    for ax in axes[:2]:
        ax.set_xlim(axes[2].get_xlim())
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def identification_document(ident: Identification, record: Record,
                            warnings: list[str], rate: Any, seconds: float,
                            bands: list[dict[str, float]]) -> dict[str, Any]:
    """Build the content of identified.json."""
    n = ident.n_chain
    r = ident.response
    document: dict[str, Any] = {
        'tool': 'dr-identify', 'source': record.source,
        'simulated': record.simulated,
        'samples': int(record.x_p.size), 'sample_rate_hz': record.sample_rate_hz,
        'values': keyed(ident.values, n), 'std': keyed(ident.std, n),
        'relative_std': keyed(ident.std / np.abs(ident.values), n),
        'start': keyed(ident.start, n),
        'reduced_chi2': ident.reduced_chi2,
        'windows': int(r.omega.size), 'window_seconds': r.window,
        'first_window_time': float(r.time[0] - 0.5 * r.window),
        'sweep': {'from_hz': float(r.frequency_hz.min()), 'to_hz': float(r.frequency_hz.max()),
                  'rate_hz_per_s': rate.rate_hz_per_s, 'eta': rate.eta,
                  'slowest_decay': rate.sigma, 'settling_time': rate.settling_time,
                  'max_rate_hz_per_s': rate.max_rate_hz_per_s, 'slow_enough': rate.ok},
        'bands': bands, 'warnings': warnings, 'compute_seconds': seconds,
    }
    scenario = record.scenario
    if scenario is not None:
        nominal = nominal_vector(scenario)
        if nominal is not None and nominal.size == ident.values.size:
            document['nominal'] = keyed(nominal, n)
        plant = scenario.plant
        real = vector_from_plant(plant.primary, plant.absorber)
        if real.size == ident.values.size:
            # In a simulation (a scenario, or a simulated bag) these are the true values.
            document['scenario_plant'] = keyed(real, n)
            document['error_vs_scenario_plant'] = keyed((ident.values - real) / real, n)
    return document


def write_yaml(path: Path, ident: Identification, source: str) -> Path:
    """Write identified.yaml: the nominal section, ready to paste into a scenario."""
    text = (f'# Identified by dr-identify from {source}: the nominal values of the\n'
            '# adaptation supervisor. Paste into a scenario, or pass the directory with\n'
            '#   dr-simulate SCENARIO --nominal-from DIR   (or dr-experiment)\n'
            '# nominal.frequency_hz is not identified: the scenario keeps its own.\n')
    text += yaml.safe_dump(nominal_section(keyed(ident.values, ident.n_chain)),
                           sort_keys=False)
    path.write_text(text, encoding='utf-8')
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``dr-identify``."""
    parser = argparse.ArgumentParser(prog='dr-identify', description=__doc__.splitlines()[0])
    parser.add_argument('source', help='bag directory of a passive sweep, or a scenario file '
                        '(simulated offline with the DR off)')
    parser.add_argument('--out', required=True, help='output directory')
    parser.add_argument('--set', action='append', default=[], metavar='NODE.NAME=VALUE',
                        help='override a parameter of the scenario (repeatable)')
    parser.add_argument('--scenario', help='with a bag: scenario file instead of the one '
                        'stored in the bag directory')
    parser.add_argument('--force', choices=FORCE_SOURCES, default='excitation',
                        help="the force signal: excitation = the samples' excitation channel "
                        '(default); scenario = a sin(phi(t)) of plant_sim.excitation (a rig '
                        'without a force sensor driven by that law)')
    parser.add_argument('--window', type=float, default=None, metavar='SECONDS',
                        help='demodulation window (default: 4 cycles of the lowest frequency)')
    parser.add_argument('--skip', type=float, default=None, metavar='SECONDS',
                        help='leave out the windows before this time (default: the settling '
                        'of the start transient)')
    parser.add_argument('--bands', type=int, default=8, help='frequency bands of the '
                        'residual report (default 8)')
    parser.add_argument('--no-plots', action='store_true', help='no figure')
    args = parser.parse_args(argv)
    if args.window is not None and not args.window > 0:
        fail(f'--window must be positive (got {args.window})')
    if args.skip is not None and not args.skip >= 0:
        fail(f'--skip must be at least 0 (got {args.skip})')
    if not 1 <= args.bands <= 100:
        fail(f'--bands must be between 1 and 100 (got {args.bands})')
    source = Path(args.source)
    if not source.exists():
        fail(f'{source}: no such bag or scenario file')
    if source.is_dir():
        record = read_bag(source, args.scenario, args.set, args.force)
    else:
        if args.scenario:
            fail('--scenario goes with a bag; SOURCE is a scenario file already')
        record = simulate_scenario(args.source, args.set)
        if args.force == 'scenario':
            record.force = scenario_force(record.scenario, record.x_p.size)  # type: ignore[arg-type]
    out = output_dir(args.out)
    from ..identify import identify

    start = nominal_vector(record.scenario)
    n_chain = 0 if start is None else (start.size - 8) // 3
    started = time.perf_counter()
    try:
        ident = identify(record.x_p, record.x_a, record.force, record.sample_rate_hz,
                         n_chain=n_chain, start=start, window=args.window, skip=args.skip)
    except IdentificationError as err:
        fail(f'{record.source}: {err}')
    seconds = time.perf_counter() - started
    rate_hz = float(np.mean(np.abs(ident.response.alpha))) / (2.0 * math.pi)
    rate = check_sweep_rate(rate_hz, *ident.plant)
    band_hz = float(np.ptp(ident.response.frequency_hz))
    warnings = [w for w in [rate.warning(band_hz)] if w]
    bands = band_residuals(ident, args.bands)
    document = identification_document(ident, record, warnings, rate, seconds, bands)
    write_json(out / 'identified.json', document)
    write_yaml(out / 'identified.yaml', ident, record.source)
    print(f'dr-identify: {record.source}{" (simulated, DR off)" if record.simulated else ""}: '
          f'{record.x_p.size} samples, {ident.response.omega.size} windows of '
          f'{ident.response.window:.3g} s, {document["sweep"]["from_hz"]:.3g}-'
          f'{document["sweep"]["to_hz"]:.3g} Hz, identified in {seconds:.2f} s')
    reference = document.get('scenario_plant')
    for name, value, std in zip(ident.names, ident.values, ident.std, strict=True):
        line = f'  {name:28s} {value:12.6g} +- {std:.3g} ({100 * std / abs(value):.2g} %)'
        if reference is not None and not name.startswith('primary.chain'):
            line += f'   scenario plant {reference[name]:.6g}'
        print(line)
    print(f'  reduced chi-square {ident.reduced_chi2:.3g}; sweep {rate.rate_hz_per_s:.3g} Hz/s, '
          f'eta = {rate.eta:.3g} (at most {rate.max_rate_hz_per_s:.3g} Hz/s for this plant)')
    for warning in warnings:
        print(f'warning: {warning}')
    if not args.no_plots:
        print(f'wrote {plot_identification(out / "identification.png", ident, start, bands)}')
    print(f'wrote {out / "identified.json"}, {out / "identified.yaml"}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
