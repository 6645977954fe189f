"""FaultDetector (eq. 17) and the detection performance of the monitor chain."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

import drake_fdi
from drake_fdi import FaultDetector
from drake_fdi.detection import crossing_time
from drake_fdi.monitor import MonitorConfig
from drake_fdi.sampled import READ_PERIOD


def test_crossing_time_is_exact_for_quadratic_margins():
    root = 0.4321
    t = np.array([0.3, 0.4, 0.5])
    g = 3.0 * (t - root) * (t + 1.0)  # a quadratic with its root in (0.4, 0.5]
    assert crossing_time(t, g) == pytest.approx(root, abs=1e-12)
    assert crossing_time(t[1:], t[1:] - root) == pytest.approx(root, abs=1e-12)  # linear


def run_detector(residual_traj, threshold, duration=2.0, period=1 / 1024, localization="witness"):
    builder = DiagramBuilder()
    source = builder.AddSystem(TrajectorySource(residual_traj))
    detector = builder.AddSystem(
        FaultDetector(threshold=threshold, sample_period=period, localization=localization)
    )
    builder.Connect(source.get_output_port(), detector.GetInputPort("residual"))
    log_d = LogVectorOutput(detector.GetOutputPort("detected"), builder, period)
    log_t = LogVectorOutput(detector.GetOutputPort("detection_time"), builder, period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.get_mutable_context().SetAccuracy(1e-8)  # witness functions need it
    simulator.AdvanceTo(duration)
    ctx = simulator.get_context()
    return log_d.FindLog(ctx), log_t.FindLog(ctx)


@pytest.mark.sim
@pytest.mark.parametrize("localization, tolerance", [("witness", 1e-8), ("sampled", 1e-6)])
def test_detection_time_is_located_between_samples_and_latched(localization, tolerance):
    # r(t) = 5 sin(2 t) - 1: crosses th = 2 at t* = asin(0.6) / 2, then falls back below.
    t = np.linspace(0, 3, 3001)
    traj = PiecewisePolynomial.CubicShapePreserving(t, (5 * np.sin(2 * t) - 1)[None, :])
    detected, when = run_detector(traj, threshold=2.0, duration=3.0, localization=localization)
    t_star = np.arcsin(0.6) / 2
    t_d = when.data()[0, -1]
    assert abs(t_d - t_star) < tolerance  # far below the 1/1024 s log/decision period
    d = detected.data()[0]
    ts = detected.sample_times()
    assert np.all(d[ts < t_star] == 0) and np.all(d[ts > t_star + 2 / 1024] == 1)
    assert np.all(np.isnan(when.data()[0, ts < t_star]))
    # |r| < th again after t = 1.5 s, but the decision stays latched.
    assert 5 * np.sin(2 * 2.5) - 1 < 2 and d[-1] == 1


@pytest.mark.sim
@pytest.mark.parametrize("localization", ["witness", "sampled"])
def test_negative_residual_detected_by_magnitude(localization):
    t = np.linspace(0, 2, 201)
    traj = PiecewisePolynomial.FirstOrderHold(t, (-t)[None, :])
    _, when = run_detector(traj, threshold=0.5, localization=localization)
    assert when.data()[0, -1] == pytest.approx(0.5, abs=1e-8)


@pytest.mark.sim
def test_witness_locates_a_kink_that_sampling_misses():
    """A residual that starts rising between two decisions (a fault onset): the
    witness finds the crossing exactly, sampled decisions err by a fraction of h."""
    t = np.array([0.0, 1.003, 2.0])
    traj = PiecewisePolynomial.FirstOrderHold(t, np.array([[0.0, 0.0, 10.0]]))
    th, t_star = 0.05, 1.003 + 0.05 / (10.0 / 0.997)
    _, exact = run_detector(traj, threshold=th, localization="witness")
    _, sampled = run_detector(traj, threshold=th, period=1 / 128, localization="sampled")
    assert exact.data()[0, -1] == pytest.approx(t_star, abs=1e-8)
    assert abs(sampled.data()[0, -1] - t_star) > 1e-5


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(threshold=0.0), "threshold must be > 0"),
        (dict(threshold=float("nan")), "threshold must be a finite number"),
        (dict(sample_period=-1.0), "sample_period must be > 0"),
        (dict(localization="psychic"), "localization must be one of"),
    ],
)
def test_detector_bad_input(kwargs, message):
    with pytest.raises(ValueError, match=message):
        FaultDetector(**kwargs)


def test_detector_ports():
    d = FaultDetector()
    assert [d.get_input_port(i).get_name() for i in range(2)] == ["residual", "threshold"]
    assert [d.get_output_port(i).get_name() for i in range(2)] == ["detected", "detection_time"]
    assert FaultDetector(threshold=1.0).num_input_ports() == 1


# --- the paper's faults on the arm --------------------------------------------------


@pytest.fixture(scope="module")
def max_torque(nominal_run):
    return np.abs(nominal_run["commanded_actuation"]).max(axis=0)


@pytest.mark.parametrize("joint", [0, 1])
@pytest.mark.parametrize("kind", ["resistance", "efficiency"])
def test_paper_faults_detected_within_one_second(kind, joint, max_torque):
    if kind == "resistance":  # 10% of the run's max control torque on that joint
        fault = drake_fdi.IncreasedResistance(joint, 0.1 * max_torque[joint], 10.0)
    else:
        fault = drake_fdi.LossOfEfficiency(joint, 0.05, 10.0)
    r = drake_fdi.simulate_arm([fault], duration=12.0)
    t_d = r["detection_time"][-1, 0]
    assert 10.0 <= t_d < 11.0, t_d
    # The crossing is located between samples; the result holds the decision from the
    # simulation's next read of the monitor's samples (every 0.25 s at most).
    decided = r.time[np.flatnonzero(r["detected"][:, 0] == 1)[0]]
    assert np.all(r["detected"][r.time < t_d, 0] == 0)
    assert t_d <= decided <= t_d + READ_PERIOD + 1e-9
    assert np.all(r["detected"][r.time >= decided, 0] == 1)
    # |r_E| = th there (to the log's linear interpolation).
    r_at, th = np.interp(t_d, r.time, np.abs(r["residual"][:, 0])), r["threshold"][0, 0]
    assert r_at == pytest.approx(th, rel=2e-3)


@pytest.mark.parametrize(
    "fault",
    [drake_fdi.LockedJoint(0, 10.0), drake_fdi.Vibration(1, 2.0, 3.0, 10.0, waveform="square")],
    ids=["locked", "vibration"],
)
@pytest.mark.sim
def test_locked_and_vibration_detected(fault):
    r = drake_fdi.simulate_arm([fault], duration=12.0)
    assert 10.0 <= r["detection_time"][-1, 0] < 10.5


def test_nothing_detected_without_faults(nominal_run):
    assert np.all(nominal_run["detected"] == 0)
    assert np.all(nominal_run["threshold"] == pytest.approx(MonitorConfig().floor))


@pytest.mark.sim
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_no_false_alarm_with_model_errors_and_matching_bounds(sign):
    """The monitor's masses off by 5% and friction by 20%: the residual stays below th."""
    r = drake_fdi.simulate_arm(model_mass_error=0.05 * sign, model_friction_error=0.2 * sign)
    assert np.all(r["detected"] == 0)
    ratio = np.abs(r["residual"][:, 0]) / r["threshold"][:, 0]
    assert ratio.max() < 1.0
    assert np.abs(r["residual"]).max() > 1.0  # the model error is visible in r_E
