"""Argument checks shared by every block: each raises ValueError naming the parameter."""

from __future__ import annotations

import math

import numpy as np


def check_finite(name: str, value) -> float:
    """``value`` as a float; ValueError unless it is a finite real number."""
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


def check_plant(plant, *, name: str = "plant") -> None:
    """ValueError unless ``plant`` is a finalized MultibodyPlant."""
    if not hasattr(plant, "is_finalized") or not hasattr(plant, "num_velocities"):
        raise ValueError(f"{name} must be a MultibodyPlant, got {type(plant).__name__}")
    if not plant.is_finalized():
        raise ValueError(f"{name} must be finalized (call {name}.Finalize() first)")


def check_plant_nq_equals_nv(plant, *, name: str = "plant") -> None:
    """ValueError unless q̇ = v for ``plant`` (revolute and prismatic joints only)."""
    check_plant(plant, name=name)
    if plant.num_positions() != plant.num_velocities():
        raise ValueError(
            f"{name} must have num_positions() == num_velocities() (revolute and "
            f"prismatic joints, so that q̇ = v); got nq = {plant.num_positions()}, "
            f"nv = {plant.num_velocities()}"
        )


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


def as_log(t, x, u, *, nx: int, nu: int):
    """(t, x, u) of a log as float arrays (N,), (N, nx), (N, nu); ValueError otherwise."""
    t, x, u = (np.asarray(a, dtype=float) for a in (t, x, u))
    if t.ndim != 1 or len(t) < 2 or np.any(np.diff(t) <= 0):
        raise ValueError(f"t must be an increasing 1-D array of >= 2 times, got shape {t.shape}")
    for name, a, k in (("x", x, nx), ("u", u, nu)):
        if a.shape != (len(t), k):
            raise ValueError(f"{name} must have shape ({len(t)}, {k}), got {a.shape}")
    for name, a in (("t", t), ("x", x), ("u", u)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite")
    return t, x, u
