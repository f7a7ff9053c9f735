"""The rig protocol: round trips, the documented layout, and every kind of bad datagram."""

from __future__ import annotations

import math
import struct
import subprocess
import sys
import zlib

import pytest
from dr_plant_sim.protocol import (
    COMMAND_LAYOUT,
    COMMAND_SIZE,
    NO_COMMAND,
    PROTOCOL_VERSION,
    SAMPLE_LAYOUT,
    SAMPLE_SIZE,
    CommandFlag,
    CommandPacket,
    ProtocolError,
    Reason,
    SampleFlag,
    SamplePacket,
    decode_command,
    decode_sample,
    encode_command,
    encode_sample,
)
from hypothesis import given
from hypothesis import strategies as st

uint64 = st.integers(min_value=0, max_value=2**64 - 1)
uint32 = st.integers(min_value=0, max_value=2**32 - 1)
uint16 = st.integers(min_value=0, max_value=2**16 - 1)
finite = st.floats(allow_nan=False, allow_infinity=False)
samples = st.builds(SamplePacket, uint64, uint64, finite, finite,
                    st.one_of(finite, st.just(math.nan)), uint16.map(SampleFlag), uint64,
                    finite)
commands = st.builds(CommandPacket, uint64, finite, uint32, uint16.map(CommandFlag))


def same(a: tuple[object, ...], b: tuple[object, ...]) -> bool:
    """Field-wise equality where NaN equals NaN (and -0.0 keeps its sign)."""
    return all(
        (isinstance(x, float) and isinstance(y, float)
         and (math.isnan(x) and math.isnan(y) or struct.pack('<d', x) == struct.pack('<d', y)))
        or x == y for x, y in zip(a, b, strict=True))


def sealed(body: bytes) -> bytes:
    """``body`` with its CRC-32 appended, as a sender would."""
    return body + struct.pack('<I', zlib.crc32(body))


def sample_bytes(**fields: object) -> bytes:
    """Lay out a SamplePacket by hand (the offsets of the table in docs/rig.md)."""
    values = {'magic': b'DRSP', 'version': PROTOCOL_VERSION, 'flags': 0, 'sequence': 7,
              'timestamp': 7_000_000, 'x_p': 1e-6, 'x_a': -2e-6, 'excitation': 0.5,
              'command': 6, 'u': 0.25}
    values.update(fields)
    return sealed(struct.pack('<4sHHQQdddQd', *values.values()))


def command_bytes(**fields: object) -> bytes:
    values = {'magic': b'DRCP', 'version': PROTOCOL_VERSION, 'flags': 1, 'sequence': 7,
              'u': 0.25, 'heartbeat': 3}
    values.update(fields)
    return sealed(struct.pack('<4sHHQdI', *values.values()))


# -- round trips -----------------------------------------------------------------------


@given(samples)
def test_sample_round_trip(packet: SamplePacket) -> None:
    data = encode_sample(packet)
    assert len(data) == SAMPLE_SIZE == 68
    assert same(decode_sample(data), packet)


@given(commands)
def test_command_round_trip(packet: CommandPacket) -> None:
    data = encode_command(packet)
    assert len(data) == COMMAND_SIZE == 32
    assert same(decode_command(data), packet)


def test_the_documented_layout_is_the_encoding() -> None:
    """The table in docs/rig.md (SAMPLE_LAYOUT / COMMAND_LAYOUT) against bytes built by hand."""
    packet = SamplePacket(7, 7_000_000, 1e-6, -2e-6, 0.5, SampleFlag(0), 6, 0.25)
    assert encode_sample(packet) == sample_bytes()
    assert encode_command(CommandPacket(7, 0.25, 3)) == command_bytes()
    sizes = {'char[4]': 4, 'uint16': 2, 'uint32': 4, 'uint64': 8, 'float64': 8}
    for layout, total in ((SAMPLE_LAYOUT, SAMPLE_SIZE), (COMMAND_LAYOUT, COMMAND_SIZE)):
        offset = 0
        for at, kind, _, _ in layout:
            assert at == offset
            offset += sizes[kind]
        assert offset == total


def test_defaults_and_unknown_flag_bits() -> None:
    packet = decode_sample(encode_sample(SamplePacket(0, 0, 0.0, 0.0)))
    assert math.isnan(packet.excitation)
    assert packet.command_sequence == NO_COMMAND
    assert packet.flags == SampleFlag.NONE
    # A newer sender's extra bits survive (and do not raise).
    assert int(decode_command(command_bytes(flags=0x8001)).flags) == 0x8001
    assert decode_command(command_bytes(flags=3)).flags == (CommandFlag.ENABLE
                                                           | CommandFlag.BRIDGE_TIMEOUT)


# -- malformed datagrams -----------------------------------------------------------------


