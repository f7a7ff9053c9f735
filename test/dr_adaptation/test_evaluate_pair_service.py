"""The supervisor node serves EvaluatePair: (5) on the nominal plant for a pair."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

rclpy = pytest.importorskip('rclpy')

from dr_adaptation.spectrum import coupled_spectrum  # noqa: E402
from dr_adaptation.supervisor_node import SupervisorNode  # noqa: E402
from dr_plant_sim.config import AbsorberConfig, PrimaryConfig  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from dr_interfaces.srv import EvaluatePair  # noqa: E402

pytestmark = pytest.mark.ros
CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'paper_sim.yaml'


def test_evaluate_pair_answers_with_the_nominal_spectrum():
    context = rclpy.context.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(CONFIG)], context=context)
    node = client_node = None
    executor = SingleThreadedExecutor(context=context)
    try:
        node = SupervisorNode(context=context)
        client_node = rclpy.create_node('evaluate_client', context=context)
        client = client_node.create_client(EvaluatePair, '/adaptation_supervisor/evaluate_pair')
        executor.add_node(node)
        executor.add_node(client_node)
        assert client.wait_for_service(timeout_sec=10.0)
        answers = {}
        for gain, delay in [(346.84, 0.070904), (2000.0, 0.070904)]:
            future = client.call_async(EvaluatePair.Request(gain=gain, delay=delay))
            executor.spin_until_future_complete(future, timeout_sec=10.0)
            answers[gain] = future.result()
        nominal = AbsorberConfig(mass=0.52, stiffness=780.0, damping=1.3,
                                 ground_stiffness=45.0, ground_damping=0.25)
        expected = coupled_spectrum(PrimaryConfig(), nominal, 346.84, 0.070904)
        ok = answers[346.84]
        assert ok.stable and ok.spectral_abscissa == pytest.approx(
            expected.spectral_abscissa, rel=1e-12)
        assert ok.settling_time == pytest.approx(math.log(0.02) / ok.spectral_abscissa)
        assert len(ok.roots_re) == len(ok.roots_im) > 0
        # A gain six times too high destabilises the loop.
        bad = answers[2000.0]
        assert not bad.stable and bad.spectral_abscissa > 0 and 'UNSTABLE' in bad.message
        assert math.isinf(bad.settling_time)
    finally:
        executor.shutdown()
        for n in (node, client_node):
            if n is not None:
                n.destroy_node()
        rclpy.try_shutdown(context=context)
