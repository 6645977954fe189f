"""One run on any robot as a typed dataclass tree that reads and writes YAML.

    scenario = drake_fdi.load_scenario("run.yaml")
    result = drake_fdi.simulate_scenario(scenario)

``Scenario`` holds everything a run depends on: the robot (the paper's arm by default,
or a URDF/SDF: :class:`~drake_fdi.robot.RobotConfig`), the reference it tracks
(:mod:`drake_fdi.trajectories`), the controller (:class:`~drake_fdi.experiment.PidGains`
or :class:`~drake_fdi.experiment.InverseDynamicsGains`), the faults (a tagged list), the
plant's friction, the sensing, the monitor's model (model errors, or an identified
model), the monitor's settings (or none: a nominal recording, ``monitored: false``), the
simulator, the log
and the seed. It reads and writes with ``pydrake.common.yaml.yaml_load_typed`` /
``yaml_dump_typed`` (this module does not use ``from __future__ import annotations``:
they read the field types at run time), so a scenario is plain data that a campaign sends
to a worker — an identified model file's content is read when the YAML is loaded and
travels inside the scenario. Every field has a default; :meth:`Scenario.validate` runs
all the checks at once, and the loader refuses a key given twice or a fault without the
fields its kind needs::

    duration: 10.0
    robot: {model: ur5_robot.urdf, q0: {shoulder_lift_joint: -1.2, elbow_joint: 1.4}}
    trajectory: !Waypoints {times: [0, 5, 10], positions: [[...], [...], [...]]}
    controller: !InverseDynamicsGains {kp: [400.0], kd: [40.0]}
    faults:
    - !LossOfEfficiency {actuator: 1, fraction: 0.1, start: 5.0}
    sensing: {rate: 1000.0, ticks_per_revolution: 262144, position_noise: 1.0e-05}
    seed: 7
"""

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed
from pydrake.systems.analysis import SimulatorConfig

from drake_fdi._validation import check_finite, check_range
from drake_fdi._yaml import loads_typed, read_text
from drake_fdi.arm import PAPER_DURATION
from drake_fdi.excitation import ExcitationConfig
from drake_fdi.experiment import (
    STEPS_PER_VIBRATION_PERIOD,
    InverseDynamicsGains,
    PidGains,
    check_gain_rates,
    default_simulator_config,
)
from drake_fdi.faults import IncreasedResistance, LockedJoint, LossOfEfficiency, Vibration
from drake_fdi.friction import CoulombViscousFriction
from drake_fdi.monitor import MonitorConfig
from drake_fdi.robot import RobotConfig
from drake_fdi.sensing import SensingConfig
from drake_fdi.trajectories import PaperTrajectory, RandomWaypoints, Waypoints

__all__ = [
    "FrictionConfig",
    "ModelConfig",
    "Scenario",
    "dump_scenario",
    "load_scenario",
    "loads_scenario",
    "scenario_diagram",
    "simulate_scenario",
]

#: A run's duration above this is refused (s); below, its estimated cost is checked
#: when its diagram is built (:mod:`drake_fdi.campaign.cost`).
MAX_DURATION = 1e7


@dataclass
class FrictionConfig:
    """The plant's true joint friction, eq. (2) (default: the paper's, F_C = F_V = 1).

    Args:
        coulomb: F_C (N m or N), one value for every joint or one per joint, ≥ 0.
        viscous: F_V (N m s/rad or N s/m), likewise.
        velocity_tolerance: ε of the smoothed sign (rad/s or m/s).
    """

    coulomb: list[float] = field(default_factory=lambda: [1.0])
    viscous: list[float] = field(default_factory=lambda: [1.0])
    velocity_tolerance: float = 0.01

    def model(self, n: int | None = None) -> CoulombViscousFriction:
        """The friction model (sized to ``n`` joints when given).

        Args:
            n: the number of joints: ``coulomb`` and ``viscous`` must each have 1 value
                (every joint's) or n (ValueError naming the field otherwise); None: the
                model as given, unsized.
        """

        def values(name, value):
            value = list(value) if isinstance(value, list | tuple) else [value]
            if n is not None and len(value) not in (1, n):
                raise ValueError(
                    f"friction.{name} must have 1 value or one per joint ({n}), got {len(value)}"
                )
            return value[0] if len(value) == 1 else value

        friction = CoulombViscousFriction(
            values("coulomb", self.coulomb),
            values("viscous", self.viscous),
            self.velocity_tolerance,
        )
        return friction if n is None else friction.for_size(n)


