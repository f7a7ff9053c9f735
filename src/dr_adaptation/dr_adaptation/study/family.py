"""Drawing the cases of a study and building each one's scenario.

Case ``index`` of a study with seed ``seed`` is drawn from
``numpy.random.default_rng([seed, index])``: one uniform variate per input, in the
fixed order of :data:`~.config.INPUT_NAMES` (so changing one field's distribution
leaves the others' values alone), then the sensor-noise seed. A case's values therefore
depend only on (seed, index), not on the chunking or the backend.

The physical values of a case (:func:`physical_values`):

* real primary: m_p, k_p = m_p (2 pi f_p)^2, c_p; nominal primary = real primary;
* real excitation: amplitude, f = excitation_ratio f_p, constant (no sweep and no
  frequency profile, whatever the base scenario has);
* real absorber: m_a = mass_ratio m_p, k_a = m_a (2 pi absorber_tuning f)^2, c_a,
  k_g = ground_stiffness_ratio k_a, c_g;
* nominal absorber: each value times its factor; f^ = frequency factor x f;
* actuator: gain_scale, extra_delay.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from ..scenario import (
    CONTROLLER_NODE,
    PLANT_NODE,
    SUPERVISOR_NODE,
    Scenario,
    apply_overrides,
    scenario_from_document,
)
from .config import INPUT_NAMES, Distribution, StudyConfig

#: Samples of slack in dr_controller.max_delay beyond one nominal period.
DELAY_SLACK_SAMPLES = 2


class Timing(NamedTuple):
    """The schedule of one case [s]."""

    correction_start_time: float  #: the first correction event
    correction_interval: float  #: T_c
    duration: float  #: the run, padded to the study's duration bin


def distributions(config: StudyConfig) -> dict[str, Distribution]:
    """Return the distribution of every input, by its name in ``INPUT_NAMES``."""
    result = {}
    for name in INPUT_NAMES:
        section, field = name.split('.')
        result[name] = getattr(getattr(config, section), field)
    return result


def draw_case(config: StudyConfig, seed: int, index: int) -> tuple[dict[str, float], int]:
    """Draw the inputs of case ``index`` and its sensor-noise seed.

    Returns
    -------
    (inputs, noise_seed)
        ``inputs`` maps every name of :data:`~.config.INPUT_NAMES` to its value.
    """
    rng = np.random.default_rng([seed, index])
    variates = rng.random(len(INPUT_NAMES))
    noise_seed = int(rng.integers(0, 2**63 - 1))
    inputs = {name: float(dist.sample(float(u)))
              for (name, dist), u in zip(distributions(config).items(), variates, strict=True)}
    return inputs, noise_seed


def physical_values(inputs: Mapping[str, float]) -> dict[str, float]:
    """Return the scenario values of a case, by ``node.dotted.name`` (SI units)."""
    def get(name: str) -> float:
        return float(inputs[name])

    two_pi = 2.0 * math.pi
    m_p = get('plant.primary_mass')
    k_p = m_p * (two_pi * get('plant.primary_frequency_hz')) ** 2
    c_p = get('plant.primary_damping')
    f = get('plant.excitation_ratio') * get('plant.primary_frequency_hz')
    m_a = get('plant.mass_ratio') * m_p
    k_a = m_a * (two_pi * get('plant.absorber_tuning') * f) ** 2
    c_a = get('plant.absorber_damping')
    k_g = get('plant.ground_stiffness_ratio') * k_a
    c_g = get('plant.ground_damping')
    plant, nominal = f'{PLANT_NODE}.', f'{SUPERVISOR_NODE}.nominal.'
    return {
        f'{plant}primary.mass': m_p, f'{plant}primary.stiffness': k_p,
        f'{plant}primary.damping': c_p,
        f'{plant}absorber.mass': m_a, f'{plant}absorber.stiffness': k_a,
        f'{plant}absorber.damping': c_a, f'{plant}absorber.ground_stiffness': k_g,
        f'{plant}absorber.ground_damping': c_g,
        f'{plant}excitation.amplitude': get('plant.excitation_amplitude'),
        f'{plant}excitation.frequency_hz': f,
        f'{plant}excitation.sweep_rate_hz_per_s': 0.0,
        f'{plant}actuator.gain_scale': get('inaccuracy.gain_scale'),
        f'{plant}actuator.extra_delay': get('inaccuracy.extra_delay'),
        f'{nominal}absorber_mass': m_a * get('inaccuracy.absorber_mass'),
        f'{nominal}absorber_stiffness': k_a * get('inaccuracy.absorber_stiffness'),
        f'{nominal}absorber_damping': c_a * get('inaccuracy.absorber_damping'),
        f'{nominal}ground_stiffness': k_g * get('inaccuracy.ground_stiffness'),
        f'{nominal}ground_damping': c_g * get('inaccuracy.ground_damping'),
        f'{nominal}frequency_hz': f * get('inaccuracy.frequency'),
        f'{nominal}primary.mass': m_p, f'{nominal}primary.stiffness': k_p,
        f'{nominal}primary.damping': c_p,
    }


def _copy_tree(value: Any) -> Any:
    """Copy a parsed YAML tree (dicts, lists, scalars); deepcopy, several times faster."""
    if isinstance(value, dict):
        return {key: _copy_tree(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_copy_tree(item) for item in value]
    return value


def _set(document: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``node.a.b`` in a parameter document in place (as an override does)."""
    node, _, name = dotted.partition('.')
    section = document.setdefault(node, {}).setdefault('ros__parameters', {})
    *parents, leaf = name.split('.')
    for part in parents:
        section = section.setdefault(part, {})
    section[leaf] = value


