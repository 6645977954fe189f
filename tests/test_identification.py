"""identify_energy_model: the fit, its report, priors, bad logs; the arm, the UR5, the Panda."""

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

import drake_fdi
from drake_fdi import EnergyBalance, EnergyModel, EnergyRegressor, identify_energy_model
from drake_fdi.arm import ARM_INITIAL_POSITION, PAPER_FRICTION, paper_trajectory
from drake_fdi.calibration import calibrate_threshold
from drake_fdi.identification import inconsistent_bodies
from drake_fdi.model import scaled_inertia_context
from drake_fdi.offline import analyze_log
from robots import UR5_FRICTION, UR5_GAINS, add_ur5, ur5_trajectory


def log_of(result):
    return result.time, np.hstack([result["q"], result["v"]]), result["commanded_actuation"]


@pytest.fixture(scope="module")
def arm_identification(arm_plant):
    """Masses 5 % and friction 20 % off; identified from one nominal 20 s run."""
    nominal = drake_fdi.simulate_arm(monitor=False)
    prior = EnergyModel.prior(arm_plant, PAPER_FRICTION, mass_error=0.05, friction_error=0.2)
    model = identify_energy_model(arm_plant, *log_of(nominal), prior=prior)
    return nominal, prior, model


def window_ends(t, report):
    """The samples where the report's windows end (every stride-th after one window)."""
    return np.flatnonzero(t - t[0] >= report["window"] - 1e-12)[:: report["stride"]]


def test_arm_identification_recovers_what_is_identifiable(arm_identification, arm_plant):
    nominal, prior, model = arm_identification
    regressor = EnergyRegressor(arm_plant)
    _, x, _ = log_of(nominal)
    true = regressor.energy(x, regressor.parameters())
    span = true.max() - true.min()
    for context, limit in ((model.plant_context, 1e-3), (prior.plant_context, None)):
        error = regressor.energy(x, regressor.parameters(context)) - true
        error = np.abs(error - error.mean()).max() / span  # up to a constant
        if limit is None:
            assert error > 0.01  # the prior was off
        else:
            assert error < limit  # measured 2.2e-7
    v = np.linspace(-2.0, 2.0, 401)[:, None] * np.ones((1, 2))
    true_friction = PAPER_FRICTION.for_size(2).torque(v)
    assert (
        np.abs(model.friction.torque(v) - true_friction).max() < 0.02 * np.abs(true_friction).max()
    )  # measured 3.1e-5
    assert not inconsistent_bodies(regressor, regressor.parameters(model.plant_context))


