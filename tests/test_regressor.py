"""The energy regressor: rigid groups (welded bodies merged), exact energy, write-back."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.tree import BodyIndex, SpatialInertia
from pydrake.systems.framework import DiagramBuilder
from scipy.spatial.transform import Rotation

from drake_fdi import EnergyRegressor
from drake_fdi.regressor import (
    inconsistency,
    inertial_parameters,
    spatial_inertia,
    transform_parameters,
)
from robots import add_ur5


def random_parameters(rng) -> np.ndarray:
    """π of a random realizable body: mass, centre of mass and a central inertia that
    satisfies the triangle inequality, rotated at random."""
    m = rng.uniform(0.5, 5.0)
    c = rng.normal(scale=0.2, size=3)
    a, b = rng.uniform(0.01, 0.5, size=2)
    moments = np.array([a, b, rng.uniform(abs(a - b) + 1e-3, a + b)])
    rotation = Rotation.random(random_state=rng).as_matrix()
    i_c = rotation @ np.diag(moments) @ rotation.T
    i_o = i_c + m * (c @ c * np.eye(3) - np.outer(c, c))
    return np.array([m, *(m * c), i_o[0, 0], i_o[1, 1], i_o[2, 2], i_o[0, 1], i_o[0, 2], i_o[1, 2]])


def panda():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "examples"))
    try:
        import panda_real_data
    finally:
        sys.path.pop(0)
    try:
        return panda_real_data.panda_plant()
    except FileNotFoundError:
        pytest.skip("needs example-robot-data's panda.urdf: pip install '.[test]'")


@pytest.fixture(params=["arm", "ur5", "panda"])
def plant(request, arm_plant):
    return {"arm": lambda: arm_plant, "ur5": lambda: add_ur5(DiagramBuilder()), "panda": panda}[
        request.param
    ]()


def plant_energy(plant, context, x) -> np.ndarray:
    out = []
    for row in x:
        plant.SetPositionsAndVelocities(context, row)
        out.append(plant.CalcKineticEnergy(context) + plant.CalcPotentialEnergy(context))
    return np.array(out)


def test_rigid_groups_merge_the_welded_bodies():
    """The UR5's massless ee_link and tool0 and the Panda's link8, hand and TCP are part
    of their wrist's group; bodies welded to the world (the bases) are in none."""
    ur5 = EnergyRegressor(add_ur5(DiagramBuilder()))
    assert [g.name for g in ur5.groups] == [
        "shoulder_link",
        "upper_arm_link",
        "forearm_link",
        "wrist_1_link",
        "wrist_2_link",
        "wrist_3_link",
    ]
    assert ur5.groups[-1].welded_names == ["ee_link", "tool0"]
    assert ur5.num_parameters == 60 and ur5.labels[-1] == "wrist_3_link.Iyz"
    franka = EnergyRegressor(panda())
    assert [g.name for g in franka.groups][-3:] == [
        "panda_link7",
        "panda_leftfinger",
        "panda_rightfinger",
    ]
    assert franka.group_named("panda_link7").welded_names == [
        "panda_link8",
        "panda_hand",
        "panda_hand_tcp",
    ]
    with pytest.raises(ValueError, match=r"no rigid group 'tool0'; groups: \['shoulder_link'"):
        ur5.group_named("tool0")


def test_energy_is_the_plants_for_random_inertias_of_every_body(plant):
    """Random inertias on every body, welded ones included: Y(x)·π(composites) plus the
    static energy is the plant's K + P to round-off."""
    rng = np.random.default_rng(7)
    regressor = EnergyRegressor(plant)
    context = plant.CreateDefaultContext()
    for i in range(1, plant.num_bodies()):
        plant.get_body(BodyIndex(i)).SetSpatialInertiaInBodyFrame(
            context, spatial_inertia(random_parameters(rng))
        )
    pi = regressor.parameters(context)
    assert not any(inconsistency(p) for p in pi.reshape(-1, 10))
    # 1100 states: more than one block of rows (1024).
    x = rng.normal(size=(1100, plant.num_positions() + plant.num_velocities()))
    expected = plant_energy(plant, context, x)
    energy = regressor.energy(x, pi) + regressor.static_energy(context)
    np.testing.assert_allclose(energy, expected, rtol=0, atol=1e-10 * np.abs(expected).max())


