"""FaultPatterns, FaultIsolator (eqs. 20-25) and isolability (Remark 2)."""

import warnings

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

import drake_fdi
from drake_fdi import FaultIsolator, FaultPatterns, IsolatorConfig, Status, isolability
from drake_fdi._statistics import (
    correlations_from_sums,
    isolate_from_sums,
    least_squares_from_sums,
    nonnegative_fit_from_sums,
    sample_signals,
    sums_of,
)
from drake_fdi.paper import PAPER_HORIZON

LABELS = ["J1-f1", "J1-f2", "J2-f1", "J2-f2"]


def test_default_patterns_and_labels(arm_plant):
    patterns = FaultPatterns(arm_plant)
    assert patterns.labels == LABELS
    x = np.array([0.1, 0.2, 0.5, -2.0])
    u = np.array([10.0, -3.0])
    np.testing.assert_allclose(
        patterns.powers(x, u),
        [-0.5 * np.tanh(50.0), -0.5 * 10.0, 2.0 * np.tanh(-200.0), -2.0 * 3.0],
    )
    assert patterns.powers(np.tile(x, (7, 1)), np.tile(u, (7, 1))).shape == (7, 4)


def test_user_pattern_and_bad_labels(arm_plant):
    patterns = FaultPatterns(arm_plant).add("J1-f4", lambda x, u: x[..., 2] * np.sin(x[..., 0]))
    assert patterns.labels[-1] == "J1-f4"
    with pytest.raises(ValueError, match="label 'J1-f1' is already a pattern"):
        patterns.add("J1-f1", lambda x, u: x[..., 2])
    with pytest.raises(ValueError, match="must return a scalar"):
        patterns.add("bad", lambda x, u: x)
    with pytest.raises(ValueError, match="unknown pattern label 'J3-f1'"):
        patterns.subset(["J3-f1"])
    with pytest.raises(
        ValueError,
        match=r"kinds must be a sequence of \['efficiency', "
        r"'resistance'\], got unknown \['jam'\]",
    ):
        FaultPatterns(arm_plant, kinds=["jam"])
    assert FaultPatterns(arm_plant, kinds="efficiency").labels == ["J1-f2", "J2-f2"]


def test_streaming_sums_match_numpy():
    rng = np.random.default_rng(3)
    e = rng.normal(size=(500, 4)).cumsum(axis=0)
    r = e @ [2.0, 0.0, 0.5, 0.0] + 0.1 * rng.normal(size=500)
    n, s_r, s_rr, s_e, s_re, gram = sums_of(r, e)
    sigma = correlations_from_sums(n, s_r, s_rr, s_e, np.diag(gram), s_re)
    np.testing.assert_allclose(sigma, [np.corrcoef(r, e[:, j])[0, 1] for j in range(4)], atol=1e-12)
    subset = np.array([True, False, True, False])
    k = least_squares_from_sums(gram, s_re, subset)
    np.testing.assert_allclose(
        k[subset], np.linalg.lstsq(e[:, subset], r, rcond=None)[0], rtol=1e-9
    )
    assert k[1] == k[3] == 0
    k_nn, r2 = nonnegative_fit_from_sums(gram, s_re, s_rr)
    assert np.all(k_nn >= 0) and r2 > 0.99
    np.testing.assert_allclose(k_nn, [2.0, 0.0, 0.5, 0.0], atol=0.01)


