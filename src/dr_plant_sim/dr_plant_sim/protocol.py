"""The rig protocol: UDP datagrams between a real-time target and the ``hardware_bridge``.

Pure Python (``struct`` and ``zlib``, no ROS). Two packets, both fixed size and
little-endian, each starting with a 4-byte magic and a ``uint16`` protocol version and
ending with a CRC-32 (``zlib.crc32``) of every byte before it:

* :class:`SamplePacket`, target -> bridge, once a sample: the measured displacements
  of sample k, the target's own timestamp and the state of its actuator output.
* :class:`CommandPacket`, bridge -> target: the force answering sample k, an enable
  bit and a heartbeat counter (the target detects lost packets from its gaps).

The byte layout is documented in docs/rig.md ("Rig protocol"); :data:`SAMPLE_LAYOUT` and
:data:`COMMAND_LAYOUT` are that table in code (the tests check the two agree with the
``struct`` formats). :func:`decode_sample` / :func:`decode_command` raise
:class:`ProtocolError` (a :class:`ValueError`) whose :attr:`~ProtocolError.reason` says
what was wrong, so that a receiver can count malformed packets by kind and drop them.
"""

from __future__ import annotations

import enum
import math
import struct
import zlib
from typing import NamedTuple

#: Version of the protocol described here; a packet of another version is rejected.
PROTOCOL_VERSION = 1
SAMPLE_MAGIC = b'DRSP'  #: first 4 bytes of a SamplePacket
COMMAND_MAGIC = b'DRCP'  #: first 4 bytes of a CommandPacket
#: ``command_sequence`` of a SamplePacket when no command has been applied yet.
NO_COMMAND = 2**64 - 1

_UINT64_MAX = 2**64 - 1
_UINT32_MAX = 2**32 - 1
_UINT16_MAX = 2**16 - 1

# magic, version, flags | sequence, timestamp_ns | x_p, x_a, excitation |
# command_sequence, u_applied | crc32
_SAMPLE_BODY = struct.Struct('<4sHHQQdddQd')
# magic, version, flags | sequence | u | heartbeat | crc32
_COMMAND_BODY = struct.Struct('<4sHHQdI')
_CRC = struct.Struct('<I')
_HEADER = struct.Struct('<4sH')

SAMPLE_SIZE = _SAMPLE_BODY.size + _CRC.size  #: bytes of a SamplePacket (68)
COMMAND_SIZE = _COMMAND_BODY.size + _CRC.size  #: bytes of a CommandPacket (32)
#: Largest datagram either side needs to receive (a bigger one is malformed anyway).
MAX_DATAGRAM = 2048
#: Receive buffer both ends ask for [bytes]: about 1 s of packets at 1 kHz (the kernel
#: counts ~1 kB a datagram), so a receiver stalled for a moment loses nothing. The
#: kernel caps it at net.core.rmem_max (4 MB on the project's machines).
RECEIVE_BUFFER = 1 << 20


class SampleFlag(enum.IntFlag):
    """Bits of ``SamplePacket.flags``.

    They describe the target's actuator output over the interval that ended at this
    sample, and the state of the run.
    """

    NONE = 0
    #: The output came from an enabled command (not zeroed).
    ACTUATOR_ENABLED = 1 << 0
    #: The target's watchdog zeroed the output: no valid command for its timeout.
    WATCHDOG_TRIPPED = 1 << 1
    #: The command answering the previous sample had not arrived at this sample's tick:
    #: the last command was held (or zero, if disabled or the watchdog tripped).
    COMMAND_MISSED = 1 << 2
    #: The actuator clipped the force to its limit.
    SATURATED = 1 << 3
    #: The last sample of the run: the target stops after it (not a loss).
    LAST = 1 << 4


class CommandFlag(enum.IntFlag):
    """Bits of ``CommandPacket.flags``."""

    NONE = 0
    #: Output ``u``; clear: output zero whatever ``u`` says.
    ENABLE = 1 << 0
    #: Sent by the bridge on its own because the controller's commands stopped
    #: (``u = 0``, ENABLE clear): a keep-alive, not an answer to ``sequence``.
    BRIDGE_TIMEOUT = 1 << 1


class Reason(enum.Enum):
    """Why a datagram was rejected (the counters of the receivers use the values)."""

    SHORT = 'short'  #: fewer bytes than magic and version
    BAD_MAGIC = 'bad_magic'  #: not this kind of packet (or not ours at all)
    WRONG_VERSION = 'wrong_version'  #: another protocol version
    WRONG_LENGTH = 'wrong_length'  #: magic and version fine, size not the fixed one
    BAD_CHECKSUM = 'bad_checksum'  #: CRC-32 mismatch
    NOT_FINITE = 'not_finite'  #: NaN or infinity where a number is required
    OUT_OF_RANGE = 'out_of_range'  #: an integer field does not fit (encoding only)


