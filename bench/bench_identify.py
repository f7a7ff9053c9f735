"""Benchmark and targets of the plant identification (dr-identify), in one run.

(a) Speed: a passive sweep of the default plant, 100 s at 1 kHz (4 to 13 Hz, 1e-6 m
    noise), identified (:func:`dr_adaptation.identify.identify`: demodulation and both
    fit passes). Target: under 5 s. Baseline in the same run: the offline simulation of
    the same 100,000 samples (``SampledPlant``, u = 0), and one FFT-based analytic
    signal of the record (``scipy.signal.hilbert``), the floor of any estimator here.
(b) Accuracy on config/identify_sweep.yaml (the default plant, 1e-6 m noise): each
    value's error, its reported standard error, and the target (masses and stiffnesses
    within 1 %, dampings within 10 %, each inside its 3-sigma interval).
(c) The same on the first ``--family`` plants of the random family
    (config/study_robustness.yaml) whose sweep at half the fastest rate that would do
    (designed from the case's nominal values) lasts at most ``--max-duration`` s; the
    stability of the realised nominal pair of the identified values (spectrum.py).
(d) Steps of the default scenario to 99 % below its nominal-DR RMS, from the shipped
    nominal values and from the identified ones.

Usage::

    .venv/bin/python bench/bench_identify.py [--quick]
"""

from __future__ import annotations

import os

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from dr_adaptation.identify import (  # noqa: E402
    check_sweep_rate,
    identify,
    keyed,
    nominal_overrides,
    simulate_passive,
    vector_from_plant,
)
from dr_adaptation.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ROOT / 'config' / 'identify_sweep.yaml'
MASSES_STIFFNESSES = [0, 1, 3, 4, 6]
DAMPINGS = [2, 5, 7]


def best(repeats: int, job):  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        job()
        times.append(time.perf_counter() - start)
    return min(times)


