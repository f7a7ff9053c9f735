"""The ``bag_player`` node: a recorded run stands in for the plant.

Reads the ``displacements`` topic (``dr_interfaces/DisplacementSample``, excitation
included) of a rosbag2 bag with rosbags' ``AnyReader`` (the types come from the
definitions stored in the bag: ``dr_interfaces`` is needed only to publish) and
publishes the recorded samples unchanged (serialized bytes as recorded), with
``/clock`` every ``clock_every`` samples (the sample's header stamp), in one of two
modes:

``timed``
    with the recorded timing (header stamps), ``rate`` times faster (``rate`` = 1:
    original speed).
``lockstep``
    as fast as the subscribers take them, but pausing at the supervisor's events: it
    reads ``next_event_sample`` from the supervisor's ``AdaptationStatus`` (the START
    status first), publishes up to and including that sample and waits for the status
    of the decision taken at it before going on. A supervisor node fed this way sees
    exactly the samples it saw in the original run at each of its events, so it takes
    the same decisions (unless its configuration differs).

Parameters: ``bag_path`` (required), ``mode`` (lockstep | timed), ``rate``,
``clock_every`` (0: no /clock), ``expected_subscribers`` (wait for this many
subscribers of ``displacements`` before the first sample), ``wait_for_node`` (and for
a subscriber of this node, e.g. ``adaptation_supervisor``), ``start_timeout`` [s],
``status_timeout`` [s] (lockstep: longest wait for a decision), ``exit_when_done``.
The timers run on the steady clock, never on sim time.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, NamedTuple

from builtin_interfaces.msg import Time
from dr_common.parameters import ParameterError
from dr_common.ros.node_runtime import request_exit, run, wall_timer
from dr_common.ros.parameters import declare_model, model_defaults
from dr_common.ros.topics import (
    ADAPTATION_STATUS,
    CLOCK,
    CLOCK_QOS,
    DISPLACEMENTS,
    SAMPLE_QOS,
    STATUS_QOS,
)
from pydantic import Field
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from dr_interfaces.msg import AdaptationStatus, DisplacementSample

from .config import Frozen

SAMPLE_TYPE = 'dr_interfaces/msg/DisplacementSample'
#: Lockstep: most samples published in one go before the executor runs again.
BATCH = 2000


class BagPlayerError(ValueError):
    """The bag cannot be played (the message says why)."""


class RecordedSample(NamedTuple):
    sample: int
    stamp_ns: int
    data: bytes  #: the serialized DisplacementSample, as recorded


def load_samples(path: str | Path) -> list[RecordedSample]:
    """Every ``displacements`` message of a bag, sorted by sample index.

    Raises
    ------
    BagPlayerError
        No bag, unreadable or truncated files, no ``displacements`` topic, or one of
        another type.
    """
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    bag = Path(path)
    if not bag.exists():
        msg = f'{bag}: no such bag'
        raise BagPlayerError(msg)
    if bag.is_dir() and not (bag / 'metadata.yaml').exists():
        msg = f'{bag}: no metadata.yaml, so not a readable rosbag2 bag'
        raise BagPlayerError(msg)
    try:
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            topics = reader.topics
            name = next((t for t in ('/displacements', 'displacements') if t in topics), None)
            if name is None:
                have = ', '.join(f'{t} ({i.msgtype})' for t, i in sorted(topics.items()))
                msg = (f'{bag}: no topic displacements ({SAMPLE_TYPE}) in the bag; it has: '
                       f'{have or "no topics"}')
                raise BagPlayerError(msg)
            if topics[name].msgtype != SAMPLE_TYPE:
                msg = (f'{bag}: topic {name} has type {topics[name].msgtype}, '
                       f'expected {SAMPLE_TYPE}')
                raise BagPlayerError(msg)
            connections = [c for c in reader.connections if c.topic == name]
            samples = []
            for connection, _, data in reader.messages(connections=connections):
                msg_ = reader.deserialize(data, connection.msgtype)
                stamp = msg_.header.stamp  # type: ignore[attr-defined]
                samples.append(RecordedSample(int(msg_.sample),  # type: ignore[attr-defined]
                                              int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec),
                                              bytes(data)))
    except BagPlayerError:
        raise
    except (AnyReaderError, OSError, KeyError, ValueError) as err:
        text = ' '.join(str(a) for a in err.args) or type(err).__name__
        msg = f'{bag}: cannot read the bag: {text}'
        raise BagPlayerError(msg) from err
    if not samples:
        msg = f'{bag}: the displacements topic has no messages'
        raise BagPlayerError(msg)
    samples.sort(key=lambda s: s.sample)
    return samples


class BagPlayerConfig(Frozen):
    """The bag player's parameters (all read-only)."""

    #: Directory of the rosbag2 bag to play (required).
    bag_path: str = Field('', description='bag directory to play')
    #: lockstep: publish up to each supervisor event and wait for its decision; timed: with
    #: the recorded timing (header stamps), scaled by rate.
    mode: str = Field('lockstep', description='lockstep (wait for the supervisor at its '
                      'events) or timed')
    #: Timed mode: speed factor over the recorded timing (1 = original speed).
    rate: Annotated[float, Field(ge=1e-3, le=1e6, allow_inf_nan=False)] = Field(
        1.0, description='timed mode: speed factor over the recorded timing')
    #: Publish /clock (the sample's header stamp) every this many samples [samples]; 0 = never.
    clock_every: Annotated[int, Field(ge=0, le=1_000_000)] = Field(
        10, description='publish /clock every this many samples (0 = never)')
    #: Subscribers of displacements to wait for before the first sample.
    expected_subscribers: Annotated[int, Field(ge=0, le=1000)] = Field(
        1, description='subscribers of displacements to wait for before starting')
    #: Also wait until this node (e.g. adaptation_supervisor) subscribes to displacements;
    #: empty: do not wait for a name.
    wait_for_node: str = Field('', description='also wait until this node subscribes to '
                               'displacements (a killed process stays in the subscriber '
                               'count until its DDS lease ends)')
    #: Wall time to wait for the subscribers (and, lockstep, the START status) [s].
    start_timeout: float = Field(60.0, description='wall time to wait for subscribers (and '
                                 'the START status) [s]')
    #: Lockstep: wall time to wait for the supervisor's decision at an event [s].
    status_timeout: float = Field(10.0, description='lockstep: wall time to wait for a '
                                  'decision [s]')
    #: Exit (code 0) after the last sample; an error exits in any case.
    exit_when_done: bool = Field(True, description='exit after the last sample')


