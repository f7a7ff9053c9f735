"""The ``plant_sim`` node: the sampled-data plant on the ``displacements`` topic.

A thin adapter around :class:`dr_plant_sim.sampled.SampledPlant` and the command
logic of :mod:`dr_plant_sim.command_accounting` (ROS-free, tested alone). It publishes the
measured x_p, x_a (and the excitation force in the same message) of each sample as a
``DisplacementSample`` and applies the ``ActuationCommand`` that answers it.

``mode: lockstep`` (simulation): sample k is published, the command answering k is
awaited, then the plant advances by one sample. Commands that arrive early (the
controller computes ahead) are kept until their sample. /clock is published from the
sample time, so the other nodes can run on simulated time (``use_sim_time``). The same
scenario and seed give the same topics bit for bit, whatever the machine load. A
command that does not arrive within ``lockstep.command_timeout`` is an error naming the
sample; the node exits with code 3 (never a silent zero).

``mode: realtime``: a wall-clock loop at ``sample_rate_hz`` applies the latest command
it has; commands for an older sample than the one due count as late, a sample with no
new command as missing; both are reported every second and at the end.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from dr_common.ros.node_runtime import request_exit, run, wall_timer
from dr_common.ros.parameters import declare_model, model_defaults
from dr_common.ros.topics import (
    ACTUATION,
    CLOCK,
    CLOCK_QOS,
    DISPLACEMENTS,
    LOOP_QOS,
    REALTIME_QOS,
    SAMPLE_QOS,
)
from dr_common.stamps import stamp_of_sample
from dr_common.startup_trace import mark
from dr_common.wire import decode_actuation, encode_displacement
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock

from dr_interfaces.msg import ActuationCommand, DisplacementSample

from .command_accounting import LockstepStepper, RealtimeStepper
from .config import PlantSimConfig
from .sampled import Measurement, SampledPlant

#: Exit code of a lockstep run whose controller stopped answering.
EXIT_COMMAND_TIMEOUT = 3
#: Exit code of a run whose peers never showed up.
EXIT_START_TIMEOUT = 4
#: [s] wall time between two looks for the peers before the run (then, in lockstep, for
#: a late command and the readers' acknowledgements): the start follows the last peer's
#: match within this.
WATCH_PERIOD_S = 0.01
#: [s] a finished lockstep plant waits for its readers to acknowledge every sample
#: before it exits (its samples are gone with it). A dead reader leaves the graph within
#: the DDS lease (3 s with the project's profile), so this only waits for live readers
#: that are behind: the recorder under load was seen 8,000 samples (5 s) behind.
ACK_WAIT_S = 60.0


class PlantSimNode(Node):
    """The plant simulator node (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('plant_sim', **kwargs)
        self.config = declare_model(self, PlantSimConfig,
                                    read_only=tuple(model_defaults(PlantSimConfig)))
        config = self.config
        self.rate = config.sample_rate_hz
        lockstep = config.mode == 'lockstep'
        # The topics first, then the plant (its discretisation, the expm): the peers
        # discover these endpoints meanwhile. No callback runs before the node spins.
        self._publisher = self.create_publisher(
            DisplacementSample, DISPLACEMENTS, SAMPLE_QOS if lockstep else REALTIME_QOS)
        self._clock_publisher = self.create_publisher(Clock, CLOCK, CLOCK_QOS)
        self._command_subscription = self.create_subscription(
            ActuationCommand, ACTUATION,
            self._on_command_lockstep if lockstep else self._on_command_realtime, LOOP_QOS,
            raw=True)
        self.plant = SampledPlant(config)
        self.n_samples = self.plant.n_samples
        self._lockstep = LockstepStepper(self.plant)
        self._realtime = RealtimeStepper(self.plant)
        self._started = False
        self._created = time.monotonic()
        self._waiting_since = self._created
        self.published = 0
        #: Lockstep: retries of the start (no command for sample 0 in start_retry).
        self.start_repeats = 0
        self._repeat_due = False  # a new reader waits for the writer, then sample 0 again
        self._first: Measurement | None = None
        self._next_repeat = 0.0
        self._finished_at: float | None = None
        self._reported = False
        if lockstep:
            wall_timer(self, WATCH_PERIOD_S, self._lockstep_watch)
        else:
            self._t0 = 0.0
            self._timer: Timer | None = None
            self._start_timer = wall_timer(self, WATCH_PERIOD_S, self._realtime_start)
            wall_timer(self, 1.0, self._report)
        self.get_logger().info(
            f'{config.mode} plant: {self.n_samples} samples at {self.rate:g} Hz, '
            f'{len(config.primary.chain.masses) + 2} DOF, seed {config.seed}')

    @property
    def stale(self) -> int:
        """Lockstep commands ignored (for an applied sample, before start, after end)."""
        return self._lockstep.stale

    @property
    def late(self) -> int:
        """Realtime commands for an older sample than the one due."""
        return self._realtime.late

    @property
    def missing(self) -> int:
        """Realtime ticks with no command for their own sample."""
        return self._realtime.missing

    # ---------------------------------------------------------------- publishing
    def _publish(self, sample: Measurement) -> None:
        self._send_sample(sample)
        self.published += 1
        if sample.sample % self.config.lockstep.clock_every == 0:
            self._publish_clock(sample.sample)

    def _send_sample(self, sample: Measurement) -> None:
        """Publish one sample on ``displacements`` (a repeat is sent, not counted)."""
        sec, nanosec = stamp_of_sample(sample.sample, self.rate)
        self._publisher.publish(encode_displacement(sec, nanosec, sample.sample, sample.x_p,
                                                    sample.x_a, sample.excitation))

    def _publish_clock(self, sample: int) -> None:
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = stamp_of_sample(sample, self.rate)
        self._clock_publisher.publish(clock)

    def missing_nodes(self) -> list[str]:
        """Return the ``lockstep.wait_for_nodes`` not (yet) running in this node's namespace."""
        here = self.get_namespace()
        running = {name for name, namespace in self.get_node_names_and_namespaces()
                   if namespace == here}
        return [name for name in self.config.lockstep.wait_for_nodes if name not in running]

    def _peers_ready(self) -> bool:
        # The peers by name, and both directions matched: our samples reach the
        # readers, their commands reach us.
        return (not self.missing_nodes()
                and self._publisher.get_subscription_count()
                >= self.config.lockstep.expected_subscribers
                and self._command_subscription.get_publisher_count() >= 1)

    def _start_failure(self) -> str:
        missing = self.missing_nodes()
        where = self.get_namespace()
        return (f'plant_sim: after {self.config.lockstep.start_timeout:g} s, '
                + (f'no node {", ".join(missing)} in namespace {where}; ' if missing else '')
                + f'{self._publisher.get_subscription_count()} of '
                f'{self.config.lockstep.expected_subscribers} expected subscribers on '
                f'{DISPLACEMENTS} and {self.count_publishers(ACTUATION)} publisher(s) on '
                f'{ACTUATION}: are dr_controller and adaptation_supervisor running in this '
                'ROS domain and namespace?')

    # ---------------------------------------------------------------- lockstep
    def _lockstep_watch(self) -> None:
        now = time.monotonic()
        timeouts = self.config.lockstep
        if not self._started:
            if self._peers_ready():
                self._started = True
                self._waiting_since = now
                self.get_logger().info('peers matched: starting the lockstep run')
                mark('plant_sim', 'peers matched')
                self._first = self._lockstep.start()
                self._publish(self._first)
                self._next_repeat = now + timeouts.start_retry
            elif now - self._created > timeouts.start_timeout:
                request_exit(self, EXIT_START_TIMEOUT, self._start_failure())
            return
        if self._finished_at is not None:
            self._finish()
            return
        if self._first is not None and self.plant.sample == 0 and timeouts.start_retry > 0:
            self._retry_start(now)
        if now - self._waiting_since > timeouts.command_timeout:
            request_exit(self, EXIT_COMMAND_TIMEOUT, (
                f'plant_sim: no ActuationCommand for sample {self.plant.sample} within '
                f'{timeouts.command_timeout:g} s (from dr_controller on {ACTUATION}); '
                'stopping instead of applying a zero force'))

    def _retry_start(self, now: float) -> None:
        """No command for sample 0 yet: a new reader of ``actuation``, then sample 0 again.

        Seen after a plant was SIGKILLed and started again (test_graph_faults): the new
        plant's reader counted the controller's writer, yet not one of its commands
        arrived in 11 s, though the controller sent them (the recorder had them) and
        sent them again for each repeat of sample 0. A new reader (a new DDS endpoint,
        announced afresh) got them. So after ``lockstep.start_retry`` the reader is
        replaced, and once it sees the writer, sample 0 is published again: the peers
        take an identical repeat of their newest sample as a repeat, not a restart, and
        the controller sends the commands from it again (they were sent before this
        reader existed, and the topic is volatile).
        """
        if self._repeat_due:
            if self._command_subscription.get_publisher_count() >= 1:
                self._repeat_due = False
                assert self._first is not None
                self._send_sample(self._first)
            return
        if now < self._next_repeat:
            return
        self.start_repeats += 1
        self._next_repeat = now + self.config.lockstep.start_retry
        self.destroy_subscription(self._command_subscription)
        self._command_subscription = self.create_subscription(
            ActuationCommand, ACTUATION, self._on_command_lockstep, LOOP_QOS, raw=True)
        self._repeat_due = True
        self.get_logger().warning(
            f'no command for sample 0 after {now - self._waiting_since:.3g} s: a new reader '
            f'of {ACTUATION}, then sample 0 again (retry {self.start_repeats})')

    def _on_command_lockstep(self, data: bytes) -> None:
        msg = decode_actuation(data)
        stepper = self._lockstep
        for measurement in stepper.command(msg.sample, msg.u):
            self._publish(measurement)
        if stepper.finished:
            if self._finished_at is None:
                self._finished_at = time.monotonic()
                self._finish()
            return
        self._waiting_since = time.monotonic()

    def _finish(self) -> None:
        if self._reported:
            return
        self._publish_clock(self.n_samples)
        waited = time.monotonic() - (self._finished_at or 0)
        if not self._publisher.wait_for_all_acked(Duration(seconds=0.5)) and waited < ACK_WAIT_S:
            return  # try again from the watch timer: a subscriber is still reading
        summary = (f'plant_sim: {self.published} samples published, '
                   f'{self.plant.saturation_count} actuator saturations, '
                   f'{self.stale} stale commands ignored')
        self.get_logger().info(summary)
        self._reported = True
        if self.config.exit_when_done:
            request_exit(self, 0)

    # ---------------------------------------------------------------- realtime
    def _realtime_start(self) -> None:
        if self._started:
            return
        if not self._peers_ready():
            if time.monotonic() - self._created > self.config.lockstep.start_timeout:
                request_exit(self, EXIT_START_TIMEOUT, self._start_failure())
            return
        self._started = True
        self._start_timer.cancel()  # (nothing more to watch for in real time)
        self._t0 = time.monotonic()
        self._publish(self._realtime.start())
        self._timer = wall_timer(self, 1.0 / self.rate, self._realtime_tick)

    def _on_command_realtime(self, data: bytes) -> None:
        msg = decode_actuation(data)
        self._realtime.command(msg.sample, msg.u)

    def _realtime_tick(self) -> None:
        measurement = self._realtime.tick()
        if measurement is None:
            self._report()
            if self._timer is not None:
                self._timer.cancel()
            if self.config.exit_when_done:
                request_exit(self, 0)
            return
        self._publish(measurement)

    def _report(self) -> None:
        if self._started and self.config.mode == 'realtime':
            elapsed = time.monotonic() - self._t0
            self.get_logger().info(
                f'realtime: sample {self.plant.sample} after {elapsed:.1f} s '
                f'({self.plant.sample / max(elapsed, 1e-9):.0f} Hz), {self.missing} missing '
                f'and {self.late} late commands')


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run dr_plant_sim plant_sim``."""
    mark('plant_sim', 'imports done')
    return run(PlantSimNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
