"""What the main job's quicker start-up rests on (bench/bench_startup.py measures it).

* The free ROS domain is found from the bound UDP ports (no probe node): a domain with
  a live participant is never chosen.
* The supervisor node imports before the run whatever its decisions will use, so no
  decision pays an import (the lockstep controller waits for each one): checked by
  running the supervisor's decisions (the offline runner) after the preload and
  looking at what got imported meanwhile.
* The environment that spares each node process pydantic's plugin scan loads the same
  plugins (none).
* The default scenario's plant, controller and supervisor nodes are built without
  importing scipy (its ``scipy.linalg`` costs a process ~0.3 s of CPU).
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from dr_adaptation.experiment import (
    RTPS_DOMAIN_GAIN,
    RTPS_PORT_BASE,
    bound_udp_ports,
    domain_in_use,
    free_domain,
)

ROOT = Path(__file__).resolve().parents[2]


def test_domain_in_use_is_the_rtps_port_range_of_the_domain():
    first = RTPS_PORT_BASE + RTPS_DOMAIN_GAIN * 42  # 17900, as DDSI-RTPS maps domain 42
    assert first == 17900
    assert domain_in_use(42, {first}) and domain_in_use(42, {first + 249})
    assert not domain_in_use(42, {first - 1, first + 250})
    assert not domain_in_use(41, {first}) and domain_in_use(43, {first + 250})


def test_bound_udp_ports_sees_a_socket_of_this_process(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(('127.0.0.1', 0))
        port = sock.getsockname()[1]
        ports = bound_udp_ports()
        assert ports is not None and port in ports
    assert bound_udp_ports((tmp_path / 'none',)) is None  # unreadable: the probe decides


def test_free_domain_skips_every_domain_with_a_bound_rtps_port():
    # Hold one port of every domain but three: only those can be chosen.
    free = {7, 58, 77}
    held = []
    try:
        for domain in range(1, 102):
            if domain in free:
                continue
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            port = RTPS_PORT_BASE + RTPS_DOMAIN_GAIN * domain + 200  # no DDS port of ours
            try:
                sock.bind(('127.0.0.1', port))
            except OSError:
                sock.close()  # taken already: the domain is in use anyway
                continue
            held.append(sock)
        # (A domain whose port was bound already is in use by someone else: not chosen.)
        chosen = {free_domain(attempts=101) for _ in range(20)}
        assert chosen and chosen <= free
    finally:
        for sock in held:
            sock.close()


@pytest.mark.ros
def test_a_live_participant_makes_its_domain_taken():
    rclpy = pytest.importorskip('rclpy')
    domain = free_domain()
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = rclpy.create_node('participant_under_test', context=context)
        ports = bound_udp_ports()
        assert ports is not None and domain_in_use(domain, ports)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


PRELOAD_CHECK = textwrap.dedent("""
    import json, sys
    from dr_adaptation.runner import run_scenario
    from dr_adaptation.scenario import load_scenario
    from dr_adaptation.supervisor import import_decision_modules

    scenario = load_scenario(sys.argv[1], sys.argv[3:])
    preloaded = import_decision_modules(scenario.supervisor) if sys.argv[2] == 'yes' else []
    before = set(sys.modules)
    record = run_scenario(scenario)
    during = sorted(name for name in set(sys.modules) - before
                    if name.startswith(('scipy', 'dr_adaptation.spectrum')))
    print(json.dumps({'preloaded': preloaded, 'during': during,
                      'decisions': len(record.decisions)}))
