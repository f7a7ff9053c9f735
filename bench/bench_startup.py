"""Start-up benchmark: where the main job's first seconds go, against the 1.5 s target.

Runs the main job (``dr-experiment SCENARIO --out DIR``: the three node processes, the
recorder, the monitor, the report) ``--runs`` times with ``DR_STARTUP_TRACE`` set, so the
tool and every node process mark their phases (:mod:`dr_common.startup_trace`) on the
machine's one monotonic clock, and prints per phase the median and range over the runs:

* command start -> the node processes spawned (the tool's imports, the scenario, the
  choice of a free ROS domain);
* per node: spawned -> its imports done -> ``rclpy.init`` -> its node constructed;
* the last node constructed -> the plant's peers matched (discovery) -> the first
  sample at the monitor;
* the start-up figure of ``summary.json`` (``run.startup_seconds``: from the tool's
  start-up clock, just before the nodes are spawned, to the first sample), against
  the 1.5 s target, and from the command's start to the first sample.

``--baseline REV`` measures the same in the same session with the code of git
revision ``REV`` (its ``src/`` exported with ``git archive`` into a temporary directory
and put first on ``PYTHONPATH``, so the same venv, console scripts and built messages
run that revision's Python), run after run alternately with the working tree's. A
revision without the marks gives only what its logs and summary say: each node's first
log line (its node constructed), the plant's "peers matched" and ``startup_seconds``.
The scenario's duration is shortened (``--duration``, default 10 s): the start-up does
not depend on it, and the runs are quicker. The load average is printed with each run.

Run: .venv/bin/python bench/bench_startup.py [--runs 5] [--baseline REV] [--no-record]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
TARGET_S = 1.5  #: [s] issue 11 item 8: start-up of the separate-process main job
#: The node processes, in the order the tool spawns them (the recorder first).
NODES = ('recorder', 'dr_controller', 'adaptation_supervisor', 'plant_sim')
#: The source trees put on PYTHONPATH for a baseline revision.
PACKAGE_DIRS = ('src/dr_interfaces/python', 'src/dr_controller', 'src/dr_plant_sim',
                'src/dr_adaptation')
_LOG_STAMP = re.compile(r'^\[\w+\] \[(\d+\.\d+)\] \[[\w.]+\]: (.*)$')


def export_revision(revision: str, into: Path) -> Path:
    """Export ``revision``'s tree into ``into`` (git archive); return the directory."""
    into.mkdir(parents=True)
    archive = subprocess.run(['git', '-C', str(ROOT), 'archive', revision, 'src', 'config'],
                             check=True, capture_output=True).stdout
    subprocess.run(['tar', '-x', '-C', str(into)], input=archive, check=True)
    return into


def stale_bytecode(tree: Path) -> tuple[int, int]:
    """(modules of ``tree``/src without fresh bytecode, modules): what a process compiles.

    Where ``PYTHONDONTWRITEBYTECODE`` is set, Python never writes it: each process
    compiles every such module it imports (scripts/setup.sh byte-compiles src/).
    """
    import importlib.util

    sources = [path for path in (tree / 'src').rglob('*.py') if 'test' not in path.parts]
    stale = 0
    for path in sources:
        cached = Path(importlib.util.cache_from_source(str(path)))
        if not cached.exists() or cached.stat().st_mtime < path.stat().st_mtime:
            stale += 1
    return stale, len(sources)


def log_lines(path: Path) -> list[tuple[float, str]]:
    """(system time, text) of each rcutils log line of a node's log."""
    lines = []
    if path.exists():
        for line in path.read_text(encoding='utf-8', errors='replace').splitlines():
            match = _LOG_STAMP.match(line)
            if match:
                lines.append((float(match.group(1)), match.group(2)))
    return lines


