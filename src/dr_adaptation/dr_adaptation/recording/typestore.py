"""The types and topics of an experiment bag: typestore, type hashes, QoS records, times.

Each bag file stores the message definitions and the RIHS01 type hashes (the ones rclpy
reports for our types, see the tests) and the offered QoS profiles of
:mod:`dr_common.topics`, so that ``ros2 bag info`` / ``ros2 bag play`` on a Jazzy install
and rosbags' ``AnyReader`` read the bag without the ``dr_interfaces`` package. The
``dr_interfaces`` types are registered from their ``.msg`` text files.
"""

from __future__ import annotations

import functools
import os
import struct
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from dr_common import topics
from dr_common.topics import DR_TYPES, Durability, History, QosSpec, Reliability
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from .errors import BagError

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

#: The ROS 2 distribution of every bag (house style: never ``Stores.LATEST``).
STORE = Stores.ROS2_JAZZY
ROS_DISTRO = 'jazzy'


# --------------------------------------------------------------------------- QoS
#: rmw's "infinite" duration, as rosbag2 writes it for an unset deadline or lifespan.
INFINITE = QosTime(9223372036, 854775807)


_HISTORY = {History.KEEP_LAST: QosHistory.KEEP_LAST, History.KEEP_ALL: QosHistory.KEEP_ALL}
_RELIABILITY = {Reliability.RELIABLE: QosReliability.RELIABLE,
                Reliability.BEST_EFFORT: QosReliability.BEST_EFFORT}
_DURABILITY = {Durability.VOLATILE: QosDurability.VOLATILE,
               Durability.TRANSIENT_LOCAL: QosDurability.TRANSIENT_LOCAL}


def bag_qos(spec: QosSpec) -> Qos:
    """Return the rosbags record of a QoS spec of :mod:`dr_common.topics`.

    As rmw reports the offered profile: liveliness automatic, every duration infinite.
    """
    return Qos(_HISTORY[spec.history], spec.depth, _RELIABILITY[spec.reliability],
               _DURABILITY[spec.durability], INFINITE, INFINITE, QosLiveliness.AUTOMATIC,
               INFINITE, False)


#: The offered QoS of the per-sample topics and of the supervisor's decisions.
SAMPLE_QOS = bag_qos(topics.SAMPLE_QOS)
STATUS_QOS = bag_qos(topics.STATUS_QOS)


class TopicSpec(NamedTuple):
    """One topic the recorder writes: its name in the bag, type and offered QoS."""

    name: str
    msgtype: str
    qos: Qos
    stamped: bool  #: the message starts with a time (header stamp or Clock.clock)


#: Every topic of an experiment bag, by its name in the node graph
#: (:data:`dr_common.topics.TOPICS`); in the bag, names are absolute.
TOPICS: dict[str, TopicSpec] = {
    graph: TopicSpec('/' + topic.name.lstrip('/'), topic.msgtype, bag_qos(topic.qos),
                     topic.stamped)
    for graph, topic in topics.TOPICS.items()}


# --------------------------------------------------------------------------- types
def interface_msg_dir() -> Path:
    """Return the directory of ``dr_interfaces``' ``.msg`` files.

    Looked up in the ament prefixes (``AMENT_PREFIX_PATH``), the running interpreter's
    prefix (the venv ``scripts/setup.sh`` installs into) and the source tree, in that
    order. Only the text files are read: the Python package is not needed.
    """
    candidates = [Path(p) / 'share' / 'dr_interfaces' / 'msg'
                  for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    import sys

    candidates.append(Path(sys.prefix) / 'share' / 'dr_interfaces' / 'msg')
    candidates.append(Path(__file__).resolve().parents[3] / 'dr_interfaces' / 'msg')
    for directory in candidates:
        if all((directory / f'{name.rsplit("/", 1)[1]}.msg').is_file() for name in DR_TYPES):
            return directory
    msg = ('cannot find the dr_interfaces .msg files (looked in '
           f'{", ".join(str(c) for c in candidates)})')
    raise BagError(msg)


@functools.cache
def typestore() -> Typestore:
    """Jazzy's typestore with ``dr_interfaces``' messages registered from their .msg files."""
    store = get_typestore(STORE)
    directory = interface_msg_dir()
    types: dict[str, Any] = {}
    for name in DR_TYPES:
        text = (directory / f'{name.rsplit("/", 1)[1]}.msg').read_text(encoding='utf-8')
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def type_hash(msgtype: str) -> str:
    """RIHS01 hash of a message type, as rosidl computes it (and rclpy reports it)."""
    return str(typestore().hash_rihs01(msgtype))


# --------------------------------------------------------------------------- times
_TIME_LE = struct.Struct('<iI')
_TIME_BE = struct.Struct('>iI')


def leading_time_ns(data: bytes | memoryview) -> int:
    """Return the time a CDR message starts with (a Header's stamp, Clock.clock) [ns].

    ``data`` is the serialized message, encapsulation header included; the first field
    is a ``builtin_interfaces/Time`` (int32 sec, uint32 nanosec).
    """
    if len(data) < 12:
        msg = f'a {len(data)}-byte message cannot start with a time'
        raise BagError(msg)
    sec, nanosec = (_TIME_LE if data[1] & 1 else _TIME_BE).unpack_from(data, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)


def stamp_ns(stamp: Any) -> int:
    """Convert a ``builtin_interfaces/Time`` (any object with sec, nanosec) to ns."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
