import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

import drake_fdi
from drake_fdi import CoulombViscousFriction, JointFriction
from drake_fdi.arm import PAPER_FRICTION


def test_torque_values_match_eq_2():
    fr = CoulombViscousFriction(coulomb=[1.0, 2.0], viscous=[0.5, 3.0], velocity_tolerance=0.01)
    # Far from zero velocity the smoothed sign is the sign: F_C sgn(v) + F_V v.
    np.testing.assert_allclose(fr.torque([1.0, -2.0]), [1.5, -8.0], atol=1e-12)
    np.testing.assert_allclose(fr.torque([0.0, 0.0]), [0.0, 0.0], atol=0)
    # Inside the smoothing band: F_C tanh(v/eps) + F_V v.
    np.testing.assert_allclose(fr.torque([0.005, 0.0]), [np.tanh(0.5) + 0.0025, 0.0], atol=1e-15)
    v = np.random.default_rng(0).normal(size=(100, 2))
    assert np.all(fr.power(v) >= 0)  # friction dissipates
    assert fr.torque(v).shape == (100, 2)


def test_scalars_broadcast_and_sizes_are_checked():
    fr = CoulombViscousFriction(1.0, 1.0).for_size(3)
    np.testing.assert_array_equal(fr.coulomb, np.ones(3))
    with pytest.raises(ValueError, match="friction has 2 per-joint values but the plant has 3"):
        CoulombViscousFriction([1.0, 1.0], 1.0).for_size(3)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(coulomb=-1.0), "coulomb must be >= 0"),
        (dict(viscous=np.nan), "viscous must be finite"),
        (dict(velocity_tolerance=0.0), r"velocity_tolerance must be in \(0, 1000\], got 0.0"),
        (dict(coulomb=[[1.0]]), "coulomb must be a scalar or a 1-D array"),
    ],
)
def test_invalid_friction_is_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        CoulombViscousFriction(**kwargs)


def test_joint_friction_block_outputs_minus_tau_f(arm_plant):
    fr = CoulombViscousFriction(coulomb=[1.0, 2.0], viscous=[0.5, 3.0])
    block = JointFriction(arm_plant, fr)
    assert block.get_input_port().get_name() == "state"
    assert block.get_output_port().get_name() == "generalized_force"
    context = block.CreateDefaultContext()
    x = np.array([0.1, 0.2, 0.7, -0.003])
    block.get_input_port().FixValue(context, x)
    np.testing.assert_allclose(
        block.get_output_port().Eval(context), -fr.torque(x[2:]), rtol=1e-14, atol=1e-15
    )


def test_joint_friction_rejects_bad_plants(arm_plant):
    with pytest.raises(ValueError, match="plant must be finalized"):
        JointFriction(MultibodyPlant(0.0), PAPER_FRICTION)
    with pytest.raises(ValueError, match="but the plant has 2 velocities"):
        JointFriction(arm_plant, CoulombViscousFriction([1.0, 1.0, 1.0], 1.0))
    with pytest.raises(ValueError, match="friction must be a friction model"):
        JointFriction(arm_plant, 1.0)


@pytest.mark.sim
def test_joint_friction_in_a_diagram_dissipates_energy():
    """A swinging arm with friction and no actuation loses energy monotonically."""
    from pydrake.systems.analysis import Simulator

    builder = DiagramBuilder()
    plant = drake_fdi.add_two_link_arm(builder)
    friction = builder.AddSystem(JointFriction(plant, PAPER_FRICTION))
    builder.Connect(plant.get_state_output_port(), friction.get_input_port())
    builder.Connect(friction.get_output_port(), plant.get_applied_generalized_force_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.get_actuation_input_port().FixValue(context, np.zeros(2))
    plant.SetPositions(context, [0.0, 0.5])
    energies = []
    for t in np.linspace(0.1, 2.0, 20):
        simulator.AdvanceTo(t)
        energies.append(plant.CalcKineticEnergy(context) + plant.CalcPotentialEnergy(context))
    assert np.all(np.diff(energies) < 0)


def test_sigmoid_friction_matches_gaz_model():
    """Gaz et al. 2019: tau_F = A / (1 + exp(-a (v + s))) - A / (1 + exp(-a s))."""
    fr = drake_fdi.SigmoidFriction(amplitude=[0.5, 1.2], offset=[0.04, -0.02], steepness=[5, 9])
    v = np.array([0.3, -0.7])
    a, s, k = np.array([0.5, 1.2]), np.array([0.04, -0.02]), np.array([5.0, 9.0])
    expected = a / (1 + np.exp(-k * (v + s))) - a / (1 + np.exp(-k * s))
    np.testing.assert_allclose(fr.torque(v), expected, rtol=1e-14)
    np.testing.assert_allclose(fr.torque([0.0, 0.0]), [0.0, 0.0], atol=1e-15)
    assert fr.for_size(2).amplitude.shape == (2,)
    with pytest.raises(ValueError, match="steepness must be > 0"):
        drake_fdi.SigmoidFriction(1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="friction has \\[2\\] per-joint values"):
        fr.for_size(3)


def test_joint_friction_accepts_sigmoid_model(arm_plant):
    fr = drake_fdi.SigmoidFriction(amplitude=0.8, offset=0.03, steepness=7.0)
    block = JointFriction(arm_plant, fr)
    context = block.CreateDefaultContext()
    x = np.array([0.0, 0.0, 0.4, -1.1])
    block.get_input_port().FixValue(context, x)
    np.testing.assert_allclose(
        block.get_output_port().Eval(context), -fr.for_size(2).torque(x[2:]), rtol=1e-12
    )
