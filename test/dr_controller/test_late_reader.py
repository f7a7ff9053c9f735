"""The reader-first race of issue 11, reproduced, and the observer QoS that closes it.

DDS matches a writer and a reader on each side on its own. The experiment monitor used
to take ``get_publisher_count() >= 1`` on its subscription (its own side) as "matched";
the controller's writer could still have no match for it, and a volatile writer sends
nothing to a reader it has not matched: the first burst of commands (0..397) was lost
to the monitor, 2-3 runs in 8 on a busy machine.

Here a writer in one participant publishes a burst the moment a reader in another
participant sees it, and each trial notes whether the writer had matched the reader
at that moment (its own ``get_subscription_count()``). With volatile profiles the
bursts of the trials where it had not are lost; with the graph's profiles (writers
transient local, observers' readers :data:`~dr_common.ros.topics.OBSERVER_QOS`) every
message arrives in every trial, the "reader first" ones included.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import pytest

rclpy = pytest.importorskip('rclpy')

from dr_common.ros.topics import LOOP_QOS, OBSERVER_QOS, SAMPLE_QOS  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from std_msgs.msg import Int64  # noqa: E402

pytestmark = pytest.mark.ros

BURST = 400  #: about the controller's first look-ahead burst (commands 0..397)
MAX_TRIALS = 30
#: [s] how long a trial waits for its burst once sent (localhost: milliseconds).
DELIVERY_S = 3.0


@dataclass
class Trial:
    received: int
    writer_had_matched: bool  #: the writer's own view when the burst was sent


def burst_trial(index: int, writer_qos: QoSProfile, reader_qos: QoSProfile) -> Trial:
    """One trial: a new reader, then a new writer that publishes once the reader sees it."""
    reader_context, writer_context = Context(), Context()
    rclpy.init(context=reader_context)
    rclpy.init(context=writer_context)
    topic = f'late_reader_{index}'
    got: set[int] = set()
    stop = threading.Event()
    try:
        reader = rclpy.create_node('late_reader', context=reader_context)
        subscription = reader.create_subscription(Int64, topic, lambda m: got.add(m.data),
                                                  reader_qos)
        executor = SingleThreadedExecutor(context=reader_context)
        executor.add_node(reader)

        def spin() -> None:
            while not stop.is_set():
                executor.spin_once(timeout_sec=0.01)

        spinner = threading.Thread(target=spin)
        spinner.start()
        writer = rclpy.create_node('early_writer', context=writer_context)
        publisher = writer.create_publisher(Int64, topic, writer_qos)
        deadline = time.monotonic() + 10.0
        while subscription.get_publisher_count() < 1:  # the reader's side: "matched"
            assert time.monotonic() < deadline, 'the reader never saw the writer'
            time.sleep(0.0005)
        writer_had_matched = publisher.get_subscription_count() >= 1
        for i in range(BURST):
            publisher.publish(Int64(data=i))
        deadline = time.monotonic() + DELIVERY_S
        while len(got) < BURST and time.monotonic() < deadline:
            time.sleep(0.01)
        stop.set()
        spinner.join()
        return Trial(len(got), writer_had_matched)
    finally:
        stop.set()
        rclpy.try_shutdown(context=reader_context)
        rclpy.try_shutdown(context=writer_context)


def run_until_reader_first(writer_qos: QoSProfile, reader_qos: QoSProfile,
                           wanted: int = 2) -> list[Trial]:
    """Trials until ``wanted`` of them had the reader matched before the writer."""
    trials: list[Trial] = []
    for index in range(MAX_TRIALS):
        trials.append(burst_trial(index, writer_qos, reader_qos))
        if sum(not t.writer_had_matched for t in trials) >= wanted:
            break
    if sum(not t.writer_had_matched for t in trials) < 1:
        pytest.skip(f'the reader never matched first in {MAX_TRIALS} trials here')
    return trials


def test_volatile_profiles_lose_a_burst_sent_while_only_the_reader_has_matched() -> None:
    """The cause: with volatile writer and reader, a reader-first burst does not arrive."""
    trials = run_until_reader_first(LOOP_QOS, LOOP_QOS)
    reader_first = [t for t in trials if not t.writer_had_matched]
    # (the writer can match in the microseconds between its count and its publish, so
    # not every reader-first trial need lose: one that does shows the mechanism)
    assert any(t.received < BURST for t in reader_first), trials


def test_observer_profiles_get_every_message_even_when_the_reader_matched_first() -> None:
    """The fix: a transient-local writer and observer reader; nothing lost in any trial."""
    trials = run_until_reader_first(SAMPLE_QOS, OBSERVER_QOS)
    assert all(t.received == BURST for t in trials), trials


def test_a_reader_far_behind_its_writer_still_gets_every_sample() -> None:
    """Get every sample of a burst that outruns the reader by more than 5,000.

    Fast DDS keeps at most 5,000 untaken samples per reader by default; a reader that
    fell further behind stalled for good (the recorder in bench_soak.py, at sample 42,100
    of 50,000). The project's profile (dr_common/ros/fastdds_profiles.xml, which the test
    session uses as the nodes do) gives readers room for the topics' whole history.
    """
    import os

    assert os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE', '').endswith(
        'fastdds_profiles.xml')
    burst = 9000
    reader_context, writer_context = Context(), Context()
    rclpy.init(context=reader_context)
    rclpy.init(context=writer_context)
    got: list[int] = []
    stop = threading.Event()
    spinner: threading.Thread | None = None
    try:
        reader = rclpy.create_node('slow_reader', context=reader_context)

        def slow(message: Int64) -> None:
            got.append(message.data)
            time.sleep(0.0002)  # at most 5,000 a second: the burst outruns it

        reader.create_subscription(Int64, 'far_behind', slow, LOOP_QOS)
        executor = SingleThreadedExecutor(context=reader_context)
        executor.add_node(reader)
        spinner = threading.Thread(target=lambda: [executor.spin_once(timeout_sec=0.01)
                                                   for _ in iter(stop.is_set, True)])
        spinner.start()
        writer = rclpy.create_node('fast_writer', context=writer_context)
        publisher = writer.create_publisher(Int64, 'far_behind', SAMPLE_QOS)
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() < 1:
            assert time.monotonic() < deadline, 'no match'
            time.sleep(0.01)
        for i in range(burst):
            publisher.publish(Int64(data=i))
        deadline = time.monotonic() + 30.0
        while len(got) < burst and time.monotonic() < deadline:
            time.sleep(0.05)
        assert got == list(range(burst)), f'{len(got)} of {burst}'
    finally:
        stop.set()
        if spinner is not None:
            spinner.join()  # before the shutdown it would otherwise see
        rclpy.try_shutdown(context=reader_context)
        rclpy.try_shutdown(context=writer_context)
