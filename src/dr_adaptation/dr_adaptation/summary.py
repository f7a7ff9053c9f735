"""The experiment summary (``summary.json``), computed from samples and decisions.

The same function serves the offline runner, the node graph (from what went over the
topics) and the report (from a bag), so that their summaries can be compared number by
number.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from dr_plant_sim.config import PlantSimConfig
from numpy.typing import ArrayLike

from .config import SupervisorConfig
from .correction import rms
from .supervisor import Decision, EventKind, State
from .tuning import tuned_pair

#: Excitation cycles in each RMS of the summary.
SUMMARY_CYCLES = 3
#: Span of ``rms.tail`` [s]: the end of the run, where a drifting frequency is judged.
TAIL_SECONDS = 10.0


def summary_window(sample_rate_hz: float, frequency_hz: float) -> int:
    """Count the samples in the last SUMMARY_CYCLES cycles at ``frequency_hz`` (>= 1)."""
    return max(1, round(SUMMARY_CYCLES * sample_rate_hz / frequency_hz))


def pair_dict(gain: float, delay: float) -> dict[str, float]:
    """``{'gain': g [N/m], 'delay': tau [s]}``."""
    return {'gain': float(gain), 'delay': float(delay)}


def desired_pair(plant: PlantSimConfig) -> tuple[float, float]:
    """(g_c, tau_c) from (8) with the real absorber and the real (initial) frequency."""
    absorber = plant.absorber
    pair = tuned_pair(absorber.mass, absorber.total_stiffness, absorber.total_damping,
                      plant.excitation.frequency_hz)
    return float(pair.gain), float(pair.delay)


def nominal_pair(supervisor: SupervisorConfig, frequency_hz: float) -> tuple[float, float]:
    """(g_n, tau_n) from (8) with the nominal absorber at f^."""
    absorber = supervisor.nominal.absorber
    pair = tuned_pair(absorber.mass, absorber.total_stiffness, absorber.total_damping,
                      frequency_hz)
    return float(pair.gain), float(pair.delay)


def effective_pair(plant: PlantSimConfig, gain: float, delay: float) -> tuple[float, float]:
    """Return the pair the actuator realises: (gain_scale g, tau + extra_delay + T/2).

    T/2 is the delay of the zero-order hold (physics reference Sec. 3, error (b)).
    """
    actuator = plant.actuator
    return (actuator.gain_scale * gain,
            delay + actuator.extra_delay + 0.5 * plant.sample_period)


def tail_rms(x_p: ArrayLike, sample_rate_hz: float, seconds: float = TAIL_SECONDS) -> float:
    """RMS of x_p over its last ``seconds`` [m]: round(seconds f_s) samples, or all of it.

    NaN for an empty record.
    """
    x = np.asarray(x_p, dtype=float)
    length = max(1, min(x.size, round(seconds * sample_rate_hz)))
    return rms(x[x.size - length:])


def window_rms(x_p: np.ndarray, end_sample: int, length: int) -> float:
    """RMS of x_p over the ``length`` samples ending at ``end_sample`` (inclusive)."""
    start = max(0, end_sample + 1 - length)
    return rms(x_p[start:end_sample + 1])


def spectrum_summary(plant: PlantSimConfig, gain: float, delay: float, fraction: float,
                     cycles: int, frequency_hz: float) -> dict[str, Any]:
    """Rightmost root of (5) on the real plant, T_s and T_c (29) for one pair."""
    # Imported here: the experiment's monitor imports this module for its windows
    # before the run, and the spectrum (scipy.linalg) is needed only at the end.
    from .spectrum import correction_interval, coupled_spectrum, settling_time

    spectrum = coupled_spectrum(plant.primary, plant.absorber, gain, delay)
    root = complex(spectrum.roots[0])
    settle = settling_time(spectrum.spectral_abscissa, fraction)
    return {
        'gain': float(gain),
        'delay': float(delay),
        'rightmost_root_re': root.real,
        'rightmost_root_im': abs(root.imag),
        'residual': float(spectrum.residuals[0]),
        'settling_time': settle,
        'correction_interval': correction_interval(settle, cycles, frequency_hz),
    }


def experiment_summary(plant: PlantSimConfig, supervisor: SupervisorConfig,
                       x_p: ArrayLike, decisions: Sequence[Decision]) -> dict[str, Any]:
    """Build the summary of one run.

    Parameters
    ----------
    plant, supervisor : configs
        The scenario (the real plant is needed for the desired pair and its spectrum).
    x_p : array_like
        Measured x_p for samples 0 .. n - 1 [m].
    decisions : sequence of Decision
        Every supervisor decision of the run, in order.

    Returns
    -------
    dict
        ``desired_pair``, ``nominal_pair``, ``final_pair``, ``rms`` (``passive``,
        ``nominal_dr``, ``after_step``, ``final``: after the last step or undone
        step, and ``tail``: over the last :data:`TAIL_SECONDS` of the run),
        ``steps``, ``spectrum`` (for the desired pair on the real plant, with
        ``final_effective`` for the realised final pair) and ``reduction`` (of
        ``final``).
    """
    x = np.asarray(x_p, dtype=float)
    fs = plant.sample_rate_hz
    on = next((d for d in decisions if d.kind is EventKind.DR_ON and d.pair_changed), None)
    frequency = on.frequency_hz if on is not None else supervisor.nominal.frequency_hz
    if not frequency > 0:
        frequency = plant.excitation.frequency_hz
    length = summary_window(fs, frequency)
    corrections = [d for d in decisions if d.kind is EventKind.CORRECTION]
    applied = [d for d in corrections if d.state is State.CORRECTING]
    end = x.size - 1
    passive = window_rms(x, on.sample, length) if on is not None else window_rms(x, end, length)
    first = applied[0].sample if applied else end
    nominal_dr = window_rms(x, first, length) if on is not None else math.nan
    # Pair changes of the corrections: steps, and steps undone (safety.revert_growth).
    changes = [d for d in corrections if d.state in (State.CORRECTING, State.REVERTED)]
    # The steps in force at the end, in order (step 1, 2, ...): undone ones left out.
    followers = [*changes[1:], None] if changes else []
    kept = [d for d, after in zip(changes, followers, strict=True)
            if d.state is State.CORRECTING
            and (after is None or after.state is not State.REVERTED)]
    after_step = []
    for step in kept:
        later = next((d.sample for d in corrections if d.sample > step.sample), end)
        after_step.append(window_rms(x, later, length))
    desired = desired_pair(plant)
    nominal = nominal_pair(supervisor, frequency)
    last = decisions[-1] if decisions else None
    final = (last.gain, last.delay) if last is not None else (0.0, 0.0)
    thresholds, cycles = supervisor.thresholds, supervisor.correction.cycles_per_window
    spectrum = spectrum_summary(plant, *desired, thresholds.settle_fraction, cycles,
                                frequency)
    if final[0] != 0:
        spectrum['final_effective'] = spectrum_summary(
            plant, *effective_pair(plant, *final), thresholds.settle_fraction, cycles,
            frequency)
    reference = nominal_dr if math.isfinite(nominal_dr) else passive
    # After the last pair change of a correction event: a step, or a step undone.
    final_rms = reference
    if changes:
        later = next((d.sample for d in corrections if d.sample > changes[-1].sample), end)
        final_rms = window_rms(x, later, length)
    return {
        'desired_pair': pair_dict(*desired),
        'nominal_pair': pair_dict(*nominal),
        'final_pair': pair_dict(*final),
        'frequency_hz': frequency,
        'rms': {'passive': passive, 'nominal_dr': nominal_dr, 'after_step': after_step,
                'final': final_rms, 'tail': tail_rms(x, fs)},
        'reduction': {
            'final_vs_nominal_dr': 1.0 - final_rms / reference if reference else math.nan,
            'final_vs_nominal_dr_db': (20.0 * math.log10(final_rms / reference)
                                       if reference and final_rms > 0 else math.nan),
        },
        'steps': [
            {'time': d.time, 'sample': d.sample, 'state': d.state.name.lower(),
             'reason': d.reason, 'k_hat': d.k_hat, 'c_hat': d.c_hat, 'dk': d.dk, 'dc': d.dc,
             'gain': d.gain, 'delay': d.delay, 'rms_x_p': d.rms_x_p, 'rms_x_a': d.rms_x_a}
            for d in corrections
        ],
        'final_state': last.state.name.lower() if last is not None else 'passive',
        'spectrum': spectrum,
    }
