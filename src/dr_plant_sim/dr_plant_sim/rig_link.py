"""Bookkeeping of the bridge side of the rig link (no ROS): settings and counters.

:class:`HardwareBridgeConfig` holds the ``hardware_bridge`` node's parameters (names,
defaults, ranges and units: the node declares them from here). :class:`SampleTracker`
sorts every received datagram into published / lost / late / out-of-order / malformed
and measures how long the bridge takes from a sample to the command that answers it.
"""

from __future__ import annotations

import ipaddress
import math
from collections.abc import Sequence
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from .protocol import ProtocolError, SampleFlag, SamplePacket, decode_sample

Port = Annotated[int, Field(ge=0, le=65535)]
Seconds = Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False)]

#: Receive times of this many recent samples are kept to match commands to them.
_RING = 1 << 14


class HardwareBridgeConfig(BaseModel):
    """Parameters of the ``hardware_bridge`` node (SI units; wall-clock seconds)."""

    model_config = ConfigDict(frozen=True, extra='forbid')

    #: IPv4 address of the target (commands go there).
    target_address: str = Field(
        '127.0.0.1', description='IPv4 address of the target; command packets go there')
    #: UDP port of the target's command socket; 0: answer to where the samples come from.
    target_port: Port = Field(
        47001,
        description='UDP port of the target for command packets; 0 = reply to '
                    'the sender of the samples')
    #: IPv4 address the bridge receives samples on.
    listen_address: str = Field(
        '127.0.0.1', description='IPv4 address the sample packets are received on')
    #: UDP port the bridge receives samples on (0: any free port, see the log).
    listen_port: Port = Field(
        47000, description='UDP port the sample packets are received on; 0 = any free port')
    #: No ActuationCommand for this long [s]: keep-alives with u = 0, enable clear.
    command_timeout: Seconds = Field(
        0.05,
        description='[s] without an ActuationCommand: send u = 0 keep-alives '
                    'with enable clear')
    #: Keep-alive period while commands are missing [s].
    keepalive_period: Seconds = Field(
        0.02, description='[s] between keep-alives while commands are missing')
    #: No SamplePacket for this long [s]: the link is reported lost (diagnostics ERROR).
    sample_timeout: Seconds = Field(
        0.5, description='[s] without a sample packet: report the link lost')
    #: f_s [Hz]: a sample more than one period later than the fastest transit is late.
    sample_rate_hz: Annotated[float, Field(gt=0.0, le=1.0e6, allow_inf_nan=False)] = Field(
        1000.0, description='[Hz] sample rate of the target (late-sample threshold = 1/rate)')
    #: How the socket is read: a reader thread that publishes (thread), a reader thread
    #: that wakes the executor through a guard condition (guard), or an executor timer
    #: draining the non-blocking socket every poll_period (timer).
    io_mode: Literal['thread', 'guard', 'timer'] = Field(
        'thread', description='thread | guard | timer: how the socket is read (see docs/rig.md)')
    #: Timer period of io_mode timer [s].
    poll_period: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = Field(
        0.0002, description='[s] timer period of io_mode timer')
    #: Period of the diagnostics on ``diagnostics`` [s].
    diagnostics_period: Seconds = Field(
        1.0, description='[s] between DiagnosticArray messages on diagnostics')
    #: Send nothing to the target (no keep-alive, so a target waiting for the bridge
    #: does not start) until ``displacements`` has this many matched subscriptions and
    #: ``actuation`` a matched publisher; 0: do not wait.
    expected_subscribers: Annotated[int, Field(ge=0, le=100)] = Field(
        0,
        description='send nothing to the target until displacements has this '
                    'many subscribers and actuation a publisher (0 = do not wait)')
    #: Exit (code 0) once the target's last sample (flag LAST) has been answered.
    exit_when_done: bool = Field(
        False, description='exit once the last sample of the target is answered')
    #: A lifecycle (managed) node: it starts unconfigured and waits for configure and
    #: activate (``dr-experiment --plant rig`` sends them); true: both at start.
    autostart: bool = Field(
        False, description='configure and activate at start (else wait for the lifecycle '
                           'transitions, as dr-experiment sends them)')
    #: In a rig loop: samples and commands waiting for the executor to publish them on
    #: displacements and actuation; a sample that finds the queue full is not published
    #: (counted, reported in the diagnostics), the loop never waits.
    observer_queue: Annotated[int, Field(ge=16, le=1_000_000)] = Field(
        60_000,
        description='in a rig loop: samples (with their commands) queued for publishing; '
                    'full = not published, counted')
    #: In a rig loop: period of the executor timer that publishes the queued samples [s].
    observer_period: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = Field(
        0.005, description='[s] in a rig loop: how often the queued samples are published')

    @field_validator('target_address', 'listen_address')
    @classmethod
    def _ipv4(cls, value: str) -> str:
        try:
            ipaddress.IPv4Address(value)
        except ValueError as err:
            msg = f'must be an IPv4 address such as 127.0.0.1 (got {value!r})'
            raise ValueError(msg) from err
        return value

    @property
    def sample_period(self) -> float:
        """T = 1 / sample_rate_hz [s]."""
        return 1.0 / self.sample_rate_hz


