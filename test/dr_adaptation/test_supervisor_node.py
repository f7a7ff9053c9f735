"""The ``adaptation_supervisor`` node in-process: the core supervisor's decisions, live.

Launch-free: a :class:`~dr_adaptation.supervisor_node.SupervisorNode`, the controller
it talks to (a real :class:`~dr_controller.controller_node.ControllerNode`, or a stub
that refuses) and a peer node share a private rclpy ``Context`` and one EventsExecutor.
The peer replays the samples of the offline runner's record sample by sample, and stops
at each supervisor event until the decision's status is out, as the lockstep controller
does, so the node sees exactly the samples the core supervisor saw offline.
"""

from __future__ import annotations

import cmath
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from dr_adaptation.experiment import write_parameter_file  # noqa: E402
from dr_adaptation.messages import EVENT_CODES, EVENT_START, status_to_decision  # noqa: E402
from dr_adaptation.runner import RunRecord, run_scenario  # noqa: E402
from dr_adaptation.scenario import Scenario, apply_overrides, load_scenario  # noqa: E402
from dr_adaptation.supervisor import Decision, EventKind, State  # noqa: E402
from dr_adaptation.supervisor_node import SupervisorNode  # noqa: E402
from dr_common.ros.topics import (  # noqa: E402
    ACTUATION,
    ADAPTATION_STATUS,
    DISPLACEMENTS,
    SAMPLE_QOS,
    STATUS_QOS,
)
from dr_controller.controller_node import ControllerNode  # noqa: E402
from rcl_interfaces.msg import SetParametersResult  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from dr_interfaces.msg import (  # noqa: E402
    ActuationCommand,
    AdaptationStatus,
    DisplacementSample,
)

pytestmark = pytest.mark.ros

CONFIG = Path(__file__).resolve().parents[2] / 'config'
# 26 s of the paper scenario: DR on at 5 s, corrections at 15, 20 (not steady yet),
# 20.13 and 25.13 s: every kind of decision, three applied steps.
DURATION = 26.0
# In-process discovery and each decision take milliseconds; this only bounds a hang.
TIMEOUT_S = 20.0


def same_decision(a: Decision, b: Decision) -> bool:
    """Field by field, NaN equal to NaN (Decision's own == says NaN != NaN)."""
    for x, y in zip(a, b, strict=True):
        if isinstance(x, (float, complex)) and isinstance(y, (float, complex)):
            if not (x == y or (cmath.isnan(x) and cmath.isnan(y))):
                return False
        elif x != y:
            return False
    return True


def first_difference(got: list[Decision], expected: list[Decision]) -> str:
    for i, (a, b) in enumerate(zip(got, expected, strict=False)):
        if not same_decision(a, b):
            return f'decision {i}:\n  node    {a}\n  offline {b}'
    return f'{len(got)} decisions, {len(expected)} expected'


class Graph:
    """Nodes in a private context on one EventsExecutor, and a peer that feeds them."""

    def __init__(self, args: list[str] | None = None) -> None:
        self.context = Context()
        rclpy.init(args=args, context=self.context)
        self.nodes: list[Any] = []
        self.executor = EventsExecutor(context=self.context)
        self.statuses: list[AdaptationStatus] = []
        self.commands: list[ActuationCommand] = []
        peer = self.add(rclpy.create_node('supervisor_test_peer', context=self.context))
        self.samples = peer.create_publisher(DisplacementSample, DISPLACEMENTS, SAMPLE_QOS)
        peer.create_subscription(AdaptationStatus, ADAPTATION_STATUS, self.statuses.append,
                                 STATUS_QOS)
        peer.create_subscription(ActuationCommand, ACTUATION, self.commands.append,
                                 SAMPLE_QOS)

    def add(self, node: Any) -> Any:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        for node in self.nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def spin_until(self, done: Callable[[], bool], timeout: float = TIMEOUT_S) -> bool:
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
        return done()

    def wait_for_subscribers(self, count: int) -> None:
        assert self.spin_until(lambda: self.samples.get_subscription_count() >= count)

    def publish(self, sample: int, x_p: float, x_a: float) -> None:
        self.samples.publish(DisplacementSample(sample=sample, x_p=x_p, x_a=x_a))
        self.executor.spin_once(timeout_sec=0.0)

    def decision_statuses(self) -> list[AdaptationStatus]:
        return [s for s in self.statuses if s.event != EVENT_START]

    def replay(self, x_p: np.ndarray, x_a: np.ndarray, start: int = 0) -> None:
        """Publish samples ``start..`` up to each event, then wait for its status.

        The horizon comes from the statuses, as in the lockstep controller: the latest
        START status, then each decision's ``next_event_sample`` (-1: none).
        """
        assert self.spin_until(lambda: any(s.event == EVENT_START for s in self.statuses))
        horizon = [s for s in self.statuses if s.event == EVENT_START][-1].next_event_sample
        k, n = start, x_p.size
        while k < n:
            end = n - 1 if horizon < 0 else min(horizon, n - 1)
            while k <= end:
                self.publish(k, float(x_p[k]), float(x_a[k]))
                k += 1
            if end == horizon:
                event = horizon
                assert self.spin_until(lambda e=event: any(
                    s.sample == e for s in self.decision_statuses())), f'no status at {event}'
                horizon = self.decision_statuses()[-1].next_event_sample


