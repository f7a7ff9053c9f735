"""One validator for a scenario (issue 11, item 7).

The offline tools and the nodes accept and refuse the same files.

Each file goes through both paths: :func:`dr_adaptation.scenario.load_scenario` (what
``dr-simulate``, ``dr-experiment`` and the other tools call) and each node's start-up
as its executable does it (:func:`dr_common.ros.node_runtime.build_nodes` with
``--ros-args --params-file``: rcl's YAML parser, then the node's model). A refusal must
name the field on both.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

rclpy = pytest.importorskip('rclpy')

from dr_adaptation.scenario import ScenarioError, load_scenario  # noqa: E402
from dr_adaptation.supervisor_node import SupervisorNode  # noqa: E402
from dr_common.ros.node_runtime import NodeSetupError, build_nodes  # noqa: E402
from dr_controller.controller_node import ControllerNode  # noqa: E402
from dr_plant_sim.plant_sim_node import PlantSimNode  # noqa: E402

pytestmark = pytest.mark.ros

CONFIG = Path(__file__).resolve().parents[2] / 'config'

NODES = {'plant_sim': PlantSimNode, 'dr_controller': ControllerNode,
         'adaptation_supervisor': SupervisorNode}

#: name -> (file text, {node: value its model must hold}); accepted by both paths.
GOOD = {
    'integers where floats go': (
        'plant_sim:\n  ros__parameters:\n    primary: {mass: 2, stiffness: 8000}\n'
        '    absorber: {ground_damping: 0}\n',
        {'plant_sim': lambda c: (c.primary.mass, c.absorber.ground_damping) == (2.0, 0.0)}),
    'integer lists where float lists go': (
        'adaptation_supervisor:\n  ros__parameters:\n    nominal:\n      primary:\n'
        '        chain: {masses: [1], stiffnesses: [4000], dampings: [2]}\n',
        {'adaptation_supervisor': lambda c: tuple(c.nominal.primary.chain.masses) == (1.0,)}),
    'off unquoted (YAML reads false)': (
        'adaptation_supervisor:\n  ros__parameters:\n    correction: {strategy: off}\n',
        {'adaptation_supervisor': lambda c: c.correction.strategy.value == 'off'}),
    'off quoted': (
        "adaptation_supervisor:\n  ros__parameters:\n    correction: {strategy: 'off'}\n",
        {'adaptation_supervisor': lambda c: c.correction.strategy.value == 'off'}),
    '/** for every node, node sections override': (
        '/**:\n  ros__parameters:\n    sample_rate_hz: 2000.0\n'
        'dr_controller:\n  ros__parameters:\n    max_force: 3.0\n    sample_rate_hz: 2000.0\n',
        {'plant_sim': lambda c: c.sample_rate_hz == 2000.0,
         'adaptation_supervisor': lambda c: c.sample_rate_hz == 2000.0,
         'dr_controller': lambda c: c.max_force == 3.0}),
    '/**/NODE sections': (
        '/**/plant_sim:\n  ros__parameters:\n    duration: 7.0\n',
        {'plant_sim': lambda c: c.duration == 7.0}),
}

#: name -> (file text, words the refusal must contain on both paths).
BAD = {
    'a misspelled key': (
        'adaptation_supervisor:\n  ros__parameters:\n    safety: {max_displacment: 0.01}\n',
        ['max_displacment']),
    'a value out of range': (
        'plant_sim:\n  ros__parameters:\n    primary: {mass: -1.0}\n', ['primary.mass']),
    'a string where a float goes': (
        'dr_controller:\n  ros__parameters:\n    max_force: lots\n', ['max_force']),
    'an unknown strategy': (
        'adaptation_supervisor:\n  ros__parameters:\n    correction: {strategy: on}\n',
        ['correction.strategy']),
    'unparsable YAML': ('plant_sim: [1, 2\n', ['']),
}


def tool_path(path: Path) -> str | None:
    try:
        load_scenario(path)
    except ScenarioError as err:
        return str(err)
    return None


def node_path(path: Path, node: str) -> tuple[str | None, object]:
    """Start the node: its refusal (None if it starts) and its validated config if it did."""
    try:
        nodes = build_nodes([NODES[node]], ['--ros-args', '--params-file', str(path)])
    except NodeSetupError as err:
        return str(err), None
    try:
        return None, nodes[0].config
    finally:
        for built in nodes:
            built.destroy_node()
        rclpy.try_shutdown()


@pytest.mark.parametrize('name', list(GOOD))
def test_a_good_file_is_accepted_by_the_tools_and_every_node(name, tmp_path) -> None:
    text, checks = GOOD[name]
    path = tmp_path / 'scenario.yaml'
    path.write_text(text)
    assert tool_path(path) is None
    scenario = load_scenario(path)
    by_node = {'plant_sim': scenario.plant, 'dr_controller': scenario.controller,
               'adaptation_supervisor': scenario.supervisor}
    for node in NODES:
        error, config = node_path(path, node)
        assert error is None, f'{node}: {error}'
        if node in checks:
            assert checks[node](config), f'{node}: {config}'
            assert checks[node](by_node[node]), f'tools, {node}: {by_node[node]}'


@pytest.mark.parametrize('name', list(BAD))
def test_a_bad_file_is_refused_by_the_tools_and_by_its_node(name, tmp_path) -> None:
    text, words = BAD[name]
    path = tmp_path / 'scenario.yaml'
    path.write_text(text)
    tool_error = tool_path(path)
    assert tool_error is not None
    node_errors = [error for node in NODES for error, _ in [node_path(path, node)]
                   if error is not None]
    assert node_errors, 'no node refused it'
    for word in words:
        assert word in tool_error, tool_error
        assert all(word in error for error in node_errors), node_errors


@pytest.mark.parametrize('text', ['', '# only a comment\n'])
def test_an_empty_file_is_refused_by_the_tools(text, tmp_path) -> None:
    path = tmp_path / 'scenario.yaml'
    path.write_text(text)
    with pytest.raises(ScenarioError, match='the scenario is empty'):
        load_scenario(path)


def test_a_missing_file_is_one_line_on_both_paths(tmp_path) -> None:
    path = tmp_path / 'missing.yaml'
    tool_error = tool_path(path)
    assert tool_error is not None and 'cannot read' in tool_error
    error, _ = node_path(path, 'plant_sim')
    assert error is not None and len(error.splitlines()) == 1 and 'params file' in error


BIN = Path(sys.executable).parent


def run_node(executable: str, path: Path) -> subprocess.CompletedProcess[str]:
    """Start a node executable with ``--params-file path``; it must refuse at once."""
    return subprocess.run([str(BIN / executable), '--ros-args', '--params-file', str(path)],
                          capture_output=True, text=True, timeout=60, check=False)


def test_a_scenario_that_fails_its_cross_section_checks_is_refused_by_the_supervisor(
        tmp_path) -> None:
    """As by the tools: a 2000 Hz controller in a 1000 Hz scenario (and a typo)."""
    rate = 'sample_rate_hz: {}\n    watchdog_timeout'
    text = (CONFIG / 'paper_sim.yaml').read_text().replace(rate.format('1000.0'),
                                                          rate.format('2000.0'))
    assert '2000.0' in text
    path = tmp_path / 'scenario.yaml'
    path.write_text(text)
    tool_error = tool_path(path)
    assert tool_error is not None and 'sample_rate_hz must be the same' in tool_error
    result = run_node('adaptation_supervisor', path)
    assert result.returncode == 2, result.stderr
    assert 'sample_rate_hz must be the same in every section' in result.stderr
    assert 'Traceback' not in result.stderr


@pytest.mark.parametrize('text', ['', '# nothing but a comment\n'])
def test_an_empty_parameter_file_is_refused_by_a_node_as_by_the_tools(text, tmp_path) -> None:
    path = tmp_path / 'empty.yaml'
    path.write_text(text)
    result = run_node('plant_sim', path)
    assert result.returncode == 2, result.stderr
    assert 'is empty' in result.stderr and 'Traceback' not in result.stderr
