"""``dr-export BAG --out DIR [--format csv|parquet]``: one table per topic.

For MATLAB (``readtable``) and pandas users. Each topic of the bag becomes
``DIR/<topic>.csv`` (``/displacements`` -> ``displacements.csv``) with the columns
``sample`` (if the message has one), ``time`` (bag time [s]: the header stamp, see
:mod:`dr_adaptation.recording.writer`), ``timestamp_ns`` (the same, integer
nanoseconds), then every field, nested names joined with dots (``header.stamp.sec``).
Floats are written with all their digits (they read back bit for bit), NaN as ``NaN``,
booleans as 1 / 0; arrays and sequences of messages (parameter events) as JSON text.
``--format parquet`` writes ``<topic>.parquet`` instead, if pyarrow is installed (it is
not a dependency).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..recording.errors import BagError
from ..recording.reader import open_reader
from .common import fail, output_dir


def _is_message(value: Any) -> bool:
    return dataclasses.is_dataclass(value) and not isinstance(value, type)


def _field_names(message: Any, typestore: Any) -> list[str]:
    """Return the message's fields in definition order (constants left out)."""
    return [name for name, _ in typestore.fielddefs[message.__msgtype__][1]]


def _plain(value: Any, typestore: Any) -> Any:
    """Convert a field value to a JSON-ready form (for arrays and sequences of messages)."""
    if _is_message(value):
        return {name: _plain(getattr(value, name), typestore)
                for name in _field_names(value, typestore)}
    if hasattr(value, 'tolist'):
        return _plain(value.tolist(), typestore)
    if isinstance(value, (list, tuple)):
        return [_plain(v, typestore) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


def flatten_message(message: Any, typestore: Any, prefix: str = '') -> dict[str, Any]:
    """Field name (dotted) -> scalar value; arrays and message sequences as JSON text."""
    row: dict[str, Any] = {}
    for name in _field_names(message, typestore):
        value = getattr(message, name)
        column = f'{prefix}{name}'
        if _is_message(value):
            row.update(flatten_message(value, typestore, f'{column}.'))
        elif hasattr(value, 'tolist') or isinstance(value, (list, tuple)):
            row[column] = json.dumps(_plain(value, typestore))
        else:
            row[column] = value
    return row


def _cell(value: Any) -> Any:
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, float):
        return 'NaN' if math.isnan(value) else repr(value)
    return value


def file_name(topic: str) -> str:
    """``/displacements`` -> ``displacements``; ``/ns/x`` -> ``ns_x``."""
    return topic.strip('/').replace('/', '_') or 'root'


def export(bag: str | Path, out: Path, fmt: str = 'csv') -> dict[str, tuple[Path, int]]:
    """Write one table per topic; return topic -> (file, rows)."""
    if fmt == 'parquet':
        try:
            import pyarrow as pa  # type: ignore[import-not-found]
            import pyarrow.parquet as pq  # type: ignore[import-not-found]
        except ImportError:
            msg = 'parquet needs pyarrow, which is not installed (pip install pyarrow)'
            raise BagError(msg) from None
    reader = open_reader(bag)
    written: dict[str, tuple[Path, int]] = {}
    try:
        for topic, info in sorted(reader.topics.items()):
            connections = [c for c in reader.connections if c.topic == topic]
            rows: list[dict[str, Any]] = []
            for connection, timestamp, data in reader.messages(connections=connections):
                fields = flatten_message(reader.deserialize(data, connection.msgtype),
                                         reader.typestore)
                row: dict[str, Any] = {}
                if 'sample' in fields:
                    row['sample'] = fields.pop('sample')
                row['time'] = timestamp / 1e9
                row['timestamp_ns'] = timestamp
                row.update(fields)
                rows.append(row)
            if not rows:
                # An empty topic still gets its columns, from the message definition.
                definition = reader.typestore.fielddefs.get(info.msgtype, ((), ()))
                names = ['time', 'timestamp_ns', *(name for name, _ in definition[1])]
            else:
                names = list(rows[0])
            path = out / f'{file_name(topic)}.{fmt}'
            if fmt == 'csv':
                with path.open('w', newline='', encoding='utf-8') as stream:
                    writer = csv.writer(stream)
                    writer.writerow(names)
                    for row in rows:
                        writer.writerow([_cell(row[name]) for name in names])
            else:
                columns = {name: [row[name] for row in rows] for name in names}
                pq.write_table(pa.table(columns), path)
            written[topic] = (path, len(rows))
    except BagError:
        raise
    except Exception as err:  # noqa: BLE001 -- a damaged file fails in many ways
        msg = f'{bag}: cannot read the messages: {err}'
        raise BagError(msg) from err
    finally:
        reader.close()
    return written


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``dr-export``."""
    parser = argparse.ArgumentParser(prog='dr-export', description=__doc__.splitlines()[0])
    parser.add_argument('bag', help='bag directory')
    parser.add_argument('--out', required=True, help='output directory')
    parser.add_argument('--format', choices=('csv', 'parquet'), default='csv')
    args = parser.parse_args(argv)
    out = output_dir(args.out)
    try:
        written = export(args.bag, out, args.format)
    except BagError as err:
        fail(str(err))
    for topic, (path, count) in written.items():
        print(f'{topic}: {count} rows -> {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