@dataclass
class ModelConfig:
    """The monitor's model of the robot.

    Args:
        mass_error: the monitor's inertias are the plant's × (1 + this), in (−1, 1); the
            threshold covers it (eqs. 18–19).
        friction_error: the same for its friction.
        identified: path of an identified model (``drake-fdi identify``'s model.json;
            relative paths are resolved against the YAML file when it is loaded, and the
            file's content is read then, into ``identified_data``); overrides the errors:
            the monitor uses it, and its threshold is the monitor's floor.
        identified_data: the identified model's JSON text (filled by the loader; a
            scenario carries its model wherever it runs).
    """

    mass_error: float = 0.0
    friction_error: float = 0.0
    identified: str = ""
    identified_data: str = ""

    def validate(self) -> None:
        for name in ("mass_error", "friction_error"):
            e = check_finite(f"model.{name}", getattr(self, name))
            if not -1 < e < 1:
                raise ValueError(f"model.{name} must be in (-1, 1), got {e!r}")
        if (self.identified or self.identified_data) and (self.mass_error or self.friction_error):
            raise ValueError("model: give an identified model or model errors, not both")
        if self.identified and not self.identified_data:
            self.load(Path.cwd())  # a Scenario built in Python: paths from here
        if self.identified_data:
            try:
                data = json.loads(self.identified_data)
            except ValueError as e:
                raise ValueError(f"model.identified_data is not JSON: {e}") from None
            if not isinstance(data, dict) or "bodies" not in data:
                raise ValueError(
                    f"model.identified {self.identified!r} is not a model file (no 'bodies')"
                )

    def load(self, directory) -> None:
        """Resolves ``identified`` against ``directory`` and reads the file's content
        (nothing to do when the content is there already: it travelled with the run).

        Args:
            directory: the folder a relative ``identified`` path is read from (the YAML
                file's); a file that cannot be read or is not text is a ValueError
                naming it.
        """
        if not self.identified or self.identified_data:
            return
        path = Path(self.identified)
        if not path.is_absolute():
            path = (Path(directory) / path).resolve()
        self.identified = str(path)
        try:
            self.identified_data = Path(path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            reason = getattr(e, "strerror", None) or "not UTF-8 text"
            raise ValueError(
                f"model.identified: cannot read {str(path)!r}: {reason} (a relative path is "
                "read from the YAML file's folder)"
            ) from None


@dataclass
class Scenario:
    """One run (see the module docstring).

    Args:
        duration: simulated time (s); a run whose estimated memory or wall time exceeds
            the machine's limits is refused with the estimate when it is built.
        robot: the robot (:class:`~drake_fdi.robot.RobotConfig`; the paper's arm).
        trajectory: the reference: ``!PaperTrajectory`` (the arm's default),
            ``!Waypoints``, or ``!ExcitationConfig`` (a designed excitation around
            ``robot.q0``, for identification); a robot other than the arm needs one.
        controller: ``!PidGains`` (the arm's default: the paper's gains) or
            ``!InverseDynamicsGains`` (the default for other robots).
        faults: the injected faults (tagged in YAML: ``!LossOfEfficiency {...}``), each
            starting before the run's end.
        friction: the plant's true friction.
        sensing: the robot's sensing, or None for perfect state feedback.
        model: the monitor's model error or identified model.
        monitor: the monitor's settings.
        monitored: False for a run without a monitor (a nominal recording for
            identification or calibration).
        simulator: Drake's SimulatorConfig; None: RK3 at 1e-5 with steps of at most the
            sensors' period (or 1/1024 s).
        log_period: period (s) of the logs; 0: 1/1024 s, or the sensors' period.
        log_monitor: log the monitor's signals too.
        seed: the seed of every random source (sensor noise).
    """

    duration: float = PAPER_DURATION
    robot: RobotConfig = field(default_factory=RobotConfig)
    trajectory: PaperTrajectory | Waypoints | RandomWaypoints | ExcitationConfig | None = None
    controller: PidGains | InverseDynamicsGains | None = None
    faults: list[IncreasedResistance | LossOfEfficiency | LockedJoint | Vibration] = field(
        default_factory=list
    )
    friction: FrictionConfig = field(default_factory=FrictionConfig)
    sensing: SensingConfig | None = None
    model: ModelConfig = field(default_factory=ModelConfig)
    monitor: MonitorConfig = field(default_factory=MonitorConfig)
    monitored: bool = True
    simulator: SimulatorConfig | None = None
    log_period: float = 0.0
    log_monitor: bool = True
    seed: int = 0

    def validate(self) -> None:
        """ValueError naming the first bad field (all the checks the run would make that
        need no robot model; :func:`scenario_diagram` checks the rest against it)."""
        check_range("duration", self.duration, 0.0, MAX_DURATION)
        self.robot.validate()
        if self.trajectory is None and not self.robot.is_arm:
            raise ValueError(
                "trajectory: a robot other than the paper's arm needs a trajectory "
                "(!Waypoints or an excitation)"
            )
        if self.trajectory is not None:
            self.trajectory.validate()
        if self.controller is not None:
            if not isinstance(self.controller, PidGains | InverseDynamicsGains):
                raise ValueError(
                    "controller must be !PidGains or !InverseDynamicsGains, got "
                    f"{type(self.controller).__name__}"
                )
            self.controller.validate("controller")
        if not isinstance(self.faults, list):
            raise ValueError(f"faults must be a list of tagged faults, got {self.faults!r}")
        for i, fault in enumerate(self.faults):
            try:
                fault.validate()
            except ValueError as e:
                raise ValueError(f"faults[{i}]: {e}") from None
            if fault.start >= self.duration:
                raise ValueError(
                    f"faults[{i}]: start = {fault.start:g} s is not before the run's end "
                    f"(duration {self.duration:g} s)"
                )
        self.friction.model()
        if self.sensing is not None:
            self.sensing.validate()
        self.model.validate()
        if not isinstance(self.monitored, bool):
            raise ValueError(f"monitored must be true or false, got {self.monitored!r}")
        self.monitor.validate()
        check_range("log_period", self.log_period, 0.0, 1.0, low_open=False, why="1 s at most")
        if self.log_period and self.log_period >= self.duration:
            raise ValueError(
                f"log_period must be shorter than the run ({self.duration:g} s), got "
                f"{self.log_period!r}"
            )
        if self.simulator is not None:
            _check_simulator(self.simulator, self.faults)
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, int)
            or not (0 <= self.seed < 2**32)
        ):
            raise ValueError(f"seed must be an integer in [0, 2**32), got {self.seed!r}")

    def simulator_config(self) -> SimulatorConfig:
        """``simulator``, or the default with steps of at most the sensors' period (one
        integrator step per sensor sample)."""
        if self.simulator is not None:
            return self.simulator
        config = default_simulator_config()
        if self.sensing is not None:
            config.max_step_size = 1.0 / self.sensing.rate
        return config


