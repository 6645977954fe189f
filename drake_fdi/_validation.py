"""Argument checks shared by every block: each raises ValueError naming the parameter.

Pure numpy (no Drake): the command line validates its arguments with these before it
imports pydrake.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from drake_fdi._numeric import VALID_LIMIT_SQUARED

__all__ = [
    "as_finite_vector",
    "as_log",
    "as_parameter",
    "check_choice",
    "check_finite",
    "check_finite_nonnegative",
    "check_finite_positive",
    "check_open_fraction",
    "check_range",
    "check_seconds",
    "check_window",
    "configured",
    "from_plain",
    "valid_rows",
]


def check_finite(name: str, value) -> float:
    """``value`` as a float; ValueError unless it is a finite real number.

    Booleans and strings are not numbers here (``True`` is not a magnitude, ``"0.01"``
    is text); numpy scalars are converted to Python floats.
    """
    if isinstance(value, bool | np.bool_ | str | bytes):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return x


def check_finite_positive(name: str, value) -> float:
    """``value`` as a float; ValueError unless finite and > 0."""
    x = check_finite(name, value)
    if x <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return x


def check_finite_nonnegative(name: str, value) -> float:
    """``value`` as a float; ValueError unless finite and >= 0."""
    x = check_finite(name, value)
    if x < 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return x


def check_range(
    name: str, value, low: float, high: float, *, low_open: bool = True, why: str = ""
) -> float:
    """``value`` as a float; ValueError unless low < value ≤ high (low ≤ value if not
    ``low_open``). ``why`` tells what the upper limit protects (e.g. overflow)."""
    x = check_finite(name, value)
    if (x <= low if low_open else x < low) or x > high:
        bracket = "(" if low_open else "["
        reason = f" ({why})" if why and x > high else ""
        raise ValueError(f"{name} must be in {bracket}{low:g}, {high:g}], got {value!r}{reason}")
    return x


def check_open_fraction(name: str, value) -> float:
    """``value`` as a float; ValueError unless it lies in the open interval (0, 1)."""
    x = check_finite(name, value)
    if not 0.0 < x < 1.0:
        raise ValueError(f"{name} must be in (0, 1), got {value!r}")
    return x


def check_choice(name: str, value, choices) -> str:
    """``value`` unchanged; ValueError unless it is one of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")
    return value


