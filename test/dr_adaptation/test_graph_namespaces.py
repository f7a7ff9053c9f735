"""Two complete graphs in two namespaces, at once, in one ROS domain (issue 11, item 2).

Every node, topic and service name is relative, so ``/g1`` and ``/g2`` are two
experiments that cannot see each other: each plant waits for its own controller and
supervisor (by name, in its namespace), each supervisor sets its own controller's pair
(``dr_controller/set_parameters_atomically`` resolved in its namespace). The two graphs
run different plants; each must give exactly its own offline run (lockstep is
deterministic), which converges. Launch-free: each graph has its own context (its own
``--params-file``, with ``/**/NODE`` sections, which match the nodes in any namespace)
and is spun in a thread of its own.
"""

from __future__ import annotations

import threading
import time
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
from dr_adaptation.runner import RunRecord, run_scenario  # noqa: E402
from dr_adaptation.scenario import Scenario, load_scenario, scenario_from_document  # noqa: E402
from dr_adaptation.summary import experiment_summary  # noqa: E402
from dr_adaptation.supervisor_node import SupervisorNode  # noqa: E402
from dr_controller.controller_node import ControllerNode  # noqa: E402
from dr_plant_sim.plant_sim_node import PlantSimNode  # noqa: E402
from rclpy.context import Context  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.ros]

CONFIG = Path(__file__).resolve().parents[2] / 'config'
#: DR on at 5 s, steps at 15, 20.13 and 25.13 s (as test_graph.py).
GRAPHS = {'/g1': ['plant_sim.duration=26.0'],
          '/g2': ['plant_sim.duration=26.0', 'plant_sim.absorber.stiffness=815.0',
                  'plant_sim.seed=7']}


def run_graph(namespace: str, scenario: Scenario, path: Path, domain: int,
              out: dict[str, Any]) -> None:
    document = {f'/**/{node}': section
                for node, section in experiment_document(scenario).items()}
    params = write_parameter_file(document, path)
    graph_scenario = scenario_from_document(yaml.safe_load(params.read_text()), str(params))
    context = Context()
    rclpy.init(args=['--ros-args', '--params-file', str(params)], context=context,
               domain_id=domain)
    nodes: list[Any] = []
    try:
        monitor = ExperimentMonitor(graph_scenario, context=context, namespace=namespace)
        nodes += [monitor, *(make(context=context, namespace=namespace) for make in
                             (ControllerNode, SupervisorNode, PlantSimNode))]
        _spin(context, nodes, monitor, {}, {}, time.monotonic() + 180.0, 'events')
        out['record'] = monitor.record()
    except Exception as err:  # noqa: BLE001 -- reported by the test
        out['error'] = err
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_two_graphs_in_two_namespaces_each_run_their_own_experiment(tmp_path) -> None:
    domain = free_domain()
    scenarios = {ns: load_scenario(CONFIG / 'paper_sim.yaml', overrides)
                 for ns, overrides in GRAPHS.items()}
    results: dict[str, dict[str, Any]] = {ns: {} for ns in GRAPHS}
    threads = [threading.Thread(target=run_graph, args=(
        ns, scenarios[ns], tmp_path / f'{ns[1:]}.yaml', domain, results[ns]))
        for ns in GRAPHS]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=240.0)
    for ns, result in results.items():
        assert 'error' not in result, f'{ns}: {result["error"]}'
        record: RunRecord = result['record']
        offline = run_scenario(scenarios[ns])
        assert np.array_equal(record.x_p, offline.x_p), ns
        assert np.array_equal(record.gain, offline.gain), ns
        assert [d.sample for d in record.decisions] == [d.sample for d in offline.decisions]
        summary = experiment_summary(scenarios[ns].plant, scenarios[ns].supervisor,
                                     record.x_p, record.decisions)
        assert summary['reduction']['final_vs_nominal_dr'] >= 0.99, (ns, summary['reduction'])
    # Different plants: the two runs are not one run seen twice.
    assert not np.array_equal(results['/g1']['record'].x_p, results['/g2']['record'].x_p)
