"""``dr-replay BAG [--set NODE.NAME=VALUE ...] --out DIR``: the supervisor again, offline.

Re-runs the supervisor core on the samples recorded in BAG, event by event as the node
does, with the scenario stored in the bag directory (``scenario.yaml``, or
``--scenario``) and the overrides. Without overrides it must reproduce every recorded
decision bit for bit (exit code 1 if it does not); with overrides it reports what the
supervisor would have decided, and from which sample on the recorded data were produced
under a different pair. Writes ``DIR/replay.json`` and prints a comparison table.
No ROS needed.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..recording.errors import BagError
from ..recording.reader import contiguous_samples, read_run, read_scenario
from ..replay import DIVERGENCE_NOTE, ReplayResult, compare, decision_dict, replay_decisions
from ..supervisor import Decision, EventKind
from .common import fail, output_dir, write_json


def _value(decision: Decision | None, name: str) -> str:
    if decision is None:
        return '-'
    value = getattr(decision, name)
    if name == 'state':
        return str(value.name.lower())
    if name == 'delay':
        return f'{value * 1e3:.6g}'
    if isinstance(value, float):
        return 'nan' if math.isnan(value) else f'{value:.6g}'
    return str(value)


def _cell(row: Any, name: str) -> str:
    recorded, replayed = _value(row.recorded, name), _value(row.replayed, name)
    if recorded == replayed and name not in row.differences:
        return recorded
    return f'{recorded} -> {replayed}'


def print_table(result: ReplayResult, show_all: bool) -> None:
    """Print the comparison, one line per event (matching monitor events folded unless all)."""
    columns = [('state', 'state'), ('k_hat', 'k^ [N/m]'), ('c_hat', 'c^ [N s/m]'),
               ('dk', 'dk'), ('dc', 'dc'), ('gain', 'g [N/m]'), ('delay', 'tau [ms]')]
    header = f'{"sample":>7} {"event":<10} ' + ' '.join(f'{t:<14}' for _, t in columns)
    print(header + ' match')
    folded = 0
    for row in result.rows:
        either = row.recorded or row.replayed
        assert either is not None
        if not show_all and not row.differences and either.kind is EventKind.MONITOR \
                and not either.pair_changed:
            folded += 1
            continue
        cells = ' '.join(f'{_cell(row, name):<14}' for name, _ in columns)
        match = ('=' if not row.differences else 'differs: ' + ', '.join(row.differences))
        if row.indicative:
            match += ' (indicative)'
        print(f'{row.sample:>7} {either.kind.value:<10} {cells} {match}')
        if row.sample == result.pair_divergence:
            print(f'        ^ pair in force differs from here: {DIVERGENCE_NOTE}')
    if folded:
        print(f'({folded} identical monitor events not shown; --all shows them)')


#: Supervisor parameters of the node only (how it reaches the controller): the replay
#: does not use them.
NODE_ONLY = ('controller_node', 'service_timeout')


def ineffective_overrides(bag: Path, scenario_path: str | None,
                          overrides: Sequence[str]) -> list[str]:
    """Why each of ``overrides`` cannot change the replay ('' entries left out).

    The replay re-runs the supervisor on the recorded samples: the plant and the law
    that produced them (``plant_sim.*``, ``dr_controller.*``) cannot change them, nor
    can the node-only settings; an override that sets the value already in force
    changes nothing either.
    """
    reasons = []
    base, _ = read_scenario(bag, scenario_path, ())
    for item in overrides:
        node, _, rest = item.partition('.')
        name = rest.partition('=')[0]
        if node != 'adaptation_supervisor' or name in NODE_ONLY:
            reasons.append(
                f'--set {item}: the replay re-runs the supervisor on the recorded samples; '
                + ('the plant and the law that produced them cannot be changed'
                   if node != 'adaptation_supervisor' else
                   f'{name} concerns the node only') + ' (use dr-simulate to try it)')
            continue
        if base is not None:
            changed, _ = read_scenario(bag, scenario_path, [item])
            if changed is not None and changed.supervisor == base.supervisor:
                reasons.append(f'--set {item}: changes nothing (the scenario has that value)')
    return reasons


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``dr-replay``."""
    parser = argparse.ArgumentParser(prog='dr-replay', description=__doc__.splitlines()[0])
    parser.add_argument('bag', help='bag directory (recorded by the recorder node)')
    parser.add_argument('--out', required=True, help='output directory')
    parser.add_argument('--set', action='append', default=[], metavar='NODE.NAME=VALUE',
                        help='override a scenario parameter (repeatable)')
    parser.add_argument('--scenario', help='scenario file instead of the one in the bag')
    parser.add_argument('--all', action='store_true', help='show every event in the table')
    args = parser.parse_args(argv)
    try:
        reasons = ineffective_overrides(Path(args.bag), args.scenario, args.set)
        if reasons:
            fail('; '.join(reasons))
        run = read_run(args.bag, scenario_path=args.scenario, overrides=args.set)
        usable = contiguous_samples(run)
    except BagError as err:
        fail(str(err))
    if run.scenario is None:
        fail(f'{run.path}: no scenario.yaml in the bag directory; pass --scenario FILE')
    out = output_dir(args.out)
    scenario = run.scenario
    notes = []
    if usable < run.sample.size:
        notes.append(f'samples are contiguous only up to {usable - 1}; the replay stops there')
    if usable == 0:
        fail(f'{run.path}: the samples do not start at sample 0; nothing to replay')
    replayed = replay_decisions(scenario.supervisor, run.x_p[:usable], run.x_a[:usable],
                                run.excitation[:usable])
    starts = [i for i, s in enumerate(run.statuses) if int(s.event) == 3]
    recorded = run.decisions
    if len(starts) > 1:
        cut = starts[1]
        later = sum(1 for s in run.statuses[cut:] if int(s.event) != 3)
        notes.append(f'the supervisor restarted {len(starts) - 1} time(s); only the '
                     f'{len(recorded) - later} decisions before the first restart are compared')
        recorded = recorded[:len(recorded) - later]
    initial = (scenario.controller.gain, scenario.controller.delay, scenario.controller.enabled)
    result = compare(recorded, replayed, initial_pair=initial, last_sample=usable - 1)
    notes = result.notes + notes
    if starts:
        first = int(run.statuses[starts[0]].next_event_sample)
        replay_first = replayed[0].sample if replayed else -1
        if first != replay_first and not args.set:
            notes.append(f'the recorded START status announced sample {first} as the first '
                         f'event; the replay decided first at {replay_first}')
    fs = run.sample_rate_hz
    divergence = result.pair_divergence
    document = {
        'tool': 'dr-replay',
        'bag': str(run.path),
        'scenario': scenario.source,
        'overrides': list(args.set),
        'samples': int(usable),
        'decisions_recorded': len(recorded),
        'decisions_replayed': len(replayed),
        'reproduced': result.reproduced,
        'first_difference': result.first_difference,
        'pair_divergence': None if divergence is None else {
            'sample': divergence, 'time': divergence / fs, 'message': DIVERGENCE_NOTE},
        'notes': notes,
        'rows': [{'sample': row.sample, 'time': row.sample / fs,
                  'differences': row.differences, 'indicative': row.indicative,
                  'recorded': decision_dict(row.recorded) if row.recorded else None,
                  'replayed': decision_dict(row.replayed) if row.replayed else None}
                 for row in result.rows],
    }
    write_json(out / 'replay.json', document)
    print(f'dr-replay: {run.path}: {usable} samples, {len(recorded)} recorded and '
          f'{len(replayed)} replayed decisions, scenario {scenario.source}'
          + (f' with {", ".join(args.set)}' if args.set else ''))
    print_table(result, args.all)
    for note in notes:
        print(f'note: {note}')
    if result.reproduced:
        print(f'every one of the {len(replayed)} decisions reproduced bit for bit')
    elif result.first_difference is not None:
        print(f'first difference at sample {result.first_difference} '
              f'(t = {result.first_difference / fs:.3f} s)')
    if divergence is not None:
        print(f'pair in force differs from sample {divergence} (t = {divergence / fs:.3f} s) '
              f'on: {DIVERGENCE_NOTE}')
    print(f'wrote {out / "replay.json"}')
    if not args.set and not result.reproduced:
        print('error: without overrides the replay must reproduce the recorded decisions')
        return 1
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
