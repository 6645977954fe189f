"""ModelUncertainty: the ridge estimate's error covariance, its file form, the band the
sampled monitor draws from it, and the extrapolation a Diagnosis reports."""

import json

import numpy as np
import pytest

import drake_fdi
from drake_fdi import EnergyBalance, EnergyModel, EnergyRegressor, identify_energy_model
from drake_fdi.arm import PAPER_FRICTION
from drake_fdi.calibration import calibrate_threshold
from drake_fdi.config import MonitorConfig
from drake_fdi.diagnosis import Diagnosis
from drake_fdi.kernel import MonitorKernel
from drake_fdi.uncertainty import EXTRAPOLATING, ModelUncertainty, prior_deviations


def ridge_problem(seed=0, n=400):
    """A design of 6 columns, the last two weak and unexcited."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, 6)) * np.array([3.0, 2.0, 1.0, 0.3, 0.05, 0.0])
    return rng, a


def test_the_covariance_is_the_error_covariance_of_the_estimate_from_data_and_prior():
    """θ ~ N(θ₀, Σ₀), b = Aθ + ε: over 4000 draws the estimate θ₀ + P Aᵀ(b − Aθ₀)/σ²
    (what data and prior say of θ; windows not overlapping: T = Δ) errs with the
    covariance P, in strong and weak directions alike; P never exceeds the prior."""
    rng, a = ridge_problem()
    p = a.shape[1]
    theta0, sigma0, noise = np.ones(p), np.array([0.5, 0.2, 0.1, 0.3, 0.4, 0.2]), 0.05
    u = ModelUncertainty.of_fit(
        a,
        prior_deviation=sigma0,
        noise=noise,
        spacing=1.0,
        window=1.0,
        columns=range(p - 2),
        friction_joints=[0],
        velocity_tolerance=1e-3,
    )
    errors = []
    for _ in range(4000):
        theta = theta0 + sigma0 * rng.normal(size=p)
        b = a @ theta + noise * rng.normal(size=len(a))
        estimate = theta0 + u.covariance @ (a.T @ (b - a @ theta0)) / noise**2
        errors.append(estimate - theta)
    empirical = np.cov(np.array(errors).T)
    scale = np.sqrt(np.outer(np.diag(u.covariance), np.diag(u.covariance)))
    assert np.abs(empirical - u.covariance).max() / scale.max() < 0.06  # sampling: ~2 %
    np.testing.assert_allclose(np.diag(empirical), np.diag(u.covariance), rtol=0.08)
    # the unexcited direction keeps the prior's variance; the strong one is known
    assert abs(u.covariance[5, 5] - sigma0[5] ** 2) < 1e-12
    assert u.covariance[0, 0] < 1e-3 * sigma0[0] ** 2
    assert np.all(np.diag(u.covariance) <= sigma0**2 * (1 + 1e-12))
    # s of a row that leans only on the unexcited parameter: its prior deviation
    row = np.zeros(p)
    row[5] = 2.0
    assert u.deviation(row)[0] == pytest.approx(2.0 * sigma0[5], rel=1e-9)


def test_overlapping_windows_count_their_shared_noise():
    """Windows Δ = T/10 apart share each instant of data: the data weigh 10 × less (with
    a prior too wide to matter, P = σ² (T/Δ) (AᵀA)⁻¹)."""
    _, a = ridge_problem()
    a = a[:, :4]
    kwargs = dict(
        prior_deviation=np.full(4, 1e6),
        noise=0.1,
        columns=range(4),
        friction_joints=[],
        velocity_tolerance=1e-3,
        window=1.0,
    )
    apart = ModelUncertainty.of_fit(a, spacing=1.0, **kwargs).covariance
    overlapping = ModelUncertainty.of_fit(a, spacing=0.1, **kwargs).covariance
    np.testing.assert_allclose(apart, 0.01 * np.linalg.inv(a.T @ a), rtol=1e-6)
    np.testing.assert_allclose(overlapping, 10.0 * apart, rtol=1e-6)


def test_prior_deviations_scale_each_group_and_friction():
    theta0 = np.array([2.0, 0.4, 0.0, 0.0, 0.1, 0.1, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0])
    sigma = prior_deviations(theta0, 1, [1.5], [0.5], mass_error=0.1, friction_error=0.3)
    np.testing.assert_allclose(sigma[:2], [0.2, 0.04])
    np.testing.assert_allclose(sigma[2:4], [0.004, 0.004])  # 0.1 of the largest moment
    np.testing.assert_allclose(sigma[4:7], [0.01, 0.01, 0.002])
    np.testing.assert_allclose(sigma[7:10], [0.001] * 3)  # 0.1 of the largest moment of inertia
    np.testing.assert_allclose(sigma[10:], [0.45, 0.15])


def small_uncertainty(covariance=None):
    """One rigid group (10 columns) and one friction joint: p = 12."""
    return ModelUncertainty(
        columns=tuple(range(10)),
        friction_joints=(1,),
        velocity_tolerance=1e-3,
        window=1.0,
        covariance=np.diag(np.arange(1.0, 13.0)) if covariance is None else covariance,
    )


def test_the_file_form_round_trips_and_refuses_what_does_not_fit():
    u = small_uncertainty()
    back = ModelUncertainty.from_dict(u.to_dict(), num_parameters=20, nv=2)
    np.testing.assert_array_equal(back.covariance, u.covariance)
    assert (back.columns, back.friction_joints, back.window) == (tuple(range(10)), (1,), 1.0)
    data = u.to_dict()
    cases = {
        "uncertainty.columns must index the plant's 20 regressor columns, got [0, 25]": {
            "columns": [0, 25]
        },
        "uncertainty.friction_joints must be velocity indices < 2": {"friction_joints": [2]},
        "uncertainty.covariance must be a finite 12 x 12 matrix, got shape (3, 3)": {
            "covariance": np.eye(3).tolist()
        },
        "uncertainty.covariance must be symmetric with a diagonal >= 0": {
            "covariance": np.diag([1.0, -1.0, *[1.0] * 10]).tolist()
        },
        "uncertainty.window must be > 0, got 0": {"window": 0},
        "uncertainty.covariance must be a matrix of numbers": {"covariance": [[1, 2], [3]]},
    }
    for message, change in cases.items():
        with pytest.raises(ValueError) as e:
            ModelUncertainty.from_dict({**data, **change}, num_parameters=20, nv=2)
        assert str(e.value) == message
    with pytest.raises(ValueError, match=r"uncertainty: malformed \('covariance'\)"):
        ModelUncertainty.from_dict(
            {k: v for k, v in data.items() if k != "covariance"}, num_parameters=20, nv=2
        )


def test_a_diagnosis_says_when_the_run_extrapolated():
    assert not Diagnosis().extrapolating
    assert not Diagnosis(extrapolation=EXTRAPOLATING).extrapolating
    d = Diagnosis(extrapolation=6.28)
    assert d.extrapolating
    assert d.summary() == (
        "no fault detected; extrapolating: the model's predicted error reached 6.28 x the "
        "commissioned one (the band grew with it)"
    )
    assert Diagnosis.from_dict(d.to_dict()) == d


@pytest.fixture(scope="module")
def identified(arm_plant):
    """The arm identified from the paper's motion (masses 5 %, friction 20 % off)."""
    nominal = drake_fdi.simulate_arm(monitor=False)
    log = nominal.time, np.hstack([nominal["q"], nominal["v"]]), nominal["commanded_actuation"]
    prior = EnergyModel.prior(arm_plant, PAPER_FRICTION, mass_error=0.05, friction_error=0.2)
    return log, identify_energy_model(arm_plant, *log, prior=prior)


