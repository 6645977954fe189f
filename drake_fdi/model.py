"""The monitor's model of a plant: its inertial parameters (a plant context) and friction.

Every monitor block takes the model as its ``model`` argument: either a friction model
(with the plant's own inertias, or those of a context of the monitored plant passed as
``plant_context=``), or one :class:`EnergyModel` (what
:func:`~drake_fdi.identification.identify_energy_model` returns, or
:meth:`EnergyModel.prior`: the plant's own inertias and a friction model, with errors).

A model file (:meth:`EnergyModel.save`, format ``drake_fdi.EnergyModel/2``) holds one
entry per rigid group (:class:`~drake_fdi.regressor.RigidGroup`: a moving body and the
bodies welded to it) under its root body's name: the group's composite mass, centre of
mass and rotational inertia about the root's origin, in the root's frame, and the names
of the welded bodies; then the friction model and the identification report. Loading
refuses a file whose inertias are not physically consistent (J ⪰ 0), naming the body,
and an ``uncertainty`` that is not a covariance bounded by its prior
(:meth:`~drake_fdi.uncertainty.ModelUncertainty.check_prior_of_model`), naming the field.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drake_fdi._deprecation import deprecated_keyword
from drake_fdi._validation import check_finite, check_finite_positive
from drake_fdi.friction import (
    CoulombViscousFriction,
    check_friction,
    friction_from_dict,
    friction_to_dict,
)
from drake_fdi.regressor import (
    PARAMETER_NAMES,
    EnergyRegressor,
    inconsistency,
    inertial_parameters,
    spatial_inertia,
    transform_parameters,
)

__all__ = ["EnergyModel", "resolve_model", "scaled_inertia_context"]

_FORMAT = "drake_fdi.EnergyModel/2"
#: Files of drake_fdi 0.3 (one entry per moving body, welded ones included).
_FORMAT_1 = "drake_fdi.EnergyModel/1"


def scaled_inertia_context(plant, factor: float):
    """A context of ``plant`` with every body's mass and rotational inertia × factor.

    The centres of mass stay where they are (π × factor). The inertias of
    :meth:`EnergyModel.prior` (``factor = 1 + mass_error``).

    Args:
        plant: a finalized MultibodyPlant (its default inertias are scaled).
        factor: the scale, finite and > 0.
    """
    factor = check_finite_positive("factor", factor)
    context = plant.CreateDefaultContext()
    for index in range(1, plant.num_bodies()):  # body 0 is the world
        body = plant.get_body(_body_index(index))
        pi = inertial_parameters(body.default_spatial_inertia())
        if not np.all(np.isfinite(pi)):  # a massless URDF link may carry NaN
            continue
        body.SetSpatialInertiaInBodyFrame(context, spatial_inertia(factor * pi))
    return context


def _body_index(index):
    from pydrake.multibody.tree import BodyIndex

    return BodyIndex(index)


def _check_error(name: str, value) -> float:
    e = check_finite(name, value)
    if not -1.0 < e < 1.0:
        raise ValueError(f"{name} must be in (-1, 1), got {value!r}")
    return e


@dataclass
class EnergyModel:
    """The monitor's model of a plant: its inertias, its friction, and how they were found.

    Every monitor block takes it where it takes a friction model (EnergyResidual,
    EnergyThreshold's bounds, FaultPatterns, add_energy_monitor): its ``friction`` and
    ``plant_context`` are used.

    Attributes:
        plant: the MultibodyPlant the model is of.
        plant_context: a context of ``plant`` holding the model's inertias.
        friction: the friction model (the prior passed in, corrected).
        report: plain data; for an identified model see
            :func:`~drake_fdi.identification.identify_energy_model` (``"heldout"``,
            ``"fit"``, ``"folds"``, ``"excitation"``, ``"regularization"``, ``"moved"``,
            ``"consistency"``...); for :meth:`prior`, ``"kind": "prior"`` and its errors.
        folds: an identification's cross-validation models (fold f fitted on the blocks
            of parity f), for held-out residuals; not saved, empty otherwise.
        uncertainty: an identified model's parameter error covariance
            (:class:`~drake_fdi.uncertainty.ModelUncertainty`: its predicted error in r_E
            along any motion, which widens the monitor's band where the robot moves
            where it was not identified); saved; None for a prior.
    """

    plant: object
    plant_context: object
    friction: object
    report: dict = field(default_factory=dict)
    #: The cross-validation's fold models of an identification (fold f fitted on the
    #: blocks of parity f), for held-out residuals; not saved.
    folds: list = field(default_factory=list, repr=False, compare=False)
    uncertainty: object = field(default=None, repr=False, compare=False)

    @classmethod
    def of_plant(cls, plant, friction, plant_context=None) -> EnergyModel:
        """The model a plant's own parameters make, with ``friction``.

        Args:
            plant: a finalized MultibodyPlant.
            friction: a friction model (e.g. :class:`~drake_fdi.friction.
                CoulombViscousFriction`).
            plant_context: a context of ``plant`` whose inertias the model takes (not
                copied); default the plant's defaults.
        """
        check_friction(friction)
        context = plant.CreateDefaultContext() if plant_context is None else plant_context
        return cls(plant=plant, plant_context=context, friction=friction)

    @classmethod
    def prior(
        cls, plant, friction, *, mass_error: float = 0.0, friction_error: float = 0.0
    ) -> EnergyModel:
        """A prior model: the plant's inertias × (1 + mass_error), ``friction`` × (1 +
        friction_error) — what :func:`~drake_fdi.identification.identify_energy_model`
        starts from (``prior=``), or a monitor's model with known errors.

        Args:
            plant: a finalized MultibodyPlant (its default inertias, e.g. the URDF's).
            friction: a friction model (e.g. :class:`~drake_fdi.friction.
                CoulombViscousFriction`), sized for ``plant``.
            mass_error: every body's mass and rotational inertia × (1 + this), centres
                of mass kept; in (−1, 1).
            friction_error: the friction torque × (1 + this); in (−1, 1).
        """
        check_friction(friction)
        mass_error = _check_error("mass_error", mass_error)
        friction_error = _check_error("friction_error", friction_error)
        return cls(
            plant=plant,
            plant_context=scaled_inertia_context(plant, 1.0 + mass_error),
            friction=friction.for_plant(plant).scaled(1.0 + friction_error),
            report={"kind": "prior", "mass_error": mass_error, "friction_error": friction_error},
        )

    def parameters(self) -> np.ndarray:
        """π of every rigid group (see :class:`~drake_fdi.regressor.EnergyRegressor`)."""
        return EnergyRegressor(self.plant).parameters(self.plant_context)

    def to_dict(self) -> dict:
        """Plain data: per rigid group (by its root body's name) the mass, centre of mass
        and rotational inertia about the root's origin (in its frame) and the welded
        bodies, the friction model, the report."""
        regressor = EnergyRegressor(self.plant)
        pis = regressor.parameters(self.plant_context).reshape(-1, 10)
        bodies = {}
        for group, pi in zip(regressor.groups, pis, strict=True):
            m = float(pi[0])
            bodies[group.name] = {
                "mass": m,
                "com": (pi[1:4] / m).tolist() if m > 0 else [0.0, 0.0, 0.0],
                "inertia_about_origin": dict(
                    zip(PARAMETER_NAMES[4:], map(float, pi[4:]), strict=True)
                ),
                "welded": group.welded_names,
            }
        data = {
            "format": _FORMAT,
            "bodies": bodies,
            "friction": friction_to_dict(self.friction),
            "report": self.report,
        }
        if self.uncertainty is not None:
            data["uncertainty"] = self.uncertainty.to_dict()
        return data

    def save(self, path) -> None:
        """Writes :meth:`to_dict` as JSON (atomically).

        Args:
            path: the file (e.g. ``model.json``).
        """
        path = Path(path)
        temporary = path.with_name(f".{path.name}.tmp")
        temporary.write_text(
            json.dumps(self.to_dict(), indent=2, default=float) + "\n", encoding="utf-8"
        )
        temporary.replace(path)

    @classmethod
    def from_dict(cls, data: dict, plant) -> EnergyModel:
        """The model of :meth:`to_dict`'s data for ``plant`` (groups matched by name).

        Also reads the format of drake_fdi 0.3 (one entry per moving body: the welded
        ones are composed into their group).

        Args:
            data: plain data of :meth:`to_dict` (a model file's JSON).
            plant: the finalized MultibodyPlant the model is of (its rigid groups must
                match the data's bodies).

        Raises:
            ValueError: naming the key for missing or malformed entries, and naming the
                body for inertias that are not physically consistent.
        """
        if not isinstance(data, dict) or data.get("format") not in (_FORMAT, _FORMAT_1):
            raise ValueError(f"model data must be a dict with format {_FORMAT!r}")
        for key in ("bodies", "friction"):
            if key not in data:
                raise ValueError(f"model data has no {key!r}")
        if not isinstance(data["bodies"], dict):
            raise ValueError(f"'bodies' must map body names to inertias, got {data['bodies']!r}")
        regressor = EnergyRegressor(plant)
        if data["format"] == _FORMAT:
            pis = _groups_of(regressor, data["bodies"])
        else:
            pis = _groups_of_bodies(regressor, data["bodies"])
        for group, pi in zip(regressor.groups, pis, strict=True):
            problem = inconsistency(pi)
            if problem:
                raise ValueError(f"bodies[{group.name!r}] is not physically consistent: {problem}")
        try:
            friction = friction_from_dict(data["friction"]).for_plant(plant)
        except ValueError as e:
            raise ValueError(f"'friction': {e}") from None
        context = plant.CreateDefaultContext()
        regressor.set_parameters(context, np.concatenate(pis) if pis else np.zeros(0))
        report = data.get("report", {})
        uncertainty = None
        if data.get("uncertainty") is not None:
            from drake_fdi.uncertainty import ModelUncertainty

            uncertainty = ModelUncertainty.from_dict(
                data["uncertainty"],
                num_parameters=regressor.num_parameters,
                nv=plant.num_velocities(),
            )
            # the posterior is bounded by the prior: a P wider than it (1e300 I) would
            # widen the band until it swallows any fault
            uncertainty.check_prior_of_model(
                regressor.parameters(context), report if isinstance(report, dict) else {}
            )
        return cls(
            plant=plant,
            plant_context=context,
            friction=friction,
            report=report,
            uncertainty=uncertainty,
        )

    @classmethod
    def load(cls, path, plant) -> EnergyModel:
        """Reads a file written by :meth:`save`.

        Args:
            path: the model file.
            plant: the finalized MultibodyPlant the model is of.

        Raises:
            ValueError: naming the file and what is wrong in it (see :meth:`from_dict`).
        """
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise ValueError(f"cannot read the model file {str(path)!r}: {e}") from None
        try:
            return cls.from_dict(data, plant)
        except ValueError as e:
            raise ValueError(f"model file {str(path)!r}: {e}") from None


def _inertia(name: str, body) -> np.ndarray:
    """π of one entry of a model file's ``bodies`` (checked: keys, sizes, finiteness)."""
    if not isinstance(body, dict):
        raise ValueError(f"bodies[{name!r}] must be a dict, got {body!r}")
    for key in ("mass", "com", "inertia_about_origin"):
        if key not in body:
            raise ValueError(f"bodies[{name!r}] has no {key!r}")
    m = check_finite(f"bodies[{name!r}].mass", body["mass"])
    inertia = body["inertia_about_origin"]
    missing = [k for k in PARAMETER_NAMES[4:] if not isinstance(inertia, dict) or k not in inertia]
    if missing:
        raise ValueError(
            f"bodies[{name!r}].inertia_about_origin must give {list(PARAMETER_NAMES[4:])}; "
            f"missing {missing}"
        )
    moments = [
        check_finite(f"bodies[{name!r}].inertia_about_origin.{k}", inertia[k])
        for k in PARAMETER_NAMES[4:]
    ]
    if m == 0.0 and not any(moments):
        return np.zeros(10)  # a massless group (0.3 wrote its com as NaN)
    try:
        com = np.asarray(body["com"], dtype=float)
    except (TypeError, ValueError):
        com = None
    if com is None or com.shape != (3,) or not np.all(np.isfinite(com)):
        raise ValueError(f"bodies[{name!r}].com must be 3 finite numbers, got {body['com']!r}")
    return np.array([m, *(m * com), *moments])


def _check_names(expected: list[str], given) -> None:
    missing = sorted(set(expected) - set(given))
    unknown = sorted(set(given) - set(expected))
    if missing or unknown:
        raise ValueError(
            f"model bodies do not match the plant's rigid groups: missing {missing}, "
            f"unknown {unknown}"
        )


def _groups_of(regressor, bodies: dict) -> list[np.ndarray]:
    """Per group, π of a format-2 file (entries by root name), checking the welded."""
    _check_names([g.name for g in regressor.groups], bodies)
    pis = []
    for group in regressor.groups:
        entry = bodies[group.name]
        pis.append(_inertia(group.name, entry))
        welded = entry.get("welded", group.welded_names) if isinstance(entry, dict) else None
        if sorted(welded) != sorted(group.welded_names):
            raise ValueError(
                f"bodies[{group.name!r}].welded is {welded}, but the plant welds "
                f"{group.welded_names} to {group.name!r}: the model is of another robot"
            )
    return pis


def _groups_of_bodies(regressor, bodies: dict) -> list[np.ndarray]:
    """Per group, π composed from a format-1 file (one entry per moving body)."""
    _check_names([n for g in regressor.groups for n in [g.name, *g.welded_names]], bodies)
    pis = []
    for group in regressor.groups:
        pi = _inertia(group.name, bodies[group.name])
        for body, (rotation, translation) in zip(group.welded, group.poses, strict=True):
            member = _inertia(body.name(), bodies[body.name()])
            pi = pi + transform_parameters(member, rotation, translation)
        pis.append(pi)
    return pis


@deprecated_keyword("friction", "model")
def resolve_model(
    plant, model: EnergyModel | CoulombViscousFriction, plant_context=None, *, who: str
):
    """(friction, plant_context) from the monitor's model.

    Args:
        plant: the plant the blocks monitor.
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias). An EnergyModel may be of ``plant`` or of the same robot parsed
            into another plant (its inertias are copied by rigid-group name).
        plant_context: with a friction model, a context of ``plant`` with the model's
            inertias (None: the plant's own); not with an EnergyModel.
        who: what the error messages name (the caller).

    Raises:
        ValueError: when an EnergyModel comes with a separate ``plant_context`` (which
            would it be?) or is of another plant's sizes or bodies.
    """
    if isinstance(model, EnergyModel):
        if plant_context is not None:
            raise ValueError(
                f"{who}: pass either an EnergyModel or a friction model with "
                "plant_context, not both"
            )
        if (model.plant.num_positions(), model.plant.num_velocities()) != (
            plant.num_positions(),
            plant.num_velocities(),
        ):
            raise ValueError(f"{who}: the EnergyModel is of a plant of other sizes than plant")
        if model.plant is plant:
            return model.friction, model.plant_context
        return model.friction, _copied_context(model, plant, who=who)
    check_friction(model)
    return model, plant_context


def _copied_context(model: EnergyModel, plant, *, who: str):
    """A context of ``plant`` with ``model``'s inertias: the same robot parsed again,
    matched by rigid-group name."""
    regressor, source = EnergyRegressor(plant), EnergyRegressor(model.plant)
    names = [g.name for g in source.groups]
    if sorted(names) != sorted(g.name for g in regressor.groups):
        raise ValueError(
            f"{who}: the EnergyModel's rigid groups {names} are not plant's "
            f"{[g.name for g in regressor.groups]}"
        )
    by_name = dict(zip(names, source.parameters(model.plant_context).reshape(-1, 10), strict=True))
    context = plant.CreateDefaultContext()
    if regressor.groups:
        regressor.set_parameters(
            context, np.concatenate([by_name[g.name] for g in regressor.groups])
        )
    return context


class PlantBalance:
    """What the balance kernels (:class:`~drake_fdi.energy.EnergyBalance`,
    :class:`~drake_fdi.momentum.MomentumBalance`, :class:`~drake_fdi.kernel.
    MonitorKernel`'s) know of the monitor's model: the plant,
    its sizes, B, its own joint damping D, the friction (on 1-dof joints only) and a
    context with the model's parameters (copied), and the generalized force the
    actuators supply less friction, Bu − τ_F(q̇) − Dq̇.
    """

    def __init__(self, plant, model, plant_context, *, who: str):
        from drake_fdi._plant import check_plant_nq_equals_nv, joint_damping, one_dof_joint_mask

        check_plant_nq_equals_nv(plant)
        friction, plant_context = resolve_model(plant, model, plant_context, who=who)
        self.plant = plant
        self.friction = friction.for_plant(plant)
        self.nq, self.nv, self.nu = (
            plant.num_positions(),
            plant.num_velocities(),
            plant.num_actuators(),
        )
        self.actuation_matrix = np.asarray(plant.MakeActuationMatrix(), dtype=float)
        self.damping = joint_damping(plant)
        self.joint_mask = one_dof_joint_mask(plant)  # friction acts on 1-dof joints only
        if plant_context is None:
            self.context = plant.CreateDefaultContext()
        else:
            plant.ValidateContext(plant_context)
            self.context = plant_context.Clone()

    def checked_states(self, x):
        """(x as floats, x as rows (N, nx)).

        Args:
            x: a state [q; v] (nx,) or states (N, nx).

        Raises:
            ValueError: naming ``x`` (and the first bad sample) for a wrong size or an
                invalid entry — Drake would end the process on a NaN state.
        """
        from drake_fdi._numeric import VALID_LIMIT_SQUARED

        x = np.asarray(x, dtype=float)
        nx = self.nq + self.nv
        if x.ndim not in (1, 2) or x.shape[-1] != nx:
            raise ValueError(f"x must have shape ({nx},) or (N, {nx}), got {x.shape}")
        rows = x.reshape(-1, nx)
        bad = np.flatnonzero(~(np.einsum("ij,ij->i", rows, rows) < VALID_LIMIT_SQUARED))
        if len(bad):
            raise ValueError(
                f"x must be finite (and not absurd); sample {bad[0]} is {rows[bad[0]]}"
            )
        return x, rows

    def supplied_torque(self, x, u):
        """Bu − τ_F(q̇) − Dq̇, (..., nv).

        Args:
            x: states [q; v] (..., nq + nv), numeric or pydrake.symbolic.
            u: commanded actuations (..., nu), likewise.
        """
        from drake_fdi._numeric import as_array

        x, u = as_array(x), as_array(u)
        v = x[..., self.nq :]
        friction = self.friction.torque(v)
        if not self.joint_mask.all():
            friction = np.where(self.joint_mask, friction, 0.0)
        return u @ self.actuation_matrix.T - friction - self.damping * v
