"""What the blocks need to know about a MultibodyPlant: checks, index maps and names."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import JointActuatorIndex

__all__ = [
    "actuated_joint_indices",
    "check_actuated",
    "one_dof_joint_mask",
    "actuator_joint_names",
    "check_continuous_plant",
    "check_plant",
    "check_plant_nq_equals_nv",
    "joint_damping",
]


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


#: Measured fault-free energy residual of discrete plants (time stepping, not faults).
DISCRETE_PLANT_RESIDUAL = (
    "measured max |r_E| on fault-free runs at time_step = 1 ms: 6.9 J on the paper's "
    "2-link arm, 0.94 J on a UR5 tracking run (a false alarm at 0.29 s); with "
    "time_step = 0: 7e-8 J and 4e-7 J"
)


def check_continuous_plant(plant, *, allow_discrete: bool, who: str) -> None:
    """ValueError for a discrete plant unless ``allow_discrete`` (then nothing).

    The energy balance (6) holds for the continuous dynamics. A discrete
    MultibodyPlant's time-stepping scheme does not conserve energy, and its error
    shows in the residual as if it were a fault.
    """
    if plant.time_step() > 0 and not allow_discrete:
        raise ValueError(
            f"{who}: plant is discrete (time_step = {plant.time_step():g} s). If it is the "
            "plant you simulate, its time stepping does not conserve energy and the "
            f"monitor reads that error as a fault ({DISCRETE_PLANT_RESIDUAL}). Simulate "
            "a continuous plant (MultibodyPlant(time_step=0.0)), or pass "
            "allow_discrete_plant=True if the states come from elsewhere (recorded data) "
            "or the threshold's floor covers the time-stepping error"
        )


def check_actuated(plant, *, who: str) -> None:
    """ValueError for a plant without actuators (nothing to command, nothing to fault)."""
    if plant.num_actuators() == 0:
        raise ValueError(
            f"{who}: plant has no actuators (add JointActuators, e.g. from the URDF's "
            "<transmission> elements, before Finalize())"
        )


def one_dof_joint_mask(plant) -> np.ndarray:
    """Per velocity: True where it belongs to a 1-dof (revolute or prismatic) joint.

    Joint friction acts there only, never on a floating base's six velocities.
    """
    mask = np.zeros(plant.num_velocities(), dtype=bool)
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_velocities() == 1:
            mask[joint.velocity_start()] = True
    return mask


def actuated_joint_indices(plant) -> tuple[np.ndarray, np.ndarray]:
    """(position index, velocity index) of the joint each actuator drives.

    Raises ValueError for an actuator on a joint with more than one degree of freedom.
    """
    q_index, v_index = [], []
    for a in range(plant.num_actuators()):
        joint = plant.get_joint_actuator(JointActuatorIndex(a)).joint()
        if joint.num_velocities() != 1 or joint.num_positions() != 1:
            raise ValueError(
                f"plant actuator {a} drives joint {joint.name()!r} with "
                f"{joint.num_velocities()} degrees of freedom; expected a "
                "single-degree-of-freedom (revolute or prismatic) joint"
            )
        q_index.append(joint.position_start())
        v_index.append(joint.velocity_start())
    return np.array(q_index, dtype=int), np.array(v_index, dtype=int)


def _unique(names: list[str], instances: list[str]) -> list[str]:
    """``names``, prefixed with their model instance where two are alike."""
    if len(set(names)) == len(names):
        return names
    names = [f"{m}/{n}" for m, n in zip(instances, names, strict=True)]
    if len(set(names)) == len(names):
        return names
    return [f"{n}#{i}" for i, n in enumerate(names)]


def actuator_joint_names(plant) -> list[str]:
    """The name of the joint each actuator drives, in actuator order.

    These name the actuators in labels and figures (``"shoulder_lift_joint-f2"``; the
    paper's arm names its joints J1 and J2). Names that repeat across model instances
    get the instance's name as a prefix.
    """
    joints = [
        plant.get_joint_actuator(JointActuatorIndex(a)).joint()
        for a in range(plant.num_actuators())
    ]
    instances = [plant.GetModelInstanceName(j.model_instance()) for j in joints]
    return _unique([j.name() for j in joints], instances)


def position_names(plant) -> list[str]:
    """One name per generalized position: the joint's name (with a suffix for
    multi-dof joints), unique across model instances."""
    names = plant.GetPositionNames(add_model_instance_prefix=False, always_add_suffix=False)
    if len(set(names)) == len(names):
        return list(names)
    return list(plant.GetPositionNames(add_model_instance_prefix=True, always_add_suffix=False))


def joint_damping(plant) -> np.ndarray:
    """The plant's own joint damping per velocity (URDF ``<dynamics damping>``)."""
    d = np.zeros(plant.num_velocities())
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_velocities():
            start = joint.velocity_start()
            d[start : start + joint.num_velocities()] = joint.default_damping_vector()
    return d