def _check_simulator(config: SimulatorConfig, faults) -> None:
    from pydrake.systems.analysis import GetIntegrationSchemes

    schemes = GetIntegrationSchemes()
    if config.integration_scheme not in schemes:
        raise ValueError(
            f"simulator.integration_scheme must be one of {sorted(schemes)}, got "
            f"{config.integration_scheme!r}"
        )
    check_range("simulator.max_step_size", config.max_step_size, 0.0, 1.0)
    if config.use_error_control:
        check_range("simulator.accuracy", config.accuracy, 0.0, 1.0)
    for i, fault in enumerate(faults):
        frequency = getattr(fault, "frequency", None)
        if frequency and frequency * STEPS_PER_VIBRATION_PERIOD * config.max_step_size > 1:
            raise ValueError(
                f"faults[{i}]: frequency {frequency:g} Hz needs steps <= 1/"
                f"({STEPS_PER_VIBRATION_PERIOD} f); simulator.max_step_size is "
                f"{config.max_step_size:g} s"
            )


def load_scenario(path) -> Scenario:
    """The Scenario of a YAML file, its relative paths (the robot's model, an identified
    model) resolved against the file's folder and those files read into it; ValueError
    naming the file and what is wrong.

    Args:
        path: the YAML file (str or Path).
    """
    path = Path(path)
    text = read_text(path, "scenario")
    return loads_scenario(text, directory=path.resolve().parent, what=f"scenario {str(path)!r}")


