"""``hardware_bridge``: the plant side of the node graph for a real (or emulated) rig.

It stands where ``plant_sim`` stands: it publishes ``displacements``
(dr_interfaces/DisplacementSample, REALTIME_QOS) and subscribes to ``actuation``
(dr_interfaces/ActuationCommand, LOOP_QOS), but the samples come from a real-time
target over UDP (:mod:`dr_plant_sim.protocol`) and each command goes back to it.

* Every valid SamplePacket newer than the last one is published at once; its header
  stamp is the target's timestamp (time since the target started, like the sample
  stamps of ``plant_sim``). Malformed, duplicate and out-of-order packets are counted and
  dropped; gaps in the sequence are counted as lost.
* Every ActuationCommand is forwarded as a CommandPacket (ENABLE = ``enabled``; a
  non-finite ``u`` is replaced by 0 with ENABLE clear and counted).
* No command for ``command_timeout``: the bridge sends keep-alives (u = 0, ENABLE clear,
  BRIDGE_TIMEOUT) every ``keepalive_period``, so the target outputs zero at once rather
  than at its own watchdog.
* No sample for ``sample_timeout``: the link is reported lost (log and diagnostics).
* Once a ``diagnostics_period``: a diagnostic_msgs/DiagnosticArray on ``diagnostics``
  with the counters and the sample-in to command-out latency of the bridge.

The socket is read by a reader thread that publishes directly (``io_mode: thread``, the
default: fastest, see bench/bench_rig_latency.py; rclpy publishers may be used from any
thread), by a reader thread that wakes the executor through a guard condition
(``guard``; the EventsExecutor refuses guard conditions, so ``main`` runs that mode on
the SingleThreadedExecutor), or by an executor timer draining the non-blocking socket
every ``poll_period`` (``timer``). The messages are the raw CDR bytes of
:mod:`dr_common.wire`, as between the other nodes.

With ``expected_subscribers`` > 0 the bridge sends nothing to the target until the graph
is there, so a target started with ``dr-rig-emulator --wait-for-bridge`` begins its run
only when the controller (and whoever else listens) can answer from the first sample.

A lifecycle (managed) node: it starts *unconfigured* (``autostart`` true: it configures
and activates itself). ``configure`` opens the socket and checks it (bound, the receive
buffer, the target not the bridge itself), ``activate`` starts answering (the reader
thread, or the timer), ``deactivate`` stops it and sends the target a zero command with
ENABLE clear, ``cleanup`` closes the socket, ``shutdown`` does what is left of these.
A transition that fails logs one line saying why and leaves the node in the state the
lifecycle defines (a failed configure: unconfigured; an error: unconfigured, the socket
closed and the target told to output zero).

In a rig loop (``HardwareBridge(loop=controller)``, built by ``rig_loop``) the reader
thread hands each sample straight to the controller's law
(:meth:`dr_controller.controller_node.ControllerNode.take_sample`) and sends the command
at once: no DDS and no executor between a sample and its command. The sample and its
command then go into a bounded queue that an executor timer empties every
``observer_period``, publishing them on ``displacements`` and ``actuation``, so the
supervisor and the recorder see every one; a sample that finds the queue full is
counted (diagnostics ``observer_queue_overflows``, a log line) and not published, the
loop never waits. The bridge does not subscribe to ``actuation`` then.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

from diagnostic_msgs.msg import (
    DiagnosticArray,
    DiagnosticStatus,
    KeyValue,
)
from dr_common.parameters import ParameterError
from dr_common.ros.node_runtime import request_exit, run
from dr_common.ros.parameters import check_update, declare_model
from dr_common.ros.topics import (
    ACTUATION,
    DIAGNOSTICS,
    DIAGNOSTICS_QOS,
    DISPLACEMENTS,
    LOOP_QOS,
    REALTIME_QOS,
)
from dr_common.wire import WireError, decode_actuation, encode_displacement
from dr_controller.feedback_controller import Command
from dr_controller.feedback_law import DelayLawError
from rcl_interfaces.msg import (
    SetParametersResult,
)
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter

from dr_interfaces.msg import ActuationCommand, DisplacementSample

from .protocol import (
    MAX_DATAGRAM,
    RECEIVE_BUFFER,
    CommandFlag,
    CommandPacket,
    SamplePacket,
    encode_command,
)
from .rig_link import (
    READ_ONLY,
    HardwareBridgeConfig,
    SampleTracker,
    quantiles_us,
)

#: [s] How long a finished bridge waits for its readers (controller, supervisor,
#: recorder) to acknowledge the samples (and in a rig loop the commands) it published
#: last, as a finished lockstep plant waits for its readers.
OBSERVER_ACK_WAIT_S = 60.0


class HardwareBridge(LifecycleNode):
    """The bridge between the ROS graph and a target speaking the rig protocol."""

    def __init__(self, *, loop: Any = None, **kwargs: Any) -> None:
        super().__init__('hardware_bridge', **kwargs)
        self.config = declare_model(self, HardwareBridgeConfig, read_only=READ_ONLY)
        self.add_on_set_parameters_callback(self._on_set)
        config = self.config
        #: The in-process controller this bridge answers with (a rig loop), or None.
        self.loop = loop
        self.tracker = SampleTracker(round(1.0e9 * config.sample_period))
        self._sock: socket.socket | None = None
        self.listen_port = config.listen_port  #: the bound port once configured
        self._target: tuple[str, int] | None = (
            (config.target_address, config.target_port) if config.target_port else None)
        self._heartbeat = 0
        self._send_lock = threading.Lock()
        now = time.perf_counter_ns()
        self._last_command_ns = now
        self._last_sample_ns: int | None = None
        self._last_keepalive_ns = 0
        self.keepalives = 0  #: keep-alive packets sent
        self.command_timeouts = 0  #: times commands stopped for command_timeout
        self.invalid_commands = 0  #: ActuationCommands with a non-finite u
        self.send_errors = 0
        self.sample_timeouts = 0  #: times samples stopped for sample_timeout
        self.loop_errors = 0  #: samples the in-loop controller raised on (no command)
        self.observer_overflows = 0  #: samples not published: the observer queue was full
        self.observer_peak = 0  #: most samples queued for publishing at once
        self.zero_commands = 0  #: zero commands with ENABLE clear sent on deactivation
        self._overflow_logged = 0
        self._commands_stopped = True  # nothing received yet: keep-alives from the start
        self._samples_lost = False
        self._done_at: int | None = None
        self._active = False
        self._missed_mark = (0, 0)  # (target_missed, published) at the last diagnostics

        self._publisher = self.create_publisher(DisplacementSample, DISPLACEMENTS,
                                                REALTIME_QOS)
        self._diagnostics = self.create_publisher(DiagnosticArray, DIAGNOSTICS,
                                                  DIAGNOSTICS_QOS)
        self._subscription: Any = None
        if loop is None:
            self._subscription = self.create_subscription(
                ActuationCommand, ACTUATION, self._on_command, LOOP_QOS, raw=True)
        self._graph_ready = config.expected_subscribers == 0
        self._stop = threading.Event()
        #: In a rig loop: set by the receive thread when it has sent a command while the
        #: executor waits for one (``_awaiting_command``; see _after_a_command).
        self._command_sent = threading.Event()
        self._awaiting_command = False
        self._thread: threading.Thread | None = None
        self._queue: deque[SamplePacket] = deque()
        #: In a rig loop: (sample, its command or None) for the executor to publish.
        self._observed: deque[tuple[SamplePacket, Command | None]] = deque()
        self._guard: Any = None
        self._poll_timer: Any = None
        mode = config.io_mode
        #: rclpy's EventsExecutor refuses guard conditions: node_runtime.run reads this.
        self.required_executor = 'single' if mode == 'guard' and loop is None else 'events'
        if mode == 'guard' and loop is None:
            self._guard = self.create_guard_condition(self._drain_queue)
        self.create_timer(min(config.keepalive_period, 0.02), self._housekeeping)
        self.create_timer(config.diagnostics_period, self._publish_diagnostics)
        if loop is not None:
            self.create_timer(config.observer_period, self._publish_observed)
        if config.autostart:
            triggers: tuple[tuple[str, Callable[[], Any]], ...] = (
                ('configure', self.trigger_configure), ('activate', self.trigger_activate))
            for name, trigger in triggers:
                if trigger() != TransitionCallbackReturn.SUCCESS:
                    msg = (f'{self.get_name()}: autostart: {name} failed '
                           f'({self._transition_error or "see the log"})')
                    raise ParameterError(msg)

    # -- life cycle transitions ------------------------------------------------------

    _transition_error = ''

    def _transition(self, name: str, action: Callable[[], None]) -> TransitionCallbackReturn:
        """Run one transition; an exception is one clear log line and FAILURE."""
        try:
            action()
        except (OSError, ValueError) as err:
            self._transition_error = str(err)
            self.get_logger().error(f'{name} failed: {err}')
            return TransitionCallbackReturn.FAILURE
        self._transition_error = ''
        return TransitionCallbackReturn.SUCCESS

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Open the socket and check it (unconfigured -> inactive)."""
        return self._transition('configure', self._open)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start answering the target (inactive -> active)."""
        return self._transition('activate', self._start)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop answering and tell the target to output zero (active -> inactive)."""
        return self._transition('deactivate', self._halt)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Close the socket (inactive -> unconfigured)."""
        return self._transition('cleanup', self._close)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Whatever of deactivate and cleanup is left (any state -> finalized)."""
        return self._transition('shutdown', self._finish)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop, zero the target and close after an error in a transition (-> unconfigured)."""
        self.get_logger().error(f'error during a transition from {state.label}: the target is '
                                'told to output zero and the socket closed (unconfigured)')
        try:
            self._finish()
        except OSError as err:
            self.get_logger().error(f'cleaning up after the error: {err}')
        return TransitionCallbackReturn.SUCCESS

    @property
    def lifecycle_state(self) -> str:
        """unconfigured, inactive, active or finalized (or a transition's label)."""
        return str(self._state_machine.current_state[1])

    def _open(self) -> None:
        config = self.config
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
            try:
                sock.bind((config.listen_address, config.listen_port))
            except OSError as err:
                msg = (f'cannot bind {config.listen_address}:{config.listen_port} '
                       f'({err.strerror})')
                raise OSError(msg) from err
            port = int(sock.getsockname()[1])
            if (config.target_port == port and config.target_address == config.listen_address):
                msg = (f'target_port {port} is the port the bridge listens on: commands would '
                       'come back to it')
                raise ValueError(msg)
            buffer = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        except BaseException:
            sock.close()
            raise
        self._sock = sock
        self.listen_port = port
        self.tracker = SampleTracker(round(1.0e9 * config.sample_period))
        self._last_sample_ns = None
        self._samples_lost = False
        self._done_at = None
        target = (f'{config.target_address}:{config.target_port}' if config.target_port
                  else 'the sender of the samples')
        self.get_logger().info(
            f'configured: samples on {config.listen_address}:{port} (receive buffer '
            f'{buffer} bytes), commands to {target}; io_mode {config.io_mode}, '
            f'{"in-loop controller" if self.loop is not None else "commands from actuation"}; '
            f'command_timeout {config.command_timeout} s, sample_timeout '
            f'{config.sample_timeout} s')

    def _start(self) -> None:
        sock = self._sock
        if sock is None:
            msg = 'no socket (not configured)'
            raise ValueError(msg)
        self._last_command_ns = time.perf_counter_ns()
        self._commands_stopped = True
        self._stop.clear()
        if self.config.io_mode == 'timer':
            sock.setblocking(False)
            self._poll_timer = self.create_timer(self.config.poll_period, self._drain_socket)
        else:
            sock.settimeout(0.05)
            self._thread = threading.Thread(target=self._reader, name='rig-reader',
                                            daemon=True)
            self._thread.start()
        self._active = True
        self.get_logger().info('active: answering the target')

    def _halt(self) -> None:
        was_active = self._active
        self._active = False
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self._poll_timer is not None:
            self.destroy_timer(self._poll_timer)
            self._poll_timer = None
        if was_active and self._sock is not None:
            newest = max(self.tracker.newest, 0)
            if self._send(CommandPacket(newest, 0.0, 0, CommandFlag.NONE)):
                self.zero_commands += 1
            self.get_logger().info('inactive: told the target to output zero (ENABLE clear)')

    def _close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _finish(self) -> None:
        self._halt()
        self._close()

    # -- parameters -----------------------------------------------------------------

    def _on_set(self, parameters: Sequence[Parameter]) -> SetParametersResult:
        result, updated = check_update(self, HardwareBridgeConfig, parameters)
        if updated is None:
            return result
        self.config = updated  # only dynamic fields can differ (the rest are read-only)
        self.tracker.period_ns = round(1.0e9 * updated.sample_period)
        if updated.target_port:
            self._target = (updated.target_address, updated.target_port)
        return SetParametersResult(successful=True)

    # -- samples: target -> ROS -------------------------------------------------------

    def _receive(self, data: bytes, address: tuple[str, int], now: int) -> SamplePacket | None:
        packet = self.tracker.accept(data, now)
        if packet is not None:
            self._last_sample_ns = now
            if self.config.target_port == 0:
                self._target = address
        return packet

    def _publish(self, packet: SamplePacket) -> None:
        stamp = packet.timestamp_ns
        self._publisher.publish(encode_displacement(
            stamp // 1_000_000_000, stamp % 1_000_000_000, packet.sequence, packet.x_p,
            packet.x_a, packet.excitation))

    def _reader(self) -> None:
        """Reader thread (io_mode thread / guard)."""
        sock = self._sock
        if sock is None:
            return
        guard = self._guard
        queue = self._queue
        in_loop = self.loop is not None
        stop = self._stop
        while not stop.is_set():
            try:
                data, address = sock.recvfrom(MAX_DATAGRAM)
            except (TimeoutError, InterruptedError):
                continue
            except OSError:
                if stop.is_set():
                    return
                continue
            packet = self._receive(data, address, time.perf_counter_ns())
            if packet is None:
                continue
            if in_loop:
                self._answer(packet)
            elif guard is None:
                try:
                    self._publish(packet)
                except Exception:  # noqa: BLE001 -- the context is shutting down
                    if stop.is_set() or not self.context.ok():
                        return
                    raise
            else:
                queue.append(packet)
                guard.trigger()

    def _drain_queue(self) -> None:
        """Guard-condition callback (io_mode guard)."""
        queue = self._queue
        while queue:
            self._publish(queue.popleft())

    def _drain_socket(self) -> None:
        """Timer callback (io_mode timer)."""
        sock = self._sock
        if sock is None:
            return
        in_loop = self.loop is not None
        while True:
            try:
                data, address = sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            packet = self._receive(data, address, time.perf_counter_ns())
            if packet is not None:
                if in_loop:
                    self._answer(packet)
                else:
                    self._publish(packet)

    # -- the rig loop: sample -> law -> command, on the reader's thread -----------------

    def _answer(self, packet: SamplePacket) -> None:
        """Answer one sample with the in-process law, then queue both for the observers."""
        try:
            command = self.loop.take_sample(packet.sequence, packet.x_p, packet.x_a)
        except DelayLawError as err:
            self.loop_errors += 1
            self.get_logger().error(f'sample {packet.sequence}: no command ({err}; '
                                    f'{self.loop_errors} so far)', throttle_duration_sec=1.0)
            command = None
        if command is not None:
            u = command.u
            flags = CommandFlag.ENABLE if command.enabled else CommandFlag.NONE
            if not math.isfinite(u):
                self.invalid_commands += 1
                u, flags = 0.0, CommandFlag.NONE
            self._commanded(command.sample, self._send(CommandPacket(command.sample, u, 0,
                                                                     flags)))
            if self._awaiting_command:
                self._command_sent.set()
        observed = self._observed
        if len(observed) < self.config.observer_queue:  # one producer: this thread
            observed.append((packet, command))
            if len(observed) > self.observer_peak:
                self.observer_peak = len(observed)
        else:
            self.observer_overflows += 1

    def _after_a_command(self) -> bool:
        """In a rig loop: wait (without the GIL) until the receive thread sends a command.

        The executor's work that follows (publishing for the observers, the diagnostics)
        then runs in the gap before the next sample instead of across its arrival: a
        sample that comes while the executor holds the GIL waits for it. At most two
        sample periods: with no samples coming, no longer. True if a command was sent.
        """
        if self.loop is None or not self._active:
            return False
        sent = self._command_sent
        sent.clear()
        self._awaiting_command = True
        try:
            return sent.wait(2.0 * self.config.sample_period)
        finally:
            self._awaiting_command = False

    def _publish_observed(self) -> None:
        """Executor timer (rig loop): publish the queued samples and commands, in order."""
        observed = self._observed
        if observed:
            self._after_a_command()
        publish_command = self.loop.publish_command
        while observed:
            packet, command = observed.popleft()
            self._publish(packet)
            if command is not None:
                publish_command(command)
        if self.observer_overflows > self._overflow_logged:
            self.get_logger().warning(
                f'{self.observer_overflows - self._overflow_logged} samples not published: '
                f'the observer queue ({self.config.observer_queue}) was full '
                f'({self.observer_overflows} in all); the loop went on',
                throttle_duration_sec=1.0)
            self._overflow_logged = self.observer_overflows

    # -- commands: ROS -> target ------------------------------------------------------

    def _send(self, packet: CommandPacket) -> bool:
        target, sock = self._target, self._sock
        if target is None or sock is None:
            return False
        with self._send_lock:
            self._heartbeat = (self._heartbeat + 1) & 0xFFFFFFFF
            data = encode_command(packet._replace(heartbeat=self._heartbeat))
        try:
            sock.sendto(data, target)
        except OSError:
            self.send_errors += 1
            return False
        return True

    def _commanded(self, sample: int, sent: bool) -> None:
        """Book a command for ``sample`` (sent or not): timeouts, latency, the end."""
        now = time.perf_counter_ns()
        if sent:
            self.tracker.answered(sample, now)
        self._last_command_ns = now
        if self._commands_stopped:
            self._commands_stopped = False
            if self.command_timeouts:
                self.get_logger().info('commands resumed')
        if self.tracker.finished and sample >= self.tracker.newest and self._done_at is None:
            self._done_at = now

    def _on_command(self, data: bytes) -> None:
        try:
            msg = decode_actuation(data)
        except WireError:
            self.invalid_commands += 1
            return
        u = msg.u
        flags = CommandFlag.ENABLE if msg.enabled else CommandFlag.NONE
        if not math.isfinite(u):
            self.invalid_commands += 1
            u, flags = 0.0, CommandFlag.NONE
        if not self._active:
            return
        self._commanded(msg.sample, self._send(CommandPacket(msg.sample, u, 0, flags)))

    @property
    def graph_ready(self) -> bool:
        """Whether the controller side is there (see ``expected_subscribers``)."""
        if not self._graph_ready:
            if self.loop is not None:  # the controller is in this process: a reader too
                self._graph_ready = (self._publisher.get_subscription_count() + 1
                                     >= self.config.expected_subscribers)
            else:
                self._graph_ready = (
                    self._publisher.get_subscription_count() >= self.config.expected_subscribers
                    and self._subscription.get_publisher_count() >= 1)
            if self._graph_ready:
                self.get_logger().info('subscribers and controller present: link open')
        return self._graph_ready

    def _housekeeping(self) -> None:
        """Command and sample timeouts, keep-alives, the end of the run."""
        now = time.perf_counter_ns()
        config = self.config
        if not self._active or not self.graph_ready:
            self._last_command_ns = now
            return
        if now - self._last_command_ns > config.command_timeout * 1e9:
            if not self._commands_stopped:
                self._commands_stopped = True
                self.command_timeouts += 1
                self.get_logger().warning(
                    f'no ActuationCommand for {config.command_timeout} s: telling the target '
                    'to output zero')
        if self._commands_stopped and now - self._last_keepalive_ns >= (
                config.keepalive_period * 1e9 - 1e6):
            newest = max(self.tracker.newest, 0)
            if self._send(CommandPacket(newest, 0.0, 0, CommandFlag.BRIDGE_TIMEOUT)):
                self.keepalives += 1
            self._last_keepalive_ns = now
        last = self._last_sample_ns
        # Before the first sample the link is 'waiting', not lost.
        silent = 0.0 if last is None else (now - last) * 1e-9
        if not self.tracker.finished and silent > config.sample_timeout:
            if not self._samples_lost:
                self._samples_lost = True
                self.sample_timeouts += 1
                self.get_logger().error(
                    f'no sample from the target for {config.sample_timeout} s: link lost')
        elif self._samples_lost and silent <= config.sample_timeout:
            self._samples_lost = False
            self.get_logger().info('samples resumed')
        if config.exit_when_done and self.tracker.finished:
            # Done when the last sample is answered, or 0.5 s after it at the latest.
            if self._done_at is None and self._last_sample_ns is not None and (
                    now - self._last_sample_ns > 5e8):
                self._done_at = now
            if self._done_at is not None and self._observers_have_everything(now):
                self._publish_diagnostics()
                request_exit(self, 0, 'hardware_bridge: the target finished its run')

    def _observers_have_everything(self, now: int) -> bool:
        """Whether the readers have every sample (and, in a rig loop, every command).

        The writers go with the process, so before a finished bridge exits a rig loop
        publishes the samples and commands still queued, and the readers are given up
        to :data:`OBSERVER_ACK_WAIT_S` to acknowledge them (tried again from this timer).
        """
        publishers = [self._publisher]
        if self.loop is not None:
            self._publish_observed()
            publishers.append(self.loop.actuation_publisher)
        acked = all(publisher.wait_for_all_acked(Duration(seconds=0.05))
                    for publisher in publishers)
        waited = (now - (self._done_at or now)) * 1e-9
        if not acked and waited >= OBSERVER_ACK_WAIT_S:
            self.get_logger().warning(
                f'the observers did not acknowledge every sample and command within '
                f'{OBSERVER_ACK_WAIT_S:g} s of the end; exiting all the same')
        return acked or waited >= OBSERVER_ACK_WAIT_S

    # -- diagnostics -------------------------------------------------------------------

    @property
    def link_state(self) -> str:
        """ok, waiting (no sample yet), lost (samples stopped), finished or down."""
        if self._sock is None:
            return 'down'
        if self.tracker.finished:
            return 'finished'
        if self._samples_lost:
            return 'lost'
        if self._last_sample_ns is None:
            return 'waiting'
        return 'ok'

    def counters(self) -> dict[str, int | float | str]:
        """Everything the diagnostics report, by name."""
        t = self.tracker
        values: dict[str, int | float | str] = {
            'link': self.link_state,
            'samples_received': t.received, 'samples_published': t.published,
            'samples_lost': t.lost, 'samples_late': t.late,
            'samples_out_of_order': t.out_of_order, 'samples_duplicate': t.duplicate,
            'malformed': sum(t.malformed.values()),
            'newest_sample': t.newest,
            'commands_sent': t.commands_sent, 'commands_stale': t.commands_stale,
            'commands_invalid': self.invalid_commands,
            'command_timeouts': self.command_timeouts, 'keepalives_sent': self.keepalives,
            'sample_timeouts': self.sample_timeouts, 'send_errors': self.send_errors,
            'target_watchdog_samples': t.target_watchdog,
            'target_missed_samples': t.target_missed,
            'subscribers': self._publisher.get_subscription_count(),
            'command_publishers': (1 if self._subscription is None
                                   else self._subscription.get_publisher_count()),
            'lifecycle_state': self.lifecycle_state,
            'layout': 'in_loop' if self.loop is not None else 'topics',
            'observer_queue_overflows': self.observer_overflows,
            'observer_queue_peak': self.observer_peak,
            'loop_errors': self.loop_errors,
            'zero_commands': self.zero_commands,
        }
        for reason, count in sorted(t.malformed.items()):
            values[f'malformed_{reason}'] = count
        return values

    def _publish_diagnostics(self) -> None:
        self._after_a_command()
        values = self.counters()
        p50, p99, worst = quantiles_us(self.tracker.take_latencies())
        values.update(latency_p50_us=p50, latency_p99_us=p99, latency_max_us=worst)
        # Of the samples of this period, the ones the target flagged COMMAND_MISSED [%].
        missed, published = self.tracker.target_missed, self.tracker.published
        period = published - self._missed_mark[1]
        values['target_missed_pct_period'] = (
            100.0 * (missed - self._missed_mark[0]) / period if period else 0.0)
        self._missed_mark = (missed, published)
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: rig link'
        status.hardware_id = f'{self.config.target_address}:{self.config.target_port}'
        state = values['link']
        if not self._active:
            status.level = DiagnosticStatus.WARN
            status.message = f'{self.lifecycle_state}: not answering the target'
        elif not self._graph_ready:
            status.level = DiagnosticStatus.WARN
            status.message = (f'waiting for {self.config.expected_subscribers} subscribers '
                              'and the controller')
        elif state == 'lost':
            status.level = DiagnosticStatus.ERROR
            status.message = f'no sample for more than {self.config.sample_timeout} s'
        elif state == 'waiting':
            status.level = DiagnosticStatus.WARN
            status.message = 'waiting for the first sample'
        elif self._commands_stopped:
            status.level = DiagnosticStatus.WARN
            status.message = 'no commands: the target is told to output zero'
        else:
            status.level = DiagnosticStatus.OK
            status.message = 'target finished its run' if state == 'finished' else 'running'
        status.values = [KeyValue(key=k, value=f'{v:.1f}' if isinstance(v, float) else str(v))
                         for k, v in values.items()]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [status]
        self._diagnostics.publish(array)

    # -- life cycle ----------------------------------------------------------------------

    def destroy_node(self) -> None:
        """Stop answering (a zero command to the target), close the socket, destroy."""
        self._finish()
        super().destroy_node()  # type: ignore[no-untyped-call]  # unannotated in rclpy


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``hardware_bridge``."""
    return run(HardwareBridge, args)
