"""Bags of an experiment: the public names of :mod:`dr_adaptation.recording`.

The code lives in the recording subpackage, one module per concern (errors, typestore,
provenance, writer, records, reader); this module re-exports it under the old name, so
``from dr_adaptation.bag import read_run`` and the like keep working.
"""

from __future__ import annotations

# The type names of dr_common.topics, which this module used to import (tests read them).
from dr_common.topics import (
    ACTUATION_TYPE,
    CLOCK_TYPE,
    DISPLACEMENT_TYPE,
    DR_TYPES,
    STATUS_TYPE,
)

from .recording.errors import BagError
from .recording.provenance import (
    PROVENANCE_FILE,
    SCENARIO_FILE,
    software_version,
    write_provenance,
)
from .recording.reader import (
    BagRun,
    contiguous_samples,
    find_topic,
    open_reader,
    read_run,
    read_scenario,
)
from .recording.records import status_messages, write_run_record
from .recording.typestore import (
    INFINITE,
    ROS_DISTRO,
    SAMPLE_QOS,
    STATUS_QOS,
    STORE,
    TOPICS,
    TopicSpec,
    bag_qos,
    interface_msg_dir,
    leading_time_ns,
    stamp_ns,
    type_hash,
    typestore,
)
from .recording.writer import BAG_VERSION, MIN_FREE_BYTES, BagWriter

__all__ = [
    'ACTUATION_TYPE', 'BAG_VERSION', 'CLOCK_TYPE', 'DISPLACEMENT_TYPE', 'DR_TYPES',
    'INFINITE', 'MIN_FREE_BYTES', 'PROVENANCE_FILE', 'ROS_DISTRO', 'SAMPLE_QOS',
    'SCENARIO_FILE', 'STATUS_QOS', 'STATUS_TYPE', 'STORE', 'TOPICS', 'BagError', 'BagRun',
    'BagWriter', 'TopicSpec', 'bag_qos', 'contiguous_samples', 'find_topic',
    'interface_msg_dir', 'leading_time_ns', 'open_reader', 'read_run', 'read_scenario',
    'software_version', 'stamp_ns', 'status_messages', 'type_hash', 'typestore',
    'write_provenance', 'write_run_record',
]
