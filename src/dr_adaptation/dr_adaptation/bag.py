"""Bags of an experiment: rosbag2 (version 9) writing and reading with rosbags, no rclpy.

Writing
    :class:`BagWriter` writes a rosbag2 bag as a sequence of *split files*, each closed
    properly (MCAP summary and footer, or a committed sqlite3 database) before the next
    one is opened, with ``metadata.yaml`` rewritten (atomically) after every split. A
    process killed while recording therefore leaves a readable bag with every split it
    closed; only the open split is lost. :meth:`BagWriter.split` is called by the
    recorder every ``flush_period`` of data (and of wall time). With ``merge=True``
    every message also goes to one whole-run file, which a clean close puts in place
    of the splits (one file, like a bag ``ros2 bag record`` writes). The files are
    written with rosbags' storage writers (MCAP, sqlite3) directly: rosbags' ``Writer``
    spends ~50 ms in YAML per file, too much for a file every half second.

    Each file stores the message definitions and the RIHS01 type hashes (the ones rclpy
    reports for our types, see the tests) and the offered QoS profiles of
    :mod:`dr_common.topics`, so that ``ros2 bag info`` / ``ros2 bag play`` on a Jazzy
    install and rosbags' ``AnyReader`` read the bag without the ``dr_interfaces`` package.

    Bag time of a message (the timestamp the recorder stores it under, and
    :func:`write_run_record` too): its header stamp (sim time
    t_k = k / f_s in lockstep) when it has a non-zero one, the ``clock`` field of
    ``/clock``; otherwise (parameter events, the unstamped START status) the newest such
    time the writer has seen, i.e. the receive time expressed in the data's time base.

Reading
    :func:`read_run` reads what the dr-* tools need (samples, commands, decisions, the
    scenario stored beside the bag) and raises :class:`BagError` naming what is missing.

The directory of a bag also holds ``scenario.yaml`` (the scenario the nodes ran) and
``provenance.yaml`` (software version, tool, time), see :func:`write_provenance`.
"""

from __future__ import annotations

import functools
import math
import os
import shutil
import struct
import subprocess
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np
import yaml
from dr_common import topics
from dr_common.stamps import stamp_of_sample
from dr_common.topics import (
    ACTUATION_TYPE,
    CLOCK_TYPE,
    DISPLACEMENT_TYPE,
    DR_TYPES,
    STATUS_TYPE,
    Durability,
    History,
    QosSpec,
    Reliability,
)
from numpy.typing import NDArray
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from .messages import decision_to_status, start_status, status_to_decision
from .supervisor import State, Supervisor

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

    from .runner import RunRecord
    from .scenario import Scenario
    from .supervisor import Decision

FloatArray = NDArray[np.float64]

#: The ROS 2 distribution of every bag (house style: never ``Stores.LATEST``).
STORE = Stores.ROS2_JAZZY
ROS_DISTRO = 'jazzy'
BAG_VERSION: Literal[9] = 9


#: File beside the bag's storage files: the scenario (ROS parameter file) of the run.
SCENARIO_FILE = 'scenario.yaml'
#: File beside the bag's storage files: software version, tool, creation time.
PROVENANCE_FILE = 'provenance.yaml'

#: Writing stops with a clear error at start when less than this is free [bytes].
MIN_FREE_BYTES = 64 * 2**20


class BagError(ValueError):
    """A bag cannot be written or read, or lacks what a tool needs (the text says what)."""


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
    candidates.append(Path(__file__).resolve().parents[2] / 'dr_interfaces' / 'msg')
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


