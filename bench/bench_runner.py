"""Benchmark of the offline experiment, corrections included, with baselines in one run.

(a) ``run_scenario`` on config/paper_sim.yaml: 50 s at 1 kHz, the real supervisor
    (monitoring, switch-on, 7 correction steps), best of ``--repeats``. Target < 0.2 s.
    Baseline: the plain-Python scalar RK4 loop of ``bench_plant.py`` (no supervisor).
(b) ``run_batch`` on ``--scenarios`` variants of it (absorber stiffness and actuator
    gain scale drawn at random, each with its own supervisor), 50 s each. Target for
    1000 scenarios: < 10 s. Baseline: the naive numpy RK4 of ``bench_plant.py`` over
    the same number of scenarios, timed on 5,000 samples and extrapolated. Also the
    peak memory and how many scenarios reached 1 % of their nominal-DR RMS.

Usage::

    .venv/bin/python bench/bench_runner.py [--scenarios 1000] [--repeats 3]
"""

from __future__ import annotations

import os

# Tiny matrices: OpenBLAS threads only add contention (see bench_plant.py).
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import argparse  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_plant import numpy_rk4_batch, python_rk4_loop  # noqa: E402
from dr_adaptation.runner import run_batch, run_scenario  # noqa: E402
from dr_adaptation.scenario import (  # noqa: E402
    apply_overrides,
    load_scenario,
    scenario_from_document,
)
from dr_adaptation.summary import experiment_summary  # noqa: E402


def best(repeats: int, run) -> float:  # noqa: ANN001
    """Best wall time of ``repeats`` runs [s]."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scenarios', type=int, default=1000)
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args()
    print(f'machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}, numpy '
          f'{np.__version__}, load average {os.getloadavg()[0]:.2f}')
    base = load_scenario(HERE.parent / 'config' / 'paper_sim.yaml')
    n = base.plant.n_samples
    single = best(args.repeats, lambda: run_scenario(base))
    baseline = best(args.repeats, lambda: python_rk4_loop(n))
    print(f'(a) run_scenario, {n} samples, corrections included: {single:.3f} s '
          f'({n / single:,.0f} samples/s; target < 0.2 s)')
    print(f'    baseline plain-Python scalar RK4 loop, no supervisor: {baseline:.3f} s '
          f'({n / baseline:,.0f} samples/s)')

    rng = np.random.default_rng(0)
    variants = [scenario_from_document(apply_overrides(base.document, [
        f'plant_sim.absorber.stiffness={800.0 * (1 + 0.05 * rng.standard_normal()):.4f}',
        f'plant_sim.actuator.gain_scale={0.95 + 0.03 * rng.standard_normal():.4f}',
        f'plant_sim.seed={i}'])) for i in range(args.scenarios)]
    start = time.perf_counter()
    batch = run_batch(variants)
    elapsed = time.perf_counter() - start
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    steps = args.scenarios * n
    print(f'(b) run_batch, {args.scenarios} scenarios x {n} samples, each with its '
          f'supervisor: {elapsed:.2f} s ({steps / elapsed:,.3g} scenario-steps/s; target '
          f'< 10 s for 1000); peak RSS {peak_mib:,.0f} MiB')
    short = 5000
    naive = best(1, lambda: numpy_rk4_batch(args.scenarios, short)) * n / short
    print(f'    baseline naive numpy RK4 over the scenarios, no supervisor: {naive:.2f} s '
          f'(extrapolated from {short} samples; {steps / naive:,.3g} scenario-steps/s)')
    reached = 0
    for scenario, x_p, decisions in zip(variants, batch.x_p, batch.decisions, strict=True):
        summary = experiment_summary(scenario.plant, scenario.supervisor, x_p, decisions)
        after = summary['rms']['after_step']
        reached += bool(after) and min(after) <= 0.01 * summary['rms']['nominal_dr']
    print(f'    {reached} of {args.scenarios} scenarios reached 1 % of their nominal-DR RMS')


if __name__ == '__main__':
    main()
