"""The paper's 2-link arm (Section IV): its model, closed-form dynamics, trajectory and
the constants of its experiment.

pydrake is imported inside the functions that build Drake objects, so that the command
line reads the arm's constants without loading Drake.
"""

from __future__ import annotations

from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from drake_fdi._validation import as_finite_vector, check_finite_nonnegative
from drake_fdi.friction import CoulombViscousFriction

if TYPE_CHECKING:
    from pydrake.trajectories import PiecewisePolynomial

__all__ = [
    "ARM_INITIAL_POSITION",
    "ARM_JOINT_NAMES",
    "ARM_PARAMETERS",
    "PAPER_DURATION",
    "PAPER_FAULT_START",
    "PAPER_FRICTION",
    "PAPER_HORIZON",
    "add_two_link_arm",
    "arm_gravity",
    "arm_mass_matrix",
    "models_dir",
    "paper_trajectory",
    "two_link_arm_urdf",
    "velocity_profile_trajectory",
]

#: Parameters of the paper's arm (SI units), as in models/two_link_arm.urdf.
ARM_PARAMETERS = dict(l1=1.0, l2=1.0, lc1=0.5, lc2=0.5, m1=5.0, m2=5.0, I1=1.0, I2=1.0, g=9.81)

#: The arm's joints as the paper names them (and as its URDF does); actuator i drives Ji+1.
ARM_JOINT_NAMES = ("J1", "J2")

#: The paper's joint friction: F_C = F_V = 1 on both joints (eq. 2).
PAPER_FRICTION = CoulombViscousFriction(coulomb=1.0, viscous=1.0)

#: Initial configuration: hanging straight down, at rest (G(q0) = 0).
ARM_INITIAL_POSITION = np.array([-np.pi / 2, 0.0])

#: Duration of the paper's experiment (s), onset of its faults (s), and the isolation
#: horizon T_F (s) that fits between them (Section IV).
PAPER_DURATION = 20.0
PAPER_FAULT_START = 10.0
PAPER_HORIZON = 9.5


def models_dir() -> Path:
    """The folder holding the URDF/SDF models shipped with drake_fdi."""
    try:
        path = Path(str(resources.files("drake_fdi.models")))
        if (path / "two_link_arm.urdf").is_file():
            return path
    except ModuleNotFoundError:  # pragma: no cover - running from a source tree
        pass
    return Path(__file__).resolve().parent.parent / "models"  # pragma: no cover


def two_link_arm_urdf() -> Path:
    """Path of ``two_link_arm.urdf``."""
    return models_dir() / "two_link_arm.urdf"


def add_two_link_arm(builder, *, time_step: float = 0.0, scene_graph: bool = True):
    """Adds the paper's 2-link arm to ``builder`` and returns the finalized plant.

    The plant is a MultibodyPlant with two revolute joints (``J1``, ``J2``) and one
    actuator each (B = I), moving in the vertical plane under g = 9.81 m/s². The model
    package is registered as ``package://drake_fdi/``.

    Args:
        builder: a DiagramBuilder.
        time_step: 0 for a continuous plant (the default), > 0 for a discrete one.
        scene_graph: also add a SceneGraph (for visualization); when False the plant
            is added alone.
    """
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant

    time_step = check_finite_nonnegative("time_step", time_step)
    if scene_graph:
        plant, _ = AddMultibodyPlantSceneGraph(builder, time_step)
    else:
        plant = builder.AddSystem(MultibodyPlant(time_step))
    parser = Parser(plant)
    parser.package_map().Add("drake_fdi", str(models_dir()))
    parser.AddModels(str(two_link_arm_urdf()))
    plant.Finalize()
    return plant


def arm_mass_matrix(q, p: dict | None = None) -> np.ndarray:
    """Closed-form M(q) of the 2-link arm (textbook expression).

    Args:
        q: the joint positions (2,) (rad).
        p: the arm's parameters, keys as :data:`ARM_PARAMETERS` (the default).
    """
    p = ARM_PARAMETERS if p is None else p
    c2 = np.cos(q[1])
    m11 = (
        p["m1"] * p["lc1"] ** 2
        + p["m2"] * (p["l1"] ** 2 + p["lc2"] ** 2 + 2 * p["l1"] * p["lc2"] * c2)
        + p["I1"]
        + p["I2"]
    )
    m12 = p["m2"] * (p["lc2"] ** 2 + p["l1"] * p["lc2"] * c2) + p["I2"]
    m22 = p["m2"] * p["lc2"] ** 2 + p["I2"]
    return np.array([[m11, m12], [m12, m22]])


def arm_gravity(q, p: dict | None = None) -> np.ndarray:
    """Closed-form G(q) = ∇P(q) of the 2-link arm (left-hand side of eq. 1).

    Args:
        q: the joint positions (2,) (rad).
        p: the arm's parameters, keys as :data:`ARM_PARAMETERS` (the default).
    """
    p = ARM_PARAMETERS if p is None else p
    g, c1, c12 = p["g"], np.cos(q[0]), np.cos(q[0] + q[1])
    return np.array(
        [
            (p["m1"] * p["lc1"] + p["m2"] * p["l1"]) * g * c1 + p["m2"] * p["lc2"] * g * c12,
            p["m2"] * p["lc2"] * g * c12,
        ]
    )


