"""``hardware_bridge`` in-process against ``dr-rig-emulator`` in a process of its own.

Launch-free: the bridge and a test node that plays the controller (it answers every
``DisplacementSample`` with an ``ActuationCommand`` for the same sample) share a private
rclpy ``Context`` and one EventsExecutor; the emulator is the console script on
127.0.0.1 with free ports. Then each end is taken away: the emulator killed (the bridge
reports the link lost), the bridge killed (the emulator's watchdog zeroes the
actuator within its stated time), the controller silent (the bridge's keep-alives zero
the actuator before the watchdog would).
"""

from __future__ import annotations

import importlib.util
import os
import socket
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from dr_common.parameters import ParameterError  # noqa: E402
from dr_common.ros.topics import ACTUATION, DISPLACEMENTS, SAMPLE_QOS  # noqa: E402
from dr_plant_sim.hardware_bridge_node import HardwareBridge  # noqa: E402
from dr_plant_sim.protocol import SampleFlag, SamplePacket, encode_sample  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.lifecycle import TransitionCallbackReturn  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from dr_interfaces.msg import ActuationCommand, DisplacementSample  # noqa: E402

pytestmark = pytest.mark.ros


def _helpers() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        'rig_helpers', Path(__file__).with_name('rig_helpers.py'))
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


rig = _helpers()
T = rig.PERIOD
WATCHDOG = 0.1  # the emulator's
SAMPLE_TIMEOUT = 0.3  # the bridge's
COMMAND_TIMEOUT = 0.05  # the bridge's
TIMEOUT_S = 30.0  # bounds a broken middleware only


def u_of(k: int) -> float:
    return 1e-3 * (k % 7) + 1e-4


class Harness:
    """The bridge and a controller stand-in on one EventsExecutor, private context.

    Both nodes live in a namespace of their own: another test session that happens to
    share the ROS domain (1 in 101 here) then cannot feed this one's topics (seen once:
    samples arriving twice).
    """

    made = 0

    def __init__(self, **parameters: Any) -> None:
        Harness.made += 1
        namespace = f'/rig_test_{os.getpid()}_{Harness.made}'
        self.context = Context()
        rclpy.init(context=self.context)
        self.nodes: list[Any] = []
        self.executor: EventsExecutor | None = None
        try:
            values = {'listen_port': 0, 'target_port': 0, 'sample_timeout': SAMPLE_TIMEOUT,
                      'command_timeout': COMMAND_TIMEOUT, 'diagnostics_period': 0.2,
                      **parameters}
            self.bridge = HardwareBridge(context=self.context, namespace=namespace,
                                         parameter_overrides=[
                Parameter(name, value=value) for name, value in values.items()])
            self.nodes.append(self.bridge)
            # A lifecycle node: unconfigured until told (dr-experiment does it so).
            assert self.bridge.lifecycle_state == 'unconfigured'
            assert self.bridge.trigger_configure() == TransitionCallbackReturn.SUCCESS
            assert self.bridge.trigger_activate() == TransitionCallbackReturn.SUCCESS
            self.peer = rclpy.create_node('bridge_test_controller', context=self.context,
                                          namespace=namespace)
            self.nodes.append(self.peer)
            self.samples: list[DisplacementSample] = []
            self.statuses: list[DiagnosticStatus] = []
            self.answering = True
            self.commands = self.peer.create_publisher(ActuationCommand, ACTUATION,
                                                       SAMPLE_QOS)
            self.peer.create_subscription(DisplacementSample, DISPLACEMENTS, self._on_sample,
                                          SAMPLE_QOS)
            self.peer.create_subscription(DiagnosticArray, 'diagnostics', self._on_diagnostics,
                                          10)
            self.executor = EventsExecutor(context=self.context)
            for node in self.nodes:
                self.executor.add_node(node)
            assert self.spin_until(lambda: self.bridge.graph_ready
                                   and self.commands.get_subscription_count() >= 1
                                   and self.bridge._publisher.get_subscription_count() >= 1)
        except BaseException:
            self.close()
            raise

    def _on_sample(self, msg: DisplacementSample) -> None:
        self.samples.append(msg)
        if self.answering:
            self.commands.publish(ActuationCommand(sample=msg.sample, u=u_of(msg.sample),
                                                   enabled=True))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        self.statuses.extend(msg.status)

    def kill_bridge(self) -> None:
        """Take the bridge away as a killed process goes: not another packet sent.

        (Destroying the node would deactivate it first, which zeroes the target with a
        last command: test_rig_loop.py checks that.)
        """
        assert self.executor is not None
        bridge = self.bridge
        self.executor.remove_node(bridge)
        self.nodes.remove(bridge)
        bridge._active = False  # noqa: SLF001
        bridge._stop.set()  # noqa: SLF001
        assert bridge._thread is not None  # noqa: SLF001
        bridge._thread.join()  # noqa: SLF001
        bridge._close()  # noqa: SLF001
        bridge.destroy_node()

    def close(self) -> None:
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=1.0)
        for node in self.nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def spin_until(self, done: Callable[[], bool], timeout: float = TIMEOUT_S) -> bool:
        assert self.executor is not None
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
        return done()

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, timeout=seconds)