def loads_scenario(text: str, *, directory=None, what: str = "scenario") -> Scenario:
    """The Scenario of a YAML text; relative paths resolved against ``directory``
    (default: the current folder).

    Args:
        text: the Scenario's YAML (:func:`dump_scenario`'s, or written by hand), checked
            strictly and validated.
        directory: the folder relative paths in it are resolved against (str or Path);
            None: the current folder.
        what: what the errors start with (:func:`load_scenario` gives the file).
    """
    directory = Path.cwd() if directory is None else Path(directory)
    check_scenario_tree(text, what)
    return loads_typed(
        Scenario, text, what, prepare=lambda scenario: resolve_paths(scenario, directory)
    )


def check_scenario_tree(text, what: str = "scenario", where: str = "") -> None:
    """ValueError naming the first field of a Scenario's YAML ``text`` (or parsed tree)
    whose value has the wrong shape (``faults: 3``, ``q0: [1.0, 2.0]``), before Drake's
    loader turns it into its own words; text that is not YAML is left to that loader.

    Args:
        text: the Scenario's YAML text, or its tree as
            :func:`drake_fdi.campaign._yaml.read_tree` gives it.
        what: what the error starts with (the file).
        where: the Scenario's place in its file (``"base"`` in a campaign); empty: the
            top level.
    """
    from drake_fdi.campaign._yaml import check_types, read_tree

    if isinstance(text, str):
        try:
            tree = read_tree(text)
        except ValueError:
            return  # loads_typed says where the text is not YAML
    else:
        tree = text
    if not isinstance(tree, dict):
        return
    prefix = f"{where}." if where else ""
    robot = tree.get("robot")
    if isinstance(robot, dict) and "q0" in robot and not isinstance(robot["q0"], dict):
        raise ValueError(
            f"{what}: {prefix}robot.q0 must map joint names to positions "
            f"({{elbow_joint: 1.4}}; joints not named: 0), got {robot['q0']!r}"
        )
    if "faults" in tree and not isinstance(tree["faults"], list):
        raise ValueError(
            f"{what}: {prefix}faults must be a list of tagged faults (- !LossOfEfficiency "
            f"{{actuator: 1, fraction: 0.1, start: 5.0}}), got {tree['faults']!r}"
        )
    try:
        check_types(Scenario, tree, where)
    except ValueError as e:
        raise ValueError(f"{what}: {e}") from None


def resolve_paths(scenario: Scenario, directory) -> Scenario:
    """Resolves ``scenario``'s relative paths against ``directory`` and reads the files
    they name (the robot's model, an identified model) into it, in place: the scenario
    then runs anywhere (a worker on another machine); returns it."""
    scenario.robot = scenario.robot.resolved(directory)
    scenario.model.load(directory)
    return scenario


