"""The ``recorder`` node: every message of an experiment into a rosbag2 bag.

Subscribes, as serialized messages (``raw=True``: no deserialization), to
``displacements``, ``actuation``, ``adaptation_status``, ``/clock`` and
``/parameter_events`` (all nodes' parameter events, unfiltered: the controller's pair
changes are among them), with the QoS of :mod:`dr_common.ros.topics`, and writes them
with :class:`dr_adaptation.recording.writer.BagWriter`.

Bag time of each message: its header stamp (sim time in lockstep), ``Clock.clock`` for
``/clock``; parameter events and unstamped messages get the newest such time received
(the receive time in the data's time base). A replay is thus time-true in sim time.

Loss: in lockstep nothing is dropped (reliable, with the deep history of
``topics.OBSERVER_QOS``, transient local, so nothing a writer sent before it matched
the recorder is lost; the recorder would have to fall 10 s behind to lose a sample;
the counts and any gaps in the sample indices are logged at the end). Every
``flush_period`` of data and of wall time the open split file is closed and
``metadata.yaml`` rewritten: a SIGKILL loses at most
the open split, i.e. less than ``flush_period`` of data (and at most ``flush_period`` +
0.05 s of wall time of messages), plus what the middleware had not yet delivered.
SIGINT / SIGTERM close the bag cleanly (and merge the splits into one file).

Parameters: ``bag_path`` (required), ``storage`` (mcap | sqlite3), ``flush_period``
[s of data, 0 < p <= 1], ``overwrite``, ``merge``, ``scenario_file`` (copied into the
bag directory as ``scenario.yaml``), ``idle_timeout`` [s of wall time without messages,
after the first one, before the recorder closes the bag and exits; 0 = never],
``min_free_mb`` [refuse to start with less free disk], ``expected_samples`` (the run's
length, when known: the recorder closes the bag and exits once every sample and its
command are in and ``quiet_after`` s passed without a message; dr-experiment waits for
that before it stops any writer, so a recorder that fell behind under load still gets
the whole run).
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from dr_common.parameters import Frozen
from dr_common.ros.node_runtime import (
    make_executor,
    request_exit,
    spin_until_finished,
    wall_timer,
)
from dr_common.ros.parameters import declare_model, model_defaults
from dr_common.ros.topics import (
    ACTUATION,
    ADAPTATION_STATUS,
    CLOCK,
    CLOCK_QOS,
    DISPLACEMENTS,
    OBSERVER_QOS,
    STATUS_QOS,
)
from dr_common.startup_trace import mark
from dr_common.wire import decode_actuation, decode_displacement
from pydantic import Field
from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_parameter_events
from rosgraph_msgs.msg import Clock as ClockMsg

from dr_interfaces.msg import ActuationCommand, AdaptationStatus, DisplacementSample

from .recording.errors import BagError
from .recording.provenance import software_version, write_provenance
from .recording.typestore import TOPICS, leading_time_ns
from .recording.writer import BagWriter

PARAMETER_EVENTS = '/parameter_events'
DIAGNOSTICS = 'diagnostics'  #: as hardware_bridge publishes it
#: ``/clock`` is best effort (CLOCK_QOS); a deeper reader queue than rclpy's time source
#: uses keeps a burst of clock messages instead of the newest one only.
RECORD_CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                              reliability=ReliabilityPolicy.BEST_EFFORT,
                              durability=CLOCK_QOS.durability)
#: Graph name -> (message type, QoS) of every recorded topic.
SUBSCRIPTIONS = {
    DISPLACEMENTS: (DisplacementSample, OBSERVER_QOS),
    ACTUATION: (ActuationCommand, OBSERVER_QOS),
    ADAPTATION_STATUS: (AdaptationStatus, STATUS_QOS),
    CLOCK: (ClockMsg, RECORD_CLOCK_QOS),
    PARAMETER_EVENTS: (ParameterEvent, qos_profile_parameter_events),
    DIAGNOSTICS: (DiagnosticArray, QoSProfile(depth=10)),  # a rig's hardware_bridge
}
#: On SIGINT / SIGTERM, keep writing until no message came for this long [s]...
DRAIN_QUIET_S = 0.2
#: ...but at most this long [s].
DRAIN_MAX_S = 3.0


class RecorderConfig(Frozen):
    """The recorder's parameters (all read-only: they are fixed for a bag)."""

    #: Directory of the bag to create (required).
    bag_path: str = Field('', description='bag directory to create')
    #: rosbag2 storage plugin: mcap or sqlite3.
    storage: str = Field('mcap', description='storage plugin: mcap or sqlite3')
    #: Close the open split file (and rewrite metadata.yaml) once it holds this much data
    #: or is this old in wall time [s]: what a SIGKILL can lose.
    flush_period: Annotated[float, Field(ge=0.01, le=1.0, allow_inf_nan=False)] = Field(
        0.5, description='close a split file after this much data (and wall time) [s]')
    #: Replace an existing bag at bag_path (never another kind of directory).
    overwrite: bool = Field(False, description='replace an existing bag at bag_path')
    #: Merge the split files into one on a clean close.
    merge: bool = Field(True, description='merge the split files into one on a clean close')
    #: Scenario (parameter file) copied into the bag directory as scenario.yaml; empty: none.
    scenario_file: str = Field('', description='scenario (parameter file) to store beside '
                               'the bag')
    #: Close the bag and exit after this much wall time without messages, counted from the
    #: first one [s]; 0 = never.
    idle_timeout: Annotated[float, Field(ge=0.0, le=1e6, allow_inf_nan=False)] = Field(
        0.0, description='close and exit after this long without messages [s]; 0 = never')
    #: The run's length in samples, when known (dr-experiment sets it): once every sample
    #: 0 .. n - 1 and its command are in the bag and nothing came for quiet_after [s],
    #: the recorder closes the bag and exits; 0 = unknown (record until stopped).
    expected_samples: Annotated[int, Field(ge=0)] = Field(
        0, description='close and exit once samples 0..n-1 and their commands are in; 0 = no')
    #: With expected_samples: the wall time without messages, after the run is complete,
    #: before the bag is closed (trailing statuses) [s].
    quiet_after: Annotated[float, Field(gt=0.0, le=60.0, allow_inf_nan=False)] = Field(
        0.5, description='with expected_samples: quiet time before closing [s]')
    #: Print 'recorder: received up to sample N' on stdout this often [s]; 0 = never.
    progress_period: Annotated[float, Field(ge=0.0, le=3600.0, allow_inf_nan=False)] = Field(
        0.0, description='print the newest sample received this often [s]; 0 = never')
    #: Refuse to start with less free disk space than this at the bag [MiB].
    min_free_mb: float = Field(64.0, description='refuse to start with less free disk '
                               'space [MiB]')