def one_run(tree: Path | None, scenario: str, out: Path, duration: float,
            record: bool) -> dict[str, Any]:
    """Run the main job once; return its phases [s from the command's start]."""
    trace = out.with_suffix('.trace.jsonl')
    env = dict(os.environ, DR_STARTUP_TRACE=str(trace))
    if tree is not None:
        paths = [str(tree / part) for part in PACKAGE_DIRS]
        env['PYTHONPATH'] = os.pathsep.join([*paths, env.get('PYTHONPATH', '')]).rstrip(
            os.pathsep)
    command = [str(BIN / 'dr-experiment'), scenario, '--out', str(out), '--quiet',
               '--set', f'plant_sim.duration={duration:g}']
    if not record:
        command.append('--no-record')
    load = os.getloadavg()[0]
    wall0, t0 = time.time(), time.monotonic()
    result = subprocess.run(command, env=env, capture_output=True, text=True, check=False)
    phases: dict[str, Any] = {'rc': result.returncode, 'load': load,
                              'total': time.monotonic() - t0}
    if result.returncode != 0:
        phases['error'] = (result.stderr or result.stdout).strip().splitlines()[-3:]
    from dr_common.startup_trace import read_marks

    for item in read_marks(trace):
        key = (item['who'], item['event'])
        phases.setdefault(key, item['t'] - t0)  # the first of each (one process each)
        phases.setdefault(('cpu', *key), item.get('cpu', float('nan')))
    summary = out / 'summary.json'
    if summary.exists():
        phases['startup_seconds'] = json.loads(summary.read_text())['run']['startup_seconds']
    for name in NODES:
        lines = log_lines(out / 'logs' / f'{name}.log')
        if lines:
            phases[(name, 'first log line')] = lines[0][0] - wall0
        for stamp, text in lines:
            if text.startswith('peers matched'):
                phases[(name, 'peers matched (log)')] = stamp - wall0
    return phases


def spans(run: dict[str, Any]) -> dict[str, float]:
    """Return the phases of one run as durations, by row name (those the run has)."""
    rows: dict[str, float] = {}

    def between(name: str, start: Any, end: Any) -> None:
        a = 0.0 if start == 'command' else run.get(start)
        b = run.get(end)
        if a is not None and b is not None:
            rows[name] = b - a

    tool = 'dr-experiment'
    # The tool's own steps, in the order of its marks (a revision that imports rclpy
    # before choosing the domain has its rows in that order).
    steps = sorted((run[(tool, event)], event) for event in (
        'imports done', 'scenario loaded', 'rclpy imported', 'domain chosen',
        'nodes spawned', 'monitor constructed') if (tool, event) in run)
    previous: Any = 'command'
    for _, event in steps:
        between(f'tool: {"command" if previous == "command" else previous[1]} -> {event}',
                previous, (tool, event))
        previous = (tool, event)
    between('command -> nodes spawned', 'command', (tool, 'nodes spawned'))
    for name in NODES:
        spawn = (tool, f'spawn {name}')
        between(f'{name}: spawn -> imports done', spawn, (name, 'imports done'))
        between(f'{name}: imports -> rclpy.init', (name, 'imports done'),
                (name, 'rclpy initialised'))
        between(f'{name}: rclpy.init -> constructed', (name, 'rclpy initialised'),
                (name, 'nodes constructed'))
    spawned = [name for name in NODES if (tool, f'spawn {name}') in run]
    constructed = [run[(name, 'nodes constructed')] for name in spawned
                   if (name, 'nodes constructed') in run]
    matched = run.get(('plant_sim', 'peers matched'))
    if spawned and len(constructed) == len(spawned) and matched is not None:
        rows['last constructed -> peers matched'] = matched - max(constructed)
    between('peers matched -> first sample', ('plant_sim', 'peers matched'),
            (tool, 'first sample'))
    between('spawn -> first sample', (tool, 'spawn recorder')
            if (tool, 'spawn recorder') in run else (tool, 'spawn dr_controller'),
            (tool, 'first sample'))
    between('command -> first sample', 'command', (tool, 'first sample'))
    # From the logs and the summary (a revision without the marks has these too).
    for name in NODES:
        between(f'command -> {name} first log line (log)', 'command',
                (name, 'first log line'))
    between('command -> peers matched (log)', 'command', ('plant_sim', 'peers matched (log)'))
    if 'startup_seconds' in run:
        rows['START-UP (summary: clock start -> first sample)'] = run['startup_seconds']
    between('first sample -> results written', (tool, 'first sample'),
            (tool, 'results written'))
    between('results written -> report written', (tool, 'results written'),
            (tool, 'report written'))
    rows['command -> exit (whole job)'] = run['total']
    # CPU time [s] of each process (every thread, from its start) at its marks.
    cpu_rows = [(f'CPU {name}: at imports done', ('cpu', name, 'imports done'))
                for name in NODES]
    cpu_rows += [(f'CPU {name}: at constructed', ('cpu', name, 'nodes constructed'))
                 for name in NODES]
    cpu_rows += [('CPU dr-experiment: at nodes spawned', ('cpu', tool, 'nodes spawned')),
                 ('CPU dr-experiment: at first sample', ('cpu', tool, 'first sample'))]
    for name, key in cpu_rows:
        if key in run:
            rows[name] = run[key]
    keys = [('cpu', name, 'nodes constructed') for name in spawned]
    if spawned and all(key in run for key in keys) and ('cpu', tool, 'first sample') in run:
        rows['CPU all processes: constructed + tool at first sample'] = sum(
            run[key] for key in keys) + run[('cpu', tool, 'first sample')]
    return rows