def test_decision_rule_on_synthetic_sums():
    rng = np.random.default_rng(0)
    e = rng.normal(size=(400, 4))
    options = dict(correlation_threshold=0.5, significance=0.02, fit_threshold=0.9)
    # One pattern: isolated alone, magnitude by (24).
    sigma, iso, k, status, _, _ = isolate_from_sums(
        *sums_of(3.0 * e[:, 1], e), final=True, **options
    )
    assert status == Status.ISOLATED and list(iso) == [False, True, False, False]
    assert k[1] == pytest.approx(3.0) and sigma[1] == pytest.approx(1.0)
    # Two patterns of very different size: the small one's σ is below th1, the fit
    # still isolates both; magnitudes by (25).
    r = 10.0 * e[:, 0] + 1.0 * e[:, 3]
    sigma, iso, k, status, _, _ = isolate_from_sums(*sums_of(r, e), final=True, **options)
    assert sigma[3] < 0.5 and list(iso) == [True, False, False, True]
    np.testing.assert_allclose(k, [10.0, 0.0, 0.0, 1.0], atol=1e-9)
    # Nothing like the patterns: unknown.
    _, iso, _, status, _, _ = isolate_from_sums(
        *sums_of(rng.normal(size=400), e), final=True, **options
    )
    assert status == Status.UNKNOWN and not iso.any()


def run_synthetic_isolator(arm_plant, label, magnitude, t_f=1.0, horizon=2.0):
    """FaultIsolator fed a synthetic motion and W = K e_label exactly (known answer)."""
    patterns = FaultPatterns(arm_plant)
    t = np.linspace(0, 4, 4001)
    q = np.stack([np.sin(1.3 * t), np.cos(0.7 * t + 0.4)])
    v = np.stack([1.3 * np.cos(1.3 * t), -0.7 * np.sin(0.7 * t + 0.4)])
    u = np.stack([20 * np.sin(2.1 * t) + 5, 8 * np.cos(1.7 * t)])
    x = np.vstack([q, v])
    e = patterns.energies(t, x.T, u.T)
    w = magnitude * (e[:, patterns.index(label)] - np.interp(t_f, t, e[:, patterns.index(label)]))
    w = np.where(t >= t_f, w, 0.0)
    builder = DiagramBuilder()
    iso = builder.AddSystem(FaultIsolator(arm_plant, patterns, horizon=horizon))
    for port, data in [("state", x), ("commanded_actuation", u), ("fault_energy", w[None, :])]:
        src = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(t, data)))
        builder.Connect(src.get_output_port(), iso.GetInputPort(port))
    tf_src = builder.AddSystem(ConstantVectorSource([t_f]))
    builder.Connect(tf_src.get_output_port(), iso.GetInputPort("detection_time"))
    logs = {
        n: LogVectorOutput(iso.GetOutputPort(n), builder, 1 / 128)
        for n in ["correlation", "isolated", "magnitude", "status"]
    }
    simulator = Simulator(builder.Build())
    ApplySimulatorConfig(drake_fdi.default_simulator_config(), simulator)
    simulator.get_mutable_context().SetAccuracy(1e-6)
    simulator.AdvanceTo(4.0)
    return {n: log.FindLog(simulator.get_context()).data().T for n, log in logs.items()}


@pytest.mark.sim
@pytest.mark.parametrize("label, magnitude", [("J1-f1", 7.0), ("J2-f2", 0.08)])
def test_isolator_on_synthetic_signals(arm_plant, label, magnitude):
    out = run_synthetic_isolator(arm_plant, label, magnitude)
    j = LABELS.index(label)
    assert out["status"][-1, 0] == Status.ISOLATED
    assert out["correlation"][-1, j] == pytest.approx(1.0, abs=1e-3)
    assert list(np.flatnonzero(out["isolated"][-1])) == [j]
    assert out["magnitude"][-1, j] == pytest.approx(magnitude, rel=2e-3)
    assert np.all(out["status"][:100, 0] == 0)  # t < t_F: no fault
    assert 1 in out["status"][:, 0]  # isolating during the horizon


