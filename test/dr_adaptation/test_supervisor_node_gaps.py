"""Lost and repeated samples at the supervisor node.

It takes an event whose sample was lost (a rig over UDP), and a repeat of its newest
sample (a lockstep plant's start retry) is not a restart.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip('rclpy')

from dr_adaptation.supervisor_node import SupervisorNode  # noqa: E402
from dr_common.ros.topics import ADAPTATION_STATUS, DISPLACEMENTS, SAMPLE_QOS, STATUS_QOS  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from dr_interfaces.msg import AdaptationStatus, DisplacementSample  # noqa: E402

pytestmark = pytest.mark.ros
CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'paper_sim.yaml'


def test_an_event_inside_a_gap_of_lost_samples_is_still_taken():
    context = rclpy.context.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(CONFIG), '-r',
                     '__ns:=/gap_test'], context=context)
    executor = SingleThreadedExecutor(context=context)
    node = source = None
    try:
        node = SupervisorNode(context=context)
        first = node.supervisor.next_event_sample  # a monitoring event (no pair change)
        source = rclpy.create_node('gap_source', namespace='/gap_test', context=context)
        publisher = source.create_publisher(DisplacementSample, DISPLACEMENTS, SAMPLE_QOS)
        statuses: list[AdaptationStatus] = []
        source.create_subscription(AdaptationStatus, ADAPTATION_STATUS, statuses.append,
                                   STATUS_QOS)
        executor.add_node(node)
        executor.add_node(source)
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        lost = range(first - 5, first + 5)  # the event's own sample among them
        for k in range(first + 20):
            if k not in lost:
                publisher.publish(DisplacementSample(sample=k, x_p=1e-4, x_a=1e-3))
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not any(s.sample == first for s in statuses):
            executor.spin_once(timeout_sec=0.05)
        taken = [s for s in statuses if s.event != AdaptationStatus.EVENT_START]
        assert [s.sample for s in taken] == [first]
        assert taken[0].next_event_sample > first
    finally:
        executor.shutdown()
        for n in (node, source):
            if n is not None:
                n.destroy_node()
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize('repeat_x_p', [1e-4, 2e-4])
def test_a_repeat_of_the_newest_sample_is_not_a_restart(repeat_x_p: float) -> None:
    # plant_sim publishes sample 0 again when its first command does not come
    # (lockstep.start_retry): the same values. Other values are a restarted plant.
    context = rclpy.context.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(CONFIG), '-r',
                     '__ns:=/repeat_test'], context=context)
    executor = SingleThreadedExecutor(context=context)
    node = source = None
    try:
        node = SupervisorNode(context=context)
        first = node.supervisor.next_event_sample
        source = rclpy.create_node('repeat_source', namespace='/repeat_test', context=context)
        publisher = source.create_publisher(DisplacementSample, DISPLACEMENTS, SAMPLE_QOS)
        statuses: list[AdaptationStatus] = []
        source.create_subscription(AdaptationStatus, ADAPTATION_STATUS, statuses.append,
                                   STATUS_QOS)
        executor.add_node(node)
        executor.add_node(source)
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        publisher.publish(DisplacementSample(sample=0, x_p=1e-4, x_a=1e-3))
        publisher.publish(DisplacementSample(sample=0, x_p=repeat_x_p, x_a=1e-3))
        for k in range(1, first + 5):
            publisher.publish(DisplacementSample(sample=k, x_p=1e-4, x_a=1e-3))
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not any(s.sample == first for s in statuses):
            executor.spin_once(timeout_sec=0.05)
        restarts = [s for s in statuses if 'restarted' in s.reason]
        assert len(restarts) == (0 if repeat_x_p == 1e-4 else 1), [s.reason for s in statuses]
        assert [s.sample for s in statuses if s.event != AdaptationStatus.EVENT_START] == [first]
    finally:
        executor.shutdown()
        for n in (node, source):
            if n is not None:
                n.destroy_node()
        rclpy.try_shutdown(context=context)
