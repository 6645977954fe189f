"""Scenario: one run on any robot in YAML — robots, trajectories, controllers, checks."""

import os
import shutil

import numpy as np
import pytest

import drake_fdi
from drake_fdi.experiment import InverseDynamicsGains, PidGains
from drake_fdi.robot import RobotConfig
from drake_fdi.scenario import (
    Scenario,
    dump_scenario,
    load_scenario,
    loads_scenario,
    scenario_diagram,
    simulate_scenario,
)
from drake_fdi.sensing import SensingConfig
from drake_fdi.trajectories import Waypoints
from robots import UR5_URDF, find_robot_file


@pytest.mark.sim
def test_same_seed_same_run_other_seed_other_run():
    sensing = SensingConfig(position_noise=1e-4, torque_noise=0.5)
    runs = [
        drake_fdi.simulate_arm(duration=0.5, sensing=sensing, seed=s, monitor=False)
        for s in (7, 7, 8)
    ]
    assert np.array_equal(runs[0]["q_measured"], runs[1]["q_measured"])
    assert np.array_equal(runs[0]["actuation_measured"], runs[1]["actuation_measured"])
    assert not np.array_equal(runs[0]["q_measured"], runs[2]["q_measured"])


@pytest.mark.sim
def test_yaml_round_trip_gives_the_identical_run():
    scenario = Scenario(
        duration=1.5,
        seed=11,
        sensing=SensingConfig(torque_noise=0.3),
        faults=[drake_fdi.LossOfEfficiency(1, 0.3, 0.8)],
    )
    text = dump_scenario(scenario)
    assert "!LossOfEfficiency" in text and "seed: 11" in text
    again = loads_scenario(text)
    assert dump_scenario(again) == text
    first, second = simulate_scenario(scenario), simulate_scenario(again)
    for name in first.names:
        assert np.array_equal(first[name], second[name], equal_nan=True), name
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['nonsense'\]; expected some of"):
        loads_scenario("nonsense: 1\n")
    with pytest.raises(ValueError, match=r"position_noise must be in \[0, 1\]"):
        loads_scenario("sensing: {position_noise: 5.0}\n")


UR5_HOME = {"shoulder_lift_joint": -1.2, "elbow_joint": 1.4, "wrist_1_joint": -1.6}


def ur5_yaml(model: str, *, fault: str = "", extra: str = "") -> str:
    """A UR5 run in YAML: waypoints around a bent pose, inverse-dynamics tracking."""
    home = [0.0, -1.2, 1.4, -1.6, -1.5, 0.0]
    away = [0.5, -0.8, 1.0, -1.2, -1.1, 0.6]
    return f"""\
duration: 4.0
robot: {{model: {model}, q0: {UR5_HOME}}}
trajectory: !Waypoints
  times: [0.0, 2.0, 4.0]
  positions: [{home}, {away}, {home}]
controller: !InverseDynamicsGains {{kp: [400.0], kd: [40.0]}}
friction: {{coulomb: [1.0], viscous: [0.5]}}
faults: [{fault}]
monitor: {{isolator: {{horizon: 1.0}}}}
{extra}"""


@pytest.fixture(scope="module")
def ur5_folder(tmp_path_factory):
    """A folder with a copy of the UR5's URDF and a scenario naming it by a relative path."""
    folder = tmp_path_factory.mktemp("ur5")
    shutil.copy(find_robot_file(UR5_URDF), folder / "ur5.urdf")
    fault = "!LossOfEfficiency {actuator: 1, fraction: 0.1, start: 2.0}"
    (folder / "run.yaml").write_text(ur5_yaml("ur5.urdf", fault=fault))
    return folder


