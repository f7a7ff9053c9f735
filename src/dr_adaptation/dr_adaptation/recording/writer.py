"""Writing a bag: :class:`BagWriter`, a rosbag2 bag (version 9) as closed split files.

:class:`BagWriter` writes a rosbag2 bag as a sequence of *split files*, each closed
properly (MCAP summary and footer, or a committed sqlite3 database) before the next one
is opened, with ``metadata.yaml`` rewritten (atomically) after every split. A process
killed while recording therefore leaves a readable bag with every split it closed; only
the open split is lost. :meth:`BagWriter.split` is called by the recorder every
``flush_period`` of data (and of wall time). With ``merge=True`` every message also goes
to one whole-run file, which a clean close puts in place of the splits (one file, like a
bag ``ros2 bag record`` writes). The files are written with rosbags' storage writers
(MCAP, sqlite3) directly: rosbags' ``Writer`` spends ~50 ms in YAML per file, too much
for a file every half second.

Bag time of a message (the timestamp the recorder stores it under, and
:func:`~dr_adaptation.recording.records.write_run_record` too): its header stamp (sim
time t_k = k / f_s in lockstep) when it has a non-zero one, the ``clock`` field of
``/clock``; otherwise (parameter events, the unstamped START status) the newest such time
the writer has seen, i.e. the receive time expressed in the data's time base.
"""

from __future__ import annotations

import functools
import os
import shutil
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml
from rosbags.interfaces import Connection
from rosbags.rosbag2.metadata import dump_qos_v9

from .errors import BagError
from .typestore import ROS_DISTRO, TopicSpec, typestore

BAG_VERSION: Literal[9] = 9

#: Writing stops with a clear error at start when less than this is free [bytes].
MIN_FREE_BYTES = 64 * 2**20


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
