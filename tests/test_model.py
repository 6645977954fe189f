"""EnergyModel: priors, model files (round trip, refusals), copies between plants."""

import json

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder
from test_regressor import panda

import drake_fdi
from drake_fdi import EnergyBalance, EnergyModel, EnergyRegressor
from drake_fdi.arm import PAPER_FRICTION
from robots import UR5_FRICTION, add_ur5


def smooth_log(plant, *, duration=3.0, seed=0):
    """(t, x, u): every joint on its own sine around the default pose, u smooth: arrays
    to compare two models' residuals on (no simulation needed)."""
    rng = np.random.default_rng(seed)
    n, nu = plant.num_velocities(), plant.num_actuators()
    t = np.arange(0.0, duration, 1.0 / 1024.0)
    omega, phase = rng.uniform(1.0, 4.0, size=n), rng.uniform(0, 2 * np.pi, size=n)
    q0 = np.asarray(plant.GetDefaultPositions())
    q = q0 + 0.3 * np.sin(np.outer(t, omega) + phase)
    v = 0.3 * omega * np.cos(np.outer(t, omega) + phase)
    u = 5.0 * np.sin(np.outer(t, rng.uniform(1.0, 3.0, size=nu)))
    return t, np.hstack([q, v]), u


def panda_friction(plant):
    """The friction of Gaz et al. on the Panda's 7 joints, none on its fingers."""
    n = plant.num_velocities()
    return drake_fdi.SigmoidFriction(
        amplitude=np.r_[[0.55, 0.87, 0.64, 1.28, 0.84, 0.30, 0.56], np.zeros(n - 7)],
        offset=np.r_[[0.04, 0.03, -0.05, 0.04, 0.03, -0.02, 0.004], np.zeros(n - 7)],
        steepness=np.r_[[5.1, 9.1, 10.1, 5.6, 8.3, 17.1, 10.3], np.ones(n - 7)],
    )


@pytest.fixture(params=["arm", "ur5", "panda"])
def robot(request, arm_plant):
    if request.param == "arm":
        return arm_plant, PAPER_FRICTION.for_plant(arm_plant)
    if request.param == "ur5":
        plant = add_ur5(DiagramBuilder())
        return plant, UR5_FRICTION.for_plant(plant)
    plant = panda()
    return plant, panda_friction(plant)


def residual(plant, model, log):
    t, x, u = log
    return EnergyBalance(plant, model).residual(t, x, u, window=1.0)


def test_save_load_round_trip_as_the_robots_ship(robot, tmp_path):
    """The arm, the UR5 and the Panda of example-robot-data with their massless links:
    a prior model saves and loads back to the same residual (1e-12 J), and the file
    holds no NaN."""
    plant, friction = robot
    model = EnergyModel.prior(plant, friction, mass_error=0.05, friction_error=-0.1)
    path = tmp_path / "model.json"
    model.save(path)
    text = path.read_text()
    assert "NaN" not in text and json.loads(text)["format"] == "drake_fdi.EnergyModel/2"
    loaded = EnergyModel.load(path, plant)
    log = smooth_log(plant)
    r, r_loaded = residual(plant, model, log), residual(plant, loaded, log)
    assert np.abs(r).max() > 0.1  # the log is not trivial
    assert np.abs(r_loaded - r).max() < 1e-12
    np.testing.assert_allclose(loaded.parameters(), model.parameters(), rtol=1e-14, atol=0)
    assert loaded.report == {"kind": "prior", "mass_error": 0.05, "friction_error": -0.1}


def test_massless_groups_round_trip(tmp_path):
    """A tool frame alone on a joint is a massless group: written as mass 0, com 0."""
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import RevoluteJoint, SpatialInertia

    plant = MultibodyPlant(0.0)
    link = plant.AddRigidBody("link", SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.2, 0.3))
    tip = plant.AddRigidBody("tip", SpatialInertia.Zero())
    plant.AddJoint(RevoluteJoint("j1", plant.world_frame(), link.body_frame(), [0, 1.0, 0]))
    plant.AddJoint(RevoluteJoint("j2", link.body_frame(), tip.body_frame(), [1.0, 0, 0]))
    plant.Finalize()
    model = EnergyModel.prior(plant, PAPER_FRICTION.for_plant(plant), mass_error=0.1)
    model.save(tmp_path / "m.json")
    entry = json.loads((tmp_path / "m.json").read_text())["bodies"]["tip"]
    assert entry["mass"] == 0.0 and entry["com"] == [0.0, 0.0, 0.0]
    loaded = EnergyModel.load(tmp_path / "m.json", plant)
    np.testing.assert_array_equal(loaded.parameters(), model.parameters())


