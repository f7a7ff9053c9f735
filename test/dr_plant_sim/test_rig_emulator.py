"""``dr-rig-emulator`` alone over loopback UDP, with this test as its bridge.

The emulator runs as its console script (a process of its own, real time at 1 kHz); the
test answers its samples over UDP and checks what the SamplePackets report back: the
command applied to each interval (``command_sequence``, ``u_applied``), the flags, the
timestamps, and the watchdog. Timing bounds leave room for a loaded 2-core machine: a
tick may be late by milliseconds there, so the tests bound what the emulator guarantees
(no zeroing before the watchdog time, zeroing within watchdog + T + the tick's
lateness) rather than the machine's jitter.
"""

from __future__ import annotations

import importlib.util
import itertools
import math
import struct
import time
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from dr_plant_sim.protocol import (
    CommandFlag,
    CommandPacket,
    SampleFlag,
    SamplePacket,
    encode_command,
)


def _helpers() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        'rig_helpers', Path(__file__).with_name('rig_helpers.py'))
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


rig = _helpers()
T = rig.PERIOD
WATCHDOG = 0.1
# How late a tick may be on a loaded 2-core machine (sleep overshoot, other processes).
SLACK = 0.05


def u_of(k: int) -> float:
    """Return a distinct command for each sample [N]."""
    return 1e-3 * (k % 7) + 1e-4


@pytest.fixture
def client() -> Iterator[object]:
    sock = rig.client_socket()
    try:
        yield sock
    finally:
        sock.close()


def answer(sock: object, packet: SamplePacket, heartbeat: int, u: float | None = None,
           flags: CommandFlag = CommandFlag.ENABLE, address: tuple[str, int] = ('', 0)) -> None:
    value = u_of(packet.sequence) if u is None else u
    sock.sendto(encode_command(CommandPacket(packet.sequence, value, heartbeat, flags)),  # type: ignore[attr-defined]
                address)


def exchange(client: object, emulator: object,
             on_packet: Callable[[SamplePacket], None]) -> tuple[list[SamplePacket], int, str,
                                                                 dict[str, Any]]:
    """Receive every sample up to LAST, ``on_packet`` answering; then the emulator's end.

    Returns the packets, the emulator's exit code, its output and its JSON summary; the
    emulator is killed if anything fails on the way.
    """
    packets: list[SamplePacket] = []
    try:
        deadline = time.monotonic() + 30.0
        while (packet := rig.receive(client, deadline)) is not None:
            packets.append(packet)
            on_packet(packet)
            if packet.flags & SampleFlag.LAST:
                break
        code, output, summary = emulator.finish()  # type: ignore[attr-defined]
    finally:
        emulator.kill()  # type: ignore[attr-defined]
    return packets, code, output, summary


class Answerer:
    """Answers samples as a bridge would, numbering its packets (heartbeat)."""

    def __init__(self, client: object, emulator: object) -> None:
        self.client, self.address, self.heartbeat = client, emulator.address, 0  # type: ignore[attr-defined]

    def __call__(self, packet: SamplePacket, **kwargs: Any) -> None:
        self.heartbeat += 1
        answer(self.client, packet, self.heartbeat, address=self.address, **kwargs)


