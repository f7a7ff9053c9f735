"""``dr-study STUDY.yaml --out DIR``: the robustness study, offline, no ROS.

Draws ``--cases`` random cases of the study file's family (real plant, nominal errors,
actuator errors), labels each from its spectra, runs them in vectorised chunks on
local worker processes or a Dask cluster (``--scheduler``) and writes
``DIR/study.json`` (the counts), ``DIR/cases.csv`` (one row per case), the figures
``DIR/convergence_map.png``, ``DIR/reduction_histogram.png``, ``DIR/steps_to_99.png``
and the chunk results ``DIR/chunks/``. A rerun with the same ``--out`` resumes.
"""

from __future__ import annotations

import argparse
import os
import resource
from collections.abc import Sequence
from pathlib import Path

from .common import fail, output_dir, write_json


def _workers(text: str) -> int:
    value = int(text)
    if value < 0:
        msg = f'must be >= 0 (got {value})'
        raise argparse.ArgumentTypeError(msg)
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``dr-study``."""
    parser = argparse.ArgumentParser(prog='dr-study', description=__doc__.splitlines()[0])
    parser.add_argument('study', help='study file (YAML), e.g. config/study_robustness.yaml')
    parser.add_argument('--out', required=True, help='output directory')
    parser.add_argument('--cases', type=int, help="number of cases (default: the file's)")
    parser.add_argument('--seed', type=int, help="seed (default: the file's)")
    parser.add_argument('--workers', type=_workers, default=None,
                        help='local worker processes (default: os.cpu_count(); 0: this '
                        'process)')
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='run the chunks on a Dask scheduler, e.g. tcp://host:8786')
    parser.add_argument('--restart', action='store_true',
                        help='discard the chunks of another study found in --out')
    parser.add_argument('--no-progress', action='store_true', help='no progress bars')
    args = parser.parse_args(argv)
    from ..study.config import StudyError, load_study

    try:
        study = load_study(args.study, cases=args.cases, seed=args.seed)
    except StudyError as err:
        fail(str(err))
    out = output_dir(args.out)
    from ..study.execute import run_study
    from ..study.figures import write_figures
    from ..study.outputs import study_summary, write_cases_csv

    try:
        run = run_study(study, out, args.workers, args.scheduler,
                        progress=not args.no_progress, restart=args.restart)
    except StudyError as err:
        fail(str(err))
    config = study.config
    summary = study_summary(run.outcomes, config, run.wall_seconds)
    write_json(out / 'study.json', summary)
    write_cases_csv(out / 'cases.csv', run.outcomes, config.schedule.steps)
    write_figures(out, run.outcomes, config)
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    workers = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f'dr-study: {summary["cases"]} cases ({summary["stable"]} stable, '
          f'{summary["unstable"]} unstable, {summary["marginal"]} marginal) in '
          f'{run.wall_seconds:.1f} s; {run.chunks} chunks ({run.reused} reused), '
          f'{run.simulated_samples:,} case-samples simulated; peak RSS {own:.0f} MiB here, '
          f'{workers:.0f} MiB in the largest worker')
    print(f'dr-study: {summary["converged"]} converged, {summary["false_stops"]} false stops, '
          f'{summary["missed_divergences"]} missed divergences, {summary["late_stops"]} '
          f'late stops -> {os.fspath(Path(out) / "study.json")}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
