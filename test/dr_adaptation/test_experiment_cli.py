"""The main job end to end: ``dr-experiment`` as a user runs it, bag and report included."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')

from dr_adaptation.bag import contiguous_samples, read_run  # noqa: E402
from dr_adaptation.runner import run_scenario  # noqa: E402
from dr_adaptation.scenario import load_scenario  # noqa: E402
from dr_adaptation.summary import experiment_summary  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.integration]
ROOT = Path(__file__).resolve().parents[2]
# 16 s: the DR from 5 s and the first correction at 15 s, with the summary's windows.
OVERRIDE = 'plant_sim.duration=16.0'


def _numbers(value, path=''):
    """Every number of a JSON document with its path (None for NaN, as written)."""
    if isinstance(value, dict):
        for key, item in value.items():
            if key != 'run':
                yield from _numbers(item, f'{path}.{key}')
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from _numbers(item, f'{path}[{index}]')
    else:
        yield path, value


def test_dr_experiment_writes_summary_bag_and_report_equal_to_the_offline_run(tmp_path):
    out = tmp_path / 'run'
    command = [str(Path(sys.executable).with_name('dr-experiment')),
               str(ROOT / 'config' / 'paper_sim.yaml'), '--out', str(out), '--set', OVERRIDE]
    result = subprocess.run(command, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert 'samples/s' in result.stdout and 'step 1' in result.stdout

    # The summary from the topics equals the offline one, number for number.
    scenario = load_scenario(ROOT / 'config' / 'paper_sim.yaml', [OVERRIDE])
    record = run_scenario(scenario)
    offline = json.loads(json.dumps(experiment_summary(
        scenario.plant, scenario.supervisor, record.x_p, record.decisions)))
    graph = json.loads((out / 'summary.json').read_text())
    ours, theirs = dict(_numbers(graph)), dict(_numbers(offline))
    assert ours.keys() == theirs.keys()
    for path, value in theirs.items():
        if isinstance(value, float) and math.isfinite(value):
            assert ours[path] == pytest.approx(value, rel=1e-12, abs=0.0), path
        else:
            assert ours[path] == value, path
    assert len(graph['steps']) == 1 and graph['steps'][0]['state'] == 'correcting'

    # Every sample is in the bag, with the values the offline run measured.
    run = read_run(out / 'bag')
    assert contiguous_samples(run) == record.time.size == 16_000
    assert np.array_equal(run.x_p[:16_000], record.x_p)
    assert [(d.sample, d.state, d.gain) for d in run.decisions] == [
        (d.sample, d.state, d.gain) for d in record.decisions]
    # What dr-experiment falls back on when the monitor missed messages: the same run.
    from dr_adaptation.experiment import record_from_bag

    kept = record_from_bag(out / 'bag', 16_000)
    assert kept is not None
    assert np.array_equal(kept.x_p, record.x_p) and np.array_equal(kept.u, record.u)
    assert np.array_equal(kept.gain, record.gain) and np.array_equal(kept.delay, record.delay)
    assert [d.sample for d in kept.decisions] == [d.sample for d in record.decisions]
    assert record_from_bag(out / 'bag', 16_001) is None  # a missing sample: not whole

    # The report was made from the bag alone.
    report = json.loads((out / 'report' / 'summary.json').read_text())
    assert report['rms']['nominal_dr'] == pytest.approx(graph['rms']['nominal_dr'], rel=1e-12)
    for name in ('summary.md', 'time_histories.png'):
        assert (out / 'report' / name).stat().st_size > 0
    assert (out / 'spectra.png').stat().st_size > 10_000


def test_dr_experiment_refuses_a_bad_scenario_naming_the_field(tmp_path):
    command = [str(Path(sys.executable).with_name('dr-experiment')),
               str(ROOT / 'config' / 'paper_sim.yaml'), '--out', str(tmp_path),
               '--set', 'adaptation_supervisor.thresholds.settle_fraction=1.5']
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert 'adaptation_supervisor.thresholds.settle_fraction' in result.stderr
    assert 'less than 1' in result.stderr


def test_dr_experiment_against_the_emulated_rig_in_real_time(tmp_path):
    # Wall-clock time: 7 s of the rig scenario, through hardware_bridge and the UDP path
    # to dr-rig-emulator, recorded. Timing figures depend on the machine's load; this
    # checks that the path works end to end, not the latency targets (bench/).
    out = tmp_path / 'rig'
    command = [str(Path(sys.executable).with_name('dr-experiment')),
               str(ROOT / 'config' / 'rig_emulated.yaml'), '--plant', 'rig', '--emulator',
               '--rig-ports', '47310', '47311', '--out', str(out),
               '--set', 'plant_sim.duration=7.0', '--no-plots']
    tool = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    # The node processes outside the loop start at niceness 10 (--observer-nice's
    # default), the loop at the tool's own.
    niceness = _niceness_while_running(tool, out,
                                       ('adaptation_supervisor', 'recorder', 'rig_loop'))
    own = os.getpriority(os.PRIO_PROCESS, 0)
    monitor = _thread_niceness_when(tool, min(own + 10, 19))
    stdout, stderr = tool.communicate(timeout=180)
    assert tool.returncode == 0, stdout[-3000:] + stderr[-3000:]
    # A finished loop ends by itself: no deactivation raced against its exit.
    assert 'lifecycle service' not in stderr, stderr[-3000:]
    assert niceness == {'adaptation_supervisor': min(own + 10, 19), 'rig_loop': own,
                        'recorder': min(own + 10, 19)}, niceness
    assert monitor == {min(own + 10, 19)}, monitor  # every thread of the tool
    emulator = json.loads((out / 'rig_emulator.json').read_text())
    assert emulator['finished'] and emulator['samples'] == 7000
    summary = json.loads((out / 'summary.json').read_text())
    # The nominal DR from 5 s; the passive RMS is the reference's 2.15e-4 m plus noise.
    assert summary['rms']['passive'] == pytest.approx(2.15e-4, rel=0.05)
    run = read_run(out / 'bag')
    assert run.x_p.size >= 0.9 * 7000  # UDP on a loaded machine may lose a few
    assert any(d.kind.value == 'dr_on' for d in run.decisions)
    # The bridge's counters are in the bag too, once a second: the emulator's missed
    # commands among them (what explains an excursion of the residual afterwards).
    seconds = _link_diagnostics(out / 'bag')
    assert len(seconds) >= 5
    assert all('target_missed_samples' in values for values in seconds), seconds[0].keys()


def _nice_in_stat(stat: Path) -> int:
    """Read the niceness in a /proc stat file (field 19, after the command's ')')."""
    return int(stat.read_text().rsplit(')', 1)[1].split()[16])