@pytest.mark.sim
def test_an_identified_model_carries_its_uncertainty_through_its_file(
    identified, arm_plant, tmp_path
):
    _, model = identified
    u = model.uncertainty
    assert u.size == 24 and u.covariance.shape == (24, 24)  # 2 groups x 10 + 2 x 2 friction
    assert u.window == 1.0 and u.friction_joints == (0, 1)
    model.save(tmp_path / "model.json")
    back = EnergyModel.load(tmp_path / "model.json", arm_plant).uncertainty
    np.testing.assert_allclose(
        back.covariance, u.covariance, rtol=1e-7, atol=1e-12 * u.covariance.max()
    )
    assert EnergyModel.prior(arm_plant, PAPER_FRICTION).uncertainty is None


@pytest.mark.sim
def test_the_monitors_band_is_the_offline_prediction_and_covers_the_model_error(
    identified, arm_plant
):
    """Identified on the paper's motion, the model meets a faster motion it was not
    identified on: along it the band's s (online, the kernel) is the offline
    prediction (on_log), it covers the model's own error (r_E of the identified model
    less the exact model's, noise-free) with 3 s, and the run says it extrapolated."""
    log, model = identified
    t, x, u = log
    calibration = calibrate_threshold(arm_plant, t, x, u, model=model, margin=1.5)
    s0 = calibration.model_error_covered
    assert s0 > 0
    trajectory = drake_fdi.Waypoints(
        times=[0, 2, 4, 6, 8, 10],
        positions=[[-1.5708, 0], [-0.2, 1.5], [-2.6, -1.2], [-0.6, 2.0], [-2.4, 0.3], [-1.5708, 0]],
    )
    other = drake_fdi.simulate_scenario(
        drake_fdi.Scenario(duration=10.0, trajectory=trajectory, monitored=False)
    )
    t2, x2, u2 = other.monitor_log()
    ends, s = model.uncertainty.on_log(EnergyRegressor(arm_plant), t2, x2)
    exact = EnergyModel.of_plant(arm_plant, PAPER_FRICTION)
    error = (
        EnergyBalance(arm_plant, model).residual(t2, x2, u2, window=1.0)
        - EnergyBalance(arm_plant, exact).residual(t2, x2, u2, window=1.0)
    )[np.searchsorted(t2, ends)]
    assert np.all(np.abs(error) <= 3 * s)
    assert (
        np.abs(error).max()
        > 2
        * np.abs(
            EnergyBalance(arm_plant, model).residual(t, x, u, window=1.0)
            - EnergyBalance(arm_plant, exact).residual(t, x, u, window=1.0)
        ).max()
    )  # the new motion shows more model error than the commissioning one
    assert s.max() > 2 * s0
    config = MonitorConfig(floor=calibration.floor, model_error_covered=s0, isolate=False)
    with_band = MonitorKernel(arm_plant, model, config=config).run(t2, x2, u2)
    without = MonitorKernel(
        arm_plant,
        model,
        config=MonitorConfig(floor=calibration.floor, model_error_sigmas=0.0, isolate=False),
    ).run(t2, x2, u2)
    k = np.searchsorted(with_band.time, ends)
    band = with_band.threshold[k] - without.threshold[k]
    np.testing.assert_allclose(band, 3.0 * np.maximum(s - s0, 0.0), atol=0.01 * s.max())
    kernel = MonitorKernel(arm_plant, model, config=config)
    run = kernel.run(t2, x2, u2)
    d = kernel.diagnosis(run.state)
    assert d.extrapolation == pytest.approx(s.max() / s0, rel=0.02)
    assert d.extrapolating
    assert kernel.health(run.state)["model_error"] == pytest.approx(s.max(), rel=0.02)
    # noise-free, the only error is the model's: the band keeps it inside (no alarm),
    # the floor alone does not (an alarm within the first window)
    assert not d.detected
    bare = MonitorKernel(
        arm_plant,
        model,
        config=MonitorConfig(floor=calibration.floor, model_error_sigmas=0.0, isolate=False),
    )
    alarm = bare.diagnosis(bare.run(t2, x2, u2).state)
    assert alarm.detected and alarm.detection_time < 1.0  # measured 0.97 s


