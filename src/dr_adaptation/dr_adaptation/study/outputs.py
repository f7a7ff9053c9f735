"""The study's tables: ``study.json`` (the counts) and ``cases.csv`` (one row per case).

``study.json`` has exactly these keys:

* ``cases``, ``stable``, ``unstable``, ``marginal``: case counts by spectral label;
* ``converged``: stable cases whose final RMS(x_p) (the run ends after the check of
  the last step) is at most ``criteria.converged_ratio`` of their nominal-DR RMS;
* ``false_stops``: stable cases that ended in SAFETY_STOP;
* ``missed_divergences``: unstable cases never stopped;
* ``late_stops``: unstable cases stopped with a peak ratio above
  ``criteria.late_stop_peak_ratio``;
* ``wall_seconds``: the wall time of this invocation.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .config import INPUT_NAMES, StudyConfig
from .labels import MARGINAL, STABLE, UNSTABLE

SUMMARY_KEYS = ('cases', 'stable', 'unstable', 'marginal', 'converged', 'false_stops',
                'missed_divergences', 'late_stops', 'wall_seconds')

#: The columns of cases.csv before the RMS after each step, and after it.
LEADING_COLUMNS = ('index', 'label', *INPUT_NAMES, 'noise_seed', 'sample_rate_hz',
                   'duration', 'correction_start_time', 'correction_interval',
                   'interval_source', 'interval_capped', 'desired_gain', 'desired_delay',
                   'nominal_gain', 'nominal_delay', 'realised_nominal_gain',
                   'realised_nominal_delay', 'desired_abscissa', 'realised_nominal_abscissa',
                   'final_state', 'steps', 'reverted_steps', 'safety_stop',
                   'safety_stop_time', 'rms_nominal_dr')
TRAILING_COLUMNS = ('final_rms', 'reduction_after_3_steps', 'steps_to_99', 'converged',
                    'peak_ratio', 'passive_peak', 'monitor_events', 'spectrum_warnings')


def _number(value: Any) -> float:
    return math.nan if value is None else float(value)


def study_summary(outcomes: Sequence[dict[str, Any]], config: StudyConfig,
                  wall_seconds: float) -> dict[str, Any]:
    """Count the cases for ``study.json`` (see the module docstring)."""
    def count(label: str) -> int:
        return sum(case['label'] == label for case in outcomes)

    late = config.criteria.late_stop_peak_ratio
    unstable = [case for case in outcomes if case['label'] == UNSTABLE]
    return {
        'cases': len(outcomes),
        'stable': count(STABLE),
        'unstable': len(unstable),
        'marginal': count(MARGINAL),
        'converged': sum(bool(case['converged']) for case in outcomes),
        'false_stops': sum(case['label'] == STABLE and case['final_state'] == 'safety_stop'
                           for case in outcomes),
        'missed_divergences': sum(not case['safety_stop'] for case in unstable),
        'late_stops': sum(case['safety_stop'] and _number(case['peak_ratio']) > late
                          for case in unstable),
        'wall_seconds': float(wall_seconds),
    }


def csv_columns(steps: int) -> list[str]:
    """Return the header of cases.csv with ``steps`` columns of RMS after each step."""
    return [*LEADING_COLUMNS, *(f'rms_after_step_{i}' for i in range(1, steps + 1)),
            *TRAILING_COLUMNS]


def _cell(value: Any) -> str:
    """Exact text: floats by repr (they read back bit for bit), None as empty."""
    if value is None:
        return ''
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    return str(value)


def write_cases_csv(path: Path, outcomes: Sequence[dict[str, Any]], steps: int) -> Path:
    """One row per case (index order); ``steps`` RMS-after-step columns (empty if fewer)."""
    columns = csv_columns(max(steps, *(len(c['rms_after_step']) for c in outcomes))
                          if outcomes else steps)
    with path.open('w', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream)
        writer.writerow(columns)
        for case in outcomes:
            after = case['rms_after_step']
            row = {**case, **{f'rms_after_step_{i}': level
                              for i, level in enumerate(after, start=1)}}
            writer.writerow([_cell(row.get(column)) for column in columns])
    return path
