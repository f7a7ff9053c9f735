"""Lost and repeated samples at the supervisor node.

It takes an event whose sample was lost (a rig over UDP), and a repeat of its newest
sample (a lockstep plant's start retry) is not a restart.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

rclpy = pytest.importorskip('rclpy')

from dr_adaptation.supervisor_node import SupervisorNode  # noqa: E402
from dr_common.ros.topics import ADAPTATION_STATUS, DISPLACEMENTS, SAMPLE_QOS, STATUS_QOS  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from dr_interfaces.msg import AdaptationStatus, DisplacementSample  # noqa: E402

pytestmark = pytest.mark.ros
CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'paper_sim.yaml'


@contextmanager
def supervisor_fed_by_hand(namespace: str) -> Iterator[tuple[SupervisorNode, Any, list[Any],
                                                             SingleThreadedExecutor]]:
    """Start a supervisor node and a source of samples matched to it.

    Yields the node, the source's publisher, the statuses published, the executor.
    """
    context = rclpy.context.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(CONFIG), '-r',
                     f'__ns:={namespace}'], context=context)
    executor = SingleThreadedExecutor(context=context)
    node = source = None
    try:
        node = SupervisorNode(context=context)
        source = rclpy.create_node('sample_source', namespace=namespace, context=context)
        publisher = source.create_publisher(DisplacementSample, DISPLACEMENTS, SAMPLE_QOS)
        statuses: list[AdaptationStatus] = []
        source.create_subscription(AdaptationStatus, ADAPTATION_STATUS, statuses.append,
                                   STATUS_QOS)
        executor.add_node(node)
        executor.add_node(source)
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        yield node, publisher, statuses, executor
    finally:
        executor.shutdown()
        for n in (node, source):
            if n is not None:
                n.destroy_node()
        rclpy.try_shutdown(context=context)


def spin_until_taken(executor: SingleThreadedExecutor, statuses: list[Any],
                     sample: int) -> None:
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and not any(s.sample == sample for s in statuses):
        executor.spin_once(timeout_sec=0.05)


def test_an_event_inside_a_gap_of_lost_samples_is_still_taken():
    with supervisor_fed_by_hand('/gap_test') as (node, publisher, statuses, executor):
        first = node.supervisor.next_event_sample  # a monitoring event (no pair change)
        lost = range(first - 5, first + 5)  # the event's own sample among them
        for k in range(first + 20):
            if k not in lost:
                publisher.publish(DisplacementSample(sample=k, x_p=1e-4, x_a=1e-3))
        spin_until_taken(executor, statuses, first)
    taken = [s for s in statuses if s.event != AdaptationStatus.EVENT_START]
    assert [s.sample for s in taken] == [first]
    assert taken[0].next_event_sample > first


@pytest.mark.parametrize('repeat_x_p', [1e-4, 2e-4])
def test_a_repeat_of_the_newest_sample_is_not_a_restart(repeat_x_p: float) -> None:
    # plant_sim publishes sample 0 again when its first command does not come
    # (lockstep.start_retry): the same values. Other values are a restarted plant.
    with supervisor_fed_by_hand('/repeat_test') as (node, publisher, statuses, executor):
        first = node.supervisor.next_event_sample
        publisher.publish(DisplacementSample(sample=0, x_p=1e-4, x_a=1e-3))
        publisher.publish(DisplacementSample(sample=0, x_p=repeat_x_p, x_a=1e-3))
        for k in range(1, first + 5):
            publisher.publish(DisplacementSample(sample=k, x_p=1e-4, x_a=1e-3))
        spin_until_taken(executor, statuses, first)
    restarts = [s for s in statuses if 'restarted' in s.reason]
    assert len(restarts) == (0 if repeat_x_p == 1e-4 else 1), [s.reason for s in statuses]
    assert [s.sample for s in statuses if s.event != AdaptationStatus.EVENT_START] == [first]
