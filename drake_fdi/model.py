"""The monitor's model of a plant: its inertial parameters (a plant context) and friction.

Every monitor block takes the model either as a friction model plus a context of the
monitored plant (``plant_context=``), or as one :class:`EnergyModel` in the friction's
place (what :func:`~drake_fdi.identification.identify_energy_model` returns).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.multibody.tree import BodyIndex, SpatialInertia

from drake_fdi._validation import check_finite_positive
from drake_fdi.friction import check_friction, friction_from_dict, friction_to_dict
from drake_fdi.regressor import PARAMETER_NAMES, EnergyRegressor

__all__ = ["EnergyModel", "resolve_model", "scaled_inertia_context"]

_FORMAT = "drake_fdi.EnergyModel/1"


def scaled_inertia_context(plant, factor: float):
    """A context of ``plant`` with every body's mass and rotational inertia × factor.

    The centres of mass stay where they are. Use it as the ``plant_context`` of a
    monitor whose model is off by ``factor − 1`` (a model-error study).
    """
    factor = check_finite_positive("factor", factor)
    context = plant.CreateDefaultContext()
    for index in range(1, plant.num_bodies()):  # body 0 is the world
        body = plant.get_body(BodyIndex(index))
        m = body.default_spatial_inertia()
        body.SetSpatialInertiaInBodyFrame(
            context,
            SpatialInertia(m.get_mass() * factor, m.get_com(), m.get_unit_inertia()),
        )
    return context


@dataclass
class EnergyModel:
    """The monitor's model of a plant: its inertias, its friction, and how they were found.

    Every monitor block takes it where it takes a friction model (EnergyResidual,
    EnergyThreshold's bounds, FaultPatterns, add_energy_monitor): its ``friction`` and
    ``plant_context`` are used.

    Attributes:
        plant: the MultibodyPlant the model is of.
        plant_context: a context of ``plant`` holding the identified inertias.
        friction: the friction model (the prior passed in, corrected).
        report: plain data: ``"folds"`` (per fold ``train_std``, ``train_max``,
            ``heldout_std``, ``heldout_max`` in J, and the same for the prior model),
            ``"condition_number"``, ``"regularization"``, ``"moved"`` (the parameters that
            changed most), ``"inconsistent"`` (bodies pulled back), ``"windows"``...
    """

    plant: object
    plant_context: object
    friction: object
    report: dict = field(default_factory=dict)
    #: The cross-validation's fold models of an identification (fold f fitted on the
    #: blocks of parity f), for held-out residuals; not saved.
    folds: list = field(default_factory=list, repr=False, compare=False)

    @classmethod
    def of_plant(cls, plant, friction, plant_context=None) -> EnergyModel:
        """The model a plant's own parameters make (e.g. a prior)."""
        check_friction(friction)
        context = plant.CreateDefaultContext() if plant_context is None else plant_context
        return cls(plant=plant, plant_context=context, friction=friction)

    def parameters(self) -> np.ndarray:
        """π of every moving body (see :class:`~drake_fdi.regressor.EnergyRegressor`)."""
        return EnergyRegressor(self.plant).parameters(self.plant_context)

    def to_dict(self) -> dict:
        """Plain data: bodies by name with mass, centre of mass and rotational inertia
        about the body origin (in the body frame), the friction model, the report."""
        regressor = EnergyRegressor(self.plant)
        pis = regressor.parameters(self.plant_context).reshape(-1, 10)
        bodies = {}
        for body, pi in zip(regressor.bodies, pis, strict=True):
            m = float(pi[0])
            bodies[body.name()] = {
                "mass": m,
                "com": (pi[1:4] / m).tolist(),
                "inertia_about_origin": dict(
                    zip(PARAMETER_NAMES[4:], map(float, pi[4:]), strict=True)
                ),
            }
        return {
            "format": _FORMAT,
            "bodies": bodies,
            "friction": friction_to_dict(self.friction),
            "report": self.report,
        }

    def save(self, path) -> None:
        """Writes :meth:`to_dict` as JSON (atomically)."""
        path = Path(path)
        temporary = path.with_name(f".{path.name}.tmp")
        temporary.write_text(json.dumps(self.to_dict(), indent=2, default=float) + "\n")
        temporary.replace(path)

    @classmethod
    def from_dict(cls, data: dict, plant) -> EnergyModel:
        """The model of :meth:`to_dict`'s data for ``plant`` (bodies matched by name)."""
        if not isinstance(data, dict) or data.get("format") != _FORMAT:
            raise ValueError(f"model data must be a dict with format {_FORMAT!r}")
        regressor = EnergyRegressor(plant)
        names = [b.name() for b in regressor.bodies]
        missing = sorted(set(names) - set(data["bodies"]))
        unknown = sorted(set(data["bodies"]) - set(names))
        if missing or unknown:
            raise ValueError(
                f"model bodies do not match the plant's moving bodies: missing "
                f"{missing}, unknown {unknown}"
            )
        pis = []
        for name in names:
            body = data["bodies"][name]
            m = check_finite_positive(f"bodies[{name!r}].mass", body["mass"])
            com = np.asarray(body["com"], dtype=float)
            inertia = [float(body["inertia_about_origin"][k]) for k in PARAMETER_NAMES[4:]]
            pis.append([m, *(m * com), *inertia])
        context = plant.CreateDefaultContext()
        regressor.set_parameters(context, np.concatenate(pis))
        return cls(
            plant=plant,
            plant_context=context,
            friction=friction_from_dict(data["friction"]).for_plant(plant),
            report=data.get("report", {}),
        )

    @classmethod
    def load(cls, path, plant) -> EnergyModel:
        """Reads a file written by :meth:`save`."""
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, ValueError) as e:
            raise ValueError(f"cannot read the model file {str(path)!r}: {e}") from None
        return cls.from_dict(data, plant)


