"""The topic table as the nodes use it: the names, and rclpy QoS profiles.

The profiles are built from the specs of :mod:`dr_common.topics` (see there for why
each topic has its QoS).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from dr_common import topics
from dr_common.topics import (
    ACTUATION,
    ADAPTATION_STATUS,
    CLOCK,
    DIAGNOSTICS,
    DISPLACEMENTS,
    PARAMETER_EVENTS,
    SAFETY_STOP_PENDING,
    QosSpec,
)

__all__ = [
    'ACTUATION', 'ADAPTATION_STATUS', 'CLOCK', 'CLOCK_QOS', 'DIAGNOSTICS', 'DIAGNOSTICS_QOS',
    'DISPLACEMENTS', 'LOOP_QOS', 'OBSERVER_QOS', 'PARAMETER_EVENTS', 'REALTIME_QOS',
    'SAFETY_STOP_PENDING', 'SAMPLE_QOS', 'STATUS_QOS', 'STOP_PENDING_QOS', 'profile',
]

_HISTORY = {topics.History.KEEP_LAST: HistoryPolicy.KEEP_LAST,
            topics.History.KEEP_ALL: HistoryPolicy.KEEP_ALL}
_RELIABILITY = {topics.Reliability.RELIABLE: ReliabilityPolicy.RELIABLE,
                topics.Reliability.BEST_EFFORT: ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {topics.Durability.VOLATILE: DurabilityPolicy.VOLATILE,
               topics.Durability.TRANSIENT_LOCAL: DurabilityPolicy.TRANSIENT_LOCAL}


def profile(spec: QosSpec) -> QoSProfile:
    """Return the rclpy profile of a QoS spec (rmw's defaults for what the spec leaves out)."""
    return QoSProfile(history=_HISTORY[spec.history], depth=spec.depth,
                      reliability=_RELIABILITY[spec.reliability],
                      durability=_DURABILITY[spec.durability])


SAMPLE_QOS = profile(topics.SAMPLE_QOS)
OBSERVER_QOS = profile(topics.OBSERVER_QOS)
LOOP_QOS = profile(topics.LOOP_QOS)
REALTIME_QOS = profile(topics.REALTIME_QOS)
STATUS_QOS = profile(topics.STATUS_QOS)
STOP_PENDING_QOS = profile(topics.STOP_PENDING_QOS)
CLOCK_QOS = profile(topics.CLOCK_QOS)
DIAGNOSTICS_QOS = profile(topics.DIAGNOSTICS_QOS)
