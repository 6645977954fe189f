"""Reading a typed YAML config with errors that name the line or the field.

Drake's ``yaml_load_typed`` reads the schema, but a syntax error, binary data, a
duplicate key or a value of the wrong type comes out of it as a bare parser message
(``invalid literal for int() with base 10: 'abc'``) or an AttributeError. :func:`read_tree`
parses first (PyYAML, which pydrake uses), and :func:`check_types` walks the tree against
the dataclass schema, so that the message says where the problem is.
"""

from __future__ import annotations

import dataclasses
import types
import typing

import yaml

__all__ = ["check_types", "read_tree"]


class _Tagged:
    """A tagged node (``!LossOfEfficiency {...}``): its tag and its value."""

    def __init__(self, tag: str, value):
        self.tag, self.value = tag, value


class _Loader(yaml.SafeLoader):
    """SafeLoader that keeps tags (as :class:`_Tagged`) and refuses duplicate keys."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if key in seen:
                line = key_node.start_mark.line + 1
                raise ValueError(f"line {line}: {key!r} is given twice")
            seen.add(key)
        return super().construct_mapping(node, deep=True)


def _tagged(loader, suffix, node):
    if isinstance(node, yaml.MappingNode):
        value = loader.construct_mapping(node, deep=True)
    elif isinstance(node, yaml.SequenceNode):
        value = loader.construct_sequence(node, deep=True)
    else:
        value = loader.construct_scalar(node)
    return _Tagged(suffix, value)


_Loader.add_multi_constructor("!", _tagged)


def read_tree(text: str):
    """The YAML ``text`` as plain data; ValueError saying where it is not YAML."""
    if not isinstance(text, str):
        raise ValueError(f"expected YAML text, got {type(text).__name__}")
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "somewhere"
        problem = " ".join(str(e.problem or e.context or e).split())
        raise ValueError(f"not valid YAML at {where}: {problem}") from None
    except yaml.YAMLError as e:  # ReaderError: binary data, control characters
        position = getattr(e, "position", None)
        where = f" at position {position}" if position is not None else ""
        reason = getattr(e, "reason", None) or " ".join(str(e).split())
        raise ValueError(f"not YAML text ({reason}{where}); is it a YAML file?") from None


def _fields(schema) -> dict | None:
    """{name: type} of a dataclass or a pydrake struct (``__fields__``), else None."""
    if dataclasses.is_dataclass(schema):
        try:
            hints = typing.get_type_hints(schema)
        except (NameError, TypeError):  # annotations this walker cannot resolve
            return None
        return {f.name: hints.get(f.name, typing.Any) for f in dataclasses.fields(schema)}
    bound = getattr(schema, "__fields__", None)
    if isinstance(bound, tuple) and all(hasattr(f, "name") for f in bound):
        return {f.name: f.type for f in bound}
    return None


def _describe(value) -> str:
    if isinstance(value, _Tagged):
        return f"!{value.tag}"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return repr(value)


def check_types(schema, tree, where: str = "") -> None:
    """ValueError naming the first field of ``tree`` whose value does not fit ``schema``
    (a dataclass), e.g. ``base.sensing.rate must be a number, got 'abc'``."""
    _check(schema, tree, where)


def _parses(kind, value) -> bool:
    """A string Drake's loader reads as a number (YAML 1.1 reads ``1.0e6`` as text)."""
    if not isinstance(value, str):
        return False
    try:
        kind(value)
    except ValueError:
        return False
    return True


def _name(where: str, key) -> str:
    return f"{where}.{key}" if where else str(key)


def _check(kind, value, where: str) -> None:
    origin = typing.get_origin(kind)
    args = typing.get_args(kind)
    label = where or "the config"
    if kind is typing.Any:
        return
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return
        options = [a for a in args if a is not type(None)]
        if isinstance(value, _Tagged):
            for option in options:
                if getattr(option, "__name__", None) == value.tag:
                    _check(option, value.value, where)
                    return
            names = sorted(getattr(o, "__name__", str(o)) for o in options)
            raise ValueError(f"{label}: unknown tag !{value.tag}; expected one of {names}")
        if len(options) == 1:
            _check(options[0], value, where)
            return
        for option in options:
            try:
                _check(option, value, where)
                return
            except ValueError:
                continue
        raise ValueError(f"{label} has the wrong type: got {_describe(value)}")
    if isinstance(value, _Tagged):
        value = value.value
    if origin is list:
        if not isinstance(value, list):
            raise ValueError(f"{label} must be a list, got {_describe(value)}")
        for i, item in enumerate(value):
            _check(args[0] if args else typing.Any, item, f"{label}[{i}]")
        return
    if origin is dict:
        if not isinstance(value, dict):
            raise ValueError(f"{label} must be a mapping, got {_describe(value)}")
        for key, item in value.items():
            if not isinstance(key, str):
                raise ValueError(f"{label}: its keys must be names, got {key!r}")
            _check(args[1] if args else typing.Any, item, f"{label}[{key!r}]")
        return
    if kind is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{label} must be true or false, got {_describe(value)}")
        return
    if kind is int:
        if isinstance(value, bool) or not (isinstance(value, int) or _parses(int, value)):
            raise ValueError(f"{label} must be an integer, got {_describe(value)}")
        return
    if kind is float:
        if isinstance(value, bool) or not (isinstance(value, int | float) or _parses(float, value)):
            raise ValueError(f"{label} must be a number, got {_describe(value)}")
        return
    if kind is str:
        if not isinstance(value, str):
            raise ValueError(f"{label} must be text, got {_describe(value)}")
        return
    fields = _fields(kind)
    if fields is None:
        return  # a type this walker does not know: Drake's loader checks it
    if not isinstance(value, dict):
        raise ValueError(f"{label} must be a mapping of fields, got {_describe(value)}")
    unknown = sorted(set(value) - set(fields))
    if unknown:
        raise ValueError(
            f"{label}: unknown field(s) {unknown}; expected some of {sorted(fields)}"
            if where
            else f"unknown field(s) {unknown}; expected some of {sorted(fields)}"
        )
    for key, item in value.items():
        _check(fields[key], item, _name(where, key))
