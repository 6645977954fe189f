"""Array helpers for kernels written once for numbers and for pydrake.symbolic (pure numpy).

The package's formulas (friction, fault torques, powers, bounds) are written with numpy
ufuncs so that the same function evaluates numbers offline and is traced once into a
Drake ``SymbolicVectorSystem`` for the blocks (see :mod:`drake_fdi._symbolic`).
"""

import numpy as np

__all__ = ["VALID_LIMIT", "as_array", "is_valid", "tracing"]

#: A measurement vector is valid when its entries are finite and its norm is smaller
#: than this (SI units: rad, m, rad/s, N m, ...). Larger values are sensor faults or
#: overflow, and would overflow the energy terms.
VALID_LIMIT = 1e9
VALID_LIMIT_SQUARED = VALID_LIMIT**2


def tracing():
    """Context for calling a numpy kernel on symbolic arrays.

    numpy's object-dtype loops report spurious floating-point flags for Expression
    arithmetic; they mean nothing here.
    """
    return np.errstate(all="ignore")


def as_array(x) -> np.ndarray:
    """``x`` as an ndarray: float, unless it holds pydrake.symbolic objects."""
    a = np.asarray(x)
    return a if a.dtype == object else a.astype(float, copy=False)


def is_valid(x) -> bool:
    """True when Σ x² < VALID_LIMIT²: every entry finite and none absurd (NaN and inf make
    the sum NaN or inf). One dot product: it runs once per integrator step."""
    a = np.asarray(x, dtype=float).ravel()
    return bool(a @ a < VALID_LIMIT_SQUARED)
