"""Benchmark: what a SIGKILLed supervisor costs the lockstep loop, in one run.

With and without the project's Fast DDS profile. A node that dies without leaving
stays matched until its DDS participant lease runs out; meanwhile every reliable
writer keeps serving its dead reader. This starts the
default scenario's three node processes (40 s of data), kills the supervisor once the
run is past sample 12,000, and prints the loop's rate (samples per second of wall time)
before the kill and in 1 s bins after it, twice: with Fast DDS's defaults (a profiles
file that sets nothing: the 20 s default lease, 5,000-sample reader limits) as the
baseline, and with the project's profile (src/dr_controller/dr_controller/
fastdds_profiles.xml: a 3 s lease). The controller's supervisor_timeout is 1 s.

Run: .venv/bin/python bench/bench_killed_node.py [--duration 40]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
EMPTY_PROFILES = ('<?xml version="1.0" encoding="UTF-8" ?>\n'
                  '<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">'
                  '<profiles/></dds>\n')
KILL_AT = 12_000


def one_run(profiles: Path, work: Path, duration: float) -> tuple[float, list[float], float]:
    """(rate before the kill, rates per second after it, seconds from kill to the end)."""
    import rclpy
    from dr_adaptation.experiment import experiment_document, free_domain, write_parameter_file
    from dr_adaptation.scenario import apply_overrides, load_scenario
    from dr_common.ros.topics import DISPLACEMENTS, OBSERVER_QOS
    from dr_common.wire import decode_displacement
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from dr_interfaces.msg import DisplacementSample

    scenario = load_scenario(ROOT / 'config' / 'paper_sim.yaml',
                             [f'plant_sim.duration={duration}'])
    document = apply_overrides(experiment_document(scenario, monitors=1),
                               ['dr_controller.supervisor_timeout=1.0'])
    params = write_parameter_file(document, work / 'params.yaml')
    domain = free_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               FASTRTPS_DEFAULT_PROFILES_FILE=str(profiles))
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    newest = [-1]
    processes: dict[str, subprocess.Popen[bytes]] = {}
    try:
        node = rclpy.create_node('killed_node_bench', context=context)
        node.create_subscription(
            DisplacementSample, DISPLACEMENTS,
            lambda data: newest.__setitem__(0, decode_displacement(data).sample),
            OBSERVER_QOS, raw=True)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        for name in ('dr_controller', 'adaptation_supervisor', 'plant_sim'):
            processes[name] = subprocess.Popen(
                [str(BIN / name), '--ros-args', '--params-file', str(params)], env=env,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

        def spin_until(done, timeout: float) -> None:  # noqa: ANN001
            deadline = time.monotonic() + timeout
            while not done() and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.02)

        spin_until(lambda: newest[0] >= 2000, 60.0)
        began, first = time.monotonic(), newest[0]
        spin_until(lambda: newest[0] >= KILL_AT, 60.0)
        before = (newest[0] - first) / (time.monotonic() - began)
        processes['adaptation_supervisor'].send_signal(signal.SIGKILL)
        killed = time.monotonic()
        marks = [(0.0, newest[0])]
        plant = processes['plant_sim']
        while plant.poll() is None and time.monotonic() - killed < 120.0:
            executor.spin_once(timeout_sec=0.02)
            marks.append((time.monotonic() - killed, newest[0]))
        ended = time.monotonic() - killed
        rates = []
        for second in range(int(ended)):
            inside = [k for t, k in marks if second <= t < second + 1]
            if len(inside) > 1:
                rates.append(float(inside[-1] - inside[0]))
        return before, rates, ended
    finally:
        for process in processes.values():
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
                try:
                    process.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    process.kill()
        rclpy.try_shutdown(context=context)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=40.0, help='[s] of data a run')
    args = parser.parse_args()
    from dr_common.ros.node_runtime import DDS_PROFILES

    work = Path(tempfile.mkdtemp(prefix='dr-killed-'))
    defaults = work / 'fastdds_defaults.xml'
    defaults.write_text(EMPTY_PROFILES, encoding='utf-8')
    for label, profiles in (('Fast DDS defaults (baseline)', defaults),
                            ('the project profile', DDS_PROFILES)):
        before, rates, ended = one_run(profiles, work, args.duration)
        shown = ' '.join(f'{rate:.0f}' for rate in rates)
        print(f'{label}: {before:.0f} samples/s before the kill; after it, per second: '
              f'{shown}; the plant finished {ended:.1f} s after the kill', flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
