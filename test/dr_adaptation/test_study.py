"""``dr-study`` end to end: outputs, resuming, the Dask backend, bad study files."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import yaml
from dr_adaptation.cli.study import main
from dr_adaptation.study.config import load_study
from dr_adaptation.study.outputs import SUMMARY_KEYS

CONFIG = Path(__file__).resolve().parents[2] / 'config'


def small_study(directory: Path, **changes: object) -> Path:
    """Write a short study file (2 steps, T_c at most 2 s, 20 s runs) in ``directory``."""
    document = yaml.safe_load((CONFIG / 'study_robustness.yaml').read_text())
    document.update({
        'base_scenario': str(CONFIG / 'paper_sim.yaml'),
        'cases': 5, 'seed': 11, 'chunk_size': 2,
        'schedule': {'steps': 2, 'max_interval': 2.0, 'settle_margin': 0.5,
                     'duration_bin': 5.0, 'final_windows': 1},
    })
    document.update(changes)
    path = directory / 'study.yaml'
    path.write_text(yaml.safe_dump(document), encoding='utf-8')
    return path


def rows(path: Path) -> list[list[str]]:
    with path.open(newline='', encoding='utf-8') as stream:
        return list(csv.reader(stream))


def test_shipped_study_file_is_valid_and_names_its_base_relative_to_itself():
    study = load_study(CONFIG / 'study_robustness.yaml')
    assert Path(study.base_path).resolve() == (CONFIG / 'paper_sim.yaml').resolve()
    assert study.config.criteria.stable_abscissa == -0.3
    assert study.config.schedule.steps == 5


def test_small_study_end_to_end_through_the_cli(tmp_path, capsys):
    study = small_study(tmp_path)
    out = tmp_path / 'out'
    assert main([str(study), '--out', str(out), '--workers', '2', '--no-progress']) == 0
    summary = json.loads((out / 'study.json').read_text())
    assert tuple(summary) == SUMMARY_KEYS
    assert summary['cases'] == 5
    assert summary['stable'] + summary['unstable'] + summary['marginal'] == 5
    assert summary['converged'] <= summary['stable']
    assert summary['false_stops'] <= summary['stable']
    assert summary['missed_divergences'] + summary['late_stops'] <= summary['unstable']
    table = rows(out / 'cases.csv')
    header, body = table[0], table[1:]
    assert [int(row[0]) for row in body] == list(range(5))
    for column in ('label', 'desired_abscissa', 'realised_nominal_abscissa', 'final_state',
                   'steps', 'rms_after_step_1', 'rms_after_step_2', 'peak_ratio',
                   'reduction_after_3_steps', 'steps_to_99', 'inaccuracy.gain_scale',
                   'plant.primary_mass', 'safety_stop', 'reverted_steps'):
        assert column in header
    for name in ('convergence_map.png', 'reduction_histogram.png', 'steps_to_99.png'):
        assert (out / name).stat().st_size > 5_000
    chunks = sorted(p.name for p in (out / 'chunks').glob('chunk-*.json'))
    assert chunks and all(name.startswith('chunk-0') for name in chunks)
    assert 'dr-study: 5 cases' in capsys.readouterr().out


def test_rerun_skips_finished_chunks_and_redoes_a_missing_one(tmp_path, capsys):
    study = small_study(tmp_path)
    out = tmp_path / 'out'
    assert main([str(study), '--out', str(out), '--workers', '0', '--no-progress']) == 0
    first = rows(out / 'cases.csv')
    chunk_files = sorted((out / 'chunks').glob('chunk-*.json'))
    assert len(chunk_files) >= 3
    stamps = {path: path.stat().st_mtime_ns for path in chunk_files}
    chunk_files[1].unlink()  # as if the study had been interrupted there
    capsys.readouterr()
    assert main([str(study), '--out', str(out), '--workers', '0', '--no-progress']) == 0
    printed = capsys.readouterr().out
    assert f'{len(chunk_files)} chunks ({len(chunk_files) - 1} reused)' in printed
    for path in chunk_files:
        if path != chunk_files[1]:
            assert path.stat().st_mtime_ns == stamps[path]  # not written again
    assert chunk_files[1].exists()
    assert rows(out / 'cases.csv') == first


def test_rerun_with_another_seed_is_refused_unless_restarted(tmp_path, capsys):
    study = small_study(tmp_path, cases=2)
    out = tmp_path / 'out'
    assert main([str(study), '--out', str(out), '--workers', '0', '--no-progress']) == 0
    with pytest.raises(SystemExit) as exit_info:
        main([str(study), '--out', str(out), '--workers', '0', '--no-progress',
              '--seed', '12'])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert 'fingerprint' in err and '--restart' in err
    assert main([str(study), '--out', str(out), '--workers', '0', '--no-progress',
                 '--seed', '12', '--restart']) == 0


@pytest.mark.parametrize(('changes', 'expected'), [
    ({'plant': {'primary_mass': {'uniform': [-1.0, 3.0]}}},
     ['plant.primary_mass', 'must lie in (0, inf) [kg]']),
    ({'inaccuracy': {'gain_scale': {'relative': 1.5}}},
     ['inaccuracy.gain_scale.relative', 'less than 1']),
    ({'schedule': {'steps': 0}}, ['schedule.steps', 'greater than or equal to 1']),
    ({'criteria': {'stable_abscissa': 0.2}}, ['criteria.stable_abscissa', 'less than 0']),
    ({'convergence_map': ['inaccuracy.gain_scale', 'plant.nonsense']},
     ['convergence_map', "unknown input(s) ['plant.nonsense']"]),
    ({'chunk_size': 0}, ['chunk_size', 'greater than or equal to 1']),
    ({'overrides': ['adaptation_supervisor.safety.growth_factor=0.5']},
     ['overrides', 'adaptation_supervisor.safety.growth_factor']),
])
def test_bad_study_file_gets_a_one_line_error_naming_the_field(tmp_path, capsys, changes,
                                                               expected):
    document = yaml.safe_load(small_study(tmp_path).read_text())
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(document.get(key), dict):
            document[key] = {**document[key], **value}
        else:
            document[key] = value
    (tmp_path / 'study.yaml').write_text(yaml.safe_dump(document))
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path / 'study.yaml'), '--out', str(tmp_path / 'out')])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('error: ')
    for text in expected:
        assert text in err
    assert not (tmp_path / 'out' / 'study.json').exists()


def test_a_missing_distribution_is_named(tmp_path, capsys):
    document = yaml.safe_load(small_study(tmp_path).read_text())
    del document['plant']['primary_damping']
    (tmp_path / 'study.yaml').write_text(yaml.safe_dump(document))
    with pytest.raises(SystemExit):
        main([str(tmp_path / 'study.yaml'), '--out', str(tmp_path / 'out')])
    assert 'plant.primary_damping: Field required' in capsys.readouterr().err


@pytest.mark.integration
def test_dask_cluster_gives_exactly_the_cases_of_local_processes(tmp_path):
    distributed = pytest.importorskip('distributed')
    study = small_study(tmp_path, cases=4)
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        assert main([str(study), '--out', str(tmp_path / 'dask'), '--no-progress',
                     '--scheduler', cluster.scheduler_address]) == 0
    assert main([str(study), '--out', str(tmp_path / 'local'), '--workers', '2',
                 '--no-progress']) == 0
    dask_rows, local_rows = rows(tmp_path / 'dask' / 'cases.csv'), rows(
        tmp_path / 'local' / 'cases.csv')
    assert len(dask_rows) == 5
    assert dask_rows == local_rows
    dask_summary = json.loads((tmp_path / 'dask' / 'study.json').read_text())
    local_summary = json.loads((tmp_path / 'local' / 'study.json').read_text())
    dask_summary.pop('wall_seconds')
    local_summary.pop('wall_seconds')
    assert dask_summary == local_summary
