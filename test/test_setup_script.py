"""scripts/setup.sh refuses bad set-up input with a clear message and a non-zero exit.

Each case feeds the script one defect (an old Python, no cmake, no C++ compiler, a pin
pip cannot download) with the venv in a temporary directory, and checks that the
message names what is missing and how to get it. Nothing here touches the network:
the download failure is made with an empty package index.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SETUP = ROOT / 'scripts' / 'setup.sh'


def run_setup(env_overrides: dict[str, str], tmp_path: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env.setdefault('DR_VENV', str(tmp_path / 'venv'))
    env['DR_BUILD_DIR'] = str(tmp_path / 'build')
    env.update(env_overrides)
    return subprocess.run(
        ['bash', str(SETUP)], env=env, capture_output=True, text=True, timeout=300
    )


def path_without(tmp_path: Path, *names: str) -> str:
    """Return a PATH with every executable of the current PATH except ``names``."""
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    for directory in os.environ['PATH'].split(os.pathsep):
        if not os.path.isdir(directory):
            continue
        for entry in os.scandir(directory):
            target = bin_dir / entry.name
            if entry.name in names or target.exists() or target.is_symlink():
                continue
            if entry.is_file() and os.access(entry.path, os.X_OK):
                target.symlink_to(entry.path)
    return str(bin_dir)


def test_old_python_is_refused(tmp_path: Path) -> None:
    fake_bin = tmp_path / 'fake'
    fake_bin.mkdir()
    fake = fake_bin / 'python3'
    fake.write_text('#!/bin/sh\necho "Python 3.8.10"\n')
    fake.chmod(0o755)
    env = {'PATH': f'{fake_bin}{os.pathsep}{os.environ["PATH"]}'}
    env.pop('DR_PYTHON', None)
    result = run_setup({**env, 'DR_PYTHON': 'python3'}, tmp_path)
    assert result.returncode != 0
    assert '3.8.10' in result.stderr
    assert 'needs CPython 3.11' in result.stderr
    assert 'pyenv install 3.11' in result.stderr
    assert 'DR_PYTHON=' in result.stderr
    assert not (tmp_path / 'venv').exists()


def test_missing_python_is_refused(tmp_path: Path) -> None:
    result = run_setup({'DR_PYTHON': str(tmp_path / 'no-such-python')}, tmp_path)
    assert result.returncode != 0
    assert 'not found' in result.stderr
    assert 'CPython 3.11' in result.stderr
    assert not (tmp_path / 'venv').exists()


def test_missing_cmake_is_refused(tmp_path: Path) -> None:
    env = {'PATH': path_without(tmp_path, 'cmake'), 'DR_PYTHON': sys.executable}
    result = run_setup(env, tmp_path)
    assert result.returncode != 0
    assert 'cmake not found' in result.stderr
    assert 'apt-get install cmake g++' in result.stderr
    assert not (tmp_path / 'venv').exists()


def test_missing_cxx_compiler_is_refused(tmp_path: Path) -> None:
    env = {
        'PATH': path_without(tmp_path, 'c++', 'g++', 'clang++'),
        'DR_PYTHON': sys.executable,
        'CXX': '',
    }
    result = run_setup(env, tmp_path)
    assert result.returncode != 0
    assert 'C++ compiler' in result.stderr
    assert 'apt-get install cmake g++' in result.stderr
    assert not (tmp_path / 'venv').exists()


def test_unreachable_pin_is_named(tmp_path: Path) -> None:
    requirements = tmp_path / 'requirements.txt'
    requirements.write_text('numpy==2.4.6\n')
    empty_index = tmp_path / 'empty-index'
    empty_index.mkdir()
    env = {
        'DR_PYTHON': sys.executable,
        'DR_REQUIREMENTS': str(requirements),
        # No index and an empty find-links folder: pip finds nothing, offline.
        'PIP_NO_INDEX': '1',
        'PIP_FIND_LINKS': str(empty_index),
    }
    result = run_setup(env, tmp_path)
    assert result.returncode != 0
    assert "could not download the requirement 'numpy==2.4.6'" in result.stderr
    assert 'network' in result.stderr and 'package index' in result.stderr
    assert 'pip index versions numpy' in result.stderr


def test_second_run_skips_everything() -> None:
    """In the repository's own .venv, a run right after a run does no pip and no cmake."""
    venv = ROOT / '.venv'
    if Path(sys.prefix).resolve() != venv.resolve():
        pytest.skip('runs only from the .venv made by scripts/setup.sh')
    env = {k: v for k, v in os.environ.items() if not k.startswith('DR_')}

    def run() -> tuple[subprocess.CompletedProcess[str], float]:
        start = time.monotonic()
        result = subprocess.run(
            ['bash', str(SETUP)], env=env, capture_output=True, text=True, timeout=600
        )
        assert result.returncode == 0, result.stdout + result.stderr
        return result, time.monotonic() - start

    run()  # brings the venv up to date if a file changed since the last set-up
    result, elapsed = run()
    assert result.stdout.count('unchanged, skipped') == 3, result.stdout
    # The bound set for a run with nothing changed; it takes about 1 s here.
    assert elapsed < 15.0, result.stdout
