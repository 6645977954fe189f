"""Plants beyond the paper's arm for the tests: a UR5 from example-robot-data (the test
extra), with a tracking trajectory and PID gains that suit it."""

import re
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.trajectories import PiecewisePolynomial

import drake_fdi
from drake_fdi.experiment import build_tracking_diagram

_ERD = "cmeel.prefix/share/example-robot-data/robots"
UR5_URDF = f"{_ERD}/ur_description/urdf/ur5_robot.urdf"

#: PID gains for the UR5 (its wrist links are light: stiffer gains ring at 1 ms steps).
UR5_GAINS = drake_fdi.PidGains(
    kp=[2e3, 2e3, 2e3, 400, 400, 100],
    ki=[2e3, 2e3, 2e3, 400, 400, 100],
    kd=[100, 100, 60, 15, 15, 4],
)
UR5_FRICTION = drake_fdi.CoulombViscousFriction(coulomb=1.0, viscous=0.5)


def find_robot_file(relative: str) -> Path:
    """A file of the installed example-robot-data package; skips the test if absent."""
    for entry in sys.path:
        path = Path(entry) / relative
        if path.is_file():
            return path
    pytest.skip(f"needs example-robot-data ({relative}): pip install '.[test]'")


def add_ur5(builder, *, time_step: float = 0.0):
    """A finalized UR5 (6 revolute joints, 6 actuators from its transmissions, base
    welded to the world) in ``builder``, visuals and collisions stripped."""
    text = find_robot_file(UR5_URDF).read_text()
    text = re.sub(r"<(visual|collision)\b.*?</\1>", "", text, flags=re.S)
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step)
    Parser(plant).AddModelsFromString(text, "urdf")
    plant.Finalize()
    return plant


def ur5_trajectory(duration: float = 10.0) -> PiecewisePolynomial:
    """Every joint moves around a bent home pose, each at its own frequency (isolable)."""
    t = np.linspace(0.0, duration, 401)
    home = np.array([0.0, -1.2, 1.4, -1.6, -1.5, 0.0])
    amplitude = np.array([0.6, 0.4, 0.5, 0.6, 0.5, 0.8])
    frequency = np.array([0.13, 0.21, 0.17, 0.29, 0.23, 0.31])
    q = home[:, None] + amplitude[:, None] * (1 - np.cos(2 * np.pi * frequency[:, None] * t))
    return PiecewisePolynomial.CubicShapePreserving(t, q, zero_end_point_derivatives=True)


def simulate_ur5(faults=(), *, duration=6.0, time_step=0.0, **options):
    """The tracking experiment on the UR5; returns its SimulationResult."""
    builder = DiagramBuilder()
    plant = add_ur5(builder, time_step=time_step)
    handles = build_tracking_diagram(
        builder,
        plant,
        trajectory=ur5_trajectory(),
        gains=UR5_GAINS,
        friction=UR5_FRICTION,
        faults=faults,
        **options,
    )
    return handles.simulate(duration)


#: Drake's own plants beyond arms: the Acrobot (B = [0; 1], joint damping) and the
#: cart-pole (a prismatic and a revolute joint).
OTHER_PLANTS = {
    "acrobot": "package://drake/examples/acrobot/Acrobot.urdf",
    "cart_pole": "package://drake/examples/multibody/cart_pole/cart_pole.sdf",
}
OTHER_FRICTION = drake_fdi.CoulombViscousFriction(coulomb=0.2, viscous=0.05)


def add_driven_plant(builder, name, faults):
    """One of OTHER_PLANTS with friction, driven open-loop by a 2 N m (N) sine at 2.5
    rad/s through a FaultInjector; returns (plant, state port, commanded actuation port)."""
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.systems.primitives import Sine

    plant = builder.AddSystem(MultibodyPlant(0.0))
    Parser(plant).AddModels(url=OTHER_PLANTS[name])
    plant.Finalize()
    joint_friction = builder.AddSystem(drake_fdi.JointFriction(plant, OTHER_FRICTION))
    drive = builder.AddSystem(Sine(amplitude=2.0, frequency=2.5, phase=0.0, size=1))
    injector = builder.AddSystem(drake_fdi.FaultInjector(plant, faults))
    state = plant.get_state_output_port()
    builder.Connect(state, joint_friction.get_input_port())
    builder.Connect(
        joint_friction.get_output_port(), plant.get_applied_generalized_force_input_port()
    )
    builder.Connect(drive.get_output_port(0), injector.GetInputPort("commanded_actuation"))
    builder.Connect(state, injector.GetInputPort("state"))
    builder.Connect(injector.GetOutputPort("actuation"), plant.get_actuation_input_port())
    return plant, state, drive.get_output_port(0)