@pytest.mark.sim
def test_a_urdf_robot_runs_from_yaml_and_the_scenario_carries_it(ur5_folder, tmp_path):
    scenario = load_scenario(ur5_folder / "run.yaml")
    assert scenario.robot.model == str(ur5_folder / "ur5.urdf")  # resolved when loaded
    assert "<robot" in scenario.robot.model_data  # and read: it travels with the run
    # the scenario runs where the URDF is not: from its YAML in another folder
    (tmp_path / "again.yaml").write_text(dump_scenario(scenario))
    os.rename(ur5_folder / "ur5.urdf", ur5_folder / "moved.urdf")
    try:
        result = simulate_scenario(load_scenario(tmp_path / "again.yaml"))
    finally:
        os.rename(ur5_folder / "moved.urdf", ur5_folder / "ur5.urdf")
    d = result.diagnosis
    assert result.metadata["actuator_names"][1] == "shoulder_lift_joint"
    assert np.abs(result["residual"][result.time < 2.0]).max() < 1e-5  # exact, noise-free
    assert 2.0 < d.detection_time < 2.5
    assert d.isolated_faults == pytest.approx({"shoulder_lift_joint-f2": 0.1}, rel=1e-3)
    error = np.abs(result["q"] - result["q_desired"]).max(axis=0)
    assert error[:5].max() < 0.05  # it tracks; the light last wrist link lags where its
    assert error[5] < 0.25  # 1 N m of Coulomb friction switches (measured 0.18 rad)


@pytest.mark.sim
def test_a_nominal_recording_has_no_monitor():
    result = simulate_scenario(Scenario(duration=1.0, monitored=False))
    assert result.diagnosis is None and "residual" not in result
    assert {"q", "v", "commanded_actuation"} <= set(result.names)


@pytest.mark.sim
def test_the_monitor_log_of_a_run_is_what_its_robot_measures():
    sensed = simulate_scenario(
        Scenario(duration=0.5, monitored=False, sensing=SensingConfig(position_noise=1e-4))
    )
    t, x, u = sensed.monitor_log()
    assert np.array_equal(x, np.hstack([sensed["q_measured"], sensed["v_measured"]]))
    assert np.array_equal(u, sensed["actuation_measured"]) and np.array_equal(t, sensed.time)
    _, x_true, u_true = sensed.monitor_log("true")
    assert np.array_equal(x_true[:, :2], sensed["q"]) and not np.array_equal(x_true, x)
    assert np.array_equal(u_true, sensed["commanded_actuation"])
    exact = simulate_scenario(Scenario(duration=0.5, monitored=False))
    assert np.array_equal(exact.monitor_log()[1][:, 2:], exact["v"])
    with pytest.raises(ValueError, match=r"signals='measured': the run has no measured"):
        exact.monitor_log("measured")
    with pytest.raises(ValueError, match=r"signals must be 'auto', 'measured' or 'true'"):
        exact.monitor_log("estimated")


@pytest.mark.sim
def test_sensing_starts_holding_the_robot_against_gravity(ur5_folder):
    """The command hold and the monitor's torque filter start at the gravity torque of
    q0: from 0 they read as a 30 N m step on the UR5's shoulder, which the observer took
    for a fault (10 N m at 16 ms, thresholds calibrated at 15 N m)."""
    scenario = load_scenario(ur5_folder / "run.yaml")
    scenario.faults, scenario.duration = [], 0.5
    scenario.sensing = SensingConfig(position_noise=1e-5, torque_noise=0.1, monitor_cutoff=10.0)
    scenario.monitor = drake_fdi.MonitorConfig(observe=True)
    result = simulate_scenario(scenario)
    u0 = result["actuation_measured"][0]
    assert abs(u0[1]) > 25.0  # N m: the shoulder lift holds the arm at t = 0
    np.testing.assert_allclose(u0, result["commanded_actuation"][1], atol=2.0)
    assert np.abs(result["observer_residual"]).max() < 1.0  # N m, was 10


