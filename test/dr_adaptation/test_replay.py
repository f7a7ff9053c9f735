"""dr-replay: the supervisor core on recorded samples reproduces the recorded decisions.

The bag is written from the offline runner's record (the node graph writes the same
topics; an end-to-end bag from the nodes is the lead's dr-experiment test).
"""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import pytest
from dr_adaptation.bag import write_run_record
from dr_adaptation.cli import replay as replay_cli
from dr_adaptation.replay import compare, differing_fields, replay_decisions, same_value
from dr_adaptation.runner import run_scenario

HERE = Path(__file__).resolve().parent


def _load(name: str):  # noqa: ANN202
    spec = importlib.util.spec_from_file_location(name, HERE / f'{name}.py')
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


publisher = _load('bag_publisher')


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):  # noqa: ANN001, ANN201
    """Record an 8 s run with three correction steps as a bag."""
    scenario = publisher.scenario(8.0)
    record = run_scenario(scenario)
    path = tmp_path_factory.mktemp('replay') / 'run'
    write_run_record(path, record, scenario)
    return path, scenario, record


def test_same_value_is_bitwise() -> None:
    assert same_value(math.nan, float('nan'))
    assert not same_value(0.0, -0.0)
    assert not same_value(1.0, math.nextafter(1.0, 2.0))
    assert same_value(complex(math.nan, 1.0), complex(math.nan, 1.0))


def test_core_replay_equals_the_runner(recorded) -> None:  # noqa: ANN001
    _, scenario, record = recorded
    replayed = replay_decisions(scenario.supervisor, record.x_p, record.x_a)
    assert len(replayed) == len(record.decisions)
    assert all(differing_fields(a, b) == [] for a, b in zip(replayed, record.decisions,
                                                             strict=True))


def test_without_overrides_every_decision_is_reproduced(recorded, tmp_path, capsys) -> None:  # noqa: ANN001
    path, _, record = recorded
    assert replay_cli.main([str(path), '--out', str(tmp_path)]) == 0
    document = json.loads((tmp_path / 'replay.json').read_text())
    assert document['reproduced'] is True
    assert document['decisions_recorded'] == document['decisions_replayed'] == \
        len(record.decisions)
    assert document['pair_divergence'] is None
    assert all(row['differences'] == [] for row in document['rows'])
    steps = [row for row in document['rows'] if row['recorded']['state'] == 'correcting']
    assert len(steps) == 3
    assert 'reproduced bit for bit' in capsys.readouterr().out


def test_an_override_that_changes_the_pair_is_flagged(recorded, tmp_path, capsys) -> None:  # noqa: ANN001
    path, _, _ = recorded
    # A larger first step (the cycle check passes earlier): another pair at 2 s.
    override = 'adaptation_supervisor.schedule.correction_start_time=1.5'
    assert replay_cli.main([str(path), '--out', str(tmp_path), '--set', override]) == 0
    document = json.loads((tmp_path / 'replay.json').read_text())
    assert document['reproduced'] is False
    divergence = document['pair_divergence']
    assert divergence is not None
    assert 'recorded under a different pair' in divergence['message']
    assert 'indicative only' in divergence['message']
    first = document['first_difference']
    assert first is not None and first <= divergence['sample']
    later = [row for row in document['rows'] if row['sample'] > divergence['sample']]
    assert later and all(row['indicative'] for row in later)
    out = capsys.readouterr().out
    assert 'recorded under a different pair' in out and 'indicative' in out


def test_an_override_that_changes_nothing_reproduces(recorded, tmp_path) -> None:  # noqa: ANN001
    path, _, _ = recorded
    override = 'adaptation_supervisor.safety.max_displacement=0.06'  # never reached
    assert replay_cli.main([str(path), '--out', str(tmp_path), '--set', override]) == 0
    assert json.loads((tmp_path / 'replay.json').read_text())['reproduced'] is True


def test_a_changed_recorded_decision_is_a_failure(recorded) -> None:  # noqa: ANN001
    _, scenario, record = recorded
    replayed = replay_decisions(scenario.supervisor, record.x_p, record.x_a)
    tampered = list(record.decisions)
    index = next(i for i, d in enumerate(tampered) if d.state.name == 'CORRECTING')
    tampered[index] = tampered[index]._replace(
        k_hat=math.nextafter(tampered[index].k_hat, math.inf))
    result = compare(tampered, replayed)
    assert not result.reproduced
    assert result.first_difference == tampered[index].sample
    assert result.rows[index].differences == ['k_hat']
    assert result.pair_divergence is None  # k^ differs, the pair does not


def test_bag_without_scenario_needs_one(recorded, tmp_path, capsys) -> None:  # noqa: ANN001
    path, _, _ = recorded
    copy = tmp_path / 'bag'
    copy.mkdir()
    for item in path.iterdir():
        if item.name != 'scenario.yaml':
            (copy / item.name).write_bytes(item.read_bytes())
    with pytest.raises(SystemExit) as exit_info:
        replay_cli.main([str(copy), '--out', str(tmp_path / 'out')])
    assert exit_info.value.code == 2
    assert 'no scenario.yaml' in capsys.readouterr().err
    scenario = path / 'scenario.yaml'
    assert replay_cli.main([str(copy), '--out', str(tmp_path / 'out'),
                            '--scenario', str(scenario)]) == 0


@pytest.mark.parametrize(('override', 'words'), [
    ('plant_sim.primary.mass=3.0', 'the plant and the law that produced them'),
    ('dr_controller.max_force=5.0', 'the plant and the law that produced them'),
    ('adaptation_supervisor.service_timeout=2.0', 'concerns the node only'),
])
def test_an_override_the_replay_cannot_apply_is_refused(recorded, tmp_path, capsys,  # noqa: ANN001
                                                        override, words) -> None:
    path, _, _ = recorded
    with pytest.raises(SystemExit) as exit_info:
        replay_cli.main([str(path), '--out', str(tmp_path), '--set', override])
    assert exit_info.value.code != 0
    assert words in capsys.readouterr().err
    assert not (tmp_path / 'replay.json').exists()


def test_an_override_to_the_value_in_force_is_refused(recorded, tmp_path, capsys) -> None:  # noqa: ANN001
    path, scenario, _ = recorded
    same = scenario.supervisor.schedule.correction_start_time
    with pytest.raises(SystemExit):
        replay_cli.main([str(path), '--out', str(tmp_path), '--set',
                         f'adaptation_supervisor.schedule.correction_start_time={same!r}'])
    assert 'changes nothing' in capsys.readouterr().err
