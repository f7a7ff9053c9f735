"""Topic names and QoS profiles of the node graph (one place for every node and tool).

``displacements`` and ``actuation`` carry every sample: reliable with KEEP_ALL history,
so in lockstep nothing is dropped and a slow reader slows the loop instead of losing
data. A realtime plant publishes with a bounded KEEP_LAST history instead, so that it
never blocks. ``adaptation_status`` is latched (transient local): a node that starts
late still gets the supervisor's last decision.
"""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

DISPLACEMENTS = 'displacements'  #: dr_interfaces/DisplacementSample
ACTUATION = 'actuation'  #: dr_interfaces/ActuationCommand
ADAPTATION_STATUS = 'adaptation_status'  #: dr_interfaces/AdaptationStatus
CLOCK = '/clock'  #: rosgraph_msgs/Clock, published by a lockstep plant

#: Every sample, nothing dropped (lockstep publishers, all subscribers).
SAMPLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)

#: Realtime publishers: never block the loop; keep the last second or so.
REALTIME_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)

#: The supervisor's decisions: latched, the last ones kept for late joiners.
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: /clock as rclpy's time source subscribes to it (best effort, depth 1).
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.BEST_EFFORT)


def stamp_of_sample(sample: int, sample_rate_hz: float) -> tuple[int, int]:
    """(sec, nanosec) of t_k = k / f_s, exact to the nanosecond."""
    nanoseconds = round(sample * 1.0e9 / sample_rate_hz)
    return nanoseconds // 1_000_000_000, nanoseconds % 1_000_000_000
