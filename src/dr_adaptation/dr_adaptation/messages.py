"""Conversions between the supervisor's decisions and ``AdaptationStatus`` messages.

Used by the supervisor node (to publish), by ``dr-experiment`` (to rebuild the
decisions from what went over the topic) and by the bag tools. The conversion is
exact: every field of a :class:`~dr_adaptation.supervisor.Decision` survives it.
"""

from __future__ import annotations

import math
from typing import Any

from dr_common.messages import EVENT_CORRECTION, EVENT_DR_ON, EVENT_MONITOR, EVENT_START
from dr_common.stamps import stamp_of_sample

from .supervisor import Decision, EventKind, State

#: EventKind <-> AdaptationStatus.EVENT_* (EVENT_START has no Decision).
EVENT_CODES = {EventKind.MONITOR: EVENT_MONITOR, EventKind.DR_ON: EVENT_DR_ON,
               EventKind.CORRECTION: EVENT_CORRECTION}
EVENT_KINDS = {code: kind for kind, code in EVENT_CODES.items()}


def decision_to_status(decision: Decision, sample_rate_hz: float, message_type: Any) -> Any:
    """Build an ``AdaptationStatus`` (of ``message_type``) for one decision, stamped t_sample."""
    msg = message_type()
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_of_sample(decision.sample,
                                                                     sample_rate_hz)
    msg.step = decision.step
    msg.state = int(decision.state)
    msg.reason = decision.reason
    msg.sample = decision.sample
    msg.next_event_sample = decision.next_event_sample
    msg.event = EVENT_CODES[decision.kind]
    msg.pair_changed = decision.pair_changed
    msg.enabled = decision.enabled
    msg.k_hat, msg.c_hat = decision.k_hat, decision.c_hat
    msg.dk, msg.dc = decision.dk, decision.dc
    msg.gain, msg.delay = decision.gain, decision.delay
    msg.g_re, msg.g_im = decision.g_measured.real, decision.g_measured.imag
    msg.rms_x_p, msg.rms_x_a = decision.rms_x_p, decision.rms_x_a
    msg.frequency_hz = decision.frequency_hz
    msg.frequency_std_hz = decision.frequency_std_hz
    msg.frequency_rate_hz_per_s = decision.frequency_rate_hz_per_s
    return msg


def start_status(next_event_sample: int, state: State, reason: str, message_type: Any,
                 **fields: float) -> Any:
    """Build the status a supervisor publishes when it (re)starts, before it used any data."""
    msg = message_type()
    msg.state = int(state)
    msg.reason = reason
    msg.next_event_sample = next_event_sample
    msg.event = EVENT_START
    msg.enabled = True
    for name in ('dk', 'dc', 'g_re', 'g_im', 'rms_x_p', 'rms_x_a', 'frequency_std_hz',
                 'frequency_rate_hz_per_s'):
        setattr(msg, name, math.nan)
    for name, value in fields.items():
        setattr(msg, name, value)
    return msg


def status_to_decision(msg: Any, sample_rate_hz: float) -> Decision | None:
    """Return the decision a status reports (None for a start status)."""
    if msg.event == EVENT_START:
        return None
    return Decision(
        sample=int(msg.sample), time=int(msg.sample) / sample_rate_hz,
        kind=EVENT_KINDS[int(msg.event)], state=State(int(msg.state)), reason=str(msg.reason),
        step=int(msg.step), gain=float(msg.gain), delay=float(msg.delay),
        enabled=bool(msg.enabled), pair_changed=bool(msg.pair_changed),
        k_hat=float(msg.k_hat), c_hat=float(msg.c_hat), dk=float(msg.dk), dc=float(msg.dc),
        g_measured=complex(float(msg.g_re), float(msg.g_im)), rms_x_p=float(msg.rms_x_p),
        rms_x_a=float(msg.rms_x_a), frequency_hz=float(msg.frequency_hz),
        next_event_sample=int(msg.next_event_sample),
        frequency_std_hz=float(getattr(msg, 'frequency_std_hz', math.nan)),
        frequency_rate_hz_per_s=float(getattr(msg, 'frequency_rate_hz_per_s', math.nan)))