def test_the_report_describes_the_returned_model(arm_identification, arm_plant):
    """report["fit"] is the returned model's residual through EnergyBalance on the log's
    windows; each fold's held-out figures are its fold model's residual, through
    EnergyBalance too (the identification's A θ − b is the same kernel), on the windows
    wholly inside the other fold's blocks; "heldout" pools them; "prior" is the prior's."""
    nominal, prior, model = arm_identification
    t, x, u = log_of(nominal)
    report = model.report
    ends = window_ends(t, report)
    assert len(ends) == report["windows"] == report["fit"]["windows"]
    for key, which in (("fit", model), ("prior", prior)):
        r = EnergyBalance(arm_plant, which).residual(t, x, u, window=1.0)[ends]
        np.testing.assert_allclose(report[key]["std"], np.std(r), rtol=1e-12)
        np.testing.assert_allclose(report[key]["max"], np.abs(r).max(), rtol=1e-12)
    start = t[ends] - 1.0
    block = np.floor((t[ends] - t[0]) / report["block"])
    inside = np.floor((start - t[0]) / report["block"]) == block
    pooled = []
    for f, fold_model in enumerate(model.folds):
        test = inside & (block % 2 == 1 - f)  # fold f was fitted on blocks of parity f
        r = EnergyBalance(arm_plant, fold_model).residual(t, x, u, window=1.0)[ends][test]
        pooled.append(r)
        fold = report["folds"][f]
        assert fold["heldout_windows"] == test.sum()
        np.testing.assert_allclose(fold["heldout_std"], np.std(r), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(fold["heldout_max"], np.abs(r).max(), rtol=1e-6, atol=1e-9)
    pooled = np.concatenate(pooled)
    np.testing.assert_allclose(report["heldout"]["std"], np.std(pooled), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(report["heldout"]["max"], np.abs(pooled).max(), rtol=1e-6)
    assert report["kind"] == "identified"
    assert report["prior_model"] == {"kind": "prior", "mass_error": 0.05, "friction_error": 0.2}
    # Measured: fit std 2.6e-5 J, held out 9.7e-5 J, prior 2.1 J.
    assert report["fit"]["std"] < report["heldout"]["std"] < 1e-3 < 1.0 < report["prior"]["std"]


def test_cross_validation_picks_a_finite_regularization_that_beats_the_prior(arm_identification):
    _, _, model = arm_identification
    report = model.report
    grid = report["regularization_grid"]
    assert 0 < report["regularization"] < grid[-1]
    for fold in report["folds"]:
        assert fold["heldout_std"] < 0.01 * fold["prior_heldout_std"]
        assert fold["heldout_max"] < 0.01 * fold["prior_heldout_max"]
    # The ridge fit left the planar arm's out-of-plane inertias inconsistent; the
    # constrained optimum moves them (no column of the log excites them): the residual
    # stays what it was (measured +0.02 %).
    consistency = report["consistency"]
    assert set(consistency["inconsistent_in_ridge_fit"]) == {"link1", "link2"}
    assert abs(consistency["residual_rms_increase"]) < 0.01


def test_the_report_says_which_directions_the_paper_trajectory_excites(arm_identification):
    """A planar 2R arm in a vertical plane has 6 base inertial parameters (MX1 + m2 l1,
    MY1, ZZ1 + m2 l1², MX2, MY2, ZZ2) and here 4 friction ones: rank 10 of 24; link1's
    mass and every out-of-plane parameter stay at the prior; m2, MX1 and ZZ1 are known
    only together."""
    _, _, model = arm_identification
    excitation = model.report["excitation"]
    assert excitation["rank"] == 10 and excitation["parameters"] == 24
    singular = np.array(excitation["singular_values"])
    assert singular[9] > 1e-2 * singular[0] and singular[10] < 1e-12 * singular[0]
    assert 10 < excitation["condition_number"] < 100  # measured 35
    link1, link2 = excitation["groups"]["link1"], excitation["groups"]["link2"]
    out_of_plane = {"mcz", "Ixx", "Iyy", "Ixy", "Ixz", "Iyz"}
    assert set(link1["prior"]) == out_of_plane | {"m"} and link1["identified"] == ["mcy"]
    assert set(link1["combinations"]) == {"mcx", "Izz"}
    assert set(link2["prior"]) == out_of_plane
    assert set(link2["identified"]) == {"mcx", "mcy", "Izz"} and link2["combinations"] == ["m"]
    for name in ("mcx", "Izz"):  # MX1 + m2 l1 and ZZ1 + m2 l1²: two thirds each
        assert abs(link1["data_weight"][name] - 2 / 3) < 1e-3
    for joint in ("J1", "J2"):
        assert excitation["friction"][joint]["identified"] == ["coulomb", "viscous"]
    assert abs(excitation["effective_parameters"] - 10) < 0.01


def test_a_prior_context_gives_the_same_model_as_the_prior_model(arm_identification, arm_plant):
    nominal, prior, model = arm_identification
    again = identify_energy_model(
        arm_plant,
        *log_of(nominal),
        friction=PAPER_FRICTION.scaled(1.2),
        prior=scaled_inertia_context(arm_plant, 1.05),
    )
    np.testing.assert_allclose(again.parameters(), model.parameters(), rtol=1e-12)
    assert again.report["fit"] == model.report["fit"]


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


def test_identified_model_file_round_trip(arm_identification, arm_plant, tmp_path):
    nominal, _, model = arm_identification
    model.save(tmp_path / "model.json")
    loaded = EnergyModel.load(tmp_path / "model.json", arm_plant)
    t, x, u = log_of(nominal)
    r = [EnergyBalance(arm_plant, m).residual(t, x, u, window=1.0) for m in (model, loaded)]
    assert np.abs(r[1] - r[0]).max() < 1e-12
    v = np.array([[0.3, -1.1]])
    np.testing.assert_allclose(loaded.friction.torque(v), model.friction.torque(v), rtol=1e-12)
    assert loaded.report["folds"] == model.report["folds"]
    assert loaded.report["excitation"]["rank"] == 10


def test_identification_rejects_bad_arguments(arm_plant):
    t = np.linspace(0, 1, 101)
    x, u = np.zeros((101, 4)), np.zeros((101, 2))
    with pytest.raises(ValueError, match=r"the log must span well over one window"):
        identify_energy_model(arm_plant, t, x, u, friction=PAPER_FRICTION)
    with pytest.raises(
        ValueError,
        match=r"^block must be at least the window \(a cross-validation block holds whole "
        r"windows\): window = 1 s, got block = 0.5$",
    ):
        identify_energy_model(arm_plant, t, x, u, friction=PAPER_FRICTION, block=0.5)
    with pytest.raises(ValueError, match="stride must be an integer >= 1"):
        identify_energy_model(arm_plant, t, x, u, friction=PAPER_FRICTION, stride=0)
    with pytest.raises(ValueError, match=r"x must be finite \(and not absurd\); sample 3"):
        bad = x.copy()
        bad[3, 0] = np.nan
        identify_energy_model(arm_plant, t, bad, u, friction=PAPER_FRICTION)
    with pytest.raises(ValueError, match=r"^friction: give the prior friction model"):
        identify_energy_model(arm_plant, t, x, u)
    prior = EnergyModel.prior(arm_plant, PAPER_FRICTION)
    with pytest.raises(ValueError, match=r"^friction: the prior EnergyModel carries"):
        identify_energy_model(arm_plant, t, x, u, friction=PAPER_FRICTION, prior=prior)
    with pytest.raises(ValueError, match=r"^prior must be an EnergyModel .* got str"):
        identify_energy_model(arm_plant, t, x, u, friction=PAPER_FRICTION, prior="urdf")
    inconsistent = arm_plant.CreateDefaultContext()
    EnergyRegressor(arm_plant).set_parameters(
        inconsistent, np.tile([1.0, 0, 0, 0, 0.1, 0.1, 5.0, 0, 0, 0], 2)
    )
    with pytest.raises(ValueError, match=r"^prior: the prior inertias are not physically"):
        identify_energy_model(arm_plant, t, x, u, friction=PAPER_FRICTION, prior=inconsistent)


def test_a_log_at_rest_says_the_robot_must_move(arm_plant):
    t = np.arange(0.0, 10.0, 1e-2)
    x = np.tile(np.r_[ARM_INITIAL_POSITION, 0.0, 0.0], (len(t), 1))
    u = np.zeros((len(t), 2))
    with pytest.raises(ValueError, match=r"^x: the robot does not move in the log"):
        identify_energy_model(arm_plant, t, x, u, friction=PAPER_FRICTION)


def simulate_ur5_log(trajectory, duration, faults=()):
    builder = DiagramBuilder()
    plant = add_ur5(builder)
    handles = drake_fdi.build_tracking_diagram(
        builder,
        plant,
        trajectory=trajectory,
        gains=UR5_GAINS,
        friction=UR5_FRICTION,
        faults=faults,
        monitor=False,
    )
    return log_of(handles.simulate(duration))


@pytest.mark.sim
def test_ur5_as_it_ships_identify_save_load_detect(tmp_path):
    """Issue 16: the UR5 of example-robot-data with its massless ee_link and tool0:
    identified (no negative mass), saved and loaded (same residual), calibrated on a
    second run and then seeing a 10 % loss of efficiency within 20 ms, K within 1 %."""
    plant = add_ur5(DiagramBuilder())
    nominal = simulate_ur5_log(ur5_trajectory(), 10.0)
    prior = EnergyModel.prior(plant, UR5_FRICTION, mass_error=0.05, friction_error=0.2)
    model = identify_energy_model(plant, *nominal, prior=prior)
    regressor = EnergyRegressor(plant)
    assert len(regressor.groups) == 6
    assert not inconsistent_bodies(regressor, model.parameters())
    assert model.report["fit"]["std"] < 1e-4 < 0.5 < model.report["prior"]["std"]  # 1e-5, 0.67
    model.save(tmp_path / "model.json")
    loaded = EnergyModel.load(tmp_path / "model.json", plant)
    r = [EnergyBalance(plant, m).residual(*nominal, window=1.0) for m in (model, loaded)]
    assert np.abs(r[1] - r[0]).max() < 1e-12
    calibration = calibrate_threshold(plant, *nominal, model=loaded, margin=1.5)
    assert calibration.floor < 0.01  # measured 0.7 mJ (the prior's band: joules)
    fault = drake_fdi.LossOfEfficiency(1, 0.10, 5.0)
    faulty = simulate_ur5_log(ur5_trajectory(), 6.0, faults=[fault])
    diagnosis = analyze_log(plant, *faulty, model=loaded, threshold=calibration).diagnosis
    assert 5.0 < diagnosis.detection_time < 5.02  # measured 2 ms
    label = "shoulder_lift_joint-f2"
    k = dict(zip(diagnosis.labels, diagnosis.magnitude, strict=True))[label]
    assert abs(k - 0.10) < 0.001


@pytest.mark.slow
def test_real_panda_run_identification():
    """The shared Panda run (slow: ~15 s): measured held-out std 0.18-0.23 J, max
    0.64-0.75 J per fold (0.21 J / 0.75 J pooled), against 1.7-2.3 J and 3.9-4.8 J with
    the URDF and Gaz friction."""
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
    report = result["model"].report
    for fold in report["folds"]:
        assert fold["heldout_std"] < 0.3 and fold["heldout_max"] < 1.0
        assert fold["heldout_std"] < 0.2 * fold["prior_heldout_std"]
    assert report["heldout"]["std"] < 0.25 and report["fit"]["std"] < 0.06
    assert report["excitation"]["rank"] == 57


@pytest.mark.sim
def test_the_momentum_balance_closes_on_the_true_model(arm_plant):
    """Δp − Δ∫∂L/∂q = Δ∫(Bu − τ_F) per joint and window, with the exact inertias and
    friction: to the quadrature's error (5e-4 N m s against up to 73 measured)."""
    from drake_fdi.identification import momentum_window_matrix

    t, x, u = log_of(drake_fdi.simulate_arm(monitor=False, duration=6.0))
    regressor = EnergyRegressor(arm_plant)
    truth = EnergyModel.of_plant(arm_plant, PAPER_FRICTION)
    pi = regressor.parameters(truth.plant_context)
    ends = np.flatnonzero(t - t[0] >= 1.0)[::5]
    a, b = momentum_window_matrix(
        regressor,
        t,
        x,
        window=1.0,
        joints=[0, 1],
        velocity_tolerance=PAPER_FRICTION.velocity_tolerance,
        columns=np.arange(len(pi)),
        ends=ends,
        supplied_torque=EnergyBalance(arm_plant, truth).supplied_torque(x, u),
    )
    assert a.shape == (len(ends), 2, 24) and b.shape == (len(ends), 2)
    residual = np.einsum("wjp,p->wj", a, np.concatenate([pi, np.zeros(4)])) - b
    assert np.all(np.abs(residual).max(axis=0) < 2e-3)  # measured 5.4e-4, 3.6e-4
    assert np.abs(b).max() > 10.0
    # a friction correction of joint 0 shows in joint 0's equation alone
    np.testing.assert_allclose(a[:, 1, 20], 0.0)
    np.testing.assert_allclose(a[:, 1, 22], 0.0)
    assert np.abs(a[:, 0, 20]).max() > 0.5


@pytest.mark.sim
def test_energy_and_momentum_identification_pins_the_model_joint_by_joint(
    arm_identification, arm_plant
):
    """The arm identified from both balances: the momentum equations' held-out residual
    falls 1e4-fold below the prior's, the mass matrix is the true one, and the design is
    better conditioned than the energy balance's alone."""
    from drake_fdi._lagrangian import Lagrangian

    nominal, prior, energy_only = arm_identification
    both = identify_energy_model(
        arm_plant, *log_of(nominal), prior=prior, balances=("energy", "momentum")
    )
    report = both.report
    assert report["balances"] == ["energy", "momentum"]
    assert energy_only.report["balances"] == ["energy"] and "momentum" not in energy_only.report
    momentum = report["momentum"]
    assert np.all(
        np.array(momentum["heldout_std_by_joint"])
        < 1e-3 * np.array(momentum["prior_heldout_std_by_joint"])
    )  # measured 1.7e-4 and 7.3e-5 N m s against 2.4 and 0.89
    assert momentum["equations"] == 2 * report["windows"] and all(momentum["weights"])
    cond = report["excitation"]["condition_number"]
    assert cond < 0.6 * energy_only.report["excitation"]["condition_number"]  # 15 vs 35
    q = log_of(nominal)[1][::20, :2]
    truth = Lagrangian(arm_plant, arm_plant.CreateDefaultContext()).mass_matrix(q)
    mass = Lagrangian(arm_plant, both.plant_context).mass_matrix(q)
    error = np.linalg.norm(mass - truth, axis=(1, 2)) / np.linalg.norm(truth, axis=(1, 2))
    assert error.max() < 1e-4  # measured 6.4e-6
    assert report["heldout"]["std"] < 2 * energy_only.report["heldout"]["std"]
    with pytest.raises(ValueError, match=r"^balances must be \('energy',\) or \('energy', "):
        identify_energy_model(arm_plant, *log_of(nominal), prior=prior, balances=("momentum",))


@pytest.mark.sim
def test_a_model_identified_from_both_balances_saves_and_loads(
    arm_identification, arm_plant, tmp_path
):
    nominal, prior, _ = arm_identification
    both = identify_energy_model(
        arm_plant, *log_of(nominal), prior=prior, balances=("energy", "momentum")
    )
    both.save(tmp_path / "model.json")
    back = EnergyModel.load(tmp_path / "model.json", arm_plant)
    assert back.report["momentum"]["weights"] == pytest.approx(both.report["momentum"]["weights"])
    np.testing.assert_allclose(
        back.uncertainty.covariance, both.uncertainty.covariance, rtol=1e-6, atol=1e-15
    )


def test_identify_fits_the_momentum_balance_on_the_command_line(tmp_path, capsys):
    import json

    from synthetic_logs import arm_log, write_npz

    from drake_fdi.cli import main

    log = write_npz(tmp_path / "log.npz", *arm_log(duration=12.0))
    out = tmp_path / "model"
    argv = ["identify", str(log), "--prior-mass-error", "0.05", "--out", str(out)]
    assert main([*argv, "--balances", "energy,momentum"]) == 0
    lines = capsys.readouterr().out.splitlines()
    report = json.loads((out / "identification.json").read_text())
    assert report["balances"] == ["energy", "momentum"]
    held = report["momentum"]["heldout_std_by_joint"]
    prior = report["momentum"]["prior_heldout_std_by_joint"]
    assert all(h < 0.05 * p for h, p in zip(held, prior, strict=True))
    assert any(
        line.startswith("momentum balance: held-out residual std per joint [") for line in lines
    )
    assert main([*argv, "--balances", "momentum", "--out", str(tmp_path / "m2")]) == 2
    assert "--balances: invalid choice: 'momentum'" in capsys.readouterr().err


def test_identify_names_both_flags_when_the_block_is_shorter_than_the_window(tmp_path, capsys):
    from synthetic_logs import arm_log, write_npz

    from drake_fdi.cli import main

    log = write_npz(tmp_path / "log.npz", *arm_log(duration=3.0))
    assert main(["identify", str(log), "--window", "100", "--out", str(tmp_path / "m")]) == 2
    assert capsys.readouterr().err == (
        "drake-fdi: error: --block 2 must be at least --window 100 (a cross-validation block "
        "holds whole windows)\n"
    )
