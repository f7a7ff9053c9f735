"""The recorder node, launch-free: a test publisher and the recorder in subprocesses.

The publisher (bag_publisher.py beside this file) publishes an offline run on the
experiment's topics; the recorder writes the bag; the bag is read back with rosbags
(in a subprocess without dr_interfaces for the round trip). Kill tests: SIGINT closes
the bag cleanly; after SIGKILL the bag holds everything up to the last flush, at most
``flush_period`` of data behind what was published.
"""

from __future__ import annotations

import importlib.util
import os
import queue
import signal
import subprocess
import sys
import textwrap
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from dr_adaptation.bag import contiguous_samples, read_run  # noqa: E402
from dr_adaptation.replay import differing_fields  # noqa: E402
from dr_adaptation.runner import run_scenario  # noqa: E402
from rclpy.context import Context  # noqa: E402

from dr_adaptation import bag  # noqa: E402

pytestmark = pytest.mark.ros

HERE = Path(__file__).resolve().parent
PUBLISHER = HERE / 'bag_publisher.py'
SCENARIO = HERE.parents[1] / 'config' / 'paper_sim.yaml'
# Discovery and start-up take about a second here; 30 s leaves room for a loaded 2-core
# CI machine without letting a broken middleware hang the suite.
TIMEOUT_S = 30.0


def _load(name: str):  # noqa: ANN202
    spec = importlib.util.spec_from_file_location(name, HERE / f'{name}.py')
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


publisher_module = _load('bag_publisher')


class Process:
    """A subprocess whose stdout lines are collected by a thread (readable with timeouts)."""

    def __init__(self, args: list[str]) -> None:
        self.popen = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True, bufsize=1)
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        self.stderr = ''
        self.name = ''
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.put(line.rstrip('\n'))

    def wait_for(self, prefix: str, timeout: float = TIMEOUT_S) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.05)
            except queue.Empty:
                if self.popen.poll() is not None and self.lines.empty():
                    break
                continue
            self.seen.append(line)
            if line.startswith(prefix):
                return line
        self.stop()
        msg = f'no line {prefix!r} from {self.popen.args}; got {self.seen[-5:]}, {self.stderr}'
        raise AssertionError(msg)

    def finish(self, timeout: float = TIMEOUT_S) -> int:
        code = self.popen.wait(timeout=timeout)
        assert self.popen.stderr is not None
        self.stderr = self.popen.stderr.read()
        while not self.lines.empty():
            self.seen.append(self.lines.get())
        return code

    def stop(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
        self.finish()


def start_recorder(path: Path, *parameters: str) -> Process:
    # A unique node name: the publisher waits for this one (a recorder killed by an
    # earlier test stays in the graph until its DDS lease runs out).
    name = f'recorder_{uuid.uuid4().hex[:8]}'
    args = [sys.executable, '-m', 'dr_adaptation.recorder_node', '--ros-args',
            '-r', f'__node:={name}', '-p', f'bag_path:={path}',
            '-p', f'scenario_file:={SCENARIO}']
    for item in parameters:
        args += ['-p', item]
    process = Process(args)
    process.name = name
    process.wait_for('recorder: ready')
    return process


def start_publisher(duration: float, rate: float = 0.0, *,
                    recorder: Process | None = None) -> Process:
    args = [sys.executable, str(PUBLISHER), '--duration', str(duration), '--rate', str(rate)]
    if recorder is not None:
        args += ['--wait-for', recorder.name]
    return Process(args)


@pytest.fixture
def processes() -> Iterator[list[Process]]:
    started: list[Process] = []
    try:
        yield started
    finally:
        for process in started:
            process.stop()


# ----------------------------------------------------------------------------- round trip
def test_round_trip_every_message_and_value(tmp_path: Path, processes) -> None:  # noqa: ANN001
    path = tmp_path / 'bag'
    recorder = start_recorder(path)
    processes.append(recorder)
    # Unthrottled: bursts of thousands of messages.
    publisher = start_publisher(4.0, recorder=recorder)
    processes.append(publisher)
    publisher.wait_for('done')  # every message acknowledged by the recorder's readers
    recorder.popen.send_signal(signal.SIGINT)  # it writes what was delivered, then closes
    assert recorder.finish() == 0, recorder.stderr
    log = recorder.stderr + '\n'.join(recorder.seen)
    assert 'samples 0..3999: no gaps' in log, log
    record = run_scenario(publisher_module.scenario(4.0))
    n = record.time.size
    run = read_run(path)
    assert run.counts['/displacements'] == n and run.counts['/actuation'] == n
    assert run.counts['/adaptation_status'] == 1 + len(record.decisions)
    assert contiguous_samples(run) == n
    np.testing.assert_array_equal(run.x_p, record.x_p)
    np.testing.assert_array_equal(run.x_a, record.x_a)
    np.testing.assert_array_equal(run.commands['u'], record.u)
    assert all(differing_fields(a, b) == [] for a, b in zip(run.decisions, record.decisions,
                                                             strict=True))
    assert (path / 'scenario.yaml').read_text() == SCENARIO.read_text()
    assert sorted(p.name for p in path.glob('*.mcap')) == ['bag.mcap']  # merged on close
    # Read back by rosbags alone, from the definitions stored in the bag.
    code = textwrap.dedent(f"""
        import sys
        sys.modules['dr_interfaces'] = None
        from pathlib import Path
        from rosbags.highlevel import AnyReader
        with AnyReader([Path({str(path)!r})]) as reader:
            counts = {{t: i.msgcount for t, i in reader.topics.items()}}
            conns = [c for c in reader.connections if c.topic == '/displacements']
            xs = [reader.deserialize(d, c.msgtype).x_a for c, _, d in reader.messages(conns)]
        print(counts['/displacements'], counts['/actuation'], len(xs), repr(xs[-1]))
    """)
    env = {k: v for k, v in os.environ.items() if k not in ('AMENT_PREFIX_PATH', 'PYTHONPATH')}
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True, env=env).stdout.split()
    assert out[:3] == [str(n)] * 3 and float(out[3]) == record.x_a[-1]


