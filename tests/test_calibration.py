"""Calibration on bad data (issue 21, item 3): a log at rest calibrates nothing, and says so."""

import numpy as np
import pytest
from synthetic_logs import arm_log, arm_plant_from_urdf, write_npz

from drake_fdi.arm import PAPER_FRICTION
from drake_fdi.calibration import (
    MIN_RMS_SPEED,
    calibrate_observer_thresholds,
    calibrate_threshold,
    require_motion,
)
from drake_fdi.cli import main

AT_REST = (
    r"the robot must move in a calibration log: its RMS joint speed is 0 rad/s, at least "
    r"0.01 rad/s is needed \(at rest the energy balance holds whatever the model's error, so "
    r"the log tells nothing about it\)$"
)


@pytest.fixture(scope="module")
def plant():
    return arm_plant_from_urdf()


@pytest.fixture(scope="module")
def friction(plant):
    return PAPER_FRICTION.for_plant(plant)


@pytest.fixture(scope="module")
def at_rest(plant):
    return arm_log(plant, duration=3.0, amplitude=(0.0, 0.0))


@pytest.fixture(scope="module")
def moving(plant):
    return arm_log(plant, duration=3.0)


def test_a_log_at_rest_is_refused_not_calibrated_to_zero(plant, friction, at_rest):
    with pytest.raises(ValueError, match="^calibrate_threshold: " + AT_REST):
        calibrate_threshold(plant, *at_rest, model=friction)
    with pytest.raises(ValueError, match="^calibrate_observer_thresholds: " + AT_REST):
        calibrate_observer_thresholds(plant, *at_rest, model=friction)


def test_a_log_that_barely_moves_is_refused_with_its_speed(plant, friction):
    slow = arm_log(plant, duration=3.0, amplitude=(0.004, 0.0))
    with pytest.raises(ValueError, match=r"its RMS joint speed is 0.00\d+ rad/s, at least 0.01"):
        calibrate_threshold(plant, *slow, model=friction)


def test_a_moving_log_calibrates_a_band_above_zero(plant, friction, moving):
    assert MIN_RMS_SPEED == 0.01
    t, x, _ = moving
    rms = require_motion(t, x, 2, who="test")
    v = x[:, 2:]
    assert rms == pytest.approx(np.sqrt(np.mean(np.sum(v**2, axis=1))), rel=1e-3)
    calibration = calibrate_threshold(plant, *moving, model=friction, margin=1.5)
    assert 0.0 < calibration.floor < 1e-3  # an exact model: the discretization's error
    assert calibration.floor == pytest.approx(1.5 * calibration.covered)
    assert calibration.false_alarm_rate == 0.0 and calibration.describe_rate() == ""


def test_a_residual_of_zero_on_a_moving_log_is_refused(plant, friction, moving, monkeypatch):
    from drake_fdi.energy import EnergyBalance

    monkeypatch.setattr(EnergyBalance, "residual", lambda self, t, x, u, window: 0.0 * t)
    with pytest.raises(
        ValueError, match=r"calibrate_threshold: the energy residual is 0 on the whole log"
    ):
        calibrate_threshold(plant, *moving, model=friction)


def test_a_bad_calibration_log_names_the_array(plant, friction, moving):
    t, x, u = moving
    x = x.copy()
    x[7, 3] = np.nan
    with pytest.raises(ValueError, match=r"x must be finite \(and not absurd\); sample 7"):
        calibrate_threshold(plant, t, x, u, model=friction)


def test_identify_on_a_log_at_rest_is_a_clear_error(tmp_path, at_rest, capsys):
    log = write_npz(tmp_path / "log.npz", *arm_log(duration=6.0, amplitude=(0.0, 0.0)))
    assert main(["identify", str(log), "--out", str(tmp_path / "model")]) == 2
    assert capsys.readouterr().err == (
        f"drake-fdi: error: LOG {str(log)!r}: the robot must move in the log: its RMS joint "
        "speed is 0 rad/s, at least 0.01 rad/s is needed (at rest the energy balance holds "
        "whatever the model's error, so the log tells nothing about it)\n"
    )
    assert not (tmp_path / "model").exists()  # the command made it; nothing left


