"""A safety stop always stops, through the node graph (issue 11, item 0).

The plant diverges under the nominal pair (the actuator realises 1.6 x the gain: the
pair is unstable on the real plant by (5) and stable on the nominal model), so the
supervisor decides a safety stop about 0.8 s after the switch-on. The controller then
answers its request, refuses it, or is silent (its parameter services gone). In every
case the output must be off by the end, and the run's verdict must say which: an
answered stop is control as configured; a refused or unanswered one is a loss of
control, reported by the supervisor, and the controller disables itself from the
NOT APPLIED status. A supervisor that dies right after it sent its stop to a silent
controller can report nothing: the controller's stop watchdog disables the output from
the stop's announcement and the supervisor's silence. Launch-free: the three nodes and
the monitor in this process.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip('rclpy')

from dr_adaptation.experiment import (  # noqa: E402
    _spin,
    experiment_document,
    free_domain,
    write_parameter_file,
)
from dr_adaptation.monitor import ExperimentMonitor  # noqa: E402
from dr_adaptation.runner import RunRecord  # noqa: E402
from dr_adaptation.scenario import load_scenario, scenario_from_document  # noqa: E402
from dr_adaptation.supervisor import State  # noqa: E402
from dr_adaptation.supervisor_node import SupervisorNode  # noqa: E402
from dr_adaptation.verdict import control_failures, scheduled_dr_on_sample  # noqa: E402
from dr_controller.controller_node import ControllerNode  # noqa: E402
from dr_plant_sim.plant_sim_node import PlantSimNode  # noqa: E402
from rcl_interfaces.msg import SetParametersResult  # noqa: E402
from rclpy.context import Context  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.ros]

CONFIG = Path(__file__).resolve().parents[2] / 'config'
OVERRIDES = ['plant_sim.actuator.gain_scale=1.6', 'plant_sim.duration=12.0',
             'adaptation_supervisor.service_timeout=1.0']


def refuse_every_disable(controller: ControllerNode) -> None:
    """Make the controller refuse any set with enabled = false (as an older one might)."""
    def check(parameters: Any) -> SetParametersResult:
        if any(p.name == 'enabled' and p.value is False for p in parameters):
            return SetParametersResult(successful=False, reason='refused by the test')
        return SetParametersResult(successful=True)

    controller.add_on_set_parameters_callback(check)


def go_silent_after_the_switch_on(controller: ControllerNode) -> None:
    """Once the nominal pair is applied, the controller's parameter services go away."""
    def drop_services() -> None:
        if controller.law.gain == 0.0:
            return
        for service in list(controller.services):
            if 'parameters' in service.srv_name:
                controller.destroy_service(service)
        timer.cancel()

    timer = controller.create_timer(0.001, drop_services)


class SupervisorGoneAfterItsStop(SupervisorNode):
    """Announces its safety stop once and sends it, then is gone: no status, no heartbeat."""

    announced: int | None = None  #: the sample of the stop it announced

    def _announce_stop(self) -> None:
        if self.announced is not None:
            return
        super()._announce_stop()
        if self._pending_stop is not None:
            self.announced = int(self._pending_stop.sample)

    def _watch_request(self) -> None:
        if self.announced is None:
            super()._watch_request()

    def _on_sample(self, data: bytes) -> None:
        if self.announced is None:
            super()._on_sample(data)


def run_graph(tmp_path: Path, tamper: Callable[[ControllerNode], None] | None,
              supervisor_type: type[SupervisorNode] = SupervisorNode,
              ) -> tuple[RunRecord, list[str], ControllerNode, SupervisorNode]:
    scenario = load_scenario(CONFIG / 'paper_sim.yaml', OVERRIDES)
    params = write_parameter_file(experiment_document(scenario), tmp_path / 'params.yaml')
    graph_scenario = scenario_from_document(yaml.safe_load(params.read_text()), str(params))
    context = Context()
    rclpy.init(args=['--ros-args', '--params-file', str(params)], context=context,
               domain_id=free_domain())
    nodes: list[Any] = []
    try:
        monitor = ExperimentMonitor(graph_scenario, context=context)
        controller = ControllerNode(context=context)
        supervisor = supervisor_type(context=context)
        nodes += [monitor, controller, supervisor, PlantSimNode(context=context)]
        if tamper is not None:
            tamper(controller)
        _spin(context, nodes, monitor, {}, {}, time.monotonic() + 120.0, 'events')
        record = monitor.record()
        failures = control_failures(record, scheduled_dr_on_sample(
            graph_scenario.supervisor, graph_scenario.plant.n_samples))
        return record, failures, controller, supervisor
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def stops(record: RunRecord) -> list[Any]:
    return [d for d in record.decisions if d.state is State.SAFETY_STOP]


def test_an_answered_stop_disables_the_output_and_the_run_is_a_success(tmp_path) -> None:
    record, failures, controller, supervisor = run_graph(tmp_path, None)
    stop = stops(record)[0]
    assert not stop.enabled and stop.pair_changed
    assert np.all(record.u[stop.sample + 1:] == 0.0)  # off from the next sample
    assert failures == [] and supervisor.stops_not_applied == 0
    assert controller.unapplied_stops == 0


@pytest.mark.parametrize('tamper', [refuse_every_disable, go_silent_after_the_switch_on],
                         ids=['refusing', 'silent'])
def test_a_refused_or_unanswered_stop_still_stops_and_fails_the_run(tmp_path, tamper) -> None:
    record, failures, controller, supervisor = run_graph(tmp_path, tamper)
    reported = stops(record)
    assert reported and reported[0].enabled  # reported NOT APPLIED
    assert 'NOT APPLIED' in reported[0].reason
    assert supervisor.stops_not_applied >= 1
    assert controller.unapplied_stops == 1  # it disabled itself from that status
    assert not controller.law.enabled
    # Off from some sample on, to the end: the last second is all zeros.
    assert np.all(record.u[-1000:] == 0.0)
    assert len(failures) == 1 and failures[0].startswith('loss of control'), failures
    assert 'the controller disabled itself' in failures[0]


def test_a_supervisor_gone_with_its_stop_unanswered_is_stopped_by_the_controller(
        tmp_path) -> None:
    """Silent controller, and the supervisor gone right after sending its stop."""
    record, failures, controller, supervisor = run_graph(
        tmp_path, go_silent_after_the_switch_on, SupervisorGoneAfterItsStop)
    assert isinstance(supervisor, SupervisorGoneAfterItsStop)
    stop = supervisor.announced
    assert stop is not None, 'the plant did not diverge: no stop was decided'
    assert stops(record) == [], 'the supervisor reported nothing about its stop'
    assert controller.orphaned_stops == 1 and controller.unapplied_stops == 0
    assert not controller.law.enabled
    # Lockstep: held at the stop's event, then off exactly where the stop would apply.
    assert np.any(record.u[stop - 100:stop + 1] != 0.0)
    assert np.all(record.u[stop + 1:] == 0.0)
    assert len(failures) == 1 and failures[0].startswith('the supervisor fell silent'), failures
