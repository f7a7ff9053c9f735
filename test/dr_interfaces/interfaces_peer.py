"""The other process of test_messages_smoke.py: publishes every dr_interfaces message.

Run as ``python interfaces_peer.py [--duration S]``. The node ``interfaces_peer``
publishes the reference messages of :func:`reference_messages` on their topics every
50 ms and serves ``evaluate_pair`` (dr_interfaces/srv/EvaluatePair) with
:func:`evaluate_pair_response`, until stdin closes or the duration (s) is over. It
prints ``ready`` once the publishers and the service exist.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Header

from dr_interfaces.msg import ActuationCommand, AdaptationStatus, DisplacementSample
from dr_interfaces.srv import EvaluatePair

SERVICE = 'evaluate_pair'


def _header(sec: int, frame_id: str) -> Header:
    header = Header(frame_id=frame_id)
    header.stamp.sec = sec
    header.stamp.nanosec = 123_456_789
    return header


def reference_messages() -> dict[str, object]:
    """Return the messages the peer publishes, by topic; every field has a distinct value.

    Values are exactly representable and away from the defaults, and the integers
    exceed 32 bits where the field is 64 bits wide, so a truncation would show.
    """
    displacement = DisplacementSample(
        header=_header(11, 'sensors'),
        sample=2**40 + 1,
        x_p=1.25e-3,
        x_a=-2.5e-3,
        excitation=math.nan,  # NaN means unknown: it must arrive as NaN
    )
    actuation = ActuationCommand(
        header=_header(12, 'actuator'),
        sample=2**40 + 2,
        u=-3.75,
        gain=1250.5,
        delay=0.0125,
        saturated=True,
        enabled=True,
    )
    status = AdaptationStatus(
        header=_header(13, 'supervisor'),
        step=4_000_000_007,
        state=AdaptationStatus.HOLDING_NOISE_FLOOR,
        reason='response below the noise floor: µm',
        sample=2**40 + 3,
        next_event_sample=-1,
        event=AdaptationStatus.EVENT_CORRECTION,
        pair_changed=True,
        enabled=False,
        k_hat=10250.0,
        c_hat=12.5,
        dk=-40.25,
        dc=0.375,
        gain=1300.75,
        delay=0.015625,
        g_re=0.5,
        g_im=-1.5,
        rms_x_p=1.0e-6,
        rms_x_a=2.0e-5,
        frequency_hz=7.75,
    )
    return {'displacements': displacement, 'actuation': actuation, 'adaptation_status': status}


def evaluate_pair_response(gain: float, delay: float) -> EvaluatePair.Response:
    """Return the peer's answer to a request: a fixed function of the pair."""
    return EvaluatePair.Response(
        stable=gain < 1000.0,
        spectral_abscissa=-delay,
        settling_time=4.0 / delay if delay > 0 else math.inf,
        roots_re=[-delay, -2.0 * delay, gain],
        roots_im=[1.5, -1.5, 0.0],
        message=f'gain={gain:g} delay={delay:g}',
    )


class InterfacesPeer(Node):
    def __init__(self) -> None:
        super().__init__('interfaces_peer')
        self._messages = reference_messages()
        self._outputs = {
            topic: self.create_publisher(type(message), topic, 10)
            for topic, message in self._messages.items()
        }
        self._service = self.create_service(EvaluatePair, SERVICE, self._evaluate)
        self._timer = self.create_timer(0.05, self._publish)

    def _publish(self) -> None:
        for topic, message in self._messages.items():
            self._outputs[topic].publish(message)

    def _evaluate(
        self, request: EvaluatePair.Request, response: EvaluatePair.Response
    ) -> EvaluatePair.Response:
        return evaluate_pair_response(request.gain, request.delay)


def _stdin_closed() -> bool:
    readable, _, _ = select.select([sys.stdin], [], [], 0)
    return bool(readable) and not os.read(sys.stdin.fileno(), 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration', type=float, default=60.0, help='longest run, s')
    args = parser.parse_args()

    rclpy.init()
    node = InterfacesPeer()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print('ready', flush=True)
    deadline = time.monotonic() + args.duration
    try:
        while time.monotonic() < deadline and not _stdin_closed():
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