def test_analyze_calibrated_on_a_log_at_rest_is_a_clear_error(tmp_path, at_rest, moving, capsys):
    nominal = write_npz(tmp_path / "nominal.npz", *at_rest)
    log = write_npz(tmp_path / "log.npz", *moving)
    argv = ["analyze", str(log), "--calibrate", str(nominal), "--out", str(tmp_path / "a")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(
        f"drake-fdi: error: --calibrate {str(nominal)!r}: the robot must move in a "
        "calibration log: its RMS joint speed is 0 rad/s"
    )
    assert err.count("\n") == 1


def test_lost_samples_do_not_count_toward_the_motion(moving):
    t, x, _ = moving
    rms = require_motion(t, x, 2, who="test")
    lost = x.copy()
    lost[100:200] = np.nan
    assert require_motion(t, lost, 2, who="test") == pytest.approx(rms, rel=0.05)
    lost[:] = np.nan
    with pytest.raises(
        ValueError, match=r"^test: the robot must move in .*: its RMS joint speed is 0"
    ):
        require_motion(t, lost, 2, who="test", what="the log")


def test_observer_bands_envelope_the_residual_and_follow_the_motion(plant, friction, moving):
    """A model with 10 % too much inertia and friction: r_i grows with the torque and the
    speed. The band is the tightest th + a|q̇| + b|Bu| above |r| (× the margin), so it
    holds on the log, is tighter than the constant threshold on average, and at its
    tightest is far below it."""
    from drake_fdi.calibration import _observer_log, calibrate_observer_bands
    from drake_fdi.model import EnergyModel

    wrong = EnergyModel.prior(plant, friction, mass_error=0.1, friction_error=0.1)
    bands = calibrate_observer_bands(plant, *moving, model=wrong, margin=1.5)
    constant = np.array(calibrate_observer_thresholds(plant, *moving, model=wrong, margin=1.5))
    _, xs, torque, r = _observer_log(plant, *moving, wrong, None, None, who="test")
    band = (
        np.array(bands.thresholds)
        + np.array(bands.speed_gains) * np.abs(xs[:, 2:])
        + np.array(bands.torque_gains) * np.abs(torque)
    )
    assert np.all(band >= 1.5 * r - 1e-9)  # the envelope, with the margin
    assert np.all(band.max(axis=0) <= constant * 1.02)  # at most the constant, here
    # measured: mean 0.80 / 0.71 and least 0.28 / 0.45 of the constant thresholds
    assert np.all(band.mean(axis=0) < 0.85 * constant)
    assert np.all(band.min(axis=0) < 0.5 * constant)
    assert any(bands.speed_gains) or any(bands.torque_gains)
    assert bands.observer_fields()["joint_thresholds"] == list(bands.thresholds)


def test_the_isolator_noise_floor_is_the_largest_span_mean_square_increment(plant, friction):
    """With a model 10 % off, the fault energy W drifts along the motion: the floor is
    the largest 1 s mean of ΔW² at the isolator's 1/128 s instants, recomputed here from
    the kernel's W, and grows with the model's error."""
    from drake_fdi.calibration import calibrate_isolator_noise
    from drake_fdi.model import EnergyModel
    from drake_fdi.offline import monitor_of_log

    log = arm_log(plant, duration=3.0)
    wrong = EnergyModel.prior(plant, friction, mass_error=0.1, friction_error=0.1)
    floor = calibrate_isolator_noise(plant, *log, model=wrong, span=1.0)
    run = monitor_of_log(plant, model=wrong).run(*log)
    h = 1 / 128
    instants = np.arange(log[0][0] + h, log[0][-1], h)
    squares = np.diff(np.interp(instants, run.time, run.fault_energy)) ** 2
    means = np.convolve(squares, np.full(128, 1 / 128), mode="valid")
    assert floor == pytest.approx(means.max(), rel=1e-12) and floor > 0
    smaller = EnergyModel.prior(plant, friction, mass_error=0.02, friction_error=0.02)
    assert calibrate_isolator_noise(plant, *log, model=smaller, span=1.0) < 0.2 * floor
    with pytest.raises(ValueError, match=r"the log spans 2.999 s, shorter than span = 5 s"):
        calibrate_isolator_noise(plant, *log, model=wrong, span=5.0)


# --- thresholds from a stated false-alarm rate (issue 26, item 1) ---------------------


def _traces(rng, runs, *, tail="t3", duration=10.0, h=1 / 256):
    """Nominal residual traces of one motion: a deterministic model error along it plus
    a window (1 s) of integrated sensing noise, heavy-tailed (t, 3 dof) or Gaussian."""
    t = np.arange(0.0, duration, h)
    d = 0.01 * np.sin(2 * np.pi * t / 5) ** 2 + 0.004 * np.cos(2 * np.pi * t / 1.3)
    w = int(round(1.0 / h))
    out = []
    for _ in range(runs):
        e = 0.002 * (rng.standard_t(3, len(t)) if tail == "t3" else rng.normal(size=len(t)))
        c = np.cumsum(e)
        r = c.copy()
        r[w:] = c[w:] - c[:-w]
        out.append((t, d + r))
    return out


def test_the_tail_models_threshold_and_rate_are_inverse_and_scale_with_duration():
    from drake_fdi._extremes import fit_block_maxima, runs_to_check

    rng = np.random.default_rng(0)
    tail = fit_block_maxima(_traces(rng, 3), block=1.0)
    assert tail.aligned and tail.blocks == 10 and tail.runs == 3
    assert tail.degrees_of_freedom == 20  # 10 blocks x (3 - 1)
    for rate in (0.001, 0.01, 0.2):
        assert tail.rate(tail.threshold(rate)) == pytest.approx(rate, rel=1e-9)
    th = tail.threshold(0.01)
    # k runs: 1 - (1 - p)^k; an hour of 10 s runs is 360 of them
    assert tail.rate(th, duration=3600.0) == pytest.approx(1 - 0.99**360, rel=1e-6)
    low, high = tail.rate_interval(th)
    assert low < 0.01 < high
    assert runs_to_check(0.01) == 299  # the rule of three: ~3/rate at 95 %
    one = fit_block_maxima(_traces(rng, 1), block=1.0)
    assert not one.aligned and one.degrees_of_freedom == 9 and not one.enough_data
    assert one.rate(one.threshold(0.05)) == pytest.approx(0.05, rel=1e-9)


def test_a_stated_rate_is_what_new_nominal_runs_see():
    """Three calibration runs set the floor for 1 % per run; 4000 new runs of the same
    motion measure it: heavy-tailed noise alarms at the stated rate (within a factor 2),
    Gaussian noise less often (the Gumbel tail is the safe side), and the old rule, 1.5 x
    the largest of the three maxima, at several times the rate on heavy tails."""
    from drake_fdi._extremes import fit_block_maxima

    rng = np.random.default_rng(7)
    for kind, low, high in (("t3", 0.005, 0.02), ("gauss", 0.0, 0.01)):
        new = np.array([np.abs(r).max() for _, r in _traces(rng, 4000, tail=kind)])
        measured, old = [], []
        for _ in range(12):
            runs = _traces(rng, 3, tail=kind)
            tail = fit_block_maxima(runs, block=1.0)
            measured.append(np.mean(new > max(tail.threshold(0.01), tail.largest)))
            old.append(np.mean(new > 1.5 * max(np.abs(r).max() for _, r in runs)))
        assert low <= np.mean(measured) <= high, (kind, np.mean(measured))
        if kind == "t3":
            assert np.mean(old) > 2 * np.mean(measured)


def test_calibrate_threshold_states_its_rate_by_default(plant, friction):
    """An arm log with sensing-like torque noise: the default calibration is for 1 % per
    run, says what it predicts, and a margin restores the old rule; several runs of one
    motion calibrate together."""
    from drake_fdi.calibration import calibrate_threshold_on_runs

    rng = np.random.default_rng(3)
    runs = []
    for _ in range(3):
        t, x, u = arm_log(plant, duration=6.0)
        runs.append((t, x, u + 0.2 * rng.normal(size=u.shape)))
    one = calibrate_threshold(plant, *runs[0], model=friction)
    assert one.false_alarm_rate == 0.01 and one.runs == 1 and one.rate_duration == 6.0
    assert one.floor >= one.covered and one.margin == pytest.approx(one.floor / one.covered)
    assert 0 < one.predicted_rate <= 0.01 + 1e-12
    three = calibrate_threshold_on_runs(plant, runs, model=friction, false_alarm_rate=0.01)
    assert three.runs == 3 and three.degrees_of_freedom == 12 and three.enough_data
    assert three.describe_rate().startswith("false alarms: 1 % stated per 6 s run, ")
    hourly = calibrate_threshold_on_runs(
        plant, runs, model=friction, false_alarm_rate=0.01, rate_duration=3600.0
    )
    assert hourly.floor > three.floor  # 1 % an hour is 600 runs' worth of 6 s
    with pytest.raises(ValueError, match=r"^margin and false_alarm_rate: give one of them"):
        calibrate_threshold(plant, *runs[0], model=friction, margin=1.5, false_alarm_rate=0.01)
    with pytest.raises(ValueError, match=r"^false_alarm_rate must be in \(0, 0.5\], got 0.9"):
        calibrate_threshold(plant, *runs[0], model=friction, false_alarm_rate=0.9)
    with pytest.raises(ValueError, match=r"^quantile must be 1 with a false-alarm rate"):
        calibrate_threshold(plant, *runs[0], model=friction, quantile=0.99)
    t, x, u = runs[1]
    with pytest.raises(ValueError, match=r"^run 1: x must be finite"):
        calibrate_threshold_on_runs(
            plant, [runs[0], (t, np.where(t[:, None] > 1, np.nan, x), u)], model=friction
        )


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("margin", 0, r"margin must be in \[1, 1e\+06\], got 0"),
        ("quantile", 2, r"quantile must be in \(0, 1\], got 2"),
        ("floor", 1e300, r"floor must be in \[0, 1e\+06\], got 1e\+300"),
        ("floor", "0.1", r"floor must be a finite number, got '0.1'"),
        ("model_error_covered", 1e300, r"model_error_covered must be in \[0, 1e\+06\]"),
        ("speed_gain", [1.0, -2.0], r"speed_gain\[1\] must be in \[0, 1e\+06\], got -2.0"),
        ("runs", 0, r"runs must be a whole number >= 1, got 0"),
        ("false_alarm_rate", 1.0, r"false_alarm_rate must be in \[0, 0.5\], got 1.0"),
    ],
)
def test_a_calibration_file_out_of_range_is_refused_naming_file_and_field(
    tmp_path, field, value, message
):
    import json

    from drake_fdi.calibration import CALIBRATION_FORMAT, ThresholdCalibration

    path = tmp_path / "calibration.json"
    data = {"format": CALIBRATION_FORMAT, **ThresholdCalibration(floor=0.1).to_dict()}
    path.write_text(json.dumps({**data, field: value}))
    with pytest.raises(ValueError, match=f"^the calibration file {str(path)!r}: {message}"):
        ThresholdCalibration.load(path)
    good = ThresholdCalibration(floor=0.1, false_alarm_rate=0.01, predicted_rate_interval=(0, 1))
    good.save(tmp_path / "ok.json")
    assert ThresholdCalibration.load(tmp_path / "ok.json") == good