# --------------------------------------------------------------------------- provenance
def software_version() -> str:
    """Return the package version, with ``git describe`` of the source tree if there is one."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        text = f'dr_adaptation {version("dr_adaptation")}'
    except PackageNotFoundError:
        text = 'dr_adaptation (not installed)'
    here = Path(__file__).resolve().parent
    try:
        result = subprocess.run(
            ['git', '-C', str(here), 'describe', '--always', '--dirty', '--tags'],
            capture_output=True, text=True, timeout=5.0, check=False)
    except (OSError, subprocess.SubprocessError):
        return text
    if result.returncode == 0 and result.stdout.strip():
        text += f' (git {result.stdout.strip()})'
    return text


def write_provenance(directory: Path, *, scenario_text: str | None, tool: str,
                     extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Write ``scenario.yaml`` (verbatim, if given) and ``provenance.yaml`` into a bag dir."""
    document: dict[str, Any] = {
        'software_version': software_version(),
        'tool': tool,
        'created_utc': time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime()),
        'scenario': SCENARIO_FILE if scenario_text is not None else None,
    }
    document.update(extra or {})
    try:
        if scenario_text is not None:
            (directory / SCENARIO_FILE).write_text(scenario_text, encoding='utf-8')
        (directory / PROVENANCE_FILE).write_text(
            yaml.safe_dump(document, sort_keys=False), encoding='utf-8')
    except OSError as err:
        msg = f'{directory}: cannot write the provenance files ({err.strerror})'
        raise BagError(msg) from err
    return document


# --------------------------------------------------------------------------- writing
_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)  # libyaml: ~20x faster


def _dump_yaml(document: Any) -> str:
    return str(yaml.dump(document, Dumper=_DUMPER, sort_keys=False, default_flow_style=False))


@functools.cache
def _rosbags_version() -> str:
    from importlib.metadata import version

    return version('rosbags')


def _storage_writers() -> dict[str, Any]:
    """Return rosbags' storage writers (one file each), the rosbags version looked up once.

    ``McapWriter`` looks the rosbags version up (importlib.metadata, ~8 ms) for every
    file; a recorder that closes a file every half second cannot afford that.
    """
    from rosbags.rosbag2 import storage_mcap
    from rosbags.rosbag2.storage_mcap import McapWriter
    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

    storage_mcap.version = lambda _: _rosbags_version()  # type: ignore[attr-defined,assignment]
    return {'mcap': McapWriter, 'sqlite3': Sqlite3Writer}


@dataclass
class _FileInfo:
    path: str
    start: int
    end: int
    count: int


@dataclass
class _File:
    """One open storage file, in its own work directory until it is closed."""

    storage: Any
    work: Path
    name: str  #: the file's name (in ``work`` while open, in the bag dir once closed)
    opened_wall: float
    start: int = 2**63 - 1
    end: int = 0
    count: int = 0
    counts: dict[str, int] = field(default_factory=dict)

    def add(self, topic: str, timestamp: int) -> None:
        self.start = min(self.start, timestamp)
        self.end = max(self.end, timestamp)
        self.count += 1
        self.counts[topic] += 1

    def info(self) -> _FileInfo:
        return _FileInfo(self.name, self.start if self.count else 0, self.end, self.count)


