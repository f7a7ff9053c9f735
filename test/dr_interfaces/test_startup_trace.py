"""dr_common.startup_trace: marks only when asked for, one line each, on one clock."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from dr_common.startup_trace import TRACE_VARIABLE, mark, read_marks


def test_no_variable_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(TRACE_VARIABLE, raising=False)
    monkeypatch.chdir(tmp_path)
    mark('tool', 'imports done')
    assert list(tmp_path.iterdir()) == []


def test_marks_of_several_processes_share_one_clock(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    trace = tmp_path / 'trace.jsonl'
    monkeypatch.setenv(TRACE_VARIABLE, str(trace))
    before = time.monotonic()
    mark('tool', 'spawn child')
    code = ("from dr_common.startup_trace import mark\n"
            "for i in range(50): mark('child', f'event {i}')\n")
    subprocess.run([sys.executable, '-c', code], check=True, env=dict(os.environ))
    mark('tool', 'child done')
    after = time.monotonic()
    marks = read_marks(trace)
    assert [m['event'] for m in marks] == ['spawn child', *(f'event {i}' for i in range(50)),
                                           'child done']
    assert {m['who'] for m in marks[1:-1]} == {'child'}
    assert marks[1]['pid'] != marks[0]['pid'] == os.getpid()
    # CLOCK_MONOTONIC is the machine's: the child's marks fall between the parent's.
    assert before <= marks[0]['t'] <= marks[1]['t'] and marks[-2]['t'] <= marks[-1]['t'] <= after


def test_explicit_time_and_missing_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    trace = tmp_path / 'trace.jsonl'
    monkeypatch.setenv(TRACE_VARIABLE, str(trace))
    assert read_marks(trace) == []
    mark('tool', 'later', 20.0)
    mark('tool', 'earlier', 10.0)
    assert [(m['event'], m['t']) for m in read_marks(trace)] == [('earlier', 10.0),
                                                                ('later', 20.0)]
