"""A run too long for memory is refused before anything is allocated (issue 11, item 7)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from dr_adaptation.runner import RECORD_BYTES_PER_SAMPLE, check_record_fits, run_scenario
from dr_adaptation.scenario import ScenarioError, load_scenario

CONFIG = Path(__file__).resolve().parents[2] / 'config'
MEMORY = os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES')


def test_the_default_scenario_fits() -> None:
    check_record_fits(load_scenario(CONFIG / 'paper_sim.yaml'))


def test_a_run_longer_than_half_the_memory_is_an_error_naming_the_limit() -> None:
    fs = 1000.0
    longest = 0.5 * MEMORY / RECORD_BYTES_PER_SAMPLE / fs  # [s]
    too_long = load_scenario(CONFIG / 'paper_sim.yaml',
                             [f'plant_sim.duration={2 * longest:.6g}'])
    with pytest.raises(ScenarioError, match=r'plant_sim.duration must be at most (\d+) s') as err:
        check_record_fits(too_long)
    assert f'at most {longest:.0f} s' in str(err.value)
    with pytest.raises(ScenarioError, match='plant_sim.duration'):
        run_scenario(too_long)  # refused before the runner allocates anything
    check_record_fits(load_scenario(CONFIG / 'paper_sim.yaml',
                                    [f'plant_sim.duration={0.9 * longest:.6g}']))