def as_parameter(name: str, value) -> np.ndarray:
    """A numeric parameter (scalar or 1-D array) as a float array; ValueError naming it
    for text, booleans, other shapes and non-finite entries."""
    items = value if isinstance(value, list | tuple | np.ndarray) else [value]
    for item in np.ravel(np.asarray(items, dtype=object)):
        if isinstance(item, bool | np.bool_ | str | bytes):
            raise ValueError(
                f"{name} must be numeric (a number or an array of numbers), got {value!r}"
            )
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be numeric (a number or an array of numbers), got {value!r}"
        ) from None
    if arr.ndim > 1:
        raise ValueError(
            f"{name} must be a scalar or a 1-D array of per-joint values, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def as_finite_vector(name: str, value, size: int | None = None) -> np.ndarray:
    """``value`` as a 1-D float array (a scalar broadcasts when ``size`` is given)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric, got {value!r}") from None
    if arr.ndim == 0 and size is not None:
        arr = np.full(size, float(arr))
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a scalar or a 1-D array, got shape {arr.shape}")
    if size is not None and arr.size != size:
        raise ValueError(f"{name} must have length {size}, got length {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def check_window(name: str, window, sample_period) -> int:
    """Number of samples in ``window``; it must be a positive multiple of the period."""
    window = check_finite_positive(name, window)
    sample_period = check_finite_positive("sample_period", sample_period)
    steps = window / sample_period
    k = round(steps)
    if k < 1 or abs(steps - k) > 1e-9 * max(1.0, steps):
        raise ValueError(
            f"{name} must be a positive integer multiple of sample_period "
            f"({sample_period!r} s), got {window!r} s"
        )
    return int(k)


def check_seconds(t, where: str) -> None:
    """ValueError when time stamps ``t`` (finite, increasing, ≥ 2) are whole numbers a
    step of 1 apart (0, 1, 2, …): sample indices (or milliseconds), not seconds. The one
    check of log files (:mod:`drake_fdi.logs`) and of the Python API's logs alike."""
    t = np.asarray(t, dtype=float)
    period = float(np.median(np.diff(t)))
    whole = np.abs(t - np.round(t)) <= 1e-9 * np.maximum(1.0, np.abs(t))
    if np.all(whole) and abs(period - 1.0) <= 1e-9:
        raise ValueError(
            f"{where} holds whole numbers a step of 1 apart ({t[0]:.0f}, {t[1]:.0f}, ..., "
            f"{t[-1]:.0f}): they look like sample indices (or milliseconds), not seconds; "
            "give the time stamps in seconds"
        )


def as_log(t, x, u, *, nx: int, nu: int, allow_invalid: bool = False):
    """(t, x, u) of a log as float arrays (N,), (N, nx), (N, nu); ValueError otherwise,
    naming the array and its first bad sample. ``allow_invalid``: x and u may hold NaN
    or infinite rows (the caller skips them); t must be finite and increasing anyway."""
    try:
        t, x, u = (np.asarray(a, dtype=float) for a in (t, x, u))
    except (TypeError, ValueError):
        raise ValueError("t, x and u must be numeric arrays") from None
    if t.ndim != 1 or len(t) < 2:
        raise ValueError(f"t must be a 1-D array of >= 2 times, got shape {t.shape}")
    bad = np.flatnonzero(~np.isfinite(t))
    if len(bad):
        raise ValueError(f"t must be finite; sample {bad[0]} is {t[bad[0]]}")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if len(bad):
        k = bad[0] + 1
        raise ValueError(
            f"t must be increasing; sample {k} (t = {float(t[k])!r}) is not after "
            f"sample {k - 1} (t = {float(t[k - 1])!r})"
        )
    check_seconds(t, "t")
    for name, a, k in (("x", x, nx), ("u", u, nu)):
        if a.shape != (len(t), k):
            raise ValueError(f"{name} must have shape ({len(t)}, {k}), got {a.shape}")
        if not allow_invalid:
            bad = np.flatnonzero(~valid_rows(a))
            if len(bad):
                raise ValueError(
                    f"{name} must be finite (and not absurd); sample {bad[0]} "
                    f"(t = {float(t[bad[0]])!r}) is {a[bad[0]]}"
                )
    return t, x, u


def valid_rows(a) -> np.ndarray:
    """Per row of a 2-D array: finite and not absurd (the test of
    :func:`drake_fdi._numeric.is_valid`, one row at a time)."""
    a = np.asarray(a, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        return np.einsum("ij,ij->i", a, a) < VALID_LIMIT_SQUARED


def configured(config_type, config, options: dict, *, who: str):
    """``config`` (default ``config_type()``) with ``options`` replacing its fields, validated.

    The one path by which a block reads its options: its config dataclass holds every
    default and its ``validate()`` every check. ValueError names an unknown option.
    """
    if config is None:
        config = config_type()
    elif not isinstance(config, config_type):
        raise ValueError(
            f"{who}: config must be a {config_type.__name__}, got {type(config).__name__}"
        )
    if options:
        known = {f.name for f in dataclasses.fields(config_type)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ValueError(
                f"{who}: unknown option(s) {unknown}; expected fields of "
                f"{config_type.__name__}: {sorted(known)}"
            )
        config = dataclasses.replace(config, **options)
    config.validate()
    return config


def from_plain(config_type, data, *, who: str):
    """A ``config_type`` dataclass from plain data (a dict, nested dicts for nested
    configs), or ``data`` itself if it already is one. ValueError names unknown keys."""
    if isinstance(data, config_type):
        return data
    if not isinstance(data, dict):
        raise ValueError(
            f"{who} must be a {config_type.__name__} or a dict of its fields, "
            f"got {type(data).__name__}"
        )
    fields = {f.name: f for f in dataclasses.fields(config_type)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f"{who}: unknown key(s) {unknown}; expected some of {sorted(fields)}")
    kwargs = {}
    for key, value in data.items():
        factory = fields[key].default_factory
        nested = factory() if factory is not dataclasses.MISSING else None
        if dataclasses.is_dataclass(nested) and isinstance(value, dict):
            value = from_plain(type(nested), value, who=f"{who}.{key}")
        kwargs[key] = value
    return config_type(**kwargs)
