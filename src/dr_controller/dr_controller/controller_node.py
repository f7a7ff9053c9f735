"""The ``dr_controller`` node: u = g x_a(t - tau) (eq. 2) on the ``displacements`` topic.

A thin adapter (parameters, topics, timers) around
:class:`dr_controller.feedback_controller.DelayedFeedbackController` and the ROS-free
:class:`dr_controller.command_sequencer.CommandSequencer`, which holds the sample-side
logic below (look-ahead, gaps, restarts, watchdogs) and is tested without rclpy:

* every ``DisplacementSample`` is pushed into the delay buffer, indexed by its sample
  number (not by arrival time); NaN or absurd values are rejected, counted and logged,
  and the last valid value is held in their place;
* ``ActuationCommand`` messages answer samples. In realtime the command for sample k is
  sent when sample k arrives. In lockstep (``lockstep: true``) the command for k needs
  x_a only up to k - floor(tau f_s), so commands are sent as soon as they can be
  computed, and the loop need not wait for each sample; they stop at the supervisor's
  next event (``next_event_sample`` of the latest ``AdaptationStatus``) until its
  decision is in, so a run gives the same commands whatever the timing;
* ``gain``, ``delay``, ``enabled`` are ROS parameters, validated in the on-set callback
  (a rejected update changes nothing) and applied together at one sample boundary
  (``pair_from_sample``, or the next command);
* a set of parameters that disables the output (``enabled = false``) is never refused:
  if the rest of it is invalid, the rest is dropped (logged) and the disable applied;
* a status of the supervisor that reports a safety stop NOT APPLIED (its request was
  refused, unanswered or lost) disables the output here, at once, logged as an error;
* a stop watchdog: the supervisor announces each safety stop it sends
  (``safety_stop_pending``) and repeats it while the stop is not confirmed; if the output
  is still on and the announcements stop for ``supervisor_timeout`` (the supervisor is
  gone, or stuck, before it could report its stop), or a lockstep controller gives up
  waiting for the decision with a stop announced, the output is disabled here, from the
  sample after the stop's, logged as an error;
* a watchdog outputs zero when samples stop for ``watchdog_timeout`` seconds;
* a sample number that goes back (a restarted plant) is a new experiment: the delay
  buffer is reset, so no stale sample is ever used, and the pair goes back to the
  configured start (the restarted supervisor starts its schedule over); the newest
  sample again with the same values is a repeat (a lockstep plant that got no command
  for it), answered by sending the commands from it again.

In a rig's loop (``ControllerNode(in_loop=True)``, built by ``rig_loop``) the node does
not subscribe to ``displacements``: the bridge's receive thread calls
:meth:`ControllerNode.take_sample` with each sample and sends the command it returns at
once, then hands both to the executor, which publishes the command here
(:meth:`ControllerNode.publish_command`) so observers see every one. The parameters,
their validation and ``pair_from_sample`` are the same; a pair set through the parameter
service reaches the loop through the law's lock-free queue
(:class:`~dr_controller.feedback_controller.DelayedFeedbackController`). The node's own watchdog
command is left to the bridge there (its keep-alives zero the target when commands
stop, which they do when samples stop), and a restart's parameter reset is done by the
executor (the law is reset at once, on the loop's thread).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from dr_common.parameters import ParameterError
from dr_common.ros.node_runtime import run, wall_timer
from dr_common.ros.parameters import check_update, declare_model
from dr_common.ros.topics import (
    ACTUATION,
    ADAPTATION_STATUS,
    DISPLACEMENTS,
    LOOP_QOS,
    SAFETY_STOP_PENDING,
    SAMPLE_QOS,
    STATUS_QOS,
    STOP_PENDING_QOS,
)
from dr_common.stamps import stamp_of_sample
from dr_common.startup_trace import mark
from dr_common.wire import decode_displacement, encode_actuation
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from dr_interfaces.msg import (
    ActuationCommand,
    AdaptationStatus,
    DisplacementSample,
    SafetyStopPending,
)

from .command_sequencer import CommandSequencer, SequencerEvents, StartPair
from .config import ControllerConfig
from .feedback_controller import Command, DelayedFeedbackController
from .feedback_law import DelayBufferError, InvalidPairError

#: Parameters fixed for the node's life (they size buffers or pick the mode).
READ_ONLY = ('sample_rate_hz', 'max_delay', 'max_force', 'watchdog_timeout', 'lockstep',
             'supervisor_timeout', 'max_abs_displacement', 'last_sample')


class ControllerNode(Node):
    """The delayed-feedback controller node (see the module docstring)."""

    def __init__(self, *, in_loop: bool = False, **kwargs: Any) -> None:
        super().__init__('dr_controller', **kwargs)
        self.config = declare_model(self, ControllerConfig, read_only=READ_ONLY)
        config = self.config
        #: Driven by a rig loop's thread (take_sample), not by the displacements topic.
        self.in_loop = bool(in_loop)
        if self.in_loop and config.lockstep:
            msg = ('dr_controller.lockstep: a rig loop answers each sample as it arrives; '
                   'lockstep must be false there')
            raise ParameterError(msg)
        self._restart_pending = False
        self.law = DelayedFeedbackController(
            config.sample_rate_hz, config.max_delay, config.max_force,
            gain=config.gain, delay=config.delay, enabled=config.enabled)
        #: The samples-to-commands logic (look-ahead, gaps, restarts, watchdogs).
        self.sequencer = CommandSequencer(
            self.law, StartPair(config.gain, config.delay, config.enabled),
            lockstep=config.lockstep, max_abs_displacement=config.max_abs_displacement,
            last_sample=config.last_sample, watchdog_timeout=config.watchdog_timeout,
            supervisor_timeout=config.supervisor_timeout, events=_NodeEvents(self))
        self.unapplied_stops = 0  #: safety stops this node applied itself (NOT APPLIED)
        #: Safety stops this node applied itself because the supervisor fell silent while
        #: it had one pending (the stop watchdog).
        self.orphaned_stops = 0
        #: The newest announced stop not yet confirmed: (sample, reason, wall time heard).
        self._stop_pending: tuple[int, str, float] | None = None
        self._stopped_here = False  # until the output is enabled again by a parameter set
        #: Lockstep: the first event a restarted supervisor announced before this node
        #: saw the plant restart (see _on_status).
        self._early_start: int | None = None
        self._start_queued = False  # the law has the start pair (a restart): params only
        self._publisher = self.create_publisher(ActuationCommand, ACTUATION, SAMPLE_QOS)
        self.add_pre_set_parameters_callback(self._disabling_is_always_valid)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        if not self.in_loop:
            self.create_subscription(DisplacementSample, DISPLACEMENTS, self._on_sample,
                                     LOOP_QOS, raw=True)
        self.create_subscription(AdaptationStatus, ADAPTATION_STATUS, self._on_status,
                                 STATUS_QOS)
        self.create_subscription(SafetyStopPending, SAFETY_STOP_PENDING,
                                 self._on_stop_pending, STOP_PENDING_QOS)
        period = min(0.1, config.watchdog_timeout / 4)
        wall_timer(self, 0.02 if self.in_loop else period, self._watch)
        mode = 'in a rig loop' if self.in_loop else (
            'lockstep' if config.lockstep else 'realtime')
        self.get_logger().info(
            f'u = g x_a(t - tau) at {config.sample_rate_hz:g} Hz, g = {config.gain:g} N/m, '
            f'tau = {config.delay:g} s, {mode}')

    # ---------------------------------------------------------------- parameters
    def _disabling_is_always_valid(self, parameters: list[Parameter]) -> list[Parameter]:
        """Pre-set: a set holding ``enabled = false`` is reduced to what can be applied.

        Disabling the output is always safe, so it is never refused because of other
        values in the same request (a safety stop must stop): if the whole set would be
        refused, only ``enabled`` (and ``pair_from_sample``, when valid on its own) is
        kept, and what was dropped is logged.
        """
        if not any(p.name == 'enabled' and p.value is False for p in parameters):
            return parameters
        declared = [p for p in parameters if self.has_parameter(p.name)
                    and p.name not in READ_ONLY]
        result, _ = check_update(self, ControllerConfig, declared)
        if result.successful and len(declared) == len(parameters):
            return parameters
        kept = [p for p in parameters if p.name == 'enabled']
        from_sample = [p for p in parameters if p.name == 'pair_from_sample']
        if from_sample and check_update(self, ControllerConfig, kept + from_sample)[0].successful:
            kept += from_sample
        dropped = sorted({p.name for p in parameters} - {p.name for p in kept})
        self.get_logger().warning(
            f'a set that disables the output is never refused: applying enabled = false'
            f'{" with pair_from_sample" if len(kept) > 1 else ""}, dropping '
            f'{", ".join(dropped)} ({result.reason or "read-only or undeclared"})')
        return kept

    def _check_parameters(self, parameters: Sequence[Parameter]) -> SetParametersResult:
        """On-set: validate the whole update; nothing changes if it is refused."""
        result, _ = check_update(self, ControllerConfig, parameters)
        return result

    def _apply_parameters(self, parameters: Sequence[Parameter]) -> None:
        """Post-set: queue the new pair, both values at one sample boundary."""
        names = {p.name for p in parameters}
        if not names & {'gain', 'delay', 'enabled'}:
            return
        gain = self.get_parameter('gain').value
        delay = self.get_parameter('delay').value
        enabled = self.get_parameter('enabled').value
        if 'enabled' in names and enabled:
            self._stopped_here = False
        # pair_from_sample belongs to the set it came with (a later set without it, e.g.
        # a user's `ros2 param set gain`, applies from the next sample).
        from_sample = (self.get_parameter('pair_from_sample').value
                       if 'pair_from_sample' in names else -1)
        if not self._start_queued:
            try:
                self.law.set_pair(gain, delay,
                                  from_sample=from_sample if from_sample >= 0 else None,
                                  enabled=enabled)
            except InvalidPairError as err:  # validated above; kept as a last guard
                self.get_logger().error(f'pair not applied: {err}')
                return
        where = f'from sample {from_sample}' if from_sample >= 0 else 'from the next sample'
        self.get_logger().info(f'pair g = {gain:.6g} N/m, tau = {delay * 1e3:.6g} ms, '
                               f'enabled = {enabled} {where}')

    # ---------------------------------------------------------------- counters
    @property
    def rejected_samples(self) -> int:
        """Samples rejected (non-finite or absurd), x_a held in their place."""
        return self.sequencer.rejected_samples

    @property
    def restarts(self) -> int:
        """Times the sample number went back (a restarted plant)."""
        return self.sequencer.restarts

    @property
    def watchdog_trips(self) -> int:
        """Times samples stopped for ``watchdog_timeout`` (realtime)."""
        return self.sequencer.watchdog_trips

    @property
    def skipped_commands(self) -> int:
        """Lockstep commands skipped (the buffer ran past them)."""
        return self.sequencer.skipped_commands

    # ---------------------------------------------------------------- data
    def _on_sample(self, data: bytes) -> None:
        msg = decode_displacement(data)
        sequencer = self.sequencer
        if sequencer.lockstep:
            sequencer.store(msg.sample, msg.x_p, msg.x_a)
            sequencer.send_ready_commands()
            return
        command = sequencer.take_sample(msg.sample, msg.x_p, msg.x_a)
        if command is not None:
            self._publish(command)

    def take_sample(self, sample: int, x_p: float, x_a: float) -> Command | None:
        """Store one sample and return the realtime command answering it (None: none due).

        The realtime path of ``displacements``; a rig loop calls it from its receive
        thread (``in_loop``) and sends the command itself, then publishes it with
        :meth:`publish_command`.
        """
        return self.sequencer.take_sample(sample, x_p, x_a)

    @property
    def actuation_publisher(self) -> Any:
        """The ``actuation`` publisher (a rig loop waits for its readers at the end)."""
        return self._publisher

    def publish_command(self, command: Command) -> None:
        """Publish a command computed by :meth:`take_sample` on ``actuation`` (observers)."""
        self._publish(command)

    def _restarted(self, sample: int, previous: int) -> None:
        """After a restart (the sequencer reset the law and queued the start pair).

        The parameters go back to the pair this node started with (its parameter file's
        ``gain``, ``delay``, ``enabled``), as the restarted supervisor starts its
        schedule over: the new run is the experiment its scenario describes.
        """
        start = self.config
        self.get_logger().warning(
            f'sample {sample} after sample {previous}: the plant restarted; delay buffer '
            f'reset, pair back to the start (g = {start.gain:g} N/m, tau = {start.delay:g} s, '
            f'enabled = {start.enabled}) from g = {self.law.gain:g} N/m, '
            f'tau = {self.law.delay:g} s')
        self._stop_pending = None  # the stop of an earlier run
        early, self._early_start = self._early_start, None
        if early is not None:  # the restarted supervisor's start came first
            self.get_logger().info(
                f'the supervisor started over before this node saw the restart: holding '
                f'at its first event, sample {early}')
            self.sequencer.set_horizon(early)
        if self.in_loop:
            # On the loop's thread: the parameters are set by the executor (_watch),
            # which also serves the parameter services.
            self._restart_pending = True
        else:
            self._reset_parameters(start_queued=True)
        self._stopped_here = False

    def _reset_parameters(self, *, start_queued: bool = False) -> None:
        """Set the parameters back to the configured start pair (after a restart).

        ``start_queued``: the law has the start pair already (set only the parameters).
        """
        start = self.config
        self._start_queued = start_queued
        try:
            result = self.set_parameters_atomically([
                Parameter('gain', value=start.gain), Parameter('delay', value=start.delay),
                Parameter('enabled', value=start.enabled),
                Parameter('pair_from_sample', value=-1)])
        finally:
            self._start_queued = False
        # An extra on-set callback refused it: apply it anyway.
        if not result.successful and not start_queued:
            self.law.set_pair(start.gain, start.delay, enabled=start.enabled)

    def _on_status(self, msg: AdaptationStatus) -> None:
        if (msg.state == AdaptationStatus.SAFETY_STOP and msg.enabled
                and self.get_parameter('enabled').value and not self._stopped_here):
            self._disable_for_unapplied_stop(msg)
        if self.sequencer.lockstep:
            horizon = int(msg.next_event_sample)
            # A supervisor that saw the plant restart before this node did announces
            # the new run's first event, already past in the old run's numbers: kept
            # for the restart (any later status makes it stale).
            self._early_start = horizon if (
                msg.event == AdaptationStatus.EVENT_START
                and 0 <= horizon < self.sequencer.next_command - 1) else None
            self.sequencer.set_horizon(horizon)

    def _disable_for_unapplied_stop(self, msg: AdaptationStatus) -> None:
        """Stop the DR here: the supervisor stopped it but could not reach this node."""
        self.unapplied_stops += 1
        self._disable_here(
            f'the supervisor reports a safety stop NOT APPLIED at sample {msg.sample} '
            f'({msg.reason}); disabling the output here', -1)

    def _on_stop_pending(self, msg: SafetyStopPending) -> None:
        self._stop_pending = (int(msg.sample), msg.reason, time.monotonic())

    def _check_pending_stop(self, *, given_up: bool = False) -> bool:
        """Disable the output if a stop was announced, not confirmed, and the supervisor is silent.

        ``given_up``: a lockstep controller stops waiting for the decision now (no
        decision for ``supervisor_timeout``), so the stop is applied from the sample
        after the stop's, before any command past the horizon goes out. Returns whether
        the output was disabled.
        """
        pending = self._stop_pending
        if pending is None:
            return False
        if self._stopped_here or not self.get_parameter('enabled').value:
            self._stop_pending = None  # confirmed (or stopped here): nothing pending
            return False
        sample, reason, heard = pending
        silent = time.monotonic() - heard
        if not given_up and silent <= self.config.supervisor_timeout:
            return False
        self._stop_pending = None
        self.orphaned_stops += 1
        self._disable_here(
            f'the supervisor announced a safety stop at sample {sample} ({reason}) and has '
            f'not confirmed it; nothing heard from it for {silent:.2g} s (supervisor_timeout '
            f'{self.config.supervisor_timeout:g} s): disabling the output here from sample '
            f'{sample + 1}', sample + 1)
        return True

    def _disable_here(self, why: str, from_sample: int) -> None:
        """Disable the output from ``from_sample`` (-1: the next command), logged as an error."""
        self._stopped_here = True
        self.get_logger().error(why)
        # pair_from_sample marks the set as this node's own, not a manual override.
        result = self.set_parameters_atomically([
            Parameter('enabled', value=False), Parameter('pair_from_sample', value=from_sample)])
        if not result.successful:  # another on-set callback refused it: disable anyway
            self.law.set_pair(self.law.gain, self.law.delay,
                              from_sample=from_sample if from_sample >= 0 else None,
                              enabled=False)
            self.get_logger().error(f'the parameter enabled could not be set ({result.reason}); '
                                    'the output is disabled all the same')

    def _publish(self, command: Command) -> None:
        sec, nanosec = stamp_of_sample(command.sample, self.config.sample_rate_hz)
        self._publisher.publish(encode_actuation(sec, nanosec, *command))

    # ---------------------------------------------------------------- watchdogs
    def _watch(self) -> None:
        self._check_pending_stop()
        if self.in_loop:
            # The bridge zeroes the target when commands stop (they stop with the
            # samples); here only a restart's parameters are left to set.
            if self._restart_pending:
                self._restart_pending = False
                self._reset_parameters()
            return
        self.sequencer.watch()


class _NodeEvents(SequencerEvents):
    """The sequencer's events as the node's log messages and publications."""

    def __init__(self, node: ControllerNode) -> None:
        self.node = node

    def send(self, command: Command) -> None:
        self.node.publish_command(command)

    def sample_rejected(self, sample: int, x_p: float, x_a: float, held_x_a: float) -> None:
        node = self.node
        node.get_logger().warning(
            f'sample {sample} rejected (x_p = {x_p!r}, x_a = {x_a!r}: must be '
            f'finite and within +-{node.config.max_abs_displacement:g} m); holding '
            f'x_a = {held_x_a:g} m ({node.rejected_samples} rejected so far)',
            throttle_duration_sec=1.0)

    def sample_repeated(self, sample: int, resent: int) -> None:
        self.node.get_logger().warning(
            f'sample {sample} received again, same values: a repeat, not a restart; '
            f'{resent} command(s) from it sent again', throttle_duration_sec=1.0)

    def samples_resumed(self, sample: int) -> None:
        self.node.get_logger().info(f'samples resumed at sample {sample}')

    def restarted(self, sample: int, previous: int) -> None:
        self.node._restarted(sample, previous)  # noqa: SLF001 -- the node's own adapter

    def command_skipped(self, sample: int, error: DelayBufferError) -> None:
        self.node.get_logger().error(
            f'command for sample {sample} skipped: {error} '
            f'({self.node.skipped_commands} skipped; is the plant really in lockstep?)',
            throttle_duration_sec=1.0)

    def past_event_announced(self, horizon: int, last_sent: int) -> None:
        self.node.get_logger().warning(
            f'the supervisor announces its next event at sample {horizon}, but commands '
            f'up to {last_sent} are out: not holding for it')

    def watchdog_tripped(self, command: Command) -> None:
        node = self.node
        node.publish_command(command)
        node.get_logger().warning(
            f'no sample for {node.config.watchdog_timeout:g} s '
            f'(last: {node.sequencer.newest}): output zero until samples resume')

    def supervisor_given_up(self, horizon: float) -> None:
        node = self.node
        node._check_pending_stop(given_up=True)  # noqa: SLF001 -- the node's own adapter
        kept = ('the output disabled here' if node._stopped_here  # noqa: SLF001
                else f'last pair kept (g = {node.law.gain:g} N/m, tau = {node.law.delay:g} s)')
        node.get_logger().warning(
            f'no decision from the supervisor for {node.config.supervisor_timeout:g} s at '
            f'sample {horizon}: continuing without it, {kept}')


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run dr_controller dr_controller``."""
    mark('dr_controller', 'imports done')
    return run(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
