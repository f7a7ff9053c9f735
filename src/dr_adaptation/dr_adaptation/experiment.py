"""The main job: a scenario through the node graph, end to end.

:func:`run_experiment` starts ``plant_sim``, ``dr_controller`` and
``adaptation_supervisor`` as separate processes (the console scripts a user starts with
``ros2 run``), in a ROS domain of their own with localhost-only discovery, all with the
scenario as their ``--params-file``. A monitor node in this process listens to every
topic, shows progress, and keeps what went over the topics; from that the summary and
the figures are made, exactly as :mod:`dr_adaptation.cli.simulate` makes them from the
offline runner. Every process it started is stopped at the end, on error and on Ctrl-C.
``in_process=True`` runs the same nodes in this process, on one executor.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import yaml
from dr_common.startup_trace import mark

from .runner import RunRecord
from .scenario import Scenario, apply_overrides, scenario_from_document

#: The node processes of an experiment: (package, executable) as for ``ros2 run``.
NODES = (('dr_controller', 'dr_controller'), ('dr_adaptation', 'adaptation_supervisor'),
         ('dr_plant_sim', 'plant_sim'))


#: [s] at most to wait, after the run, for the recorder to catch up and close its bag.
RECORDER_CATCH_UP_S = 120.0
#: [s] After a finished rig run: how long the loop process is given to end by itself
#: (it does once its readers have everything) before it is deactivated and stopped.
LOOP_EXIT_GRACE_S = 5.0


class ExperimentError(RuntimeError):
    """The node graph did not complete the experiment (the message says where)."""


@dataclass
class Progress:
    """What the monitor knows at one moment (passed to the progress callback)."""

    sample: int
    n_samples: int
    sim_time: float
    wall_time: float
    rms_x_p: float
    step: int
    state: str


@dataclass
class ExperimentResult:
    """What went over the topics, as a :class:`~dr_adaptation.runner.RunRecord`."""

    record: RunRecord
    wall_time: float  #: from the start of the loop to its last sample [s]
    startup_time: float  #: from starting the nodes to the first sample [s]
    domain_id: int
    logs: dict[str, Path] = field(default_factory=dict)
    #: Why the monitor's own record is incomplete ('' if it is complete); the run itself
    #: may still be whole in the bag (see :func:`record_from_bag`).
    monitor_gap: str = ''


def record_from_bag(bag: Path, n_samples: int) -> RunRecord | None:
    """Return the run as the recorder kept it; None if it misses a sample or command.

    Every sample 0 .. n - 1 with its command, and the decisions, from the bag alone.
    """
    from .recording.errors import BagError
    from .recording.reader import read_run

    try:
        run = read_run(bag)
    except BagError:
        return None
    commands = run.commands
    if commands is None or not run.decisions:
        return None
    keep = run.sample < n_samples
    samples = run.sample[keep]
    if samples.size != n_samples or np.any(samples != np.arange(n_samples)):
        return None
    chosen = commands['sample'] < n_samples
    order, first = np.unique(commands['sample'][chosen], return_index=True)
    if order.size != n_samples:
        return None
    u, gain, delay = (commands[name][chosen][first] for name in ('u', 'gain', 'delay'))
    time_s = np.arange(n_samples) / run.sample_rate_hz
    decisions = sorted((d for d in run.decisions if d.sample < n_samples),
                       key=lambda d: d.sample)
    return RunRecord(run.sample_rate_hz, time_s, run.x_p[keep], run.x_a[keep],
                     run.excitation[keep], u, gain, delay, decisions)


def experiment_document(scenario: Scenario, *, monitors: int = 1) -> dict[str, Any]:
    """Build the parameter file the nodes get: the scenario plus the graph's own settings.

    The plant waits for its subscribers (controller, supervisor and ``monitors`` more),
    exits when done; the controller runs in lockstep when the plant does, and sends no
    command past the run's last sample.
    """
    lockstep = scenario.plant.mode == 'lockstep'
    return apply_overrides(scenario.document, [
        f'plant_sim.lockstep.expected_subscribers={2 + monitors}',
        'plant_sim.exit_when_done=true',
        f'dr_controller.lockstep={"true" if lockstep else "false"}',
        f'dr_controller.last_sample={scenario.plant.n_samples - 1}',
    ])


def write_parameter_file(document: dict[str, Any], path: Path) -> Path:
    """Write a ROS 2 parameter file (floats stay floats, as rclpy needs)."""
    path.write_text(yaml.safe_dump(document, sort_keys=False), encoding='utf-8')
    return path


@dataclass(frozen=True)
class RigSettings:
    """Where the rig is and how the fast path runs on this machine.

    ``layout``: ``in_loop`` (the default, the fastest: bench/bench_rig_latency.py) runs
    ``hardware_bridge`` and ``dr_controller`` in one process (``rig_loop``) with the law
    on the bridge's receive thread; ``topics`` the same two nodes in one process talking
    over the topics (``rig_loop --layout topics``); ``separate`` as two processes.
    ``priority`` > 0 runs the loop (and the emulator, one priority higher) under
    SCHED_FIFO with ``chrt``; ``loop_cpus`` and ``emulator_cpus`` pin them with
    ``taskset`` (CPU lists such as ``0`` or ``0-1``; empty: not pinned).
    ``observer_nice`` > 0 starts the node processes outside the loop (the supervisor,
    the recorder) that much nicer (``nice``, no privilege needed), and with
    ``monitor_nice`` this process too once the loop runs: they are not real-time, so
    on a machine with few cores the loop and the emulator get the CPU first
    (docs/results.md, issue 14: the 50 s run at normal scheduling missed 0.31-0.75 % of
    its commands with every process at the same niceness, 0.16-0.20 % with these at +10).
    """

    listen_port: int = 47000  #: the bridge receives sample packets here
    target_port: int = 47001  #: the target receives command packets here
    start_emulator: bool = False  #: also start dr-rig-emulator with the scenario
    layout: str = 'in_loop'  #: in_loop | topics | separate (see above)
    priority: int = 0  #: SCHED_FIFO priority of the loop, 1-98 (0: normal scheduling)
    loop_cpus: str = ''  #: taskset CPU list of the loop process(es)
    emulator_cpus: str = ''  #: taskset CPU list of the emulator
    observer_nice: int = 10  #: added niceness of the supervisor and the recorder, 0-19
    #: Also add ``observer_nice`` to this process (the monitor: every thread) once the
    #: loop and the emulator run; for a command-line tool, whose process ends with the
    #: run (niceness cannot be lowered again without privilege).
    monitor_nice: bool = False

    @property
    def composed(self) -> bool:
        """Bridge and controller in one process (``rig_loop``)."""
        return self.layout != 'separate'

    def wrap(self, command: list[str], *, emulator: bool = False) -> list[str]:
        """``command`` under chrt / taskset as these settings ask."""
        cpus = self.emulator_cpus if emulator else self.loop_cpus
        if self.priority and not emulator:  # the emulator sets its own (--priority)
            command = [_tool('chrt'), '-f', str(self.priority), *command]
        if cpus:
            command = [_tool('taskset'), '-c', cpus, *command]
        return command

    def wrap_observer(self, command: list[str]) -> list[str]:
        """``command`` (a node outside the loop) under ``nice`` as these settings ask."""
        if self.observer_nice:
            command = [_tool('nice'), '-n', str(self.observer_nice), *command]
        return command


#: The layouts of the rig's fast path (RigSettings.layout).
RIG_LAYOUTS = ('in_loop', 'topics', 'separate')
#: The bridge's lifecycle node and the transitions that start and stop it.
BRIDGE_NODE = 'hardware_bridge'
#: [s] to wait for the bridge's lifecycle services, then for each transition.
LIFECYCLE_TIMEOUT_S = 60.0


def drive_lifecycle(context: Any, transitions: Sequence[str], *,
                    timeout: float = LIFECYCLE_TIMEOUT_S,
                    alive: Callable[[], str] | None = None, node: str = BRIDGE_NODE) -> str:
    """Ask the lifecycle node ``node`` for ``transitions`` in order; return its state.

    Each one through its ``change_state`` service (as ``ros2 lifecycle set`` does).

    Raises
    ------
    ExperimentError
        The service did not appear within ``timeout``, ``alive`` reported the node's
        process gone (its message), or a transition was refused or failed; the message
        names the transition and the state the node is left in.
    """
    import rclpy
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from rclpy.executors import SingleThreadedExecutor

    probe = rclpy.create_node('dr_experiment_lifecycle', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    change = probe.create_client(ChangeState, f'/{node}/change_state')
    get = probe.create_client(GetState, f'/{node}/get_state')

    def call(client: Any, request: Any, what: str) -> Any:
        deadline = time.monotonic() + timeout
        while not client.service_is_ready():
            gone = alive() if alive is not None else ''
            if gone:
                raise ExperimentError(f'{node}: {gone} before {what}')
            if time.monotonic() > deadline:
                raise ExperimentError(f'{node}: no lifecycle service after {timeout:g} s '
                                      f'({what})')
            executor.spin_once(timeout_sec=0.05)
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            raise ExperimentError(f'{node}: no answer to {what} within {timeout:g} s')
        return future.result()

    def state() -> str:
        return str(call(get, GetState.Request(), 'get_state').current_state.label)

    ids = {'configure': Transition.TRANSITION_CONFIGURE,
           'activate': Transition.TRANSITION_ACTIVATE,
           'deactivate': Transition.TRANSITION_DEACTIVATE,
           'cleanup': Transition.TRANSITION_CLEANUP}
    try:
        for name in transitions:
            request = ChangeState.Request()
            request.transition.id = ids[name]
            if not call(change, request, name).success:
                raise ExperimentError(f'{node}: {name} failed; it is {state()} now (its log '
                                      'says why)')
        return state()
    finally:
        executor.remove_node(probe)
        probe.destroy_node()
        executor.shutdown(timeout_sec=1.0)


def _tool(name: str) -> str:
    import shutil

    path = shutil.which(name)
    if path is None:
        msg = f'{name} (util-linux) is needed for real-time scheduling or pinning; not found'
        raise ExperimentError(msg)
    return path


def renice_this_process(increment: int) -> None:
    """Add ``increment`` to the niceness of every thread of this process (at most 19).

    Linux keeps a niceness per thread (``setpriority`` on a thread id); the middleware's
    threads exist already, so each one is set, not only the calling thread.
    """
    if increment <= 0:
        return
    for task in Path('/proc/self/task').iterdir():
        tid = int(task.name)
        try:
            now = os.getpriority(os.PRIO_PROCESS, tid)
            os.setpriority(os.PRIO_PROCESS, tid, min(19, now + increment))
        except OSError:  # a thread that ended meanwhile
            continue


def check_realtime(rig: RigSettings) -> None:
    """Fail early, naming the setting, if the scheduling asked for is not allowed here."""
    if rig.layout not in RIG_LAYOUTS:
        msg = f'rig layout must be one of {", ".join(RIG_LAYOUTS)} (got {rig.layout!r})'
        raise ExperimentError(msg)
    if not 0 <= rig.priority <= 98:
        msg = f'rig priority must be 0 (off) or 1-98 for SCHED_FIFO (got {rig.priority})'
        raise ExperimentError(msg)
    if not 0 <= rig.observer_nice <= 19:
        msg = f'rig observer_nice must be between 0 and 19 (got {rig.observer_nice})'
        raise ExperimentError(msg)
    for name, cpus in (('loop_cpus', rig.loop_cpus), ('emulator_cpus', rig.emulator_cpus)):
        if cpus and not set(cpus) <= set('0123456789,-'):
            msg = f'rig {name} must be a CPU list such as 0 or 0-1 (got {cpus!r})'
            raise ExperimentError(msg)
    for emulator in (False, True):
        probe = rig.wrap(['true'], emulator=emulator)
        if probe == ['true']:
            continue
        result = subprocess.run(probe, capture_output=True, text=True, check=False)
        if result.returncode != 0:
            what = (f'the emulator on CPUs {rig.emulator_cpus}' if emulator else
                    f'the loop with SCHED_FIFO priority {rig.priority or "off"} on CPUs '
                    f'{rig.loop_cpus or "any"}')
            msg = (f'cannot run {what}: {result.stderr.strip()} (SCHED_FIFO needs root or '
                   'CAP_SYS_NICE, a CPU list only CPUs this machine has; leave the '
                   'priority at 0 and the CPU lists empty to run without)')
            raise ExperimentError(msg)


#: The RTPS well-known ports (DDSI-RTPS 2.x, 9.6.1.1): a Fast DDS participant of domain d
#: binds its discovery and data UDP ports in PB + DG d .. PB + DG (d + 1) - 1 (PB 7400,
#: DG 250), whatever its participant index. (Linux's ephemeral ports start at 32768, in
#: domain 101's range: a client socket there makes that domain look taken, no harm.)
RTPS_PORT_BASE = 7400
RTPS_DOMAIN_GAIN = 250


def bound_udp_ports(tables: Sequence[Path] = (Path('/proc/net/udp'), Path('/proc/net/udp6'))
                    ) -> set[int] | None:
    """Return the local UDP ports bound on this machine (None if the tables are unreadable)."""
    ports: set[int] = set()
    readable = False
    for table in tables:
        try:
            lines = table.read_text(encoding='ascii').splitlines()[1:]
        except OSError:
            continue
        readable = True
        for line in lines:
            fields = line.split()
            if len(fields) > 1 and ':' in fields[1]:
                ports.add(int(fields[1].rsplit(':', 1)[1], 16))
    return ports if readable else None


def domain_in_use(domain: int, ports: set[int]) -> bool:
    """Whether a DDS participant of ``domain`` holds one of ``ports`` (its RTPS range)."""
    first = RTPS_PORT_BASE + RTPS_DOMAIN_GAIN * domain
    return any(first <= port < first + RTPS_DOMAIN_GAIN for port in ports)


def free_domain(listen: float = 0.5, attempts: int = 20) -> int:
    """Find a ROS domain in 1..101 where no other participant runs, for an isolated run.

    A domain is taken when a UDP port of its RTPS range is bound on this machine
    (``/proc/net/udp``: what a localhost-only participant needs to be discovered at
    all), which takes a millisecond instead of a probe node's discovery. Where those
    tables cannot be read, a probe node listens ``listen`` seconds on each candidate
    (participants on localhost answer within milliseconds). Candidates are drawn at
    random, so that sessions started together spread out.
    """
    candidates = random.sample(range(1, 102), k=min(attempts, 101))
    ports = bound_udp_ports()
    if ports is not None:
        for domain in candidates:
            if not domain_in_use(domain, ports):
                return domain
        msg = (f'no free ROS domain among {len(candidates)} tried (each has a DDS '
               'participant running)')
        raise ExperimentError(msg)
    return _probe_free_domain(candidates, listen)


def _probe_free_domain(candidates: Sequence[int], listen: float) -> int:
    """Return the first of ``candidates`` where a probe node sees no other node."""
    import rclpy

    for domain in candidates:
        context = rclpy.context.Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            node = rclpy.create_node('dr_experiment_probe', context=context)
            deadline = time.monotonic() + listen
            alone = True
            while alone and time.monotonic() < deadline:
                time.sleep(0.05)
                alone = node.get_node_names() == [node.get_name()]
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
        if alone:
            return domain
    msg = f'no free ROS domain among {len(candidates)} tried (each has nodes running)'
    raise ExperimentError(msg)


def quicker_start_environment(environ: Mapping[str, str] = os.environ) -> dict[str, str]:
    """Return the variables that start the node processes quicker and change nothing else.

    ``PYDANTIC_DISABLE_PLUGINS``, when no pydantic plugin is installed (no ``pydantic``
    entry point) and the user did not set it: each process would otherwise scan the
    metadata of every installed distribution for plugins (~30-60 ms of its start-up,
    with the ~200 of a ROS venv), to find none.
    """
    if 'PYDANTIC_DISABLE_PLUGINS' in environ:
        return {}
    from importlib.metadata import entry_points

    return {} if entry_points(group='pydantic') else {'PYDANTIC_DISABLE_PLUGINS': '__all__'}


def _executable(package: str, name: str) -> str:
    """Return the console script next to this interpreter, else the ament install's."""
    beside = Path(sys.executable).with_name(name)
    if beside.exists():
        return str(beside)
    try:
        from ament_index_python.packages import get_package_prefix

        installed = Path(get_package_prefix(package)) / 'lib' / package / name
        if installed.exists():
            return str(installed)
    except (ImportError, LookupError):
        pass
    msg = f'cannot find the executable {name} of {package} (is the workspace set up?)'
    raise ExperimentError(msg)


