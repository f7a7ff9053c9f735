"""Scenario files: ROS 2 parameter files that configure all three nodes at once.

A scenario is a YAML file in the form ``<node>: {ros__parameters: {...}}`` with the
sections ``plant_sim``, ``dr_controller`` and ``adaptation_supervisor`` (a leading
``/``, ``/**/NODE`` and the ``/**`` wildcard section are understood, as by
``--params-file``; the node's own section overrides ``/**``). The
same file is passed to the nodes with ``--ros-args --params-file`` and to the offline
tools. It is validated once, here; every error names the dotted field and the range.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

from dr_common.parameters import (
    ParameterError,
    read_parameter_file,
    section_parameters,
    validate,
)
from dr_common.parameters import apply_overrides as parameter_overrides
from dr_controller.config import ControllerConfig
from dr_plant_sim.config import PlantSimConfig

from .config import SupervisorConfig

PLANT_NODE = 'plant_sim'
CONTROLLER_NODE = 'dr_controller'
SUPERVISOR_NODE = 'adaptation_supervisor'
NODES = (PLANT_NODE, CONTROLLER_NODE, SUPERVISOR_NODE)


class ScenarioError(ValueError):
    """A scenario file is unreadable or one of its values is out of range."""


class Scenario(NamedTuple):
    """The validated configuration of one experiment."""

    plant: PlantSimConfig
    controller: ControllerConfig
    supervisor: SupervisorConfig
    document: dict[str, Any]  #: the parameter file as parsed (with overrides applied)
    source: str  #: where it came from (a path or a description)


def node_parameters(document: Mapping[str, Any], node: str) -> dict[str, Any]:
    """Return the nested ``ros__parameters`` of ``node`` (``/**`` first, then its own)."""
    try:
        return section_parameters(document, node)
    except ParameterError as err:
        raise ScenarioError(str(err)) from None


def scenario_from_document(document: Mapping[str, Any], source: str = '<document>') -> Scenario:
    """Validate a parsed parameter file; raise :class:`ScenarioError` naming fields."""
    if not isinstance(document, Mapping):
        msg = f'{source}: a scenario must be a mapping of node names to ros__parameters'
        raise ScenarioError(msg)
    known = {*NODES, *(f'/{n}' for n in NODES), *(f'/**/{n}' for n in NODES), '/**'}
    unknown = sorted(set(document) - known)
    if unknown:
        msg = (f'{source}: unknown node section(s) {unknown}; expected {list(NODES)} '
               '(also as /NODE or /**/NODE, and /** for every node)')
        raise ScenarioError(msg)
    if not document:
        msg = (f'{source}: the scenario is empty: it needs at least one of the sections '
               f'{list(NODES)} (an empty file would run every default without a word)')
        raise ScenarioError(msg)
    try:
        plant = validate(PlantSimConfig, node_parameters(document, PLANT_NODE),
                         f'{PLANT_NODE}.')
        controller = validate(ControllerConfig, node_parameters(document, CONTROLLER_NODE),
                              f'{CONTROLLER_NODE}.')
        supervisor = validate(SupervisorConfig, node_parameters(document, SUPERVISOR_NODE),
                              f'{SUPERVISOR_NODE}.')
    except ParameterError as err:
        raise ScenarioError(f'{source}: {err}') from None
    rates = {PLANT_NODE: plant.sample_rate_hz, CONTROLLER_NODE: controller.sample_rate_hz,
             SUPERVISOR_NODE: supervisor.sample_rate_hz}
    if len(set(rates.values())) != 1:
        msg = f'{source}: sample_rate_hz must be the same in every section (got {rates})'
        raise ScenarioError(msg)
    if (plant.mode == 'lockstep' and controller.lockstep
            and not controller.supervisor_timeout < plant.lockstep.command_timeout):
        msg = (f'{source}: {CONTROLLER_NODE}.supervisor_timeout must be below '
               f'{PLANT_NODE}.lockstep.command_timeout = {plant.lockstep.command_timeout} s, '
               'or the plant gives up before the controller goes on without the supervisor '
               f'(got {controller.supervisor_timeout})')
        raise ScenarioError(msg)
    period = 1.0 / plant.sample_rate_hz
    frequency = supervisor.nominal.frequency_hz
    # The smallest positive delay of (8) is below one period 1/f^.
    longest = 1.0 / frequency if frequency > 0 else 0.0
    if frequency > 0 and not controller.max_delay >= longest + period:
        msg = (f'{source}: {CONTROLLER_NODE}.max_delay must be at least one nominal period '
               f'plus a sample ({longest + period:.4g} s) to hold every tuned delay '
               f'(got {controller.max_delay})')
        raise ScenarioError(msg)
    return Scenario(plant, controller, supervisor, copy.deepcopy(dict(document)), source)


def load_scenario(path: str | Path, overrides: Iterable[str] = ()) -> Scenario:
    """Read and validate a scenario file, with ``node.dotted.name=value`` overrides."""
    try:
        document = apply_overrides(read_parameter_file(path), overrides)
    except ParameterError as err:
        raise ScenarioError(str(err)) from None
    return scenario_from_document(document, str(path))


def apply_overrides(document: Mapping[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Return a copy of ``document`` with ``node.dotted.name=value`` items set.

    The value is parsed as YAML (``1e-6``, ``true``, ``[1, 2]``, ``recursive``).
    """
    try:
        return parameter_overrides(document, overrides, NODES)
    except ParameterError as err:
        raise ScenarioError(str(err)) from None
