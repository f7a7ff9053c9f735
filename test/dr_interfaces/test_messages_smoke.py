"""Every dr_interfaces message and the service cross a process boundary intact.

Launch-free: the peer (interfaces_peer.py beside this file) runs in a subprocess and
publishes each message; this process subscribes, checks every field, and calls the
peer's EvaluatePair service.
"""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from dr_interfaces.msg import (  # noqa: E402
    ActuationCommand,
    AdaptationStatus,
    DisplacementSample,
)
from dr_interfaces.srv import EvaluatePair  # noqa: E402

pytestmark = pytest.mark.ros

PEER = Path(__file__).with_name('interfaces_peer.py')
# Discovery between two processes takes well under a second here; 30 s leaves room for
# a loaded 2-core CI machine without letting a broken middleware hang the suite.
TIMEOUT_S = 30.0

# The interface as specified: field name -> rosidl type, in declaration order.
SPEC: dict[type, dict[str, str]] = {
    DisplacementSample: {
        'header': 'std_msgs/Header',
        'sample': 'uint64',
        'x_p': 'double',
        'x_a': 'double',
        'excitation': 'double',
    },
    ActuationCommand: {
        'header': 'std_msgs/Header',
        'sample': 'uint64',
        'u': 'double',
        'gain': 'double',
        'delay': 'double',
        'saturated': 'boolean',
        'enabled': 'boolean',
    },
    AdaptationStatus: {
        'header': 'std_msgs/Header',
        'step': 'uint32',
        'state': 'uint8',
        'reason': 'string',
        'sample': 'uint64',
        'next_event_sample': 'int64',
        'event': 'uint8',
        'pair_changed': 'boolean',
        'enabled': 'boolean',
        'k_hat': 'double',
        'c_hat': 'double',
        'dk': 'double',
        'dc': 'double',
        'gain': 'double',
        'delay': 'double',
        'g_re': 'double',
        'g_im': 'double',
        'rms_x_p': 'double',
        'rms_x_a': 'double',
        'frequency_hz': 'double',
        'frequency_std_hz': 'double',
        'frequency_rate_hz_per_s': 'double',
    },
    EvaluatePair.Request: {'gain': 'double', 'delay': 'double'},
    EvaluatePair.Response: {
        'stable': 'boolean',
        'spectral_abscissa': 'double',
        'settling_time': 'double',
        'roots_re': 'sequence<double>',
        'roots_im': 'sequence<double>',
        'message': 'string',
    },
}

STATES = {
    'PASSIVE': 0,
    'WAITING_STEADY_STATE': 1,
    'CORRECTING': 2,
    'HOLDING': 3,
    'HOLDING_NOISE_FLOOR': 4,
    'INOPERABLE': 5,
    'CONVERGED': 6,
    'SAFETY_STOP': 7,
    'OFF': 8,
    'REVERTED': 9,
    'MANUAL': 10,
}
EVENTS = {'EVENT_MONITOR': 0, 'EVENT_DR_ON': 1, 'EVENT_CORRECTION': 2, 'EVENT_START': 3}


def _load_peer_module() -> ModuleType:
    spec = importlib.util.spec_from_file_location('interfaces_peer', PEER)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


peer_module = _load_peer_module()


def assert_same(received: Any, expected: Any, path: str) -> None:
    """Assert two messages are equal field by field (NaN equals NaN), naming the field."""
    fields = getattr(type(expected), 'get_fields_and_field_types', None)
    if fields is not None:
        assert type(received) is type(expected), path
        for name in fields():
            assert_same(getattr(received, name), getattr(expected, name), f'{path}.{name}')
    elif isinstance(expected, float) and math.isnan(expected):
        assert isinstance(received, float) and math.isnan(received), f'{path}: {received!r}'
    elif isinstance(expected, float):
        assert received == expected, f'{path}: {received!r} != {expected!r}'
    elif hasattr(expected, '__len__') and not isinstance(expected, str):
        assert list(received) == list(expected), f'{path}: {received!r} != {expected!r}'
    else:
        assert received == expected, f'{path}: {received!r} != {expected!r}'


@pytest.mark.parametrize('interface', list(SPEC), ids=lambda t: t.__qualname__)
def test_fields_are_as_specified(interface: Any) -> None:
    assert interface.get_fields_and_field_types() == SPEC[interface]


def test_status_state_constants() -> None:
    for name, value in {**STATES, **EVENTS}.items():
        assert getattr(AdaptationStatus, name) == value, name


@pytest.fixture
def peer() -> Iterator[subprocess.Popen[str]]:
    process = subprocess.Popen(
        [sys.executable, str(PEER), '--duration', str(2 * TIMEOUT_S)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert process.stdout is not None
        line = process.stdout.readline()
        assert line.strip() == 'ready', f'peer did not start: {line}{process.stdout.read()}'
        yield process
    finally:
        if process.stdin is not None:
            process.stdin.close()  # the peer exits when its stdin closes
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _spin_until(executor: SingleThreadedExecutor, done: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while not done():
        assert time.monotonic() < deadline, f'timed out after {TIMEOUT_S} s waiting for {what}'
        executor.spin_once(timeout_sec=0.05)


def test_messages_and_service_cross_processes(peer: subprocess.Popen[str]) -> None:
    expected = peer_module.reference_messages()
    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('interfaces_smoke_receiver', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        received: dict[str, Any] = {}
        for topic, message in expected.items():
            node.create_subscription(
                type(message), topic, lambda msg, topic=topic: received.setdefault(topic, msg), 10
            )
        _spin_until(
            executor, lambda: received.keys() == expected.keys(), f'messages on {list(expected)}'
        )
        for topic, message in expected.items():
            assert_same(received[topic], message, topic)

        client = node.create_client(EvaluatePair, peer_module.SERVICE)
        _spin_until(executor, lambda: client.service_is_ready(), 'the evaluate_pair service')
        request = EvaluatePair.Request(gain=1250.5, delay=0.0125)
        future = client.call_async(request)
        _spin_until(executor, future.done, 'the evaluate_pair response')
        response = future.result()
        assert_same(
            response,
            peer_module.evaluate_pair_response(request.gain, request.delay),
            'evaluate_pair',
        )
        assert response.stable is False and len(response.roots_re) == 3
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    assert peer.poll() is None, 'the peer exited early'