def accuracy(ident, real) -> tuple[bool, list[str]]:  # type: ignore[no-untyped-def]
    error = (ident.values - real) / real
    z = (ident.values - real) / ident.std
    limits = np.full(real.size, 0.10)
    limits[MASSES_STIFFNESSES] = 0.01
    ok = bool(np.all(np.abs(error) < limits) and np.all(np.abs(z) < 3))
    lines = [f'    {n:28s} {v:12.6g} real {r:10.6g} error {100 * e:+7.3f} % '
             f'(limit {100 * lim:g} %), std {s:.3g}, error/std {zz:+5.2f}'
             for n, v, r, e, lim, s, zz in zip(ident.names, ident.values, real, error, limits,
                                               ident.std, z, strict=True)]
    return ok, lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='fewer repeats and plants')
    parser.add_argument('--family', type=int, default=16, help='family cases looked at')
    parser.add_argument('--max-duration', type=float, default=400.0)
    args = parser.parse_args()
    repeats = 1 if args.quick else 3
    commit = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    print(f'bench_identify at commit {commit}, python {sys.version.split()[0]}')

    # (a) speed
    scenario = load_scenario(SWEEP, ['plant_sim.duration=100',
                                     'plant_sim.excitation.sweep_rate_hz_per_s=0.09'])
    record = simulate_passive(scenario.plant)
    from scipy.signal import hilbert

    t_sim = best(repeats, lambda: simulate_passive(scenario.plant))
    t_hilbert = best(repeats, lambda: hilbert(record[2]))
    t_ident = best(repeats, lambda: identify(*record, 1000.0))
    print(f'(a) 100 s at 1 kHz ({record[0].size} samples): identify {t_ident:.3f} s '
          f'(target < 5 s: {"met" if t_ident < 5 else "NOT met"}); baselines in this run: '
          f'offline simulation {t_sim:.3f} s, analytic signal {t_hilbert:.4f} s')

    # (b) accuracy on the shipped sweep
    sweep = load_scenario(SWEEP)
    ident = identify(*simulate_passive(sweep.plant), sweep.plant.sample_rate_hz)
    real = vector_from_plant(sweep.plant.primary, sweep.plant.absorber)
    ok, lines = accuracy(ident, real)
    rate = check_sweep_rate(sweep.plant.excitation.sweep_rate_hz_per_s, *ident.plant)
    print(f'(b) {SWEEP.name}: targets {"met" if ok else "NOT met"}; reduced chi-square '
          f'{ident.reduced_chi2:.3g}, eta {rate.eta:.3g}')
    print('\n'.join(lines))

    # (c) family
    sys.path.insert(0, str(ROOT / 'test' / 'dr_adaptation'))
    from dr_adaptation.spectrum import coupled_spectrum
    from dr_adaptation.summary import effective_pair
    from dr_adaptation.tuning import tuned_pair
    from test_identify import _family_sweep  # the test's sweep design

    def realised_sigma(case, absorber) -> float:  # type: ignore[no-untyped-def]
        pair = tuned_pair(absorber.mass, absorber.total_stiffness, absorber.total_damping,
                          case.supervisor.nominal.frequency_hz)
        g, tau = effective_pair(case.plant, float(pair.gain), float(pair.delay))
        return float(coupled_spectrum(case.plant.primary, case.plant.absorber, g,
                                      tau).spectral_abscissa)

    count = 4 if args.quick else args.family
    met = tried = 0
    print(f'(c) family cases 0..{count - 1}, 43, 47, 50 (sweep at eta = 0.1 from the nominal '
          f'values, at most {args.max_duration:g} s):')
    # 43, 47, 50: the cases of the first 60 with a sweep under 400 s whose realised pair
    # of the real values is stable (on the others even that pair is unstable).
    for index in [*range(count), *([] if args.quick else [43, 47, 50])]:
        plant_sweep, case = _family_sweep(index)
        if plant_sweep.plant.duration > args.max_duration:
            print(f'    case {index:2d}: sweep would last {plant_sweep.plant.duration:.0f} s, '
                  'left out')
            continue
        tried += 1
        fam = identify(*simulate_passive(plant_sweep.plant), plant_sweep.plant.sample_rate_hz)
        fam_real = vector_from_plant(plant_sweep.plant.primary, plant_sweep.plant.absorber)
        fam_ok, _ = accuracy(fam, fam_real)
        met += fam_ok
        err = np.abs(fam.values - fam_real) / fam_real
        z = np.abs(fam.values - fam_real) / fam.std
        sig_id = realised_sigma(case, fam.plant[1])
        sig_real = realised_sigma(case, case.plant.absorber)
        print(f'    case {index:2d}: {plant_sweep.plant.duration:4.0f} s, targets '
              f'{"met" if fam_ok else "NOT met"}; largest error masses/stiffnesses '
              f'{100 * err[MASSES_STIFFNESSES].max():.3f} %, dampings '
              f'{100 * err[DAMPINGS].max():.3f} %, largest error/std {z.max():.2f}; '
              f'realised nominal pair sigma {sig_id:+.3f} 1/s (of the real values '
              f'{sig_real:+.3f})')
    print(f'    {met} of {tried} met the targets')

    # (d) steps
    from dr_adaptation.runner import run_scenario
    from dr_adaptation.summary import experiment_summary

    summaries = {}
    for label, sets in (('shipped nominal', []),
                        ('identified', nominal_overrides(keyed(ident.values, 0)))):
        s = load_scenario(ROOT / 'config' / 'paper_sim.yaml', sets)
        r = run_scenario(s)
        summaries[label] = experiment_summary(s.plant, s.supervisor, r.x_p, r.decisions)
    target = 0.01 * summaries['shipped nominal']['rms']['nominal_dr']
    print(f'(d) paper_sim.yaml, 99 % below the nominal-DR RMS of the shipped values '
          f'({target / 0.01:.3e} m):')
    for label, summary in summaries.items():
        after = summary['rms']['after_step']
        steps = next((i + 1 for i, v in enumerate(after) if v <= target), None)
        print(f'    from {label:16s}: nominal DR {summary["rms"]["nominal_dr"]:.3e} m, '
              f'after steps {", ".join(f"{v:.2e}" for v in after[:4])} ... -> '
              f'{steps} steps')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
