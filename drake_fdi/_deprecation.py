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
    name the class."""

    def wrap(function):
        name = function.__qualname__.removesuffix(".__init__")

        @functools.wraps(function)
        def call(*args, **kwargs):
            if old in kwargs:
                if new in kwargs:
                    raise TypeError(f"{name}() got both {old}= (deprecated) and {new}=")
                warn_renamed(f"{name}({old}=)", f"{new}=")
                kwargs[new] = kwargs.pop(old)
            return function(*args, **kwargs)

        return call

    return wrap
