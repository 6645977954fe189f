"""The fault patterns of the isolation stage, paper eqs. (20)–(22).

A pattern is the power q̇ᵀB f_j of a unit-magnitude fault of type j on one actuator:
its time integral e_j(t) = ∫_{t_F}^t q̇ᵀB f_j dξ is the energy such a fault would inject
(eq. 21). The fault types are the paper's f1 = increased resistance (eq. 11) and f2 =
loss of efficiency (eq. 12); a locked joint (f3) and a vibration (f4) have no
unit-magnitude pattern (their f is not linear in a magnitude), so the isolator reports
them as *unknown* faults. Users add their own patterns with :meth:`FaultPatterns.add`.

Every pattern carries the set of magnitudes its fault kind admits, 0 < K ≤
``upper_bounds``: f2's K is the lost share of the command, so K ≤ 1 (eq. 12; K = 1 is a
complete power loss); f1's K is a resistance torque, at most the actuator's effort limit
(unbounded when the plant states none); a user pattern's bound is what
:meth:`FaultPatterns.add` is given (unbounded by default). The isolation fits within
these sets (:func:`~drake_fdi._statistics.isolate_from_sums`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from pydrake.multibody.tree import JointActuatorIndex

from drake_fdi._numeric import as_array, tracing
from drake_fdi._plant import actuated_joint_indices, actuator_joint_names, check_plant_nq_equals_nv
from drake_fdi._symbolic import variables
from drake_fdi._validation import check_finite_positive
from drake_fdi.friction import DEFAULT_VELOCITY_TOLERANCE, smooth_sign

__all__ = ["PATTERN_KINDS", "FaultPatterns"]

#: The default pattern kinds and their fault type j (the paper's f_j).
PATTERN_KINDS = {"resistance": 1, "efficiency": 2}


class FaultPatterns:
    """The set of fault patterns (20): unit-magnitude fault powers (Bᵀq̇)_a f_ja(q, q̇, u).

    By default, for every actuator a, increased resistance ``"{name}-f1"`` (f = −sgn_ε
    of the velocity of the joint a drives, eq. 11) and loss of efficiency
    ``"{name}-f2"`` (f = −u_a, eq. 12), in the paper's Table I order; ``name`` is the
    name of the joint the actuator drives (the paper's arm: J1, J2; a UR5:
    shoulder_pan_joint, ...). The power of a unit fault f_a on actuator a is
    (Bᵀq̇)_a f_a (B the actuation matrix).

    Args:
        plant: a finalized MultibodyPlant with nq = nv.
        velocity_tolerance: ε of the smoothed sign in the resistance patterns (use the
            same as the faults and friction); default: the ``model``'s friction's, else
            0.01 rad/s.
        kinds: which default kinds to include: ``"resistance"`` and/or ``"efficiency"``
            (a sequence, or one kind as a string; empty for none).
        names: one name per actuator for the labels (default: the plant's joint names).
        model: the monitor's friction model or :class:`~drake_fdi.model.EnergyModel`
            (for its ε).
    """

    def __init__(
        self,
        plant,
        *,
        velocity_tolerance: float | None = None,
        kinds: Sequence[str] | str = ("resistance", "efficiency"),
        names: Sequence[str] | None = None,
        model=None,
    ):
        check_plant_nq_equals_nv(plant)
        if velocity_tolerance is None:
            friction = getattr(model, "friction", model)
            velocity_tolerance = getattr(friction, "velocity_tolerance", DEFAULT_VELOCITY_TOLERANCE)
        check_finite_positive("velocity_tolerance", velocity_tolerance)
        kinds = (kinds,) if isinstance(kinds, str) else tuple(kinds)
        unknown = sorted(set(kinds) - set(PATTERN_KINDS))
        if unknown:
            raise ValueError(
                f"kinds must be a sequence of {sorted(PATTERN_KINDS)}, got unknown {unknown}"
            )
        self.plant = plant
        self.nq, self.nv, self.nu = (
            plant.num_positions(),
            plant.num_velocities(),
            plant.num_actuators(),
        )
        if names is None:
            names = actuator_joint_names(plant)
        names = [str(n) for n in names]
        if len(names) != self.nu:
            raise ValueError(
                f"names must have one entry per actuator ({self.nu}), got {len(names)}"
            )
        self.names = names
        self._actuation_t = np.asarray(plant.MakeActuationMatrix(), dtype=float).T
        self._labels: list[str] = []
        self._powers: list[Callable] = []
        # (actuator, unit actuator fault f(x, u), column of x or -1, ε) of the default
        # patterns (the column: f1's velocity, f = −sgn_ε(x[col]); -1: f2, f = −u_a),
        # None for user patterns (given by their power only).
        self._units: list[tuple | None] = []
        # The largest magnitude each pattern's kind admits (its lower bound is 0).
        self._bounds: list[float] = []
        _, v_index = actuated_joint_indices(plant)
        eps = float(velocity_tolerance)
        for a in range(self.nu):
            b_row = self._actuation_t[a]
            if "resistance" in kinds:
                vi = self.nq + int(v_index[a])
                self._add(
                    f"{names[a]}-f1",
                    _resistance_power(b_row, vi, eps, self.nq),
                    (a, _resistance_fault(vi, eps), vi, eps),
                    _effort_limit(plant, a),
                )
            if "efficiency" in kinds:
                self._add(
                    f"{names[a]}-f2",
                    _efficiency_power(b_row, a, self.nq),
                    (a, _efficiency_fault(a), -1, 1.0),
                    1.0,  # eq. (12): at most the whole command is lost
                )

    def _add(self, label, power, unit=None, bound=math.inf):
        self._labels.append(label)
        self._powers.append(power)
        self._units.append(unit)
        self._bounds.append(float(bound))

    def add(self, label: str, power: Callable, *, upper_bound: float = math.inf) -> FaultPatterns:
        """Adds a user pattern; returns self.

        Args:
            label: the pattern's label (non-empty, not already in the set).
            power: ``power(x, u)`` → the unit fault's power (a scalar), for the plant
                state ``x`` = [q; v] and the commanded actuation ``u``; write it with
                numpy ufuncs: it is traced once with pydrake.symbolic.
            upper_bound: the largest magnitude the fault admits (> 0; ``math.inf`` for
                none): the isolation fits 0 ≤ K ≤ ``upper_bound``.

        Raises:
            ValueError: a bad or taken label, a power that does not trace to a scalar,
                or an upper bound that is not > 0 (NaN included).
        """
        if not (isinstance(upper_bound, (int, float)) and upper_bound > 0):
            raise ValueError(f"upper_bound must be a number > 0 (or math.inf), got {upper_bound!r}")
        if not isinstance(label, str) or not label:
            raise ValueError(f"label must be a non-empty string, got {label!r}")
        if label in self._labels:
            raise ValueError(f"label {label!r} is already a pattern; labels: {self._labels}")
        if not callable(power):
            raise ValueError(f"power must be a callable power(x, u), got {type(power).__name__}")
        try:
            with tracing():
                traced = np.asarray(
                    power(variables("x", self.nq + self.nv), variables("u", self.nu)), dtype=object
                )
        except Exception as e:  # noqa: BLE001 - report any failure to trace
            raise ValueError(
                f"power of pattern {label!r} must accept numpy arrays of pydrake.symbolic "
                f"variables (write it with numpy ufuncs); tracing failed: {e}"
            ) from None
        if traced.size != 1:
            raise ValueError(f"power of pattern {label!r} must return a scalar, got {traced.shape}")
        self._add(label, power, None, upper_bound)
        return self

    @property
    def upper_bounds(self) -> np.ndarray:
        """(m,): the largest magnitude each pattern's fault kind admits — 1 for f2 (eq. 12),
        the actuator's effort limit for f1 (``inf`` when the plant states none), what
        :meth:`add` was given for a user pattern."""
        return np.array(self._bounds, dtype=float)

    @property
    def labels(self) -> list[str]:
        """Pattern labels in order, e.g. ``["J1-f1", "J1-f2", "J2-f1", "J2-f2"]``."""
        return list(self._labels)

    def matches_plant(self, plant) -> bool:
        """True if the patterns were made for a plant of ``plant``'s sizes.

        Args:
            plant: a MultibodyPlant (its nq, nv and nu are compared).
        """
        return (self.nq, self.nv, self.nu) == (
            plant.num_positions(),
            plant.num_velocities(),
            plant.num_actuators(),
        )

    def __len__(self) -> int:
        return len(self._labels)

    def index(self, label: str) -> int:
        """Position of ``label`` in the set.

        Args:
            label: a pattern label, e.g. ``"J1-f2"``.

        Raises:
            ValueError: naming the known labels, if ``label`` is not one.
        """
        try:
            return self._labels.index(label)
        except ValueError:
            raise ValueError(f"unknown pattern label {label!r}; labels: {self._labels}") from None

    def subset(self, labels: Sequence[str]) -> FaultPatterns:
        """A pattern set of the same plant with only ``labels`` (in this set's order).

        Args:
            labels: the labels to keep (each one of this set's).
        """
        keep = {self.index(label) for label in labels}
        out = FaultPatterns(self.plant, kinds=(), names=self.names)
        for i, (label, power) in enumerate(zip(self._labels, self._powers, strict=True)):
            if i in keep:
                out._add(label, power, self._units[i], self._bounds[i])
        return out

    def powers(self, x, u) -> np.ndarray:
        """Unit fault powers, shape (..., m): the kernel of FaultIsolator and of offline
        analysis.

        Args:
            x: states [q; v] (..., nx), numeric or pydrake.symbolic.
            u: commanded actuations (..., nu), likewise.
        """
        x, u = as_array(x), as_array(u)
        if x.dtype != object and u.dtype != object and None not in self._units:
            b_v = x[..., self.nq :] @ self._actuation_t.T  # (Bᵀq̇)_a per actuator
            return b_v[..., self._unit_actuators()] * self._unit_values(x, u)
        return np.stack([np.asarray(p(x, u)) for p in self._powers], axis=-1)

    def _unit_actuators(self) -> np.ndarray:
        return np.array([unit[0] for unit in self._units], dtype=int)

    def _unit_values(self, x, u) -> np.ndarray:
        """The default patterns' unit faults on numeric arrays, all at once (the same
        formulas as their per-pattern functions: −sgn_ε(q̇_j) for f1, −u_a for f2)."""
        plan = getattr(self, "_plan", None)
        if plan is None or plan[0] != len(self._units):
            columns = np.array([unit[2] for unit in self._units], dtype=int)
            plan = self._plan = (
                len(self._units),
                columns >= 0,
                np.maximum(columns, 0),
                self._unit_actuators(),
                np.array([unit[3] for unit in self._units], dtype=float),
            )
        _, resistance, columns, actuators, eps = plan
        return np.where(resistance, -np.tanh(x[..., columns] / eps), -u[..., actuators])

    def unit_faults(self, x, u) -> np.ndarray:
        """The actuator fault f_a of each pattern at unit magnitude, shape (..., m): the
        torque the pattern adds to its actuator (what the momentum observer sees,
        filtered, on the joints ``actuation_columns`` map it to).

        Args:
            x: states [q; v] (..., nx), numeric or pydrake.symbolic.
            u: commanded actuations (..., nu), likewise.

        Raises:
            ValueError: if a user pattern (given by its power only) is in the set.
        """
        missing = [lab for lab, unit in zip(self._labels, self._units, strict=True) if unit is None]
        if missing:
            raise ValueError(
                f"patterns {missing} are given by their power only; the momentum observer "
                "needs the default patterns' actuator faults"
            )
        x, u = as_array(x), as_array(u)
        if x.dtype != object and u.dtype != object:
            return self._unit_values(x, u)
        return np.stack([np.asarray(unit[1](x, u)) for unit in self._units], axis=-1)

    @property
    def actuation_columns(self) -> np.ndarray:
        """(nv, m): the column of B of each pattern's actuator (generalized force per unit
        actuator fault)."""
        return np.stack([self._actuation_t[unit[0]] for unit in self._units], axis=1)

    def energies(self, t, x, u, *, t_start: float | None = None) -> np.ndarray:
        """Offline pattern energies e_j(t) = ∫_{t_start}^t p_j (trapezoid), (N, m).

        Args:
            t: sample times (N,), increasing.
            x: states [q; v] (N, nx).
            u: commanded actuations (N, nu).
            t_start: the instant the energies are 0 at (interpolated); default t[0].
        """
        t = np.asarray(t, dtype=float)
        p = self.powers(x, u).astype(float)
        e = np.concatenate(
            [np.zeros((1, len(self))), np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t)[:, None], 0)]
        )
        if t_start is not None:
            e = e - np.array([np.interp(t_start, t, e[:, j]) for j in range(len(self))])
        return e


def _effort_limit(plant, a: int) -> float:
    """Actuator ``a``'s effort limit (N m or N), ``inf`` when the plant states none."""
    limit = float(plant.get_joint_actuator(JointActuatorIndex(a)).effort_limit())
    return limit if math.isfinite(limit) and limit > 0 else math.inf


def _resistance_power(b_row, v_index, eps, nq):
    def power(x, u):
        return (x[..., nq:] @ b_row) * (-smooth_sign(x[..., v_index], eps))

    return power


def _resistance_fault(v_index, eps):
    def fault(x, u):
        return -smooth_sign(x[..., v_index], eps)

    return fault


def _efficiency_fault(a):
    def fault(x, u):
        return -u[..., a]

    return fault


def _efficiency_power(b_row, a, nq):
    def power(x, u):
        return (x[..., nq:] @ b_row) * (-u[..., a])

    return power
