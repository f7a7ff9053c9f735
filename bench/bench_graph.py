"""Benchmark of the node graph against the raw rclpy lockstep round trip, in one run.

Prints:
1. the raw rclpy lockstep round-trip rate: two tiny nodes in two processes, A publishes
   a DisplacementSample, B answers with an ActuationCommand, A waits for it before the
   next one (EventsExecutor, raw bytes: the best combination measured here);
2. the default experiment (config/paper_sim.yaml, 50 s at 1 kHz) through the three
   nodes as separate processes and in one process: samples per second of wall time
   and the real-time factor;
3. the ratios against the targets: graph >= 70 % of the raw rate, >= 4x real time as
   processes, >= 20x in one process.

Run: .venv/bin/python bench/bench_graph.py [--round-trips N] [--repeat R]
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _peer() -> None:
    """Process B: answer every sample with a command for the same sample."""
    import rclpy
    from dr_common.ros.node_runtime import make_executor
    from dr_common.ros.topics import SAMPLE_QOS
    from dr_common.wire import decode_displacement, encode_actuation
    from rclpy.executors import ExternalShutdownException

    from dr_interfaces.msg import ActuationCommand, DisplacementSample

    rclpy.init()
    node = rclpy.create_node('bench_peer')
    publisher = node.create_publisher(ActuationCommand, 'bench_answer', SAMPLE_QOS)

    def answer(data: bytes) -> None:
        fields = decode_displacement(data)
        publisher.publish(encode_actuation(fields.sec, fields.nanosec, fields.sample, 0.0,
                                           0.0, 0.0, False, True))

    node.create_subscription(DisplacementSample, 'bench_sample', answer, SAMPLE_QOS, raw=True)
    executor = make_executor('events')
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.5)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def raw_round_trips(count: int) -> tuple[float, float]:
    """Round trips per second and the p99 round trip [s], A in this process."""
    import rclpy
    from dr_common.ros.node_runtime import make_executor
    from dr_common.ros.topics import SAMPLE_QOS
    from dr_common.wire import decode_actuation, encode_displacement
    from rclpy.task import Future

    from dr_interfaces.msg import ActuationCommand, DisplacementSample

    peer = subprocess.Popen([sys.executable, __file__, '--peer'])
    context = rclpy.context.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_driver', context=context)
    publisher = node.create_publisher(DisplacementSample, 'bench_sample', SAMPLE_QOS)
    times: list[float] = []
    state = {'k': 0, 'sent': 0.0}
    done = Future()

    def send() -> None:
        state['sent'] = time.perf_counter()
        publisher.publish(encode_displacement(0, 0, state['k'], 1e-4, 2e-3, 0.0))

    def answered(data: bytes) -> None:
        if decode_actuation(data).sample != state['k']:
            return
        times.append(time.perf_counter() - state['sent'])
        state['k'] += 1
        if state['k'] == count:
            done.set_result(True)
        else:
            send()

    node.create_subscription(ActuationCommand, 'bench_answer', answered, SAMPLE_QOS, raw=True)
    executor = make_executor('events', context)
    executor.add_node(node)
    try:
        while publisher.get_subscription_count() < 1 or node.count_publishers(
                'bench_answer') < 1:
            executor.spin_once(timeout_sec=0.05)
        time.sleep(0.5)  # let the peer's subscription settle
        executor.spin_once(timeout_sec=0.05)
        start = time.perf_counter()
        send()
        while not done.done():
            executor.spin_until_future_complete(done, timeout_sec=1.0)
        elapsed = time.perf_counter() - start
    finally:
        peer.terminate()
        peer.wait(timeout=10)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    times.sort()
    return count / elapsed, times[int(0.99 * (len(times) - 1))]


def experiment_rate(in_process: bool) -> tuple[float, float]:
    """(samples/s, real-time factor) of the default experiment through the graph."""
    from dr_adaptation.experiment import run_experiment
    from dr_adaptation.scenario import load_scenario

    scenario = load_scenario(ROOT / 'config' / 'paper_sim.yaml')
    with tempfile.TemporaryDirectory() as out:
        result = run_experiment(scenario, Path(out), in_process=in_process)
    samples = result.record.time.size
    return samples / result.wall_time, result.record.time[-1] / result.wall_time


def main() -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--round-trips', type=int, default=5000)
    parser.add_argument('--repeat', type=int, default=2)
    parser.add_argument('--peer', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.peer:
        _peer()
        return
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(1, 101)))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    import numpy

    print(f'machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}, '
          f'numpy {numpy.__version__}, load average {os.getloadavg()[0]:.2f}')
    raw = max(raw_round_trips(args.round_trips) for _ in range(args.repeat))
    print(f'raw rclpy lockstep round trip, 2 processes, EventsExecutor, raw bytes: '
          f'{raw[0]:,.0f} round trips/s (p99 {raw[1] * 1e6:.0f} us)')
    processes = max(experiment_rate(False) for _ in range(args.repeat))
    in_process = max(experiment_rate(True) for _ in range(args.repeat))
    print(f'default experiment, 3 node processes + monitor: {processes[0]:,.0f} samples/s '
          f'= {processes[1]:.1f}x real time')
    print(f'default experiment, all nodes in one process:   {in_process[0]:,.0f} samples/s '
          f'= {in_process[1]:.1f}x real time')
    ratio = processes[0] / raw[0]
    print(f'graph / raw round-trip rate: {100 * ratio:.0f} % (target >= 70 %)')
    print(f'processes: {processes[1]:.1f}x real time (target >= 4x); '
          f'in-process: {in_process[1]:.1f}x (target >= 20x)')


if __name__ == '__main__':
    main()