@pytest.fixture
def graph(closing: Callable[[Any], Any]) -> Callable[..., Graph]:
    def make(args: list[str] | None = None) -> Graph:
        made: Graph = closing(Graph(args))
        return made

    return make


@pytest.fixture(scope='module')
def offline() -> tuple[Scenario, RunRecord]:
    scenario = load_scenario(CONFIG / 'paper_sim.yaml', [f'plant_sim.duration={DURATION}'])
    return scenario, run_scenario(scenario)


def params_file(scenario: Scenario, path: Path, overrides: list[str]) -> list[str]:
    document = apply_overrides(scenario.document, overrides)
    return ['--ros-args', '--params-file', str(write_parameter_file(document, path))]


# ------------------------------------------------------------------ decisions


def test_decisions_equal_the_offline_supervisor_and_the_controller_follows(
        graph, offline, tmp_path) -> None:
    scenario, record = offline
    kinds = {d.kind for d in record.decisions}
    assert kinds == set(EventKind) and sum(d.state is State.CORRECTING
                                           for d in record.decisions) == 3
    # A realtime controller answers each sample at once: the peer's pacing is the only
    # lockstep, so the commands depend on nothing but the samples and the pairs set.
    g = graph(params_file(scenario, tmp_path / 'params.yaml', ['dr_controller.lockstep=false']))
    controller = g.add(ControllerNode(context=g.context))
    supervisor = g.add(SupervisorNode(context=g.context))
    g.wait_for_subscribers(2)
    g.replay(record.x_p, record.x_a)
    n = record.x_p.size
    assert g.spin_until(lambda: len(g.commands) >= n)

    difference = first_difference(supervisor.decisions, record.decisions)
    assert len(supervisor.decisions) == len(record.decisions), difference
    assert all(same_decision(a, b) for a, b in zip(supervisor.decisions, record.decisions,
                                                   strict=True)), difference
    # What went over the topic is the same decisions (the conversion is exact).
    published = [status_to_decision(s, scenario.plant.sample_rate_hz)
                 for s in g.decision_statuses()]
    assert all(same_decision(a, b) for a, b in zip(published, record.decisions, strict=True))
    # The controller got every pair at its sample: its commands are the offline ones.
    assert [c.sample for c in g.commands] == list(range(n))
    np.testing.assert_array_equal([c.u for c in g.commands], record.u)
    np.testing.assert_array_equal([c.gain for c in g.commands], record.gain)
    np.testing.assert_array_equal([c.delay for c in g.commands], record.delay)
    last = [d for d in record.decisions if d.pair_changed][-1]
    assert controller.get_parameter('gain').value == last.gain
    assert controller.get_parameter('delay').value == last.delay
    assert controller.get_parameter('pair_from_sample').value == last.sample + 1


def test_start_status_then_a_restart_starts_over(graph, offline, tmp_path) -> None:
    scenario, record = offline
    g = graph(params_file(scenario, tmp_path / 'params.yaml', []))
    supervisor = g.add(SupervisorNode(context=g.context))
    g.add(ControllerNode(context=g.context))
    g.wait_for_subscribers(2)
    assert g.spin_until(lambda: len(g.statuses) >= 1)
    start = g.statuses[0]
    assert (start.event, start.state, start.next_event_sample) == (
        EVENT_START, State.PASSIVE, record.decisions[0].sample)
    first = record.decisions[0].sample
    g.replay(record.x_p[:first + 50], record.x_a[:first + 50])
    assert g.spin_until(lambda: len(supervisor.decisions) == 1)
    # The plant restarts: sample 0 again. A new START status, and the same first decision.
    g.publish(0, float(record.x_p[0]), float(record.x_a[0]))
    assert g.spin_until(lambda: sum(s.event == EVENT_START for s in g.statuses) == 2)
    again = [s for s in g.statuses if s.event == EVENT_START][-1]
    assert 'restarted' in again.reason and again.next_event_sample == first
    g.replay(record.x_p[:first + 1], record.x_a[:first + 1], start=1)
    assert g.spin_until(lambda: len(supervisor.decisions) == 2)
    assert all(same_decision(d, record.decisions[0]) for d in supervisor.decisions)