def test_samples_commands_timing_and_malformed_packets(client: object, tmp_path: Path) -> None:
    emulator = rig.EmulatorProcess(client.getsockname()[1], tmp_path, '--duration', '1.5',  # type: ignore[attr-defined]
                                   '--watchdog', str(WATCHDOG))
    reply = Answerer(client, emulator)
    garbage = [
        b'',  # short
        b'DRCP\x01',  # short
        encode_command(CommandPacket(1, 0.0, 0))[:-1],  # wrong length
        struct.pack('<4sH', b'DRCP', 9) + bytes(26),  # wrong version
        b'XXXX' + bytes(28),  # bad magic
        bytes(encode_command(CommandPacket(1, 0.0, 0))[:-1]) + b'\x00',  # bad checksum
    ]
    nan_body = struct.pack('<4sHHQdI', b'DRCP', 1, 1, 1, math.nan, 0)
    garbage.append(nan_body + struct.pack('<I', zlib.crc32(nan_body)))  # NaN u

    def on_packet(packet: SamplePacket) -> None:
        if packet.sequence == 300:
            for data in garbage:
                client.sendto(data, emulator.address)  # type: ignore[attr-defined]
        reply(packet)
        if packet.sequence == 600:  # once more: a duplicate, and one for the future
            reply(packet)
            reply(packet._replace(sequence=650))

    packets, code, output, summary = exchange(client, emulator, on_packet)
    assert code == 0, output
    # Every sample, in order, once; LAST on the last only.
    assert [p.sequence for p in packets] == list(range(1500))
    assert [bool(p.flags & SampleFlag.LAST) for p in packets] == [False] * 1499 + [True]
    # Target timestamps: sample k at about k T (a late tick is late, never early).
    for p in packets:
        assert p.timestamp_ns >= round(p.sequence * T * 1e9)
    lateness = sorted(p.timestamp_ns * 1e-9 - p.sequence * T for p in packets)
    assert lateness[len(lateness) // 2] < 1e-3
    assert all(math.isfinite(p.excitation) for p in packets)
    # Each interval applied the newest command: normally the answer to the sample before.
    # (How many were on time is the machine's business: bench/bench_rig_latency.py
    # measures it; at a load average of 5 a third of this test's answers came late.)
    on_time = [p for p in packets[1:] if not p.flags & SampleFlag.COMMAND_MISSED]
    assert on_time
    for p in on_time:
        assert p.command_sequence == p.sequence - 1
        assert p.u_applied == u_of(p.sequence - 1)
        assert p.flags & SampleFlag.ACTUATOR_ENABLED
        assert not p.flags & SampleFlag.WATCHDOG_TRIPPED
    for p in packets[1:]:
        if p.flags & SampleFlag.COMMAND_MISSED:  # held: the newest command before it
            if p.command_sequence == 2**64 - 1:  # none yet: zero
                assert p.u_applied == 0.0
                continue
            assert p.command_sequence < p.sequence - 1
            assert p.u_applied == u_of(p.command_sequence)
    assert packets[0].command_sequence == 2**64 - 1 and packets[0].u_applied == 0.0
    # The summary counts what happened, the malformed packets by kind.
    counters = summary['counters']
    assert summary['finished'] and summary['samples'] == 1500 and summary['ticks'] == 1499
    assert counters['on_time'] == len(on_time)
    assert counters['on_time'] + counters['missed'] == 1499
    assert counters['malformed'] == {'short': 2, 'wrong_length': 1, 'wrong_version': 1,
                                     'bad_magic': 1, 'bad_checksum': 1, 'not_finite': 1}
    assert counters['duplicate'] == 1 and counters['future'] == 1
    assert counters['heartbeat_gaps'] == 0 and counters['watchdog_trips'] == 0
    assert summary['round_trip_us']['count'] >= 1499
    # The schedule: 1 kHz of the target's clock (wall time less the pauses, ``overrun``).
    assert summary['overrun'] == 'pause'
    assert summary['paused_s'] >= 0.5e-3 * counters['paused']  # each pause is > T/2
    target_rate = summary['ticks'] / (summary['ticking_s'] - summary['paused_s'])
    assert 990.0 < target_rate < 1010.0
    assert 'samples in' in output and 'summary {' in output


def test_watchdog_zeroes_after_its_timeout_on_the_next_tick_and_rearms(
        client: object, tmp_path: Path) -> None:
    """Zero u no earlier than WATCHDOG after the last command, then re-arm.

    The zero comes on the first tick that would have held the command longer than
    WATCHDOG, and the next command enables the output again. The wall-clock latency of
    that tick (WATCHDOG + at most T on an idle machine) is printed, not asserted: a
    loaded machine delays the target's ticks.
    """
    emulator = rig.EmulatorProcess(client.getsockname()[1], tmp_path, '--duration', '1.2',  # type: ignore[attr-defined]
                                   '--watchdog', str(WATCHDOG))
    reply = Answerer(client, emulator)
    answered: list[int] = []

    def on_packet(packet: SamplePacket) -> None:
        k = packet.sequence
        if k <= 400 or k >= 800:  # silent for 0.4 s in between
            reply(packet)
            if k <= 400:
                answered.append(k)

    packets, code, output, summary = exchange(client, emulator, on_packet)
    last_answered = answered[-1] if answered else -1
    assert code == 0, output
    by_k = {p.sequence: p for p in packets}
    assert last_answered == 400 and len(by_k) == 1200
    # The intervals that applied an answer to sample 800 or later (after the silence).
    resumed = [p for p in packets if p.command_sequence != 2**64 - 1
               and p.command_sequence >= 800]
    # (A stall of this test process for WATCHDOG under load trips it at other times too:
    # look at the silence only.)
    tripped = [p for p in packets if p.flags & SampleFlag.WATCHDOG_TRIPPED
               and last_answered < p.sequence < resumed[0].sequence]
    first = tripped[0]
    waited = (first.timestamp_ns - by_k[last_answered].timestamp_ns) * 1e-9
    # The last command arrived after sample 400 was sent: never zero before WATCHDOG.
    assert WATCHDOG < waited, waited
    # Until then the last command is held, from the tick that first applied it (the
    # answer had arrived by then) to the tick before the first zero, which still ran
    # within WATCHDOG of it: no tick after the timeout missed it, whatever the load.
    held = [p for p in packets[last_answered:first.sequence]
            if p.command_sequence == last_answered]
    assert held and held[-1].sequence == first.sequence - 1
    assert (held[-1].timestamp_ns - held[0].timestamp_ns) * 1e-9 <= WATCHDOG
    # Unloaded, the zero comes WATCHDOG + at most T after the answer (printed only).
    tick_lateness = first.timestamp_ns * 1e-9 - first.sequence * T
    print(f'watchdog: zero {waited * 1e3:.1f} ms after sample {last_answered} was sent '
          f'(tick lateness {tick_lateness * 1e3:.2f} ms)')
    assert [p.sequence for p in held] == list(range(held[0].sequence, first.sequence))
    for p in held:
        assert p.flags & SampleFlag.ACTUATOR_ENABLED
        assert not p.flags & SampleFlag.WATCHDOG_TRIPPED
        assert p.u_applied == u_of(last_answered)
    for p in tripped:
        assert p.u_applied == 0.0 and not p.flags & SampleFlag.ACTUATOR_ENABLED
    # Zero to the end of the silence; it re-arms by itself at the first valid command:
    # the first interval that applies an answer again is enabled.
    assert [p.sequence for p in tripped] == list(range(first.sequence,
                                                       resumed[0].sequence))
    assert all(p.flags & SampleFlag.ACTUATOR_ENABLED for p in resumed[:5])
    counters = summary['counters']
    assert counters['watchdog_trips'] >= 1
    assert counters['watchdog_ticks'] >= len(tripped)


def test_enable_bit_keepalives_and_waiting_for_the_bridge(client: object,
                                                          tmp_path: Path) -> None:
    # A watchdog of 1 s: the zero force at the end comes from the keep-alives alone.
    emulator = rig.EmulatorProcess(client.getsockname()[1], tmp_path, '--duration', '0.6',  # type: ignore[attr-defined]
                                   '--watchdog', '1.0', '--wait-for-bridge', '20')
    packets: list[SamplePacket] = []
    try:
        time.sleep(0.3)
        with pytest.raises(TimeoutError):  # it waits: nothing is sent yet
            client.recv(2048)  # type: ignore[attr-defined]
        heartbeat = 1
        keepalive = CommandPacket(0, 0.0, heartbeat, CommandFlag.BRIDGE_TIMEOUT)
        client.sendto(encode_command(keepalive), emulator.address)  # type: ignore[attr-defined]
        deadline = time.monotonic() + 30.0
        while (packet := rig.receive(client, deadline)) is not None:
            packets.append(packet)
            heartbeat += 1
            k = packet.sequence
            if k < 200:  # u = 1 N, but ENABLE clear: zero force
                answer(client, packet, heartbeat, u=1.0, flags=CommandFlag.NONE,
                       address=emulator.address)
            elif k < 400:  # enabled
                answer(client, packet, heartbeat, address=emulator.address)
            else:  # keep-alives only (the controller stopped, the bridge did not)
                client.sendto(encode_command(keepalive._replace(sequence=k,  # type: ignore[attr-defined]
                                                                heartbeat=heartbeat)),
                              emulator.address)
            if packet.flags & SampleFlag.LAST:
                break
        code, output, summary = emulator.finish()
    finally:
        emulator.kill()
    assert code == 0, output
    assert [p.sequence for p in packets] == list(range(600))
    # By the command each interval applied (the test may lag behind under load):
    applied = [p for p in packets if p.command_sequence != 2**64 - 1]
    for p in applied:
        if p.command_sequence < 200:  # u = 1 N with ENABLE clear: zero
            assert p.u_applied == 0.0 and not p.flags & SampleFlag.ACTUATOR_ENABLED
    enabled = [p for p in applied if 200 <= p.command_sequence < 400]
    assert enabled[-1].command_sequence == 399  # every answer arrives, late or not
    # Keep-alives do not move command_sequence: once the first one is in, zero to the end.
    last_enabled = max(p.sequence for p in packets if p.flags & SampleFlag.ACTUATOR_ENABLED)
    for p in enabled:
        if p.sequence <= last_enabled:
            assert p.u_applied == u_of(p.command_sequence)
    assert last_enabled < 590
    for p in packets[last_enabled + 1:]:
        assert p.u_applied == 0.0 and p.command_sequence == 399
        assert not p.flags & SampleFlag.WATCHDOG_TRIPPED
    counters = summary['counters']
    assert counters['watchdog_trips'] == 0
    assert counters['keepalives'] >= 150


@pytest.mark.parametrize('overrun', ['pause', 'catch-up'])
def test_a_stalled_emulator_pauses_its_clock_or_catches_up(client: object, tmp_path: Path,
                                                           overrun: str) -> None:
    # SIGSTOP the emulator for 60 ms after sample 300, as the machine might: with
    # ``pause`` its clock stands still (consecutive timestamps stay T apart, the test's
    # answers all arrive in time), with ``catch-up`` the late ticks follow at once (the
    # stall shows in the timestamps) and commands that come later than that miss.
    import signal

    emulator = rig.EmulatorProcess(client.getsockname()[1], tmp_path, '--duration', '0.8',  # type: ignore[attr-defined]
                                   '--overrun', overrun, '--watchdog', '1.0')
    reply = Answerer(client, emulator)

    def on_packet(packet: SamplePacket) -> None:
        reply(packet)
        if packet.sequence == 300:
            emulator.process.send_signal(signal.SIGSTOP)
            time.sleep(0.06)
            emulator.process.send_signal(signal.SIGCONT)

    packets, code, output, summary = exchange(client, emulator, on_packet)
    assert code == 0, output
    assert [p.sequence for p in packets] == list(range(800))
    gaps = [(b.timestamp_ns - a.timestamp_ns) * 1e-9 for a, b in itertools.pairwise(packets)]
    counters = summary['counters']
    if overrun == 'pause':
        assert counters['paused'] >= 1 and summary['paused_s'] >= 0.05
        assert max(gaps[299:310]) < 1.5 * T  # no jump in the target's time
        # How many of the test's answers miss after the stall depends on how this test
        # process is scheduled on a loaded machine (seen: 4), not on the emulator: not
        # asserted (the clock's pause above is what the design guarantees).
    else:
        assert counters['paused'] == 0 and summary['paused_s'] == 0.0
        assert max(gaps[299:310]) > 0.05  # the late tick's timestamp shows the stall
        # ... and the ticks it owes follow back to back (how many of their commands miss
        # then depends on how fast this test answers: not asserted).
        assert sum(gap < T / 2 for gap in gaps[300:370]) >= 40


def test_watchdog_after_a_pause_counts_from_a_packet_read_during_it(client: object,
                                                                    tmp_path: Path) -> None:
    # The emulator is stopped for 60 ms; a valid packet arrives during the stop (read
    # when it resumes), then nothing more: the watchdog must trip WATCHDOG of the
    # target's time after that packet, not WATCHDOG after it less the pause.
    import signal

    emulator = rig.EmulatorProcess(client.getsockname()[1], tmp_path, '--duration', '0.8',  # type: ignore[attr-defined]
                                   '--watchdog', str(WATCHDOG))
    reply = Answerer(client, emulator)

    def on_packet(packet: SamplePacket) -> None:
        if packet.sequence <= 300:
            reply(packet)
        if packet.sequence == 300:
            emulator.process.send_signal(signal.SIGSTOP)
            time.sleep(0.03)
            reply(packet)  # a duplicate answer is still a valid packet
            time.sleep(0.03)
            emulator.process.send_signal(signal.SIGCONT)

    packets, code, output, summary = exchange(client, emulator, on_packet)
    assert code == 0, output
    assert summary['counters']['paused'] >= 1
    resumed = packets[301]  # the first tick after the stop, when the packet was read
    first_zero = next(p for p in packets if p.flags & SampleFlag.WATCHDOG_TRIPPED)
    waited = (first_zero.timestamp_ns - resumed.timestamp_ns) * 1e-9
    assert WATCHDOG <= waited <= WATCHDOG + 0.01, waited


def test_bad_arguments_exit_2(tmp_path: Path) -> None:
    import subprocess

    bad = tmp_path / 'bad.yaml'
    bad.write_text('plant_sim: {ros__parameters: {sample_rate_hz: -1.0}}\n')
    for args in ([str(bad)], [str(rig.SCENARIO), '--watchdog', '0'],
                 [str(rig.SCENARIO), '--port', '70000']):
        result = subprocess.run([str(rig.EMULATOR), *args], capture_output=True, text=True,
                                timeout=60)
        assert result.returncode == 2, result
        assert 'error' in result.stderr
