"""Faults in the running node graph: a killed supervisor, a restarted plant, a NaN sample.

Launch-free: the test starts ``plant_sim``, ``dr_controller`` and
``adaptation_supervisor`` as processes (the console scripts, ``--ros-args --params-file``
with the file ``dr-experiment`` writes), each graph in a ROS domain of its own with
localhost-only discovery, and watches every topic from a recorder node in this process.
A process killed with SIGKILL leaves its DDS participant behind until its lease runs
out, so no two graphs share a domain, and a domain where other nodes show up (another
session on the machine) is skipped.

Found here (then xfails, fixed in d100923): a graph on simulated time (as dr-experiment
starts it) never gave up a dead supervisor; a SIGKILLed supervisor or plant left a
reader that never acknowledges, which filled the reliable KEEP_ALL writer of its peer
within ~5,000 samples and killed that peer. Found here (then an intermittent xfail): a
plant restarted after a SIGKILL sometimes never got a command through its reader of
``actuation`` (3 runs of 6 on a quiet machine), though dr_controller sent them and
sent them again for a repeat of sample 0; a new reader got them, so a plant with no
first command replaces its reader and publishes sample 0 again
(``plant_sim.lockstep.start_retry``).
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip('rclpy')

from dr_adaptation.experiment import experiment_document, write_parameter_file  # noqa: E402
from dr_adaptation.runner import run_scenario  # noqa: E402
from dr_adaptation.scenario import (  # noqa: E402
    Scenario,
    apply_overrides,
    load_scenario,
    scenario_from_document,
)
from dr_common.ros.topics import (  # noqa: E402
    ACTUATION,
    ADAPTATION_STATUS,
    DISPLACEMENTS,
    SAMPLE_QOS,
    STATUS_QOS,
)
from dr_common.wire import (  # noqa: E402
    ActuationFields,
    DisplacementFields,
    decode_actuation,
    decode_displacement,
)
from rclpy.context import Context  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402

from dr_interfaces.msg import (  # noqa: E402
    ActuationCommand,
    AdaptationStatus,
    DisplacementSample,
)

pytestmark = [pytest.mark.integration, pytest.mark.ros]

CONFIG = Path(__file__).resolve().parents[2] / 'config'
BIN = Path(sys.executable).parent
# Start-up (imports, discovery) takes 2-5 s on the 2-core machine; a graph that has not
# finished in a minute is broken, not slow.
TIMEOUT_S = 60.0
#: The paper scenario's pair switches on at sample 4999 (from 5000); the next pair
#: change would be at 14999, after the end of these shorter runs.
DR_ON_SAMPLE = 4999


# ------------------------------------------------------------------ harness


def graph_domain(base: int, index: int) -> int:
    """Return a ROS domain for the ``index``-th graph of this session (1..101, not ``base``)."""
    return 1 + (base - 1 + 17 * (index + 1)) % 101


#: Seconds a new participant listens for others before it calls a domain free: on
#: localhost the participants of a running graph answer within milliseconds.
FREE_DOMAIN_PROBE_S = 0.5


class GraphError(RuntimeError):
    """The graph did not get where a test needs it (not an assertion of the test)."""


def require(condition: bool, message: str) -> None:
    """Raise :class:`GraphError` unless ``condition`` (an xfail only takes assertions)."""
    if not condition:
        raise GraphError(message)


class Recorder:
    """A node in this process that records every sample, command and status, in order."""

    def __init__(self, domain: int) -> None:
        self.domain = domain
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('fault_test_recorder', context=self.context)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.samples: list[DisplacementFields] = []
        self.commands: list[ActuationFields] = []
        self.statuses: list[AdaptationStatus] = []
        #: Wall time (time.monotonic) of each command's arrival, for diagnosis.
        self.command_times: list[float] = []
        self.last_message = time.monotonic()
        node = self.node
        node.create_subscription(DisplacementSample, DISPLACEMENTS, self._on_sample,
                                 SAMPLE_QOS, raw=True)
        self.actuation = node.create_subscription(ActuationCommand, ACTUATION,
                                                  self._on_command, SAMPLE_QOS, raw=True)
        self.status = node.create_subscription(AdaptationStatus, ADAPTATION_STATUS,
                                               self._on_status, STATUS_QOS)
        self.publisher = node.create_publisher(DisplacementSample, DISPLACEMENTS, SAMPLE_QOS)
        self._gate: Any = None

    def open_gate(self, timeout: float = TIMEOUT_S) -> None:
        """Let the plant start: be its last expected subscriber once all is matched here.

        plant_sim starts when its displacements writer has matched the expected readers;
        that says nothing of the other directions. Seen without this gate: the recorder
        got no status and no command for the first ~7,000 samples (the plant had
        matched its readers 58 ms after start). So the plant waits for one more
        subscriber (graph_parameters), created here once this node has the controller's
        and the supervisor's writers and the START status.
        """
        require(self.spin_until(lambda: self.actuation.get_publisher_count() >= 1
                                and self.status.get_publisher_count() >= 1
                                and any(s.event == 3 for s in self.statuses), timeout),
                'the controller and the supervisor did not show up')
        self.spin_until(lambda: False, timeout=0.3)  # the writers' side of the match
        if self._gate is None:
            self._gate = self.node.create_subscription(
                DisplacementSample, DISPLACEMENTS, lambda data: None, SAMPLE_QOS, raw=True)

    def _on_sample(self, data: bytes) -> None:
        self.samples.append(decode_displacement(data))
        self.last_message = time.monotonic()

    def _on_command(self, data: bytes) -> None:
        self.commands.append(decode_actuation(data))
        self.last_message = time.monotonic()
        self.command_times.append(self.last_message)

    def _on_status(self, msg: AdaptationStatus) -> None:
        self.statuses.append(msg)
        self.last_message = time.monotonic()

    @property
    def newest_sample(self) -> int:
        return self.samples[-1].sample if self.samples else -1

    def spin_until(self, done: Callable[[], bool], timeout: float = TIMEOUT_S) -> bool:
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
        return done()

    def spin_until_quiet(self, seconds: float = 0.3, timeout: float = 10.0) -> None:
        self.spin_until(lambda: time.monotonic() - self.last_message > seconds, timeout)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    @classmethod
    def in_free_domain(cls, domains: Iterator[int]) -> Recorder:
        """Open a recorder in the first of ``domains`` where no other node shows up.

        Other sessions on the machine (tests, dr-experiment) pick domains in 1..101 too;
        a graph that shares one receives their samples (seen: a foreign plant's sample
        645 arrived as a "restart").
        """
        for _ in range(20):
            recorder = cls(next(domains))
            recorder.spin_until(lambda: False, timeout=FREE_DOMAIN_PROBE_S)
            if recorder.node.get_node_names() == [recorder.node.get_name()]:
                return recorder
            recorder.close()
        msg = 'no free ROS domain found in 20 tries'
        raise GraphError(msg)


class Processes:
    """The node processes of one graph: started, killed and stopped by this test only."""

    def __init__(self, directory: Path, params: Path, domain: int) -> None:
        self.directory = directory
        self.params = params
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        self.env.pop('ROS_STATIC_PEERS', None)
        self.running: dict[str, subprocess.Popen[bytes]] = {}
        self.every: list[subprocess.Popen[bytes]] = []
        self.logs: dict[str, list[Path]] = {}
        self._handles: list[IO[bytes]] = []

    def start(self, name: str, *ros_args: str) -> subprocess.Popen[bytes]:
        paths = self.logs.setdefault(name, [])
        path = self.directory / f'{name}.{len(paths)}.log'
        paths.append(path)
        handle = path.open('wb')
        self._handles.append(handle)
        process = subprocess.Popen(
            [str(BIN / name), '--ros-args', '--params-file', str(self.params), *ros_args],
            env=self.env, stdout=handle, stderr=subprocess.STDOUT)
        self.running[name] = process
        self.every.append(process)
        return process

    def interrupt(self, name: str) -> None:
        """SIGINT: the node shuts down cleanly (its DDS participant says goodbye)."""
        process = self.running[name]
        process.send_signal(signal.SIGINT)
        process.wait(timeout=10.0)

    def kill(self, name: str) -> None:
        """SIGKILL: the process gets no chance to clean up, as in a crash."""
        process = self.running[name]
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10.0)

    def log(self, name: str) -> str:
        return '\n'.join(p.read_text(encoding='utf-8', errors='replace')
                         for p in self.logs.get(name, []))

    def stop_all(self) -> None:
        for process in self.every:
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        for process in self.every:
            try:
                process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=5.0)
        for handle in self._handles:
            handle.close()


@pytest.fixture(scope='module')
def domains(isolated_ros_environment) -> Iterator[int]:
    base = int(isolated_ros_environment['ROS_DOMAIN_ID'])
    return (graph_domain(base, i) for i in range(100))


def graph_parameters(directory: Path, duration: float, overrides: list[str]) -> Path:
    """Write the parameter file dr-experiment writes, overridden.

    Two monitors: the recorder and its gate (:meth:`Recorder.open_gate`).
    """
    scenario = load_scenario(CONFIG / 'paper_sim.yaml', [f'plant_sim.duration={duration}'])
    document = apply_overrides(experiment_document(scenario, monitors=2), [
        # A stalled run fails in seconds rather than the scenario's 10 s.
        'plant_sim.lockstep.command_timeout=4.0', *overrides])  # > supervisor_timeout
    directory.mkdir(parents=True, exist_ok=True)
    return write_parameter_file(document, directory / 'params.yaml')


def scenario_of(params: Path, overrides: Sequence[str] = ()) -> Scenario:
    document = apply_overrides(yaml.safe_load(params.read_text()), overrides)
    return scenario_from_document(document, str(params))


def dr_on_pair(statuses: list[AdaptationStatus]) -> tuple[float, float]:
    """Return the pair the supervisor switched on at DR_ON_SAMPLE (as published)."""
    found = [s for s in statuses if s.sample == DR_ON_SAMPLE and s.pair_changed]
    # Seen once in ~30 process graphs: the supervisor got no sample and its START status
    # never reached the controller (the plant had matched its readers 28 ms after start).
    assert found, (f'no DR_ON status in {len(statuses)} statuses: the supervisor never '
                   'switched the DR on')
    assert found[0].event == 1  # EVENT_DR_ON
    return found[0].gain, found[0].delay


# ------------------------------------------------------------------ (a) supervisor killed


@dataclass
class KilledSupervisorRun:
    n_samples: int
    killed_after: int  #: newest sample the recorder had when the supervisor was killed
    plant_code: int | None
    samples: list[DisplacementFields]
    commands: list[ActuationFields]
    statuses: list[AdaptationStatus]
    logs: dict[str, str] = field(default_factory=dict)

    def command_table(self) -> dict[int, list[ActuationFields]]:
        table: dict[int, list[ActuationFields]] = {}
        for c in self.commands:
            table.setdefault(c.sample, []).append(c)
        return table


def run_with_supervisor_killed(directory: Path, domains: Iterator[int], *,
                               duration: float = 9.0,
                               sim_time: bool = False) -> KilledSupervisorRun:
    """Run the scenario and SIGKILL the supervisor at about 6.5 s (the DR is on from 5 s).

    The controller's watchdog_timeout is the scenario's (0.5 s), below its
    supervisor_timeout (1 s here), so the stall at the horizon outlasts it.
    """
    params = graph_parameters(directory, duration, ['dr_controller.supervisor_timeout=1.0'])
    recorder = Recorder.in_free_domain(domains)
    processes = Processes(directory, params, recorder.domain)
    try:
        # run_experiment (dr-experiment) starts these two with use_sim_time:=true.
        extra = ('-p', 'use_sim_time:=true') if sim_time else ()
        processes.start('dr_controller', *extra)
        supervisor = processes.start('adaptation_supervisor', *extra)
        plant = processes.start('plant_sim')
        recorder.open_gate()
        require(recorder.spin_until(lambda: recorder.newest_sample >= 6500
                                    or plant.poll() is not None), 'the run did not start')
        require(supervisor.poll() is None and plant.poll() is None,
                processes.log('plant_sim')[-600:])
        processes.kill('adaptation_supervisor')
        killed_after = recorder.newest_sample
        recorder.spin_until(lambda: plant.poll() is not None)
        recorder.spin_until_quiet()
        return KilledSupervisorRun(
            round(duration * 1000), killed_after, plant.poll(), recorder.samples,
            recorder.commands, recorder.statuses,
            {name: processes.log(name) for name in processes.logs})
    finally:
        processes.stop_all()
        recorder.close()


@pytest.fixture(scope='module')
def supervisor_killed(tmp_path_factory, domains) -> KilledSupervisorRun:
    """Run 13 s, the supervisor killed at 6.5 s: 6,500 samples after the kill.

    More than a KEEP_ALL writer held before d100923 (~5,000): the killed supervisor's
    reader never acknowledges, the plant's writer filled up and its publish raised.
    At the end the plant waits its 10 s for that reader to acknowledge the last samples
    before it exits (plant_sim_node._finish), hence the ~20 s of this run.
    """
    return run_with_supervisor_killed(tmp_path_factory.mktemp('killed'), domains,
                                      duration=13.0)


def assert_pair_kept(run: KilledSupervisorRun) -> None:
    pair = dr_on_pair(run.statuses)
    assert pair[0] > 0
    after = [c for c in run.commands if c.sample > run.killed_after]
    assert after, 'no command after the supervisor was killed'
    assert {(c.gain, c.delay) for c in run.commands if c.sample > DR_ON_SAMPLE} == {pair}


def assert_ran_to_the_end(run: KilledSupervisorRun) -> None:
    tail = run.logs['plant_sim'][-600:]
    assert run.plant_code == 0, f'plant_sim exit code {run.plant_code}: {tail}'
    assert sorted({s.sample for s in run.samples}) == list(range(run.n_samples))
    table = run.command_table()
    missing = [k for k in range(run.n_samples) if k not in table]
    assert missing == [], f'no command for samples {missing[:10]}'


def test_supervisor_killed_controller_keeps_the_last_pair(supervisor_killed) -> None:
    assert_pair_kept(supervisor_killed)


def test_supervisor_killed_loop_runs_to_the_end(supervisor_killed) -> None:
    run = supervisor_killed
    assert 'Failed to publish' not in run.logs['plant_sim']
    assert_ran_to_the_end(run)
    assert 'no decision from the supervisor for 1 s' in run.logs['dr_controller']
    # One command per sample, each enabled: no watchdog zero while held at the horizon
    # (a81766a), nor right after the hold ended (2f111c0; seen in 1 run of 3 before).
    table = run.command_table()
    extra = [k for k in range(run.n_samples) if len(table[k]) != 1 or not table[k][0].enabled]
    assert extra == [], f'samples with a zero or more than one command: {extra[:10]}'


def test_supervisor_killed_on_sim_time_loop_runs_to_the_end(tmp_path_factory,
                                                            domains) -> None:
    """As run_experiment starts the nodes (use_sim_time:=true), 9 s.

    Found by this test (then an xfail): the timeouts ran on /clock, which stops with the
    loop, so a dead supervisor was never given up (fixed in d100923: wall_timer).
    """
    run = run_with_supervisor_killed(tmp_path_factory.mktemp('killed_sim_time'),
                                     domains, sim_time=True)
    assert 'no decision from the supervisor' in run.logs['dr_controller']
    assert_pair_kept(run)
    assert_ran_to_the_end(run)


# ------------------------------------------------------------------ (b) plant restarted


@dataclass
class RestartedPlantRun:
    first_run_newest: int
    second_code: int | None
    samples: list[DisplacementFields]  #: of the second run, in arrival order
    commands: list[ActuationFields]  #: of the second run, in arrival order
    statuses: list[AdaptationStatus]
    logs: dict[str, str]
    params: Path


def second_run(items: list[Any]) -> list[Any]:
    """Return the items after the sample number first went back (the restarted plant's)."""
    for i in range(1, len(items)):
        if items[i].sample < items[i - 1].sample:
            return items[i:]
    return []


def run_with_plant_restarted(directory: Path, domains: Iterator[int], *,
                             kill: bool) -> RestartedPlantRun:
    """Run 7 s of the scenario; stop the plant at about 5.6 s and start it again.

    ``kill``: SIGKILL (a crash: its DDS participant stays behind until its lease ends),
    else SIGINT (the plant shuts down cleanly).
    """
    params = graph_parameters(directory, 7.0, [])
    recorder = Recorder.in_free_domain(domains)
    processes = Processes(directory, params, recorder.domain)
    try:
        processes.start('dr_controller')
        processes.start('adaptation_supervisor')
        plant = processes.start('plant_sim')
        recorder.open_gate()
        require(recorder.spin_until(lambda: recorder.newest_sample >= 5600
                                    or plant.poll() is not None), 'the first run did not start')
        require(plant.poll() is None, processes.log('plant_sim')[-600:])
        if kill:
            processes.kill('plant_sim')
        else:
            processes.interrupt('plant_sim')
        first_newest = recorder.newest_sample
        plant = processes.start('plant_sim')
        recorder.spin_until(lambda: plant.poll() is not None)
        recorder.spin_until_quiet()
        return RestartedPlantRun(
            first_newest, plant.poll(), second_run(recorder.samples),
            second_run(recorder.commands), recorder.statuses,
            {name: processes.log(name) for name in processes.logs}, params)
    finally:
        processes.stop_all()
        recorder.close()


@pytest.fixture(scope='module')
def plant_restarted(tmp_path_factory, domains) -> RestartedPlantRun:
    """Run with the plant stopped (SIGINT) and started again."""
    return run_with_plant_restarted(tmp_path_factory.mktemp('restarted'), domains,
                                    kill=False)


def test_plant_restarted_controller_resets_its_buffer(plant_restarted) -> None:
    run = plant_restarted
    assert run.first_run_newest > DR_ON_SAMPLE
    assert 'the plant restarted; delay buffer reset' in run.logs['dr_controller']
    # The commands of the new run start at sample 0 (the old run's watchdog zero aside).
    commands = [c for c in run.commands if c.sample < 7000]
    assert [c.sample for c in commands[:1000]] == list(range(1000))
    # A new experiment: the controller goes back to the scenario's start pair (g = 0
    # until the DR is switched on), so a fresh offline run of the scenario gives the
    # same first commands and samples: none uses a stale sample or the old pair.
    gain, delay = dr_on_pair(run.statuses)
    assert gain != 0.0  # the first run had the nominal DR on
    assert 'pair back to the start' in run.logs['dr_controller']
    fresh = run_scenario(scenario_of(run.params, []))
    assert fresh.gain[0] == 0.0
    np.testing.assert_allclose([c.u for c in commands[:1000]], fresh.u[:1000], rtol=1e-12,
                               atol=0.0)
    assert {(c.gain, c.delay) for c in commands[:1000]} == {(0.0, 0.0)}
    samples = [s for s in run.samples if s.sample < 1000]
    np.testing.assert_allclose([s.x_a for s in samples], fresh.x_a[:1000], rtol=1e-12,
                               atol=0.0)


def assert_new_run_completed(run: RestartedPlantRun) -> None:
    assert 'Failed to publish' not in run.logs['dr_controller']
    assert run.second_code == 0, run.logs['plant_sim'][-600:]
    assert sorted({s.sample for s in run.samples}) == list(range(7000))


def test_plant_restarted_new_run_completes(plant_restarted) -> None:
    assert_new_run_completed(plant_restarted)


def test_plant_killed_and_restarted_new_run_completes(tmp_path_factory, domains) -> None:
    run = run_with_plant_restarted(tmp_path_factory.mktemp('killed_restarted'),
                                   domains, kill=True)
    assert_new_run_completed(run)


def test_plant_restarted_supervisor_starts_over(plant_restarted) -> None:
    run = plant_restarted
    assert 'the plant restarted; supervisor started over' in run.logs['adaptation_supervisor']
    restarts = [s for s in run.statuses if s.event == 3 and 'restarted' in s.reason]
    assert len(restarts) == 1
    # The controller was not left waiting for it (a lost START status would show here).
    assert 'no decision from the supervisor' not in run.logs['dr_controller']


# ------------------------------------------------------------------ (c) bad samples


def test_nan_and_absurd_samples_into_a_running_controller(tmp_path, domains) -> None:
    """The recorder plays the plant for a realtime controller process."""
    gain, delay = 200.0, 0.0105  # 10.5 samples: u_k mixes x[k-10] and x[k-11]
    params = graph_parameters(tmp_path, 1.0, [
        'dr_controller.lockstep=false', f'dr_controller.gain={gain}',
        f'dr_controller.delay={delay}', 'dr_controller.watchdog_timeout=5.0'])
    bad = {100: math.nan, 250: 5.0}  # 5 m: beyond max_abs_displacement = 1 m

    def x(k: int) -> float:
        return 0.0 if k < 0 else 1e-3 * math.sin(0.3 * k) + 1e-4

    def held(k: int) -> float:
        while k in bad:
            k -= 1
        return x(k)

    recorder = Recorder.in_free_domain(domains)
    processes = Processes(tmp_path, params, recorder.domain)
    try:
        controller = processes.start('dr_controller')
        assert recorder.spin_until(
            lambda: (recorder.publisher.get_subscription_count() >= 1
                     and recorder.actuation.get_publisher_count() >= 1)
            or controller.poll() is not None, timeout=30.0), 'no controller'
        assert controller.poll() is None, processes.log('dr_controller')
        # This side sees the controller's writer before that writer has matched this
        # reader (seen in CI: the command for sample 0 lost); let its side catch up.
        recorder.spin_until(lambda: False, timeout=0.5)
        for block in (range(0, 200), range(200, 300)):
            if block.start:
                recorder.spin_until(lambda: False, timeout=1.1)  # past the log throttle
            for k in block:
                value = bad.get(k, x(k))
                recorder.publisher.publish(DisplacementSample(sample=k, x_a=value, x_p=0.0))
            assert recorder.spin_until(lambda b=block: len(recorder.commands) >= b[-1] + 1)
        log = processes.log('dr_controller')
    finally:
        processes.stop_all()
        recorder.close()
    assert 'sample 100 rejected (x_p = 0.0, x_a = nan' in log, log
    assert 'sample 250 rejected (x_p = 0.0, x_a = 5.0' in log, log
    assert '(2 rejected so far)' in log
    commands = recorder.commands
    assert [c.sample for c in commands] == list(range(300))
    for c in commands:
        d = delay * 1000.0
        whole, alpha = math.floor(d), d - math.floor(d)
        expected = gain * ((1 - alpha) * held(c.sample - whole)
                           + alpha * held(c.sample - whole - 1))
        assert c.u == pytest.approx(expected, rel=1e-13, abs=0.0), c
    # The commands that read the rejected samples used the held values, not NaN or 5 m.
    assert all(math.isfinite(c.u) and abs(c.u) < gain * 2e-3 for c in commands)
