"""A run of the paper's arm as one typed dataclass tree that reads and writes YAML.

    scenario = drake_fdi.load_scenario("run.yaml")
    result = drake_fdi.simulate_scenario(scenario)

``Scenario`` holds everything a run depends on: duration, trajectory, controller gains,
the faults (a tagged list), the plant's friction, the sensing, the monitor's model error
or identified model, the monitor's settings, the simulator's configuration, the log and
the seed. It reads and writes with ``pydrake.common.yaml.yaml_load_typed`` /
``yaml_dump_typed`` (this module does not use ``from __future__ import annotations``:
they read the field types at run time), so a scenario is plain data that a campaign sends
to a worker. Every field has a default; values are checked where they are used
(:meth:`Scenario.validate` runs all the checks at once)::

    duration: 20.0
    faults:
    - !LossOfEfficiency {actuator: 1, fraction: 0.05, start: 10.0}
    sensing: {rate: 1000.0, ticks_per_revolution: 262144, position_noise: 1.0e-05}
    seed: 7
"""

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.systems.analysis import SimulatorConfig

from drake_fdi._validation import as_finite_vector, check_finite, check_range
from drake_fdi.experiment import PidGains, default_simulator_config
from drake_fdi.faults import IncreasedResistance, LockedJoint, LossOfEfficiency, Vibration
from drake_fdi.friction import CoulombViscousFriction
from drake_fdi.monitor import MonitorConfig
from drake_fdi.paper import PAPER_DURATION
from drake_fdi.sensing import SensingConfig

__all__ = [
    "FrictionConfig",
    "ModelConfig",
    "Scenario",
    "dump_scenario",
    "load_scenario",
    "scenario_diagram",
    "simulate_scenario",
]


@dataclass
class FrictionConfig:
    """The plant's true joint friction, eq. (2), per joint (default: the paper's).

    Args:
        coulomb: F_C per joint (N m), ≥ 0.
        viscous: F_V per joint (N m s/rad), ≥ 0.
        velocity_tolerance: ε of the smoothed sign (rad/s).
    """

    coulomb: list[float] = field(default_factory=lambda: [1.0, 1.0])
    viscous: list[float] = field(default_factory=lambda: [1.0, 1.0])
    velocity_tolerance: float = 0.01

    def model(self) -> CoulombViscousFriction:
        return CoulombViscousFriction(self.coulomb, self.viscous, self.velocity_tolerance)


@dataclass
class ModelConfig:
    """The monitor's model of the arm.

    Args:
        mass_error: the monitor's inertias are the plant's × (1 + this), in (−1, 1); the
            threshold covers it (eqs. 18–19).
        friction_error: the same for its friction.
        identified: path of an identified model (``drake-fdi identify``'s model.json,
            relative to the scenario file or absolute); overrides the errors: the monitor
            uses it, and its threshold is the monitor's floor.
    """

    mass_error: float = 0.0
    friction_error: float = 0.0
    identified: str = ""


@dataclass
class Scenario:
    """One run of the paper's arm (see the module docstring).

    Args:
        duration: simulated time (s).
        q0_offset: the reference trajectory is the paper's, started this far (rad, per
            joint) from the arm's hanging pose (a second path for validation runs).
        gains: the PID's gains, per joint.
        faults: the injected faults (tagged in YAML: ``!LossOfEfficiency {...}``).
        friction: the plant's true friction.
        sensing: the robot's sensing, or None for perfect state feedback.
        model: the monitor's model error or identified model.
        monitor: the monitor's settings.
        simulator: Drake's SimulatorConfig.
        log_period: period (s) of the logs; 0: 1/1024 s, or the sensors' period.
        log_monitor: log the monitor's signals too.
        seed: the seed of every random source (sensor noise).
    """

    duration: float = PAPER_DURATION
    q0_offset: list[float] = field(default_factory=lambda: [0.0, 0.0])
    gains: PidGains = field(default_factory=PidGains)
    faults: list[IncreasedResistance | LossOfEfficiency | LockedJoint | Vibration] = field(
        default_factory=list
    )
    friction: FrictionConfig = field(default_factory=FrictionConfig)
    sensing: SensingConfig | None = None
    model: ModelConfig = field(default_factory=ModelConfig)
    monitor: MonitorConfig = field(default_factory=MonitorConfig)
    simulator: SimulatorConfig = field(default_factory=default_simulator_config)
    log_period: float = 0.0
    log_monitor: bool = True
    seed: int = 0

    def validate(self) -> None:
        """ValueError naming the first bad field (all the checks the run would make)."""
        check_range("duration", self.duration, 0.0, 1e7)
        as_finite_vector("q0_offset", self.q0_offset, 2)
        for name in ("kp", "ki", "kd"):
            as_finite_vector(f"gains.{name}", getattr(self.gains, name), 2)
        for fault in self.faults:
            fault.validate()
        self.friction.model()
        if self.sensing is not None:
            self.sensing.validate()
        for name in ("mass_error", "friction_error"):
            e = check_finite(f"model.{name}", getattr(self.model, name))
            if not -1 < e < 1:
                raise ValueError(f"model.{name} must be in (-1, 1), got {e!r}")
        self.monitor.validate()
        check_range("log_period", self.log_period, 0.0, 1e3, low_open=False)
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, int)
            or not (0 <= self.seed < 2**32)
        ):
            raise ValueError(f"seed must be an integer in [0, 2**32), got {self.seed!r}")