def test_sensing_aligns_the_integrator_with_the_sensors():
    scenario = Scenario(sensing=SensingConfig(rate=500.0))
    assert scenario.simulator_config().max_step_size == pytest.approx(1 / 500)
    assert Scenario().simulator_config().max_step_size == pytest.approx(1 / 1024)


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "duration: 2.0\nduration: 3.0\n",
            r"line 2: key 'duration' given twice \(first on line 1\); give each key once",
        ),
        (
            "faults:\n- !LossOfEfficiency {actuator: 1, start: 1.0}\n",
            r"line 2: !LossOfEfficiency needs fraction \(a fault is not run on a default",
        ),
        (
            "faults:\n- !Vibration {actuator: 0, amplitude: 1.0, start: 1.0}\n",
            r"!Vibration needs frequency",
        ),
        (
            "duration: 5.0\nfaults:\n- !LossOfEfficiency {actuator: 1, fraction: 0.1, "
            "start: 6.0}\n",
            r"faults\[0\]: start = 6 s is not before the run's end \(duration 5 s\)",
        ),
        ("duration: 1.0\nlog_period: 2.0\n", r"log_period must be in \[0, 1\]"),
        ("duration: 0.5\nlog_period: 0.5\n", r"log_period must be shorter than the run"),
        ("simulator: {accuracy: .nan}\n", r"simulator.accuracy must be a finite number"),
        (
            "simulator: {integration_scheme: bogus}\n",
            r"simulator.integration_scheme must be one of \[",
        ),
        (
            "faults: 3\n",
            r"^scenario: faults must be a list of tagged faults \(- !LossOfEfficiency "
            r"\{actuator: 1, fraction: 0.1, start: 5.0\}\), got 3$",
        ),
        (
            "robot: {q0: [1.0, 2.0]}\n",
            r"^scenario: robot.q0 must map joint names to positions \(\{elbow_joint: 1.4\}; "
            r"joints not named: 0\), got \[1.0, 2.0\]$",
        ),
        (
            "controller: !PidGains {kp: [-1.0, 1.0], ki: [0.0], kd: [1.0]}\n",
            r"^scenario: controller.kp\[0\] \(!PidGains\) must be in \[0, 1e\+08\], got -1 "
            r"\(a negative gain pushes the joint away from its reference\)$",
        ),
        (
            "controller: !InverseDynamicsGains {kd: [-40.0]}\n",
            r"^scenario: controller.kd \(!InverseDynamicsGains\) must be in \[0, 2000\], got "
            r"-40 \(a negative",
        ),
        (
            "controller: !InverseDynamicsGains {ki: [-1.0]}\n",
            r"^scenario: controller.ki \(!InverseDynamicsGains\) must be in \[0, 1e\+09\]",
        ),
        (
            "controller: !PidGains {kp: [1e12], ki: [0.0], kd: [1e12]}\n",
            r"^scenario: controller.kp \(!PidGains\) must be in \[0, 1e\+08\], got 1e\+12 "
            r"\(a plausible bound: larger gains make the loop too stiff to simulate\)$",
        ),
        (
            "robot: {model: package://drake/nowhere.urdf}\n",
            r"^scenario: robot.model 'package://drake/nowhere.urdf': resolves to '.*nowhere"
            r".urdf', which does not exist$",
        ),
        (
            "robot: {model: package://nopkg/x.urdf}\n",
            r"^scenario: robot.model 'package://nopkg/x.urdf': URI .* unknown package 'nopkg'$",
        ),
        ("[1, 2]\n", r"expected a mapping of fields, got list"),
        ("duration: [\n", r"line \d+: not valid YAML"),
        ("\x00\x01binary", r"not a YAML text \(a NUL byte"),
        ("", r"the YAML is empty"),
        ("robot: {model: robot.stl}\n", r"robot.model must be 'arm', a .urdf or .sdf file"),
        (
            f"robot: {{model: {find_robot_file(UR5_URDF)}}}\n",
            r"trajectory: a robot other than the paper's arm needs",
        ),
        ("robot: {model: nowhere.urdf}\n", r"robot.model: cannot read '.*nowhere.urdf': No such"),
        ("monitored: maybe\n", r"^scenario: monitored must be true or false, got 'maybe'$"),
    ],
)
def test_a_scenario_is_refused_before_it_runs_naming_the_field(text, message):
    with pytest.raises(ValueError, match=message):
        loads_scenario(text)


def test_robots_the_method_does_not_apply_to_are_refused_at_build(tmp_path):
    planar = """<robot name="p"><link name="base"/><link name="l1"><inertial><mass value="1"/>
      <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <joint name="slide" type="planar"><parent link="base"/><child link="l1"/></joint>
      </robot>"""
    (tmp_path / "planar.urdf").write_text(planar)
    cases = [
        (
            RobotConfig(model=str(tmp_path / "planar.urdf")),
            r"joint 'slide' is a planar joint; the energy balance here covers revolute",
        ),
        (
            RobotConfig(model="package://drake/examples/acrobot/Acrobot.urdf"),
            r"one actuator per tracked joint; got nq = 2, nv = 2, nu = 1",
        ),
        (
            RobotConfig(model=str(find_robot_file(UR5_URDF)), joints=["elbow", "wrist"]),
            r"robot.joints: no revolute or prismatic joint \['elbow', 'wrist'\]",
        ),
        (
            RobotConfig(model=str(find_robot_file(UR5_URDF)), base="nowhere"),
            r"robot.base: no link 'nowhere'",
        ),
    ]
    line = Waypoints(times=[0.0, 1.0], positions=[[0.0, 0.0], [0.1, 0.1]])
    for robot, message in cases:
        with pytest.raises(ValueError, match=message):
            scenario_diagram(Scenario(duration=1.0, robot=robot, trajectory=line))