def table(label: str, runs: list[dict[str, Any]]) -> None:
    """Print median [min - max] of each row over ``runs``."""
    per_run = [spans(run) for run in runs]
    names: list[str] = []
    for rows in per_run:
        names += [name for name in rows if name not in names]
    print(f'\n{label}: {len(runs)} runs, load average {min(r["load"] for r in runs):.2f}-'
          f'{max(r["load"] for r in runs):.2f}, exit codes {[r["rc"] for r in runs]}')
    print(f'  {"phase":58s} {"median":>7s}  {"min":>6s} - {"max":<6s} [s]')
    for name in names:
        values = [rows[name] for rows in per_run if name in rows]
        print(f'  {name:58s} {statistics.median(values):7.3f}  {min(values):6.3f} - '
              f'{max(values):<6.3f}' + ('' if len(values) == len(runs)
                                        else f' ({len(values)} runs)'))
    startups = [r['startup_seconds'] for r in runs if 'startup_seconds' in r]
    if startups:
        met = sum(s <= TARGET_S for s in startups)
        print(f'  start-up (summary) median {statistics.median(startups):.2f} s, max '
              f'{max(startups):.2f} s: within the {TARGET_S:g} s target in {met} of '
              f'{len(startups)} runs')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=5, help='runs per variant')
    parser.add_argument('--baseline', metavar='REV', default=None,
                        help='also run git revision REV, alternately (e.g. the base commit)')
    parser.add_argument('--scenario', default='config/paper_sim.yaml',
                        help='relative to the tree that runs it')
    parser.add_argument('--duration', type=float, default=10.0,
                        help='plant_sim.duration of the runs [s]')
    parser.add_argument('--no-record', action='store_true', help='no recorder (--no-record)')
    parser.add_argument('--compile-baseline', action='store_true',
                        help="byte-compile the baseline's src/ (as scripts/setup.sh now does "
                        'for the working tree); default: as exported, no bytecode')
    args = parser.parse_args()

    work = Path(tempfile.mkdtemp(prefix='dr-startup-'))
    head = subprocess.run(['git', '-C', str(ROOT), 'rev-parse', '--short', 'HEAD'],
                          capture_output=True, text=True, check=False).stdout.strip()
    dirty = subprocess.run(['git', '-C', str(ROOT), 'status', '--porcelain', '--', 'src'],
                           capture_output=True, text=True, check=False).stdout.strip()
    variants: list[tuple[str, Path | None, Path]] = [
        (f'working tree ({head}{", modified" if dirty else ""})', None, ROOT)]
    if args.baseline is not None:
        tree = export_revision(args.baseline, work / 'baseline')
        if args.compile_baseline:
            subprocess.run([sys.executable, '-m', 'compileall', '-q', str(tree / 'src')],
                           check=True, capture_output=True)
        variants.append((f'baseline {args.baseline}', tree, tree))
    print(f'bench_startup: {args.scenario}, duration {args.duration:g} s, '
          f'{"no recorder" if args.no_record else "with the recorder"}, {args.runs} runs '
          f'per variant, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}')
    print(f'  PYTHONDONTWRITEBYTECODE={os.environ.get("PYTHONDONTWRITEBYTECODE", "")!r}; '
          + '; '.join(f'{label}: {stale} of {total} modules of src/ without fresh bytecode'
                      for label, _, base in variants
                      for stale, total in [stale_bytecode(base)]))
    results: dict[str, list[dict[str, Any]]] = {label: [] for label, _, _ in variants}
    for index in range(args.runs):
        for number, (label, tree, base) in enumerate(variants):
            out = work / f'run{index}-{number}'
            run = one_run(tree, str(base / args.scenario), out, args.duration,
                          not args.no_record)
            results[label].append(run)
            startup = run.get('startup_seconds', float('nan'))
            print(f'  run {index + 1} {label}: exit {run["rc"]}, start-up {startup:.2f} s, '
                  f'whole job {run["total"]:.1f} s, load average {run["load"]:.2f}'
                  + (f' ({run["error"]})' if 'error' in run else ''), flush=True)
    for label, runs in results.items():
        table(label, runs)
    print(f'\nload average at the end {os.getloadavg()[0]:.2f}; outputs in {work}')
    return 0 if all(r['rc'] == 0 for runs in results.values() for r in runs) else 1


if __name__ == '__main__':
    raise SystemExit(main())