class BagPlayerNode(Node):
    """The bag player (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('bag_player', **kwargs)
        config = declare_model(self, BagPlayerConfig,
                               read_only=tuple(model_defaults(BagPlayerConfig)))
        self.mode = config.mode
        if self.mode not in ('lockstep', 'timed'):
            msg = f'mode must be lockstep or timed (got {self.mode!r})'
            raise BagPlayerError(msg)
        path = config.bag_path
        if not path:
            msg = 'bag_path is required'
            raise BagPlayerError(msg)
        self.rate = config.rate
        self.clock_every = config.clock_every
        self.expected_subscribers = config.expected_subscribers
        self.wait_for_node_name = config.wait_for_node
        self.start_timeout = config.start_timeout
        self.status_timeout = config.status_timeout
        self.exit_when_done = config.exit_when_done
        self.samples = load_samples(path)
        self.position = 0  #: index into samples of the next one to publish
        self.next_event: int | None = None  #: lockstep: sample the supervisor waits for
        self.waiting_since: float | None = None
        self.events = 0
        self.finished = False
        self._started: float | None = None
        self._created = time.monotonic()
        self._publisher = self.create_publisher(DisplacementSample, DISPLACEMENTS, SAMPLE_QOS)
        self._clock_publisher = self.create_publisher(ClockMsg, CLOCK, CLOCK_QOS)
        if self.mode == 'lockstep':
            self.create_subscription(AdaptationStatus, ADAPTATION_STATUS, self._on_status,
                                     STATUS_QOS)
        wall_timer(self, 0.001, self._pump)
        first, last = self.samples[0], self.samples[-1]
        self.get_logger().info(
            f'playing {len(self.samples)} samples ({first.sample}..{last.sample}) of {path} '
            f'({self.mode}{f", rate {self.rate:g}" if self.mode == "timed" else ""})')

    # ------------------------------------------------------------------ lockstep
    def _on_status(self, msg: AdaptationStatus) -> None:
        if int(msg.event) == AdaptationStatus.EVENT_START:
            if self._started is None:
                self.next_event = int(msg.next_event_sample)
            self._pump()
            return
        if self.next_event is not None and int(msg.sample) == self.next_event \
                and self.waiting_since is not None:
            self.next_event = int(msg.next_event_sample)
            self.waiting_since = None
            self.events += 1
            self._pump()

    def _may_publish(self, sample: int) -> bool:
        if self.mode == 'timed':
            assert self._started is not None
            offset = (self.samples[self.position].stamp_ns - self.samples[0].stamp_ns) * 1e-9
            return time.monotonic() - self._started >= offset / self.rate
        if self.waiting_since is not None or self.next_event is None:
            return False
        return self.next_event < 0 or sample <= self.next_event

    # ------------------------------------------------------------------ publishing
    def _ready(self) -> bool:
        """Tell if subscribers (and, in lockstep, the supervisor's START status) are there."""
        subscribed = self._publisher.get_subscription_count() >= self.expected_subscribers
        if subscribed and self.wait_for_node_name:
            subscribed = self.wait_for_node_name in {
                info.node_name for info in
                self.get_subscriptions_info_by_topic(self._publisher.topic_name)}
        if subscribed and (self.mode == 'timed' or self.next_event is not None):
            return True
        if time.monotonic() - self._created > self.start_timeout:
            what = (f'{self._publisher.get_subscription_count()} of '
                    f'{self.expected_subscribers} subscribers of displacements'
                    + (f' (waiting for {self.wait_for_node_name})' if self.wait_for_node_name
                       else ''))
            if self.mode == 'lockstep' and self.next_event is None:
                what += ' and no AdaptationStatus from the supervisor'
            self._finish(1, f'bag_player: {what} after {self.start_timeout:g} s')
        return False

    def _pump(self) -> None:
        if self.finished:
            return
        if self._started is None:
            if not self._ready():
                return
            self._started = time.monotonic()
        published = 0
        while self.position < len(self.samples) and published < BATCH:
            recorded = self.samples[self.position]
            if not self._may_publish(recorded.sample):
                break
            if self.clock_every and recorded.sample % self.clock_every == 0:
                stamp = Time(sec=recorded.stamp_ns // 1_000_000_000,
                             nanosec=recorded.stamp_ns % 1_000_000_000)
                self._clock_publisher.publish(ClockMsg(clock=stamp))
            self._publisher.publish(recorded.data)
            self.position += 1
            published += 1
            if self.mode == 'lockstep' and recorded.sample == self.next_event:
                self.waiting_since = time.monotonic()
                break
        if self.waiting_since is not None and \
                time.monotonic() - self.waiting_since > self.status_timeout:
            self._finish(1, f'bag_player: no decision for sample {self.next_event} within '
                         f'{self.status_timeout:g} s')
            return
        if self.position == len(self.samples) and self.waiting_since is None:
            self._publisher.wait_for_all_acked(Duration(seconds=5.0))
            elapsed = time.monotonic() - self._started
            self._finish(0, f'bag_player: published {len(self.samples)} samples in '
                         f'{elapsed:.2f} s ({self.events} supervisor events waited for)')

    def _finish(self, code: int, message: str) -> None:
        self.finished = True
        if code:
            self.get_logger().error(message)
        else:
            self.get_logger().info(message)
        if self.exit_when_done or code:
            request_exit(self, code, message)


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run dr_plant_sim bag_player``; exit 2 on an unplayable bag."""
    return run(BagPlayerNode, args, setup_errors=(BagPlayerError, ParameterError))


if __name__ == '__main__':
    raise SystemExit(main())
