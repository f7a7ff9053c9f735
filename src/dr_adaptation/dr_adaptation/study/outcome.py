"""What one run says about a case: states, steps, RMS levels, reduction, peak ratio.

* RMS of the nominal DR: ``rms_x_p`` of the first correction event (the data window
  before step 1).
* RMS after step i: ``rms_x_p`` of the correction event following step i; after the
  last step applied, the RMS over the final window of the run.
* reduction after 3 steps: RMS after step 3 / RMS of the nominal DR (the fraction
  left: 0.01 is a 99 % reduction; NaN with fewer than 3 steps).
* steps to 99 %: the first step after which the RMS is at most
  ``criteria.converged_ratio`` times the nominal DR's (None if none).
* converged: a ``stable`` case whose final RMS (after the last step's check) is at
  most ``criteria.converged_ratio`` times the nominal DR's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ..streaming import CaseStatistics
from ..supervisor import EventKind, State
from .config import INPUT_NAMES, StudyConfig
from .labels import STABLE


def finite_or_none(value: float) -> float | None:
    """``value`` as a float, None if it is NaN or infinite (JSON has neither)."""
    number = float(value)
    return number if math.isfinite(number) else None


def case_outcome(plan: Mapping[str, Any], stats: CaseStatistics,
                 config: StudyConfig) -> dict[str, Any]:
    """Return the outcome (JSON-ready, NaN as None) of a planned, simulated case."""
    decisions = stats.decisions
    corrections = [d for d in decisions if d.kind is EventKind.CORRECTION]
    steps = [d for d in corrections if d.state is State.CORRECTING]
    reverted = sum(d.state is State.REVERTED for d in corrections)
    stop = next((d for d in decisions if d.state is State.SAFETY_STOP), None)
    last = stats.last_decision
    nominal_dr = corrections[0].rms_x_p if corrections else math.nan
    after_step = []
    for number, step in enumerate(steps, start=1):
        following = next((d for d in corrections if d.sample > step.sample), None)
        if number == len(steps) or following is None:
            after_step.append(stats.final_rms)
        else:
            after_step.append(following.rms_x_p)
    ratio = config.criteria.converged_ratio
    reference = nominal_dr if nominal_dr > 0 else math.nan
    reduction_3 = after_step[2] / reference if len(after_step) >= 3 else math.nan
    to_target = next((number for number, level in enumerate(after_step, start=1)
                      if level <= ratio * reference), None)
    converged = (plan['label'] == STABLE and math.isfinite(reference)
                 and stats.final_rms <= ratio * reference)
    desired, nominal = plan['desired_pair'], plan['nominal_pair']
    realised = plan['realised_nominal_pair']
    outcome: dict[str, Any] = {
        'index': plan['index'],
        'label': plan['label'],
        **{name: plan['inputs'][name] for name in INPUT_NAMES},
        'noise_seed': plan['noise_seed'],
        'desired_gain': desired[0], 'desired_delay': desired[1],
        'nominal_gain': nominal[0], 'nominal_delay': nominal[1],
        'realised_nominal_gain': realised[0], 'realised_nominal_delay': realised[1],
        'desired_abscissa': plan['desired_abscissa'],
        'realised_nominal_abscissa': plan['realised_nominal_abscissa'],
        'correction_interval': plan['correction_interval'],
        'interval_source': plan['interval_source'],
        'interval_capped': plan['interval_capped'],
        'correction_start_time': plan['correction_start_time'],
        'duration': plan['duration'],
        'sample_rate_hz': plan['sample_rate_hz'],
        'final_state': last.state.name.lower() if last is not None else 'passive',
        'steps': len(steps),
        'reverted_steps': reverted,
        'safety_stop': stop is not None,
        'safety_stop_time': stop.time if stop is not None else None,
        'rms_nominal_dr': finite_or_none(nominal_dr),
        'rms_after_step': [finite_or_none(level) for level in after_step],
        'final_rms': finite_or_none(stats.final_rms),
        'reduction_after_3_steps': finite_or_none(reduction_3),
        'steps_to_99': to_target,
        'converged': converged,
        'peak_ratio': finite_or_none(stats.peak_ratio),
        'passive_peak': finite_or_none(stats.passive_peak),
        'segment_peaks': [finite_or_none(peak) for peak in stats.segment_peaks],
        'monitor_events': stats.monitor_events,
        'spectrum_warnings': plan['spectrum_warnings'],
        'decisions': [[d.time, d.kind.value, d.state.name.lower(), d.step,
                       finite_or_none(d.rms_x_p)] for d in decisions],
    }
    return outcome