def _stop(process: subprocess.Popen[bytes], grace: float = 5.0) -> int | None:
    """SIGINT, then SIGKILL after ``grace`` seconds; returns the exit code."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=grace)
    return process.returncode


def run_experiment(scenario: Scenario, out: Path, *, in_process: bool = False,
                   progress: Callable[[Progress], None] | None = None,
                   domain_id: int | None = None, timeout: float | None = None,
                   executor: str = 'events', bag: Path | None = None,
                   rig: RigSettings | None = None) -> ExperimentResult:
    """Run ``scenario`` through the node graph; see the module docstring.

    Parameters
    ----------
    scenario : Scenario
        A lockstep scenario (realtime plants run on wall-clock time; see ``--plant``).
    out : Path
        Output directory: ``params.yaml`` and ``logs/<node>.log`` are written there.
    in_process : bool
        Run all nodes in this process on one executor instead of separate processes.
    progress : callable, optional
        Called about once a second with a :class:`Progress`.
    domain_id : int, optional
        ROS domain for the run (default: one in 1..101 where no node is seen).
    bag : Path, optional
        Record every topic into this rosbag2 directory with the ``recorder`` node (as a
        process of its own, or in this process with ``in_process``).
    rig : RigSettings, optional
        Run against a rig on wall-clock time: ``hardware_bridge`` instead of
        ``plant_sim`` (composed with ``dr_controller`` in ``rig_loop`` unless
        ``rig.composed`` is false), talking to a target (or to ``dr-rig-emulator``,
        started too with ``rig.start_emulator``), with the scheduling and pinning of
        ``rig``; the scenario's plant must be in ``realtime`` mode.
    timeout : float, optional
        Give up after this many seconds of wall time (default: generous, from the
        scenario's duration).
    """
    # rclpy and the monitor are imported once the node processes are on their way: their
    # own imports and start-up then overlap this process's (see below).
    from dr_common.ros.dds_profile import use_project_dds_profile

    from .runner import check_record_fits

    use_project_dds_profile()  # this process's monitor, and the nodes it starts

    check_record_fits(scenario)  # the monitor keeps every sample of the run
    if rig is not None:
        check_realtime(rig)
    out.mkdir(parents=True, exist_ok=True)
    monitors = 2 if bag is not None else 1
    params = write_parameter_file(experiment_document(scenario, monitors=monitors),
                                  out / 'params.yaml')
    graph_scenario = scenario_from_document(yaml.safe_load(params.read_text()), str(params))
    domain = free_domain() if domain_id is None else domain_id
    mark('dr-experiment', 'domain chosen')
    if timeout is None:
        timeout = 120.0 + 10.0 * scenario.plant.duration
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               **quicker_start_environment())
    ros_args = ['--ros-args', '--params-file', str(params)]
    processes: dict[str, subprocess.Popen[bytes]] = {}
    log_files: dict[str, IO[bytes]] = {}
    logs: dict[str, Path] = {}
    saved = {key: os.environ.get(key) for key in ('ROS_DOMAIN_ID',
                                                  'ROS_AUTOMATIC_DISCOVERY_RANGE')}
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    context: Any = None
    started = time.monotonic()
    mark('dr-experiment', 'start-up clock started', started)  # startup_time counts from here
    nodes: list[Any] = []
    bridge_active = False
    finished = False  # the run came to its end (not an error or an interrupt)

    def make_monitor() -> Any:
        """rclpy, this process's context and the monitor (first of ``nodes``)."""
        nonlocal context
        import rclpy

        from .monitor import ExperimentMonitor

        mark('dr-experiment', 'rclpy imported')
        context = rclpy.context.Context()
        rclpy.init(args=ros_args if in_process else None, context=context)
        made = ExperimentMonitor(graph_scenario, progress=progress, context=context)
        nodes.insert(0, made)
        mark('dr-experiment', 'monitor constructed')
        return made

    try:
        recorder_parameters = {'bag_path': str(bag), 'overwrite': True,
                               'scenario_file': str(params)} if bag is not None else None
        if recorder_parameters is not None and not in_process and rig is None:
            # It closes the bag and exits once every sample and command is in (see the
            # end of this function: no writer is stopped before).
            recorder_parameters['expected_samples'] = scenario.plant.n_samples
        if in_process:
            monitor = make_monitor()
            if recorder_parameters is not None:
                nodes.append(_in_process_recorder(context, recorder_parameters))
            nodes.extend(_in_process_nodes(context))
        else:
            (out / 'logs').mkdir(exist_ok=True)
            if rig is None:
                graph = list(NODES)
            elif rig.composed:
                graph = [NODES[1], ('dr_plant_sim', 'rig_loop')]
                # the layout goes before --ros-args (see below)
            else:
                graph = [*NODES[:2], ('dr_plant_sim', 'hardware_bridge')]
            if recorder_parameters is not None:
                graph.insert(0, ('dr_adaptation', 'recorder'))
            for package, name in graph:
                logs[name] = out / 'logs' / f'{name}.log'
                log_files[name] = logs[name].open('wb')
                if name == 'recorder':
                    arguments = ['--ros-args']
                    for key, value in (recorder_parameters or {}).items():
                        text = str(value).lower() if isinstance(value, bool) else str(value)
                        arguments += ['-p', f'{key}:={text}']
                elif name in ('hardware_bridge', 'rig_loop') and rig is not None:
                    # rig_loop: the scenario's dr_controller section, and these -p for
                    # the bridge (only the bridge declares them, but sample_rate_hz)
                    arguments = [*(ros_args if name == 'rig_loop' else ['--ros-args']),
                                 '-p', f'listen_port:={rig.listen_port}',
                                 '-p', f'target_port:={rig.target_port}',
                                 '-p', f'sample_rate_hz:={scenario.plant.sample_rate_hz}',
                                 '-p', f'expected_subscribers:={2 + monitors}',
                                 '-p', 'exit_when_done:=true']
                else:
                    on_sim_time = rig is None and name != 'plant_sim'
                    arguments = ros_args + (['-p', 'use_sim_time:=true'] if on_sim_time
                                            else [])
                command = [_executable(package, name), *arguments]
                if name == 'rig_loop' and rig is not None:
                    command[1:1] = ['--layout', rig.layout]
                if rig is not None and name in ('dr_controller', 'hardware_bridge',
                                                'rig_loop'):
                    command = rig.wrap(command)
                elif rig is not None:
                    command = rig.wrap_observer(command)
                mark('dr-experiment', f'spawn {name}')
                processes[name] = subprocess.Popen(command, env=env, stdout=log_files[name],
                                                   stderr=subprocess.STDOUT)
            mark('dr-experiment', 'nodes spawned')
            # Made while the nodes start: the plant waits for the monitor's subscriptions
            # (lockstep.expected_subscribers), and what the writers sent before the monitor
            # matched them reaches it all the same (OBSERVER_QOS, transient local).
            monitor = make_monitor()
        if rig is not None:
            bridge = 'rig_loop' if rig.composed else 'hardware_bridge'

            def bridge_gone() -> str:
                code = processes[bridge].poll()
                return '' if code is None else (
                    f'{bridge} exited with code {code}; its log ends:\n{_tail(logs.get(bridge))}')

            try:
                drive_lifecycle(context, ('configure', 'activate'), alive=bridge_gone)
            except ExperimentError as err:
                raise ExperimentError(f'{err}\n{bridge} log ends:\n'
                                      f'{_tail(logs.get(bridge))}') from None
            bridge_active = True
        if rig is not None and rig.start_emulator:
            logs['dr-rig-emulator'] = out / 'logs' / 'dr-rig-emulator.log'
            log_files['dr-rig-emulator'] = logs['dr-rig-emulator'].open('wb')
            emulator = [_executable('dr_plant_sim', 'dr-rig-emulator'), str(params),
                        '--port', str(rig.target_port), '--bridge-port', str(rig.listen_port),
                        '--wait-for-bridge', '60', '--summary', str(out / 'rig_emulator.json')]
            if rig.priority:
                emulator += ['--priority', str(rig.priority + 1)]
            processes['dr-rig-emulator'] = subprocess.Popen(
                rig.wrap(emulator, emulator=True), env=env,
                stdout=log_files['dr-rig-emulator'], stderr=subprocess.STDOUT)
        if rig is not None and rig.monitor_nice:
            # The loop and the emulator run (they keep their niceness): this process,
            # the monitor, steps back too.
            renice_this_process(rig.observer_nice)
        _spin(context, nodes, monitor, processes, logs, started + timeout, executor,
              every_sample=rig is None, recording=bag is not None)
        record = monitor.record()
        gap = monitor.exit_request[1] if monitor.exit_request[0] == 0 else ''
        if 'recorder' in processes and recorder_parameters is not None and \
                'expected_samples' in recorder_parameters:
            # The recorder is the slowest reader (seen 4,500 samples behind under load):
            # stop no writer before it has caught up, or what it had not yet received is
            # lost with the writer. It exits by itself once it has the whole run.
            try:
                processes['recorder'].wait(timeout=RECORDER_CATCH_UP_S)
            except subprocess.TimeoutExpired:
                pass
        finished = True
        return ExperimentResult(record, monitor.loop_time(), monitor.startup_time(started),
                                domain, logs, monitor_gap=gap)
    finally:
        loop_process = processes.get('rig_loop') or processes.get('hardware_bridge')
        if bridge_active and loop_process is not None:
            if finished:  # it ends by itself once its readers have everything
                try:
                    loop_process.wait(timeout=LOOP_EXIT_GRACE_S)
                except subprocess.TimeoutExpired:
                    pass
            if loop_process.poll() is None:
                # Still running (a failed or interrupted run): zero the target, then stop.
                def exited(process: subprocess.Popen[bytes] = loop_process) -> str:
                    return 'exited' if process.poll() is not None else ''

                try:
                    drive_lifecycle(context, ('deactivate', 'cleanup'), timeout=3.0,
                                    alive=exited)
                except ExperimentError as err:
                    # One that exited meanwhile told the target zero on its way out.
                    if loop_process.poll() is None:
                        print(f'dr-experiment: {err}', file=sys.stderr)
        for name, process in processes.items():
            # The recorder last: it writes what the middleware still holds, then closes.
            if name != 'recorder':
                _stop(process)
        if 'recorder' in processes:
            _stop(processes['recorder'], grace=30.0)
        for handle in log_files.values():
            handle.close()
        for node in nodes:
            node.destroy_node()
        if context is not None:
            import rclpy

            rclpy.try_shutdown(context=context)
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def _in_process_recorder(context: Any, parameters: dict[str, Any]) -> Any:
    from rclpy.parameter import Parameter

    from .recorder_node import RecorderNode

    return RecorderNode(context=context, parameter_overrides=[
        Parameter(key, value=value) for key, value in parameters.items()])


def _in_process_nodes(context: Any) -> list[Any]:
    from dr_controller.controller_node import ControllerNode
    from dr_plant_sim.plant_sim_node import PlantSimNode

    from .supervisor_node import SupervisorNode

    return [ControllerNode(context=context), SupervisorNode(context=context),
            PlantSimNode(context=context)]


def _spin(context: Any, nodes: list[Any], monitor: Any,
          processes: dict[str, subprocess.Popen[bytes]], logs: dict[str, Path],
          deadline: float, executor_kind: str, every_sample: bool = True,
          recording: bool = False) -> None:
    """Spin the monitor (and in-process nodes) until the run is complete.

    In lockstep every sample and command must arrive; on a rig (``every_sample``
    False) the run is complete when the plant side has finished and the topics are
    quiet, whatever UDP lost on the way (the monitor counts it).
    """
    from dr_common.ros.node_runtime import (
        exit_request,
        make_executor,
        request_exit,
        wall_timer,
        watch_exit,
    )

    executor = make_executor(executor_kind, context)
    for node in nodes:
        executor.add_node(node)
    finished = watch_exit([monitor])  # the plant's own request is only a signal here
    plant_done_at: list[float] = []

    def check() -> None:
        """Check every 20 ms of wall time whether the run is complete or something failed."""
        now = time.monotonic()
        request = exit_request(nodes[1:])  # the in-process plant is done (or failed)
        if request is not None and request[0] != 0:
            request_exit(monitor, 1, request[1])
            return
        if request is not None and not plant_done_at:
            plant_done_at.append(now)
        for name, process in processes.items():
            code = process.poll()
            if code is None:
                continue
            if name in ('plant_sim', 'hardware_bridge', 'rig_loop', 'dr-rig-emulator',
                        'recorder') and code == 0:
                if not plant_done_at:
                    plant_done_at.append(now)
                continue
            request_exit(monitor, 1, f'{name} exited with code {code} during the run; its '
                         f'log ends:\n{_tail(logs.get(name))}')
            return
        if plant_done_at and (monitor.complete() or not every_sample) and monitor.quiet_for(
                0.3 if every_sample else 1.0):
            request_exit(monitor, 0, '' if monitor.decisions else
                         'no status of the supervisor arrived at the monitor')
        elif (plant_done_at and recording and monitor.samples_received == monitor.n_samples
              and monitor.quiet_for(2.0)):
            # The monitor missed commands, but the recorder has its own copy: the run
            # is judged from the bag (the caller checks that it is whole).
            request_exit(monitor, 0, (
                f'only {monitor.commands_received} commands of {monitor.n_samples} arrived '
                'at the monitor'))
        elif plant_done_at and now - plant_done_at[0] > 15.0:
            request_exit(monitor, 1, (
                f'the plant finished but only {monitor.samples_received} samples and '
                f'{monitor.commands_received} commands of {monitor.n_samples} arrived at the '
                'monitor'))
        elif now > deadline:
            request_exit(monitor, 1, f'timed out at sample {monitor.samples_received} of '
                         f'{monitor.n_samples}')

    timer = wall_timer(monitor, 0.02, check)
    try:
        while not finished.done():
            executor.spin_until_future_complete(finished, timeout_sec=1.0)
    finally:
        timer.cancel()
        executor.shutdown(timeout_sec=1.0)
    code, message = monitor.exit_request
    if code != 0:
        raise ExperimentError(message)


def _tail(path: Path | None, lines: int = 15) -> str:
    if path is None or not path.exists():
        return '(no log)'
    text = path.read_text(encoding='utf-8', errors='replace').splitlines()
    return '\n'.join(text[-lines:])
