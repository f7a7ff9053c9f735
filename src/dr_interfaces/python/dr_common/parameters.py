"""Parameter plumbing shared by the nodes and the offline tools (no ROS imports).

A ROS parameter file nests names (``primary: {mass: 2.0}``) that rclpy flattens to
dotted names (``primary.mass``). The configuration models are nested pydantic models,
so the edges convert between the two forms here and turn a validation failure into one
message that names each dotted field, what is allowed, and what was given.
"""

from __future__ import annotations

import copy
import enum
import functools
import inspect
import re
import sys
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, ValidationError
from pydantic.fields import FieldInfo

ModelT = TypeVar('ModelT', bound=BaseModel)


class Frozen(BaseModel):
    """Base of all configuration models: immutable, no unknown fields.

    Here, not beside the plant's models (:mod:`dr_plant_sim.config` re-exports it), so
    that a node with a model of its own (the recorder) does not build the plant's.
    """

    model_config = ConfigDict(frozen=True, extra='forbid')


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


@functools.cache
def field_comments(model: type[BaseModel]) -> dict[str, str]:
    """Return the ``#:`` comment of each field of ``model``, by field name (its description).

    A field is documented, as Sphinx reads it, by ``#:`` lines right above it or a
    ``#:`` comment at the end of its line; a ``Field(description=...)`` wins. The text
    is what ``ros2 param describe`` shows and what ``docs/parameters.md`` lists.
    """
    comments: dict[str, str] = {}
    for klass in reversed(model.__mro__):
        if not (isinstance(klass, type) and issubclass(klass, BaseModel)) or klass is BaseModel:
            continue
        lines = class_source_lines(klass)
        if lines is None:
            continue
        pending: list[str] = []
        for line in lines[1:]:
            stripped = line.strip()
            if stripped.startswith('#:'):
                pending.append(stripped[2:].strip())
                continue
            match = _FIELD_LINE.match(line)
            if match and match.group(1) in klass.model_fields:
                inline = line.split('#:', 1)[1].strip() if '#:' in line else ''
                text = ' '.join([*pending, inline]).strip()
                if text:
                    comments[match.group(1)] = text
            if stripped:
                pending = []
    for name, info in model.model_fields.items():
        if info.description:
            comments[name] = info.description
    return comments


_FIELD_LINE = re.compile(r'^    (\w+)\s*:')


@functools.cache
def _file_lines(filename: str) -> list[str]:
    with open(filename, encoding='utf-8') as handle:  # noqa: PTH123 -- as linecache reads
        return handle.read().splitlines(keepends=True)


def class_source_lines(klass: type) -> list[str] | None:
    """Return the source lines of a class, as ``inspect.getsource(klass).splitlines()``.

    Found as a top-level ``class Name`` line of its module's file, the block read from
    there as :mod:`inspect` reads it (:func:`inspect.getblock`); other classes (nested,
    defined twice, no file) go to :func:`inspect.getsource` itself, which parses the
    whole module for each class: that was ~60 ms of each node's start-up. None if the
    source cannot be had.
    """
    module = sys.modules.get(klass.__module__)
    filename = getattr(module, '__file__', None)
    if filename and klass.__qualname__ == klass.__name__ and filename.endswith('.py'):
        try:
            lines = _file_lines(filename)
        except (OSError, UnicodeDecodeError):
            lines = []
        header = re.compile(rf'class {re.escape(klass.__name__)}\b')
        starts = [number for number, line in enumerate(lines) if header.match(line)]
        decorated = bool(starts) and starts[0] > 0 and lines[starts[0] - 1].startswith('@')
        if len(starts) == 1 and not decorated:  # (inspect starts at a decorator)
            block = inspect.getblock(lines[starts[0]:])
            return ''.join(block).splitlines()
    try:
        return inspect.getsource(klass).splitlines()
    except (OSError, TypeError):
        return None


def _walk(model: type[BaseModel],
          prefix: str = '') -> Iterator[tuple[str, type[BaseModel], str, FieldInfo]]:
    """Yield every leaf field of a nested model: (dotted name, its model, name, info)."""
    for name, info in model.model_fields.items():
        annotation = info.annotation
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            yield from _walk(annotation, f'{prefix}{name}.')
        else:
            yield f'{prefix}{name}', model, name, info


def leaves(model: type[BaseModel], prefix: str = '') -> Iterator[tuple[str, FieldInfo]]:
    """Yield every leaf field of a nested model: (dotted name, field info)."""
    for dotted, _, _, info in _walk(model, prefix):
        yield dotted, info


def leaf_descriptions(model: type[BaseModel], prefix: str = '') -> dict[str, str]:
    """Map each dotted parameter name to its ``#:`` comment (:func:`field_comments`)."""
    return {dotted: field_comments(owner).get(name, '')
            for dotted, owner, name, _ in _walk(model, prefix)}


def range_text(info: FieldInfo) -> str:
    """Describe a field's allowed range as the model checks it, e.g. ``> 0 and <= 60``."""
    annotation = info.annotation
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        return ' / '.join(str(member.value) for member in annotation)
    words = []
    for item in info.metadata:
        for attribute, sign in (('gt', '>'), ('ge', '>='), ('lt', '<'), ('le', '<=')):
            bound = getattr(item, attribute, None)
            if bound is not None:
                words.append(f'{sign} {bound:g}')
    return ' and '.join(words) or 'any'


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
    """Return the nested ``ros__parameters`` of ``node`` (``/**`` first, then its own).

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
    """Return a copy of ``document`` with ``NODE.dotted.name=value`` items set.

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
