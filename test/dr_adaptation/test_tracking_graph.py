"""Frequency tracking through the node graph: deterministic, and equal to the offline run.

The supervisor node retunes the pair about once a period while the excitation ramps;
each retune goes through the controller's atomic parameter path with its
``pair_from_sample``. In lockstep the graph must still compute exactly what the offline
runner computes (the same samples, estimates and pairs, to 1e-12), and track: the
frequency it reports must follow the true excitation frequency of the plant.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from dr_adaptation.experiment import run_experiment  # noqa: E402
from dr_adaptation.runner import run_scenario  # noqa: E402
from dr_adaptation.scenario import load_scenario  # noqa: E402
from dr_plant_sim.excitation import instantaneous_frequency_hz  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.ros]

CONFIG = Path(__file__).resolve().parents[2] / 'config'
# 22 s: the nominal DR at 5 s, the first steps at 15 and 20 s, and a ramp of
# 0.05 Hz/s from 12 s on, so retunes, a step and the undo check all happen while the
# frequency moves.
OVERRIDES = ['plant_sim.duration=22.0',
             'plant_sim.excitation.frequency_profile.times=[12.0, 22.0]',
             'plant_sim.excitation.frequency_profile.frequencies_hz=[7.5, 8.0]']
REL = 1e-12


def test_tracking_through_the_graph_equals_the_offline_run(tmp_path,
                                                           isolated_ros_environment) -> None:
    scenario = load_scenario(CONFIG / 'paper_sim_drift.yaml', OVERRIDES)
    assert scenario.supervisor.tracking.mode.value == 'track'
    offline = run_scenario(scenario)
    result = run_experiment(scenario, tmp_path, in_process=True, timeout=180.0,
                            domain_id=int(isolated_ros_environment['ROS_DOMAIN_ID']))
    got = result.record
    for name in ('x_p', 'x_a', 'u', 'gain', 'delay'):
        np.testing.assert_allclose(getattr(got, name), getattr(offline, name), rtol=REL,
                                   atol=0.0, err_msg=name)
    assert len(got.decisions) == len(offline.decisions)
    retunes = [d for d in got.decisions if 'retuned' in d.reason]
    assert len(retunes) > 20  # the pair follows the ramp, through the parameter path
    for a, b in zip(got.decisions, offline.decisions, strict=True):
        assert a.sample == b.sample and a.state == b.state
        assert a.frequency_hz == pytest.approx(b.frequency_hz, rel=REL)
        assert a.frequency_rate_hz_per_s == pytest.approx(b.frequency_rate_hz_per_s,
                                                          rel=REL, nan_ok=True)
    # ... and what it reports is the plant's frequency: on the ramp, to 1 mHz.
    ramp = [d for d in got.decisions if d.time > 13.0]
    truth = instantaneous_frequency_hz(scenario.plant.excitation, [d.time for d in ramp])
    errors = np.abs(np.array([d.frequency_hz for d in ramp]) - truth)
    assert float(errors.max()) < 1e-3, errors.max()
