"""Parameter plumbing shared by the nodes and the offline tools (no ROS imports).

A ROS parameter file nests names (``primary: {mass: 2.0}``) that rclpy flattens to
dotted names (``primary.mass``). The configuration models are nested pydantic models,
so the edges convert between the two forms here and turn a validation failure into one
message that names each dotted field, what is allowed, and what was given.
"""

from __future__ import annotations

from collections.abc import Mapping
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