@pytest.mark.sim
def test_isolator_matches_offline_statistics_on_a_run(arm_plant):
    """The block's σ equals np.corrcoef of the same samples computed from the logs."""
    fault = drake_fdi.LossOfEfficiency(1, 0.05, 10.0)
    config = drake_fdi.MonitorConfig(isolator=IsolatorConfig(horizon=PAPER_HORIZON))
    r = drake_fdi.simulate_arm([fault], monitor_config=config)
    patterns = FaultPatterns(arm_plant)
    t_f = r["detection_time"][-1, 0]
    e = patterns.energies(r.time, np.hstack([r["q"], r["v"]]), r["commanded_actuation"])
    rs, es = sample_signals(
        r.time, r["fault_energy"][:, 0], e, t_f=t_f, horizon=PAPER_HORIZON, sample_period=1 / 128
    )
    offline = [np.corrcoef(rs, es[:, j])[0, 1] for j in range(4)]
    np.testing.assert_allclose(r["correlation"][-1], offline, atol=2e-3)
    k = np.linalg.lstsq(es[:, [3]], rs, rcond=None)[0][0]
    assert r["magnitude"][-1, 3] == pytest.approx(k, rel=1e-3)


@pytest.mark.sim
def test_unmodelled_fault_is_unknown():
    r = drake_fdi.simulate_arm([drake_fdi.Vibration(0, 3.0, 2.0, 10.0)])
    assert r["detected"][-1, 0] == 1
    assert r["status"][-1, 0] == Status.UNKNOWN
    assert not r["isolated"][-1].any()


def test_isolability_warns_on_proportional_motion(arm_plant):
    """Joints moving with proportional velocities: J1-f1 and J2-f1 are the same signal."""
    t = np.linspace(0, 10, 10241)
    v1 = np.interp(t, [0, 1, 3, 4, 5, 7, 8, 10], [0, 1, 1, 0, -1, -1, 0, 0])
    x = np.stack([np.zeros_like(t), np.zeros_like(t), v1, 0.5 * v1], axis=1)
    u = np.stack([np.sin(t), np.cos(3 * t)], axis=1)
    patterns = FaultPatterns(arm_plant)
    with pytest.warns(UserWarning, match="patterns J1-f1 and J2-f1 are not isolable"):
        matrix, truncated = isolability((t, x, u), patterns, t_start=0.0, t_end=10.0)
    assert matrix[0, 2] == pytest.approx(1.0, abs=1e-6)
    assert truncated.labels == ["J1-f1", "J1-f2", "J2-f2"]


def test_paper_trajectory_is_isolable(nominal_run, arm_plant):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        matrix, truncated = isolability(
            nominal_run, FaultPatterns(arm_plant), t_start=10.0, t_end=20.0
        )
    assert truncated.labels == LABELS
    off_diagonal = np.abs(matrix[~np.eye(4, dtype=bool)])
    assert off_diagonal.max() < 0.6


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(horizon=0.0), "horizon must be > 0"),
        (dict(horizon=-2.0), "horizon must be > 0"),
        (dict(correlation_threshold=1.0), r"correlation_threshold must be in \(0, 1\)"),
        (dict(correlation_threshold=0.0), r"correlation_threshold must be in \(0, 1\)"),
        (dict(significance=1.5), r"significance must be in \(0, 1\)"),
        (dict(sample_period=0.0), "sample_period must be > 0"),
        (dict(comparison="windowed"), "comparison must be one of"),
        (dict(horizon_s=2.0), r"FaultIsolator: unknown option\(s\) \['horizon_s'\]"),
    ],
)
def test_isolator_bad_input(arm_plant, kwargs, message):
    with pytest.raises(ValueError, match=message):
        FaultIsolator(arm_plant, FaultPatterns(arm_plant), **kwargs)


def test_isolator_ports(arm_plant):
    iso = FaultIsolator(arm_plant, FaultPatterns(arm_plant))
    assert [iso.get_input_port(i).get_name() for i in range(4)] == [
        "state",
        "commanded_actuation",
        "fault_energy",
        "detection_time",
    ]
    assert [iso.get_output_port(i).get_name() for i in range(iso.num_output_ports())] == [
        "correlation",
        "isolated",
        "magnitude",
        "status",
        "best_fit",
        "fit_quality",
        "pattern_energy",
    ]
    with pytest.raises(ValueError, match="patterns must be a FaultPatterns"):
        FaultIsolator(arm_plant, ["J1-f1"])