def test_a_waypoint_jump_faster_than_the_joint_can_move_is_refused_naming_it():
    arm = (
        "trajectory: !Waypoints {times: [0, 0.001, 2.0], positions: [[-1.57, 0], [2.83, 0], "
        "[2.83, 0]]}\nduration: 2.0\n"
    )
    with pytest.raises(ValueError) as e:
        scenario_diagram(loads_scenario(arm))
    assert str(e.value) == (
        "trajectory: waypoint 1 (t = 0.001 s) needs joint 'J1' at 6.6e+03 rad/s on the way "
        "from waypoint 0, above 50 rad/s, a plausible bound (the model states no limit): "
        "move the waypoint or give more time"
    )
    ur5 = RobotConfig(model=str(find_robot_file(UR5_URDF)))
    fast = Waypoints(times=[0.0, 0.5], positions=[[0.0] * 6, [0.0, 0.0, 2.0, 0.0, 0.0, 0.0]])
    with pytest.raises(ValueError) as e:  # rest to rest, 2 rad in 0.5 s: 6 rad/s at most
        scenario_diagram(Scenario(duration=2.0, robot=ur5, trajectory=fast))
    assert str(e.value) == (
        "trajectory: waypoint 1 (t = 0.5 s) needs joint 'elbow_joint' at 6 rad/s on the way "
        "from waypoint 0, above its velocity limit 3.15 rad/s (the model's): move the waypoint "
        "or give more time"
    )
    jerky = Waypoints(times=[0.0, 0.05, 1.0], positions=[[0.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    with pytest.raises(
        ValueError,
        match=r"^trajectory: waypoint 1 \(t = 0.05 s\) needs joint "
        r"'J1' to accelerate at .* rad/s² on the way from waypoint 0, above "
        r"1000 rad/s², a plausible bound",
    ):
        scenario_diagram(Scenario(duration=1.0, trajectory=jerky))
    slow = Waypoints(times=[0.0, 2.0], positions=[[-1.57, 0.0], [-1.0, 0.5]])
    scenario_diagram(Scenario(duration=2.0, trajectory=slow))  # a plausible motion builds


def test_pid_gains_too_stiff_for_the_robots_inertia_are_refused_naming_the_joint():
    # within the absolute bounds, but 4.4e6 /s over J2's inertia: this crawled at
    # microsecond steps (22 s of wall time for 0.05 s simulated)
    stiff = "duration: 0.05\ncontroller: !PidGains {kp: [1e8], ki: [0.0], kd: [1e7]}\n"
    with pytest.raises(ValueError) as e:
        scenario_diagram(loads_scenario(stiff))
    assert str(e.value) == (
        "controller.kp (!PidGains) = 1e+08 on joint 'J1' is 6.9e+06 1/s² over its inertia "
        "14.5 at the start: above 1e+06 1/s², a plausible bound (the loop would be too stiff "
        "to simulate); lower it"
    )
    soft = stiff.replace("kp: [1e8]", "kp: [1e4]")
    with pytest.raises(ValueError, match=r"^controller.kd \(!PidGains\) = 1e\+07 on joint 'J1'"):
        scenario_diagram(loads_scenario(soft))
    scenario_diagram(loads_scenario(soft.replace("kd: [1e7]", "kd: [600.0]")))  # the paper's


def test_urdf_joints_a_simulation_cannot_hold_are_refused_naming_them(tmp_path):
    inertial = (
        '<inertial><mass value="{m}"/><inertia ixx="0.1" iyy="0.1" izz="0.1" '
        'ixy="0" ixz="0" iyz="0"/></inertial>'
    )
    joint = (
        '<joint name="{name}" type="revolute"><parent link="{parent}"/><child '
        'link="{child}"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" '
        'velocity="5"/>{extra}</joint>'
    )

    def urdf(mass2=1.0, mimic=""):
        return (
            '<robot name="r"><link name="base"/>'
            f'<link name="l1">{inertial.format(m=1.0)}</link>'
            f'<link name="l2">{inertial.format(m=mass2)}</link>'
            + joint.format(name="j1", parent="base", child="l1", extra="")
            + joint.format(name="j2", parent="l1", child="l2", extra=mimic)
            + "</robot>"
        )

    two = Waypoints(times=[0.0, 1.0], positions=[[0.0, 0.0], [0.1, 0.1]])
    one = Waypoints(times=[0.0, 1.0], positions=[[0.0], [0.1]])
    (tmp_path / "mimic.urdf").write_text(urdf(mimic='<mimic joint="j1" multiplier="1"/>'))
    mimic = str(tmp_path / "mimic.urdf")
    with pytest.raises(ValueError) as e:
        scenario_diagram(Scenario(duration=1.0, robot=RobotConfig(model=mimic), trajectory=two))
    assert str(e.value) == (
        f"robot.joints: joint 'j2' of {mimic!r} mimics 'j1' (a URDF <mimic>), a coupling a "
        "continuous plant cannot hold: it would move and be actuated on its own; leave it out "
        "of robot.joints (it is then welded at its q0)"
    )
    left_out = RobotConfig(model=mimic, joints=["j1"])  # handled: the mimic joint welded
    assert scenario_diagram(Scenario(duration=1.0, robot=left_out, trajectory=one)).plant
    from drake_fdi.robot import robot_plant

    assert robot_plant(RobotConfig(model=mimic)).num_velocities() == 2  # a log measures it
    (tmp_path / "heavy.urdf").write_text(urdf(mass2=-5.0))
    heavy = str(tmp_path / "heavy.urdf")
    for build in (
        lambda: robot_plant(RobotConfig(model=heavy)),
        lambda: scenario_diagram(
            Scenario(duration=1.0, robot=RobotConfig(model=heavy), trajectory=two)
        ),
    ):
        with pytest.raises(ValueError) as e:
            build()
        assert str(e.value) == (
            f"robot.model {heavy!r}: link 'l2' has mass -5.0; a link's mass must be a finite "
            "number >= 0 (kg)"
        )


def test_a_robot_tracking_some_of_its_joints_builds_with_their_actuators():
    ur5 = RobotConfig(model=str(find_robot_file(UR5_URDF)), joints=["elbow_joint"])
    one = Waypoints(times=[0.0, 1.0], positions=[[0.0], [0.1]])
    handles = scenario_diagram(Scenario(duration=1.0, robot=ur5, trajectory=one))
    assert handles.metadata["actuator_names"] == ["elbow_joint"]
    acrobot = RobotConfig(
        model="package://drake/examples/acrobot/Acrobot.urdf", joints=["shoulder"]
    )  # its one transmission is the elbow's: the shoulder gets an actuator of its own
    handles = scenario_diagram(Scenario(duration=1.0, robot=acrobot, trajectory=one))
    assert handles.metadata["actuator_names"] == ["shoulder"]


def test_gains_and_trajectories_of_the_wrong_size_name_the_field():
    ur5 = RobotConfig(model=str(find_robot_file(UR5_URDF)))
    six = Waypoints(times=[0.0, 1.0], positions=[[0.0] * 6, [0.1] * 6])
    with pytest.raises(ValueError, match=r"^controller.kp must have length 6, got length 2$"):
        scenario_diagram(Scenario(duration=1.0, robot=ur5, trajectory=six, controller=PidGains()))
    two = Waypoints(times=[0.0, 1.0], positions=[[0.0] * 2, [0.1] * 2])
    with pytest.raises(ValueError, match=r"trajectory.positions rows must have one value per "):
        scenario_diagram(Scenario(duration=1.0, robot=ur5, trajectory=two))
    with pytest.raises(
        ValueError, match=r"faults\[0\]: actuator 6 does not exist; the robot has 6"
    ):
        scenario_diagram(
            Scenario(
                duration=1.0,
                robot=ur5,
                trajectory=six,
                faults=[drake_fdi.LossOfEfficiency(6, 0.1, 0.5)],
            )
        )
    wide = Waypoints(times=[0.0, 1.0], positions=[[0.0] * 6, [0.0, 0.0, 9.0, 0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"joint 'elbow_joint' leaves its limits"):
        scenario_diagram(Scenario(duration=1.0, robot=ur5, trajectory=wide))


@pytest.mark.sim
def test_the_arm_with_a_designed_excitation_and_the_default_controllers():
    from drake_fdi.excitation import ExcitationConfig

    text = (
        "duration: 6.0\nrobot: {q0: {J1: -1.5708}}\n"
        "trajectory: !ExcitationConfig {duration: 5.0, iterations: 20}\nmonitored: false\n"
    )
    scenario = loads_scenario(text)
    assert isinstance(scenario.trajectory, ExcitationConfig)
    result = simulate_scenario(scenario)
    q = result["q_desired"]
    assert np.ptp(q[:, 0]) > 0.3 and np.ptp(q[:, 1]) > 0.3  # both joints move
    assert np.abs(q[result.time >= 5.0] - [-1.5708, 0.0]).max() < 1e-9  # at rest at q0
    assert isinstance(Scenario().controller or PidGains(), PidGains)
    assert InverseDynamicsGains().kp == [400.0]


def test_random_waypoints_are_a_seeded_smooth_motion_inside_the_limits():
    from pydrake.systems.framework import DiagramBuilder

    from drake_fdi.trajectories import RandomWaypoints, reference
    from robots import add_ur5

    plant = add_ur5(DiagramBuilder())
    q0 = np.array([0.0, -1.2, 1.4, -1.6, -1.5, 0.0])
    spec = RandomWaypoints(seed=3, count=5, duration=10.0)
    a, b = spec.waypoints(plant, q0), RandomWaypoints(seed=3).waypoints(plant, q0)
    assert a == b and a != RandomWaypoints(seed=4).waypoints(plant, q0)
    q = np.array(a.positions)
    assert a.times == pytest.approx(np.linspace(0.0, 10.0, 7).tolist())
    np.testing.assert_array_equal(q[0], q0)
    np.testing.assert_array_equal(q[-1], q0)
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    span = upper - lower  # the UR5's joints: +-2 pi
    assert np.all(q >= lower + 0.1 * span) and np.all(q <= upper - 0.1 * span)
    assert np.all(np.abs(q - q0) <= 0.3 * 0.5 * span + 1e-12)
    moves = q[1:-1] - q0
    # every joint moves, and no two in proportion (Remark 2): correlations below 1
    assert np.all(np.abs(moves).max(axis=0) > 0.1)
    assert np.abs(np.corrcoef(moves.T)[np.triu_indices(6, 1)]).max() < 0.99
    path = reference(spec, plant, q0=q0)
    assert path.end_time() == 10.0
    np.testing.assert_allclose(path.value(0.0).ravel(), q0)
    with pytest.raises(ValueError, match=r"^trajectory.count must be an integer in \[1, 100\]"):
        RandomWaypoints(count=0).validate()
    with pytest.raises(ValueError, match=r"^trajectory.amplitude must be in \(0, 1\], got 2"):
        RandomWaypoints(amplitude=2).validate()
    with pytest.raises(ValueError, match=r"^trajectory: !RandomWaypoints seed 3: trajectory: "):
        reference(RandomWaypoints(seed=3, count=50, duration=0.05, amplitude=1.0), plant, q0)


def test_random_waypoints_load_from_yaml():
    scenario = loads_scenario(
        "duration: 10.0\ntrajectory: !RandomWaypoints {seed: 7, count: 4, duration: 10.0}\n"
    )
    assert scenario.trajectory == drake_fdi.RandomWaypoints(seed=7, count=4, duration=10.0)


def test_waypoints_of_the_wrong_width_list_the_joints_and_name_robot_joints(arm_plant):
    from drake_fdi.trajectories import reference

    with pytest.raises(ValueError) as e:
        reference(Waypoints(times=[0.0, 1.0], positions=[[0.0], [0.1]]), arm_plant)
    assert str(e.value) == (
        "trajectory.positions rows must have one value per joint (2: J1, J2), got 1; "
        "robot.joints selects the joints a run tracks and actuates (the others are welded "
        "at q0, e.g. a gripper's fingers)"
    )