def test_a_recorder_told_the_run_length_closes_when_it_has_the_whole_run(
        tmp_path: Path, processes) -> None:  # noqa: ANN001
    """expected_samples: no SIGINT needed; it exits by itself, with every sample in."""
    path = tmp_path / 'bag'
    recorder = start_recorder(path, 'expected_samples:=3000', 'quiet_after:=0.3')
    processes.append(recorder)
    publisher = start_publisher(3.0, recorder=recorder)  # unthrottled bursts
    processes.append(publisher)
    assert recorder.finish() == 0, recorder.stderr  # by itself
    log = recorder.stderr + '\n'.join(recorder.seen)
    assert 'every sample and command of the run (3000) recorded' in log, log
    run = read_run(path)
    assert run.counts['/displacements'] == run.counts['/actuation'] == 3000
    assert contiguous_samples(run) == 3000


def test_type_hashes_and_qos_are_what_rclpy_reports() -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from dr_common import topics
    from dr_common.ros.topics import profile
    from rcl_interfaces.msg import ParameterEvent
    from rclpy.node import Node
    from rclpy.qos import qos_profile_parameter_events
    from rosgraph_msgs.msg import Clock

    from dr_interfaces.msg import ActuationCommand, AdaptationStatus, DisplacementSample

    classes = {topics.DISPLACEMENT_TYPE: DisplacementSample,
               topics.ACTUATION_TYPE: ActuationCommand, topics.STATUS_TYPE: AdaptationStatus,
               topics.CLOCK_TYPE: Clock, topics.PARAMETER_EVENT_TYPE: ParameterEvent,
               topics.DIAGNOSTICS_TYPE: DiagnosticArray}
    # The table's parameter-event QoS is the one rclpy publishes /parameter_events with.
    assert profile(topics.PARAMETER_EVENTS_QOS) == qos_profile_parameter_events
    context = Context()
    rclpy.init(context=context)
    node = None
    try:
        node = Node('hash_probe', context=context)
        for graph, topic in topics.TOPICS.items():
            # Probe names of our own: the node's real /parameter_events is there already.
            name = f'/hash_probe_{graph.strip("/")}'
            node.create_publisher(classes[topic.msgtype], name, profile(topic.qos))
            (info,) = node.get_publishers_info_by_topic(name)
            assert info.topic_type == topic.msgtype
            assert str(info.topic_type_hash) == bag.type_hash(topic.msgtype)
            # The offered QoS rmw reports is the one the bag stores for the topic (the
            # graph carries no history and depth: those are the publisher's profile's).
            offered, stored = info.qos_profile, bag.TOPICS[graph].qos
            published = profile(topic.qos)
            assert published.history.name == stored.history.name, graph
            assert published.depth == stored.depth, graph
            assert offered.reliability.name == stored.reliability.name, graph
            assert offered.durability.name == stored.durability.name, graph
            assert offered.liveliness.name == stored.liveliness.name, graph
            for duration in ('deadline', 'lifespan', 'liveliness_lease_duration'):
                kept = getattr(stored, duration)
                assert getattr(offered, duration).nanoseconds == (
                    kept.sec * 1_000_000_000 + kept.nsec), (graph, duration)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