""")


def _imports_during_decisions(preload: bool, *overrides: str) -> dict:
    result = subprocess.run(
        [sys.executable, '-c', PRELOAD_CHECK, str(ROOT / 'config' / 'paper_sim.yaml'),
         'yes' if preload else 'no', 'plant_sim.duration=16.0', *overrides],
        capture_output=True, text=True, timeout=300, check=False)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize(('overrides', 'needed'), [
    ((), 'dr_adaptation.spectrum'),  # the default: f^ given (the spectrum at the switch-on)
    (('adaptation_supervisor.nominal.frequency_hz=0.0',), 'scipy.optimize'),  # f^ detected
    (('adaptation_supervisor.tracking.mode=track',), 'scipy.optimize'),  # f^ tracked
], ids=['default', 'detected', 'tracked'])
def test_no_decision_imports_what_the_preload_did_not(overrides, needed):
    without = _imports_during_decisions(False, *overrides)
    # The check can fail: without the preload the decisions import it themselves.
    assert needed in without['during'], without
    preloaded = _imports_during_decisions(True, *overrides)
    assert preloaded['decisions'] == without['decisions'] > 2
    assert preloaded['during'] == [], preloaded


PLUGINS = ('from pydantic.plugin._loader import get_plugins; '
           'import dr_plant_sim.config; print(sorted(map(repr, get_plugins())))')


def test_the_quicker_start_environment_loads_the_same_pydantic_plugins():
    from dr_adaptation.experiment import quicker_start_environment

    assert quicker_start_environment({'PYDANTIC_DISABLE_PLUGINS': ''}) == {}  # the user's
    extra = quicker_start_environment({})
    assert set(extra) <= {'PYDANTIC_DISABLE_PLUGINS'}
    plugins = [subprocess.run([sys.executable, '-c', PLUGINS], env=env, capture_output=True,
                              text=True, check=True).stdout
               for env in (_without_plugin_setting(), {**_without_plugin_setting(), **extra})]
    assert plugins[0] == plugins[1]


def _without_plugin_setting() -> dict[str, str]:
    import os

    return {key: value for key, value in os.environ.items()
            if key != 'PYDANTIC_DISABLE_PLUGINS'}


NODE_CHECK = """
import sys
import rclpy
from dr_adaptation.supervisor_node import SupervisorNode

rclpy.init(args=['supervisor', '--ros-args', '--params-file', sys.argv[1], *sys.argv[2:]])
before = 'dr_adaptation.spectrum' in sys.modules, 'scipy.optimize' in sys.modules
node = SupervisorNode()
print(before, ('dr_adaptation.spectrum' in sys.modules, 'scipy.optimize' in sys.modules))
node.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.ros
@pytest.mark.parametrize(('arguments', 'optimize'), [
    ((), False), (('-p', 'nominal.frequency_hz:=0.0'), True)], ids=['default', 'detected'])
def test_the_supervisor_node_has_its_decisions_modules_once_constructed(arguments, optimize):
    pytest.importorskip('rclpy')
    result = subprocess.run(
        [sys.executable, '-c', NODE_CHECK, str(ROOT / 'config' / 'paper_sim.yaml'),
         *arguments], capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip().splitlines()[-1] == f'(False, False) (True, {optimize})'


SCIPY_CHECK = """
import importlib, sys
import rclpy

module, name = sys.argv[2].rsplit('.', 1)
factory = getattr(importlib.import_module(module), name)
rclpy.init(args=['node', '--ros-args', '--params-file', sys.argv[1]])
node = factory()
print(sorted(m for m in sys.modules if m == 'scipy' or m.startswith('scipy.')))
node.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.ros
@pytest.mark.parametrize('factory', [
    'dr_plant_sim.plant_sim_node.PlantSimNode',
    'dr_controller.controller_node.ControllerNode',
    'dr_adaptation.supervisor_node.SupervisorNode'])
def test_the_default_graphs_nodes_start_without_scipy(factory, tmp_path):
    # scipy.linalg's import is ~0.3 s of a node process's CPU at start (issue 11 item 8):
    # the plant's expm and the spectrum's balancing are numpy, and nothing else of the
    # default scenario's nodes needs scipy before the run (a tracked or detected f^
    # does: scipy.optimize, see test_no_decision_imports_what_the_preload_did_not).
    pytest.importorskip('rclpy')
    result = subprocess.run(
        [sys.executable, '-c', SCIPY_CHECK, str(ROOT / 'config' / 'paper_sim.yaml'), factory],
        capture_output=True, text=True, timeout=120, check=False, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip().splitlines()[-1] == '[]', result.stdout
