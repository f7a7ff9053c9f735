"""Soak benchmark: the README's main job N times in a row on a loaded machine.

Each run is the first command of the README, as a user types it
(``dr-experiment config/paper_sim.yaml --out DIR``: three node processes, the recorder,
the monitor, the report), with ``--load`` busy loops (default 2, one per core of the
2-core machine) running beside it the whole time. A run passes when

* its exit code is 0;
* its ``summary.json`` equals ``dr-simulate``'s (run in the same session, offline, as the
  baseline) number for number, the ``run`` block (timings, domain) aside;
* its bag holds every sample with x_p, x_a bit for bit those of the offline run, and
  every command with the offline run's u.

Prints one line per run (exit code, wall time of the whole command, of the loop, of the
start-up, equality) and the totals; exits 1 if any run failed.

Run: .venv/bin/python bench/bench_soak.py [--runs 10] [--load 2] [--scenario FILE]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
BUSY_LOOP = 'while True: pass'


def without_run(summary: dict[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in summary.items() if key != 'run'}


def bag_matches(bag: Path, offline: Any) -> str:
    """'' if the bag holds the offline run's samples and commands bit for bit."""
    from dr_adaptation.bag import read_run

    run = read_run(bag)
    n = offline.x_p.size
    keep = run.sample < n
    if not np.array_equal(run.sample[keep], np.arange(n)):
        return f'{int(keep.sum())} of {n} samples in the bag'
    if not (np.array_equal(run.x_p[keep], offline.x_p)
            and np.array_equal(run.x_a[keep], offline.x_a)):
        return 'x_p or x_a differ from the offline run'
    commands = run.commands
    if commands is None:
        return 'no commands in the bag'
    chosen = commands['sample'] < n
    samples, first = np.unique(commands['sample'][chosen], return_index=True)
    if samples.size != n:
        return f'{samples.size} of {n} commands in the bag'
    if not np.array_equal(commands['u'][chosen][first], offline.u):
        return 'u differs from the offline run'
    return ''


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=10)
    parser.add_argument('--load', type=int, default=2, help='busy loops beside the runs')
    parser.add_argument('--scenario', default=str(ROOT / 'config' / 'paper_sim.yaml'))
    args = parser.parse_args()

    from dr_adaptation.runner import run_scenario
    from dr_adaptation.scenario import load_scenario

    work = Path(tempfile.mkdtemp(prefix='dr-soak-'))
    started = time.perf_counter()
    subprocess.run([str(BIN / 'dr-simulate'), args.scenario, '--out', str(work / 'offline'),
                    '--no-plots'], check=True, capture_output=True)
    baseline = without_run(json.loads((work / 'offline' / 'summary.json').read_text()))
    offline = run_scenario(load_scenario(args.scenario))
    print(f'baseline: dr-simulate {args.scenario} in {time.perf_counter() - started:.1f} s '
          f'(offline, same session)')
    loops = [subprocess.Popen([sys.executable, '-c', BUSY_LOOP]) for _ in range(args.load)]
    failures = 0
    walls: list[float] = []
    try:
        print(f'{args.runs} runs of dr-experiment with {args.load} busy loops beside them')
        print(f'{"run":>4} {"rc":>3} {"wall s":>7} {"loop s":>7} {"start s":>8}  result')
        for index in range(args.runs):
            out = work / f'run{index}'
            began = time.perf_counter()
            result = subprocess.run([str(BIN / 'dr-experiment'), args.scenario, '--out',
                                     str(out), '--quiet', '--no-plots'],
                                    capture_output=True, text=True, check=False)
            wall = time.perf_counter() - began
            walls.append(wall)
            verdict = ''
            loop = startup = float('nan')
            if result.returncode != 0:
                tail = (result.stderr or result.stdout).strip().splitlines()[-1:]
                verdict = f'exit code {result.returncode}: {" ".join(tail)}'
            else:
                summary = json.loads((out / 'summary.json').read_text())
                loop = summary['run']['loop_wall_seconds']
                startup = summary['run']['startup_seconds']
                if without_run(summary) != baseline:
                    verdict = "summary.json differs from dr-simulate's"
                else:
                    verdict = bag_matches(out / 'bag', offline)
            failures += bool(verdict)
            print(f'{index:>4} {result.returncode:>3} {wall:7.1f} {loop:7.2f} {startup:8.2f}  '
                  f'{verdict or "equal to dr-simulate, bit for bit"}', flush=True)
    finally:
        for loop_process in loops:
            loop_process.kill()
            loop_process.wait()
    print(f'{args.runs - failures} of {args.runs} runs succeeded; wall time per run '
          f'{min(walls):.1f}-{max(walls):.1f} s (median {float(np.median(walls)):.1f} s); '
          f'outputs in {work}')
    return 1 if failures else 0


if __name__ == '__main__':
    raise SystemExit(main())