def _niceness_while_running(tool: subprocess.Popen[str], out: Path,
                            names: tuple[str, ...]) -> dict[str, int]:
    """Niceness of the tool's node processes ``names`` while the tool runs.

    Found in /proc/*/cmdline by their executable and an argument in ``out`` (the
    parameter file, the bag).
    """
    found: dict[str, int] = {}
    deadline = time.monotonic() + 60
    while len(found) < len(names) and tool.poll() is None and time.monotonic() < deadline:
        for entry in Path('/proc').iterdir():
            if not entry.name.isdigit():
                continue
            try:
                argv = (entry / 'cmdline').read_bytes().split(b'\0')
                nice = _nice_in_stat(entry / 'stat')
            except (OSError, IndexError, ValueError):
                continue
            words = [a.decode(errors='replace') for a in argv]
            name = next((n for n in names if any(w.endswith('/' + n) for w in words)), None)
            mine = any(str(out) in w for w in words)
            if name and mine and 'nice' not in Path(words[0]).name:
                found[name] = nice
        time.sleep(0.1)
    return found


def _thread_niceness_when(tool: subprocess.Popen[str], wanted: int) -> set[int]:
    """Return the tool's threads' niceness once its main thread has ``wanted`` (or last)."""
    seen: set[int] = set()
    deadline = time.monotonic() + 60
    while tool.poll() is None and time.monotonic() < deadline:
        seen = set()
        for task in Path(f'/proc/{tool.pid}/task').glob('*'):
            try:
                seen.add(_nice_in_stat(task / 'stat'))
            except (OSError, IndexError, ValueError):
                continue
        if os.getpriority(os.PRIO_PROCESS, tool.pid) == wanted and len(seen) == 1:
            break
        time.sleep(0.1)
    return seen


