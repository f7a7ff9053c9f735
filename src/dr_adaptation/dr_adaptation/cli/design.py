"""``dr-design SCENARIO.yaml``: the nominal and desired pairs, rightmost roots, T_s, T_c."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from typing import Any

from ..scenario import Scenario, ScenarioError, load_scenario
from .common import fail, json_safe


def design(scenario: Scenario, count: int = 6) -> dict[str, Any]:
    """Compute the design figures of a scenario as a dictionary (see :func:`main`)."""
    from ..spectrum import (
        correction_interval,
        coupled_spectrum,
        dr_subsystem_spectrum,
        settling_time,
    )
    from ..summary import desired_pair, effective_pair, nominal_pair

    plant, supervisor = scenario.plant, scenario.supervisor
    frequency = supervisor.nominal.frequency_hz or plant.excitation.frequency_hz
    fraction = supervisor.thresholds.settle_fraction
    cycles = supervisor.correction.cycles_per_window
    result: dict[str, Any] = {'frequency_hz': {'real': plant.excitation.frequency_hz,
                                               'nominal': supervisor.nominal.frequency_hz}}
    pairs = {'desired': desired_pair(plant), 'nominal': nominal_pair(supervisor, frequency)}
    pairs['nominal_realised'] = effective_pair(plant, *pairs['nominal'])
    absorber = plant.absorber
    for name, (gain, delay) in pairs.items():
        coupled = coupled_spectrum(plant.primary, absorber, gain, delay, count)
        subsystem = dr_subsystem_spectrum(absorber.mass, absorber.total_stiffness,
                                          absorber.total_damping, gain, delay, count)
        settle = settling_time(coupled.spectral_abscissa, fraction)
        result[name] = {
            'gain': gain, 'delay': delay,
            'coupled_roots': [[complex(r).real, complex(r).imag] for r in coupled.roots],
            'coupled_residuals': [float(r) for r in coupled.residuals],
            'subsystem_roots': [[complex(r).real, complex(r).imag] for r in subsystem.roots],
            'spectral_abscissa': coupled.spectral_abscissa,
            'settling_time': settle,
            'correction_interval': correction_interval(settle, cycles, frequency),
        }
    result['warnings'] = interval_warnings(scenario, result['nominal_realised'])
    return result


def interval_warnings(scenario: Scenario, realised: dict[str, Any]) -> list[str]:
    """Warnings when ``correction.interval`` is shorter than T_c (29) of the realised pair.

    ``realised`` is the design entry of the nominal pair as the actuator realises it on
    the real plant (the scenario's ``plant_sim`` section).
    """
    correction = scenario.supervisor.correction
    needed = realised['correction_interval']
    if correction.interval == 0 or correction.interval >= needed:
        return []
    return [f'correction.interval {correction.interval:g} s is shorter than T_c (29) = '
            f'{needed:.4g} s of the nominal pair as the actuator realises it on the real '
            f'plant (sigma = {realised["spectral_abscissa"]:.4g} 1/s): steps would be '
            'computed from transients']


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``dr-design``."""
    parser = argparse.ArgumentParser(prog='dr-design', description=__doc__.splitlines()[0])
    parser.add_argument('scenario', help='scenario file (ROS 2 parameter file)')
    parser.add_argument('--json', action='store_true', help='machine-readable output')
    parser.add_argument('--roots', type=int, default=6, help='roots to list (default 6)')
    args = parser.parse_args(argv)
    if not 1 <= args.roots <= 100:
        fail(f'--roots must be between 1 and 100 (got {args.roots})')
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as err:
        fail(str(err))
    result = design(scenario, args.roots)
    if args.json:
        print(json.dumps(json_safe(result), indent=2, allow_nan=False))
        return 0
    labels = {'desired': 'desired pair (real values)',
              'nominal': 'nominal pair (nominal values)',
              'nominal_realised': 'nominal pair as the actuator realises it'}
    for name, label in labels.items():
        item = result[name]
        print(f'{label}: g = {item["gain"]:.5g} N/m, tau = {item["delay"] * 1e3:.5g} ms')
        roots = ', '.join(f'{re:.4g}{im:+.4g}j' for re, im in item['coupled_roots'] if im >= 0)
        print(f'  rightmost roots of (5) on the real plant: {roots}')
        print(f'  sigma = {item["spectral_abscissa"]:.4g} 1/s, T_s = '
              f'{item["settling_time"]:.4g} s, T_c = {item["correction_interval"]:.4g} s')
    for warning in result['warnings']:
        print(f'warning: {warning}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