# ----------------------------------------------------------------------------- signals
def newest_received(recorder: Process, at_least: int) -> int:
    """Return the newest count of samples the recorder reports received (>= at_least)."""
    received = 0
    while received < at_least:  # the recorder's own reports of what it has received
        received = int(recorder.wait_for('recorder: received up to sample').split()[-1]) + 1
    while not recorder.lines.empty():  # and the newest one already printed
        line = recorder.lines.get()
        recorder.seen.append(line)
        if line.startswith('recorder: received up to sample'):
            received = int(line.split()[-1]) + 1
    return received


def test_sigint_keeps_every_sample_the_recorder_had_received(tmp_path: Path,
                                                             processes) -> None:  # noqa: ANN001
    """Keep, on a clean stop (SIGINT), the open split too.

    The bag, one whole-run file, holds samples 0..N-1 without a gap, N at least what
    the recorder reported received before the signal (what was still in flight to it
    is not counted either way).
    """
    path = tmp_path / 'bag'
    recorder = start_recorder(path, 'flush_period:=0.5', 'progress_period:=0.02')
    processes.append(recorder)
    publisher = start_publisher(4.0, rate=2000.0, recorder=recorder)
    processes.append(publisher)
    newest_received(recorder, 1500)
    publisher.stop()  # the run ends...
    received = newest_received(recorder, 1)
    recorder.popen.send_signal(signal.SIGINT)  # ...then the recorder is stopped
    assert recorder.finish() == 0, recorder.stderr
    assert 'closed:' in recorder.stderr + '\n'.join(recorder.seen)
    run = read_run(path)
    assert sorted(p.name for p in path.glob('*.mcap')) == ['bag.mcap']
    count = contiguous_samples(run)
    assert count == run.sample.size  # from 0, no gap
    assert count >= received, (count, received)


@pytest.mark.parametrize('storage', [
    'mcap', pytest.param('sqlite3', marks=pytest.mark.integration)])
def test_sigkill_loses_at_most_the_open_split(tmp_path: Path, processes, storage: str) -> None:  # noqa: ANN001
    """The bag keeps all the recorder had received but the open split (by design).

    A split closes after flush_period of data (500 samples at 1 kHz) at the latest, so
    the bag holds every sample the recorder had received, less at most 500, whatever
    the load; what was still in flight to it is not the recorder's to lose (reported).
    """
    path = tmp_path / 'bag'
    flush_period = 0.5
    recorder = start_recorder(path, f'flush_period:={flush_period}', f'storage:={storage}',
                              'progress_period:=0.02')
    processes.append(recorder)
    rate = 2000.0  # samples of wall time per second; the data are 1 kHz
    publisher = start_publisher(4.0, rate=rate, recorder=recorder)
    processes.append(publisher)
    received = newest_received(recorder, 1500)  # the newest report before the kill
    recorder.popen.send_signal(signal.SIGKILL)
    recorder.finish()
    run = read_run(path)
    count = contiguous_samples(run)
    assert count == run.sample.size
    print(f'SIGKILL ({storage}, flush_period {flush_period} s): at least {received} samples '
          f'received before the kill, {count} in the bag')
    assert count >= received - round(flush_period * 1000), (count, received)
    assert count > 0 and run.counts['/adaptation_status'] >= 1


# ----------------------------------------------------------------------------- bad targets
@pytest.mark.parametrize(('parameters', 'expected'), [
    (['bag_path:={file}/bag'], 'cannot create the bag'),
    (['bag_path:={dir}/bag', 'min_free_mb:=1e15'], 'MiB free'),
    (['bag_path:={dir}/bag', 'storage:=rosbag1'], 'storage must be'),
    (['bag_path:={dir}/bag', 'scenario_file:={dir}/none.yaml'], 'cannot read it'),
])
def test_bad_target_is_an_error_at_start(tmp_path: Path, parameters: list[str],
                                         expected: str) -> None:
    (tmp_path / 'file').write_text('')
    args = [sys.executable, '-m', 'dr_adaptation.recorder_node', '--ros-args']
    for item in parameters:
        args += ['-p', item.format(file=tmp_path / 'file', dir=tmp_path)]
    result = subprocess.run(args, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert result.returncode == 2
    assert expected in result.stderr