def resolve_model(plant, friction, plant_context=None, *, who: str):
    """(friction, plant_context) from a friction model or an :class:`EnergyModel`.

    ValueError when an EnergyModel comes with a separate ``plant_context`` (which would
    it be?) or is of another plant's sizes.
    """
    if isinstance(friction, EnergyModel):
        if plant_context is not None:
            raise ValueError(
                f"{who}: pass either an EnergyModel or a friction model with "
                "plant_context, not both"
            )
        model = friction
        if (model.plant.num_positions(), model.plant.num_velocities()) != (
            plant.num_positions(),
            plant.num_velocities(),
        ):
            raise ValueError(f"{who}: the EnergyModel is of a plant of other sizes than plant")
        if model.plant is plant:
            return model.friction, model.plant_context
        context = plant.CreateDefaultContext()  # the same robot parsed again: copy by name
        regressor, source = EnergyRegressor(plant), EnergyRegressor(model.plant)
        by_name = dict(
            zip(
                [b.name() for b in source.bodies],
                source.parameters(model.plant_context).reshape(-1, 10),
                strict=True,
            )
        )
        regressor.set_parameters(
            context, np.concatenate([by_name[b.name()] for b in regressor.bodies])
        )
        return model.friction, context
    check_friction(friction)
    return friction, plant_context


class PlantBalance:
    """What both balance kernels (:class:`~drake_fdi.energy.EnergyBalance`,
    :class:`~drake_fdi.momentum.MomentumBalance`) know of the monitor's model: the plant,
    its sizes, B, its own joint damping D, the friction (on 1-dof joints only) and a
    context with the model's parameters (copied), and the generalized force the
    actuators supply less friction, Bu − τ_F(q̇) − Dq̇.
    """

    def __init__(self, plant, friction, plant_context, *, who: str):
        from drake_fdi._plant import check_plant_nq_equals_nv, joint_damping, one_dof_joint_mask

        check_plant_nq_equals_nv(plant)
        friction, plant_context = resolve_model(plant, friction, plant_context, who=who)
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
        """(x as floats, x as rows (N, nx)); ValueError naming ``x`` (and the first bad
        sample) for a wrong size or an invalid entry — Drake would end the process on a
        NaN state."""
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
        """Bu − τ_F(q̇) − Dq̇, (..., nv), for states (..., nq + nv) and commands (..., nu);
        numeric or pydrake.symbolic."""
        from drake_fdi._numeric import as_array

        x, u = as_array(x), as_array(u)
        v = x[..., self.nq :]
        friction = self.friction.torque(v)
        if not self.joint_mask.all():
            friction = np.where(self.joint_mask, friction, 0.0)
        return u @ self.actuation_matrix.T - friction - self.damping * v
