"""The hand-packed CDR of the per-sample messages equals rclpy's own serialisation."""

from __future__ import annotations

import math

import pytest

rclpy = pytest.importorskip('rclpy')

from dr_common.wire import (  # noqa: E402
    WireError,
    decode_actuation,
    decode_displacement,
    encode_actuation,
    encode_displacement,
)
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from dr_interfaces.msg import ActuationCommand, DisplacementSample  # noqa: E402

pytestmark = pytest.mark.ros

floats = st.floats(allow_nan=False, width=64)
stamps = st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999))
samples = st.integers(0, 2**64 - 1)


def _padding_free(data: bytes, length: int) -> bytes:
    # Fast CDR leaves the 3 padding bytes after the empty frame_id uninitialised.
    return data[:17] + data[20:length]


@given(stamps, samples, floats, floats, floats)
def test_displacement_bytes_match_rclpy(stamp, sample, x_p, x_a, excitation):
    msg = DisplacementSample(sample=sample, x_p=x_p, x_a=x_a, excitation=excitation)
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    ours = encode_displacement(*stamp, sample, x_p, x_a, excitation)
    theirs = serialize_message(msg)
    assert len(ours) == len(theirs)
    assert _padding_free(ours, len(ours)) == _padding_free(theirs, len(theirs))
    back = deserialize_message(ours, DisplacementSample)
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == stamp
    assert (back.sample, back.x_p, back.x_a, back.excitation) == (sample, x_p, x_a, excitation)
    assert decode_displacement(theirs) == (*stamp, sample, x_p, x_a, excitation)


@given(stamps, samples, floats, floats, floats, st.booleans(), st.booleans())
def test_actuation_bytes_match_rclpy(stamp, sample, u, gain, delay, saturated, enabled):
    msg = ActuationCommand(sample=sample, u=u, gain=gain, delay=delay, saturated=saturated,
                           enabled=enabled)
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    ours = encode_actuation(*stamp, sample, u, gain, delay, saturated, enabled)
    theirs = serialize_message(msg)
    assert _padding_free(ours, len(ours)) == _padding_free(theirs, len(theirs))
    back = deserialize_message(ours, ActuationCommand)
    assert (back.sample, back.u, back.gain, back.delay, back.saturated, back.enabled) == (
        sample, u, gain, delay, saturated, enabled)
    assert decode_actuation(theirs) == (*stamp, sample, u, gain, delay, saturated, enabled)


@pytest.mark.parametrize('frame_id', ['a', 'rig', 'laser_frame_01', 'x' * 37])
def test_messages_from_other_publishers_with_a_frame_id_decode(frame_id):
    msg = DisplacementSample(sample=12, x_p=1e-4, x_a=-2e-3, excitation=math.nan)
    msg.header.frame_id = frame_id
    msg.header.stamp.sec = 3
    fields = decode_displacement(serialize_message(msg))
    assert fields.sec == 3 and fields.sample == 12 and fields.x_a == -2e-3
    assert math.isnan(fields.excitation)
    cmd = ActuationCommand(sample=7, u=0.5, gain=300.0, delay=0.07, enabled=True)
    cmd.header.frame_id = frame_id
    assert decode_actuation(serialize_message(cmd))[2:] == (7, 0.5, 300.0, 0.07, False, True)


def test_big_endian_messages_decode():
    import struct

    data = (b'\x00\x00\x00\x00' + struct.pack('>iiI', 5, 6, 1) + b'\x00\x00\x00\x00'
            + struct.pack('>Qddd', 9, 1.5, -2.5, 0.25))
    assert decode_displacement(data) == (5, 6, 9, 1.5, -2.5, 0.25)


@pytest.mark.parametrize('data', [b'', b'\x00\x01\x00\x00', b'\x07' * 60,
                                  encode_displacement(0, 0, 1, 0.0, 0.0, 0.0)[:40]])
def test_garbage_is_a_clear_error(data):
    with pytest.raises(WireError, match='DisplacementSample'):
        decode_displacement(data)