def test_bad_fit_inputs_and_matrices_are_refused_by_name():
    _, a = ridge_problem()
    kwargs = dict(
        prior_deviation=np.ones(6),
        noise=0.1,
        spacing=1.0,
        window=1.0,
        columns=range(4),
        friction_joints=[0],
        velocity_tolerance=1e-3,
    )
    cases = {
        "noise must be > 0, got 0.0": {"noise": 0.0},
        "spacing must be a finite number, got nan": {"spacing": float("nan")},
        "prior_deviation must hold 6 finite values > 0 (one per column of a), got [1, 1]": {
            "prior_deviation": [1, 1]
        },
    }
    for message, change in cases.items():
        with pytest.raises(ValueError) as e:
            ModelUncertainty.of_fit(a, **{**kwargs, **change})
        assert str(e.value) == message
    with pytest.raises(ValueError, match=r"^uncertainty.covariance must be a finite 12 x 12"):
        small_uncertainty(np.full((4, 4), np.nan))


@pytest.mark.sim
def test_the_band_refuses_another_plants_uncertainty_and_survives_invalid_samples(
    identified, arm_plant
):
    (t, x, u), model = identified
    wrong = EnergyModel(
        plant=arm_plant,
        plant_context=model.plant_context,
        friction=model.friction,
        uncertainty=ModelUncertainty(
            columns=(0, 30),
            friction_joints=(0,),
            velocity_tolerance=1e-3,
            window=1.0,
            covariance=np.eye(4),
        ),
    )
    with pytest.raises(ValueError) as e:
        MonitorKernel(arm_plant, wrong)
    assert str(e.value) == (
        "model.uncertainty does not fit the plant: its columns must be < 20 and its friction "
        "joints < 2"
    )
    # NaN measurements for 0.5 s: flagged, then monitoring (and the band) resume
    x = x.copy()
    x[(t > 6.0) & (t < 6.5)] = np.nan
    calibration = calibrate_threshold(arm_plant, *identified[0], model=model, margin=1.5)
    config = MonitorConfig(
        floor=calibration.floor, model_error_covered=calibration.model_error_covered
    )
    kernel = MonitorKernel(arm_plant, model, config=config)
    run = kernel.run(t, x, u)
    d = kernel.diagnosis(run.state)
    assert d.interruptions == 1 and not d.detected
    assert 0.49 < d.invalid_time < 0.51
    late = run.time > 8.0
    assert np.all(np.isfinite(run.threshold[late]))
    assert d.extrapolation == pytest.approx(1.0, abs=0.05)  # the calibration's own motion


