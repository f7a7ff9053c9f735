"""Topic names and QoS profiles of the node graph (one place for every node and tool).

``displacements`` and ``actuation`` carry every sample: reliable, with a deep KEEP_LAST
history (:data:`SAMPLE_DEPTH` samples, 100 s at 1 kHz). In lockstep nothing is dropped:
the plant waits for the controller, and a reader would have to fall that far behind to
lose a sample (the monitor and the recorder count them; the recorder, the slowest
reader, was seen ~4 s of wall time behind a 50 s run at 7x real time). KEEP_ALL would
be the literal choice, but a reader that dies without leaving (SIGKILL) stays matched
until its DDS lease ends and never acknowledges; a KEEP_ALL writer then fills up after
~5,000 samples and its publish fails, taking the plant or the controller with it. A
realtime plant uses a shorter history so it never blocks. ``adaptation_status`` is latched
(transient local): a node that starts late still gets the supervisor's last decisions.

Writers of every topic are transient local, and so are the readers of the observers
(monitor, recorder: :data:`OBSERVER_QOS`). DDS matches a writer and a reader on each side
on its own: a reader can see its writer (``get_publisher_count()``) before the writer
has matched the reader, and a volatile writer sends nothing to a reader it has not
matched. That is how the monitor lost the controller's first burst of commands
(issue 11; ``test/dr_controller/test_late_reader.py`` reproduces it). A transient-local
writer sends its history to a transient-local reader when it matches it, however late,
so an observer misses nothing the writer still holds. The loop's own readers (the
controller, the supervisor, the plant: :data:`LOOP_QOS`) stay volatile: a node that
joins or restarts must never act on samples or commands from before it started.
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

#: Samples a per-sample writer or reader keeps (100 s at 1 kHz).
SAMPLE_DEPTH = 100_000

#: Every sample: lockstep publishers, and the observers' subscriptions (a late-matched
#: observer gets what the writer holds).
SAMPLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SAMPLE_DEPTH,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: The observers' (monitor, recorder) subscriptions to the per-sample topics.
OBSERVER_QOS = SAMPLE_QOS

#: The loop's own subscriptions (controller, supervisor, plant): only samples and
#: commands from after they joined.
LOOP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SAMPLE_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)

#: Realtime publishers: never block the loop; keep the last second or so.
REALTIME_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)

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
