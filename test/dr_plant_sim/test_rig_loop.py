"""``rig_loop``'s in-loop path and ``hardware_bridge``'s lifecycle, against a test target.

The test plays the target itself over UDP on 127.0.0.1 (no emulator): it sends a
recorded sample stream and reads the command packets the bridge sends back. The
controller and the bridge are the ones ``rig_loop`` builds (``loop_factories``), in a
private rclpy ``Context`` whose EventsExecutor spins in a background thread, as in the
process; the pair is set through the controller's parameter service.
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from dr_common.ros.topics import ACTUATION, DISPLACEMENTS, SAMPLE_QOS  # noqa: E402
from dr_controller.controller_node import ControllerNode  # noqa: E402
from dr_controller.delay_law import DelayedFeedbackController  # noqa: E402
from dr_plant_sim.config import load_plant_config  # noqa: E402
from dr_plant_sim.hardware_bridge_node import HardwareBridge  # noqa: E402
from dr_plant_sim.protocol import (  # noqa: E402
    RECEIVE_BUFFER,
    CommandFlag,
    CommandPacket,
    ProtocolError,
    SampleFlag,
    SamplePacket,
    decode_command,
    encode_sample,
)
from dr_plant_sim.sampled import SampledPlant  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.lifecycle import TransitionCallbackReturn  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402

from dr_interfaces.msg import ActuationCommand, DisplacementSample  # noqa: E402

pytestmark = pytest.mark.ros

ROOT = __import__('pathlib').Path(__file__).resolve().parents[2]
RATE = 1000.0
NOMINAL = (346.84, 0.070904)  # physics reference, section 5 [N/m, s]
#: The pair changes of the recorded run: (from sample, gain, delay, enabled).
CHANGES = ((1200, 300.0, 0.0653, True), (1700, 300.0, 0.0653, False),
           (1900, 250.0, 0.0812, True))
N = 2400
TIMEOUT_S = 30.0  # bounds a broken middleware only
SUCCESS = TransitionCallbackReturn.SUCCESS


def recorded_stream() -> list[tuple[float, float, float]]:
    """(x_p, x_a, excitation) of N samples of the rig scenario in a closed loop, offline."""
    config = load_plant_config(ROOT / 'config' / 'rig_emulated.yaml')
    plant = SampledPlant(config)
    law = DelayedFeedbackController(RATE, 0.5, gain=NOMINAL[0], delay=NOMINAL[1])
    for sample, gain, delay, enabled in CHANGES:
        law.set_pair(gain, delay, from_sample=sample, enabled=enabled)
    stream = []
    for k in range(N):
        m = plant.read()
        stream.append((m.x_p, m.x_a, m.excitation))
        law.push(k, m.x_a)
        plant.write(law.command(k).u)
    return stream


def offline_commands(stream: list[tuple[float, float, float]]) -> list[tuple[float, bool]]:
    """Return the offline law's (u, enabled) for the stream, with the same pair changes."""
    law = DelayedFeedbackController(RATE, 0.5, gain=NOMINAL[0], delay=NOMINAL[1])
    for sample, gain, delay, enabled in CHANGES:
        law.set_pair(gain, delay, from_sample=sample, enabled=enabled)
    out = []
    for k, (_, x_a, _) in enumerate(stream):
        law.push(k, x_a)
        command = law.command(k)
        out.append((command.u, command.enabled))
    return out


