"""A safety stop always stops, through the node graph (issue 11, item 0).

The plant diverges under the nominal pair (the actuator realises 1.6 x the gain: the
pair is unstable on the real plant by (5) and stable on the nominal model), so the
supervisor decides a safety stop about 0.8 s after the switch-on. The controller then
answers its request, refuses it, or is silent (its parameter services gone). In every
case the output must be off by the end, and the run's verdict must say which: an
answered stop is control as configured; a refused or unanswered one is a loss of
control, reported by the supervisor, and the controller disables itself from the
NOT APPLIED status. Launch-free: the three nodes and the monitor in this process.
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


def run_graph(tmp_path: Path, tamper: Callable[[ControllerNode], None] | None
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
        supervisor = SupervisorNode(context=context)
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
