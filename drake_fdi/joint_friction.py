"""The plant side of joint friction: applies a friction model to a MultibodyPlant."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder

from drake_fdi._numeric import tracing
from drake_fdi._plant import check_plant, one_dof_joint_mask
from drake_fdi._symbolic import add_symbolic_system, variables
from drake_fdi.friction import CoulombViscousFriction, check_friction

__all__ = ["JointFriction"]


class JointFriction(Diagram):
    """Applies a joint friction model (paper eq. 2 by default) to a MultibodyPlant.

    .. pydrake_system::

        name: JointFriction
        input_ports:
        - state
        output_ports:
        - generalized_force

    ``state`` is the plant's state [q; v] (size nq + nv); ``generalized_force`` is
    −τ_F(v) (size nv) on the velocities of revolute and prismatic joints and 0 on the
    others (a floating base's six velocities get no joint friction; the friction
    model's entries for them are ignored), to be connected to the plant's
    ``applied_generalized_force`` input port. (Drake's MultibodyPlant models no Coulomb
    friction in joints, drake#18932, and ignores the URDF's ``<dynamics friction>``.)

    The block is evaluated in every derivative call, so it runs in C++: a Diagram around
    a ``SymbolicVectorSystem`` holding the model's ``torque`` (e.g.
    :meth:`~drake_fdi.friction.CoulombViscousFriction.torque`) traced once symbolically
    (see :mod:`drake_fdi._symbolic`). Its output depends on ``state`` only (direct
    feedthrough, no state of its own).

    Args:
        plant: a finalized MultibodyPlant (only its sizes are used).
        friction: the friction model to apply
            (:class:`~drake_fdi.friction.CoulombViscousFriction`,
            :class:`~drake_fdi.friction.SigmoidFriction` or
            :class:`~drake_fdi.friction.CorrectedFriction`: any model
            :func:`~drake_fdi.friction.check_friction` accepts); scalars broadcast,
            arrays must have one entry per velocity.
    """

    def __init__(self, plant, friction: CoulombViscousFriction):
        super().__init__()
        check_plant(plant)
        check_friction(friction)
        self.friction = friction.for_plant(plant)
        nq, nv = plant.num_positions(), plant.num_velocities()
        self.joint_mask = one_dof_joint_mask(plant)
        x = variables("x", nq + nv)
        with tracing():
            force = np.where(self.joint_mask, -self.friction.torque(x[nq:]), 0.0)
        builder = DiagramBuilder()
        _, inputs, outputs = add_symbolic_system(
            builder,
            "coulomb_viscous",
            inputs=[("state", x)],
            outputs=[("generalized_force", force)],
        )
        builder.ExportInput(inputs["state"], "state")
        builder.ExportOutput(outputs["generalized_force"], "generalized_force")
        builder.BuildInto(self)
        self.set_name("JointFriction")