def velocity_profile_trajectory(
    profiles: Sequence[Sequence[tuple[float, float]]], q0
) -> PiecewisePolynomial:
    """Joint positions whose velocities are piecewise linear through given knots.

    Args:
        profiles: for each joint, a list of (time, velocity) knots with strictly
            increasing times; all joints must start and end at the same times.
        q0: initial positions, one per joint.

    Returns:
        A PiecewisePolynomial q(t) (piecewise quadratic, C¹) with q(t0) = q0 and
        q̇(t) through the knots; feed it to ``TrajectorySource(traj, 1)`` to get the
        desired state [q; q̇].
    """
    from pydrake.trajectories import PiecewisePolynomial

    q0 = np.asarray(q0, dtype=float)
    if q0.shape != (len(profiles),):
        raise ValueError(f"q0 must have one entry per profile ({len(profiles)}), got {q0.shape}")
    q0 = as_finite_vector("q0", q0, len(profiles))
    knots = [np.asarray(p, dtype=float) for p in profiles]
    for j, k in enumerate(knots):
        if k.ndim != 2 or k.shape[1] != 2 or len(k) < 2:
            raise ValueError(f"profiles[{j}] must be a list of >= 2 (time, velocity) pairs")
        if not np.all(np.isfinite(k)):
            raise ValueError(f"profiles[{j}] must be finite")
        if np.any(np.diff(k[:, 0]) <= 0):
            raise ValueError(f"profiles[{j}] times must be strictly increasing")
        if k[0, 0] != knots[0][0, 0] or k[-1, 0] != knots[0][-1, 0]:
            raise ValueError("profiles must all start and end at the same times")
    breaks = np.unique(np.concatenate([k[:, 0] for k in knots]))
    v = np.array([np.interp(breaks, k[:, 0], k[:, 1]) for k in knots])
    # v is linear between consecutive breaks, so the trapezoid rule integrates it exactly.
    dq = 0.5 * (v[:, 1:] + v[:, :-1]) * np.diff(breaks)
    q = q0[:, None] + np.concatenate([np.zeros((len(knots), 1)), np.cumsum(dq, axis=1)], axis=1)
    # A cubic Hermite through (q, q̇) at the breaks reproduces each quadratic exactly.
    return PiecewisePolynomial.CubicHermite(breaks, q, v)


def _ramps(segments: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """Knots from (duration, velocity at the segment's end) pairs, starting at rest."""
    t, knots = 0.0, [(0.0, 0.0)]
    for duration, velocity in segments:
        t += duration
        knots.append((t, velocity))
    return knots


# Trapezoidal velocity profiles: acceleration, constant-velocity and deceleration phases
# in both directions for both joints, with different timing on each joint so that their
# velocity profiles are far from proportional (isolability, paper Remark 2).
_JOINT1_SEGMENTS = [
    (0.5, 0.0),
    (1.0, 0.8),
    (2.0, 0.8),
    (2.0, -0.8),
    (2.0, -0.8),
    (1.0, 0.0),
    (0.5, 0.0),
    (1.0, 1.0),
    (1.5, 1.0),
    (1.0, 0.0),
    (0.5, 0.0),
    (1.0, -1.0),
    (2.5, -1.0),
    (1.0, 0.0),
    (0.75, 0.6),
    (0.5, 0.6),
    (0.75, 0.0),
    (0.5, 0.0),
]
_JOINT2_SEGMENTS = [
    (0.75, -1.2),
    (1.0, -1.2),
    (0.75, 0.0),
    (0.5, 0.0),
    (0.75, 1.2),
    (1.5, 1.2),
    (1.5, -1.2),
    (1.0, -1.2),
    (0.75, 0.0),
    (0.25, 0.0),
    (0.5, 1.0),
    (1.25, 1.0),
    (0.5, 0.0),
    (0.5, 0.0),
    (0.5, -1.0),
    (2.0, -1.0),
    (1.5, 1.0),
    (0.75, 1.0),
    (0.5, 0.0),
    (0.5, -1.2),
    (1.5, -1.2),
    (0.5, 0.0),
    (0.75, 0.0),
]


def paper_trajectory(q0=ARM_INITIAL_POSITION) -> PiecewisePolynomial:
    """The 20 s reference trajectory of the paper's experiment (Fig. 1).

    Both joints accelerate, cruise and decelerate in the positive and the negative
    direction; their timings differ so that the velocity profiles are not proportional.
    Starts and ends at rest at ``q0``'s neighbourhood.

    Args:
        q0: the initial joint positions (2,) (rad), :data:`ARM_INITIAL_POSITION` by
            default.
    """
    return velocity_profile_trajectory([_ramps(_JOINT1_SEGMENTS), _ramps(_JOINT2_SEGMENTS)], q0)
