"""Joint friction models, paper eq. (2) (pure numpy).

Three models with one interface (``torque``, ``power``, ``for_size``, ``for_plant``,
``scaled``; :func:`check_friction`): :class:`CoulombViscousFriction`, the paper's eq. (2);
:class:`SigmoidFriction`, the model Gaz et al. identified for the Franka Emika Panda; and
:class:`CorrectedFriction`, a model plus the per-joint correction that identification
fits. Each model's ``torque`` is the one definition of its formula: the plant side
(:class:`~drake_fdi.joint_friction.JointFriction` traces it into C++), the monitor's
energy balance, the threshold's bounds and the offline analysis of logs all call it, so
the friction that is simulated and the friction that is monitored are the same code.

Smoothing. Eq. (2) uses sgn(q̇), which is discontinuous at q̇ = 0. A raw sign makes
Drake's error-controlled integrators crawl through every velocity reversal (a 20 s run
of the paper's arm took minutes) and makes implicit integrators throw. We use

    sgn_ε(q̇) = tanh(q̇ / ε),       ε = ``velocity_tolerance`` (rad/s or m/s),

which equals sgn(q̇) to within 1e-3 once |q̇| > 3.8 ε. The same smoothing is used for the
increased-resistance fault (eq. 11) and its isolation pattern, so the model that
simulates and the model that monitors agree exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_fdi._numeric import as_array
from drake_fdi._validation import as_parameter, check_finite_positive, check_range

__all__ = [
    "DEFAULT_VELOCITY_TOLERANCE",
    "CorrectedFriction",
    "CoulombViscousFriction",
    "SigmoidFriction",
    "check_friction",
    "friction_from_dict",
    "friction_to_dict",
    "smooth_sign",
]

#: Largest friction coefficient accepted (N m, N m s/rad, ...): larger ones are typos
#: that would stall the integrator.
MAX_FRICTION = 1e6

#: Default ε of the smoothed sign tanh(q̇/ε), in rad/s (m/s for prismatic joints).
DEFAULT_VELOCITY_TOLERANCE = 1e-2


def smooth_sign(v, velocity_tolerance: float = DEFAULT_VELOCITY_TOLERANCE):
    """Smoothed sgn(v) = tanh(v / velocity_tolerance); works on scalars and arrays.

    Args:
        v: velocities (rad/s or m/s): a scalar or an array of any shape (numeric or
            pydrake.symbolic).
        velocity_tolerance: ε (rad/s or m/s) > 0: sgn_ε(v) is within 1e-3 of sgn(v) once
            |v| > 3.8 ε.
    """
    return np.tanh(as_array(v) / velocity_tolerance)


@dataclass(frozen=True)
class CoulombViscousFriction:
    """Joint friction τ_F,i(q̇_i) = F_C,i sgn_ε(q̇_i) + F_V,i q̇_i (paper eq. 2).

    Args:
        coulomb: F_C per joint (N m or N), a scalar for all joints or one value per
            velocity of the plant. Must be finite and ≥ 0.
        viscous: F_V per joint (N m s/rad or N s/m), scalar or per joint, finite, ≥ 0.
        velocity_tolerance: ε of the smoothed sign tanh(q̇/ε), > 0.

    Scalars broadcast to any number of joints; arrays must match the plant's number of
    velocities where the friction meets a plant (checked by :meth:`for_plant`).
    """

    coulomb: float | np.ndarray = 1.0
    viscous: float | np.ndarray = 1.0
    velocity_tolerance: float = DEFAULT_VELOCITY_TOLERANCE

    def __post_init__(self):
        for name in ("coulomb", "viscous"):
            value = as_parameter(name, getattr(self, name))
            if np.any(value < 0):
                raise ValueError(f"{name} must be >= 0 (friction dissipates), got {value}")
            if np.any(value > MAX_FRICTION):
                raise ValueError(f"{name} must be <= {MAX_FRICTION:g}, got {value}")
            object.__setattr__(self, name, value.copy() if value.ndim else float(value))
        object.__setattr__(
            self,
            "velocity_tolerance",
            check_range("velocity_tolerance", self.velocity_tolerance, 0.0, 1e3),
        )

    @property
    def num_joints(self) -> int | None:
        """The number of joints fixed by array parameters, or None if all are scalars."""
        sizes = {np.size(p) for p in (self.coulomb, self.viscous) if np.ndim(p) == 1}
        if len(sizes) > 1:
            raise ValueError(
                f"coulomb and viscous have different lengths {sorted(sizes)}; "
                "expected one value per joint for both"
            )
        return sizes.pop() if sizes else None

    def for_size(self, n: int) -> CoulombViscousFriction:
        """This friction with per-joint arrays of length ``n`` (scalars broadcast).

        Args:
            n: the number of joints (velocities).

        Raises:
            ValueError: if an array parameter does not have length ``n``.
        """
        size = self.num_joints
        if size is not None and size != n:
            raise ValueError(
                f"friction has {size} per-joint values but the plant has {n} "
                f"velocities; expected coulomb and viscous of length {n} or scalars"
            )
        return CoulombViscousFriction(
            coulomb=np.broadcast_to(self.coulomb, (n,)).copy(),
            viscous=np.broadcast_to(self.viscous, (n,)).copy(),
            velocity_tolerance=self.velocity_tolerance,
        )

    def for_plant(self, plant) -> CoulombViscousFriction:
        """This friction sized to ``plant.num_velocities()`` (see :meth:`for_size`).

        Args:
            plant: a MultibodyPlant (only its number of velocities is used).
        """
        return self.for_size(plant.num_velocities())

    def scaled(self, factor: float) -> CoulombViscousFriction:
        """A copy with both coefficients multiplied by ``factor`` (model-error studies).

        Args:
            factor: the scale, finite and > 0.
        """
        check_finite_positive("factor", factor)
        return CoulombViscousFriction(
            coulomb=np.asarray(self.coulomb) * factor,
            viscous=np.asarray(self.viscous) * factor,
            velocity_tolerance=self.velocity_tolerance,
        )

    def torque(self, v):
        """τ_F(q̇): friction torque for velocities ``v`` of shape (n,) or (N, n).

        Args:
            v: joint velocities, (n,) or (N, n); may hold pydrake.symbolic variables (the
                blocks trace this kernel).
        """
        v = as_array(v)
        return self.coulomb * smooth_sign(v, self.velocity_tolerance) + self.viscous * v

    def power(self, v):
        """q̇ᵀ τ_F(q̇) ≥ 0, the power dissipated by friction.

        Args:
            v: joint velocities, (n,) or (N, n) (numeric or pydrake.symbolic).
        """
        v = as_array(v)
        return np.sum(v * self.torque(v), axis=-1)


@dataclass(frozen=True)
class SigmoidFriction:
    """Joint friction τ_F,i = A_i σ(α_i (q̇_i + s_i)) − A_i σ(α_i s_i), σ the logistic function.

    The model identified for the Franka Emika Panda by Gaz et al. (RA-L 2019); zero at
    q̇ = 0 and smooth, so it needs no smoothing. Same interface as
    :class:`CoulombViscousFriction` (``torque``, ``power``, ``for_plant``, ``scaled``), so
    every block that takes a friction model takes this one.

    Args:
        amplitude: A per joint (N m), ≥ 0, scalar or array.
        offset: s per joint (rad/s), scalar or array.
        steepness: α per joint (s/rad), > 0, scalar or array.
    """

    amplitude: float | np.ndarray
    offset: float | np.ndarray
    steepness: float | np.ndarray

    def __post_init__(self):
        for name in ("amplitude", "offset", "steepness"):
            value = as_parameter(name, getattr(self, name))
            if name == "amplitude" and np.any(value < 0):
                raise ValueError(f"amplitude must be >= 0 (friction dissipates), got {value}")
            if name == "steepness" and np.any(value <= 0):
                raise ValueError(f"steepness must be > 0, got {value}")
            if np.any(np.abs(value) > MAX_FRICTION):
                raise ValueError(f"{name} must be <= {MAX_FRICTION:g} in magnitude, got {value}")
            object.__setattr__(self, name, value.copy() if value.ndim else float(value))

    def for_size(self, n: int) -> SigmoidFriction:
        """This friction with per-joint arrays of length ``n`` (scalars broadcast).

        Args:
            n: the number of joints (velocities).

        Raises:
            ValueError: if an array parameter does not have length ``n``.
        """
        sizes = {np.size(p) for p in (self.amplitude, self.offset, self.steepness) if np.ndim(p)}
        if sizes and sizes != {n}:
            raise ValueError(
                f"friction has {sorted(sizes)} per-joint values but the plant has {n} "
                f"velocities; expected arrays of length {n} or scalars"
            )
        params = (self.amplitude, self.offset, self.steepness)
        return SigmoidFriction(*(np.broadcast_to(p, (n,)).copy() for p in params))

    def for_plant(self, plant) -> SigmoidFriction:
        """This friction sized to ``plant.num_velocities()`` (see :meth:`for_size`).

        Args:
            plant: a MultibodyPlant (only its number of velocities is used).
        """
        return self.for_size(plant.num_velocities())

    def scaled(self, factor: float) -> SigmoidFriction:
        """A copy with the amplitudes multiplied by ``factor`` (the torque scales with
        them).

        Args:
            factor: the scale, finite and > 0.
        """
        check_finite_positive("factor", factor)
        return SigmoidFriction(np.asarray(self.amplitude) * factor, self.offset, self.steepness)

    def torque(self, v):
        """τ_F(q̇): friction torque for velocities ``v`` of shape (n,) or (N, n).

        Args:
            v: joint velocities, (n,) or (N, n) (numeric or pydrake.symbolic).
        """
        v = as_array(v)
        a, s, k = self.amplitude, self.offset, self.steepness
        return a / (1.0 + np.exp(-k * (v + s))) - a / (1.0 + np.exp(-k * np.asarray(s)))

    def power(self, v):
        """q̇ᵀ τ_F(q̇) ≥ 0, the power dissipated by friction.

        Args:
            v: joint velocities, (n,) or (N, n) (numeric or pydrake.symbolic).
        """
        v = as_array(v)
        return np.sum(v * self.torque(v), axis=-1)


@dataclass(frozen=True)
class CorrectedFriction:
    """A friction model plus a signed Coulomb + viscous correction per joint:

        τ_F(q̇) = base.τ_F(q̇) + δF_C sgn_ε(q̇) + δF_V q̇

    What :func:`~drake_fdi.identification.identify_energy_model` returns for a prior that
    is not a CoulombViscousFriction (the Panda's SigmoidFriction, say): the correction is
    linear in δF_C and δF_V, so it is fitted by least squares with the inertias. Same
    interface as the other models (``torque``, ``power``, ``for_plant``, ``scaled``).

    Args:
        base: the prior friction model.
        coulomb: δF_C per joint (any sign), scalar or array.
        viscous: δF_V per joint (any sign), scalar or array.
        velocity_tolerance: ε of the correction's smoothed sign.
    """

    base: object
    coulomb: float | np.ndarray = 0.0
    viscous: float | np.ndarray = 0.0
    velocity_tolerance: float = DEFAULT_VELOCITY_TOLERANCE

    def __post_init__(self):
        check_friction(self.base)
        for name in ("coulomb", "viscous"):
            value = as_parameter(name, getattr(self, name))
            if np.any(np.abs(value) > MAX_FRICTION):
                raise ValueError(f"{name} must be <= {MAX_FRICTION:g} in magnitude, got {value}")
            object.__setattr__(self, name, value.copy() if value.ndim else float(value))
        object.__setattr__(
            self,
            "velocity_tolerance",
            check_range("velocity_tolerance", self.velocity_tolerance, 0.0, 1e3),
        )

    def for_size(self, n: int) -> CorrectedFriction:
        """This friction (its base too) with per-joint arrays of length ``n``.

        Args:
            n: the number of joints (velocities).

        Raises:
            ValueError: if an array parameter does not have length ``n``.
        """
        sizes = {np.size(p) for p in (self.coulomb, self.viscous) if np.ndim(p)}
        if sizes and sizes != {n}:
            raise ValueError(
                f"friction has {sorted(sizes)} per-joint values but the plant has "
                f"{n} velocities; expected arrays of length {n} or scalars"
            )
        return CorrectedFriction(
            self.base.for_size(n),
            np.broadcast_to(self.coulomb, (n,)).copy(),
            np.broadcast_to(self.viscous, (n,)).copy(),
            self.velocity_tolerance,
        )

    def for_plant(self, plant) -> CorrectedFriction:
        """This friction sized to ``plant.num_velocities()`` (see :meth:`for_size`).

        Args:
            plant: a MultibodyPlant (only its number of velocities is used).
        """
        return self.for_size(plant.num_velocities())

    def scaled(self, factor: float) -> CorrectedFriction:
        """A copy whose torque is ``factor`` × this one's (the base scaled, and both
        corrections).

        Args:
            factor: the scale, finite and > 0.
        """
        check_finite_positive("factor", factor)
        return CorrectedFriction(
            self.base.scaled(factor),
            np.asarray(self.coulomb) * factor,
            np.asarray(self.viscous) * factor,
            self.velocity_tolerance,
        )

    def torque(self, v):
        """τ_F(q̇) = base.τ_F(q̇) + δF_C sgn_ε(q̇) + δF_V q̇ for velocities ``v``.

        Args:
            v: joint velocities, (n,) or (N, n) (numeric or pydrake.symbolic).
        """
        v = as_array(v)
        correction = self.coulomb * smooth_sign(v, self.velocity_tolerance) + self.viscous * v
        return self.base.torque(v) + correction

    def power(self, v):
        """q̇ᵀ τ_F(q̇), the power dissipated by friction (a correction may make it
        negative at some velocities).

        Args:
            v: joint velocities, (n,) or (N, n) (numeric or pydrake.symbolic).
        """
        v = as_array(v)
        return np.sum(v * self.torque(v), axis=-1)


def friction_to_dict(friction) -> dict:
    """Plain data of a friction model (for JSON model files); see :func:`friction_from_dict`.

    Args:
        friction: a :class:`CoulombViscousFriction`, :class:`SigmoidFriction` or
            :class:`CorrectedFriction`.

    Raises:
        ValueError: for any other object.
    """

    def plain(value):
        return np.asarray(value).tolist()

    if isinstance(friction, CoulombViscousFriction):
        return {
            "kind": "coulomb_viscous",
            "coulomb": plain(friction.coulomb),
            "viscous": plain(friction.viscous),
            "velocity_tolerance": friction.velocity_tolerance,
        }
    if isinstance(friction, SigmoidFriction):
        return {
            "kind": "sigmoid",
            "amplitude": plain(friction.amplitude),
            "offset": plain(friction.offset),
            "steepness": plain(friction.steepness),
        }
    if isinstance(friction, CorrectedFriction):
        return {
            "kind": "corrected",
            "base": friction_to_dict(friction.base),
            "coulomb": plain(friction.coulomb),
            "viscous": plain(friction.viscous),
            "velocity_tolerance": friction.velocity_tolerance,
        }
    raise ValueError(f"friction must be a drake_fdi friction model, got {type(friction).__name__}")


def friction_from_dict(data: dict):
    """The friction model of :func:`friction_to_dict`'s plain data.

    Args:
        data: a dict with a ``"kind"`` (``coulomb_viscous``, ``sigmoid`` or ``corrected``)
            and the model's fields.

    Raises:
        ValueError: for another kind, a missing or unknown field, or a bad value.
    """
    if not isinstance(data, dict) or "kind" not in data:
        raise ValueError(f"friction must be a dict with a 'kind', got {data!r}")
    fields = {k: v for k, v in data.items() if k != "kind"}
    kind = data["kind"]
    try:
        if kind == "coulomb_viscous":
            return CoulombViscousFriction(**fields)
        if kind == "sigmoid":
            return SigmoidFriction(**fields)
        if kind == "corrected":
            fields["base"] = friction_from_dict(fields["base"])
            return CorrectedFriction(**fields)
    except TypeError as e:
        raise ValueError(f"friction of kind {kind!r}: {e}") from None
    raise ValueError(f"friction kind must be coulomb_viscous, sigmoid or corrected, got {kind!r}")


def check_friction(friction):
    """ValueError unless ``friction`` is a friction model (``torque``, ``for_plant``).

    Args:
        friction: the object to check.
    """
    if not (
        callable(getattr(friction, "torque", None))
        and callable(getattr(friction, "for_plant", None))
    ):
        raise ValueError(
            "friction must be a friction model such as CoulombViscousFriction or "
            f"SigmoidFriction, got {type(friction).__name__}"
        )
