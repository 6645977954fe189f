"""Renamed public names keep a shim for one release, as Drake's deprecations do (pure Python).

A shim warns with a :class:`DrakeFdiDeprecationWarning` that names the new spelling and
the release that removes the old one, then does what the new name does.
"""

from __future__ import annotations

import functools
import warnings

__all__ = ["REMOVAL", "DrakeFdiDeprecationWarning", "deprecated_keyword", "warn_renamed"]

#: The release that removes the shims added for 0.3.0.
REMOVAL = "0.4.0"


class DrakeFdiDeprecationWarning(DeprecationWarning):
    """A drake_fdi name that was renamed or moved; the message says what to use."""


def warn_renamed(old: str, new: str, *, stacklevel: int = 3) -> None:
    """Warns that ``old`` is now ``new`` (removed in :data:`REMOVAL`)."""
    warnings.warn(
        f"{old} is deprecated and will be removed in drake_fdi {REMOVAL}: use {new}",
        DrakeFdiDeprecationWarning,
        stacklevel=stacklevel,
    )


def deprecated_keyword(old: str, new: str):
    """Decorator: the keyword argument ``old`` of the function is accepted as ``new``
    with a warning (an error if both are given). On a class's ``__init__`` the messages
    name the class. Stacked, the decorators make one shim (each warning then points at
    the caller)."""

    def wrap(function):
        renamed = {**getattr(function, "_renamed_keywords", {}), old: new}
        original = getattr(function, "_renamed_original", function)
        name = original.__qualname__.removesuffix(".__init__")

        @functools.wraps(original)
        def call(*args, **kwargs):
            for was, now in renamed.items():
                if was in kwargs:
                    if now in kwargs:
                        raise TypeError(f"{name}() got both {was}= (deprecated) and {now}=")
                    warn_renamed(f"{name}({was}=)", f"{now}=")
                    kwargs[now] = kwargs.pop(was)
            return original(*args, **kwargs)

        call._renamed_keywords, call._renamed_original = renamed, original
        return call

    return wrap