class ProtocolError(ValueError):
    """A packet could not be encoded or decoded; :attr:`reason` says why."""

    def __init__(self, reason: Reason, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class SamplePacket(NamedTuple):
    """Target -> bridge: the measurement of one sample."""

    sequence: int  #: sample index k since the start of the run (uint64)
    timestamp_ns: int  #: target time of the sample since its start [ns] (uint64)
    x_p: float  #: measured primary displacement [m] (finite)
    x_a: float  #: measured absorber displacement [m] (finite)
    excitation: float = math.nan  #: excitation force [N]; NaN if unknown (finite or NaN)
    flags: SampleFlag = SampleFlag.NONE  #: :class:`SampleFlag` bits
    #: Sequence answered by the command output over the interval ending at this sample;
    #: :data:`NO_COMMAND` if none yet.
    command_sequence: int = NO_COMMAND
    u_applied: float = 0.0  #: force the target commanded over that interval [N] (finite)


class CommandPacket(NamedTuple):
    """Bridge -> target: the force answering one sample."""

    sequence: int  #: sample index k this command answers (uint64)
    u: float  #: commanded actuator force [N] (finite)
    heartbeat: int  #: counter of the sender, +1 per packet, wraps at 2**32 (uint32)
    flags: CommandFlag = CommandFlag.ENABLE  #: :class:`CommandFlag` bits


#: The README's table: (offset, struct type, field, unit) of each part of a packet.
SAMPLE_LAYOUT: tuple[tuple[int, str, str, str], ...] = (
    (0, 'char[4]', 'magic = "DRSP"', ''),
    (4, 'uint16', 'version = 1', ''),
    (6, 'uint16', 'flags (SampleFlag)', 'bits'),
    (8, 'uint64', 'sequence (sample index k)', ''),
    (16, 'uint64', 'timestamp_ns (target time since start)', 'ns'),
    (24, 'float64', 'x_p', 'm'),
    (32, 'float64', 'x_a', 'm'),
    (40, 'float64', 'excitation (NaN = unknown)', 'N'),
    (48, 'uint64', 'command_sequence (2**64-1 = none)', ''),
    (56, 'float64', 'u_applied', 'N'),
    (64, 'uint32', 'crc32 of bytes 0..63', ''),
)
COMMAND_LAYOUT: tuple[tuple[int, str, str, str], ...] = (
    (0, 'char[4]', 'magic = "DRCP"', ''),
    (4, 'uint16', 'version = 1', ''),
    (6, 'uint16', 'flags (CommandFlag)', 'bits'),
    (8, 'uint64', 'sequence (sample answered)', ''),
    (16, 'float64', 'u', 'N'),
    (24, 'uint32', 'heartbeat', ''),
    (28, 'uint32', 'crc32 of bytes 0..27', ''),
)


def _check_uint(name: str, value: int, largest: int) -> int:
    if not (isinstance(value, int) and 0 <= value <= largest):
        msg = f'{name} must be an integer in [0, {largest}] (got {value!r})'
        raise ProtocolError(Reason.OUT_OF_RANGE, msg)
    return value


def _check_finite(kind: str, name: str, value: float) -> None:
    if not math.isfinite(value):
        msg = f'{kind}: {name} must be a finite number (got {value!r})'
        raise ProtocolError(Reason.NOT_FINITE, msg)


def encode_sample(packet: SamplePacket) -> bytes:
    """Encode a :class:`SamplePacket` into its 68 bytes.

    Raises
    ------
    ProtocolError
        An integer field does not fit its type, or x_p, x_a or u_applied is not
        finite (excitation may be NaN, not infinite).
    """
    (sequence, timestamp, x_p, x_a, excitation, flags, command_sequence, u_applied) = packet
    x_p, x_a, excitation, u_applied = float(x_p), float(x_a), float(excitation), float(u_applied)
    _check_finite('sample packet', 'x_p', x_p)
    _check_finite('sample packet', 'x_a', x_a)
    _check_finite('sample packet', 'u_applied', u_applied)
    if math.isinf(excitation):
        _check_finite('sample packet', 'excitation', excitation)
    try:
        body = _SAMPLE_BODY.pack(SAMPLE_MAGIC, PROTOCOL_VERSION, flags, sequence, timestamp,
                                 x_p, x_a, excitation, command_sequence, u_applied)
    except struct.error:
        _check_uint('flags', int(flags), _UINT16_MAX)
        _check_uint('sequence', sequence, _UINT64_MAX)
        _check_uint('timestamp_ns', timestamp, _UINT64_MAX)
        _check_uint('command_sequence', command_sequence, _UINT64_MAX)
        raise
    return body + _CRC.pack(zlib.crc32(body))


def encode_command(packet: CommandPacket) -> bytes:
    """Encode a :class:`CommandPacket` into its 32 bytes.

    Raises
    ------
    ProtocolError
        An integer field does not fit its type, or u is not finite.
    """
    sequence, u, heartbeat, flags = packet
    u = float(u)
    _check_finite('command packet', 'u', u)
    try:
        body = _COMMAND_BODY.pack(COMMAND_MAGIC, PROTOCOL_VERSION, flags, sequence, u,
                                  heartbeat)
    except struct.error:
        _check_uint('flags', int(flags), _UINT16_MAX)
        _check_uint('sequence', sequence, _UINT64_MAX)
        _check_uint('heartbeat', heartbeat, _UINT32_MAX)
        raise
    return body + _CRC.pack(zlib.crc32(body))


def _check_frame(kind: str, data: bytes | bytearray | memoryview, magic: bytes,
                 size: int) -> None:
    """Magic, version, size and checksum of a datagram, in that order."""
    length = len(data)
    if length < _HEADER.size:
        msg = f'{kind}: short datagram ({length} bytes; at least {_HEADER.size} needed)'
        raise ProtocolError(Reason.SHORT, msg)
    found, version = _HEADER.unpack_from(data)
    if found != magic:
        msg = f'{kind}: bad magic {bytes(found)!r} (expected {magic!r})'
        raise ProtocolError(Reason.BAD_MAGIC, msg)
    if version != PROTOCOL_VERSION:
        msg = f'{kind}: protocol version {version} (this end speaks {PROTOCOL_VERSION})'
        raise ProtocolError(Reason.WRONG_VERSION, msg)
    if length != size:
        msg = f'{kind}: wrong length {length} bytes (expected {size})'
        raise ProtocolError(Reason.WRONG_LENGTH, msg)
    (crc,) = _CRC.unpack_from(data, size - _CRC.size)
    actual = zlib.crc32(memoryview(data)[: size - _CRC.size])
    if crc != actual:
        msg = f'{kind}: bad checksum 0x{crc:08x} (computed 0x{actual:08x})'
        raise ProtocolError(Reason.BAD_CHECKSUM, msg)


def decode_sample(data: bytes | bytearray | memoryview) -> SamplePacket:
    """Parse a datagram as a :class:`SamplePacket`.

    Unknown flag bits are kept (a newer sender may set them).

    Raises
    ------
    ProtocolError
        Short, bad magic, wrong version, wrong length, bad checksum, or a NaN or
        infinity in x_p, x_a, u_applied (or an infinite excitation).
    """
    _check_frame('sample packet', data, SAMPLE_MAGIC, SAMPLE_SIZE)
    (_, _, flags, sequence, timestamp, x_p, x_a, excitation, command_sequence,
     u_applied) = _SAMPLE_BODY.unpack_from(data)
    if not (math.isfinite(x_p) and math.isfinite(x_a) and math.isfinite(u_applied)
            and not math.isinf(excitation)):
        values = {'x_p': x_p, 'x_a': x_a, 'excitation': excitation, 'u_applied': u_applied}
        bad = ', '.join(f'{k} = {v!r}' for k, v in values.items()
                        if not math.isfinite(v) and not (k == 'excitation' and math.isnan(v)))
        msg = f'sample packet {sequence}: not a finite number: {bad}'
        raise ProtocolError(Reason.NOT_FINITE, msg)
    return SamplePacket(sequence, timestamp, x_p, x_a, excitation, SampleFlag(flags),
                        command_sequence, u_applied)


def decode_command(data: bytes | bytearray | memoryview) -> CommandPacket:
    """Parse a datagram as a :class:`CommandPacket`.

    Raises
    ------
    ProtocolError
        Short, bad magic, wrong version, wrong length, bad checksum, or u not finite.
    """
    _check_frame('command packet', data, COMMAND_MAGIC, COMMAND_SIZE)
    _, _, flags, sequence, u, heartbeat = _COMMAND_BODY.unpack_from(data)
    if not math.isfinite(u):
        msg = f'command packet {sequence}: u must be a finite number (got {u!r})'
        raise ProtocolError(Reason.NOT_FINITE, msg)
    return CommandPacket(sequence, u, heartbeat, CommandFlag(flags))
