"""The supervisor node passes hardware_bridge's missed-command counts to the supervisor."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from dr_adaptation.supervisor_node import DIAGNOSTICS, SupervisorNode  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

pytestmark = pytest.mark.ros
CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'paper_sim.yaml'


def bridge_status(newest: int, missed: int) -> DiagnosticStatus:
    """Build a status with the counters hardware_bridge reports (strings, as it sends them)."""
    status = DiagnosticStatus(name='hardware_bridge: rig link')
    status.values = [KeyValue(key='newest_sample', value=str(newest)),
                     KeyValue(key='target_missed_samples', value=str(missed)),
                     KeyValue(key='target_missed_pct_period', value='0.3')]
    return status


def test_each_diagnostics_gives_the_samples_since_the_last_and_their_misses():
    context = rclpy.context.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(CONFIG), '-r',
                     '__ns:=/missed_test'], context=context)
    executor = SingleThreadedExecutor(context=context)
    node = source = None
    try:
        node = SupervisorNode(context=context)
        noted: list[tuple[int, int, int]] = []
        real = node.supervisor.note_missed_commands

        def spy(first: int, last: int, missed: int) -> None:
            noted.append((first, last, missed))
            real(first, last, missed)

        node.supervisor.note_missed_commands = spy  # type: ignore[method-assign]
        source = rclpy.create_node('bridge_stand_in', namespace='/missed_test',
                                   context=context)
        publisher = source.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
        executor.add_node(node)
        executor.add_node(source)
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        other = DiagnosticStatus(name='something else')  # no counters: ignored
        messages = [(999, 3), (999, 3), (1999, 10), (2999, 10)]  # the second: no new sample
        for newest, missed in messages:
            publisher.publish(DiagnosticArray(status=[other, bridge_status(newest, missed)]))
        deadline = time.monotonic() + 10.0
        while len(noted) < 3 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert noted == [(0, 999, 3), (1000, 1999, 7), (2000, 2999, 0)]
    finally:
        executor.shutdown()
        for n in (node, source):
            if n is not None:
                n.destroy_node()
        rclpy.try_shutdown(context=context)