class BagWriter:
    """A rosbag2 bag (version 9) written as closed split files (see the module docstring).

    With ``merge``, every message also goes to one whole-run file, which :meth:`close`
    finishes and puts in place of the splits; a crash leaves that file unfinished (and
    unlisted) beside the closed splits.

    Parameters
    ----------
    path : Path
        The bag directory; created (with its parents). It must not exist unless
        ``overwrite``, which deletes an existing *bag* there (a directory with a
        ``metadata.yaml``, or empty); anything else is refused.
    topics : sequence of TopicSpec
        The topics, in the order of the bag's connections.
    storage : {'mcap', 'sqlite3'}
    merge : bool
        On :meth:`close`, leave one file instead of the splits.
    custom_data : mapping of str to str
        ``custom_data`` of ``metadata.yaml``.
    min_free_bytes : int
        Refuse to start with less free space on the target file system.

    Raises
    ------
    BagError
        The path exists, cannot be created or written, or the disk is (nearly) full.
    """

    def __init__(self, path: str | Path, topics: Sequence[TopicSpec], *,
                 storage: str = 'mcap', overwrite: bool = False, merge: bool = True,
                 custom_data: Mapping[str, str] | None = None,
                 min_free_bytes: int = MIN_FREE_BYTES) -> None:
        from rosbags.interfaces import (
            ConnectionExtRosbag2,
            MessageDefinition,
            MessageDefinitionFormat,
        )

        self.path = Path(path).absolute()
        plugins = _storage_writers()
        if storage not in plugins:
            msg = f'storage must be mcap or sqlite3 (got {storage!r})'
            raise BagError(msg)
        self._plugin = plugins[storage]
        self.storage = storage
        self.suffix = '.mcap' if storage == 'mcap' else '.db3'
        self.topics = {spec.name: spec for spec in topics}
        self.merge = merge
        self.custom_data = dict(custom_data or {})
        self.files: list[_FileInfo] = []
        self.counts = dict.fromkeys(self.topics, 0)
        self._split: _File | None = None
        self._whole: _File | None = None
        self._closed = False
        self._prepare(overwrite, min_free_bytes)
        store = typestore()
        self._definitions = {
            spec.msgtype: (store.generate_msgdef(spec.msgtype, ros_version=2)[0],
                           store.hash_rihs01(spec.msgtype))
            for spec in topics}
        self._connections: dict[str, Connection] = {}
        self._qos_text: dict[str, str] = {}
        for index, (name, spec) in enumerate(self.topics.items(), start=1):
            msgdef, digest = self._definitions[spec.msgtype]
            self._connections[name] = Connection(
                id=index, topic=name, msgtype=spec.msgtype,
                msgdef=MessageDefinition(MessageDefinitionFormat.MSG, msgdef), digest=digest,
                msgcount=0, ext=ConnectionExtRosbag2('cdr', [spec.qos]), owner=None)
            # In the storage file the profiles are a YAML string (as rosbag2 writes them).
            self._qos_text[name] = _dump_yaml(dump_qos_v9([spec.qos])).strip()
        self._write_metadata()

    def _prepare(self, overwrite: bool, min_free_bytes: int) -> None:
        path = self.path
        if path.exists() or path.is_symlink():
            is_bag = path.is_dir() and ((path / 'metadata.yaml').exists()
                                        or not any(path.iterdir()))
            if not overwrite:
                msg = f'{path} exists already (set overwrite to replace a bag there)'
                raise BagError(msg)
            if not is_bag:
                msg = f'{path} exists and is not a bag (no metadata.yaml): not overwriting it'
                raise BagError(msg)
            shutil.rmtree(path)
        try:
            path.mkdir(parents=True)
            probe = path / '.write-test'
            probe.write_bytes(b'\0' * 4096)
            probe.unlink()
        except OSError as err:
            msg = f'{path}: cannot create the bag there ({err.strerror})'
            raise BagError(msg) from err
        free = shutil.disk_usage(path).free
        if free < min_free_bytes:
            msg = (f'{path}: only {free / 2**20:.1f} MiB free, need at least '
                   f'{min_free_bytes / 2**20:.1f} MiB to record')
            raise BagError(msg)

    # ------------------------------------------------------------------ files
    def _open(self, stem: str) -> _File:
        from rosbags.rosbag2.enums import CompressionMode

        work = self.path / stem
        try:
            work.mkdir()
            storage = self._plugin(work, CompressionMode.NONE)
            types: set[str] = set()
            for name, connection in self._connections.items():
                if connection.msgtype not in types:
                    storage.add_msgtype(connection)
                    types.add(connection.msgtype)
                storage.add_connection(connection, self._qos_text[name])
        except OSError as err:
            msg = f'{work}: cannot open a bag file ({err.strerror})'
            raise BagError(msg) from err
        return _File(storage, work, stem + self.suffix, time.monotonic(),
                     counts=dict.fromkeys(self.topics, 0))

    def _finish(self, file: _File) -> None:
        """Close a storage file and move it from its work directory into the bag."""
        try:
            file.storage.close(BAG_VERSION, _dump_yaml(self._file_metadata(file)).strip())
            os.replace(file.work / file.name, self.path / file.name)
            file.work.rmdir()
        except OSError as err:
            msg = f'{self.path}: closing {file.name} failed ({err.strerror})'
            raise BagError(msg) from err

    @property
    def pending(self) -> int:
        """Messages written to the open split (lost if the process dies now)."""
        return self._split.count if self._split is not None else 0

    @property
    def split_age(self) -> tuple[int, float]:
        """(bag time [ns], wall time [s]) the open split covers so far; (0, 0) if none."""
        split = self._split
        if split is None or not split.count:
            return 0, 0.0
        return max(0, split.end - split.start), time.monotonic() - split.opened_wall

    def open_span(self, timestamp: int) -> int:
        """Bag time from the open split's earliest message to ``timestamp`` [ns]; 0 if none."""
        split = self._split
        if split is None or not split.count:
            return 0
        return timestamp - split.start

    def write(self, topic: str, timestamp: int, data: bytes | memoryview) -> None:
        """Write one serialized message under bag time ``timestamp`` [ns]."""
        if self._closed:
            msg = f'{self.path}: the bag is closed'
            raise BagError(msg)
        if self._split is None:
            self._split = self._open(f'{self.path.name}_{len(self.files)}')
        if self.merge and self._whole is None:
            self._whole = self._open(self.path.name)
        connection = self._connections[topic]
        try:
            self._split.storage.write(connection, timestamp, data)
            if self._whole is not None:
                self._whole.storage.write(connection, timestamp, data)
        except OSError as err:
            msg = f'{self.path}: writing failed ({err.strerror})'
            raise BagError(msg) from err
        self._split.add(topic, timestamp)
        if self._whole is not None:
            self._whole.add(topic, timestamp)

    def split(self) -> bool:
        """Close the open split (if it has messages) and update ``metadata.yaml``.

        Returns True if a file was closed. After it returns, everything written so far
        is in closed files that a reader can open.
        """
        split = self._split
        if split is None or not split.count:
            return False
        self._close_split(split)
        return True

    def _close_split(self, split: _File) -> None:
        self._split = None
        self._finish(split)
        self.files.append(split.info())
        for topic, count in split.counts.items():
            self.counts[topic] += count
        self._write_metadata()

    def close(self) -> None:
        """Close the open split, put the whole-run file in place (``merge``), write metadata."""
        if self._closed:
            return
        split = self._split
        if split is not None and (split.count or not self.files):
            self._close_split(split)
        elif not self.files:
            self._close_split(self._open(f'{self.path.name}_0'))  # an empty bag: its topics
        self._closed = True
        whole = self._whole
        if whole is None:
            return
        self._whole = None
        if len(self.files) == 1:  # nothing to merge: drop the copy
            whole.storage.abort()
            shutil.rmtree(whole.work, ignore_errors=True)
            return
        self._finish(whole)
        splits, self.files = self.files, [whole.info()]
        self._write_metadata()
        for info in splits:
            (self.path / info.path).unlink(missing_ok=True)

    def abort(self) -> None:
        """Stop without closing the open files (what a crash leaves)."""
        self._split = None
        self._whole = None
        self._closed = True

    # ------------------------------------------------------------------ metadata
    def _topics_metadata(self, counts: Mapping[str, int]) -> list[dict[str, Any]]:
        return [{'topic_metadata': {
                    'name': topic,
                    'type': spec.msgtype,
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': dump_qos_v9([spec.qos]),
                    'type_description_hash': self._definitions[spec.msgtype][1]},
                 'message_count': counts[topic]}
                for topic, spec in self.topics.items()]

    def _file_metadata(self, file: _File) -> dict[str, Any]:
        """Return the metadata a storage file embeds about itself (as rosbag2's MCAP plugin)."""
        info = file.info()
        return {'version': BAG_VERSION, 'storage_identifier': self.storage,
                'duration': {'nanoseconds': max(0, info.end - info.start)},
                'starting_time': {'nanoseconds_since_epoch': info.start},
                'message_count': info.count,
                'topics_with_message_count': self._topics_metadata(file.counts),
                'compression_format': '', 'compression_mode': '',
                'relative_file_paths': [info.path],
                'files': [{'path': info.path,
                           'starting_time': {'nanoseconds_since_epoch': info.start},
                           'duration': {'nanoseconds': max(0, info.end - info.start)},
                           'message_count': info.count}],
                'custom_data': dict(self.custom_data), 'ros_distro': ROS_DISTRO}

    def metadata(self) -> dict[str, Any]:
        """``metadata.yaml`` of the closed files, in rosbag2's version-9 layout."""
        with_data = [f for f in self.files if f.count]
        start = min((f.start for f in with_data), default=0)
        end = max((f.end for f in with_data), default=0)
        return {'rosbag2_bagfile_information': {
            'version': BAG_VERSION,
            'storage_identifier': self.storage,
            'duration': {'nanoseconds': max(0, end - start)},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(f.count for f in self.files),
            'topics_with_message_count': self._topics_metadata(self.counts),
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f.path for f in self.files],
            'files': [
                {'path': f.path,
                 'starting_time': {'nanoseconds_since_epoch': f.start},
                 'duration': {'nanoseconds': max(0, f.end - f.start)},
                 'message_count': f.count}
                for f in self.files],
            'custom_data': dict(self.custom_data),
            'ros_distro': ROS_DISTRO,
        }}

    def _write_metadata(self) -> None:
        target = self.path / 'metadata.yaml'
        tmp = self.path / '.metadata.yaml.tmp'
        try:
            tmp.write_text(_dump_yaml(self.metadata()), encoding='utf-8')
            os.replace(tmp, target)
        except OSError as err:
            msg = f'{target}: cannot write the bag metadata ({err.strerror})'
            raise BagError(msg) from err


