"""The ROS-free core: it imports, and every offline tool runs, with ROS unimportable.

The core is every module under src/ that ruff's banned-api rule (TID251, pyproject.toml)
checks, i.e. all but the rclpy adapters its per-file-ignores list; so the lint rule and
this test name the same set. Each subprocess here starts with a ``sitecustomize`` on
``PYTHONPATH`` that puts a meta-path finder in front of every other: importing rclpy, a
generated message package or :mod:`dr_common.ros` raises ImportError there, as on a
machine without ROS. The tools run end to end on small inputs (a 16 s scenario, a bag
of it written by :func:`dr_adaptation.bag.write_run_record`, a two-case study).
"""

from __future__ import annotations

import csv
import fnmatch
import json
import os
import shutil
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'

#: Top-level packages a machine without ROS lacks (and the rclpy side of dr_common).
BLOCKED = ('rclpy', 'rcl_interfaces', 'rosgraph_msgs', 'std_msgs', 'std_srvs',
           'builtin_interfaces', 'diagnostic_msgs', 'dr_interfaces', 'rosidl_runtime_py',
           'rpyutils', 'rmw_implementation')

SITECUSTOMIZE = f'''
import importlib.abc
import sys

BLOCKED = {BLOCKED!r}


class NoRos(importlib.abc.MetaPathFinder):
    """Refuse ROS the way a machine without it does: ImportError."""

    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in BLOCKED or name == 'dr_common.ros' or name.startswith(
                'dr_common.ros.'):
            raise ModuleNotFoundError(f'No module named {{name!r}} (ROS blocked by the test)',
                                      name=name)
        return None


sys.meta_path.insert(0, NoRos())
'''


def tool(name: str) -> str:
    """Return the path of the console script ``name``.

    Beside this interpreter (the venv), on PATH, or where colcon installs it
    (``<prefix>/lib/dr_adaptation`` of an ament prefix).
    """
    candidates = [Path(sys.executable).parent / name]
    found = shutil.which(name)
    if found:
        candidates.append(Path(found))
    candidates += [Path(prefix) / 'lib' / 'dr_adaptation' / name
                   for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
                   if prefix]
    for candidate in candidates:
        if candidate.is_file():
            return str(candidate)
    pytest.fail(f'{name} not found: run bash scripts/setup.sh (or source a colcon install)')


def exempt_patterns() -> list[str]:
    """Return the files of src/ that pyproject.toml exempts from TID251 (the adapters)."""
    lint = tomllib.loads((ROOT / 'pyproject.toml').read_text())['tool']['ruff']['lint']
    assert 'TID251' in lint['select']
    return [pattern for pattern, codes in lint['per-file-ignores'].items()
            if 'TID251' in codes and pattern.startswith('src/')]


def core_modules() -> list[str]:
    """Return the module of every core file under src/ (not an adapter, not setup.py)."""
    patterns = exempt_patterns()
    names = []
    for path in sorted(ROOT.glob('src/**/*.py')):
        relative = path.relative_to(ROOT).as_posix()
        if path.name == 'setup.py' or any(fnmatch.fnmatch(relative, p) for p in patterns):
            continue
        parts = path.relative_to(ROOT).parts
        # src/<pkg>/<pkg>/... or src/dr_interfaces/python/dr_common/...
        start = 3 if parts[2] == 'python' else 2
        module = list(parts[start:])
        module[-1] = module[-1].removesuffix('.py')
        if module[-1] == '__init__':
            module.pop()
        names.append('.'.join(module))
    return names


@pytest.fixture(scope='module')
def no_ros_env(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    site = tmp_path_factory.mktemp('no_ros')
    (site / 'sitecustomize.py').write_text(SITECUSTOMIZE, encoding='utf-8')
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(site), *filter(None, [env.get('PYTHONPATH')])])
    env['MPLBACKEND'] = 'Agg'
    return env


