"""The full scenario through the three nodes: it converges, and equals dr-simulate.

Launch-free: :func:`dr_adaptation.experiment.run_experiment` runs ``plant_sim``,
``dr_controller`` and ``adaptation_supervisor`` in this process on one executor, then
as three processes (the console scripts ``ros2 run`` starts), with the monitor node in
this process. The summary made from what went over the topics must equal the offline
runner's (what ``dr-simulate`` writes) number by number.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from dr_adaptation.experiment import run_experiment  # noqa: E402
from dr_adaptation.runner import RunRecord, run_scenario  # noqa: E402
from dr_adaptation.scenario import Scenario, load_scenario  # noqa: E402
from dr_adaptation.summary import experiment_summary  # noqa: E402
from rclpy.context import Context  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.ros]

CONFIG = Path(__file__).resolve().parents[2] / 'config'
# 26 s of the 50 s scenario: DR on at 5 s and the applied steps at 15, 20.13 and
# 25.13 s, so "after 3 steps" is measured as in the full run (the windows end at the
# next correction or the last sample; each is 3 cycles long).
OVERRIDES = ['plant_sim.duration=26.0']
# The node graph runs the same law on the same samples in the same order as the
# offline runner: equal to the last bit in practice; 1e-12 relative as specified.
REL = 1e-12
# The physics reference's convergence target: RMS(x_p) after 3 steps <= 1 % of the
# nominal DR's.
CONVERGED = 0.01


def mismatches(got: Any, expected: Any, where: str = 'summary') -> Iterator[str]:
    """Every place where two summaries differ (numbers to REL, NaN equal to NaN)."""
    if isinstance(expected, dict):
        if not isinstance(got, dict) or set(got) != set(expected):
            yield f'{where}: keys {sorted(got) if isinstance(got, dict) else got!r} != ' \
                  f'{sorted(expected)}'
            return
        for key in expected:
            yield from mismatches(got[key], expected[key], f'{where}.{key}')
    elif isinstance(expected, list):
        if not isinstance(got, list) or len(got) != len(expected):
            yield f'{where}: {got!r} != {expected!r}'
            return
        for i, (a, b) in enumerate(zip(got, expected, strict=True)):
            yield from mismatches(a, b, f'{where}[{i}]')
    elif isinstance(expected, float) and not isinstance(expected, bool):
        if not isinstance(got, (float, int)):
            yield f'{where}: {got!r} != {expected!r}'
        elif math.isnan(expected):
            if not math.isnan(got):
                yield f'{where}: {got!r} != nan'
        elif not math.isclose(got, expected, rel_tol=REL, abs_tol=0.0):
            yield f'{where}: {got!r} != {expected!r}'
    elif got != expected:
        yield f'{where}: {got!r} != {expected!r}'


def free_domain(base: int, index: int) -> int:
    """Return a ROS domain (1..101) near no other session's nodes, for one graph.

    Other sessions on the machine pick domains in 1..101 too; a node that listens for
    half a second sees a running graph on localhost (its participants answer in ms).
    """
    for attempt in range(20):
        domain = 1 + (base - 1 + 53 * (index + 1) + 7 * attempt) % 101
        context = Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            node = rclpy.create_node('graph_test_probe', context=context)
            deadline = time.monotonic() + 0.5
            while time.monotonic() < deadline and node.get_node_names() == [node.get_name()]:
                time.sleep(0.05)
            alone = node.get_node_names() == [node.get_name()]
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
        if alone:
            return domain
    msg = 'no free ROS domain found in 20 tries'
    raise RuntimeError(msg)


@pytest.fixture(scope='module')
def scenario() -> Scenario:
    return load_scenario(CONFIG / 'paper_sim.yaml', OVERRIDES)


@pytest.fixture(scope='module')
def offline(scenario: Scenario) -> tuple[RunRecord, dict[str, Any]]:
    record = run_scenario(scenario)
    return record, experiment_summary(scenario.plant, scenario.supervisor, record.x_p,
                                      record.decisions)


def test_the_offline_reference_is_what_it_should_be(offline) -> None:
    """The comparison below is only as good as its reference: 3 steps, converged."""
    _, summary = offline
    rms = summary['rms']
    assert len(rms['after_step']) == 3
    assert rms['after_step'][2] <= CONVERGED * rms['nominal_dr']


@pytest.mark.parametrize('in_process', [True, False], ids=['in_process', 'processes'])
def test_graph_converges_and_its_summary_equals_dr_simulate(
        scenario, offline, in_process, tmp_path, isolated_ros_environment) -> None:
    record, expected = offline
    domain = free_domain(int(isolated_ros_environment['ROS_DOMAIN_ID']), int(in_process))
    result = run_experiment(scenario, tmp_path, in_process=in_process, timeout=120.0,
                            domain_id=domain)
    got = result.record
    summary = experiment_summary(scenario.plant, scenario.supervisor, got.x_p, got.decisions)

    rms = summary['rms']
    assert len(rms['after_step']) >= 3, summary['steps']
    assert rms['after_step'][2] <= CONVERGED * rms['nominal_dr'], rms
    differences = list(mismatches(summary, expected))
    assert differences == [], '\n'.join(differences[:20])
    # Beyond the summary: every sample and command is the offline one.
    for name in ('x_p', 'x_a', 'u', 'gain', 'delay'):
        np.testing.assert_allclose(getattr(got, name), getattr(record, name), rtol=REL,
                                   atol=0.0, err_msg=name)
    assert len(got.decisions) == len(record.decisions)