# --------------------------------------------------------------------------- offline bags
def _namespace_status() -> SimpleNamespace:
    return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=0),
                                                  frame_id=''))


def _status_message(status: SimpleNamespace) -> Any:
    store = typestore()
    header_type = store.types['std_msgs/msg/Header']
    time_type = store.types['builtin_interfaces/msg/Time']
    fields = dict(vars(status))
    stamp = status.header.stamp
    fields['header'] = header_type(stamp=time_type(sec=stamp.sec, nanosec=stamp.nanosec),
                                   frame_id=status.header.frame_id)
    # rosidl's defaults, for the fields a START status leaves unset.
    defaults = {'step': 0, 'reason': '', 'sample': 0, 'pair_changed': False, 'k_hat': 0.0,
                'c_hat': 0.0, 'gain': 0.0, 'delay': 0.0, 'frequency_hz': 0.0}
    for name, value in defaults.items():
        fields.setdefault(name, value)
    return store.types[STATUS_TYPE](**fields)


def status_messages(decisions: Iterable[Decision], sample_rate_hz: float, *,
                    start_fields: Mapping[str, Any] | None = None) -> list[Any]:
    """Rosbags ``AdaptationStatus`` objects: a START status, then one per decision.

    ``start_fields`` are those the supervisor node sets in its START status
    (``next_event_sample``, ``k_hat``, ``c_hat``, ``frequency_hz``).
    """
    fields = dict(start_fields or {})
    next_event = int(fields.pop('next_event_sample', 0))
    messages = [_status_message(start_status(next_event, State.PASSIVE, 'supervisor started',
                                             _namespace_status, **fields))]
    messages += [_status_message(decision_to_status(d, sample_rate_hz, _namespace_status))
                 for d in decisions]
    return messages