class RecorderNode(Node):
    """The recorder (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder', **kwargs)
        config = declare_model(self, RecorderConfig,
                               read_only=tuple(model_defaults(RecorderConfig)))
        bag_path = config.bag_path
        if not bag_path:
            msg = 'bag_path is required (the bag directory to create)'
            raise ValueError(msg)
        storage = config.storage
        self.flush_period = config.flush_period
        self.idle_timeout = config.idle_timeout
        self.expected_samples = config.expected_samples
        self.progress_period = config.progress_period
        self._next_progress = 0.0
        self.quiet_after = config.quiet_after
        #: With expected_samples: which samples' commands are in the bag.
        self._commanded = (np.zeros(config.expected_samples, dtype=bool)
                           if config.expected_samples else None)
        self._commands_in = 0
        scenario_file = config.scenario_file
        scenario_text = None
        if scenario_file:
            try:
                scenario_text = Path(scenario_file).read_text(encoding='utf-8')
            except OSError as err:
                msg = f'scenario_file {scenario_file}: cannot read it ({err.strerror})'
                raise ValueError(msg) from err
        self._names = {graph: self.resolve_topic_name(graph) for graph in SUBSCRIPTIONS}
        self._flush_ns = round(self.flush_period * 1e9)
        self._newest = 0
        self._first_sample = self._last_sample = -1
        self._gaps: list[int] = []  # samples after which one or more were missing
        self._started_wall: float | None = None
        self._last_message_wall = time.monotonic()
        self._failed: str | None = None
        self._closed = False
        # Observer QoS (transient local): what a writer sent before it matched this
        # reader still arrives, so every topic is subscribed at once (the reader-first
        # race, dr_common.ros.topics). Subscribed before the bag is opened: the writers
        # (the plant waits for this reader) need not wait for the typestore and the
        # files, and what arrives meanwhile waits in the readers' history (no callback
        # runs before this constructor has returned and the node spins).
        self._recorded: dict[str, Any] = {}
        for graph in SUBSCRIPTIONS:
            self._subscribe(graph)
        specs = [TOPICS[graph]._replace(name=self._names[graph]) for graph in SUBSCRIPTIONS]
        version = software_version()
        self.writer = BagWriter(
            bag_path, specs, storage=storage, overwrite=config.overwrite, merge=config.merge,
            custom_data={'dr.software_version': version, 'dr.tool': 'recorder'},
            min_free_bytes=int(config.min_free_mb * 2**20))
        write_provenance(self.writer.path, scenario_text=scenario_text, tool='recorder',
                         extra={'scenario_source': scenario_file or None,
                                'flush_period': self.flush_period, 'storage': storage})
        period = min(0.05, self.flush_period / 4)
        wall_timer(self, period, self._on_timer)
        self.get_logger().info(
            f'recording {", ".join(self._names.values())} to {self.writer.path} '
            f'({storage}, flush every {self.flush_period:g} s)')

    def _subscribe(self, graph: str) -> None:
        msg_type, qos = SUBSCRIPTIONS[graph]
        name = self._names[graph]
        stamped = TOPICS[graph].stamped
        self._recorded[graph] = self.create_subscription(
            msg_type, graph,
            lambda data, n=name, s=stamped, g=graph: self._on_message(  # type: ignore[misc]
                n, s, g, data),
            qos, raw=True)

    # ------------------------------------------------------------------ data
    def _on_message(self, name: str, stamped: bool, graph: str, data: bytes) -> None:
        if self._closed:
            return
        now = time.monotonic()
        if self._started_wall is None:
            self._started_wall = now
        self._last_message_wall = now
        timestamp = leading_time_ns(data) if stamped else 0
        if timestamp:
            self._newest = max(self._newest, timestamp)
        else:
            timestamp = self._newest
        if graph == DISPLACEMENTS:
            self._track_sample(decode_displacement(data).sample)
        elif graph == ACTUATION and self._commanded is not None:
            sample = decode_actuation(data).sample
            if 0 <= sample < self._commanded.size and not self._commanded[sample]:
                self._commanded[sample] = True
                self._commands_in += 1
        writer = self.writer
        try:
            if writer.pending and writer.open_span(timestamp) >= self._flush_ns:
                writer.split()
            writer.write(name, timestamp, data)
        except BagError as err:
            self._fail(str(err))

    def _track_sample(self, sample: int) -> None:
        if self._first_sample < 0:
            self._first_sample = sample
        elif sample != self._last_sample + 1:
            self._gaps.append(self._last_sample)
        self._last_sample = sample

    def _on_timer(self) -> None:
        if self._closed:
            return
        now = time.monotonic()
        if self.progress_period and now >= self._next_progress:
            self._next_progress = now + self.progress_period
            print(f'recorder: received up to sample {self._last_sample}', flush=True)
        writer = self.writer
        try:
            if writer.pending and writer.split_age[1] >= self.flush_period:
                writer.split()
        except BagError as err:
            self._fail(str(err))
        expected = self.expected_samples
        if (expected and self._last_sample >= expected - 1 and not self._gaps
                and self._first_sample == 0 and self._commands_in == expected
                and time.monotonic() - self._last_message_wall > self.quiet_after):
            self.close()
            request_exit(self, 0, f'recorder: every sample and command of the run '
                         f'({expected}) recorded; bag closed')
            return
        if (self.idle_timeout > 0 and self._started_wall is not None
                and time.monotonic() - self._last_message_wall > self.idle_timeout):
            self.close()
            request_exit(self, 0, f'recorder: no message for {self.idle_timeout:g} s; '
                         'bag closed')

    def _fail(self, why: str) -> None:
        self._failed = why
        self.get_logger().error(f'recording stopped: {why}')
        self.writer.abort()
        self._closed = True
        request_exit(self, 1, f'recorder: {why}; the bag keeps the files closed before')

    # ------------------------------------------------------------------ the end
    def summary(self) -> str:
        """Describe the counts per topic, the sample range and any gaps, and the recording rate."""
        counts = self.writer.counts
        total = sum(counts.values())
        elapsed = (self._last_message_wall - self._started_wall
                   if self._started_wall is not None else 0.0)
        parts = ', '.join(f'{topic} {count}' for topic, count in counts.items())
        text = f'{total} messages ({parts})'
        if self._first_sample >= 0:
            span = self._last_sample - self._first_sample + 1
            text += (f'; samples {self._first_sample}..{self._last_sample}: '
                     + ('no gaps' if not self._gaps else
                        f'{len(self._gaps)} gap(s), first after sample {self._gaps[0]}, '
                        f'{span - counts[self._names[DISPLACEMENTS]]} missing'))
        if elapsed > 0:
            text += f'; {total / elapsed:.0f} msg/s over {elapsed:.2f} s'
        return text

    def drain(self, executor: Any) -> None:
        """Write what the middleware has delivered: spin until it is quiet, then return."""
        deadline = time.monotonic() + DRAIN_MAX_S
        while not self._closed and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
            if time.monotonic() - self._last_message_wall > DRAIN_QUIET_S:
                break

    def close(self) -> None:
        """Close the bag (idempotent) and log what it holds."""
        if self._closed:
            return
        self._closed = True
        try:
            self.writer.close()
        except BagError as err:
            self.get_logger().error(f'closing the bag failed: {err}')
            return
        self.get_logger().info(f'bag {self.writer.path} closed: {self.summary()}')

    def destroy_node(self) -> None:
        """Close the bag, then destroy the node."""
        self.close()
        super().destroy_node()  # type: ignore[no-untyped-call]  # unannotated in rclpy


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run dr_adaptation recorder``.

    SIGINT / SIGTERM stop the recording cleanly: the messages the middleware has
    already delivered are written first (until none has come for ``DRAIN_QUIET_S``, at
    most ``DRAIN_MAX_S``), then the bag is closed. A second signal skips that wait.
    Exit codes: 0 after a signal or the idle timeout (the bag closed cleanly), 1 if
    writing failed, 2 for bad parameters or an unwritable / full target.
    """
    from rclpy.signals import SignalHandlerOptions

    mark('recorder', 'imports done')
    rclpy.init(args=args,  # type: ignore[arg-type]  # rcl takes any sequence of str
               signal_handler_options=SignalHandlerOptions.NO)
    mark('recorder', 'rclpy initialised')
    node = None
    code = 0
    signals: list[int] = []
    try:
        try:
            node = RecorderNode()
        except (BagError, ValueError) as err:
            print(f'error: recorder: {err}', file=sys.stderr, flush=True)
            return 2
        recorder = node
        mark('recorder', 'nodes constructed')

        def on_signal(number: int, _frame: object) -> None:
            signals.append(number)
            if len(signals) > 1:
                raise KeyboardInterrupt
            request_exit(recorder, 0, '')

        for number in (signal.SIGINT, signal.SIGTERM):
            signal.signal(number, on_signal)
        print(f'recorder: ready, recording to {node.writer.path}', flush=True)
        executor = make_executor('events')
        code = spin_until_finished(executor, [node])
        if signals and len(signals) == 1:
            node.drain(executor)
    except KeyboardInterrupt:
        code = 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    raise SystemExit(main())
