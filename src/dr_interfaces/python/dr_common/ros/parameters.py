"""ROS parameters from the configuration models: declare, read, validate updates.

The pydantic models of the core (:mod:`dr_plant_sim.config`, :mod:`dr_controller.config`,
:mod:`dr_adaptation.config`) are the single source of names, defaults and ranges; this
module declares them on a node with descriptors (ranges where a field has bounds,
read-only where the node cannot change a value while running) and turns the node's
values back into a validated model. Used by every node of the project.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable
from typing import Any, TypeVar, cast

import annotated_types
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from dr_common.parameters import (
    ParameterError,
    flatten,
    leaf_descriptions,
    range_text,
    unflatten,
    validate,
)
from dr_common.parameters import leaves as _leaves

ModelT = TypeVar('ModelT', bound=BaseModel)

_TYPES: dict[type, int] = {
    bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
    list: ParameterType.PARAMETER_DOUBLE_ARRAY}
_TYPE_WORDS = {ParameterType.PARAMETER_BOOL: 'a bool (true/false)',
               ParameterType.PARAMETER_INTEGER: 'an integer',
               ParameterType.PARAMETER_DOUBLE: 'a float (write 2.0, not 2)',
               ParameterType.PARAMETER_STRING: 'a string',
               ParameterType.PARAMETER_DOUBLE_ARRAY: 'a list of floats',
               ParameterType.PARAMETER_STRING_ARRAY: 'a list of strings'}


def _kind(default: Any) -> int:
    """Return the ROS parameter type of a field from its default (a list of str: strings)."""
    if isinstance(default, list) and default and isinstance(default[0], str):
        return cast(int, ParameterType.PARAMETER_STRING_ARRAY)
    return _TYPES[type(default)]


def _bounds(info: FieldInfo) -> tuple[float, float]:
    low, high = -math.inf, math.inf
    for item in info.metadata:
        if isinstance(item, (annotated_types.Gt, annotated_types.Ge)):
            low = float(getattr(item, 'gt', getattr(item, 'ge', low)))
        if isinstance(item, (annotated_types.Lt, annotated_types.Le)):
            high = float(getattr(item, 'lt', getattr(item, 'le', high)))
    return low, high


def _descriptor(name: str, info: FieldInfo, kind: int, read_only: bool,
                description: str = '') -> ParameterDescriptor:
    descriptor = ParameterDescriptor(name=name, type=kind, read_only=read_only)
    low, high = _bounds(info)
    annotation = info.annotation
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        choices = ', '.join(str(member.value) for member in annotation)
        descriptor.description = f'one of: {choices}'
    elif kind == ParameterType.PARAMETER_DOUBLE and (math.isfinite(low) or math.isfinite(high)):
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=low if math.isfinite(low) else -1.0e300,
            to_value=high if math.isfinite(high) else 1.0e300, step=0.0)]
        descriptor.description = f'allowed: {range_text(info)}'
    elif kind == ParameterType.PARAMETER_INTEGER and (math.isfinite(low) or math.isfinite(high)):
        descriptor.integer_range = [IntegerRange(
            from_value=int(low) if math.isfinite(low) else -(2**63),
            to_value=int(high) if math.isfinite(high) else 2**63 - 1, step=1)]
        descriptor.description = f'allowed: {range_text(info)}'
    if description:
        descriptor.description = f'{description}; {descriptor.description}'.rstrip('; ')
    return descriptor


def _coerce_override(node: Node, name: str, kind: int, info: FieldInfo) -> None:
    """Make an override from a parameter file fit the field as the offline tools do.

    The tools read a scenario with PyYAML and validate it with the models, which take
    ``2`` for a float and (``Strategy``) ``false`` for ``off``; rcl's parser types the
    same values as an integer and a bool, which rclpy would refuse for a double or a
    string parameter. So the node and the tools accept the same files: an integer
    becomes a float where a float goes (lists too), and a bool becomes the word YAML
    1.1 read it from (``off``/``on``) where a string goes and that word is allowed.
    """
    overrides = node._parameter_overrides  # noqa: SLF001 -- rclpy keeps them here
    given = overrides.get(name)
    if given is None:
        return
    value = given.value
    if kind == ParameterType.PARAMETER_DOUBLE and given.type_ == Parameter.Type.INTEGER:
        overrides[name] = Parameter(name, value=float(value))
    elif (kind == ParameterType.PARAMETER_DOUBLE_ARRAY
          and given.type_ == Parameter.Type.INTEGER_ARRAY):
        overrides[name] = Parameter(name, value=[float(v) for v in value])
    elif kind == ParameterType.PARAMETER_STRING and given.type_ == Parameter.Type.BOOL:
        annotation = info.annotation
        allowed = ({str(member.value) for member in annotation}
                   if isinstance(annotation, type) and issubclass(annotation, enum.Enum)
                   else set())
        word = 'on' if value else 'off'
        if word in allowed:
            overrides[name] = Parameter(name, value=word)


def unknown_overrides(nodes: Iterable[Node]) -> dict[str, list[str]]:
    """Find the overrides (``--params-file``, ``-p``) no node of ``nodes`` declared, by node.

    In a process of several nodes a ``-p`` applies to all of them, so a name counts
    as known when any node of the process declared it.
    """
    nodes = list(nodes)
    declared: set[str] = set()
    for node in nodes:
        declared.update(node._parameters)  # noqa: SLF001
    unknown: dict[str, list[str]] = {}
    for node in nodes:
        names = sorted(set(node._parameter_overrides) - declared)  # noqa: SLF001
        if names:
            unknown[node.get_name()] = names
    return unknown


def model_defaults(model: type[BaseModel]) -> dict[str, Any]:
    """Dotted parameter names of ``model`` and their defaults (JSON types)."""
    return flatten(model().model_dump(mode='json'))


def declare_model(node: Node, model: type[ModelT], *, read_only: Iterable[str] = (),
                  prefix: str = '') -> ModelT:
    """Declare every field of ``model`` on ``node`` and return the validated values.

    Values come from the node's overrides (``--params-file``, ``-p``), else the model's
    defaults. An empty list in a parameter file arrives unset and means ``[]``.

    Raises
    ------
    ParameterError
        A value of the wrong type or out of range; the message names the parameter.
    """
    frozen = set(read_only)
    defaults = model_defaults(model)
    descriptions = leaf_descriptions(model)
    for name, info in _leaves(model):
        default = defaults[name]
        kind = _kind(default)
        _coerce_override(node, prefix + name, kind, info)
        descriptor = _descriptor(name, info, kind, name in frozen, descriptions[name])
        try:
            if kind in (ParameterType.PARAMETER_DOUBLE_ARRAY,
                        ParameterType.PARAMETER_STRING_ARRAY):
                descriptor.dynamic_typing = True  # an empty YAML list arrives unset
                node.declare_parameter(prefix + name, default or None, descriptor)
            else:
                node.declare_parameter(prefix + name, default, descriptor)
        except InvalidParameterTypeException as err:
            msg = f'{node.get_name()}.{prefix}{name}: expected {_TYPE_WORDS[kind]} ({err})'
            raise ParameterError(msg) from None
        except InvalidParameterValueException:
            # rclpy checks an override against the descriptor's range itself; name the
            # field and its range as the model's own validation does.
            low, high = _bounds(info)
            value = node._parameter_overrides.get(prefix + name)  # noqa: SLF001
            shown = value.value if value is not None else '?'
            msg = (f'{node.get_name()}.{prefix}{name}: {shown!r} is outside the allowed '
                   f'range {low:g} to {high:g}')
            raise ParameterError(msg) from None
    return read_model(node, model, prefix=prefix)


def node_values(node: Node, model: type[BaseModel], prefix: str = '') -> dict[str, Any]:
    """Read the node's current values of ``model``'s parameters, by dotted name."""
    values: dict[str, Any] = {}
    defaults = model_defaults(model)
    for name, _ in _leaves(model):
        value = node.get_parameter(prefix + name).value
        if _kind(defaults[name]) == ParameterType.PARAMETER_STRING_ARRAY:
            value = [] if value is None else [str(v) for v in value]
        elif isinstance(defaults[name], list):
            value = [] if value is None else [float(v) for v in value]
        values[name] = value
    return values


def read_model(node: Node, model: type[ModelT], prefix: str = '') -> ModelT:
    """Validate the node's current values into ``model`` (errors name the parameter)."""
    return validate(model, unflatten(node_values(node, model, prefix)),
                    f'{node.get_name()}.{prefix}')


def check_update(node: Node, model: type[ModelT], parameters: Iterable[Parameter],
                 prefix: str = '') -> tuple[SetParametersResult, ModelT | None]:
    """Validate a set of parameter changes as a whole, without applying them.

    Returns the result for an on-set callback and, if successful, the model the node
    will have once the changes are applied.
    """
    values = node_values(node, model, prefix)
    names = {name for name, _ in _leaves(model)}
    for parameter in parameters:
        name = parameter.name[len(prefix):] if parameter.name.startswith(prefix) else None
        if name in names:
            values[name] = parameter.value
    try:
        updated = validate(model, unflatten(values), f'{node.get_name()}.{prefix}')
    except ParameterError as err:
        return SetParametersResult(successful=False, reason=str(err)), None
    return SetParametersResult(successful=True), updated
