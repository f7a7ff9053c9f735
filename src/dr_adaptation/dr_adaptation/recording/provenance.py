"""The files beside a bag's storage files: the scenario of the run and its provenance.

The directory of a bag also holds ``scenario.yaml`` (the scenario the nodes ran) and
``provenance.yaml`` (software version, tool, time), see :func:`write_provenance`.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from .errors import BagError

#: File beside the bag's storage files: the scenario (ROS parameter file) of the run.
SCENARIO_FILE = 'scenario.yaml'
#: File beside the bag's storage files: software version, tool, creation time.
PROVENANCE_FILE = 'provenance.yaml'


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
