"""Excitation trajectories: the config, the rest and limit constraints, the conditioning,
and an identification from one that holds on another motion."""

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.systems.framework import DiagramBuilder

import drake_fdi
from drake_fdi import EnergyBalance, EnergyModel, identify_energy_model
from drake_fdi.arm import ARM_INITIAL_POSITION, PAPER_FRICTION
from drake_fdi.excitation import Excitation, ExcitationConfig, design_excitation
from robots import add_ur5

UR5_HOME = np.array([0.0, -1.2, 1.4, -1.6, -1.5, 0.0])


@pytest.fixture(scope="module")
def arm_excitation(arm_plant):
    return design_excitation(arm_plant, ExcitationConfig(iterations=30), q0=ARM_INITIAL_POSITION)


def test_config_is_plain_yaml_data():
    config = yaml_load_typed(schema=ExcitationConfig, data="duration: 8.0\nharmonics: 4\nseed: 3\n")
    assert config == ExcitationConfig(duration=8.0, harmonics=4, seed=3)
    config.validate()
    assert yaml_load_typed(schema=ExcitationConfig, data=yaml_dump_typed(config)) == config


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("duration", 0.0, r"duration must be in \(0, 100000\]"),
        ("duration", float("nan"), "duration must be"),
        ("harmonics", 2, r"harmonics must be an integer in \[3, 100\], got 2"),
        ("harmonics", 4.0, r"harmonics must be an integer in \[3, 100\], got 4.0"),
        ("base_frequency", -0.1, "base_frequency must be in"),
        ("amplitude", 1.5, r"amplitude must be in \(0, 1\]"),
        ("max_excursion", 0.0, "max_excursion must be in"),
        ("window", 12.0, r"window must be shorter than duration \(10.0 s\), got 12.0"),
        ("iterations", -1, r"iterations must be an integer in \[0, 100000\]"),
        ("seed", True, r"seed must be an integer in \[0, 4294967295\], got True"),
        ("base_frequency", 500.0, "base_frequency: the highest harmonic"),
    ],
)
def test_config_validate_names_the_field(field, value, message):
    config = ExcitationConfig(**{field: value})
    with pytest.raises(ValueError, match=rf"^{message}"):
        config.validate()


def test_design_rejects_bad_arguments(arm_plant):
    with pytest.raises(ValueError, match=r"^q0 must have 2 entries|^q0"):
        design_excitation(arm_plant, q0=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"^config must be an ExcitationConfig, got dict"):
        design_excitation(arm_plant, {"duration": 5.0})
    with pytest.raises(ValueError, match=r"^amplitude must be"):
        design_excitation(arm_plant, ExcitationConfig(amplitude=0.0))
    plant = add_ur5(DiagramBuilder())
    q0 = UR5_HOME.copy()
    q0[2] = 3.0  # the elbow's limits are ±π: 3.0 is outside the central 80 %
    with pytest.raises(
        ValueError, match=r"^q0\[2\] = 3 must be inside the band .* raise amplitude"
    ):
        design_excitation(plant, q0=q0)


def test_starts_and_ends_at_rest_at_q0_within_the_limits(arm_excitation):
    e = arm_excitation
    for t in (0.0, e.config.duration):
        ends = np.array([t])
        np.testing.assert_allclose(e.positions(ends)[0], ARM_INITIAL_POSITION, atol=1e-12)
        np.testing.assert_allclose(e.velocities(ends)[0], 0.0, atol=1e-12)
        np.testing.assert_allclose(e.accelerations(ends)[0], 0.0, atol=1e-12)
    t = np.linspace(0.0, e.config.duration, 10001)
    q = e.positions(t)
    # The arm's joints have no limits: within max_excursion of q0, and using most of it.
    assert np.all(np.abs(q - ARM_INITIAL_POSITION) <= e.config.max_excursion + 1e-12)
    assert np.abs(q - ARM_INITIAL_POSITION).max() > 0.9 * e.config.max_excursion
    assert np.isinf(e.velocity_limit).all()


@pytest.mark.parametrize("duration, free", [(10.0, 8), (7.3, 5)])
def test_rest_at_both_ends_of_any_duration(arm_plant, duration, free):
    """A whole number of base periods leaves 2L − 2 free coefficients per joint (the end
    repeats the start), another duration 2L − 5: at rest at q0 either way."""
    from drake_fdi.excitation import _rest_null_space

    config = ExcitationConfig(duration=duration, iterations=0)
    assert _rest_null_space(config).shape == (10, free)
    e = design_excitation(arm_plant, config, q0=ARM_INITIAL_POSITION)
    ends = np.array([0.0, duration])
    np.testing.assert_allclose(e.positions(ends), [ARM_INITIAL_POSITION] * 2, atol=1e-12)
    np.testing.assert_allclose(e.velocities(ends), 0.0, atol=1e-12)
    np.testing.assert_allclose(e.accelerations(ends), 0.0, atol=1e-11)


def test_optimization_lowers_the_condition_number(arm_excitation, arm_plant):
    """Over the 10 directions the arm's energy can show (6 base inertial parameters and
    4 friction), the random start's condition number (measured 78) drops below 20
    (the paper's trajectory: 35, see test_identification)."""
    e = arm_excitation
    assert e.structural_rank == 10
    assert e.condition_number < 20 < 3 * 20 < e.initial_condition_number  # measured 14.5
    few = [
        design_excitation(arm_plant, ExcitationConfig(iterations=3, seed=s), q0=e.q0)
        for s in (0, 0, 1)
    ]
    np.testing.assert_array_equal(few[1].coefficients, few[0].coefficients)  # seeded
    assert not np.allclose(few[2].coefficients, few[0].coefficients)


