"""The serialised (CDR) form of the two per-sample messages, for raw publish/subscribe.

Every sample crosses the graph as one ``DisplacementSample`` and one
``ActuationCommand``. Building and reading them as rclpy message objects costs about
10 us a message in Python (the generated constructors of the message, its header and
its stamp), more than everything else a node does per sample; with
``create_subscription(..., raw=True)`` and ``publish(bytes)`` the nodes exchange the
bytes that rclpy would have produced, packed and unpacked here with precompiled
``struct`` layouts. The layouts follow the XCDR1 encoding rmw_fastrtps uses (4-byte
encapsulation header, then each field aligned to its size relative to the payload);
``test/dr_controller/test_wire.py`` checks them against rclpy's own serialisation.

Only the fields the graph needs are read; a header with a non-empty ``frame_id`` (from
another publisher) is decoded correctly, as are big-endian messages.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

#: Encapsulation header of CDR little-endian (big-endian has 0x00 in byte 1).
CDR_LE = b'\x00\x01\x00\x00'

# Header with an empty frame_id: sec, nanosec, length 1, the terminating NUL, then
# padding to the 8-byte alignment of the uint64 sample (payload offset 16).
_DISPLACEMENT = struct.Struct('<4siiI1s3xQddd')
_ACTUATION = struct.Struct('<4siiI1s3xQddd??')
_EMPTY = b'\x00'


class DisplacementFields(NamedTuple):
    """The fields of a ``DisplacementSample``."""

    sec: int
    nanosec: int
    sample: int
    x_p: float
    x_a: float
    excitation: float


class ActuationFields(NamedTuple):
    """The fields of an ``ActuationCommand``."""

    sec: int
    nanosec: int
    sample: int
    u: float
    gain: float
    delay: float
    saturated: bool
    enabled: bool


class WireError(ValueError):
    """Bytes that are not a message of the expected type."""


def encode_displacement(sec: int, nanosec: int, sample: int, x_p: float, x_a: float,
                        excitation: float) -> bytes:
    """Serialise a ``DisplacementSample`` (empty frame_id)."""
    return _DISPLACEMENT.pack(CDR_LE, sec, nanosec, 1, _EMPTY, sample, x_p, x_a, excitation)


def encode_actuation(sec: int, nanosec: int, sample: int, u: float, gain: float,
                     delay: float, saturated: bool, enabled: bool) -> bytes:
    """Serialise an ``ActuationCommand`` (empty frame_id)."""
    return _ACTUATION.pack(CDR_LE, sec, nanosec, 1, _EMPTY, sample, u, gain, delay,
                           saturated, enabled)


def _body(data: bytes, name: str, fmt: str) -> tuple[str, int, int, int]:
    """Byte order, stamp and the payload offset of the first field after the header."""
    if len(data) < 16 or data[0] != 0 or data[1] not in (0, 1):
        msg = f'{name}: not a CDR message ({len(data)} bytes)'
        raise WireError(msg)
    order = '<' if data[1] == 1 else '>'
    sec, nanosec, length = struct.unpack_from(order + 'iiI', data, 4)
    end = 16 + length  # payload offset 12 + length; the payload starts at byte 4
    start = 4 + ((end - 4 + 7) // 8) * 8
    if len(data) < start + struct.calcsize(order + fmt):
        msg = f'{name}: {len(data)} bytes is too short'
        raise WireError(msg)
    return order, sec, nanosec, start


def decode_displacement(data: bytes) -> DisplacementFields:
    """Read a serialised ``DisplacementSample``."""
    if len(data) == _DISPLACEMENT.size and data[:4] == CDR_LE and data[12] == 1:
        fields = _DISPLACEMENT.unpack(data)
        return DisplacementFields(fields[1], fields[2], *fields[5:])
    order, sec, nanosec, start = _body(data, 'DisplacementSample', 'Qddd')
    return DisplacementFields(sec, nanosec, *struct.unpack_from(order + 'Qddd', data, start))


def decode_actuation(data: bytes) -> ActuationFields:
    """Read a serialised ``ActuationCommand``."""
    if len(data) == _ACTUATION.size and data[:4] == CDR_LE and data[12] == 1:
        fields = _ACTUATION.unpack(data)
        return ActuationFields(fields[1], fields[2], *fields[5:])
    order, sec, nanosec, start = _body(data, 'ActuationCommand', 'Qddd??')
    return ActuationFields(sec, nanosec, *struct.unpack_from(order + 'Qddd??', data, start))
