"""The energy regressor and identify_energy_model (issue 9)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import drake_fdi
from drake_fdi import EnergyRegressor, identify_energy_model
from drake_fdi.arm import ARM_INITIAL_POSITION, PAPER_FRICTION, paper_trajectory
from drake_fdi.calibration import calibrate_threshold
from drake_fdi.identification import inconsistent_bodies
from drake_fdi.model import EnergyModel, scaled_inertia_context
from drake_fdi.offline import analyze_log
from robots import add_ur5


def random_consistent_parameters(regressor, rng):
    """π of every body from a random mass, centre of mass and central inertia that
    satisfies the triangle inequality, rotated at random (a realizable body)."""
    out = []
    for _ in regressor.bodies:
        m = rng.uniform(0.5, 5.0)
        c = rng.normal(scale=0.2, size=3)
        a, b = rng.uniform(0.01, 0.5, size=2)
        moments = np.array([a, b, rng.uniform(abs(a - b) + 1e-3, a + b)])
        rotation = Rotation.random(random_state=rng).as_matrix()
        i_c = rotation @ np.diag(moments) @ rotation.T
        i_o = i_c + m * (c @ c * np.eye(3) - np.outer(c, c))
        out.append([m, *(m * c), i_o[0, 0], i_o[1, 1], i_o[2, 2], i_o[0, 1], i_o[0, 2], i_o[1, 2]])
    return np.concatenate(out)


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


@pytest.mark.parametrize("name", ["arm", "ur5", "panda"])
def test_regressor_is_the_plants_energy_for_random_parameters(name, arm_plant):
    from pydrake.systems.framework import DiagramBuilder

    plant = {"arm": lambda: arm_plant, "ur5": lambda: add_ur5(DiagramBuilder()), "panda": panda}[
        name
    ]()
    regressor = EnergyRegressor(plant)
    rng = np.random.default_rng(7)
    context = plant.CreateDefaultContext()
    pi = random_consistent_parameters(regressor, rng)
    assert not inconsistent_bodies(regressor, pi)
    regressor.set_parameters(context, pi)
    np.testing.assert_allclose(regressor.parameters(context), pi, rtol=1e-12, atol=1e-12)
    x = rng.normal(size=(50, plant.num_positions() + plant.num_velocities()))
    expected = []
    for row in x:
        plant.SetPositionsAndVelocities(context, row)
        expected.append(plant.CalcKineticEnergy(context) + plant.CalcPotentialEnergy(context))
    energy = regressor.energy(x, pi) + regressor.static_energy(context)
    np.testing.assert_allclose(energy, expected, rtol=0, atol=1e-10 * np.abs(expected).max())


def test_regressor_refuses_joints_it_does_not_know():
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import BallRpyJoint, SpatialInertia

    plant = MultibodyPlant(0.0)
    body = plant.AddRigidBody("b", SpatialInertia.SolidSphereWithMass(1.0, 0.1))
    plant.AddJoint(BallRpyJoint("ball", plant.world_frame(), body.body_frame()))
    plant.Finalize()
    with pytest.raises(ValueError, match="joint 'ball' is a ball_rpy joint; expected revolute"):
        EnergyRegressor(plant)


def test_inconsistent_parameters_are_named(arm_plant):
    regressor = EnergyRegressor(arm_plant)
    pi = regressor.parameters()
    bad = pi.copy()
    bad[0] = -1.0  # link1's mass
    bad[10 + 4 : 10 + 7] = [0.01, 0.01, 5.0]  # link2: Izz > Ixx + Iyy about its origin
    problems = inconsistent_bodies(regressor, bad)
    assert set(problems) == {"link1", "link2"} and "mass -1 <= 0" in problems["link1"]
    assert "triangle inequality" in problems["link2"] or "positive definite" in problems["link2"]


def log_of(result):
    return result.time, np.hstack([result["q"], result["v"]]), result["commanded_actuation"]


@pytest.fixture(scope="module")
def arm_identification(arm_plant):
    """Masses 5 % and friction 20 % off; identified from one nominal 20 s run."""
    nominal = drake_fdi.simulate_arm(monitor=False)
    prior = scaled_inertia_context(arm_plant, 1.05)
    model = identify_energy_model(
        arm_plant, *log_of(nominal), friction=PAPER_FRICTION.scaled(1.2), prior=prior
    )
    return nominal, prior, model


def test_arm_identification_recovers_what_is_identifiable(arm_identification, arm_plant):
    nominal, prior, model = arm_identification
    regressor = EnergyRegressor(arm_plant)
    _, x, _ = log_of(nominal)
    true = regressor.energy(x, regressor.parameters())
    span = true.max() - true.min()
    for context, limit in ((model.plant_context, 1e-3), (prior, None)):
        error = regressor.energy(x, regressor.parameters(context)) - true
        error = np.abs(error - error.mean()).max() / span  # up to a constant
        if limit is None:
            assert error > 0.01  # the prior was off
        else:
            assert error < limit  # measured 2e-7
    v = np.linspace(-2.0, 2.0, 401)[:, None] * np.ones((1, 2))
    true_friction = PAPER_FRICTION.for_size(2).torque(v)
    assert (
        np.abs(model.friction.torque(v) - true_friction).max() < 0.02 * np.abs(true_friction).max()
    )  # measured 3e-5
    assert not inconsistent_bodies(regressor, regressor.parameters(model.plant_context))


def test_cross_validation_picks_a_finite_regularization_that_beats_the_prior(arm_identification):
    _, _, model = arm_identification
    report = model.report
    grid = report["regularization_grid"]
    assert 0 < report["regularization"] < grid[-1]
    for fold in report["folds"]:
        assert fold["heldout_std"] < 0.01 * fold["prior_heldout_std"]
        assert fold["heldout_max"] < 0.01 * fold["prior_heldout_max"]
    assert report["consistency"]["mended"].startswith("unexcited parameters")


def test_identified_model_detects_small_faults_without_false_alarms(arm_identification, arm_plant):
    """Calibrated on the training run, the identified model sees a 5 % loss of efficiency
    on either joint within 1 s, online and offline, and raises no alarm on a second
    nominal run along another path."""
    nominal, _, model = arm_identification
    calibration = calibrate_threshold(arm_plant, *log_of(nominal), model=model, margin=1.5)
    assert calibration.floor < 1e-3  # the prior's covering band was several joules
    other = paper_trajectory(ARM_INITIAL_POSITION + np.array([0.4, -0.3]))
    second = drake_fdi.simulate_arm(monitor=False, trajectory=other)
    quiet = analyze_log(arm_plant, *log_of(second), model=model, threshold=calibration)
    assert not quiet.diagnosis.detected
    config = drake_fdi.MonitorConfig(floor=calibration.floor)
    for actuator in (0, 1):
        fault = drake_fdi.LossOfEfficiency(actuator, 0.05, 10.0)
        online = drake_fdi.simulate_arm(
            [fault], duration=12.0, monitor_model=model, monitor_config=config
        )
        assert 10.0 < online.diagnosis.detection_time < 11.0
        offline = analyze_log(arm_plant, *log_of(online), model=model, threshold=calibration)
        assert 10.0 < offline.diagnosis.detection_time < 11.0


def test_model_file_round_trip(arm_identification, arm_plant, tmp_path):
    _, _, model = arm_identification
    model.save(tmp_path / "model.json")
    loaded = EnergyModel.load(tmp_path / "model.json", arm_plant)
    np.testing.assert_allclose(loaded.parameters(), model.parameters(), rtol=1e-12)
    v = np.array([[0.3, -1.1]])
    np.testing.assert_allclose(loaded.friction.torque(v), model.friction.torque(v), rtol=1e-12)
    assert loaded.report["folds"] == model.report["folds"]
    with pytest.raises(ValueError, match="model bodies do not match"):
        EnergyModel.from_dict({**model.to_dict(), "bodies": {}}, arm_plant)


def test_identification_rejects_bad_arguments(arm_plant):
    t = np.linspace(0, 1, 101)
    x, u = np.zeros((101, 4)), np.zeros((101, 2))
    with pytest.raises(ValueError, match=r"the log must span well over one window"):
        identify_energy_model(arm_plant, t, x, u, friction=PAPER_FRICTION)
    with pytest.raises(ValueError, match=r"block must be in \[1, 1e\+09\]"):
        identify_energy_model(arm_plant, t, x, u, friction=PAPER_FRICTION, block=0.5)
    with pytest.raises(ValueError, match="stride must be an integer >= 1"):
        identify_energy_model(arm_plant, t, x, u, friction=PAPER_FRICTION, stride=0)
    with pytest.raises(ValueError, match=r"x must be finite \(and not absurd\); sample 3"):
        bad = x.copy()
        bad[3, 0] = np.nan
        identify_energy_model(arm_plant, t, bad, u, friction=PAPER_FRICTION)


@pytest.mark.slow
def test_real_panda_run_identification():
    """The shared Panda run (slow: ~15 s): measured held-out std 0.21 J, max 0.70-0.74 J
    per fold, against 1.7-2.3 J and 3.9-4.8 J with the URDF and Gaz friction."""
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    data = root.parent / "shared" / "data" / "franka_panda_gaz2019"
    if not (data / "time.txt").is_file():
        pytest.skip(f"no Panda data at {data}")
    sys.path.insert(0, str(root / "examples"))
    import panda_identification

    sys.path.pop(0)
    result = panda_identification.identify(data)
    for fold in result["model"].report["folds"]:
        assert fold["heldout_std"] < 0.3 and fold["heldout_max"] < 1.0
        assert fold["heldout_std"] < 0.2 * fold["prior_heldout_std"]