def dump_scenario(scenario: Scenario) -> str:
    """The YAML text of ``scenario`` (loads back to an equal Scenario).

    Args:
        scenario: the :class:`Scenario`; the files it names should have been read into
            it (as :func:`load_scenario` does) for the text to run anywhere.
    """
    return yaml_dump_typed(scenario)


def scenario_diagram(scenario: Scenario, *, check_cost: bool = True):
    """The :class:`~drake_fdi.experiment.ExperimentDiagram` of ``scenario``; with
    ``check_cost``, a run whose estimated memory or wall time exceeds the limits of
    :mod:`drake_fdi.campaign.cost` is refused (ValueError with the estimate).

    Args:
        scenario: the run; it is validated (:meth:`Scenario.validate`), then checked
            against its robot (each fault's actuator exists, the identified model
            fits the plant): ValueError naming the field otherwise.
        check_cost: estimate the run's memory and wall time and refuse it past the
            limits; False: build it whatever its cost (a campaign checks its own).
    """
    from pydrake.systems.framework import DiagramBuilder

    from drake_fdi.experiment import build_tracking_diagram
    from drake_fdi.model import EnergyModel
    from drake_fdi.robot import add_robot, home_positions
    from drake_fdi.trajectories import reference

    scenario.validate()
    builder = DiagramBuilder()
    plant = add_robot(builder, scenario.robot)
    n = plant.num_velocities()
    for i, fault in enumerate(scenario.faults):
        if fault.actuator >= plant.num_actuators():
            raise ValueError(
                f"faults[{i}]: actuator {fault.actuator} does not exist; the robot has "
                f"{plant.num_actuators()} actuators (0..{plant.num_actuators() - 1})"
            )
    spec = scenario.trajectory or PaperTrajectory()
    trajectory = reference(spec, plant, q0=home_positions(plant, scenario.robot))
    controller = scenario.controller or (
        PidGains() if scenario.robot.is_arm else InverseDynamicsGains()
    )
    check_gain_rates(
        plant, controller, trajectory.value(trajectory.start_time()).ravel(), "controller"
    )
    options = {}
    if scenario.monitored and scenario.model.identified_data:
        data = json.loads(scenario.model.identified_data)
        try:
            options["monitor_model"] = EnergyModel.from_dict(data, plant)
        except (ValueError, KeyError, TypeError) as e:
            raise ValueError(f"model.identified {scenario.model.identified!r}: {e}") from None
    else:
        options["model_mass_error"] = scenario.model.mass_error
        options["model_friction_error"] = scenario.model.friction_error
    handles = build_tracking_diagram(
        builder,
        plant,
        trajectory=trajectory,
        gains=controller,
        friction=scenario.friction.model(n),
        faults=list(scenario.faults),
        monitor=scenario.monitored,
        monitor_config=dataclasses.replace(scenario.monitor),
        sensing=scenario.sensing,
        seed=scenario.seed,
        log_period=scenario.log_period or None,
        log_monitor=scenario.log_monitor,
        **options,
    )
    if not check_cost:
        return handles
    handles.check_cost(scenario.duration)
    return handles


def simulate_scenario(scenario: Scenario, *, progress=None):
    """Simulates ``scenario``; returns its :class:`~drake_fdi.results.SimulationResult`
    (the scenario's YAML in ``result.metadata["scenario"]``).

    Args:
        scenario: the run, built by :func:`scenario_diagram` (its checks and cost
            limits) and simulated for its ``duration`` with its
            :meth:`~Scenario.simulator_config`.
        progress: called as ``progress(t, duration)`` as the simulation advances (as
            for :meth:`~drake_fdi.experiment.ExperimentDiagram.simulate`); None: not
            called.
    """
    handles = scenario_diagram(scenario)
    result = handles.simulate(
        scenario.duration, simulator_config=scenario.simulator_config(), progress=progress
    )
    result.metadata["scenario"] = dump_scenario(scenario)
    return result
