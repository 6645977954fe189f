"""Lazy exports of a package (pure Python): its names resolve from their modules on first
use, so that ``import drake_fdi`` does not load Drake."""

from __future__ import annotations

from importlib import import_module

__all__ = ["lazy_exports"]


def lazy_exports(package: str, exports: dict[str, str], namespace: dict):
    """(``__getattr__``, ``__dir__``) of ``package`` for its ``exports`` {name: module of
    the package}: a name resolves from ``package.module`` on first use and is cached in
    ``namespace`` (the package's globals).

    Args:
        package: the package's dotted name, e.g. ``"drake_fdi"``.
        exports: {exported name: the submodule (relative to ``package``) that defines it}.
        namespace: the package's ``globals()``.
    """

    def getattr_(name: str):
        try:
            module = exports[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(import_module(f"{package}.{module}"), name)
        namespace[name] = value
        return value

    def dir_():
        return sorted(set(namespace) | set(exports))

    return getattr_, dir_