def test_isolability_rejects_malformed_logs(arm_plant):
    patterns = FaultPatterns(arm_plant)
    t = np.linspace(0, 1, 11)
    with pytest.raises(ValueError, match=r"x must have shape \(11, 4\), got \(11, 3\)"):
        isolability((t, np.zeros((11, 3)), np.zeros((11, 2))), patterns, t_start=0, t_end=1)
    with pytest.raises(ValueError, match=r"t must be increasing; sample 1 \(t = 0.9\)"):
        isolability((t[::-1], np.zeros((11, 4)), np.zeros((11, 2))), patterns, t_start=0, t_end=1)
    with pytest.raises(ValueError, match="u must be finite"):
        isolability((t, np.zeros((11, 4)), np.full((11, 2), np.nan)), patterns, t_start=0, t_end=1)


def test_patterns_carry_the_magnitudes_their_kind_admits(arm_plant):
    # f2 is a share of the command (eq. 12): K <= 1; f1 a torque: at most the actuator's
    # effort limit, which the paper's arm does not state.
    np.testing.assert_array_equal(FaultPatterns(arm_plant).upper_bounds, [np.inf, 1, np.inf, 1])
    patterns = FaultPatterns(arm_plant).add("J1-f4", lambda x, u: x[..., 2], upper_bound=2.5)
    assert patterns.upper_bounds[-1] == 2.5
    assert patterns.subset(["J2-f2", "J1-f4"]).upper_bounds.tolist() == [1.0, 2.5]
    for bad in (0.0, -1.0, float("nan"), "1"):
        with pytest.raises(ValueError, match=r"upper_bound must be a number > 0 \(or math.inf\)"):
            FaultPatterns(arm_plant).add("J1-f4", lambda x, u: x[..., 2], upper_bound=bad)


def test_the_ur5_resistance_bounds_are_its_effort_limits():
    from pydrake.systems.framework import DiagramBuilder

    from robots import add_ur5

    plant = add_ur5(DiagramBuilder())
    bounds = FaultPatterns(plant).upper_bounds
    # example-robot-data's ur5_robot.urdf: 150 N m on the three proximal joints, 28 N m on
    # the wrists; every f2 at 1.
    np.testing.assert_array_equal(bounds[0::2], [150.0, 150.0, 150.0, 28.0, 28.0, 28.0])
    np.testing.assert_array_equal(bounds[1::2], np.ones(6))


def _increments(rng, n=200, m=4):
    """Pattern increments of a smooth motion, (n, m)."""
    return np.diff(np.vstack([np.zeros(m), rng.normal(size=(n, m)).cumsum(0) * 0.01]), axis=0)


RULE = dict(correlation_threshold=0.5, significance=0.02, fit_threshold=0.9)


def test_a_residual_only_an_impossible_magnitude_explains_ends_unknown_at_the_bound():
    rng = np.random.default_rng(0)
    e = _increments(rng)
    # What a model mismatch looked like on a real arm: a "loss of efficiency" of 530 %.
    r = 5.3 * e[:, 1] + 0.15 * e[:, 3] + 1e-4 * rng.normal(size=len(e))
    upper = np.array([np.inf, 1.0, np.inf, 1.0])
    free = isolate_from_sums(*sums_of(r, e), final=True, noise=1e-8, **RULE)
    assert free.status == Status.ISOLATED and free.magnitude[1] == pytest.approx(5.3, rel=1e-3)
    d = isolate_from_sums(*sums_of(r, e), final=True, noise=1e-8, upper=upper, **RULE)
    assert d.status == Status.UNKNOWN and not d.isolated.any()
    assert d.best_fit[1] == pytest.approx(1.0, abs=1e-9)  # at its bound, never above
    assert np.all(d.best_fit >= 0) and np.all(d.best_fit <= upper)
    assert d.fit_quality == pytest.approx(0.344, abs=0.01)  # 1.0 explains a third of it
    # While isolating, the live magnitudes are clipped into the set as well.
    live = isolate_from_sums(*sums_of(r, e), final=False, upper=upper, **RULE)
    assert live.magnitude[1] == 1.0 and np.all(live.magnitude <= upper)