def reason_of(decode: object, data: bytes) -> Reason:
    with pytest.raises(ProtocolError) as info:
        decode(data)  # type: ignore[operator]
    assert isinstance(info.value, ValueError)
    assert str(info.value)  # a message that says what was wrong
    return info.value.reason


@pytest.mark.parametrize('length', [0, 1, 5])
def test_short(length: int) -> None:
    assert reason_of(decode_sample, sample_bytes()[:length]) is Reason.SHORT
    assert reason_of(decode_command, command_bytes()[:length]) is Reason.SHORT


def test_bad_magic_names_what_came() -> None:
    # A command sent to the sample port (and vice versa) is not taken for a sample.
    assert reason_of(decode_sample, command_bytes()) is Reason.BAD_MAGIC
    assert reason_of(decode_command, sample_bytes()) is Reason.BAD_MAGIC
    with pytest.raises(ProtocolError, match="bad magic b'DRCP'"):
        decode_sample(command_bytes())


def test_wrong_version() -> None:
    data = sample_bytes(version=PROTOCOL_VERSION + 1)
    assert reason_of(decode_sample, data) is Reason.WRONG_VERSION
    with pytest.raises(ProtocolError, match=f'version {PROTOCOL_VERSION + 1}'):
        decode_sample(data)
    assert reason_of(decode_command, command_bytes(version=0)) is Reason.WRONG_VERSION


@pytest.mark.parametrize('change', [-1, 1, 100])
def test_wrong_length(change: int) -> None:
    data = sample_bytes()
    wrong = data[:change] if change < 0 else data + b'\x00' * change
    assert reason_of(decode_sample, wrong) is Reason.WRONG_LENGTH
    command = command_bytes()
    wrong = command[:change] if change < 0 else command + b'\x00' * change
    assert reason_of(decode_command, wrong) is Reason.WRONG_LENGTH


@given(st.integers(min_value=6 * 8, max_value=SAMPLE_SIZE * 8 - 1))
def test_any_flipped_bit_after_the_version_is_caught(bit: int) -> None:
    """CRC-32 detects every single-bit error (magic and version are checked first)."""
    data = bytearray(sample_bytes())
    data[bit // 8] ^= 1 << (bit % 8)
    assert reason_of(decode_sample, bytes(data)) is Reason.BAD_CHECKSUM


def test_bad_checksum() -> None:
    data = bytearray(command_bytes())
    data[20] ^= 0x40  # a bit of u
    assert reason_of(decode_command, bytes(data)) is Reason.BAD_CHECKSUM


@pytest.mark.parametrize('field', ['x_p', 'x_a', 'u'])
@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf])
def test_not_finite_sample_values(field: str, value: float) -> None:
    data = sample_bytes(**{field: value})  # checksum correct: the values are the problem
    assert reason_of(decode_sample, data) is Reason.NOT_FINITE
    with pytest.raises(ProtocolError, match=field if field != 'u' else 'u_applied'):
        decode_sample(data)


def test_excitation_may_be_nan_not_infinite() -> None:
    assert math.isnan(decode_sample(sample_bytes(excitation=math.nan)).excitation)
    assert reason_of(decode_sample, sample_bytes(excitation=math.inf)) is Reason.NOT_FINITE


@pytest.mark.parametrize('value', [math.nan, math.inf])
def test_not_finite_command(value: float) -> None:
    assert reason_of(decode_command, command_bytes(u=value)) is Reason.NOT_FINITE


@given(st.binary(max_size=200))
def test_random_bytes_never_raise_anything_else(data: bytes) -> None:
    for decode in (decode_sample, decode_command):
        try:
            decode(data)
        except ProtocolError:
            pass


def test_encoding_refuses_what_cannot_be_sent() -> None:
    with pytest.raises(ProtocolError) as info:
        encode_command(CommandPacket(1, math.nan, 0))
    assert info.value.reason is Reason.NOT_FINITE
    with pytest.raises(ProtocolError) as info:
        encode_sample(SamplePacket(1, 0, math.inf, 0.0))
    assert info.value.reason is Reason.NOT_FINITE
    with pytest.raises(ProtocolError) as info:
        encode_sample(SamplePacket(-1, 0, 0.0, 0.0))
    assert info.value.reason is Reason.OUT_OF_RANGE
    with pytest.raises(ProtocolError) as info:
        encode_command(CommandPacket(1, 0.0, 2**32))
    assert info.value.reason is Reason.OUT_OF_RANGE


def test_the_rig_side_is_ros_free() -> None:
    """Protocol, emulator and link bookkeeping import with rclpy blocked."""
    code = ("import sys; sys.modules['rclpy'] = None; "
            'import dr_plant_sim.protocol, dr_plant_sim.rig_emulator, dr_plant_sim.rig_link')
    subprocess.run([sys.executable, '-c', code], check=True, timeout=60)