#: Parameters that cannot change while the node runs (sockets and threads use them).
READ_ONLY = ('target_address', 'listen_address', 'listen_port', 'io_mode', 'poll_period',
             'diagnostics_period', 'expected_subscribers', 'autostart', 'observer_queue',
             'observer_period')


def quantile(ordered: Sequence[int], q: float) -> int:
    """Return the q-quantile of sorted values: the smallest with at least q of them at or below."""
    return ordered[min(len(ordered) - 1, math.ceil(q * len(ordered)) - 1)]


def quantiles_us(values_ns: list[int]) -> tuple[float, float, float]:
    """p50, p99 and max of nanosecond values, in microseconds (NaN if empty)."""
    if not values_ns:
        return math.nan, math.nan, math.nan
    ordered = sorted(values_ns)
    return quantile(ordered, 0.5) * 1e-3, quantile(ordered, 0.99) * 1e-3, ordered[-1] * 1e-3


class SampleTracker:
    """Sorts the datagrams of the target and times the answers to them.

    Parameters
    ----------
    sample_period_ns : int
        T [ns]; a sample whose transit (local receive time minus target timestamp) is
        more than T above the smallest transit seen is counted late. The target's clock
        and ours are assumed to run at the same rate (drift shows up as lateness).
    """

    def __init__(self, sample_period_ns: int) -> None:
        self.period_ns = int(sample_period_ns)
        self.received = 0  #: valid sample packets
        self.published = 0  #: valid, in order: handed on
        self.lost = 0  #: sequence numbers skipped (never arrived before a newer one)
        self.out_of_order = 0  #: older than the newest one (dropped)
        self.duplicate = 0  #: the newest one again (dropped)
        self.late = 0  #: in order but delayed by more than one period
        self.malformed: dict[str, int] = {}  #: by protocol.Reason value
        self.target_watchdog = 0  #: samples flagged WATCHDOG_TRIPPED by the target
        self.target_missed = 0  #: samples flagged COMMAND_MISSED by the target
        self.commands_sent = 0  #: answers forwarded
        self.commands_stale = 0  #: answers to a sample older than the newest one
        self.newest = -1  #: newest sequence accepted
        self.last_answered = -1  #: sequence of the newest command forwarded
        self.finished = False  #: the target sent its LAST sample
        self._min_transit: int | None = None
        self._rx_ns = [0] * _RING
        self._latencies: list[int] = []

    def accept(self, data: bytes, now_ns: int) -> SamplePacket | None:
        """Decode and classify one datagram; return the packet if it is to be published."""
        try:
            packet = decode_sample(data)
        except ProtocolError as err:
            key = err.reason.value
            self.malformed[key] = self.malformed.get(key, 0) + 1
            return None
        self.received += 1
        seq = packet.sequence
        newest = self.newest
        if seq <= newest:
            if seq == newest:
                self.duplicate += 1
            else:
                self.out_of_order += 1
            return None
        if newest >= 0:  # (joining a running target: the samples before are not losses)
            self.lost += seq - newest - 1
        self.newest = seq
        transit = now_ns - packet.timestamp_ns
        if self._min_transit is None or transit < self._min_transit:
            self._min_transit = transit
        elif transit - self._min_transit > self.period_ns:
            self.late += 1
        flags = packet.flags
        if flags & SampleFlag.WATCHDOG_TRIPPED:
            self.target_watchdog += 1
        if flags & SampleFlag.COMMAND_MISSED:
            self.target_missed += 1
        if flags & SampleFlag.LAST:
            self.finished = True
        self._rx_ns[seq % _RING] = now_ns
        self.published += 1
        return packet

    def answered(self, sequence: int, now_ns: int) -> None:
        """Note that the command answering ``sequence`` was sent at ``now_ns``."""
        self.commands_sent += 1
        self.last_answered = max(self.last_answered, sequence)
        if sequence < self.newest:
            self.commands_stale += 1
        if self.newest - _RING < sequence <= self.newest:
            self._latencies.append(now_ns - self._rx_ns[sequence % _RING])

    def take_latencies(self) -> list[int]:
        """Sample-in to command-out times [ns] since the last call (and forget them)."""
        values, self._latencies = self._latencies, []
        return values