def test_a_supervisor_started_mid_run_says_so_holds_and_stalls_nothing(
        graph, offline, tmp_path) -> None:
    """Restarted while the experiment runs: no decision from blind data, no stall."""
    scenario, record = offline
    g = graph(params_file(scenario, tmp_path / 'params.yaml', ['dr_controller.lockstep=true']))
    controller = g.add(ControllerNode(context=g.context))
    g.wait_for_subscribers(1)
    # The run is past the supervisor's first event when it starts (its old instance
    # died; the controller went on without it).
    first = record.decisions[0].sample
    controller.sequencer.horizon = math.inf  # as after its supervisor_timeout
    for k in range(first + 300):
        g.publish(k, float(record.x_p[k]), float(record.x_a[k]))
    assert g.spin_until(lambda: len(g.commands) >= first + 300)
    supervisor = g.add(SupervisorNode(context=g.context))
    assert g.spin_until(lambda: g.samples.get_subscription_count() >= 2)
    for k in range(first + 300, first + 400):
        g.publish(k, float(record.x_p[k]), float(record.x_a[k]))
    assert g.spin_until(lambda: any('joined a running experiment' in s.reason
                                    for s in g.statuses))
    late = next(s for s in g.statuses if 'joined a running experiment' in s.reason)
    assert (late.state, late.next_event_sample) == (State.HOLDING, -1)
    # The controller did not hold for the start status's past event: every command
    # arrived without waiting for its supervisor_timeout (3 s).
    began = time.monotonic()
    assert g.spin_until(lambda: len(g.commands) >= first + 400, timeout=2.0)
    assert time.monotonic() - began < 2.0
    assert not supervisor.decisions


# ------------------------------------------------------------------ refusals


class RefusingController:
    """A node named like the controller whose parameter service refuses every change."""

    REASON = 'stub controller: every pair refused for the test'

    def __init__(self, context: Context) -> None:
        self.node = rclpy.create_node('dr_controller', context=context)
        for name, value in (('gain', 0.0), ('delay', 0.0), ('enabled', True),
                            ('pair_from_sample', -1)):
            self.node.declare_parameter(name, value)
        self.calls: list[list[str]] = []
        self.node.add_on_set_parameters_callback(self._refuse)

    def _refuse(self, parameters: list[Parameter]) -> SetParametersResult:
        self.calls.append([p.name for p in parameters])
        return SetParametersResult(successful=False, reason=self.REASON)


def synthetic(n: int) -> tuple[np.ndarray, np.ndarray]:
    """x_p and x_a [m] of a steady 7.5 Hz response, sampled at 1 kHz."""
    t = np.arange(n) / 1000.0
    return 1e-4 * np.sin(2 * np.pi * 7.5 * t), 1e-3 * np.sin(2 * np.pi * 7.5 * t + 0.3)


# The DR switches on at sample 499: the first decision that sets a pair.
EARLY_DR_ON = [Parameter('schedule.dr_on_time', value=0.5)]


def test_a_refused_pair_gives_a_holding_status_and_keeps_the_pair(graph) -> None:
    g = graph()
    stub = RefusingController(g.context)
    g.add(stub.node)
    supervisor = g.add(SupervisorNode(context=g.context, parameter_overrides=EARLY_DR_ON))
    g.wait_for_subscribers(1)
    x_p, x_a = synthetic(1400)
    g.replay(x_p, x_a)

    assert stub.calls == [['gain', 'delay', 'enabled', 'pair_from_sample']]
    statuses = {s.sample: s for s in g.decision_statuses()}
    held = statuses[499]
    assert held.event == EVENT_CODES[EventKind.DR_ON]
    assert held.state == State.HOLDING and not held.pair_changed
    assert 'the controller refused it' in held.reason and RefusingController.REASON in held.reason
    assert (held.gain, held.delay, held.enabled, held.step) == (0.0, 0.0, True, 0)
    decision = next(d for d in supervisor.decisions if d.sample == 499)
    assert decision.state is State.HOLDING and decision.reason == held.reason
    assert not any(d.pair_changed for d in supervisor.decisions)
    # The pair stays the one before the refusal, at the controller and in later statuses.
    later = [s for s in g.decision_statuses() if s.sample > 499]
    assert later and all((s.gain, s.delay) == (0.0, 0.0) for s in later)
    assert stub.node.get_parameter('gain').value == 0.0