def _link_diagnostics(path: Path) -> list[dict[str, str]]:
    """Read the key-value pairs of every recorded ``rig link`` diagnostic status."""
    from dr_adaptation.bag import open_reader

    seconds = []
    reader = open_reader(path)
    try:
        connections = [c for c in reader.connections if c.topic == '/diagnostics']
        for connection, _, data in reader.messages(connections=connections):
            array = reader.deserialize(data, connection.msgtype)
            seconds += [{kv.key: kv.value for kv in status.values}
                        for status in array.status if 'rig link' in status.name]
    finally:
        reader.close()
    return seconds


def _realtime_allowed() -> bool:
    """SCHED_FIFO is allowed here (root or CAP_SYS_NICE) and chrt / taskset exist."""
    try:
        return subprocess.run(['chrt', '-f', '1', 'taskset', '-c', '0', 'true'],
                              capture_output=True, check=False).returncode == 0
    except OSError:
        return False


@pytest.fixture(scope='module')
def rig_acceptance_run(tmp_path_factory):
    """Run the 50 s real-time rig run once for the tests below: (summary, bag)."""
    # Issue 6's target, the whole 50 s scenario on wall-clock time through the bridge
    # (composed with the controller in rig_loop) and the UDP path to the emulator,
    # with SCHED_FIFO where the machine allows it, the loop and the emulator pinned to
    # CPU 0 (README: the fastest here).
    out = tmp_path_factory.mktemp('rig') / 'rig'
    command = [str(Path(sys.executable).with_name('dr-experiment')),
               str(ROOT / 'config' / 'rig_emulated.yaml'), '--plant', 'rig', '--emulator',
               '--rig-ports', '47340', '47341', '--out', str(out), '--no-plots']
    if _realtime_allowed():
        command += ['--rt-priority', '20', '--loop-cpus', '0', '--emulator-cpus', '0']
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return json.loads((out / 'summary.json').read_text()), out / 'bag'


def _after_the_last_change(summary):
    events = summary['steps']  # every correction event, applied or not
    last_change = max(i for i, e in enumerate(events) if e['state'] in ('correcting',
                                                                          'reverted'))
    return events[last_change + 1:]


def test_rig_acceptance_run_in_real_time_converges_and_then_holds(rig_acceptance_run):
    # What must hold whatever the load: RMS(x_p) at least 90 % below the nominal DR
    # within 4 steps and at the end; then no pair change (the corrections suspended),
    # every later correction event either (32) holding or (30) declining a disturbed
    # window, at least three (15 s) of them holding, and the run ending held.
    summary, _ = rig_acceptance_run
    nominal = summary['rms']['nominal_dr']
    after = summary['rms']['after_step']
    assert any(level <= 0.1 * nominal for level in after[:4]), after
    assert summary['rms']['final'] <= 0.1 * nominal
    later = _after_the_last_change(summary)
    assert all(e['state'] in ('holding_noise_floor', 'waiting_steady_state') for e in later)
    assert sum(e['state'] == 'holding_noise_floor' for e in later) >= 3, later
    assert later[-1]['state'] == 'holding_noise_floor'


