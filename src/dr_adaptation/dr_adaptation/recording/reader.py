"""Reading a bag: :func:`read_run` reads what the dr-* tools need.

Samples, commands, decisions and the scenario stored beside the bag; a
:class:`~.errors.BagError` names what is missing.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import yaml
from dr_common.topics import ACTUATION_TYPE, DISPLACEMENT_TYPE, STATUS_TYPE
from numpy.typing import NDArray

from ..messages import status_to_decision
from .errors import BagError
from .provenance import PROVENANCE_FILE, SCENARIO_FILE
from .typestore import stamp_ns, typestore

if TYPE_CHECKING:
    from ..scenario import Scenario
    from ..supervisor import Decision

FloatArray = NDArray[np.float64]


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
    from ..scenario import ScenarioError, apply_overrides, scenario_from_document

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

    A message recorded twice, identical (a lockstep plant's repeat of a sample that got
    no command, and the commands sent again for it), is read once.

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
    # A sample published again with the same stamp and values (a lockstep plant that had
    # no command for it, plant_sim's lockstep.start_retry) and the commands the
    # controller sent again for it are one sample and one command each.
    rows = list(dict.fromkeys(rows))
    commands = list(dict.fromkeys(commands))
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