def test_no_answer_from_the_controller_gives_a_holding_status(graph) -> None:
    g = graph()
    overrides = [*EARLY_DR_ON, Parameter('service_timeout', value=0.3)]
    supervisor = g.add(SupervisorNode(context=g.context, parameter_overrides=overrides))
    g.wait_for_subscribers(1)
    x_p, x_a = synthetic(600)
    began = time.monotonic()
    g.replay(x_p, x_a)
    held = {s.sample: s for s in g.decision_statuses()}[499]
    assert time.monotonic() - began >= 0.3
    assert held.state == State.HOLDING and not held.pair_changed
    assert 'no answer from dr_controller within 0.3 s' in held.reason, held.reason
    assert (held.gain, held.delay) == (0.0, 0.0)
    assert supervisor.decisions[-1].state is State.HOLDING


# ------------------------------------------------------------------ manual overrides


def test_a_pair_set_by_hand_pauses_adaptation_until_resumed(graph, offline, tmp_path) -> None:
    """`ros2 param set /dr_controller gain 150.0`, then `ros2 service call .../resume`."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from std_srvs.srv import Trigger

    scenario, record = offline
    # A realtime controller: it answers each sample as this test publishes them.
    g = graph(params_file(scenario, tmp_path / 'params.yaml', ['dr_controller.lockstep=false']))
    supervisor = g.add(SupervisorNode(context=g.context))
    controller = g.add(ControllerNode(context=g.context))
    peer = g.nodes[0]
    setter = peer.create_client(SetParameters, '/dr_controller/set_parameters')
    resume = peer.create_client(Trigger, '/adaptation_supervisor/resume')
    g.wait_for_subscribers(2)
    assert g.spin_until(lambda: setter.service_is_ready() and resume.service_is_ready())
    dr_on = next(d for d in record.decisions if d.pair_changed)
    for k in range(dr_on.sample + 200):
        g.publish(k, float(record.x_p[k]), float(record.x_a[k]))
    assert g.spin_until(lambda: controller.get_parameter('gain').value == dr_on.gain)
    # By hand, as `ros2 param set` does it (no pair_from_sample).
    request = SetParameters.Request(parameters=[ParameterMsg(name='gain', value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=150.0))])
    future = setter.call_async(request)
    assert g.spin_until(future.done) and future.result().results[0].successful
    assert g.spin_until(lambda: any(s.state == State.MANUAL for s in g.statuses))
    manual = next(s for s in g.statuses if s.state == State.MANUAL)
    assert (manual.gain, manual.delay) == (150.0, dr_on.delay) and not manual.pair_changed
    # Past the first correction (14999): the supervisor takes no step, sets no pair.
    count = len(supervisor.decisions)
    for k in range(dr_on.sample + 200, 16_500):
        g.publish(k, float(record.x_p[k]), float(record.x_a[k]))
        if k % 500 == 0:  # in chunks, as a plant would (a lockstep plant never bursts)
            assert g.spin_until(lambda k=k: supervisor._newest == k), k  # noqa: SLF001
    assert g.spin_until(lambda: supervisor._newest == 16_499), supervisor._newest  # noqa: SLF001
    later = list(supervisor.decisions)[count:]
    assert later and all(d.state is State.MANUAL and not d.pair_changed for d in later)
    assert controller.get_parameter('gain').value == 150.0
    # Resumed: the supervisor's own pair is set again (by its request, not MANUAL).
    future = resume.call_async(Trigger.Request())
    assert g.spin_until(future.done) and future.result().success, future.result()
    assert g.spin_until(lambda: controller.get_parameter('gain').value == dr_on.gain)
    assert g.spin_until(lambda: any(s.pair_changed and 'resumed' in s.reason
                                    for s in g.statuses))
    assert supervisor.supervisor.state is State.WAITING_STEADY_STATE
