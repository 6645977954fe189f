import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

import drake_fdi
from drake_fdi.arm import (
    ARM_INITIAL_POSITION,
    arm_gravity,
    arm_mass_matrix,
    models_dir,
    paper_trajectory,
    two_link_arm_urdf,
    velocity_profile_trajectory,
)


def test_model_is_shipped_with_the_package():
    path = two_link_arm_urdf()
    assert path.is_file() and path.name == "two_link_arm.urdf"
    assert (models_dir() / "package.xml").is_file()


def test_add_two_link_arm_returns_finalized_continuous_plant():
    builder = DiagramBuilder()
    plant = drake_fdi.add_two_link_arm(builder)
    assert plant.is_finalized()
    assert plant.time_step() == 0.0
    assert (plant.num_positions(), plant.num_velocities(), plant.num_actuators()) == (2, 2, 2)
    np.testing.assert_array_equal(plant.MakeActuationMatrix(), np.eye(2))
    discrete = drake_fdi.add_two_link_arm(DiagramBuilder(), time_step=1e-3)
    assert discrete.time_step() == 1e-3


def test_negative_time_step_is_rejected():
    with pytest.raises(ValueError, match="time_step must be >= 0"):
        drake_fdi.add_two_link_arm(DiagramBuilder(), time_step=-1.0)


def test_dynamics_match_closed_form(arm_plant):
    """M(q) and G(q) equal the textbook 2-link expressions to 1e-9."""
    context = arm_plant.CreateDefaultContext()
    rng = np.random.default_rng(42)
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 2)
        arm_plant.SetPositions(context, q)
        M = arm_plant.CalcMassMatrix(context)
        # Drake returns the gravity term on the right-hand side: G(q) = -tau_g.
        G = -arm_plant.CalcGravityGeneralizedForces(context)
        np.testing.assert_allclose(M, arm_mass_matrix(q), rtol=0, atol=1e-9)
        np.testing.assert_allclose(G, arm_gravity(q), rtol=0, atol=1e-9)


def test_potential_energy_gradient_is_gravity(arm_plant):
    """∇P = G (the identity behind eq. 6), by central differences."""
    context = arm_plant.CreateDefaultContext()
    q, h = np.array([0.3, -1.1]), 1e-6
    grad = []
    for i in range(2):
        dq = np.zeros(2)
        dq[i] = h
        arm_plant.SetPositions(context, q + dq)
        up = arm_plant.CalcPotentialEnergy(context)
        arm_plant.SetPositions(context, q - dq)
        grad.append((up - arm_plant.CalcPotentialEnergy(context)) / (2 * h))
    np.testing.assert_allclose(grad, arm_gravity(q), atol=1e-6)


def test_paper_trajectory_phases_and_isolability():
    traj = paper_trajectory()
    assert traj.start_time() == 0.0 and traj.end_time() == 20.0
    t = np.linspace(0, 20, 4001)
    v = np.array([traj.EvalDerivative(ti, 1).ravel() for ti in t])
    a = np.array([traj.EvalDerivative(ti, 2).ravel() for ti in t])
    for j in range(2):
        assert v[:, j].max() > 0.5 and v[:, j].min() < -0.5  # both directions
        assert (np.abs(a[:, j]) < 1e-9).mean() > 0.3  # constant-velocity phases
        assert a[:, j].max() > 0.3 and a[:, j].min() < -0.3  # accelerate and decelerate
    # Not proportional (Remark 2): |v1| and |v2| are far from collinear on 10..20 s.
    late = t >= 10
    assert abs(np.corrcoef(np.abs(v[late, 0]), np.abs(v[late, 1]))[0, 1]) < 0.6
    np.testing.assert_allclose(traj.value(0.0).ravel(), ARM_INITIAL_POSITION)


def test_velocity_profile_trajectory_integrates_exactly():
    traj = velocity_profile_trajectory([[(0, 0), (1, 2), (3, 2)]], [0.5])
    # q(3) = 0.5 + area under the velocity = 0.5 + 1 + 4.
    assert traj.value(3.0)[0, 0] == pytest.approx(5.5, abs=1e-12)
    assert traj.EvalDerivative(0.5, 1)[0, 0] == pytest.approx(1.0, abs=1e-12)


def test_velocity_profile_trajectory_rejects_bad_knots():
    with pytest.raises(ValueError, match="strictly increasing"):
        velocity_profile_trajectory([[(0, 0), (0, 1)]], [0.0])
    with pytest.raises(ValueError, match="q0 must have one entry per profile"):
        velocity_profile_trajectory([[(0, 0), (1, 1)]], [0.0, 1.0])
