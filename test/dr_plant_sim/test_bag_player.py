"""The bag_player node: a recorded run stands in for the plant.

Launch-free: the player runs in a subprocess; this process runs the other side in a
private rclpy context. In lockstep a supervisor (the core Supervisor in a small test
node; the real adaptation_supervisor node in the integration test) takes, from the
played samples, exactly the decisions of the original run.
"""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from dr_adaptation.bag import TOPICS as BAG_TOPICS  # noqa: E402
from dr_adaptation.bag import BagWriter, write_run_record  # noqa: E402
from dr_adaptation.messages import decision_to_status, start_status, status_to_decision  # noqa: E402
from dr_adaptation.replay import differing_fields  # noqa: E402
from dr_adaptation.runner import run_scenario  # noqa: E402
from dr_adaptation.supervisor import State, Supervisor  # noqa: E402
from dr_common.ros.topics import (  # noqa: E402
    ADAPTATION_STATUS,
    CLOCK,
    CLOCK_QOS,
    DISPLACEMENTS,
    SAMPLE_QOS,
    STATUS_QOS,
)
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from dr_interfaces.msg import AdaptationStatus, DisplacementSample  # noqa: E402

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT_S = 60.0  # a loaded 2-core CI machine; a hung middleware still fails the test


def _load(path: Path):  # noqa: ANN202
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


publisher = _load(ROOT / 'test' / 'dr_adaptation' / 'bag_publisher.py')


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):  # noqa: ANN001, ANN201
    scenario = publisher.scenario(4.0)
    record = run_scenario(scenario)
    path = tmp_path_factory.mktemp('player') / 'run'
    write_run_record(path, record, scenario)
    return path, scenario, record


def player(path: Path, *parameters: str) -> subprocess.Popen[str]:
    args = [sys.executable, '-m', 'dr_plant_sim.bag_player_node', '--ros-args',
            '-p', f'bag_path:={path}']
    for item in parameters:
        args += ['-p', item]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


class SupervisorStandIn(Node):
    """The core Supervisor behind the node graph's topics (as adaptation_supervisor)."""

    def __init__(self, config: Any, context: Context) -> None:
        super().__init__('supervisor_stand_in', context=context)
        self.supervisor = Supervisor(config)
        self.rate = config.sample_rate_hz
        self.x_p: list[float] = []
        self.x_a: list[float] = []
        self.decisions: list[Any] = []
        self.status = self.create_publisher(AdaptationStatus, ADAPTATION_STATUS, STATUS_QOS)
        self.status.publish(start_status(self.supervisor.next_event_sample, State.PASSIVE,
                                         'supervisor started', AdaptationStatus))
        self.create_subscription(DisplacementSample, DISPLACEMENTS, self.on_sample, SAMPLE_QOS)

    def on_sample(self, msg: DisplacementSample) -> None:
        assert msg.sample == len(self.x_p)
        self.x_p.append(msg.x_p)
        self.x_a.append(msg.x_a)
        k = msg.sample
        if k == self.supervisor.next_event_sample:
            start = max(0, k + 1 - self.supervisor.history_length)
            decision = self.supervisor.on_event(k, self.x_p[start:], self.x_a[start:])
            self.decisions.append(decision)
            self.status.publish(decision_to_status(decision, self.rate, AdaptationStatus))


def _spin_until(executor: Any, done: Any, process: subprocess.Popen[str]) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
        if process.poll() is not None and not done():
            # let late messages in, then stop
            end = time.monotonic() + 1.0
            while not done() and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.01)
            break


