"""Parameter plumbing shared by the nodes and the offline tools (no ROS imports).

A ROS parameter file nests names (``primary: {mass: 2.0}``) that rclpy flattens to
dotted names (``primary.mass``). The configuration models are nested pydantic models,
so the edges convert between the two forms here and turn a validation failure into one
message that names each dotted field, what is allowed, and what was given.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

ModelT = TypeVar('ModelT', bound=BaseModel)


class ParameterError(ValueError):
    """A parameter value is outside its allowed range (the message names the field)."""


def flatten(nested: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Turn ``{'a': {'b': 1}}`` into ``{'a.b': 1}`` (lists and scalars are leaves)."""
    flat: dict[str, Any] = {}
    for key, value in nested.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(flatten(value, f'{name}.'))
        else:
            flat[name] = value
    return flat


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Turn ``{'a.b': 1}`` into ``{'a': {'b': 1}}``."""
    nested: dict[str, Any] = {}
    for name, value in flat.items():
        *parents, leaf = name.split('.')
        node = nested
        for part in parents:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                msg = f'{name}: {".".join(parents)} is both a value and a namespace'
                raise ParameterError(msg)
            node = child
        node[leaf] = value
    return nested


def describe_validation_error(err: ValidationError, prefix: str = '') -> str:
    """One line per failed field: ``prefix.dotted.name: what is allowed (got value)``."""
    lines = []
    for item in err.errors():
        name = '.'.join(str(part) for part in item['loc'])
        where = f'{prefix}{name}' if name else prefix.rstrip('.') or '(top level)'
        message = item['msg']
        if item['type'] == 'extra_forbidden':
            message = 'unknown parameter'
        given = item.get('input')
        lines.append(f'{where}: {message} (got {given!r})')
    return '; '.join(lines)


def validate(model: type[ModelT], values: Mapping[str, Any], prefix: str = '') -> ModelT:
    """Build ``model`` from nested ``values``; raise :class:`ParameterError` naming fields.

    Parameters
    ----------
    model : type of pydantic.BaseModel
        The configuration model.
    values : mapping
        Nested values (use :func:`unflatten` first for dotted names).
    prefix : str
        Prepended to every field name in the message, e.g. ``'plant_sim.'``.
    """
    try:
        return model.model_validate(dict(values))
    except ValidationError as err:
        raise ParameterError(describe_validation_error(err, prefix)) from None


#: Parameters every rclpy node has; allowed in a parameter file, not part of the models.
ROS_STANDARD_PARAMETERS = ('use_sim_time', 'start_type_description_service')


def read_yaml_file(path: str | Path, what: str) -> Any:
    """Parse a YAML file; :class:`ParameterError` naming ``what`` if it cannot be read."""
    import yaml

    path = Path(path)
    try:
        return yaml.safe_load(path.read_text(encoding='utf-8'))
    except OSError as err:
        msg = f'{path}: cannot read the {what} ({err.strerror})'
        raise ParameterError(msg) from err
    except yaml.YAMLError as err:
        msg = f'{path}: not valid YAML ({err})'
        raise ParameterError(msg) from err


def read_parameter_file(path: str | Path) -> dict[str, Any]:
    """Parse a ROS 2 parameter file (YAML); :class:`ParameterError` if it cannot be read."""
    document = read_yaml_file(path, 'parameter file')
    if document is None:
        return {}
    if not isinstance(document, dict):
        msg = f'{path}: a parameter file must be a mapping of node names to ros__parameters'
        raise ParameterError(msg)
    return document


def section_parameters(document: Mapping[str, Any], node: str) -> dict[str, Any]:
    """The nested ``ros__parameters`` of ``node`` (``/**`` first, then the node's own).

    A leading ``/``, the ``/**`` wildcard section and ``/**/NODE`` (the node in any
    namespace) are understood, as by ``--params-file``; the more specific section
    wins (``/**``, then ``/**/NODE``, then ``NODE``); the standard parameters every node
    has are left out.
    """
    merged: dict[str, Any] = {}
    for key in ('/**', f'/**/{node}', node, f'/{node}'):
        section = document.get(key)
        if section is None:
            continue
        if not isinstance(section, Mapping) or not isinstance(
                section.get('ros__parameters', {}), Mapping):
            msg = f'{key}: expected a mapping with a ros__parameters mapping'
            raise ParameterError(msg)
        merged.update(flatten(section.get('ros__parameters', {})))
    for name in ROS_STANDARD_PARAMETERS:
        merged.pop(name, None)
    return unflatten(merged)


def apply_overrides(document: Mapping[str, Any], overrides: Iterable[str],
                    nodes: Iterable[str]) -> dict[str, Any]:
    """A copy of ``document`` with ``NODE.dotted.name=value`` items set.

    The value is parsed as YAML (``1e-6``, ``true``, ``[1, 2]``, ``recursive``); NODE
    must be one of ``nodes``.
    """
    import yaml

    known = list(nodes)
    result = copy.deepcopy(dict(document))
    for item in overrides:
        name, sep, text = item.partition('=')
        node, dot, dotted = name.strip().partition('.')
        if not sep or not dot or node not in known or not dotted:
            msg = f'override {item!r}: expected NODE.name=value with NODE one of {known}'
            raise ParameterError(msg)
        section = result.setdefault(node, {}).setdefault('ros__parameters', {})
        flat = flatten(section)
        flat[dotted] = yaml.safe_load(text)
        result[node]['ros__parameters'] = unflatten(flat)
    return result
