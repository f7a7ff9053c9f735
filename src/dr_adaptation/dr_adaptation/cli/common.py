"""Helpers shared by the command-line tools: argument errors, JSON output."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn


def fail(message: str, code: int = 2) -> NoReturn:
    """Print ``message`` to stderr and exit with ``code``."""
    print(f'error: {message}', file=sys.stderr)
    raise SystemExit(code)


def json_safe(value: Any) -> Any:
    """Replace NaN and infinities (not JSON) with None, recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(item) for item in value]
    return value


def write_json(path: Path, document: Any) -> Path:
    """Write ``document`` as indented, strict JSON (NaN and inf become null)."""
    path.write_text(json.dumps(json_safe(document), indent=2, allow_nan=False) + '\n',
                    encoding='utf-8')
    return path


def output_dir(path: str) -> Path:
    """Create the output directory; a clear error if it cannot be written."""
    directory = Path(path)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / '.write-test'
        probe.write_text('', encoding='utf-8')
        probe.unlink()
    except OSError as err:
        fail(f'--out {directory}: cannot write there ({err.strerror})')
    return directory


def nominal_sets(directory: str | None, overrides: Sequence[str]) -> list[str]:
    """``--set`` items of ``--nominal-from DIR`` (dr-identify's values), then ``overrides``."""
    if directory is None:
        return list(overrides)
    from ..identify import IdentificationError, read_identified

    try:
        return read_identified(directory, overrides)
    except IdentificationError as err:
        fail(str(err))
