"""``dr-simulate SCENARIO.yaml --out DIR``: the experiment offline, no ROS.

Runs the schedule (passive absorber, nominal DR from ``schedule.dr_on_time``,
corrections from ``schedule.correction_start_time``), then writes ``DIR/summary.json``
and the figures ``DIR/spectra.png`` (Fig. 3 analog) and ``DIR/time_histories.png``
(Fig. 4 analog).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

from ..scenario import ScenarioError, load_scenario
from .common import fail, nominal_sets, output_dir
from .report_text import write_results


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``dr-simulate``."""
    parser = argparse.ArgumentParser(prog='dr-simulate', description=__doc__.splitlines()[0])
    parser.add_argument('scenario', help='scenario file (ROS 2 parameter file)')
    parser.add_argument('--out', required=True, help='output directory')
    parser.add_argument('--set', action='append', default=[], metavar='NODE.NAME=VALUE',
                        help='override a parameter, e.g. adaptation_supervisor.correction.'
                        'strategy=single_step (repeatable)')
    parser.add_argument('--nominal-from', metavar='DIR', default=None,
                        help='the nominal values identified by dr-identify into DIR '
                        '(DIR/identified.json); --set items still win')
    parser.add_argument('--no-plots', action='store_true', help='write summary.json only')
    args = parser.parse_args(argv)
    from ..runner import check_record_fits, run_scenario

    try:
        scenario = load_scenario(args.scenario, nominal_sets(args.nominal_from, args.set))
        check_record_fits(scenario)
    except ScenarioError as err:
        fail(str(err))
    out = output_dir(args.out)
    # What the decisions import on first use, so that compute_seconds is the run's own
    # time.
    from ..supervisor import import_decision_modules

    import_decision_modules(scenario.supervisor)

    started = time.perf_counter()
    record = run_scenario(scenario)
    elapsed = time.perf_counter() - started
    print(f'dr-simulate: {record.time.size} samples of {scenario.source} in {elapsed:.3f} s')
    write_results(out, scenario, record, {
        'tool': 'dr-simulate', 'scenario': scenario.source, 'samples': int(record.time.size),
        'compute_seconds': elapsed}, plots=not args.no_plots)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
