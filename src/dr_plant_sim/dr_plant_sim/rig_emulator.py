"""Rig emulator: the target side of the rig protocol, with the sampled plant in real time.

A separate process, no ROS: ``dr-rig-emulator SCENARIO.yaml`` runs the scenario's
:class:`~dr_plant_sim.sampled.SampledPlant` (sensor noise and resolution, actuator gain
error and extra delay included) at ``sample_rate_hz`` of wall-clock time and speaks the
target side of :mod:`dr_plant_sim.protocol` over UDP on 127.0.0.1.

Tick k (k >= 1) happens at the absolute deadline t_0 + k T (``select`` on the command
socket until about ``spin`` before the deadline, then a short busy wait; commands are
read while waiting). At tick k the emulator

1. drains the command socket (malformed packets are counted by reason and dropped);
2. picks the force for the interval [t_{k-1}, t_k): the newest valid command, ideally
   the one answering sample k - 1 (counted ``on_time``; otherwise ``missed`` and the
   last command is held); zero if that command's ENABLE bit is clear, if no command has
   come yet, or if the watchdog has tripped;
3. advances the plant to t_k (``SampledPlant.write``) and sends the SamplePacket of
   sample k. Sample 0 is sent at t_0, before any command.

So a command that arrives within one period of its sample acts exactly as in the
offline sampled-data simulation (the physics reference's loop): the real-time link adds
no delay until it is late.

A real target is never late; this process can be (the machine may not run it for a few
ms). ``overrun`` says what a tick more than T/2 late does: ``pause`` (the default) starts
the clock again from that tick, t_0 moving by the lateness, as if the target's time had
stopped while it was not running: the plant sees no disturbance and the answerer gets a
whole period for sample k, as from a real target (counted ``paused``, with the time in
``paused_s``); ``catch-up`` keeps the schedule, so the late ticks follow each other at
once and their commands miss (the emulator's lateness then acts on the plant as held
commands, which a real target would not do).

Watchdog: when no valid command packet has arrived for ``watchdog`` seconds (default
0.1 s; any valid packet counts, the bridge's own zero-force keep-alives included), the
output is zero and every SamplePacket carries ``WATCHDOG_TRIPPED`` until a valid packet
arrives again (it re-arms by itself). The output is zero from the first tick after the
timeout, i.e. at most ``watchdog + T`` (plus the tick's jitter) after the last valid
packet. It counts the target's time: with ``overrun`` pause, the emulator's own pauses
(below) do not count, so it never trips earlier than on a target that ran throughout.

At the end (after ``duration``, or on SIGINT / SIGTERM) it prints a summary: the counters
and the jitter of its ticks and the round trip from sending sample k to receiving the
command that answers it, as one JSON line after the human-readable lines.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import select
import signal
import socket
import sys
import threading
import time
from array import array
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .config import PlantSimConfig
from .protocol import (
    MAX_DATAGRAM,
    NO_COMMAND,
    RECEIVE_BUFFER,
    CommandFlag,
    ProtocolError,
    SampleFlag,
    SamplePacket,
    decode_command,
    encode_sample,
)
from .rig_link import quantile
from .sampled import SampledPlant

LOOPBACK = '127.0.0.1'
DEFAULT_PORT = 47001  #: the emulator's command port (the bridge's ``target_port``)
DEFAULT_BRIDGE_PORT = 47000  #: where samples go (the bridge's ``listen_port``)
DEFAULT_WATCHDOG_S = 0.1
DEFAULT_SPIN_S = 200e-6
#: Send times of this many recent samples are kept to match the answers to them.
_SENT_RING = 1 << 14
#: Samples of noise and excitation computed at once (SampledPlant chunk_size).
_CHUNK = 1 << 16
#: A heartbeat gap larger than this is a restart of the sender, not lost packets.
_HEARTBEAT_RESTART = 1 << 16


@dataclass(frozen=True)
class EmulatorOptions:
    """How the emulator runs (the scenario says what it emulates)."""

    port: int = DEFAULT_PORT  #: UDP port it receives commands on (0: any free port)
    bridge_port: int = DEFAULT_BRIDGE_PORT  #: UDP port of the bridge it sends samples to
    watchdog: float = DEFAULT_WATCHDOG_S  #: [s] without a valid command -> output zero
    spin: float = DEFAULT_SPIN_S  #: [s] busy-waited before each deadline (0: none)
    duration: float | None = None  #: [s] of the run; None: the scenario's duration
    #: [s] to wait for a first valid command packet before starting (0: start at once).
    wait_for_bridge: float = 0.0
    #: [s] after the start whose ticks the counters and timing figures leave out.
    warmup: float = 0.0
    #: A tick more than T/2 late: ``pause`` the clock from it, or ``catch-up``.
    overrun: str = 'pause'

    def __post_init__(self) -> None:
        for name in ('port', 'bridge_port'):
            value = getattr(self, name)
            if not 0 <= value <= 65535:
                msg = f'{name} must be in [0, 65535] (got {value})'
                raise ValueError(msg)
        if self.overrun not in ('pause', 'catch-up'):
            msg = f"overrun must be 'pause' or 'catch-up' (got {self.overrun!r})"
            raise ValueError(msg)
        if not self.watchdog > 0.0:
            msg = f'watchdog must be > 0 s (got {self.watchdog})'
            raise ValueError(msg)
        if not 0.0 <= self.spin < 0.1:
            msg = f'spin must be in [0, 0.1) s (got {self.spin})'
            raise ValueError(msg)
        if self.duration is not None and not self.duration > 0.0:
            msg = f'duration must be > 0 s (got {self.duration})'
            raise ValueError(msg)
        for name in ('wait_for_bridge', 'warmup'):
            if not getattr(self, name) >= 0.0:
                msg = f'{name} must be >= 0 s (got {getattr(self, name)})'
                raise ValueError(msg)


@dataclass
class EmulatorCounters:
    """What the emulator counted (see the module docstring for the tick)."""

    samples_sent: int = 0
    send_errors: int = 0  #: sendto failed (e.g. nobody listening gave ECONNREFUSED)
    commands_received: int = 0  #: valid command packets
    on_time: int = 0  #: ticks that applied the command answering the previous sample
    missed: int = 0  #: ticks where that command was not there (held / zero)
    #: Of those, ticks that came less than T/2 after the sample they needed the answer
    #: to (the emulator's own lateness left the answerer no time: a burst after a stall).
    missed_short: int = 0
    late: int = 0  #: answers that arrived after the tick that needed them
    duplicate: int = 0  #: answers to a sample already answered (dropped)
    out_of_order: int = 0  #: answers older than one already received (dropped)
    future: int = 0  #: answers to a sample not sent yet (dropped)
    keepalives: int = 0  #: the bridge's zero-force packets (BRIDGE_TIMEOUT)
    heartbeat_gaps: int = 0  #: command packets lost, from gaps in the heartbeat counter
    sender_restarts: int = 0  #: heartbeat jumps too large to be losses
    watchdog_trips: int = 0  #: times the watchdog zeroed the output
    watchdog_ticks: int = 0  #: ticks with the output zeroed by the watchdog
    saturated: int = 0  #: ticks the actuator clipped the force
    overruns: int = 0  #: ticks that started more than one period late
    paused: int = 0  #: ticks more than T/2 late from which the clock started again
    malformed: dict[str, int] = field(default_factory=dict)  #: by protocol.Reason value


def _quantiles(values: array[int], scale: float) -> dict[str, float]:
    """p50 / p99 / max (and mean, count) of integer nanoseconds, scaled."""
    if not values:
        return {'count': 0}
    ordered = sorted(values)
    n = len(ordered)
    return {'count': n, 'mean': sum(ordered) / n * scale,
            'p50': quantile(ordered, 0.50) * scale, 'p99': quantile(ordered, 0.99) * scale,
            'p999': quantile(ordered, 0.999) * scale, 'max': ordered[-1] * scale}


class RigEmulator:
    """The emulated target: plant, clock, watchdog and the UDP link.

    Parameters
    ----------
    config : PlantSimConfig
        The scenario's plant (its ``mode`` is ignored: the emulator is real time).
    options : EmulatorOptions
        Ports, watchdog, spin, duration.

    The command socket is bound at construction (``port`` 0 gives a free port; see
    :attr:`port`), so a caller can learn the port before :meth:`run`.
    """

    def __init__(self, config: PlantSimConfig, options: EmulatorOptions) -> None:
        if options.duration is not None:
            config = config.model_copy(update={'duration': options.duration})
        self.config = config
        self.options = options
        self.counters = EmulatorCounters()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        try:
            self._sock.bind((LOOPBACK, options.port))
        except OSError as err:
            self._sock.close()
            msg = f'cannot bind the command port {LOOPBACK}:{options.port} ({err.strerror})'
            raise OSError(err.errno, msg) from err
        self._sock.setblocking(False)
        self._bridge = (LOOPBACK, options.bridge_port)
        self._stop = threading.Event()
        self._period_ns = round(1.0e9 / config.sample_rate_hz)
        self._watchdog_ns = round(options.watchdog * 1.0e9)
        self._spin_ns = round(options.spin * 1.0e9)
        #: Wake-up lateness of each tick (actual - deadline) [ns].
        self.tick_lateness_ns: array[int] = array('q')
        #: Sample sent -> its answer received, for each answer received once [ns].
        self.round_trip_ns: array[int] = array('q')
        self._sent_ns = [0] * _SENT_RING
        self._reset_link()
        self.elapsed_s = 0.0  #: wall time of the run [s]
        self.ticking_s = 0.0  #: from the start of the statistics to the last tick [s]
        self.paused_ns = 0  #: total lateness the clock was paused for (``overrun`` pause)
        self.finished = False

    def _reset_link(self) -> None:
        self._last_sent = -1  # newest sample sent
        self._answer_seq = -1  # newest controller answer accepted
        self._answer_u = 0.0
        self._answer_enabled = False
        self._keepalive = False  # the newest packet was a bridge keep-alive
        self._last_valid_ns: int | None = None
        #: Pauses of the clock (``overrun`` pause) since the last valid packet: the
        #: watchdog counts the target's time, which stands still in a pause.
        self._paused_since_valid_ns = 0
        self._heartbeat: int | None = None
        self._tripped = False

    # -- the link --------------------------------------------------------------------

    @property
    def port(self) -> int:
        """The UDP port commands are received on."""
        return int(self._sock.getsockname()[1])

    def stop(self) -> None:
        """Ask :meth:`run` to end after the current tick (thread- and signal-safe)."""
        self._stop.set()

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()

    def _drain(self) -> None:
        """Read every pending datagram; accept, count or drop each."""
        sock = self._sock
        counters = self.counters
        while True:
            try:
                data = sock.recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. an ICMP error reported on the socket
                continue
            now = time.perf_counter_ns()
            try:
                packet = decode_command(data)
            except ProtocolError as err:
                key = err.reason.value
                counters.malformed[key] = counters.malformed.get(key, 0) + 1
                continue
            counters.commands_received += 1
            self._last_valid_ns = now
            self._paused_since_valid_ns = 0
            heartbeat = packet.heartbeat
            if self._heartbeat is not None:
                gap = (heartbeat - self._heartbeat - 1) % (1 << 32)
                if gap >= _HEARTBEAT_RESTART:
                    if gap != (1 << 32) - 1:  # -1: a duplicated / reordered packet
                        counters.sender_restarts += 1
                else:
                    counters.heartbeat_gaps += gap
            self._heartbeat = heartbeat
            if packet.flags & CommandFlag.BRIDGE_TIMEOUT:
                counters.keepalives += 1
                self._keepalive = True
                continue
            seq = packet.sequence
            if seq > self._last_sent:
                counters.future += 1
                continue
            if seq == self._answer_seq:
                counters.duplicate += 1
                continue
            if seq < self._answer_seq:
                counters.out_of_order += 1
                continue
            # The newest answer so far. Answers to sample k are needed at tick k + 1,
            # the one after the newest sample sent.
            if seq < self._last_sent:
                counters.late += 1
            if seq > self._last_sent - _SENT_RING:
                self.round_trip_ns.append(now - self._sent_ns[seq % _SENT_RING])
            self._answer_seq = seq
            self._answer_u = packet.u
            self._answer_enabled = bool(packet.flags & CommandFlag.ENABLE)
            self._keepalive = False

    def _wait_until(self, deadline: int) -> int:
        """Read commands until ``deadline`` [perf_counter ns]; return the time woken."""
        sock = self._sock
        spin = self._spin_ns
        while True:
            now = time.perf_counter_ns()
            remaining = deadline - now
            if remaining <= 0:
                return now
            if remaining > spin:
                ready, _, _ = select.select([sock], [], [], (remaining - spin) * 1.0e-9)
                if ready:
                    self._drain()
            else:
                self._drain()

    def _send(self, packet: SamplePacket, now: int) -> None:
        self._sent_ns[packet.sequence % _SENT_RING] = now
        self._last_sent = packet.sequence
        try:
            self._sock.sendto(encode_sample(packet), self._bridge)
        except OSError:
            self.counters.send_errors += 1
        else:
            self.counters.samples_sent += 1

    def _wait_for_bridge(self) -> bool:
        """Block until a valid command packet arrives (True) or the wait times out."""
        end = time.perf_counter_ns() + round(self.options.wait_for_bridge * 1.0e9)
        while not self._stop.is_set():
            now = time.perf_counter_ns()
            if now >= end:
                return False
            select.select([self._sock], [], [], min(0.05, (end - now) * 1.0e-9))
            before = self.counters.commands_received
            self._drain()
            if self.counters.commands_received > before:
                self.counters = EmulatorCounters()
                self._reset_link()
                return True
        return False

    # -- the run -----------------------------------------------------------------------

    def run(self) -> EmulatorCounters:
        """Run the scenario in real time; return the counters.

        Returns early (with the counters so far) after :meth:`stop`.

        Raises
        ------
        TimeoutError
            If ``wait_for_bridge`` > 0 and no valid command packet came in that time.
        """
        if self.options.wait_for_bridge > 0.0 and not self._wait_for_bridge():
            if self._stop.is_set():
                return self.counters
            msg = f'no valid command packet within {self.options.wait_for_bridge} s'
            raise TimeoutError(msg)
        # Noise and excitation of up to _CHUNK samples are computed at once (about 1 ms a
        # 4096-sample chunk, 10-20 ms for _CHUNK on this machine): the default runs load
        # once, before the first tick; a longer one takes a late tick every _CHUNK samples.
        plant = SampledPlant(self.config, chunk_size=_CHUNK)
        n = plant.n_samples
        # A full collection of everything imported takes 15-25 ms: freeze it, so that
        # the collections the loop may trigger only look at the loop's own objects.
        gc.collect()
        gc.freeze()
        counters = self.counters
        period = self._period_ns
        watchdog = self._watchdog_ns
        lateness_log = self.tick_lateness_ns
        pause = self.options.overrun == 'pause'
        t0 = started = time.perf_counter_ns()
        self._last_valid_ns = t0  # the watchdog counts from the start
        m = plant.read()
        first_flags = SampleFlag.LAST if n == 1 else SampleFlag.NONE
        self._send(SamplePacket(0, 0, m.x_p, m.x_a, m.excitation, first_flags, NO_COMMAND,
                                0.0), t0)
        warmup = round(self.options.warmup * self.config.sample_rate_hz)
        stats_start = t0
        k = 0
        for k in range(1, n):
            if self._stop.is_set():
                break
            if k == warmup:  # statistics from here on
                counters = self.counters = EmulatorCounters()
                lateness_log = self.tick_lateness_ns = array('q')
                self.round_trip_ns = array('q')
                self.paused_ns = 0
                stats_start = t0 + (k - 1) * period
            deadline = t0 + k * period
            now = self._wait_until(deadline)
            self._drain()
            lateness = now - deadline
            lateness_log.append(lateness)
            if lateness > period:
                counters.overruns += 1
            if pause and lateness > period // 2:
                t0 += lateness  # the target's time stood still while it was not running
                self.paused_ns += lateness
                # Of a packet read during the pause, only the pause after it counts.
                self._paused_since_valid_ns += lateness - max(0, self._last_valid_ns - deadline)
                counters.paused += 1
            flags = SampleFlag.NONE
            silent = now - self._last_valid_ns - self._paused_since_valid_ns
            if silent > watchdog:  # of the target's time
                if not self._tripped:
                    counters.watchdog_trips += 1
                    self._tripped = True
                counters.watchdog_ticks += 1
                flags |= SampleFlag.WATCHDOG_TRIPPED
                u = 0.0
            else:
                self._tripped = False
                enabled = self._answer_enabled and not self._keepalive
                u = self._answer_u if enabled else 0.0
                if enabled:
                    flags |= SampleFlag.ACTUATOR_ENABLED
            if self._answer_seq == k - 1:
                counters.on_time += 1
            else:
                counters.missed += 1
                flags |= SampleFlag.COMMAND_MISSED
                if now - self._sent_ns[(k - 1) % _SENT_RING] < period // 2:
                    counters.missed_short += 1
            saturations = plant.saturation_count
            plant.write(u)
            if plant.saturation_count != saturations:
                counters.saturated += 1
                flags |= SampleFlag.SATURATED
            if k == n - 1:
                flags |= SampleFlag.LAST
            m = plant.read()
            command = self._answer_seq if self._answer_seq >= 0 else NO_COMMAND
            self._send(SamplePacket(k, now - t0, m.x_p, m.x_a, m.excitation, flags, command,
                                    u), now)
            self.ticking_s = (now - stats_start) * 1.0e-9
        else:
            self.finished = True
            # The answer to the last sample, for the round-trip figures.
            self._wait_until(time.perf_counter_ns() + 2 * period)
            self._drain()
        self.elapsed_s = (time.perf_counter_ns() - started) * 1.0e-9
        return counters

    def summary(self) -> dict[str, Any]:
        """Counters, timing figures [us] and the run's settings, JSON-ready."""
        counters = asdict(self.counters)
        ticks = len(self.tick_lateness_ns)
        rate = ticks / self.ticking_s if self.ticking_s > 0 else 0.0
        return {
            'finished': self.finished,
            'samples': self.counters.samples_sent,
            'ticks': ticks,
            'elapsed_s': self.elapsed_s,
            'ticking_s': self.ticking_s,
            'achieved_rate_hz': rate,
            'sample_rate_hz': self.config.sample_rate_hz,
            'watchdog_s': self.options.watchdog,
            'spin_s': self.options.spin,
            'warmup_s': self.options.warmup,
            'overrun': self.options.overrun,
            'paused_s': self.paused_ns * 1.0e-9,
            'missed_fraction': self.counters.missed / ticks if ticks else 0.0,
            #: Missed although the answerer had at least T/2: what the link is to blame for.
            'missed_link_fraction': ((self.counters.missed - self.counters.missed_short)
                                     / ticks if ticks else 0.0),
            'tick_lateness_us': _quantiles(self.tick_lateness_ns, 1.0e-3),
            'round_trip_us': _quantiles(self.round_trip_ns, 1.0e-3),
            'counters': counters,
        }


