"""The topic table of the node graph: names, message types and QoS as plain data (no ROS).

One place for every node and tool. The nodes get rclpy ``QoSProfile`` objects built from
these specs in :mod:`dr_common.ros.topics`; the bag tools build rosbags ``Qos`` records
from the same specs (:mod:`dr_adaptation.recording.typestore`), so a bag stores the QoS
the publishers offer without importing rclpy.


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

import enum
from typing import NamedTuple


class History(enum.StrEnum):
    """DDS history kind (the words ``ros2 topic info -v`` and rosbag2 use)."""

    KEEP_LAST = 'keep_last'
    KEEP_ALL = 'keep_all'


class Reliability(enum.StrEnum):
    """DDS reliability kind."""

    RELIABLE = 'reliable'
    BEST_EFFORT = 'best_effort'


class Durability(enum.StrEnum):
    """DDS durability kind."""

    VOLATILE = 'volatile'
    TRANSIENT_LOCAL = 'transient_local'


class QosSpec(NamedTuple):
    """The QoS policies this project sets.

    The rest are rmw's defaults: infinite deadline and lifespan, automatic liveliness.
    """

    history: History
    depth: int
    reliability: Reliability
    durability: Durability


DISPLACEMENTS = 'displacements'  #: dr_interfaces/DisplacementSample
ACTUATION = 'actuation'  #: dr_interfaces/ActuationCommand
ADAPTATION_STATUS = 'adaptation_status'  #: dr_interfaces/AdaptationStatus
CLOCK = '/clock'  #: rosgraph_msgs/Clock, published by a lockstep plant
PARAMETER_EVENTS = '/parameter_events'  #: rcl_interfaces/ParameterEvent, every node's
DIAGNOSTICS = 'diagnostics'  #: diagnostic_msgs/DiagnosticArray, hardware_bridge's counters
#: dr_interfaces/SafetyStopPending: the supervisor's heartbeat while a stop it decided is
#: not confirmed by the controller (the loop's own topic: not recorded, the statuses
#: record the stop itself).
SAFETY_STOP_PENDING = 'safety_stop_pending'

DISPLACEMENT_TYPE = 'dr_interfaces/msg/DisplacementSample'
ACTUATION_TYPE = 'dr_interfaces/msg/ActuationCommand'
STATUS_TYPE = 'dr_interfaces/msg/AdaptationStatus'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
PARAMETER_EVENT_TYPE = 'rcl_interfaces/msg/ParameterEvent'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'
STOP_PENDING_TYPE = 'dr_interfaces/msg/SafetyStopPending'
#: The project's own message types (dr_interfaces).
DR_TYPES = (DISPLACEMENT_TYPE, ACTUATION_TYPE, STATUS_TYPE, STOP_PENDING_TYPE)

#: Samples a per-sample writer or reader keeps (100 s at 1 kHz).
SAMPLE_DEPTH = 100_000

_KEEP_LAST, _RELIABLE = History.KEEP_LAST, Reliability.RELIABLE

#: Every sample: lockstep publishers, and the observers' subscriptions (a late-matched
#: observer gets what the writer holds).
SAMPLE_QOS = QosSpec(_KEEP_LAST, SAMPLE_DEPTH, _RELIABLE, Durability.TRANSIENT_LOCAL)

#: The observers' (monitor, recorder) subscriptions to the per-sample topics.
OBSERVER_QOS = SAMPLE_QOS

#: The loop's own subscriptions (controller, supervisor, plant): only samples and
#: commands from after they joined.
LOOP_QOS = QosSpec(_KEEP_LAST, SAMPLE_DEPTH, _RELIABLE, Durability.VOLATILE)

#: Realtime publishers: never block the loop; keep the last second or so.
REALTIME_QOS = QosSpec(_KEEP_LAST, 1000, _RELIABLE, Durability.TRANSIENT_LOCAL)

#: The supervisor's decisions: latched, the last ones kept for late joiners.
STATUS_QOS = QosSpec(_KEEP_LAST, 100, _RELIABLE, Durability.TRANSIENT_LOCAL)

#: /clock as rclpy's time source subscribes to it (best effort, depth 1).
CLOCK_QOS = QosSpec(_KEEP_LAST, 1, Reliability.BEST_EFFORT, Durability.VOLATILE)

#: rclpy's ``qos_profile_parameter_events`` (rcl's default for /parameter_events).
PARAMETER_EVENTS_QOS = QosSpec(_KEEP_LAST, 1000, _RELIABLE, Durability.VOLATILE)

#: The supervisor's stop heartbeat: the newest announcements; a controller that joins
#: later has nothing to act on (it never enabled the output for that supervisor).
STOP_PENDING_QOS = QosSpec(_KEEP_LAST, 10, _RELIABLE, Durability.VOLATILE)

#: ``hardware_bridge``'s diagnostics publisher (depth 10, rclpy's defaults otherwise).
DIAGNOSTICS_QOS = QosSpec(_KEEP_LAST, 10, _RELIABLE, Durability.VOLATILE)


class Topic(NamedTuple):
    """One topic of an experiment: its type, the QoS its publishers offer, its stamp."""

    name: str  #: name in the node graph (relative names resolve in the node's namespace)
    msgtype: str  #: ROS 2 type name, ``package/msg/Name``
    qos: QosSpec  #: offered by the publishers (what a bag records)
    stamped: bool  #: the message starts with a time (header stamp or Clock.clock)


#: Every topic an experiment's nodes publish and its recorder writes, by graph name.
TOPICS: dict[str, Topic] = {
    DISPLACEMENTS: Topic(DISPLACEMENTS, DISPLACEMENT_TYPE, SAMPLE_QOS, True),
    ACTUATION: Topic(ACTUATION, ACTUATION_TYPE, SAMPLE_QOS, True),
    ADAPTATION_STATUS: Topic(ADAPTATION_STATUS, STATUS_TYPE, STATUS_QOS, True),
    CLOCK: Topic(CLOCK, CLOCK_TYPE, CLOCK_QOS, True),
    PARAMETER_EVENTS: Topic(PARAMETER_EVENTS, PARAMETER_EVENT_TYPE, PARAMETER_EVENTS_QOS,
                            False),
    # On a rig: the bridge's counters once a second (lost, late, the target's missed
    # commands and watchdog, latency).
    DIAGNOSTICS: Topic(DIAGNOSTICS, DIAGNOSTICS_TYPE, DIAGNOSTICS_QOS, False),
}