def write_run_record(path: str | Path, record: RunRecord, scenario: Scenario, *,
                     scenario_text: str | None = None, storage: str = 'mcap',
                     overwrite: bool = False, frame_id: str = '') -> Path:
    """Write an offline run (:func:`dr_adaptation.runner.run_scenario`) as an experiment bag.

    The bag has what the node graph publishes: every ``DisplacementSample`` and
    ``ActuationCommand`` stamped t_k = k / f_s, a START status and one
    ``AdaptationStatus`` per decision (stamped at its sample), and ``/clock`` every
    ``plant_sim.lockstep.clock_every`` samples. ``saturated`` and ``enabled`` of the
    commands are reconstructed (|u| at the force limit; the decisions' ``enabled``).
    """
    store = typestore()
    types = store.types
    time_type, header_type = types['builtin_interfaces/msg/Time'], types['std_msgs/msg/Header']
    fs = record.sample_rate_hz
    writer = BagWriter(path, list(TOPICS.values()), storage=storage, overwrite=overwrite,
                       merge=True, custom_data={'dr.software_version': software_version(),
                                                'dr.tool': 'write_run_record'})
    if scenario_text is None:
        scenario_text = yaml.safe_dump(scenario.document, sort_keys=False)
    write_provenance(writer.path, scenario_text=scenario_text, tool='write_run_record',
                     extra={'scenario_source': scenario.source})

    def header(k: int) -> Any:
        sec, nanosec = stamp_of_sample(k, fs)
        return header_type(stamp=time_type(sec=sec, nanosec=nanosec), frame_id=frame_id)

    fresh = Supervisor(scenario.supervisor)
    statuses = status_messages(record.decisions, fs, start_fields={
        'next_event_sample': fresh.next_event_sample, 'k_hat': fresh.k_hat,
        'c_hat': fresh.c_hat, 'frequency_hz': fresh.frequency_hz})
    writer.write('/adaptation_status', 0, store.serialize_cdr(statuses[0], STATUS_TYPE))
    by_sample: dict[int, list[Any]] = {}
    for status in statuses[1:]:
        by_sample.setdefault(int(status.sample), []).append(status)
    limit = scenario.controller.max_force
    clock_every = scenario.plant.lockstep.clock_every
    enabled = scenario.controller.enabled
    pending = sorted(record.decisions, key=lambda d: d.sample)
    index = 0
    for k in range(record.time.size):
        stamp = stamp_ns(header(k).stamp)
        if clock_every and k % clock_every == 0:
            clock = types[CLOCK_TYPE](clock=header(k).stamp)
            writer.write('/clock', stamp, store.serialize_cdr(clock, CLOCK_TYPE))
        sample = types[DISPLACEMENT_TYPE](header=header(k), sample=k, x_p=float(record.x_p[k]),
                                          x_a=float(record.x_a[k]),
                                          excitation=float(record.excitation[k]))
        writer.write('/displacements', stamp, store.serialize_cdr(sample, DISPLACEMENT_TYPE))
        while index < len(pending) and pending[index].sample < k:
            if pending[index].pair_changed:
                enabled = pending[index].enabled
            index += 1
        u = float(record.u[k])
        command = types[ACTUATION_TYPE](
            header=header(k), sample=k, u=u, gain=float(record.gain[k]),
            delay=float(record.delay[k]), saturated=bool(limit > 0 and abs(u) >= limit),
            enabled=bool(enabled))
        writer.write('/actuation', stamp, store.serialize_cdr(command, ACTUATION_TYPE))
        for status in by_sample.get(k, ()):
            writer.write('/adaptation_status', stamp, store.serialize_cdr(status, STATUS_TYPE))
        if k % 2000 == 1999:
            writer.split()
    writer.close()
    return writer.path