def format_summary(summary: dict[str, Any]) -> str:
    """Format :meth:`RigEmulator.summary` as a few human-readable lines."""
    c = summary['counters']
    lines = [
        f'dr-rig-emulator: {summary["samples"]} samples in {summary["elapsed_s"]:.3f} s '
        f'({summary["achieved_rate_hz"]:.1f} Hz of {summary["sample_rate_hz"]:g}); '
        f'finished: {summary["finished"]}',
        f'  commands: {c["commands_received"]} valid, on time {c["on_time"]}, missed '
        f'{c["missed"]} ({100 * summary["missed_fraction"]:.3f} %; '
        f'{100 * summary["missed_link_fraction"]:.3f} % with >= T/2 to answer), late {c["late"]}, '
        f'duplicate {c["duplicate"]}, out of order {c["out_of_order"]}, future '
        f'{c["future"]}, lost (heartbeat) {c["heartbeat_gaps"]}, keep-alives '
        f'{c["keepalives"]}, malformed {c["malformed"] or 0}',
        f'  watchdog ({summary["watchdog_s"]:g} s): {c["watchdog_trips"]} trips, '
        f'{c["watchdog_ticks"]} ticks zeroed; saturated {c["saturated"]}; overruns '
        f'{c["overruns"]}; paused {c["paused"]} ({summary["paused_s"]:.3f} s, '
        f'{summary["overrun"]}); send errors {c["send_errors"]}',
    ]
    for name in ('tick_lateness_us', 'round_trip_us'):
        q = summary[name]
        if q.get('count'):
            lines.append(f'  {name}: p50 {q["p50"]:.1f}, p99 {q["p99"]:.1f}, '
                         f'p99.9 {q["p999"]:.1f}, max {q["max"]:.1f} (n = {q["count"]})')
    return '\n'.join(lines)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='dr-rig-emulator',
        description="Emulated real-time target: the scenario's plant in real time, speaking "
                    'the rig protocol over UDP on 127.0.0.1.')
    parser.add_argument('scenario', type=Path, help='scenario file (its plant_sim section)')
    parser.add_argument('--port', type=int, default=DEFAULT_PORT,
                        help=f'UDP port for commands (0: any free port; default {DEFAULT_PORT})')
    parser.add_argument('--bridge-port', type=int, default=DEFAULT_BRIDGE_PORT,
                        help=f'UDP port of the bridge, where samples go '
                             f'(default {DEFAULT_BRIDGE_PORT})')
    parser.add_argument('--duration', type=float, default=None,
                        help="run length [s] (default: the scenario's duration)")
    parser.add_argument('--watchdog', type=float, default=DEFAULT_WATCHDOG_S,
                        help=f'output zero after this long without a valid command [s] '
                             f'(default {DEFAULT_WATCHDOG_S})')
    parser.add_argument('--spin', type=float, default=DEFAULT_SPIN_S,
                        help=f'busy-wait this long before each deadline [s] '
                             f'(default {DEFAULT_SPIN_S}; 0: sleep only)')
    parser.add_argument('--wait-for-bridge', type=float, default=0.0, metavar='S',
                        help='start only when a first valid command packet arrives, waiting '
                             'at most S seconds (default 0: start at once)')
    parser.add_argument('--warmup', type=float, default=0.0, metavar='S',
                        help='leave the first S seconds out of the counters and timing '
                             'figures (default 0)')
    parser.add_argument('--overrun', choices=('pause', 'catch-up'), default='pause',
                        help='a tick more than T/2 late: start the clock again from it, as a '
                        'real target that is never late (pause, default), or keep the '
                        'schedule (catch-up: the late ticks run at once, their commands miss)')
    parser.add_argument('--priority', type=int, default=0, metavar='N',
                        help='run with the real-time scheduling policy SCHED_FIFO at priority '
                             'N (1-99; needs the permission; default 0: normal scheduling)')
    parser.add_argument('--set', action='append', default=[], metavar='NODE.NAME=VALUE',
                        help='override a scenario value, e.g. plant_sim.sensor.noise_std=0')
    parser.add_argument('--summary', type=Path, default=None,
                        help='also write the summary as JSON to this file')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``dr-rig-emulator``: exit 0 when the run finished, 130 when interrupted."""
    args = _parser().parse_args(argv)
    from .config import load_plant_config

    try:
        plant = load_plant_config(args.scenario, args.set)
        options = EmulatorOptions(port=args.port, bridge_port=args.bridge_port,
                                  watchdog=args.watchdog, spin=args.spin,
                                  duration=args.duration,
                                  wait_for_bridge=args.wait_for_bridge,
                                  warmup=args.warmup, overrun=args.overrun)
        emulator = RigEmulator(plant, options)
    except (ValueError, OSError) as err:
        print(f'dr-rig-emulator: error: {err}', file=sys.stderr, flush=True)
        return 2

    if args.priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
        except (OSError, ValueError) as err:
            print(f'dr-rig-emulator: warning: SCHED_FIFO priority {args.priority} refused '
                  f'({err}); running with normal scheduling', file=sys.stderr, flush=True)

    def interrupt(signum: int, frame: object) -> None:  # noqa: ARG001
        emulator.stop()

    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)
    plant = emulator.config
    # The first line says where it listens: launchers and tests read the port from it.
    print(f'dr-rig-emulator: listening on {LOOPBACK}:{emulator.port}, samples to '
          f'{LOOPBACK}:{options.bridge_port}, {plant.n_samples} samples at '
          f'{plant.sample_rate_hz:g} Hz, watchdog {options.watchdog:g} s', flush=True)
    code = 0
    try:
        emulator.run()
    except TimeoutError as err:
        print(f'dr-rig-emulator: error: {err}', file=sys.stderr, flush=True)
        code = 1
    finally:
        emulator.close()
    summary = emulator.summary()
    if code == 0 and not emulator.finished:
        code = 130
    print(format_summary(summary), flush=True)
    print('summary ' + json.dumps(summary), flush=True)
    if args.summary is not None:
        args.summary.write_text(json.dumps(summary, indent=1) + '\n', encoding='utf-8')
    return code


if __name__ == '__main__':
    sys.exit(main())