@pytest.fixture
def harness(closing: Callable[[Any], Any]) -> Callable[..., Harness]:
    def make(**parameters: Any) -> Harness:
        made: Harness = closing(Harness(**parameters))
        return made

    return make


def values_of(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_the_loop_through_the_bridge(harness: Callable[..., Harness], tmp_path: Path) -> None:
    h = harness()
    bridge = h.bridge
    emulator = rig.EmulatorProcess(bridge.listen_port, tmp_path, '--duration', '2.0',
                                   '--watchdog', str(WATCHDOG))
    try:
        # Garbage on the sample port is counted and dropped, nothing else happens.
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk:
            for data in (b'', b'DRSP\x01\x00', encode_sample(SamplePacket(0, 0, 0.0, 0.0))
                         + b'\x00', b'DRCP' + bytes(28)):
                junk.sendto(data, ('127.0.0.1', bridge.listen_port))

        def stop_answering() -> bool:
            if len(h.samples) >= 1500:
                h.answering = False  # the controller goes silent for the last 0.5 s
            return bridge.tracker.finished

        assert h.spin_until(stop_answering)
        code, output, summary = emulator.finish()
        h.spin_for(0.5)
    finally:
        emulator.kill()
    assert code == 0, output
    # Every sample went on to ROS once, in order, stamped with the target's time.
    assert [m.sample for m in h.samples] == list(range(2000))
    for m in h.samples:
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        assert 0 <= stamp - round(m.sample * T * 1e9) < 1e9
    tracker = bridge.tracker
    assert (tracker.published, tracker.lost, tracker.out_of_order, tracker.duplicate) == (
        2000, 0, 0, 0)
    assert tracker.malformed == {'short': 1, 'wrong_length': 2, 'bad_magic': 1}
    assert tracker.commands_sent >= 1499
    # The target applied the forwarded commands, and the keep-alives once they stopped.
    counters = summary['counters']
    # Every answer arrived (none lost on the way), most in time for the next tick: the
    # timing itself is measured by bench/bench_rig_latency.py, not asserted here (this
    # process runs the bridge, the stand-in and pytest on one GIL).
    assert counters['commands_received'] - counters['keepalives'] == tracker.commands_sent
    assert counters['on_time'] > 0, (counters, summary['round_trip_us'])
    assert counters['heartbeat_gaps'] == 0 and counters['malformed'] == {}
    # (A stall of this process for 0.1 s under load would also trip the watchdog: the
    # timing is not asserted here.)
    assert counters['keepalives'] >= 10
    assert bridge.command_timeouts >= 1 and bridge.keepalives >= counters['keepalives']
    # Diagnostics once a period, with the counters.
    assert h.statuses
    last = values_of(h.statuses[-1])
    assert last['link'] == 'finished' and last['samples_published'] == '2000'
    assert last['malformed_short'] == '1' and last['malformed_wrong_length'] == '2'
    assert any(s.level == DiagnosticStatus.OK for s in h.statuses)


def test_emulator_killed_the_bridge_reports_the_loss(harness: Callable[..., Harness],
                                                     tmp_path: Path) -> None:
    h = harness()
    bridge = h.bridge
    emulator = rig.EmulatorProcess(bridge.listen_port, tmp_path, '--duration', '30')
    try:
        assert h.spin_until(lambda: len(h.samples) >= 300)
        assert bridge.link_state == 'ok'
        emulator.process.kill()
        killed = time.monotonic()
        emulator.process.wait()
        assert h.spin_until(lambda: bridge.link_state == 'lost', timeout=5.0)
        noticed = time.monotonic() - killed
        h.statuses.clear()
        assert h.spin_until(lambda: any(s.level == DiagnosticStatus.ERROR
                                        for s in h.statuses), timeout=5.0)
    finally:
        emulator.kill()
    # Checked every 20 ms (the housekeeping timer); a loaded machine delays that timer.
    assert SAMPLE_TIMEOUT - 0.02 < noticed <= SAMPLE_TIMEOUT + 0.02 + 0.3, noticed
    assert bridge.sample_timeouts == 1
    error = next(s for s in h.statuses if s.level == DiagnosticStatus.ERROR)
    assert 'no sample' in error.message and values_of(error)['link'] == 'lost'
    assert bridge.tracker.lost == 0  # nothing skipped: the samples just stopped


def test_bridge_killed_the_target_watchdog_zeroes_the_actuator(
        harness: Callable[..., Harness], tmp_path: Path) -> None:
    h = harness()
    bridge = h.bridge
    port = bridge.listen_port
    emulator = rig.EmulatorProcess(port, tmp_path, '--duration', '2.0', '--watchdog',
                                   str(WATCHDOG))
    packets: list[SamplePacket] = []
    try:
        assert h.spin_until(lambda: len(h.samples) >= 500)
        h.kill_bridge()  # its socket is closed: no command, no keep-alive any more
        answered = bridge.tracker.last_answered
        # Listen where the bridge listened, to see what the target reports.
        with rig.client_socket(port) as sock:
            deadline = time.monotonic() + TIMEOUT_S
            while (packet := rig.receive(sock, deadline)) is not None:
                packets.append(packet)
                if packet.flags & SampleFlag.LAST:
                    break
        code, output, summary = emulator.finish()
    finally:
        emulator.kill()
    assert code == 0, output
    tripped = [p for p in packets if p.flags & SampleFlag.WATCHDOG_TRIPPED]
    assert tripped and packets[-1] in tripped  # zero from then on, to the end
    first = tripped[0]
    # The target's own timestamps: the last command answered sample `answered` and was
    # sent after it; the output is zero at the first tick more than WATCHDOG later.
    enabled = [p for p in packets if p.flags & SampleFlag.ACTUATOR_ENABLED]
    assert all(p.sequence < first.sequence for p in enabled)
    assert all(p.command_sequence <= answered for p in packets)
    last_command = max(p.command_sequence for p in packets)
    sent = {p.sequence: p.timestamp_ns for p in packets}
    if last_command in sent:  # (its sample may have been sent before we listened)
        assert (first.timestamp_ns - sent[last_command]) * 1e-9 > WATCHDOG
    # The last command is held until the tick before the first zero, which ran within
    # WATCHDOG of the tick that applied it (so no later tick missed the timeout).
    held = [p for p in packets if p.command_sequence == last_command
            and p.sequence < first.sequence]
    if held:
        assert held[-1].sequence == first.sequence - 1
        assert (held[-1].timestamp_ns - held[0].timestamp_ns) * 1e-9 <= WATCHDOG
    assert all(p.u_applied == 0.0 for p in tripped)
    # (A bridge stalled for WATCHDOG under load trips it earlier too, and it re-arms.)
    assert summary['counters']['watchdog_trips'] >= 1


def test_parameters_are_validated() -> None:
    context = Context()
    rclpy.init(context=context)
    try:
        with pytest.raises(ParameterError, match='target_address'):
            HardwareBridge(context=context, parameter_overrides=[
                Parameter('target_address', value='localhost'), Parameter('listen_port', value=0)])
        node = HardwareBridge(context=context, parameter_overrides=[
            Parameter('listen_port', value=0), Parameter('autostart', value=True)])
        try:
            assert node.lifecycle_state == 'active' and node.listen_port > 0
            bad = node.set_parameters([Parameter('command_timeout', value=-1.0)])[0]
            assert not bad.successful
            fixed = node.set_parameters([Parameter('listen_port', value=1234)])[0]
            assert not fixed.successful  # read-only: the socket is bound
            good = node.set_parameters([Parameter('command_timeout', value=0.2)])[0]
            assert good.successful and node.config.command_timeout == 0.2
            descriptor = node.describe_parameter('sample_timeout')
            assert '[s]' in descriptor.description
            assert descriptor.floating_point_range[0].to_value == 3600.0
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