# --------------------------------------------------------------------------- reading
class BagRun(NamedTuple):
    """What the dr-* tools read from an experiment bag."""

    path: Path
    sample_rate_hz: float
    sample: NDArray[np.int64]  #: sample indices, sorted, as recorded
    time: FloatArray  #: header stamps of the samples [s]
    x_p: FloatArray  #: [m]
    x_a: FloatArray  #: [m]
    excitation: FloatArray  #: [N] (NaN if unknown)
    commands: dict[str, np.ndarray] | None  #: per-command arrays, by field; None: no topic
    statuses: list[Any]  #: every AdaptationStatus (rosbags objects), START ones included
    decisions: list[Decision]  #: the non-START statuses as decisions
    scenario: Scenario | None
    scenario_text: str | None
    provenance: dict[str, Any]
    counts: dict[str, int]  #: messages per topic in the bag


def find_topic(topics: Mapping[str, Any], name: str) -> str | None:
    """Return the bag's topic for a graph name.

    ``displacements`` -> ``/displacements`` (or ``displacements``, or the one namespaced
    ``/ns/displacements``); None if there is none.
    """
    bare = name.lstrip('/')
    if f'/{bare}' in topics:
        return f'/{bare}'
    if bare in topics:
        return bare
    matches = [t for t in topics if t.rsplit('/', 1)[-1] == bare]
    return matches[0] if len(matches) == 1 else None


