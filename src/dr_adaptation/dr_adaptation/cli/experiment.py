"""``dr-experiment SCENARIO.yaml --out DIR``: the experiment through the ROS 2 node graph.

Starts ``plant_sim``, ``dr_controller``, ``adaptation_supervisor`` and the ``recorder``
as separate processes (as ``ros2 run`` would) in an isolated ROS domain with
localhost-only discovery, shows progress while they run, stops them at the end or on
Ctrl-C, and writes ``DIR/summary.json`` and the figures from what went over the topics
(the same files as ``dr-simulate``), the bag ``DIR/bag`` and its report ``DIR/report``
(``dr-report``, from the bag alone). ``--in-process`` runs the nodes in this process.
``--plant rig`` runs ``hardware_bridge`` (with ``dr_controller``'s law in its receive
loop, ``rig_loop``, unless ``--rig-layout topics`` or ``separate``) against a real-time
target or, with ``--emulator``, ``dr-rig-emulator``, and drives the bridge's lifecycle
(configure, activate; deactivate and cleanup if the run ends with it still running);
``--rt-priority`` and the ``--*-cpus`` options apply SCHED_FIFO and CPU pinning to the
loop; the supervisor, the recorder and this command's monitor run at niceness +10
(``--observer-nice``).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from dr_common.startup_trace import mark

from ..scenario import ScenarioError, load_scenario
from .common import fail, nominal_sets, output_dir

if TYPE_CHECKING:
    from ..experiment import Progress

#: Exit code of a run that finished but did not control as configured (a pair never
#: set, the DR never switched on, a safety stop not applied): summary.json says why.
EXIT_CONTROL_FAILED = 5


def _progress_printer() -> Callable[[Progress], None]:
    tty = sys.stdout.isatty()
    last = [0.0]

    def show(p: Progress) -> None:
        now = time.monotonic()
        if not tty and now - last[0] < 5.0:
            return
        last[0] = now
        speed = p.sim_time / p.wall_time if p.wall_time > 0 else float('nan')
        line = (f'  t = {p.sim_time:6.2f} s ({100 * (p.sample + 1) / p.n_samples:5.1f} %), '
                f'{speed:5.1f}x real time, RMS(x_p) {p.rms_x_p:.2e} m, step {p.step}, '
                f'{p.state}')
        print(('\r' + line + '   ') if tty else line, end='' if tty else '\n', flush=True)

    return show


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``dr-experiment``."""
    mark('dr-experiment', 'imports done')
    parser = argparse.ArgumentParser(prog='dr-experiment',
                                     description=__doc__.splitlines()[0])
    parser.add_argument('scenario', help='scenario file (ROS 2 parameter file)')
    parser.add_argument('--out', required=True, help='output directory')
    parser.add_argument('--set', action='append', default=[], metavar='NODE.NAME=VALUE',
                        help='override a parameter (repeatable)')
    parser.add_argument('--nominal-from', metavar='DIR', default=None,
                        help='the nominal values identified by dr-identify into DIR '
                        '(DIR/identified.json); --set items still win')
    parser.add_argument('--in-process', action='store_true',
                        help='run all nodes in this process on one executor')
    parser.add_argument('--domain-id', type=int, default=None,
                        help='ROS domain of the run '
                             '(default: one in 1..101 where no other DDS participant runs)')
    parser.add_argument('--no-plots', action='store_true', help='write summary.json only')
    parser.add_argument('--no-record', action='store_true',
                        help='no bag (and so no report from it)')
    parser.add_argument('--plant', choices=('sim', 'rig'), default='sim',
                        help='sim: plant_sim in lockstep (default); rig: hardware_bridge to a '
                        'real-time target on wall-clock time (plant_sim.mode realtime)')
    parser.add_argument('--emulator', action='store_true',
                        help='with --plant rig: also start dr-rig-emulator with the scenario')
    parser.add_argument('--rig-ports', nargs=2, type=int, default=(47000, 47001),
                        metavar=('LISTEN', 'TARGET'),
                        help='UDP ports: the bridge listens on LISTEN, the target on TARGET')
    parser.add_argument('--rig-layout', choices=('in_loop', 'topics', 'separate'),
                        default='in_loop',
                        help='with --plant rig: in_loop (the default, the fastest): the '
                        "controller's law on hardware_bridge's receive thread (rig_loop); "
                        'topics: the two nodes in one process over topics; separate: two '
                        'processes')
    parser.add_argument('--rt-priority', type=int, default=0, metavar='N',
                        help='with --plant rig: run the loop under SCHED_FIFO priority N '
                        '(1-98, the emulator at N + 1; needs root or CAP_SYS_NICE); 0 = off')
    parser.add_argument('--observer-nice', type=int, default=None, metavar='N',
                        help='with --plant rig: start the supervisor and the recorder at '
                        'niceness N (0-19; default 10), and this command once the loop '
                        'runs, so that the loop and the emulator get the CPU first; 0 = '
                        'all at the same niceness')
    parser.add_argument('--loop-cpus', default='', metavar='LIST',
                        help='with --plant rig: pin the loop process(es) to these CPUs '
                        '(taskset list, e.g. 0)')
    parser.add_argument('--emulator-cpus', default='', metavar='LIST',
                        help='with --emulator: pin the emulator to these CPUs (e.g. 1)')
    parser.add_argument('--quiet', action='store_true', help='no progress line')
    args = parser.parse_args(argv)
    if args.domain_id is not None and not 0 <= args.domain_id <= 101:
        fail(f'--domain-id must be between 0 and 101 (got {args.domain_id})')
    from ..runner import check_record_fits

    try:
        scenario = load_scenario(args.scenario, nominal_sets(args.nominal_from, args.set))
        check_record_fits(scenario)  # the monitor keeps the whole run
    except ScenarioError as err:
        fail(str(err))
    mark('dr-experiment', 'scenario loaded')
    wanted = 'lockstep' if args.plant == 'sim' else 'realtime'
    if scenario.plant.mode != wanted:
        fail(f'{scenario.source}: plant_sim.mode is {scenario.plant.mode!r}; --plant '
             f'{args.plant} needs {wanted!r} (set plant_sim.mode={wanted})')
    if args.in_process and args.plant == 'rig':
        fail('--in-process runs the simulated plant; a rig needs separate processes')
    if args.emulator and args.plant != 'rig':
        fail('--emulator goes with --plant rig')
    for port in args.rig_ports:
        if not 1024 <= port <= 65535:
            fail(f'--rig-ports must be between 1024 and 65535 (got {port})')
    if args.plant != 'rig' and (args.rt_priority or args.loop_cpus or args.emulator_cpus
                                or args.observer_nice is not None):
        fail('--rt-priority, --observer-nice, --loop-cpus and --emulator-cpus go with '
             '--plant rig')
    if args.emulator_cpus and not args.emulator:
        fail('--emulator-cpus goes with --emulator (a real target is not pinned from here)')
    if not 0 <= args.rt_priority <= 98:
        fail(f'--rt-priority must be 0 (off) or between 1 and 98 (got {args.rt_priority})')
    observer_nice = 10 if args.observer_nice is None else args.observer_nice
    if not 0 <= observer_nice <= 19:
        fail(f'--observer-nice must be between 0 and 19 (got {observer_nice})')
    from ..experiment import ExperimentError, RigSettings, check_realtime, run_experiment

    rig = None
    if args.plant == 'rig':
        listen_port, target_port = args.rig_ports  # nargs=2
        rig = RigSettings(listen_port, target_port, start_emulator=args.emulator,
                          layout=args.rig_layout, priority=args.rt_priority,
                          observer_nice=observer_nice, monitor_nice=True,
                          loop_cpus=args.loop_cpus, emulator_cpus=args.emulator_cpus)
        try:
            check_realtime(rig)  # before anything starts or is written
        except ExperimentError as err:
            fail(str(err))
    out = output_dir(args.out)

    layout = 'in one process' if args.in_process else 'as separate processes'
    if args.plant == 'rig':
        layout += {'in_loop': ", dr_controller's law in hardware_bridge's loop (rig_loop)",
                   'topics': ', hardware_bridge and dr_controller composed (rig_loop, topics)',
                   'separate': ''}[args.rig_layout]
        if args.rt_priority:
            layout += f', SCHED_FIFO {args.rt_priority}'
        if observer_nice:
            layout += f', supervisor, recorder and monitor at nice +{observer_nice}'
    bag = None if args.no_record else out / 'bag'
    print(f'dr-experiment: {scenario.source}, nodes {layout}')
    try:
        result = run_experiment(scenario, out, in_process=args.in_process,
                                progress=None if args.quiet else _progress_printer(),
                                domain_id=args.domain_id, bag=bag, rig=rig)
    except ExperimentError as err:
        print()
        fail(f'the experiment failed: {err}', code=1)
    except KeyboardInterrupt:
        print('\ndr-experiment: interrupted; every node it started was stopped')
        return 130
    record = result.record
    if sys.stdout.isatty() and not args.quiet:
        print()
    if result.monitor_gap:
        # The monitor is an observer: what it missed, the recorder may have.
        from ..experiment import record_from_bag

        whole = None if bag is None else record_from_bag(bag, scenario.plant.n_samples)
        if whole is None:
            fail(f'the experiment failed: {result.monitor_gap}, and '
                 + ('there is no bag' if bag is None else f'the bag {bag} is not whole either'),
                 code=1)
        print(f'dr-experiment: {result.monitor_gap}; the summary is made from the bag, '
              'which holds every sample, command and decision')
        record = whole
    # Imported after the run: nothing of it is needed before the nodes start.
    from ..verdict import control_failures, scheduled_dr_on_sample
    from .report_text import write_results

    failures = control_failures(record, scheduled_dr_on_sample(
        scenario.supervisor, scenario.plant.n_samples))
    seconds = result.wall_time
    print(f'dr-experiment: {record.time.size} samples in {seconds:.2f} s of wall time '
          f'({record.time.size / seconds:.0f} samples/s, '
          f'{record.time[-1] / seconds:.1f}x real time; start-up {result.startup_time:.1f} s, '
          f'ROS domain {result.domain_id})')
    write_results(out, scenario, record, {
        'tool': 'dr-experiment', 'scenario': scenario.source, 'samples': int(record.time.size),
        'layout': 'in-process' if args.in_process else 'processes',
        'loop_wall_seconds': seconds, 'startup_seconds': result.startup_time,
        'samples_per_second': record.time.size / seconds, 'ros_domain_id': result.domain_id,
        'control_failures': failures},
        plots=not args.no_plots)
    mark('dr-experiment', 'results written')
    bag_failure = ''
    if bag is not None:
        from ..experiment import record_from_bag
        from . import report

        # In lockstep every sample and command is in the bag; a rig's UDP may lose some.
        if (args.plant == 'sim' and not result.monitor_gap
                and record_from_bag(bag, scenario.plant.n_samples) is None):
            bag_failure = (f'the bag {bag} does not hold every sample and command of the run '
                           '(see logs/recorder.log); the summary, made from the monitor, is whole')

        print(f'dr-experiment: bag {bag}; its report (dr-report):')
        report_argv = [str(bag), '--out', str(out / 'report')]
        report.main([*report_argv, '--no-plots'] if args.no_plots else report_argv)
        mark('dr-experiment', 'report written')
    if bag_failure:
        print(f'dr-experiment: FAILED: {bag_failure}', file=sys.stderr)
        return 1
    if failures:
        # The run finished, but it was not the control its scenario configured.
        for failure in failures:
            print(f'dr-experiment: FAILED: {failure}', file=sys.stderr)
        return EXIT_CONTROL_FAILED
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