def test_the_trajectory_is_the_series(arm_excitation):
    e = arm_excitation
    trajectory = e.trajectory()
    assert (trajectory.rows(), trajectory.cols()) == (2, 1)
    assert trajectory.end_time() == e.config.duration
    t = np.linspace(0.0, e.config.duration, 777)
    q = np.array([trajectory.value(s).ravel() for s in t])
    v = np.array([trajectory.EvalDerivative(s, 1).ravel() for s in t])
    assert np.abs(q - e.positions(t)).max() < 1e-8
    assert np.abs(v - e.velocities(t)).max() < 1e-5
    np.testing.assert_allclose(trajectory.value(e.config.duration + 5.0).ravel(), e.q0)


def test_ur5_limits_with_and_without_position_limits_and_speed_limits():
    """The UR5's joints have ±2π (±π) limits and 3.15-3.2 rad/s velocity limits: the
    motion stays within max_excursion of q0 and under amplitude × the speed limit."""
    plant = add_ur5(DiagramBuilder())
    config = ExcitationConfig(iterations=0, amplitude=0.5, max_excursion=0.8)
    e = design_excitation(plant, config, q0=UR5_HOME)
    assert isinstance(e, Excitation)
    t = np.linspace(0.0, config.duration, 10001)
    q, v = e.positions(t), e.velocities(t)
    assert np.all(q >= e.lower - 1e-12) and np.all(q <= e.upper + 1e-12)
    # Within 0.8 rad of q0, and the elbow (±π) within the central half of its range.
    np.testing.assert_allclose(e.upper - UR5_HOME, [0.8, 0.8, np.pi / 2 - 1.4, 0.8, 0.8, 0.8])
    np.testing.assert_allclose(UR5_HOME - e.lower, 0.8)
    limits = np.asarray(plant.GetVelocityUpperLimits())
    np.testing.assert_allclose(e.velocity_limit, 0.5 * limits)
    assert np.all(np.abs(v) <= 0.5 * limits + 1e-12)
    assert e.structural_rank == 48  # 36 base inertial parameters + 12 friction


def arm_log(trajectory, duration):
    result = drake_fdi.simulate_arm(monitor=False, trajectory=trajectory, duration=duration)
    return result.time, np.hstack([result["q"], result["v"]]), result["commanded_actuation"]


@pytest.mark.sim
def test_identified_on_the_excitation_holds_on_the_paper_trajectory(arm_excitation, arm_plant):
    """Tracked by the arm's PID, the excitation's log is as well conditioned as designed;
    the model identified from it leaves < 1 mJ on the paper's trajectory (measured 0.55 mJ)."""
    log = arm_log(arm_excitation.trajectory(), arm_excitation.config.duration)
    prior = EnergyModel.prior(arm_plant, PAPER_FRICTION, mass_error=0.05, friction_error=0.2)
    model = identify_energy_model(arm_plant, *log, prior=prior)
    excitation = model.report["excitation"]
    assert excitation["rank"] == 10
    # measured 14.59 on the log, 14.48 designed
    assert abs(excitation["condition_number"] / arm_excitation.condition_number - 1) < 0.05
    t, x, u = arm_log(drake_fdi.arm.paper_trajectory(), 8.0)
    r = EnergyBalance(arm_plant, model).residual(t, x, u, window=1.0)[t >= 1.0]
    before = EnergyBalance(arm_plant, prior).residual(t, x, u, window=1.0)[t >= 1.0]
    assert np.abs(r).max() < 1e-3 < 1.0 < np.abs(before).max()


def cross_trajectory_example():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "examples"))
    try:
        import cross_trajectory
    finally:
        sys.path.pop(0)
    return cross_trajectory


def test_the_study_uses_the_ur5_setup_of_the_tests():
    """examples/cross_trajectory.py repeats tests/robots.py's UR5 (standalone): the same."""
    import robots

    study = cross_trajectory_example()
    assert study.UR5_GAINS == robots.UR5_GAINS and study.UR5_FRICTION == robots.UR5_FRICTION
    t = np.linspace(0.0, 10.0, 97)
    ours, theirs = study.ur5_trajectory(), robots.ur5_trajectory()
    for s in t:
        np.testing.assert_array_equal(ours.value(s), theirs.value(s))
    with pytest.raises(ValueError, match=r"^robot must be one of \['arm', 'ur5'\], got 'panda'"):
        study.cross_trajectory("panda")


@pytest.mark.slow
@pytest.mark.sim
def test_cross_trajectory_study():
    """docs/identification.md's table: a model identified on the excitation holds on the
    usual trajectory (arm: max 0.11 mJ; UR5: 0.47 mJ, its end's integration error), better
    than the other way round (arm 0.56 mJ; UR5 99 mJ); on the UR5 the band calibrated on
    the other motion is 0.7 mJ against 0.15 J, and a 10 % loss of efficiency is seen after
    2 ms against 191 ms."""
    study = cross_trajectory_example()
    for robot, usual, factor in (
        ("arm", "paper trajectory", 1.5),
        ("ur5", "UR5 test trajectory", 10),
    ):
        result = study.cross_trajectory(robot)
        models = result["models"]
        on_usual = models["excitation"]["on"][usual]["max"]
        on_excitation = models[usual]["on"]["excitation"]["max"]
        assert factor * on_usual < on_excitation
        assert on_usual < 1e-3 < 0.5 < result["prior"][usual]["max"]
        if robot == "ur5":
            detection = study.ur5_detection(result)
            ours, theirs = detection["excitation"], detection[usual]
            assert ours["floor"] < 0.1 * theirs["floor"]
            assert ours["delay"] < 0.02 < theirs["delay"]
            assert abs(ours["magnitude"] - 0.1) < 1e-3