def test_a_rate_calibration_with_a_large_factor_loads_back(tmp_path):
    """The rate rule writes the factor it gave as margin (floor / largest maximum): a
    tail fitted on few windows can ask for more than the 1000 a margin argument may be."""
    from drake_fdi.calibration import ThresholdCalibration

    big = ThresholdCalibration(floor=2.0, margin=2000.0, covered=0.001, false_alarm_rate=0.01)
    big.save(tmp_path / "c.json")
    assert ThresholdCalibration.load(tmp_path / "c.json") == big


def test_runs_that_are_not_logs_are_named(plant, friction, moving):
    from drake_fdi.calibration import (
        calibrate_observer_thresholds_on_runs,
        calibrate_threshold_on_runs,
    )

    for call in (calibrate_threshold_on_runs, calibrate_observer_thresholds_on_runs):
        with pytest.raises(ValueError, match=r"^runs must hold at least one nominal log"):
            call(plant, [], model=friction)
        with pytest.raises(
            ValueError, match=r"^runs\[1\] must be a nominal log \(t, x, u\), got tuple of 2$"
        ):
            call(plant, [moving, moving[:2]], model=friction)
        with pytest.raises(ValueError, match=r"^runs must be a sequence of nominal logs"):
            call(plant, 3, model=friction)
