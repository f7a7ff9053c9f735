"""The supervisor node serves EvaluatePair: (5) on the nominal plant for a pair.

The answer is checked without the project's spectrum code: the characteristic
determinant (5) of the 2-DOF nominal plant is written out by hand below, the roots
the service reports must be its zeros, and the argument principle counts its zeros
right of the reported abscissa (none) and just left of it (the rightmost pair).
"""

from __future__ import annotations

import cmath
import math
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from dr_adaptation.supervisor_node import SupervisorNode  # noqa: E402
from dr_plant_sim.config import PrimaryConfig  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from dr_interfaces.srv import EvaluatePair  # noqa: E402

pytestmark = pytest.mark.ros
CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'paper_sim.yaml'

#: The nominal absorber of config/paper_sim.yaml: m^_a, k^_a, c^_a, k^_g, c^_g.
NOMINAL = (0.52, 780.0, 1.3, 45.0, 0.25)


def determinant(s: complex, gain: float, delay: float) -> complex:
    """det(M s^2 + C s + K - g b_u e_a^T e^{-s tau}) of (5), written out for 2 DOFs.

    Rows: primary (grounded by k_p, c_p; coupled by k_a, c_a; -u on it), absorber
    (coupled, grounded by k_g, c_g; +u on it), with u = g e^{-s tau} x_a.
    """
    primary = PrimaryConfig()
    m_a, k_a, c_a, k_g, c_g = NOMINAL
    force = gain * cmath.exp(-s * delay)
    link = c_a * s + k_a
    d_pp = primary.mass * s * s + (primary.damping + c_a) * s + primary.stiffness + k_a
    d_pa = -link + force  # the primary row: -(c_a s + k_a) x_a - (-u)
    d_ap = -link
    d_aa = m_a * s * s + (c_a + c_g) * s + k_a + k_g - force
    return d_pp * d_aa - d_pa * d_ap


def zeros_in(left: float, gain: float, delay: float, right: float = 300.0,
             half_height: float = 300.0) -> int:
    """Count the zeros of :func:`determinant` in left < Re s < right, |Im s| < half_height.

    Argument principle: the winding of the determinant around the rectangle. For
    Re s > -10 no zero lies outside |s| < 300 (the s^4 term m_p m_a |s|^4 exceeds the
    rest there), so the rectangle holds every zero right of ``left``.
    """
    corners = [complex(left, -half_height), complex(right, -half_height),
               complex(right, half_height), complex(left, half_height)]
    points = np.concatenate([np.linspace(a, b, 40_000, endpoint=False)
                             for a, b in zip(corners, corners[1:] + corners[:1], strict=True)])
    values = np.array([determinant(complex(z), gain, delay) for z in points])
    phase = np.unwrap(np.angle(np.append(values, values[0])))
    return round((phase[-1] - phase[0]) / (2.0 * math.pi))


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
        ok = answers[346.84]
        assert ok.stable and ok.spectral_abscissa < 0
        roots = [complex(re, im) for re, im in zip(ok.roots_re, ok.roots_im, strict=True)]
        assert roots and ok.spectral_abscissa == max(r.real for r in roots)
        for root in roots:  # each reported root is a zero of (5)
            scale = PrimaryConfig().mass * NOMINAL[0] * abs(root) ** 4 + 1e4 * abs(root) ** 2
            assert abs(determinant(root, 346.84, 0.070904)) <= 1e-8 * scale, root
        # Nothing right of the abscissa; the rightmost (complex) pair just left of it.
        sigma = ok.spectral_abscissa
        assert zeros_in(sigma + 0.02, 346.84, 0.070904) == 0
        assert zeros_in(sigma - 0.02, 346.84, 0.070904) == 2
        assert ok.settling_time == pytest.approx(math.log(0.02) / ok.spectral_abscissa)
        assert len(ok.roots_re) == len(ok.roots_im) > 0
        # A gain six times too high destabilises the loop.
        bad = answers[2000.0]
        assert not bad.stable and bad.spectral_abscissa > 0 and 'UNSTABLE' in bad.message
        assert zeros_in(0.0, 2000.0, 0.070904) > 0  # (5) has zeros with Re s > 0
        assert zeros_in(bad.spectral_abscissa + 0.02, 2000.0, 0.070904) == 0
        assert math.isinf(bad.settling_time)
    finally:
        executor.shutdown()
        for n in (node, client_node):
            if n is not None:
                n.destroy_node()
        rclpy.try_shutdown(context=context)