def case_document(base_document: Mapping[str, Any], config: StudyConfig,
                  inputs: Mapping[str, float], noise_seed: int,
                  timing: Timing | None) -> dict[str, Any]:
    """Build the parameter document of one case, the study's overrides applied last.

    Without ``timing`` the schedule of the base scenario is kept (the document the
    case's pairs and labels are computed from); with it, the schedule rule's times,
    ``correction.max_steps`` and the duration are set.
    """
    document = _copy_tree(dict(base_document))
    values = physical_values(inputs)
    rate = float(inputs['plant.sample_rate_hz'])
    frequency = values[f'{SUPERVISOR_NODE}.nominal.frequency_hz']
    values.update({
        f'{PLANT_NODE}.sample_rate_hz': rate, f'{CONTROLLER_NODE}.sample_rate_hz': rate,
        f'{SUPERVISOR_NODE}.sample_rate_hz': rate,
        f'{PLANT_NODE}.sensor.noise_std': config.sensor_noise_std,
        f'{PLANT_NODE}.seed': noise_seed,
    })
    # Every tuned delay (8) is below one nominal period 1/f^ (dr_controller refuses a
    # larger one): the buffer holds a period and a few samples more.
    base = document.get(CONTROLLER_NODE, {}).get('ros__parameters', {}).get('max_delay', 0.0)
    values[f'{CONTROLLER_NODE}.max_delay'] = max(
        float(base), 1.0 / frequency + DELAY_SLACK_SAMPLES / rate)
    schedule = config.schedule
    values[f'{SUPERVISOR_NODE}.schedule.dr_on_time'] = schedule.dr_on_time
    if timing is not None:
        values.update({
            f'{SUPERVISOR_NODE}.schedule.correction_start_time': timing.correction_start_time,
            f'{SUPERVISOR_NODE}.correction.interval': timing.correction_interval,
            f'{SUPERVISOR_NODE}.correction.max_steps': schedule.steps,
            f'{PLANT_NODE}.duration': timing.duration,
        })
    else:  # a valid placeholder: the pairs and labels do not depend on the schedule
        values[f'{SUPERVISOR_NODE}.schedule.correction_start_time'] = (
            schedule.dr_on_time + schedule.settle_margin)
    for dotted, value in values.items():
        _set(document, dotted, value)
    # A constant frequency f: the knots of a base scenario's profile would not fit it.
    for leaf in ('times', 'frequencies_hz'):
        _set(document, f'{PLANT_NODE}.excitation.frequency_profile.{leaf}', [])
    return apply_overrides(document, config.overrides) if config.overrides else document


def case_scenario(base_document: Mapping[str, Any], config: StudyConfig,
                  inputs: Mapping[str, float], noise_seed: int, timing: Timing | None,
                  index: int) -> Scenario:
    """Build and validate the scenario of one case (see :func:`case_document`)."""
    document = case_document(base_document, config, inputs, noise_seed, timing)
    return scenario_from_document(document, f'study case {index}')
