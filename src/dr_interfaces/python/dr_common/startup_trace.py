"""Where the start-up of a node graph goes: time marks, written only when asked for.

With ``DR_STARTUP_TRACE`` set to a file path in the environment, :func:`mark` appends
one JSON line per call to that file: ``{"t": ..., "pid": ..., "who": ..., "event": ...,
"cpu": ...}`` with ``t`` from :func:`time.monotonic` (CLOCK_MONOTONIC, one clock for
every process of the machine, so the marks of the tool and of the node processes it
starts compare directly) and ``cpu`` the CPU time the process has used so far
(:func:`time.process_time`, every thread; less sensitive to the load than ``t``).
Without the variable it does nothing. ``bench/bench_startup.py`` sets it and reads the
marks back (:func:`read_marks`).

Plain Python with no ROS imports, and none but the standard library: it is imported
before the heavy modules whose cost it measures.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

#: The environment variable naming the trace file.
TRACE_VARIABLE = 'DR_STARTUP_TRACE'


def mark(who: str, event: str, t: float | None = None) -> None:
    """Append the mark ``event`` of ``who`` (at ``t``, default now) to the trace file.

    One ``write`` of one line to a file opened for appending, so marks of several
    processes do not interleave within a line. Does nothing when the variable is unset.
    """
    path = os.environ.get(TRACE_VARIABLE)
    if not path:
        return
    line = json.dumps({'t': time.monotonic() if t is None else t, 'pid': os.getpid(),
                       'who': who, 'event': event, 'cpu': time.process_time()}) + '\n'
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line.encode())
    finally:
        os.close(fd)


def read_marks(path: str | Path) -> list[dict[str, Any]]:
    """Return the marks of a trace file, in time order ([] if there is none)."""
    try:
        text = Path(path).read_text(encoding='utf-8')
    except FileNotFoundError:
        return []
    marks = [json.loads(line) for line in text.splitlines() if line.strip()]
    return sorted(marks, key=lambda m: m['t'])