def load_scenario(path) -> Scenario:
    """The Scenario of a YAML file; ValueError (with the loader's message) if it does not
    fit the schema, or if its values are wrong."""
    path = Path(path)
    scenario = loads_scenario(_read_yaml_text(path, "scenario"))
    scenario._base_directory = str(path.resolve().parent)  # for relative paths in it
    return scenario


def loads_scenario(text: str) -> Scenario:
    """The Scenario of a YAML text (see :func:`load_scenario`)."""
    return _loads_typed(Scenario, text, "scenario")


def _read_yaml_text(path: Path, what: str) -> str:
    """The text of ``path``; ValueError naming ``what`` and the file if it cannot be read."""
    try:
        return path.read_text()
    except OSError as e:
        raise ValueError(f"cannot read the {what} {str(path)!r}: {e.strerror or e}") from None


def _loads_typed(schema, text: str, what: str):
    """``schema`` (a dataclass with ``validate()``) from YAML ``text`` by Drake's
    ``yaml_load_typed``, validated; ValueError prefixed with ``what``."""
    try:
        value = yaml_load_typed(schema=schema, data=text)
    except (RuntimeError, ValueError, TypeError, KeyError) as e:
        raise ValueError(f"{what}: {' '.join(str(e).split())}") from None
    value.validate()
    return value


def dump_scenario(scenario: Scenario) -> str:
    """The YAML text of ``scenario`` (loads back to an equal Scenario)."""
    return yaml_dump_typed(scenario)


def scenario_diagram(scenario: Scenario):
    """The :class:`~drake_fdi.experiment.ExperimentDiagram` of ``scenario``."""
    from drake_fdi.arm import ARM_INITIAL_POSITION, paper_trajectory
    from drake_fdi.experiment import build_arm_diagram
    from drake_fdi.model import EnergyModel

    scenario.validate()
    options = {}
    if scenario.model.identified:
        from pydrake.systems.framework import DiagramBuilder

        from drake_fdi.arm import add_two_link_arm

        path = Path(scenario.model.identified)
        base = getattr(scenario, "_base_directory", "")
        if not path.is_absolute() and base:
            path = Path(base) / path
        plant = add_two_link_arm(DiagramBuilder())
        options["monitor_model"] = EnergyModel.load(path, plant)
    else:
        options["model_mass_error"] = scenario.model.mass_error
        options["model_friction_error"] = scenario.model.friction_error
    return build_arm_diagram(
        list(scenario.faults),
        friction=scenario.friction.model(),
        gains=scenario.gains,
        trajectory=paper_trajectory(ARM_INITIAL_POSITION + np.asarray(scenario.q0_offset)),
        monitor_config=dataclasses.replace(scenario.monitor),
        sensing=scenario.sensing,
        seed=scenario.seed,
        log_period=scenario.log_period or None,
        log_monitor=scenario.log_monitor,
        **options,
    )


def simulate_scenario(scenario: Scenario, *, progress=None):
    """Simulates ``scenario``; returns its :class:`~drake_fdi.results.SimulationResult`
    (the scenario's YAML in ``result.metadata["scenario"]``)."""
    handles = scenario_diagram(scenario)
    result = handles.simulate(
        scenario.duration, simulator_config=scenario.simulator, progress=progress
    )
    result.metadata["scenario"] = dump_scenario(scenario)
    return result
