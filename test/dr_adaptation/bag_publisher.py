"""Test peer of the bag tests: publishes an offline run on the experiment's topics.

Run as ``python bag_publisher.py [--duration S] [--rate N] [--subscribers N]``. It runs
a short scenario offline (:data:`OVERRIDES` on ``config/paper_sim.yaml``), waits until
``displacements`` has the given number of subscribers, then publishes for every sample
k, as the node graph would: ``/clock`` every 10 samples, the ``DisplacementSample``,
the ``ActuationCommand`` and the ``AdaptationStatus`` of each decision taken at k
(after a START status). ``--rate`` limits the samples per second of wall time (0: as
fast as the middleware takes them). It prints ``published K`` every 100 samples and
``done N`` at the end, once every subscriber has acknowledged everything.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import rclpy
from builtin_interfaces.msg import Time
from dr_adaptation.messages import decision_to_status, start_status
from dr_adaptation.runner import run_scenario
from dr_adaptation.scenario import load_scenario
from dr_adaptation.supervisor import State, Supervisor
from dr_common.ros.topics import (
    ACTUATION,
    ADAPTATION_STATUS,
    CLOCK,
    CLOCK_QOS,
    DISPLACEMENTS,
    SAMPLE_QOS,
    STATUS_QOS,
)
from dr_common.stamps import stamp_of_sample
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from dr_interfaces.msg import ActuationCommand, AdaptationStatus, DisplacementSample

CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'paper_sim.yaml'
#: A short run with a few corrections (the paper's scenario, compressed in time).
OVERRIDES = ('adaptation_supervisor.schedule.dr_on_time=1.0',
             'adaptation_supervisor.schedule.correction_start_time=2.0',
             'adaptation_supervisor.correction.interval=1.5',
             'adaptation_supervisor.thresholds.steady_state=0.3')


def scenario(duration: float):  # noqa: ANN201
    """Load the test scenario, ``duration`` seconds long."""
    return load_scenario(CONFIG, [*OVERRIDES, f'plant_sim.duration={duration}'])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration', type=float, default=4.0, help='simulated seconds')
    parser.add_argument('--rate', type=float, default=0.0, help='samples/s of wall time')
    parser.add_argument('--subscribers', type=int, default=1)
    parser.add_argument('--start-timeout', type=float, default=20.0)
    parser.add_argument('--wait-for', action='append', default=[], metavar='NODE',
                        help='also wait until this node subscribes to every topic (a '
                        'killed process stays in the subscription count for a while)')
    args = parser.parse_args()
    run = scenario(args.duration)
    record = run_scenario(run)
    fs = record.sample_rate_hz
    rclpy.init()
    node = Node('bag_publisher')
    samples = node.create_publisher(DisplacementSample, DISPLACEMENTS, SAMPLE_QOS)
    commands = node.create_publisher(ActuationCommand, ACTUATION, SAMPLE_QOS)
    status = node.create_publisher(AdaptationStatus, ADAPTATION_STATUS, STATUS_QOS)
    clock = node.create_publisher(Clock, CLOCK, CLOCK_QOS)
    try:
        deadline = time.monotonic() + args.start_timeout
        def subscribed() -> bool:
            for publisher in (samples, commands, status):
                if publisher.get_subscription_count() < args.subscribers:
                    return False
                names = {info.node_name for info in
                         node.get_subscriptions_info_by_topic(publisher.topic_name)}
                if not set(args.wait_for) <= names:
                    return False
            return True

        while not subscribed():
            if time.monotonic() > deadline:
                print('error: no subscribers', file=sys.stderr, flush=True)
                return 1
            time.sleep(0.01)
        time.sleep(0.2)  # the subscribers' side of discovery
        fresh = Supervisor(run.supervisor)
        status.publish(start_status(fresh.next_event_sample, State.PASSIVE,
                                    'supervisor started', AdaptationStatus,
                                    k_hat=fresh.k_hat, c_hat=fresh.c_hat,
                                    frequency_hz=fresh.frequency_hz))
        by_sample = {d.sample: d for d in record.decisions}
        started = time.monotonic()
        for k in range(record.time.size):
            if args.rate > 0:
                wait = started + k / args.rate - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            sec, nanosec = stamp_of_sample(k, fs)
            stamp = Time(sec=sec, nanosec=nanosec)
            if k % 10 == 0:
                clock.publish(Clock(clock=stamp))
            message = DisplacementSample(sample=k, x_p=float(record.x_p[k]),
                                         x_a=float(record.x_a[k]),
                                         excitation=float(record.excitation[k]))
            message.header.stamp = stamp
            samples.publish(message)
            command = ActuationCommand(sample=k, u=float(record.u[k]),
                                       gain=float(record.gain[k]),
                                       delay=float(record.delay[k]), enabled=True)
            command.header.stamp = stamp
            commands.publish(command)
            decision = by_sample.get(k)
            if decision is not None:
                status.publish(decision_to_status(decision, fs, AdaptationStatus))
            if k % 100 == 99:
                print(f'published {k + 1}', flush=True)
        for publisher in (samples, commands, status):
            acked = publisher.wait_for_all_acked(Duration(seconds=10.0))
            print(f'acked {publisher.topic_name} {acked}', flush=True)
        print(f'done {record.time.size}', flush=True)
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    raise SystemExit(main())