@pytest.mark.realtime
def test_rig_acceptance_run_in_real_time_holds_the_noise_floor(rig_acceptance_run):
    # A level, so a measurement of the machine as much as of the loop (a 1 s slow-down
    # adds a sample of delay and lifts the residual for a while: seen at 2e-5 m over
    # 2 s, twice, once in the last window): near the floor from the first hold to the
    # end (the sensors alone read 1e-6 m RMS, the lower threshold (32) is 3e-6 m), the
    # median 2 s window and the last one below it. Not in the default selection; run
    # with `pytest -m realtime` on an otherwise idle machine.
    summary, bag = rig_acceptance_run
    later = _after_the_last_change(summary)
    run = read_run(bag)
    hold = next(e['sample'] for e in later if e['state'] == 'holding_noise_floor')
    lower = 3e-6
    levels = []
    for start in range(hold, int(run.sample[-1]) - 2000, 2000):
        window = run.x_p[(run.sample >= start) & (run.sample < start + 2000)]
        assert window.size > 1900  # UDP may lose a few samples, not a window
        levels.append(math.sqrt(float(np.mean(window ** 2))))
    assert float(np.median(levels)) < lower and levels[-1] < lower, levels


@pytest.mark.parametrize(('scenario', 'options', 'expected'), [
    # a 2-core machine has no CPU 7
    ('rig_emulated.yaml', ['--plant', 'rig', '--loop-cpus', '7'], 'on CPUs 7'),
    ('rig_emulated.yaml', ['--plant', 'rig', '--emulator', '--emulator-cpus', '0;1'],
     'emulator_cpus must be a CPU list'),
    ('rig_emulated.yaml', ['--plant', 'rig', '--rt-priority', '99'],
     '--rt-priority must be 0 (off) or between 1 and 98'),
    ('paper_sim.yaml', ['--rt-priority', '5'],
     '--rt-priority, --observer-nice, --loop-cpus and --emulator-cpus go with '
     '--plant rig'),
    ('paper_sim.yaml', ['--observer-nice', '0'],
     '--rt-priority, --observer-nice, --loop-cpus and --emulator-cpus go with '
     '--plant rig'),
    ('rig_emulated.yaml', ['--plant', 'rig', '--observer-nice', '20'],
     '--observer-nice must be between 0 and 19 (got 20)'),
    ('rig_emulated.yaml', ['--plant', 'rig', '--emulator-cpus', '0'],
     '--emulator-cpus goes with --emulator'),
])
def test_dr_experiment_checks_the_rig_scheduling_before_starting(tmp_path, scenario, options,
                                                                 expected):
    out = tmp_path / 'rig'
    command = [str(Path(sys.executable).with_name('dr-experiment')),
               str(ROOT / 'config' / scenario), '--out', str(out), *options]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stdout + result.stderr
    assert expected in result.stderr
    assert not out.exists()  # nothing started, nothing written


def test_dr_experiment_refuses_a_lockstep_scenario_on_a_rig(tmp_path):
    command = [str(Path(sys.executable).with_name('dr-experiment')),
               str(ROOT / 'config' / 'paper_sim.yaml'), '--plant', 'rig', '--out', str(tmp_path)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "needs 'realtime'" in result.stderr


def test_dr_experiment_reports_a_bridge_that_cannot_configure(tmp_path):
    # The bridge's listen port is taken: its configure transition fails, dr-experiment
    # says so with the bridge's own line, and nothing is left running.
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(('127.0.0.1', 0))
        port = taken.getsockname()[1]
        command = [str(Path(sys.executable).with_name('dr-experiment')),
                   str(ROOT / 'config' / 'rig_emulated.yaml'), '--plant', 'rig', '--emulator',
                   '--rig-ports', str(port), '47381', '--out', str(tmp_path / 'rig'),
                   '--set', 'plant_sim.duration=3.0', '--no-plots', '--quiet']
        result = subprocess.run(command, capture_output=True, text=True, timeout=180)
    assert result.returncode == 1, result.stdout + result.stderr
    assert 'hardware_bridge: configure failed; it is unconfigured now' in result.stderr
    assert f'cannot bind 127.0.0.1:{port} (Address already in use)' in result.stderr