def test_writing_the_composites_back_keeps_the_dynamics(plant):
    """set_parameters puts each group's composite on its root and zeroes the welded
    bodies: the mass matrix, the bias and gravity terms and the energy are unchanged."""
    rng = np.random.default_rng(3)
    regressor = EnergyRegressor(plant)
    own = plant.CreateDefaultContext()
    for i in range(1, plant.num_bodies()):
        plant.get_body(BodyIndex(i)).SetSpatialInertiaInBodyFrame(
            own, spatial_inertia(random_parameters(rng))
        )
    merged = plant.CreateDefaultContext()
    regressor.set_parameters(merged, regressor.parameters(own))
    np.testing.assert_allclose(regressor.parameters(merged), regressor.parameters(own), rtol=1e-13)
    for group in regressor.groups:
        for body in group.welded:
            assert body.CalcSpatialInertiaInBodyFrame(merged).get_mass() == 0.0
    for _ in range(5):
        x = rng.normal(size=plant.num_positions() + plant.num_velocities())
        for context in (own, merged):
            plant.SetPositionsAndVelocities(context, x)
        m_own, m_merged = plant.CalcMassMatrix(own), plant.CalcMassMatrix(merged)
        np.testing.assert_allclose(m_merged, m_own, rtol=0, atol=1e-12 * np.abs(m_own).max())
        bias = [plant.CalcBiasTerm(c) for c in (own, merged)]
        np.testing.assert_allclose(bias[1], bias[0], rtol=0, atol=1e-11 * np.abs(bias[0]).max())
        gravity = [plant.CalcGravityGeneralizedForces(c) for c in (own, merged)]
        np.testing.assert_allclose(
            gravity[1], gravity[0], rtol=0, atol=1e-12 * np.abs(gravity[0]).max()
        )


def test_transform_parameters_is_drakes_reexpress_and_shift():
    rng = np.random.default_rng(11)
    for _ in range(5):
        pi = random_parameters(rng)
        x_rb = RigidTransform(RollPitchYaw(rng.uniform(-3, 3, size=3)), rng.normal(size=3))
        m_bbo_b = spatial_inertia(pi)
        # About Ro in R: re-express in R, then shift from Bo to Ro (p_BoRo = −p_RoBo).
        m_bro_r = m_bbo_b.ReExpress(x_rb.rotation()).Shift(-x_rb.translation())
        ours = transform_parameters(pi, x_rb.rotation().matrix(), x_rb.translation())
        np.testing.assert_allclose(ours, inertial_parameters(m_bro_r), rtol=1e-12, atol=1e-12)


def test_consistency_names_what_is_wrong():
    pi = random_parameters(np.random.default_rng(1))
    assert inconsistency(pi) == ""
    assert inconsistency(np.zeros(10)) == ""  # a massless frame
    assert inconsistency([-1.0, *pi[1:]]).startswith("mass -1 <= 0")
    assert inconsistency([0.0, *pi[1:]]).startswith("mass 0 <= 0")
    assert "not positive semi-definite" in inconsistency([1, 0, 0, 0, -1, 1, 1, 0, 0, 0])
    assert "triangle inequality" in inconsistency([1, 0, 0, 0, 0.1, 0.1, 1, 0, 0, 0])
    assert "not finite" in inconsistency([1, 0, 0, 0, np.nan, 1, 1, 0, 0, 0])
    # A point mass of 2 kg at (0.3, 0, 0.1): J ⪰ 0 on its boundary (singular), consistent.
    assert inconsistency([2.0, 0.6, 0.0, 0.2, 0.02, 0.2, 0.18, 0.0, -0.06, 0.0]) == ""


def test_regressor_refuses_joints_it_does_not_know():
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import BallRpyJoint

    plant = MultibodyPlant(0.0)
    body = plant.AddRigidBody("b", SpatialInertia.SolidSphereWithMass(1.0, 0.1))
    plant.AddJoint(BallRpyJoint("ball", plant.world_frame(), body.body_frame()))
    plant.Finalize()
    with pytest.raises(ValueError, match="joint 'ball' is a ball_rpy joint; expected revolute"):
        EnergyRegressor(plant)


def test_a_weld_with_its_own_offset_is_followed():
    """A weld joint's X_FM (WeldFrames with a pose) is part of the kinematics."""
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import RevoluteJoint

    plant = MultibodyPlant(0.0)
    link = plant.AddRigidBody("link", SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.2, 0.3))
    tool = plant.AddRigidBody("tool", SpatialInertia.SolidSphereWithMass(0.5, 0.05))
    plant.AddJoint(RevoluteJoint("j", plant.world_frame(), link.body_frame(), [0.0, 1.0, 0.0]))
    plant.WeldFrames(
        link.body_frame(),
        tool.body_frame(),
        RigidTransform(RollPitchYaw(0.3, 0.2, 0.1), [0.4, 0.0, 0.1]),
    )
    plant.Finalize()
    regressor = EnergyRegressor(plant)
    assert [g.welded_names for g in regressor.groups] == [["tool"]]
    context = plant.CreateDefaultContext()
    x = np.random.default_rng(0).normal(size=(20, 2))
    energy = regressor.energy(x, regressor.parameters(context)) + regressor.static_energy(context)
    np.testing.assert_allclose(energy, plant_energy(plant, context, x), rtol=0, atol=1e-12)
