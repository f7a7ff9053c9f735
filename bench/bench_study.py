"""Benchmark of ``dr-study``: many cases of 50 s at 1 kHz, with baselines in one run.

The cases are those of config/study_robustness.yaml at 1 kHz only, every run 50 s long
(``plant_sim.duration=50.0`` as a study override), ``--chunk`` cases per batch.

(a) The whole study (labels, simulation, outputs) with ``--workers`` local processes
    for ``--small`` and ``--cases`` cases, each in a fresh process: wall time and peak
    RSS of the main process and of the largest worker. Target: 10,000 cases in at most
    3 minutes on 2 cores, the workers' memory bounded by the chunk size (the same for
    both N).
(b) Baseline, one chunk of the same cases in one process: the existing ``run_batch``
    (full (S, n) records) against the streaming runner; time and peak RSS each, and
    ``run_batch``'s time scaled to ``--cases`` cases on ``--workers`` cores.

Usage::

    .venv/bin/python bench/bench_study.py [--cases 10000] [--small 2000] [--chunk 500]
"""

from __future__ import annotations

import os

# Tiny matrices: OpenBLAS threads only add contention (see bench_plant.py).
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import scipy.linalg  # noqa: E402, F401 -- before any timing: the core imports them on
import scipy.optimize  # noqa: E402, F401 -- first use
import yaml  # noqa: E402

HERE = Path(__file__).resolve().parent
CONFIG = HERE.parent / 'config'


def bench_study_file(directory: Path, chunk: int) -> Path:
    """Write the benchmark's study file: the shipped family at 1 kHz, 50 s runs."""
    document = yaml.safe_load((CONFIG / 'study_robustness.yaml').read_text())
    document['base_scenario'] = str(CONFIG / 'paper_sim.yaml')
    document['plant']['sample_rate_hz'] = {'value': 1000.0}
    document['chunk_size'] = chunk
    document['overrides'] = ['plant_sim.duration=50.0']
    path = directory / 'bench_study.yaml'
    path.write_text(yaml.safe_dump(document), encoding='utf-8')
    return path


def peak_mib(who: int) -> float:
    return resource.getrusage(who).ru_maxrss / 1024


def child_study(study: str, out: str, cases: int, workers: int) -> dict[str, float]:
    """Run the whole study as dr-study does (in this fresh process)."""
    from dr_adaptation.study.config import load_study
    from dr_adaptation.study.execute import run_study
    from dr_adaptation.study.figures import write_figures
    from dr_adaptation.study.outputs import study_summary, write_cases_csv

    loaded = load_study(study, cases=cases)
    run = run_study(loaded, Path(out), workers, progress=False, restart=True)
    summary = study_summary(run.outcomes, loaded.config, run.wall_seconds)
    write_cases_csv(Path(out) / 'cases.csv', run.outcomes, loaded.config.schedule.steps)
    write_figures(Path(out), run.outcomes, loaded.config)
    return {**summary, 'samples': run.simulated_samples,
            'main_mib': peak_mib(resource.RUSAGE_SELF),
            'worker_mib': peak_mib(resource.RUSAGE_CHILDREN)}


def child_chunk(study: str, cases: int, runner: str) -> dict[str, float]:
    """One chunk of the study's cases with ``run_batch`` or the streaming runner."""
    from dr_adaptation.runner import run_batch
    from dr_adaptation.streaming import run_batch_statistics
    from dr_adaptation.study.config import load_study
    from dr_adaptation.study.family import case_scenario
    from dr_adaptation.study.labels import plan_case, plan_timing

    loaded = load_study(study)
    config, base = loaded.config, loaded.base_document
    plans = [plan_case(config, base, index) for index in range(cases)]
    scenarios = [case_scenario(base, config, p['inputs'], p['noise_seed'], plan_timing(p), i)
                 for i, p in enumerate(plans)]
    before = peak_mib(resource.RUSAGE_SELF)
    start = time.perf_counter()
    if runner == 'run_batch':
        run_batch(scenarios)
    else:
        run_batch_statistics(scenarios)
    return {'seconds': time.perf_counter() - start, 'mib': peak_mib(resource.RUSAGE_SELF),
            'mib_before': before, 'samples': cases * scenarios[0].plant.n_samples}


def in_child(*arguments: str) -> dict[str, float]:
    """Run this script with ``arguments`` in a fresh process; return its JSON answer."""
    result = subprocess.run([sys.executable, __file__, *arguments], capture_output=True,
                            text=True, check=False)
    if result.returncode != 0:
        raise SystemExit(result.stderr)
    answer: dict[str, float] = json.loads(result.stdout.strip().splitlines()[-1])
    return answer


def main() -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cases', type=int, default=10_000)
    parser.add_argument('--small', type=int, default=2000)
    parser.add_argument('--chunk', type=int, default=500)
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1)
    parser.add_argument('--child', nargs='+', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        kind, *rest = args.child
        if kind == 'study':
            answer = child_study(rest[0], rest[1], int(rest[2]), int(rest[3]))
        else:
            answer = child_chunk(rest[0], int(rest[1]), rest[2])
        print(json.dumps(answer))
        return
    import numpy as np

    print(f'machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}, numpy '
          f'{np.__version__}, load average {os.getloadavg()[0]:.2f}')
    with tempfile.TemporaryDirectory() as temporary:
        directory = Path(temporary)
        study = str(bench_study_file(directory, args.chunk))
        chunk = {runner: in_child('--child', 'chunk', study, str(args.chunk), runner)
                 for runner in ('run_batch', 'streaming')}
        for cases in (args.small, args.cases):
            result = in_child('--child', 'study', study, str(directory / f'out{cases}'),
                              str(cases), str(args.workers))
            rate = result['samples'] / result['wall_seconds']
            print(f'(a) dr-study, {cases:,} cases x 50 s at 1 kHz, {args.workers} workers, '
                  f'chunks of {args.chunk}: {result["wall_seconds"]:.1f} s '
                  f'({rate:,.3g} case-samples/s; target <= 180 s for 10,000); peak RSS '
                  f'{result["main_mib"]:.0f} MiB main, {result["worker_mib"]:.0f} MiB largest '
                  f'worker; {result["stable"]} stable, {result["unstable"]} unstable, '
                  f'{result["marginal"]} marginal, {result["converged"]} converged')
    scale = args.cases / args.chunk / args.workers
    for runner, label in (('run_batch', 'baseline run_batch (full records)'),
                          ('streaming', 'streaming runner')):
        figures = chunk[runner]
        print(f'(b) {label}, one chunk of {args.chunk} cases x 50 s in one process: '
              f'{figures["seconds"]:.1f} s ({figures["samples"] / figures["seconds"]:,.3g} '
              f'case-samples/s), peak RSS {figures["mib"]:.0f} MiB '
              f'({figures["mib_before"]:.0f} MiB before the run); scaled to '
              f'{args.cases:,} cases on {args.workers} cores: {figures["seconds"] * scale:.0f} s '
              '(no labels)')


if __name__ == '__main__':
    main()