def open_reader(path: str | Path) -> Any:
    """Open a bag directory with rosbags' ``AnyReader``, errors translated to BagError."""
    from rosbags.highlevel import AnyReader, AnyReaderError

    bag = Path(path)
    if not bag.exists():
        msg = f'{bag}: no such bag'
        raise BagError(msg)
    if bag.is_dir() and not (bag / 'metadata.yaml').exists():
        partial = sorted(p.name for p in bag.iterdir() if p.is_dir())
        msg = (f'{bag}: no metadata.yaml, so not a readable rosbag2 bag'
               + (f' (unfinished split {partial[0]}: the recorder died before its first '
                  'flush)' if partial else ''))
        raise BagError(msg)
    try:
        reader = AnyReader([bag], default_typestore=typestore())
        reader.open()
    except (AnyReaderError, OSError, KeyError, ValueError, struct.error) as err:
        text = ' '.join(str(a) for a in err.args) or type(err).__name__
        msg = f'{bag}: cannot read the bag: {text}'
        if 'magic' in text or 'Truncated' in text or 'truncated' in text:
            msg += ' (a storage file is truncated or incomplete)'
        raise BagError(msg) from err
    return reader


def _require(reader: Any, bag: Path, name: str, msgtype: str) -> Any:
    topic = find_topic(reader.topics, name)
    if topic is None:
        have = ', '.join(f'{t} ({i.msgtype})' for t, i in sorted(reader.topics.items()))
        msg = f'{bag}: no topic {name} ({msgtype}) in the bag; it has: {have or "no topics"}'
        raise BagError(msg)
    info = reader.topics[topic]
    if info.msgtype != msgtype:
        msg = f'{bag}: topic {topic} has type {info.msgtype}, expected {msgtype}'
        raise BagError(msg)
    return topic


def read_scenario(bag: Path, scenario_path: str | Path | None = None,
                  overrides: Sequence[str] = ()) -> tuple[Scenario | None, str | None]:
    """Read the scenario stored beside the bag (or ``scenario_path``), with overrides."""
    from .scenario import ScenarioError, apply_overrides, scenario_from_document

    source = Path(scenario_path) if scenario_path is not None else bag / SCENARIO_FILE
    if not source.is_file():
        if scenario_path is not None:
            msg = f'{source}: no such scenario file'
            raise BagError(msg)
        return None, None
    text = source.read_text(encoding='utf-8')
    try:
        document = yaml.safe_load(text) or {}
        document = apply_overrides(document, overrides)
        return scenario_from_document(document, str(source)), text
    except (yaml.YAMLError, ScenarioError) as err:
        msg = f'{source}: {err}'
        raise BagError(msg) from err