def run(command: list[str], env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess:
    result = subprocess.run(command, env=env, cwd=cwd, capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, f'{command}: exit {result.returncode}\n{result.stderr}'
    return result


def test_the_blocker_refuses_rclpy_and_the_messages(no_ros_env: dict[str, str],
                                                    tmp_path: Path) -> None:
    for name in ('rclpy', 'rclpy.qos', 'dr_interfaces.msg', 'dr_common.ros.topics'):
        result = subprocess.run([sys.executable, '-c', f'import {name}'], env=no_ros_env,
                                capture_output=True, text=True, cwd=tmp_path)
        assert result.returncode == 1 and 'ROS blocked by the test' in result.stderr, name


def test_the_core_is_what_the_lint_rule_checks_and_includes_the_tools() -> None:
    modules = core_modules()
    for name in ('dr_common.topics', 'dr_common.wire', 'dr_adaptation.bag',
                 'dr_adaptation.messages', 'dr_adaptation.cli.replay',
                 'dr_adaptation.cli.report', 'dr_adaptation.cli.export',
                 'dr_adaptation.cli.simulate', 'dr_adaptation.cli.design',
                 'dr_adaptation.cli.study', 'dr_plant_sim.sampled', 'dr_controller.delay_law',
                 'dr_adaptation.recording.errors', 'dr_adaptation.recording.typestore',
                 'dr_adaptation.recording.provenance', 'dr_adaptation.recording.writer',
                 'dr_adaptation.recording.records', 'dr_adaptation.recording.reader',
                 'dr_controller.feedback_law', 'dr_controller.delay_buffer',
                 'dr_controller.batch_law', 'dr_controller.feedback_controller',
                 'dr_controller.command_sequencer', 'dr_plant_sim.command_accounting',
                 'dr_adaptation.tracking'):
        assert name in modules
    for name in ('dr_common.ros.topics', 'dr_controller.controller_node',
                 'dr_adaptation.monitor', 'dr_adaptation.experiment'):
        assert name not in modules


def test_every_core_module_imports_without_ros(no_ros_env: dict[str, str],
                                               tmp_path: Path) -> None:
    code = ('import importlib, sys\n'
            f'for name in {core_modules()!r}:\n'
            '    importlib.import_module(name)\n'
            "print(sorted(n for n in sys.modules if n.split('.')[0] in "
            f"{BLOCKED!r}))\n")
    result = run([sys.executable, '-c', code], no_ros_env, tmp_path)
    assert result.stdout.strip() == '[]'


def test_every_offline_tool_runs_end_to_end_without_ros(no_ros_env: dict[str, str],
                                                        tmp_path: Path) -> None:
    env, short = no_ros_env, ['--set', 'plant_sim.duration=16.0']
    scenario = str(CONFIG / 'paper_sim.yaml')

    # dr-design: the pairs and roots of the default scenario.
    design = json.loads(run([tool('dr-design'), scenario, '--json'], env,
                            tmp_path).stdout)
    assert design['desired']['gain'] == pytest.approx(273.80, rel=5e-5)  # eq. (8)

    # dr-simulate: 16 s (the nominal DR from 5 s, the first correction at 15 s), figures.
    run([tool('dr-simulate'), scenario, *short, '--out', str(tmp_path / 'sim')], env,
        tmp_path)
    summary = json.loads((tmp_path / 'sim' / 'summary.json').read_text())
    assert summary['rms']['passive'] > summary['rms']['nominal_dr'] > 0
    assert list((tmp_path / 'sim').glob('*.png'))

    # A bag of the same run, written by the bag writer in a ROS-free process.
    bag = tmp_path / 'bag'
    write = textwrap.dedent(f"""
        from dr_adaptation.bag import write_run_record
        from dr_adaptation.runner import run_scenario
        from dr_adaptation.scenario import load_scenario
        scenario = load_scenario({scenario!r}, ['plant_sim.duration=16.0'])
        write_run_record({str(bag)!r}, run_scenario(scenario), scenario)
    """)
    run([sys.executable, '-c', write], env, tmp_path)
    assert (bag / 'metadata.yaml').is_file()

    # dr-replay: the supervisor again on the bag's samples, with a changed parameter.
    replay = run([tool('dr-replay'), str(bag), '--out', str(tmp_path / 'replay'),
                  '--set', 'adaptation_supervisor.correction.strategy=single_step'], env,
                 tmp_path)
    assert replay.stdout.strip()
    assert any((tmp_path / 'replay').iterdir())

    # dr-report: figures and the summary table of the bag.
    run([tool('dr-report'), str(bag), '--out', str(tmp_path / 'report')], env,
        tmp_path)
    assert list((tmp_path / 'report').glob('*.png'))

    # dr-export: one CSV per topic, a row per sample.
    run([tool('dr-export'), str(bag), '--out', str(tmp_path / 'export')], env,
        tmp_path)
    tables = {p.name: p for p in (tmp_path / 'export').glob('*.csv')}
    assert tables, 'no CSV written'
    samples = next(p for name, p in tables.items() if 'displacements' in name)
    with samples.open(newline='', encoding='utf-8') as stream:
        assert sum(1 for _ in csv.reader(stream)) == 16_000 + 1  # header + 16 s at 1 kHz

    # dr-study: two cases, in this process (no workers), short schedule.
    study = yaml.safe_load((CONFIG / 'study_robustness.yaml').read_text())
    study.update({'base_scenario': scenario, 'cases': 2, 'seed': 3, 'chunk_size': 2,
                  'schedule': {'steps': 1, 'max_interval': 2.0, 'settle_margin': 0.5,
                               'duration_bin': 5.0, 'final_windows': 1}})
    study_file = tmp_path / 'study.yaml'
    study_file.write_text(yaml.safe_dump(study), encoding='utf-8')
    run([tool('dr-study'), str(study_file), '--out', str(tmp_path / 'study'),
         '--workers', '0', '--no-progress'], env, tmp_path)
    assert json.loads((tmp_path / 'study' / 'study.json').read_text())['cases'] == 2


def test_the_parameter_reference_is_generated_and_current():
    """docs/parameters.md is what the models generate now, with a meaning for each."""
    from dr_adaptation.parameter_reference import SECTIONS, parameter_reference
    from dr_common.parameters import leaf_descriptions

    path = ROOT / 'docs' / 'parameters.md'
    assert path.read_text(encoding='utf-8') == parameter_reference(), (
        'docs/parameters.md is stale: .venv/bin/python -m dr_adaptation.parameter_reference '
        '> docs/parameters.md')
    for node, model, _ in SECTIONS:
        missing = [name for name, text in leaf_descriptions(model).items() if not text]
        assert not missing, f'{node}: no #: comment for {missing}'
