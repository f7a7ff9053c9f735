"""Latency of the rig link at 1 kHz: sample out -> command back, beside a bare UDP echo.

Each configuration runs ``dr-rig-emulator`` (config/rig_emulated.yaml, real time) for
``--duration`` seconds after a warm-up, with one of two answerers:

* ``echo``: a bare UDP echo in its own process answers every SamplePacket with a
  CommandPacket at once (no ROS): the transport's own limit;
* ``bridge``: ``hardware_bridge`` and the real ``dr_controller`` node (realtime mode,
  the nominal pair of the reference) as two processes; the command answering sample k
  is the controller's ``ActuationCommand`` for k, forwarded by the bridge;
* ``composed``: the same two nodes in one process (``rig_loop --layout topics``), on
  one executor, talking over the topics inside the process;
* ``in_loop``: ``rig_loop`` (its default layout): the controller's law on the bridge's
  receive thread, the command sent at once; the topics only for the observers;
* ``law_only``: the in-loop path's own work per sample (sample tracker, sequencer, law,
  command encoding) on one thread of a process without rclpy, publishing nothing: what
  the law costs without the ROS process around it;
* ``law_split``: ``law_only`` sending each sample and its command (one datagram, never
  waited for) to a second process that publishes them on ``displacements`` and
  ``actuation`` from a 5 ms executor timer, as the loop's executor does; a sketch of a
  loop split in two processes, not a layout of the product (``law_split-nice``: the
  publishing process at niceness +10, as ``dr-experiment`` starts the observers;
  ``law_split-idle``: in the SCHED_IDLE class, run only when a CPU has nothing else;
  ``law_split-batch``: one message of all the queued samples every 50 ms instead).

Before them, the platform's own floor: a lone process that sleeps to absolute 1 ms
deadlines (as the emulator's ticks do) and records how late it wakes (``timer``
configurations). No answerer can be on time more often than the processes it needs
are woken on time.

The emulator measures, for every sample k, the time from sending it to receiving the
command that answers it (round trip: UDP, bridge, DDS, controller, DDS, bridge, UDP), and
counts the samples whose command was not there at tick k + 1 (``missed``). The bridge's
own sample-in -> command-out time comes from its diagnostics (per-second p50 / p99 /
max). Variants: the bridge's ``io_mode`` (thread / guard / timer), the executor of the
bridge and controller (events / single), and CPU pinning with ``taskset``.

Run: .venv/bin/python bench/bench_rig_latency.py [--duration S] [--configs NAME ...]
or, by layout: --layouts in_loop,echo,topics,separate,law_only,law_split [--rate HZ]
--seconds S --json FILE,
which writes {"in_loop": {"p50_us", "p99_us", "max_us", "missed_pct"}, "echo": {...}, ...}
(round trip, and missed = command not there at the next tick) and prints the targets
(in_loop: missed <= 0.1 %, p99 <= 0.5 ms, missed within 3x of echo's in the same run).
Layout names take ``-rt`` (SCHED_FIFO), ``-1core`` (all on CPU 0) or ``-1core-rt``
(a variant's targets are checked against echo's same variant when it ran).
``--repeat N`` runs the list N times in turn, so that a change of the load of a shared
machine falls on every layout alike, and pools each layout's slices (missed over all
their samples, p50 / p99 the median of the slices', max the largest; the --json file
keeps each slice's figures under ``slices``).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
SCENARIO = ROOT / 'config' / 'rig_emulated.yaml'
NOMINAL_PAIR = (346.84, 0.070904)  # physics reference, section 5 [N/m, s]


# -- the roles run in child processes -------------------------------------------------


def _echo(listen_port: int, target_port: int) -> None:
    """Answer every SamplePacket with a CommandPacket (u = 0) at once, until LAST."""
    from dr_plant_sim.protocol import (
        CommandPacket,
        ProtocolError,
        SampleFlag,
        decode_sample,
        encode_command,
    )

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', listen_port))
    target = ('127.0.0.1', target_port)
    heartbeat = 0
    while True:
        data = sock.recv(2048)
        try:
            packet = decode_sample(data)
        except ProtocolError:
            continue
        heartbeat += 1
        sock.sendto(encode_command(CommandPacket(packet.sequence, 0.0, heartbeat)), target)
        if packet.flags & SampleFlag.LAST:
            return


def _law_only(listen_port: int, target_port: int, rate: float,
              observer_port: int = 0) -> None:
    """Answer each sample with the in-loop path's own work, in a process without rclpy.

    The bridge's sample tracker, the controller's sequencer and law (the nominal pair,
    as the other answerers), the command's encoding and a bounded queue for the
    observers, on one thread: what ``in_loop`` does per sample minus rclpy, its
    executor and the GIL it shares with them. Nothing is published, unless
    ``observer_port``: then each sample and its command go (one datagram, never
    waited for) to :func:`_observer`, which publishes them (``law_split``).
    """
    import struct
    from collections import deque

    from dr_controller.command_sequencer import CommandSequencer, StartPair
    from dr_controller.feedback_controller import DelayedFeedbackController
    from dr_plant_sim.protocol import CommandFlag, CommandPacket, SampleFlag, encode_command
    from dr_plant_sim.rig_link import SampleTracker

    gain, delay = NOMINAL_PAIR
    law = DelayedFeedbackController(rate, 0.5, 0.0, gain=gain, delay=delay, enabled=True)
    sequencer = CommandSequencer(law, StartPair(gain, delay, True), lockstep=False,
                                 max_abs_displacement=1.0, last_sample=-1,
                                 watchdog_timeout=0.5, supervisor_timeout=0.0)
    tracker = SampleTracker(round(1e9 / rate))
    observed: deque[Any] = deque()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', listen_port))
    target = ('127.0.0.1', target_port)
    observer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    observer.setblocking(False)
    to_observer = ('127.0.0.1', observer_port)
    observation = struct.Struct('<qddd?')  # sample, u, gain, delay, enabled
    heartbeat = 0
    while True:
        data = sock.recv(2048)
        packet = tracker.accept(data, time.perf_counter_ns())
        if packet is None:
            continue
        command = sequencer.take_sample(packet.sequence, packet.x_p, packet.x_a)
        if command is not None:
            heartbeat += 1
            flags = CommandFlag.ENABLE if command.enabled else CommandFlag.NONE
            sock.sendto(encode_command(CommandPacket(command.sample, command.u, heartbeat,
                                                     flags)), target)
            tracker.answered(command.sample, time.perf_counter_ns())
            if observer_port:
                try:
                    observer.sendto(data + observation.pack(
                        command.sample, command.u, command.gain, command.delay,
                        command.enabled), to_observer)
                except OSError:  # full: not published (the loop never waits)
                    pass
        if len(observed) < 60_000:
            observed.append((packet, command))
        if len(observed) >= 5:  # as the executor's observer_period of 5 ms would
            observed.clear()
        if packet.flags & SampleFlag.LAST:
            return


def _observer(port: int, rate: float, batch: bool = False) -> None:
    """Publish what :func:`_law_only` sends, as the loop would (``law_split``'s ROS side).

    A receive thread queues the datagrams (sample packet + command); an executor timer
    every 5 ms (``observer_period``'s default) publishes them on ``displacements`` and
    ``actuation``, serialized as the bridge and the controller do. A sketch of a rig
    loop split in two processes (the law without rclpy, the ROS work beside it), to
    measure what the ROS process costs the law's process; not the product's layout.
    ``batch`` (``law_split-batch``): instead, one ``std_msgs/Float64MultiArray`` every
    50 ms with all the samples and commands queued since (sample, x_p, x_a, u each):
    the observers' data in a fiftieth as many messages.
    """
    import struct
    import threading
    from collections import deque

    import rclpy
    from dr_common.ros.topics import ACTUATION, DISPLACEMENTS, REALTIME_QOS, SAMPLE_QOS
    from dr_common.stamps import stamp_of_sample
    from dr_common.wire import encode_actuation, encode_displacement
    from dr_plant_sim.protocol import SAMPLE_SIZE, SampleFlag, decode_sample
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import Float64MultiArray

    from dr_interfaces.msg import ActuationCommand, DisplacementSample

    observation = struct.Struct('<qddd?')
    rclpy.init()
    node = rclpy.create_node('rig_observer_sketch')
    displacements = node.create_publisher(DisplacementSample, DISPLACEMENTS, REALTIME_QOS)
    actuation = node.create_publisher(ActuationCommand, ACTUATION, SAMPLE_QOS)
    batches = node.create_publisher(Float64MultiArray, 'observations_batch', 10)
    queued: deque[bytes] = deque()
    done = threading.Event()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', port))

    def receive() -> None:
        while True:
            queued.append(sock.recv(2048))

    def take() -> tuple[Any, tuple[int, float, float, float, bool]]:
        """Pop the oldest datagram: its sample packet and (sample, u, g, tau, enabled)."""
        data = queued.popleft()
        packet = decode_sample(data[:SAMPLE_SIZE])
        if packet.flags & SampleFlag.LAST:
            done.set()
        return packet, observation.unpack_from(data, SAMPLE_SIZE)

    def publish() -> None:
        while queued:
            packet, (sample, u, gain, delay, enabled) = take()
            stamp = packet.timestamp_ns
            displacements.publish(encode_displacement(
                stamp // 1_000_000_000, stamp % 1_000_000_000, packet.sequence, packet.x_p,
                packet.x_a, packet.excitation))
            sec, nanosec = stamp_of_sample(sample, rate)
            actuation.publish(encode_actuation(sec, nanosec, sample, u, gain, delay, False,
                                               enabled))

    def publish_batch() -> None:
        values: list[float] = []
        while queued:
            packet, (sample, u, _, _, _) = take()
            values += (float(sample), packet.x_p, packet.x_a, u)
        if values:
            batches.publish(Float64MultiArray(data=values))

    threading.Thread(target=receive, daemon=True).start()
    if batch:
        node.create_timer(0.05, publish_batch)
    else:
        node.create_timer(0.005, publish)
    executor = EventsExecutor()
    executor.add_node(node)
    while not done.is_set():
        executor.spin_once(timeout_sec=0.1)


def _timer(duration: float, summary: str, spin: float = 200e-6, rate: float = 1000.0) -> None:
    """Wake at absolute 1 / rate deadlines for ``duration`` s; write the lateness [us]."""
    import gc

    gc.collect()
    gc.freeze()
    period = round(1e9 / rate)
    ticks = round(duration * rate)
    late = [0] * ticks
    spin_ns = round(spin * 1e9)
    start = time.monotonic_ns() + period
    for k in range(ticks):
        deadline = start + k * period
        ahead = deadline - spin_ns - time.monotonic_ns()
        if ahead > 0:
            time.sleep(ahead / 1e9)
        while (now := time.monotonic_ns()) < deadline:
            pass
        late[k] = now - deadline
    late.sort()

    def quantile(q: float) -> float:
        return late[min(ticks - 1, int(q * ticks))] / 1e3

    Path(summary).write_text(json.dumps({
        'ticks': ticks,
        'tick_lateness_us': {'p50': quantile(0.5), 'p99': quantile(0.99),
                             'p999': quantile(0.999), 'max': late[-1] / 1e3},
        'late_over_half_period': sum(v > period // 2 for v in late) / ticks,
        'late_over_period': sum(v > period for v in late) / ticks}))


def _ros_node(kind: str, executor: str, ros_args: list[str]) -> int:
    """Run the bridge (as its ``main`` does) or the controller on ``executor``."""
    from dr_common.ros.node_runtime import run
    from dr_controller.controller_node import ControllerNode
    from dr_plant_sim.hardware_bridge_node import HardwareBridge

    factory = HardwareBridge if kind == 'bridge' else ControllerNode
    return run(factory, ['--ros-args', *ros_args], executor=executor)


# -- the configurations ------------------------------------------------------------------


@dataclass(frozen=True)
class Config:
    """One measured set-up."""

    name: str
    answerer: str  # timer | echo | law_only | law_split | bridge | composed | in_loop
    io_mode: str = 'thread'
    executor: str = 'events'
    #: taskset CPU lists of (emulator, bridge or echo, controller); '' = not pinned.
    cpus: tuple[str, str, str] = ('', '', '')
    spin: float = 200e-6
    #: SCHED_FIFO: the emulator at priority 20, the bridge / echo and controller at 10.
    realtime: bool = False
    #: law_split: niceness of the publishing process (as dr-experiment's observers).
    observer_nice: int = 0
    #: law_split: the publishing process sends one batch message every 50 ms.
    observer_batch: bool = False
    #: law_split: the publishing process in SCHED_IDLE (it runs only on an idle CPU).
    observer_idle: bool = False


CONFIGS = {c.name: c for c in (
    Config('timer', 'timer', cpus=('1', '', '')),
    Config('timer-rt', 'timer', cpus=('1', '', ''), realtime=True),
    Config('echo', 'echo'),
    Config('echo-1core', 'echo', cpus=('0', '0', '')),
    Config('thread', 'bridge', 'thread'),
    # rclpy's EventsExecutor refuses guard conditions ('Guard conditions not supported').
    Config('guard-single', 'bridge', 'guard', 'single'),
    Config('poll', 'bridge', 'timer'),
    Config('thread-single', 'bridge', 'thread', 'single'),
    Config('thread-1core', 'bridge', 'thread', cpus=('0', '0', '0')),
    Config('thread-ros1core', 'bridge', 'thread', cpus=('1', '0', '0')),
    Config('thread-nospin', 'bridge', 'thread', spin=0.0),
    Config('echo-rt', 'echo', realtime=True),
    Config('law_only', 'law_only'),
    Config('law_only-rt', 'law_only', realtime=True),
    Config('law_split', 'law_split'),
    Config('law_split-nice', 'law_split', observer_nice=10),
    Config('law_split-batch', 'law_split', observer_batch=True),
    Config('law_split-idle', 'law_split', observer_idle=True),
    Config('thread-rt', 'bridge', 'thread', realtime=True),
    Config('thread-1core-rt', 'bridge', 'thread', cpus=('0', '0', '0'), realtime=True),
    Config('thread-ros1core-rt', 'bridge', 'thread', cpus=('1', '0', '0'), realtime=True),
    Config('poll-rt', 'bridge', 'timer', realtime=True),
    Config('composed', 'composed'),
    Config('composed-rt', 'composed', realtime=True),
    Config('composed-1core', 'composed', cpus=('0', '0', '')),
    Config('composed-1core-rt', 'composed', cpus=('0', '0', ''), realtime=True),
    Config('composed-split-rt', 'composed', cpus=('1', '0', ''), realtime=True),
    Config('composed-poll-1core', 'composed', 'timer', cpus=('0', '0', '')),
    Config('composed-poll-1core-rt', 'composed', 'timer', cpus=('0', '0', ''),
           realtime=True),
    Config('in_loop', 'in_loop'),
    Config('in_loop-rt', 'in_loop', realtime=True),
    Config('in_loop-1core', 'in_loop', cpus=('0', '0', '')),
    Config('in_loop-1core-rt', 'in_loop', cpus=('0', '0', ''), realtime=True),
)}
#: --layouts names -> configurations (a suffix -rt, -1core, -1core-rt picks the variant).
LAYOUTS = {'in_loop': 'in_loop', 'echo': 'echo', 'law_only': 'law_only',
           'law_split': 'law_split', 'topics': 'composed', 'separate': 'thread',
           'timer': 'timer'}


def layout_config(name: str) -> Config:
    """Return the configuration of a --layouts name such as in_loop or in_loop-1core-rt."""
    base, _, variant = name.partition('-')
    if base not in LAYOUTS:
        msg = f'unknown layout {name!r} (one of {", ".join(LAYOUTS)}, with -rt, -1core...)'
        raise ValueError(msg)
    config = LAYOUTS[base] + (f'-{variant}' if variant else '')
    if config not in CONFIGS:
        msg = f'no variant {variant!r} of layout {base!r}'
        raise ValueError(msg)
    return CONFIGS[config]
DEFAULT = ('timer', 'timer-rt', 'echo', 'echo-1core', 'thread', 'guard-single', 'poll',
           'thread-single', 'thread-1core', 'thread-ros1core', 'composed', 'composed-1core',
           'echo-rt',
           'thread-rt', 'thread-1core-rt', 'thread-ros1core-rt', 'poll-rt', 'composed-rt',
           'composed-1core-rt', 'composed-split-rt')


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(('127.0.0.1', 0))
        return int(sock.getsockname()[1])


def _pinned(cpus: str, command: list[str], priority: int = 0) -> list[str]:
    """``command`` under taskset (if cpus) and chrt -f (if priority)."""
    if priority and shutil.which('chrt'):
        command = ['chrt', '-f', str(priority), *command]
    if cpus and shutil.which('taskset'):
        command = ['taskset', '-c', cpus, *command]
    return command


class Diagnostics:
    """Collects the bridge's per-second latency figures from ``diagnostics``."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('bench_rig_latency', context=self.context)
        self.seconds: list[dict[str, str]] = []
        self.node.create_subscription(DiagnosticArray, 'diagnostics', self._on, 10)
        from rclpy.executors import SingleThreadedExecutor

        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _on(self, msg: Any) -> None:
        for status in msg.status:
            if 'rig link' in status.name:
                self.seconds.append({kv.key: kv.value for kv in status.values})

    def graph_ready(self, in_loop: bool = False) -> bool:
        if in_loop:  # no subscriber of displacements: the law is in the bridge's loop
            return (self.node.count_publishers('displacements') >= 1
                    and self.node.count_publishers('actuation') >= 1)
        return (self.node.count_subscribers('displacements') >= 1
                and self.node.count_publishers('actuation') >= 1)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.send_signal(2)
        try:
            process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def measure(config: Config, duration: float, warmup: float, work: Path,
            diagnostics: Diagnostics, rate: float = 1000.0) -> dict[str, Any]:
    """Run one configuration; the emulator's summary plus the bridge's figures."""
    bridge_port, target_port = _free_port(), _free_port()
    summary_path = work / f'{config.name}.json'
    me = [sys.executable, str(Path(__file__).resolve())]
    children: list[subprocess.Popen[bytes]] = []
    logs = []
    try:
        if config.answerer == 'timer':
            timer = subprocess.Popen(_pinned(config.cpus[0], [
                *me, '--role', 'timer', '--timer', str(duration), str(summary_path),
                '--rate', str(rate)], 20 * config.realtime))
            children.append(timer)
            timer.wait(timeout=duration + 60)
            return json.loads(summary_path.read_text())
        if config.answerer in ('echo', 'law_only', 'law_split'):
            role, observer = config.answerer, []
            if config.answerer == 'law_split':
                role, port = 'law_only', _free_port()
                observer = ['--observer-port', str(port)]
                nice = ['nice', '-n', str(config.observer_nice)] if config.observer_nice else []
                if config.observer_idle:
                    nice = ['chrt', '--idle', '0']
                children.append(subprocess.Popen(
                    [*nice, *me, '--role', 'observer', '--observer-port', str(port),
                     '--rate', str(rate), *(['--observer-batch'] * config.observer_batch)],
                    stdout=subprocess.DEVNULL))
            children.append(subprocess.Popen(_pinned(config.cpus[1], [
                *me, '--role', role, '--ports', str(bridge_port),
                str(target_port), '--rate', str(rate), *observer], 10 * config.realtime)))
            time.sleep(0.3)
            wait = []
        else:
            controller = [
                '-p', f'sample_rate_hz:={rate}', '-p', 'lockstep:=false',
                '-p', f'gain:={NOMINAL_PAIR[0]}', '-p', f'delay:={NOMINAL_PAIR[1]}',
                '-p', 'max_delay:=0.5', '-p', 'watchdog_timeout:=0.5']
            bridge = [
                '-p', f'listen_port:={bridge_port}', '-p', f'target_port:={target_port}',
                '-p', f'io_mode:={config.io_mode}', '-p', f'sample_rate_hz:={rate}',
                '-p', 'expected_subscribers:=1', '-p', 'exit_when_done:=true',
                '-p', 'autostart:=true']
            roles = [('controller', controller, config.cpus[2]),
                     ('bridge', bridge, config.cpus[1])]
            if config.answerer in ('composed', 'in_loop'):
                roles = [('rig_loop', [*controller, *bridge], config.cpus[1])]
            for role, args, cpus in roles:
                log = (work / f'{config.name}-{role}.log').open('wb')
                logs.append(log)
                if role == 'rig_loop':
                    layout = 'in_loop' if config.answerer == 'in_loop' else 'topics'
                    command = [str(BIN / 'rig_loop'), '--layout', layout, '--ros-args', *args]
                elif role == 'controller' and config.executor == 'events':
                    # The real node as it is installed (its main uses the EventsExecutor).
                    command = [str(BIN / 'dr_controller'), '--ros-args', *args]
                else:
                    command = [*me, '--role', role, '--executor', config.executor, '--',
                               *args]
                children.append(subprocess.Popen(
                    _pinned(cpus, command, 10 * config.realtime), stdout=log,
                    stderr=subprocess.STDOUT))
            end = time.monotonic() + 60
            while (not diagnostics.graph_ready(config.answerer == 'in_loop')
                   and time.monotonic() < end):
                diagnostics.spin(0.1)
            wait = ['--wait-for-bridge', '60']
        diagnostics.seconds.clear()
        steal_before = steal_seconds()
        emulator = subprocess.Popen(_pinned(config.cpus[0], [
            str(BIN / 'dr-rig-emulator'), str(SCENARIO), '--port', str(target_port),
            '--bridge-port', str(bridge_port), '--duration', str(duration + warmup),
            '--warmup', str(warmup), '--spin', str(config.spin), '--summary',
            str(summary_path), '--priority', str(20 * config.realtime),
            '--set', f'plant_sim.sample_rate_hz={rate}', *wait]),
            stdout=subprocess.DEVNULL)
        children.append(emulator)
        while emulator.poll() is None:
            diagnostics.spin(0.1)
        steal = steal_seconds() - steal_before
        diagnostics.spin(1.2)
    finally:
        for child in reversed(children):
            _stop(child)
        for log in logs:
            log.close()
    result = json.loads(summary_path.read_text())
    result['steal_ms'] = 1e3 * steal
    if not result['round_trip_us'].get('count'):
        msg = f'no answer to any sample (logs in {work})'
        raise ValueError(msg)
    seconds = diagnostics.seconds[1 + round(warmup):]  # leave out the warm-up
    figures = [(float(s['latency_p50_us']), float(s['latency_p99_us']),
                float(s['latency_max_us'])) for s in seconds if s.get('latency_p50_us', 'nan')
               != 'nan']
    if figures:
        result['bridge_us'] = {'p50_median': sorted(f[0] for f in figures)[len(figures) // 2],
                               'p99_worst_second': max(f[1] for f in figures),
                               'max': max(f[2] for f in figures)}
    return result


def steal_seconds(stat: Path = Path('/proc/stat')) -> float:
    """CPU time the hypervisor gave to others while this machine's CPUs had work [s].

    The ``steal`` column of the ``cpu`` line (all CPUs; 0 where the kernel does not
    count it): a stall of the loop during which steal grows is the host's, not ours.
    """
    try:
        fields = stat.read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return 0.0


def _print_timer_row(config: Config, r: dict[str, Any]) -> None:
    tick = r['tick_lateness_us']
    print(f'{config.name:18s} lone process woken at 1 ms deadlines: lateness p50 '
          f'{tick["p50"]:.0f} p99 {tick["p99"]:.0f} p99.9 {tick["p999"]:.0f} max '
          f'{tick["max"]:.0f} us; > T/2 late {100 * r["late_over_half_period"]:.3f} %, '
          f'> T late {100 * r["late_over_period"]:.3f} %', flush=True)


def _print_row(config: Config, r: dict[str, Any]) -> None:
    rt, tick = r['round_trip_us'], r['tick_lateness_us']
    bridge = r.get('bridge_us')
    bridge_text = (f'{bridge["p50_median"]:6.0f} {bridge["p99_worst_second"]:6.0f} '
                   f'{bridge["max"]:7.0f}' if bridge else f'{"-":>6} {"-":>6} {"-":>7}')
    print(f'{config.name:18s} {rt["p50"]:6.0f} {rt["p99"]:6.0f} {rt["p999"]:7.0f} '
          f'{rt["max"]:7.0f} {100 * r["missed_fraction"]:7.3f} '
          f'{100 * r["missed_link_fraction"]:7.3f} {bridge_text} '
          f'{tick["p99"]:6.0f} {tick["max"]:7.0f} {r["counters"]["overruns"]:5d} '
          f'{r.get("steal_ms", 0.0):6.0f}', flush=True)


def figures(r: dict[str, Any]) -> dict[str, float]:
    """Return the figures of --json: round trip p50 / p99 / max [us], missed [%]."""
    if 'tick_lateness_us' in r and 'round_trip_us' not in r:  # the timer: its lateness
        tick = r['tick_lateness_us']
        return {'p50_us': tick['p50'], 'p99_us': tick['p99'], 'max_us': tick['max'],
                'missed_pct': 100 * r['late_over_period']}
    rt = r['round_trip_us']
    return {'p50_us': rt['p50'], 'p99_us': rt['p99'], 'max_us': rt['max'],
            'missed_pct': 100 * r['missed_fraction'], 'steal_ms': r.get('steal_ms', 0.0)}


def pooled(slices: list[dict[str, Any]]) -> dict[str, Any]:
    """Combine the figures of one layout's slices (``--repeat``).

    missed_pct over all their samples, p50_us and p99_us the median of the slices',
    max_us the largest; ``slices`` keeps each slice's figures.
    """
    figures_ = [figures(r) for r in slices]
    counted = [r['round_trip_us']['count'] if 'round_trip_us' in r else r['ticks']
               for r in slices]

    def median(key: str) -> float:
        values = sorted(f[key] for f in figures_)
        return values[len(values) // 2]

    return {'p50_us': median('p50_us'), 'p99_us': median('p99_us'),
            'max_us': max(f['max_us'] for f in figures_),
            'missed_pct': sum(f['missed_pct'] * n for f, n in zip(figures_, counted,
                                                                  strict=True))
            / max(sum(counted), 1),
            'slices': figures_}


def print_targets(by_layout: dict[str, dict[str, Any]], rate: float) -> None:
    """Print the targets of in_loop beside echo's figures of the same run.

    A variant (in_loop-rt) is compared with echo's same variant (echo-rt) if it ran.
    """
    for name, f in by_layout.items():
        if not name.startswith('in_loop'):
            continue
        variant = name.partition('-')[2]
        echo_name = f'echo-{variant}' if variant and f'echo-{variant}' in by_layout else 'echo'
        echo = by_layout.get(echo_name)
        checks = [f'missed {f["missed_pct"]:.3f} % <= 0.1 %: '
                  f'{"met" if f["missed_pct"] <= 0.1 else "NOT met"}',
                  f'p99 {f["p99_us"]:.0f} us <= 500 us: '
                  f'{"met" if f["p99_us"] <= 500 else "NOT met"}']
        if echo is not None:
            bound = 3 * echo['missed_pct']
            met = 'met' if f['missed_pct'] <= bound else 'NOT met'
            checks.append(f'missed within 3x of {echo_name}\'s {echo["missed_pct"]:.3f} % '
                          f'(<= {bound:.3f} %): {met}')
        print(f'target {name} at {rate:g} Hz: ' + '; '.join(checks), flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', '--seconds', type=float, default=20.0,
                        dest='duration',
                        help='measured seconds per configuration (after the warm-up)')
    parser.add_argument('--warmup', type=float, default=2.0, help='seconds left out')
    parser.add_argument('--configs', nargs='+', default=None,
                        choices=sorted(CONFIGS), help='configurations to run')
    parser.add_argument('--layouts', default=None, metavar='LIST',
                        help='comma-separated layouts: ' + ', '.join(LAYOUTS)
                        + ' (each may end in -rt, -1core or -1core-rt); the --json file '
                        'then holds p50_us, p99_us, max_us, missed_pct by layout')
    parser.add_argument('--rate', type=float, default=1000.0, help='sample rate [Hz]')
    parser.add_argument('--repeat', type=int, default=1, metavar='N',
                        help='run the whole list N times in turn (slices of --seconds each, '
                        "so that a change of the machine's load falls on every layout); "
                        "each layout's figures are then pooled: missed over all its "
                        'samples, p50 and p99 the median of its slices, max the largest')
    parser.add_argument('--json', type=Path, default=None, help='write the results here')
    parser.add_argument('--role', choices=('timer', 'echo', 'law_only', 'observer', 'bridge',
                                           'controller'), help=argparse.SUPPRESS)
    parser.add_argument('--timer', nargs=2, help=argparse.SUPPRESS)
    parser.add_argument('--ports', type=int, nargs=2, help=argparse.SUPPRESS)
    parser.add_argument('--observer-port', type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument('--observer-batch', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--executor', default='events', help=argparse.SUPPRESS)
    parser.add_argument('ros_args', nargs='*', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == 'timer':
        _timer(float(args.timer[0]), args.timer[1], rate=args.rate)
        return 0
    if args.role == 'echo':
        _echo(*args.ports)
        return 0
    if args.role == 'law_only':
        listen_port, target_port = args.ports
        _law_only(listen_port, target_port, args.rate, args.observer_port)
        return 0
    if args.role == 'observer':
        _observer(args.observer_port, args.rate, args.observer_batch)
        return 0
    if args.role:
        return _ros_node(args.role, args.executor, args.ros_args)
    if args.layouts is not None and args.configs is not None:
        parser.error('--layouts or --configs, not both')
    if args.layouts is not None:
        try:
            runs = [(name, layout_config(name))
                    for name in args.layouts.replace(' ', '').split(',') if name]
        except ValueError as err:
            parser.error(str(err))
    else:
        runs = [(name, CONFIGS[name]) for name in (args.configs or DEFAULT)]

    os.environ['ROS_DOMAIN_ID'] = str(random.randint(1, 101))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    load = os.getloadavg()
    print(f'rig link at {args.rate:g} Hz, {args.duration:g} s per configuration after '
          f'{args.warmup:g} s of warm-up; {os.cpu_count()} CPUs, load average {load[0]:.2f} '
          f'{load[1]:.2f} {load[2]:.2f}; ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}')
    print('round trip = emulator sends sample k -> receives the command answering k [us]; '
          'missed = command not there at tick k+1 [%]; link = of those, the ones whose '
          'answerer had >= T/2 [%]; bridge = its sample-in -> '
          'command-out [us]; tick = emulator wake-up lateness [us]; steal = CPU time '
          'the host took from this machine during the run [ms]')
    print(f'{"config":18s} {"rt p50":>6} {"p99":>6} {"p99.9":>7} {"max":>7} {"missed%":>7} '
          f'{"link%":>7} '
          f'{"br p50":>6} {"p99":>6} {"max":>7} {"tick99":>6} {"tickmax":>7} {"ovr":>5} '
          f'{"steal":>6}')
    results: dict[str, list[dict[str, Any]]] = {}
    diagnostics = Diagnostics()
    try:
        with tempfile.TemporaryDirectory(prefix='bench_rig_') as tmp:
            for turn in range(max(args.repeat, 1)):
                for name, config in runs:
                    try:
                        result = measure(config, args.duration, args.warmup, Path(tmp),
                                         diagnostics, args.rate)
                    except (OSError, ValueError, KeyError) as err:
                        print(f'{name:18s} failed: {err}', flush=True)
                        continue
                    results.setdefault(name, []).append(result)
                    label = config if args.repeat <= 1 else replace(
                        config, name=f'{config.name}#{turn + 1}')
                    if config.answerer == 'timer':
                        _print_timer_row(label, result)
                    else:
                        _print_row(label, result)
    finally:
        diagnostics.close()
    by_layout = {name: figures(r[0]) if len(r) == 1 else pooled(r)
                 for name, r in results.items()}
    load = os.getloadavg()
    print(f'load average at the end {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}')
    if args.repeat > 1:
        print(f'pooled over {args.repeat} slices each: missed over all samples, p50 / p99 '
              "the median of the slices', max the largest")
        for name, f in by_layout.items():
            print(f'{name:18s} p50 {f["p50_us"]:6.0f} p99 {f["p99_us"]:6.0f} max '
                  f'{f["max_us"]:7.0f} us, missed {f["missed_pct"]:.3f} % (slices: '
                  + ', '.join(f'{s["missed_pct"]:.3f}' for s in f.get('slices', []))
                  + ')', flush=True)
    print_targets(by_layout, args.rate)
    if args.json:
        document = by_layout if args.layouts is not None else {
            name: r[0] if len(r) == 1 else r for name, r in results.items()}
        args.json.write_text(json.dumps(document, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