def model_with_uncertainty(arm_plant):
    """The arm's prior model (masses 5 %, friction 20 % off) with the uncertainty of a
    fit on random windows: P ⪯ Σ₀, Σ₀ stated."""
    errors = {"mass_error": 0.05, "friction_error": 0.2}
    model = EnergyModel.prior(arm_plant, PAPER_FRICTION, **errors)
    theta0 = np.r_[EnergyRegressor(arm_plant).parameters(model.plant_context), np.zeros(4)]
    friction = model.friction.for_plant(arm_plant)
    sigma0 = prior_deviations(theta0, 2, friction.coulomb, friction.viscous, **errors)
    a = np.random.default_rng(0).normal(size=(200, 24)) * np.r_[np.ones(12), np.zeros(12)]
    model.uncertainty = ModelUncertainty.of_fit(
        a,
        prior_deviation=sigma0,
        noise=0.1,
        spacing=0.1,
        window=1.0,
        columns=range(20),
        friction_joints=[0, 1],
        velocity_tolerance=1e-3,
    )
    model.report = {"kind": "identified", "prior_model": model.report}
    return model, sigma0


def test_a_model_files_covariance_is_a_covariance_bounded_by_the_prior(arm_plant, tmp_path):
    """Issue 30: a negative eigenvalue, 1e300 I (a 20 % loss then went undetected: the
    band swallowed it), a P wider than its prior, repeated columns — all loaded. Each is
    refused naming the file and the field, for every command (they load through
    EnergyModel.from_dict: analyze, calibrate and monitor by --model, simulate by a
    Scenario's model.identified)."""
    from drake_fdi.cli import CliError
    from drake_fdi.cli._logs import load_model

    model, sigma0 = model_with_uncertainty(arm_plant)
    path = tmp_path / "model.json"
    model.save(path)
    back = EnergyModel.load(path, arm_plant).uncertainty  # as written: loads
    np.testing.assert_allclose(back.prior_deviation, sigma0, rtol=1e-15)
    good = json.loads(path.read_text())
    p0 = np.array(good["uncertainty"]["covariance"])
    indefinite = np.diag(np.diag(p0))
    indefinite[0, 1] = indefinite[1, 0] = 2 * np.sqrt(p0[0, 0] * p0[1, 1])
    values = np.linalg.eigvalsh(indefinite)
    bounded = "uncertainty.covariance exceeds the prior that bounds it"
    largest = "the largest eigenvalue of Σ0^-1/2 P Σ0^-1/2 is"
    never = "more than 1 (the posterior is never wider than the prior)"
    shuffled = [*range(9), *range(10, 20), 9]  # the columns, out of their groups
    # the most prior a file may state: 10 x 5 % of the largest mass, first moment, inertia
    pis = np.abs(EnergyRegressor(arm_plant).parameters(model.plant_context)).reshape(2, 10)
    kinds = [pis[:, 0].max()] + [pis[:, 1:4].max()] * 3 + [pis[:, 4:].max()] * 6
    most = np.r_[0.5 * np.array(kinds * 2), [1e6] * 4]
    cases = [
        (
            {"covariance": indefinite.tolist()},
            "uncertainty.covariance must be positive semi-definite; its smallest eigenvalue "
            f"is {values[0]:.3g} (its largest {values[-1]:.3g})",
        ),
        (
            {"covariance": (1e300 * np.eye(24)).tolist()},
            f"{bounded} (the prior_deviation it holds): {largest} "
            f"{1e300 / sigma0.min() ** 2:.3g}, {never}",
        ),
        (
            {"covariance": (4.0 * np.diag(sigma0**2)).tolist()},
            f"{bounded} (the prior_deviation it holds): {largest} 4, {never}",
        ),
        (  # a file without its prior (before 0.4): the model's own, 10 x
            {"covariance": (1e300 * np.eye(24)).tolist(), "prior_deviation": None},
            f"{bounded} (none stated: the most plausible one): {largest} "
            f"{1e300 / most.min() ** 2:.3g}, {never}",
        ),
        (
            {"covariance": np.diag(4 * most**2).tolist(), "prior_deviation": None},
            f"{bounded} (none stated: the most plausible one): {largest} 4, {never}",
        ),
        (
            {"prior_deviation": (1e150 * np.ones(24)).tolist()},
            "uncertainty.prior_deviation[0] is 1e+150, more than the plausible "
            f"{most[0]:.3g} (10 x the stated mass error x the model's largest parameter "
            "of its kind; 1e+06 for a friction coefficient)",
        ),
        (
            {"columns": [0] * 20},
            "uncertainty.columns must not repeat an entry; 0 is given 20 times",
        ),
        (
            {"columns": shuffled},
            "uncertainty.columns must be whole rigid groups (10 consecutive regressor columns "
            f"from a multiple of 10 each), got {shuffled}",
        ),
    ]
    for change, message in cases:
        data = json.loads(path.read_text())
        data["uncertainty"].update(change)
        if data["uncertainty"].get("prior_deviation", 0) is None:
            del data["uncertainty"]["prior_deviation"]
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps(data))
        with pytest.raises(ValueError) as e:
            EnergyModel.load(bad, arm_plant)
        assert str(e.value) == f"model file {str(bad)!r}: {message}"
        with pytest.raises(CliError) as e:
            load_model(bad, arm_plant, None)
        assert str(e.value) == f"--model {str(bad)!r}: {message}"