def test_a_complete_power_loss_is_isolated_at_k_one():
    rng = np.random.default_rng(1)
    e = _increments(rng)
    r = 1.0 * e[:, 3] + 1e-4 * rng.normal(size=len(e))
    upper = np.array([np.inf, 1.0, np.inf, 1.0])
    d = isolate_from_sums(*sums_of(r, e), final=True, noise=1e-8, upper=upper, **RULE)
    assert d.status == Status.ISOLATED and d.isolated.tolist() == [False, False, False, True]
    assert d.magnitude[3] == pytest.approx(1.0, abs=5e-3) and d.magnitude[3] <= 1.0


def test_bounded_least_squares_matches_scipy_on_the_samples():
    from scipy.optimize import lsq_linear

    rng = np.random.default_rng(4)
    e = _increments(rng, m=3)
    r = e @ [3.0, -0.5, 0.4] + 1e-3 * rng.normal(size=len(e))
    upper = np.array([1.0, np.inf, 2.0])
    _, _, s_rr, _, s_re, gram = sums_of(r, e)
    k = least_squares_from_sums(gram, s_re, np.ones(3, bool), upper)
    expected = lsq_linear(e, r, bounds=(np.zeros(3), upper)).x
    np.testing.assert_allclose(k, expected, atol=1e-7)
    assert k[0] == pytest.approx(1.0) and k[1] == pytest.approx(0.0, abs=1e-9)
    k_nn, r2 = nonnegative_fit_from_sums(gram, s_re, s_rr, upper)
    np.testing.assert_allclose(k_nn, expected, atol=1e-7)
    assert r2 == pytest.approx(1 - np.sum((r - e @ expected) ** 2) / (r @ r), abs=1e-9)


def test_parsimony_names_one_fault_for_one_and_keeps_two_for_two():
    """What the observer did on the UR5: a 10 % loss and, beside it, a 0.4 % loss on
    another joint (the residual's structure, not a fault). With parsimony 0.02 a further
    pattern must add 2 % of R² to be named; two faults of like size still are both."""
    rng = np.random.default_rng(5)
    e = _increments(rng, n=400)
    noise = 1e-4
    r = 0.1 * e[:, 1] + 0.012 * e[:, 3] + noise * rng.normal(size=len(e))
    sums = sums_of(r, e)
    options = dict(RULE, final=True, noise=noise**2, upper=np.array([np.inf, 1, np.inf, 1]))
    loose = isolate_from_sums(*sums, **options)
    assert loose.isolated.tolist() == [False, True, False, True]  # the spurious one too
    tight = isolate_from_sums(*sums, parsimony=0.02, **options)
    assert tight.isolated.tolist() == [False, True, False, False]
    assert tight.magnitude[1] == pytest.approx(0.1, rel=0.05) and tight.fit_quality >= 0.9
    two = 0.1 * e[:, 1] + 0.08 * e[:, 3] + noise * rng.normal(size=len(e))
    both = isolate_from_sums(*sums_of(two, e), parsimony=0.02, **options)
    assert both.isolated.tolist() == [False, True, False, True]
    np.testing.assert_allclose(both.magnitude[[1, 3]], [0.1, 0.08], rtol=0.05)
    with pytest.raises(ValueError, match=r"^parsimony must be in \[0, 0.99\], got 1.5"):
        IsolatorConfig(parsimony=1.5).validate()
