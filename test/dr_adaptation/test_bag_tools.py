"""dr-report and dr-export on bags written from the offline runner."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
from pathlib import Path

import pytest
from dr_adaptation.bag import write_run_record
from dr_adaptation.cli import export as export_cli
from dr_adaptation.cli import report as report_cli
from dr_adaptation.runner import run_scenario
from dr_adaptation.summary import experiment_summary

HERE = Path(__file__).resolve().parent


def _load(name: str):  # noqa: ANN202
    spec = importlib.util.spec_from_file_location(name, HERE / f'{name}.py')
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


publisher = _load('bag_publisher')


@pytest.fixture(scope='module')
def bags(tmp_path_factory):  # noqa: ANN001, ANN201
    """Two 8 s runs (recursive and single-step correction) as bags, with their records."""
    out = []
    for strategy in ('recursive', 'single_step'):
        scenario = publisher.scenario(8.0)
        from dr_adaptation.scenario import apply_overrides, scenario_from_document

        scenario = scenario_from_document(apply_overrides(
            scenario.document, [f'adaptation_supervisor.correction.strategy={strategy}']))
        record = run_scenario(scenario)
        path = tmp_path_factory.mktemp(strategy) / strategy
        write_run_record(path, record, scenario)
        out.append((path, scenario, record))
    return out


def test_report_of_one_bag_equals_the_offline_summary(bags, tmp_path) -> None:  # noqa: ANN001
    path, scenario, record = bags[0]
    assert report_cli.main([str(path), '--out', str(tmp_path)]) == 0
    summary = json.loads((tmp_path / 'summary.json').read_text())
    offline = experiment_summary(scenario.plant, scenario.supervisor, record.x_p,
                                 record.decisions)
    assert summary['rms'] == offline['rms']  # the same function on the same numbers
    table = summary['table']
    nominal = offline['rms']['nominal_dr']
    for row, level in zip(table['rows'][2:], offline['rms']['after_step'], strict=True):
        assert row['rms'] == level
        assert row['reduction_vs_nominal_pct'] == pytest.approx(100 * (1 - level / nominal))
        assert row['reduction_vs_nominal_db'] == pytest.approx(20 * math.log10(level / nominal))
    expected_90 = next((i for i, v in enumerate(offline['rms']['after_step'], 1)
                        if v <= 0.1 * nominal), None)
    assert table['steps_to_90pct'] == expected_90
    for name in ('time_histories.png', 'adaptation.png', 'summary.md'):
        assert (tmp_path / name).stat().st_size > 0
    text = (tmp_path / 'summary.md').read_text()
    assert '| nominal DR |' in text and '| after step 1 |' in text


def test_report_of_two_bags_overlays(bags, tmp_path) -> None:  # noqa: ANN001
    (first, *_), (second, *_) = bags
    assert report_cli.main([str(first), str(second), '--out', str(tmp_path),
                            '--labels', 'recursive', 'single step']) == 0
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert [run['run']['label'] for run in summary['runs']] == ['recursive', 'single step']
    assert (tmp_path / 'overlay.png').stat().st_size > 0
    assert '## Comparison' in (tmp_path / 'summary.md').read_text()


def test_report_of_a_bag_that_is_not_one(tmp_path, capsys) -> None:  # noqa: ANN001
    with pytest.raises(SystemExit) as exit_info:
        report_cli.main([str(tmp_path / 'nothing'), '--out', str(tmp_path / 'out')])
    assert exit_info.value.code == 2
    assert 'no such bag' in capsys.readouterr().err


def test_export_writes_one_csv_per_topic_that_reads_back_exactly(bags, tmp_path) -> None:  # noqa: ANN001
    path, _, record = bags[0]
    assert export_cli.main([str(path), '--out', str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.glob('*.csv'))
    assert names == ['actuation.csv', 'adaptation_status.csv', 'clock.csv',
                     'diagnostics.csv', 'displacements.csv', 'parameter_events.csv']
    with (tmp_path / 'displacements.csv').open() as stream:
        rows = list(csv.DictReader(stream))
    assert list(rows[0])[:3] == ['sample', 'time', 'timestamp_ns']
    assert len(rows) == record.time.size
    assert [float(r['x_p']) for r in rows] == record.x_p.tolist()  # bit for bit
    assert [float(r['time']) for r in rows] == (record.time).tolist()
    with (tmp_path / 'adaptation_status.csv').open() as stream:
        statuses = list(csv.DictReader(stream))
    assert statuses[0]['event'] == '3' and statuses[0]['dk'] == 'NaN'
    assert {'PASSIVE', '__msgtype__'}.isdisjoint(statuses[0])  # fields only
    assert statuses[1]['enabled'] in ('0', '1')


def test_parquet_needs_pyarrow(bags, tmp_path, capsys) -> None:  # noqa: ANN001
    path, _, _ = bags[0]
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        with pytest.raises(SystemExit):
            export_cli.main([str(path), '--out', str(tmp_path), '--format', 'parquet'])
        assert 'pyarrow' in capsys.readouterr().err
    else:
        assert export_cli.main([str(path), '--out', str(tmp_path), '--format', 'parquet']) == 0
        assert (tmp_path / 'displacements.parquet').is_file()


def test_report_labels_tell_two_experiment_bags_apart() -> None:
    from dr_adaptation.cli.report import default_labels

    assert default_labels(['runs/a/bag', 'runs/b/bag']) == ['a', 'b']  # dr-experiment DIR/bag
    assert default_labels(['x/run/bag', 'y/run/bag']) == ['x/run', 'y/run']
    assert default_labels(['/tmp/recorded']) == ['recorded']
    same = default_labels(['one', 'one'])
    assert len(set(same)) == 2 and same[0].endswith('one (1)')