class Loop:
    """The in-loop controller and bridge of ``rig_loop``, and a test target."""

    made = 0

    def __init__(self, *, autostart: bool = True, **bridge: Any) -> None:
        Loop.made += 1
        self.namespace = f'/rig_loop_test_{os.getpid()}_{Loop.made}'
        self.context = Context()
        rclpy.init(context=self.context)
        self.nodes: list[Any] = []
        self._stop = threading.Event()
        self._spinner: threading.Thread | None = None
        self.target = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.target.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        self.target.bind(('127.0.0.1', 0))
        self.target.settimeout(0.05)
        try:
            self.controller = ControllerNode(
                in_loop=True, context=self.context, namespace=self.namespace,
                parameter_overrides=[Parameter('gain', value=NOMINAL[0]),
                                     Parameter('delay', value=NOMINAL[1]),
                                     Parameter('lockstep', value=False),
                                     Parameter('max_delay', value=0.5)])
            self.nodes.append(self.controller)
            values = {'listen_port': 0, 'target_port': self.target.getsockname()[1],
                      'autostart': autostart, 'diagnostics_period': 0.2, **bridge}
            self.bridge = HardwareBridge(
                loop=self.controller, context=self.context, namespace=self.namespace,
                parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
            self.nodes.append(self.bridge)
            self.peer = rclpy.create_node('rig_loop_test_observer', context=self.context,
                                          namespace=self.namespace)
            self.nodes.append(self.peer)
            self.samples: list[DisplacementSample] = []
            self.commands: list[ActuationCommand] = []
            self.peer.create_subscription(DisplacementSample, DISPLACEMENTS,
                                          self.samples.append, SAMPLE_QOS)
            self.peer.create_subscription(ActuationCommand, ACTUATION, self.commands.append,
                                          SAMPLE_QOS)
            self.parameters = AsyncParameterClient(self.peer, 'dr_controller')
            self.executor = EventsExecutor(context=self.context)
            for node in self.nodes:
                self.executor.add_node(node)
            self._spinner = threading.Thread(target=self._spin, daemon=True)
            self._spinner.start()
        except BaseException:
            self.close()
            raise

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self._stop.set()
        if self._spinner is not None:
            self._spinner.join(timeout=5.0)
        for node in reversed(self.nodes):
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.target.close()

    @property
    def bridge_address(self) -> tuple[str, int]:
        return ('127.0.0.1', self.bridge.listen_port)

    def send(self, k: int, x_p: float, x_a: float, excitation: float = math.nan) -> None:
        self.target.sendto(encode_sample(SamplePacket(k, round(k * 1e9 / RATE), x_p, x_a,
                                                      excitation)), self.bridge_address)

    def receive(self, until: Callable[[list[CommandPacket]], bool],
                into: list[CommandPacket], timeout: float = TIMEOUT_S) -> bool:
        deadline = time.monotonic() + timeout
        while not until(into) and time.monotonic() < deadline:
            try:
                into.append(decode_command(self.target.recv(2048)))
            except (TimeoutError, ProtocolError):
                continue
        return until(into)

    def set_pair(self, *parameters: Parameter) -> bool:
        assert self.parameters.wait_for_services(timeout_sec=TIMEOUT_S)
        future = self.parameters.set_parameters_atomically(list(parameters))
        deadline = time.monotonic() + TIMEOUT_S
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        return bool(future.result().result.successful)


@pytest.fixture
def make_loop(closing: Callable[[Any], Any]) -> Callable[..., Loop]:
    def make(**kwargs: Any) -> Loop:
        made: Loop = closing(Loop(**kwargs))
        return made

    return make


def answers(packets: list[CommandPacket]) -> dict[int, CommandPacket]:
    """Return the command packets that answer samples (keep-alives left out), by sample."""
    return {p.sequence: p for p in packets if not p.flags & CommandFlag.BRIDGE_TIMEOUT}


def test_in_loop_commands_equal_the_offline_law_for_a_recorded_stream(
        make_loop: Callable[..., Loop]) -> None:
    stream = recorded_stream()
    expected = offline_commands(stream)
    loop = make_loop()
    packets: list[CommandPacket] = []
    changes = iter(CHANGES)
    for k, (x_p, x_a, excitation) in enumerate(stream):
        if k in (1000, 1500, 1800):
            # Through the parameter service, well before the sample it applies from
            # (the answer to sample k - 1 is in first, so the set is not early either).
            assert loop.receive(lambda p, k=k: k - 1 in answers(p), packets)
            sample, gain, delay, enabled = next(changes)
            assert loop.set_pair(Parameter('gain', value=gain), Parameter('delay', value=delay),
                                 Parameter('enabled', value=enabled),
                                 Parameter('pair_from_sample', value=sample))
            if k == 1500:  # a refused set changes nothing
                assert not loop.set_pair(Parameter('gain', value=100.0),
                                         Parameter('delay', value=-1.0))
        loop.send(k, x_p, x_a, excitation)
        if k % 50 == 49:  # a paced target; the answers are read as they come
            assert loop.receive(lambda p, k=k: k in answers(p), packets)
    assert loop.receive(lambda p: N - 1 in answers(p), packets)
    got = answers(packets)
    assert sorted(got) == list(range(N))
    u = np.array([got[k].u for k in range(N)])
    u_offline = np.array([e[0] for e in expected])
    assert np.max(np.abs(u - u_offline)) <= 1e-12
    assert [bool(got[k].flags & CommandFlag.ENABLE) for k in range(N)] == [
        e[1] for e in expected]
    assert np.count_nonzero(u) > N // 2  # (a law that output zeros would not pass)
    # The observers saw every sample and every command, in order, the same numbers.
    deadline = time.monotonic() + TIMEOUT_S
    while (len(loop.samples) < N or len(loop.commands) < N) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert [m.sample for m in loop.samples] == list(range(N))
    assert [m.x_a for m in loop.samples] == [s[1] for s in stream]
    assert [m.sample for m in loop.commands] == list(range(N))
    assert np.array_equal([m.u for m in loop.commands], u)
    assert [(m.gain, m.delay) for m in loop.commands][1200] == (300.0, 0.0653)
    assert loop.bridge.observer_overflows == 0 and loop.bridge.loop_errors == 0


def test_a_full_observer_queue_is_counted_and_never_stops_the_loop(
        make_loop: Callable[..., Loop]) -> None:
    # The executor publishes once a second, the queue holds 16: most samples of a burst
    # find it full. Every one of them is still answered at once.
    loop = make_loop(observer_queue=16, observer_period=1.0)
    packets: list[CommandPacket] = []
    count = 300
    for k in range(count):
        loop.send(k, 0.0, 1e-4 * math.sin(0.05 * k))
        if k % 50 == 49:
            assert loop.receive(lambda p, k=k: k in answers(p), packets)
    assert loop.receive(lambda p: count - 1 in answers(p), packets)
    assert sorted(answers(packets)) == list(range(count))
    bridge = loop.bridge
    assert bridge.observer_overflows > 0
    deadline = time.monotonic() + TIMEOUT_S
    while (len(loop.samples) + bridge.observer_overflows < count
           and time.monotonic() < deadline):
        time.sleep(0.05)
    # What was not published is exactly what was counted.
    assert len(loop.samples) + bridge.observer_overflows == count
    assert bridge.counters()['observer_queue_overflows'] == bridge.observer_overflows


def test_the_executor_waits_for_a_command_before_its_work_for_the_observers(
        make_loop: Callable[..., Loop]) -> None:
    # The executor publishes and builds the diagnostics just after the receive thread
    # sent a command (in the gap before the next sample), and never waits long for one.
    loop = make_loop(observer_period=1.0, diagnostics_period=1.0)
    bridge = loop.bridge
    period = 1.0 / RATE
    start = time.monotonic()
    assert bridge._after_a_command() is False  # no samples: it ends by itself  # noqa: SLF001
    assert time.monotonic() - start >= 1.9 * period
    stop = threading.Event()

    def target() -> None:  # about 1 kHz
        k = 0
        while not stop.is_set():
            loop.send(k, 0.0, 1e-4 * math.sin(0.05 * k))
            k += 1
            time.sleep(period)

    sender = threading.Thread(target=target, daemon=True)
    sender.start()
    woken: list[bool] = []
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while len(woken) < 100 and time.monotonic() < deadline:
            before = bridge.tracker.commands_sent
            if bridge._after_a_command():  # noqa: SLF001
                woken.append(bridge.tracker.commands_sent > before)
    finally:
        stop.set()
        sender.join(timeout=5.0)
    # Woken by commands sent during the wait (a command booked just before a wait began
    # can set it too: rare, not asserted never).
    assert len(woken) == 100
    assert sum(woken) > 90, woken


def test_the_bridge_lifecycle(make_loop: Callable[..., Loop]) -> None:
    loop = make_loop(autostart=False)
    bridge = loop.bridge
    assert bridge.lifecycle_state == 'unconfigured' and bridge.link_state == 'down'
    # A configure that cannot bind fails with a clear reason and stays unconfigured.
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(('127.0.0.1', 0))
        port = taken.getsockname()[1]
        assert bridge.set_parameters([Parameter('listen_port', value=port)])[0].successful \
            is False  # read-only: the node's own value stays 0
        refused = HardwareBridge(context=loop.context, namespace=loop.namespace + '_b',
                                 parameter_overrides=[Parameter('listen_port', value=port)])
        try:
            assert refused.trigger_configure() != SUCCESS
            assert refused.lifecycle_state == 'unconfigured'
            assert 'cannot bind' in refused._transition_error  # noqa: SLF001
        finally:
            refused.destroy_node()
    assert bridge.trigger_configure() == SUCCESS
    assert bridge.lifecycle_state == 'inactive' and bridge.listen_port > 0
    # Inactive: the socket is open, nothing is answered.
    loop.send(0, 0.0, 1e-4)
    packets: list[CommandPacket] = []
    assert not loop.receive(lambda p: bool(p), packets, timeout=0.3)
    assert bridge.trigger_activate() == SUCCESS and bridge.lifecycle_state == 'active'
    for k in range(1, 200):
        loop.send(k, 0.0, 1e-4)
    assert loop.receive(lambda p: 199 in answers(p), packets)
    assert all(p.flags & CommandFlag.ENABLE for p in answers(packets).values())
    # Deactivate: one zero command with ENABLE clear, then silence. (Keep-alives the
    # bridge sent while still active, command_timeout after the last answer, may come
    # before it on a slow machine.)
    packets.clear()
    assert bridge.trigger_deactivate() == SUCCESS and bridge.lifecycle_state == 'inactive'

    def keepalive(p: CommandPacket) -> bool:
        return bool(p.flags & CommandFlag.BRIDGE_TIMEOUT)

    assert loop.receive(lambda p: not all(map(keepalive, p)), packets, timeout=5.0)
    zero = packets[-1]
    assert not keepalive(zero) and all(map(keepalive, packets[:-1]))
    assert zero.u == 0.0 and not zero.flags & CommandFlag.ENABLE
    packets.clear()
    for k in range(200, 220):
        loop.send(k, 0.0, 1e-4)
    assert not loop.receive(lambda p: bool(p), packets, timeout=0.3)
    # Cleanup closes the socket: the port is free again.
    port = bridge.listen_port
    assert bridge.trigger_cleanup() == SUCCESS and bridge.lifecycle_state == 'unconfigured'
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as again:
        again.bind(('127.0.0.1', port))
    assert bridge.trigger_shutdown() == SUCCESS and bridge.lifecycle_state == 'finalized'


def test_a_finished_loop_publishes_its_queued_tail_before_it_exits(
        make_loop: Callable[..., Loop]) -> None:
    """The observers get every sample and command even if the process ends at once."""
    count = 600
    # A slow observer timer: at the end most of the run is still queued.
    loop = make_loop(exit_when_done=True, observer_period=1.0)
    packets: list[CommandPacket] = []
    for k in range(count):
        flags = SampleFlag.LAST if k == count - 1 else SampleFlag.NONE
        loop.target.sendto(encode_sample(SamplePacket(
            k, round(k * 1e9 / RATE), 1e-4, 1e-4 * math.sin(0.05 * k), math.nan, flags)),
            loop.bridge_address)
        if k % 50 == 49:
            assert loop.receive(lambda p, k=k: k in answers(p), packets)
    deadline = time.monotonic() + TIMEOUT_S
    while getattr(loop.bridge, 'exit_request', None) is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert getattr(loop.bridge, 'exit_request', None) is not None, 'no exit when done'
    # The process would end now: its nodes go, only the observer is left.
    loop._stop.set()  # noqa: SLF001 -- the harness's own spinner
    assert loop._spinner is not None  # noqa: SLF001
    loop._spinner.join(timeout=5.0)  # noqa: SLF001
    for node in (loop.bridge, loop.controller):
        loop.executor.remove_node(node)
        node.destroy_node()
        loop.nodes.remove(node)
    deadline = time.monotonic() + TIMEOUT_S
    while (len(loop.samples) < count or len(loop.commands) < count) and (
            time.monotonic() < deadline):
        loop.executor.spin_once(timeout_sec=0.05)
    assert [m.sample for m in loop.samples] == list(range(count))
    assert [m.sample for m in loop.commands] == list(range(count))