def test_lockstep_drives_the_supervisor_to_the_recorded_decisions(recorded) -> None:  # noqa: ANN001
    path, scenario, record = recorded
    context = Context()
    rclpy.init(context=context)
    node = None
    process = player(path, 'wait_for_node:=supervisor_stand_in')
    try:
        node = SupervisorStandIn(scenario.supervisor, context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        _spin_until(executor, lambda: len(node.x_p) == record.time.size, process)
        out, err = process.communicate(timeout=TIMEOUT_S)
        assert process.returncode == 0, err
        assert len(node.x_p) == record.time.size
        np.testing.assert_array_equal(node.x_p, record.x_p)
        assert len(node.decisions) == len(record.decisions)
        for got, want in zip(node.decisions, record.decisions, strict=True):
            assert differing_fields(got, want) == []
        assert f'{len(record.decisions)} supervisor events waited for' in out + err
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_timed_mode_keeps_the_recorded_timing(recorded) -> None:  # noqa: ANN001
    path, _, record = recorded
    context = Context()
    rclpy.init(context=context)
    node = None
    rate = 10.0  # 4 s of data in 0.4 s
    process = player(path, 'mode:=timed', f'rate:={rate}', 'wait_for_node:=timed_listener')
    try:
        node = Node('timed_listener', context=context)
        arrivals: list[tuple[int, float]] = []
        clocks: list[int] = []
        node.create_subscription(
            DisplacementSample, DISPLACEMENTS,
            lambda msg: arrivals.append((msg.sample, time.monotonic())), SAMPLE_QOS)
        node.create_subscription(Clock, CLOCK, lambda msg: clocks.append(msg.clock.nanosec),
                                 CLOCK_QOS)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        _spin_until(executor, lambda: len(arrivals) == record.time.size, process)
        process.communicate(timeout=TIMEOUT_S)
        assert process.returncode == 0
        assert [s for s, _ in arrivals] == list(range(record.time.size))
        # Never faster than the recorded timing allows: each sample no earlier than its
        # recorded time (scaled by the rate) after the first. How much later it comes
        # depends on the machine's load (seen: 0.25 s over 0.4 s at load 5-7), which is
        # not the player's guarantee and is not asserted.
        first = arrivals[0][1]
        early = [(k, first + (record.time[k] - record.time[0]) / rate - t)
                 for k, t in arrivals if t < first + (record.time[k] - record.time[0]) / rate
                 - 0.01]
        assert not early, early[:5]
        assert clocks  # /clock is best effort: some, not necessarily all, arrive
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_unplayable_bags_are_named_errors(tmp_path: Path) -> None:
    clock_only = tmp_path / 'clock_only'
    BagWriter(clock_only, [BAG_TOPICS['/clock']]).close()
    cases = [(tmp_path / 'none', 'no such bag'),
             (clock_only, 'no topic displacements (dr_interfaces/msg/DisplacementSample)')]
    (tmp_path / 'half').mkdir()
    cases.append((tmp_path / 'half', 'no metadata.yaml'))
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    with Writer(tmp_path / 'strings', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection('/displacements', 'std_msgs/msg/String',
                                           typestore=store)
        writer.write(connection, 1, store.serialize_cdr(
            store.types['std_msgs/msg/String'](data='x'), 'std_msgs/msg/String'))
    cases.append((tmp_path / 'strings', 'has type std_msgs/msg/String, expected '
                  'dr_interfaces/msg/DisplacementSample'))
    for path, expected in cases:
        result = subprocess.run(
            [sys.executable, '-m', 'dr_plant_sim.bag_player_node', '--ros-args',
             '-p', f'bag_path:={path}'], capture_output=True, text=True, timeout=TIMEOUT_S)
        assert result.returncode == 2
        assert expected in result.stderr


@pytest.mark.integration
def test_lockstep_drives_the_supervisor_node_to_the_recorded_decisions(recorded) -> None:  # noqa: ANN001
    """The real adaptation_supervisor, with a stand-in for the controller's parameters."""
    pytest.importorskip('dr_adaptation.supervisor_node')
    path, scenario, record = recorded
    context = Context()
    rclpy.init(context=context)
    nodes: list[Node] = []
    supervisor = process = None
    try:
        # The controller's parameter service, which the supervisor sets each pair with;
        # up before the supervisor, so that its first request finds the service.
        controller = Node('dr_controller', context=context,
                          allow_undeclared_parameters=True)
        listener = Node('status_listener', context=context)
        nodes += [controller, listener]
        statuses: list[Any] = []
        listener.create_subscription(AdaptationStatus, ADAPTATION_STATUS, statuses.append,
                                     STATUS_QOS)
        executor = SingleThreadedExecutor(context=context)
        for node in nodes:
            executor.add_node(node)
        supervisor = subprocess.Popen(
            [sys.executable, '-m', 'dr_adaptation.supervisor_node', '--ros-args',
             '--params-file', str(path / 'scenario.yaml')],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _spin_until(executor, lambda: bool(statuses), supervisor)  # its START status
        assert statuses and int(statuses[0].event) == 3
        end = time.monotonic() + 1.0  # discovery of the service by its client
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        process = player(path, 'wait_for_node:=adaptation_supervisor')
        decisions: list[Any] = []

        def done() -> bool:
            decisions[:] = [d for d in (status_to_decision(s, scenario.plant.sample_rate_hz)
                                        for s in statuses) if d is not None]
            return len(decisions) >= len(record.decisions)

        _spin_until(executor, done, process)
        assert process.wait(timeout=TIMEOUT_S) == 0
        assert len(decisions) == len(record.decisions)
        for got, want in zip(decisions, record.decisions, strict=True):
            assert differing_fields(got, want) == [], (got, want)
        assert not math.isnan(decisions[-1].rms_x_p)
    finally:
        for proc in (process, supervisor):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.communicate()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