def read_run(path: str | Path, *, scenario_path: str | Path | None = None,
             overrides: Sequence[str] = (), need_statuses: bool = True) -> BagRun:
    """Read an experiment bag: samples, commands, statuses, and the stored scenario.

    Raises
    ------
    BagError
        Not a bag, unreadable (truncated) files, the ``displacements`` topic (or, with
        ``need_statuses``, ``adaptation_status``) missing or of another type.
    """
    bag = Path(path)
    scenario, scenario_text = read_scenario(bag, scenario_path, overrides)
    reader = open_reader(bag)
    try:
        samples_topic = _require(reader, bag, 'displacements', DISPLACEMENT_TYPE)
        status_topic = (_require(reader, bag, 'adaptation_status', STATUS_TYPE)
                        if need_statuses else find_topic(reader.topics, 'adaptation_status'))
        if status_topic is not None and reader.topics[status_topic].msgtype != STATUS_TYPE:
            status_topic = None
        command_topic = find_topic(reader.topics, 'actuation')
        if command_topic is not None and reader.topics[command_topic].msgtype != ACTUATION_TYPE:
            command_topic = None
        wanted = [c for c in reader.connections
                  if c.topic in {samples_topic, status_topic, command_topic}]
        rows: list[tuple[int, int, float, float, float]] = []
        commands: list[tuple[int, float, float, float, bool, bool]] = []
        statuses: list[Any] = []
        for connection, _, data in reader.messages(connections=wanted):
            msg = reader.deserialize(data, connection.msgtype)
            if connection.topic == samples_topic:
                rows.append((int(msg.sample), stamp_ns(msg.header.stamp), msg.x_p, msg.x_a,
                             msg.excitation))
            elif connection.topic == command_topic:
                commands.append((int(msg.sample), msg.u, msg.gain, msg.delay,
                                 bool(msg.saturated), bool(msg.enabled)))
            else:
                statuses.append(msg)
        counts = {t: i.msgcount for t, i in reader.topics.items()}
    except BagError:
        raise
    except Exception as err:  # noqa: BLE001 -- a damaged file fails in many ways
        msg = f'{bag}: cannot read the messages: {err}'
        raise BagError(msg) from err
    finally:
        reader.close()
    if not rows:
        msg = f'{bag}: topic {samples_topic} has no messages'
        raise BagError(msg)
    rows.sort(key=lambda r: r[0])
    sample = np.array([r[0] for r in rows], dtype=np.int64)
    stamps = np.array([r[1] for r in rows], dtype=np.int64)
    if scenario is not None:
        fs = scenario.plant.sample_rate_hz
    elif sample.size > 1 and stamps[-1] > stamps[0]:
        fs = float((sample[-1] - sample[0]) * 1e9 / (stamps[-1] - stamps[0]))
    else:
        fs = math.nan
    command_arrays = None
    if command_topic is not None:
        commands.sort(key=lambda r: r[0])
        names = ('sample', 'u', 'gain', 'delay', 'saturated', 'enabled')
        dtypes = (np.int64, float, float, float, bool, bool)
        command_arrays = {name: np.array([r[i] for r in commands], dtype=dtype)
                          for i, (name, dtype) in enumerate(zip(names, dtypes, strict=True))}
    decisions = [d for d in (status_to_decision(s, fs) for s in statuses) if d is not None]
    provenance: dict[str, Any] = {}
    if (bag / PROVENANCE_FILE).is_file():
        provenance = yaml.safe_load((bag / PROVENANCE_FILE).read_text(encoding='utf-8')) or {}
    return BagRun(
        path=bag, sample_rate_hz=fs, sample=sample, time=stamps.astype(np.float64) / 1e9,
        x_p=np.array([r[2] for r in rows], dtype=float),
        x_a=np.array([r[3] for r in rows], dtype=float),
        excitation=np.array([r[4] for r in rows], dtype=float),
        commands=command_arrays, statuses=statuses, decisions=decisions, scenario=scenario,
        scenario_text=scenario_text, provenance=provenance, counts=counts)


def contiguous_samples(run: BagRun) -> int:
    """How many samples 0, 1, 2, ... the bag holds without a gap (duplicates are errors)."""
    if run.sample.size == 0 or run.sample[0] != 0:
        return 0
    steps = np.diff(run.sample)
    if np.any(steps == 0):
        duplicate = int(run.sample[1:][steps == 0][0])
        msg = f'{run.path}: sample {duplicate} appears more than once (a restarted plant?)'
        raise BagError(msg)
    gaps = np.flatnonzero(steps != 1)
    return int(gaps[0] + 1) if gaps.size else int(run.sample.size)
