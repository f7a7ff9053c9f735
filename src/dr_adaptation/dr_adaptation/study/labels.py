"""Spectral labels and the schedule of a case, from its spectra alone (no simulation).

* desired pair (g_c, tau_c): (8) with the real absorber at the real frequency
  (:func:`~dr_adaptation.summary.desired_pair`);
* realised nominal pair: the nominal pair (8) of the nominal absorber at f^
  (:func:`~dr_adaptation.summary.nominal_pair`) as the actuator realises it,
  (gain_scale g_n, tau_n + extra_delay + T/2) (:func:`~dr_adaptation.summary.effective_pair`);
* sigma of each: the spectral abscissa of (5) on the real plant
  (:func:`~dr_adaptation.spectrum.coupled_spectrum`).

Label: ``unstable`` if sigma(realised nominal) > 0; ``stable`` if both are below
``criteria.stable_abscissa``; ``marginal`` otherwise. The schedule rule is in
:class:`~.config.StudySchedule`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from typing import Any

from ..spectrum import correction_interval, coupled_spectrum, settling_time
from ..summary import desired_pair, effective_pair, nominal_pair
from .config import StudyConfig
from .family import Timing, case_scenario, draw_case

STABLE, UNSTABLE, MARGINAL = 'stable', 'unstable', 'marginal'
LABELS = (STABLE, UNSTABLE, MARGINAL)


def spectral_label(desired_abscissa: float, realised_abscissa: float,
                   stable_abscissa: float) -> str:
    """``unstable``, ``stable`` or ``marginal`` from the two spectral abscissas [1/s]."""
    if realised_abscissa > 0.0:
        return UNSTABLE
    if desired_abscissa < stable_abscissa and realised_abscissa < stable_abscissa:
        return STABLE
    return MARGINAL


def case_timing(config: StudyConfig, interval: float, frequency_hz: float,
                cycles_per_window: int) -> Timing:
    """Apply the schedule rule: first correction, T_c and the padded duration [s]."""
    schedule = config.schedule
    start = schedule.dr_on_time + interval + schedule.settle_margin
    window = cycles_per_window / frequency_hz  # T_d = N_c / f^ (29)
    end = (start + (schedule.steps + schedule.slack_intervals) * interval
           + schedule.final_windows * window)
    bins = math.ceil(end / schedule.duration_bin - 1e-9)
    return Timing(start, interval, bins * schedule.duration_bin)


def plan_case(config: StudyConfig, base_document: Mapping[str, Any],
              index: int) -> dict[str, Any]:
    """Draw case ``index``, label it from its spectra and fix its schedule.

    Returns
    -------
    dict
        JSON-ready: ``index``, ``inputs``, ``noise_seed``, the three pairs, both
        spectral abscissas, ``label``, ``correction_interval`` and its source, the
        timing, ``sample_rate_hz``, ``n_samples`` and ``dofs`` (the batch group).
    """
    inputs, noise_seed = draw_case(config, config.seed, index)
    scenario = case_scenario(base_document, config, inputs, noise_seed, None, index)
    plant, supervisor = scenario.plant, scenario.supervisor
    frequency = supervisor.nominal.frequency_hz or plant.excitation.frequency_hz
    desired = desired_pair(plant)
    nominal = nominal_pair(supervisor, frequency)
    realised = effective_pair(plant, *nominal)
    count = config.criteria.spectrum_roots
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        sigma_desired = coupled_spectrum(plant.primary, plant.absorber, *desired,
                                         count).spectral_abscissa
        sigma_realised = coupled_spectrum(plant.primary, plant.absorber, *realised,
                                          count).spectral_abscissa
    fraction = supervisor.thresholds.settle_fraction
    cycles = supervisor.correction.cycles_per_window
    cap = config.schedule.max_interval

    def interval_of(sigma: float) -> float:  # T_c = T_s + N_c / f^ (29)
        return correction_interval(settling_time(sigma, fraction), cycles, frequency)

    interval, source = interval_of(sigma_realised), 'realised_nominal_pair'
    if not math.isfinite(interval):  # the realised nominal pair is unstable: fallback
        if config.schedule.fallback == 'desired_pair':
            interval, source = interval_of(sigma_desired), 'desired_pair'
        if not math.isfinite(interval):
            interval, source = cap, 'max_interval'
    capped = interval > cap
    timing = case_timing(config, min(interval, cap), frequency, cycles)
    final = case_scenario(base_document, config, inputs, noise_seed, timing, index)
    return {
        'index': index,
        'inputs': inputs,
        'noise_seed': noise_seed,
        'desired_pair': list(desired),
        'nominal_pair': list(nominal),
        'realised_nominal_pair': list(realised),
        'desired_abscissa': sigma_desired,
        'realised_nominal_abscissa': sigma_realised,
        'label': spectral_label(sigma_desired, sigma_realised,
                                config.criteria.stable_abscissa),
        'correction_interval': timing.correction_interval,
        'interval_source': source,
        'interval_capped': capped,
        'correction_start_time': timing.correction_start_time,
        'duration': final.plant.duration,
        'sample_rate_hz': final.plant.sample_rate_hz,
        'n_samples': final.plant.n_samples,
        'dofs': 2 + len(final.plant.primary.chain.masses),
        'spectrum_warnings': len(caught),
    }


def plan_timing(plan: Mapping[str, Any]) -> Timing:
    """Return the :class:`~.family.Timing` of a planned case."""
    return Timing(plan['correction_start_time'], plan['correction_interval'],
                  plan['duration'])
