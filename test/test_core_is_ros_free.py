"""The numerical core imports with rclpy and the interfaces unavailable."""

from __future__ import annotations

import subprocess
import sys

CORE = [
    'dr_plant_sim.config', 'dr_plant_sim.plant', 'dr_plant_sim.discretize',
    'dr_plant_sim.sampled', 'dr_plant_sim.batch',
    'dr_controller.config', 'dr_common.parameters', 'dr_controller.delay_law',
    'dr_adaptation.config', 'dr_adaptation.tuning', 'dr_adaptation.spectrum',
    'dr_adaptation.frequency', 'dr_adaptation.correction', 'dr_adaptation.supervisor',
    'dr_adaptation.scenario', 'dr_adaptation.runner', 'dr_adaptation.summary',
    'dr_adaptation.plots', 'dr_adaptation.cli.simulate', 'dr_adaptation.cli.design',
    'dr_adaptation.streaming', 'dr_adaptation.study', 'dr_adaptation.study.config',
    'dr_adaptation.study.family', 'dr_adaptation.study.labels', 'dr_adaptation.study.outcome',
    'dr_adaptation.study.execute', 'dr_adaptation.study.outputs', 'dr_adaptation.study.figures',
    'dr_adaptation.cli.study', 'dr_adaptation.parameter_reference', 'dr_adaptation.verdict',
]

BLOCKED = ['rclpy', 'rcl_interfaces', 'dr_interfaces', 'std_msgs', 'builtin_interfaces']


def test_core_modules_import_without_ros():
    code = (
        'import sys\n'
        f'for name in {BLOCKED!r}:\n'
        '    sys.modules[name] = None\n'
        'import importlib\n'
        f'for name in {CORE!r}:\n'
        '    importlib.import_module(name)\n'
        'from dr_adaptation.runner import run_scenario\n'
        'from dr_adaptation.scenario import load_scenario\n'
        f'import pathlib; root = pathlib.Path({str(__file__)!r}).parents[1]\n'
        "s = load_scenario(root / 'config' / 'paper_sim.yaml', ['plant_sim.duration=6.0'])\n"
        'r = run_scenario(s)\n'
        "assert r.gain[-1] != 0, 'the nominal DR is on after 5 s'\n"
        "print('ok', len(r.decisions))\n"
    )
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith('ok')


def test_the_parameter_reference_is_generated_and_current():
    """docs/parameters.md is what the models generate now, with a meaning for each."""
    from pathlib import Path

    from dr_adaptation.parameter_reference import SECTIONS, parameter_reference
    from dr_common.parameters import leaf_descriptions

    path = Path(__file__).resolve().parents[1] / 'docs' / 'parameters.md'
    assert path.read_text(encoding='utf-8') == parameter_reference(), (
        'docs/parameters.md is stale: .venv/bin/python -m dr_adaptation.parameter_reference '
        '> docs/parameters.md')
    for node, model, _ in SECTIONS:
        missing = [name for name, text in leaf_descriptions(model).items() if not text]
        assert not missing, f'{node}: no #: comment for {missing}'
