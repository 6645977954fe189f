"""Reading YAML configs: strict text checks before Drake's typed loader (pure Python).

Drake's ``yaml_load_typed`` fills every field the YAML leaves out with its default and
takes the last of a key given twice. A config a user wrote must not run on a guess:
:func:`loads_typed` first parses the text with PyYAML, refusing duplicate keys and tagged
faults that lack a field their kind needs (``required``, e.g. a ``!LossOfEfficiency``
without ``fraction``), then loads it typed and validates it. Every error is one
ValueError that names the config and, where known, the line.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["loads_typed", "read_text"]


def read_text(path, what: str) -> str:
    """The text of ``path``; ValueError naming ``what`` and the file if it cannot be read
    (missing, a folder, not UTF-8 text)."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"the {what} {str(path)!r} is not UTF-8 text (binary data?)") from None
    except OSError as e:
        raise ValueError(f"cannot read the {what} {str(path)!r}: {e.strerror or e}") from None


def _strict_loader():
    import yaml

    class Loader(yaml.SafeLoader):
        """PyYAML's safe loader that refuses a key given twice and keeps tags."""

    def mapping(loader, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = loader.construct_object(key_node, deep=deep)
            if key in seen:
                raise ValueError(
                    f"line {key_node.start_mark.line + 1}: key {key!r} given twice (first "
                    f"on line {seen[key]}); give each key once"
                )
            seen[key] = key_node.start_mark.line + 1
        return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)

    def tagged(loader, suffix, node):
        if isinstance(node, yaml.MappingNode):
            value = dict(mapping(loader, node, deep=True))
        elif isinstance(node, yaml.SequenceNode):
            value = {"_items": loader.construct_sequence(node, deep=True)}
        else:
            value = {"_value": loader.construct_scalar(node)}
        value["_tag"] = suffix
        value["_line"] = node.start_mark.line + 1
        return value

    Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, mapping)
    Loader.add_multi_constructor("!", tagged)
    return Loader


def _check_faults(tree, what: str) -> None:
    """Every tagged fault names the fields its kind requires (no silent defaults)."""
    from drake_fdi.faults import FAULT_KINDS

    classes = {cls.__name__: cls for cls in FAULT_KINDS.values()}
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            cls = classes.get(node.get("_tag"))
            if cls is not None:
                missing = [f for f in cls.required if f not in node]
                if missing:
                    raise ValueError(
                        f"{what}: line {node['_line']}: !{cls.__name__} needs "
                        f"{', '.join(missing)} (a fault is not run on a default size, onset "
                        "or actuator)"
                    )
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)


def loads_typed(schema, text: str, what: str, *, prepare=None):
    """``schema`` (a dataclass with ``validate()``) from YAML ``text``: strict checks,
    Drake's ``yaml_load_typed``, ``prepare(value)`` (e.g. resolving relative paths), then
    ``validate()``; ValueError prefixed with ``what``."""
    import yaml
    from pydrake.common.yaml import yaml_load_typed

    if not isinstance(text, str):
        raise ValueError(f"{what}: expected YAML text, got {type(text).__name__}")
    if "\x00" in text:
        raise ValueError(f"{what}: not a YAML text (a NUL byte: binary data?)")
    try:
        tree = yaml.load(text, Loader=_strict_loader())  # noqa: S506 - a SafeLoader
    except yaml.YAMLError as e:
        where = getattr(e, "problem_mark", None)
        line = f"line {where.line + 1}: " if where is not None else ""
        problem = getattr(e, "problem", None) or str(e)
        raise ValueError(
            f"{what}: {line}not valid YAML ({' '.join(str(problem).split())})"
        ) from None
    except ValueError as e:
        raise ValueError(f"{what}: {e}") from None
    if tree is None:
        raise ValueError(f"{what}: the YAML is empty")
    if not isinstance(tree, dict):
        raise ValueError(f"{what}: expected a mapping of fields, got {type(tree).__name__}")
    _check_faults(tree, what)
    try:
        value = yaml_load_typed(schema=schema, data=text)
    except (RuntimeError, ValueError, TypeError, KeyError, AttributeError) as e:
        raise ValueError(f"{what}: {' '.join(str(e).split())}") from None
    try:
        if prepare is not None:
            prepare(value)
        value.validate()
    except ValueError as e:
        raise ValueError(f"{what}: {e}") from None
    return value