def test_prior_scales_the_inertias_and_the_friction(arm_plant):
    model = EnergyModel.prior(arm_plant, PAPER_FRICTION, mass_error=0.05, friction_error=0.2)
    regressor = EnergyRegressor(arm_plant)
    np.testing.assert_allclose(model.parameters(), 1.05 * regressor.parameters(), rtol=1e-15)
    v = np.array([[0.3, -1.2]])
    np.testing.assert_allclose(
        model.friction.torque(v), 1.2 * PAPER_FRICTION.for_plant(arm_plant).torque(v), rtol=1e-15
    )
    same = EnergyModel.prior(arm_plant, PAPER_FRICTION)
    np.testing.assert_array_equal(same.parameters(), regressor.parameters())
    for name, options in (
        ("mass_error", {"mass_error": -1.0}),
        ("friction_error", {"friction_error": 1.0}),
        ("mass_error", {"mass_error": float("nan")}),
    ):
        with pytest.raises(ValueError, match=rf"^{name} must be"):
            EnergyModel.prior(arm_plant, PAPER_FRICTION, **options)
    with pytest.raises(ValueError, match="friction must be a friction model"):
        EnergyModel.prior(arm_plant, "paper")


def bad_file(tmp_path, arm_plant, change):
    data = EnergyModel.prior(arm_plant, PAPER_FRICTION).to_dict()
    change(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda d: d["bodies"]["link1"]["inertia_about_origin"].update(Ixx=-1.0),
            r"bodies\['link1'\] is not physically consistent: central inertia not positive "
            r"semi-definite",
        ),
        (
            lambda d: d["bodies"]["link2"].update(mass=-2.0),
            r"bodies\['link2'\] is not physically consistent: mass -2 <= 0",
        ),
        (
            lambda d: d["bodies"]["link2"].update(mass=0.0),
            r"bodies\['link2'\] is not physically consistent: mass 0 <= 0",
        ),
        (
            lambda d: d["bodies"]["link2"]["inertia_about_origin"].update(Izz=50.0),
            r"bodies\['link2'\] is not physically consistent: principal moments .* triangle",
        ),
        (lambda d: d.pop("friction"), r"model data has no 'friction'"),
        (lambda d: d.pop("bodies"), r"model data has no 'bodies'"),
        (
            lambda d: d["bodies"]["link1"].update(com=[0.0, 0.5]),
            r"bodies\['link1'\]\.com must be 3 finite numbers, got \[0\.0, 0\.5\]",
        ),
        (
            lambda d: d["bodies"]["link1"].update(com=[0.0, None, 0.0]),
            r"bodies\['link1'\]\.com must be 3 finite numbers",
        ),
        (lambda d: d["bodies"]["link1"].pop("mass"), r"bodies\['link1'\] has no 'mass'"),
        (
            lambda d: d["bodies"]["link1"]["inertia_about_origin"].pop("Iyz"),
            r"bodies\['link1'\]\.inertia_about_origin must give .*; missing \['Iyz'\]",
        ),
        (
            lambda d: d["bodies"]["link1"].update(welded=["tool0"]),
            r"bodies\['link1'\]\.welded is \['tool0'\], but the plant welds \[\] to 'link1'",
        ),
        (
            lambda d: d["bodies"].pop("link2"),
            r"model bodies do not match the plant's rigid groups: missing \['link2'\]",
        ),
        (lambda d: d.update(format="other"), r"model data must be a dict with format"),
        (lambda d: d["friction"].update(kind="magic"), r"'friction': friction kind must be"),
    ],
)
def test_a_bad_model_file_is_refused_naming_the_file_and_the_key(
    tmp_path, arm_plant, change, message
):
    path = bad_file(tmp_path, arm_plant, change)
    with pytest.raises(ValueError, match=rf"^model file '{path}': {message}"):
        EnergyModel.load(path, arm_plant)


def test_a_file_of_drake_fdi_0_3_still_loads(tmp_path):
    """Format 1 listed every moving body (a massless one with mass 0 and a NaN com):
    the welded bodies are composed into their group."""
    plant = add_ur5(DiagramBuilder())
    model = EnergyModel.prior(plant, UR5_FRICTION, mass_error=0.02)
    data = model.to_dict()
    bodies = {}
    for name, entry in data["bodies"].items():
        bodies[name] = {k: v for k, v in entry.items() if k != "welded"}
        for welded in entry["welded"]:
            bodies[welded] = {
                "mass": 0.0,
                "com": [float("nan")] * 3,
                "inertia_about_origin": dict.fromkeys(
                    ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz"), 0.0
                ),
            }
    old = {**data, "format": "drake_fdi.EnergyModel/1", "bodies": bodies}
    (tmp_path / "old.json").write_text(json.dumps(old))
    loaded = EnergyModel.load(tmp_path / "old.json", plant)
    np.testing.assert_allclose(loaded.parameters(), model.parameters(), rtol=1e-15)


def test_a_model_moves_to_the_same_robot_parsed_again():
    """resolve_model copies a model of one UR5 plant onto another by group name."""
    first, second = add_ur5(DiagramBuilder()), add_ur5(DiagramBuilder())
    model = EnergyModel.prior(first, UR5_FRICTION, mass_error=0.1)
    log = smooth_log(first)
    np.testing.assert_allclose(
        residual(second, model, log), residual(first, model, log), rtol=0, atol=1e-12
    )
