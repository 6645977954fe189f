"""The paper's experiment as one Drake Diagram: arm, friction, PID, faults, monitor, logs.

``build_arm_diagram`` wires the blocks and returns handles; ``simulate_arm`` runs it
and returns a :class:`SimulationResult` of every logged signal.
"""

from __future__ import annotations

import json
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from pydrake.multibody.tree import BodyIndex, SpatialInertia
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.controllers import PidController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource

from drake_fdi._validation import (
    as_finite_vector,
    check_finite,
    check_finite_nonnegative,
    check_finite_positive,
)
from drake_fdi._window import DEFAULT_SAMPLE_PERIOD, DEFAULT_WINDOW_SAMPLE_PERIOD
from drake_fdi.arm import (
    PAPER_DURATION,
    PAPER_FRICTION,
    add_two_link_arm,
    check_duration,
    paper_trajectory,
)
from drake_fdi.detection import FaultDetector
from drake_fdi.energy import EnergyResidual
from drake_fdi.faults import FaultInjector
from drake_fdi.friction import (
    DEFAULT_VELOCITY_TOLERANCE,
    CoulombViscousFriction,
    JointFriction,
)
from drake_fdi.isolation import FaultIsolator, FaultPatterns
from drake_fdi.threshold import EnergyThreshold, relative_uncertainty_bounds

_ISOLATION_SIGNALS = ("correlation", "isolated", "magnitude", "status")

#: Default log period: binary-exact (1/1024 s), so sample times are exact multiples.
DEFAULT_LOG_PERIOD = 1.0 / 1024.0


@dataclass
class PidGains:
    """Gains of Drake's PidController, per joint.

    Args:
        kp: proportional gains (N m/rad).
        ki: integral gains (N m/(rad s)).
        kd: derivative gains (N m s/rad).
    """

    kp: Sequence[float] = (1.0e4, 4.0e3)
    ki: Sequence[float] = (1.0e4, 4.0e3)
    kd: Sequence[float] = (600.0, 200.0)


@dataclass
class MonitorConfig:
    """The energy monitor of :func:`build_arm_diagram`: its model and its threshold.

    Args:
        window: T (s) of the residual (16) and threshold, a multiple of
            window_sample_period.
        sample_period: period (s) of the detection decision (and later isolation).
        window_sample_period: sampling period (s) of the window delay lines.
        model_mass_error: the monitor's inertias (masses and rotational inertias) are
            the simulated plant's times (1 + this); 0 = exact model.
        model_friction_error: the monitor's friction coefficients are the simulated
            plant's times (1 + this).
        mass_error_bound: relative bound ε on inertia errors used by the threshold;
            None: the smallest bound that covers ``model_mass_error``,
            |e| / (1 − |e|).
        friction_error_bound: the same for friction; None: from model_friction_error.
        floor: th_0 (J) added to the threshold for integration and sensor error.
        localization: how the detector locates the crossing: "witness" (exact, a
            witness function) or "sampled" (decisions every sample_period, cheaper).
        isolate: add the FaultIsolator with the default patterns (f1, f2 per joint).
        horizon: T_F (s), the isolation period after the detection (9.5 s: the paper's
            faults start at 10 s and its runs end at 20 s).
        correlation_threshold: th1 of the paper's rule σ > th1.
        significance: share of the residual a pattern must explain in the final fit.
        fit_threshold: R² the final fit must reach, else the fault is unknown.
        comparison: how residual and patterns are compared ("increments" or
            "cumulative", see :mod:`drake_fdi.isolation`).
    """

    window: float = 1.0
    sample_period: float = DEFAULT_SAMPLE_PERIOD
    window_sample_period: float = DEFAULT_WINDOW_SAMPLE_PERIOD
    model_mass_error: float = 0.0
    model_friction_error: float = 0.0
    mass_error_bound: float | None = None
    friction_error_bound: float | None = None
    floor: float = 0.02
    localization: str = "witness"
    isolate: bool = True
    horizon: float = 9.5
    correlation_threshold: float = 0.5
    significance: float = 0.02
    fit_threshold: float = 0.9
    comparison: str = "increments"

    def bounds(self) -> tuple[float, float]:
        """(mass, friction) relative error bounds used by the threshold."""

        def cover(name, e):
            e = abs(check_finite(name, e))
            if e >= 1:
                raise ValueError(f"{name} must be in (-1, 1), got {e}")
            return e / (1 - e)

        mass = cover("model_mass_error", self.model_mass_error)
        fric = cover("model_friction_error", self.model_friction_error)
        if self.mass_error_bound is not None:
            mass = check_finite_nonnegative("mass_error_bound", self.mass_error_bound)
        if self.friction_error_bound is not None:
            fric = check_finite_nonnegative("friction_error_bound", self.friction_error_bound)
        return mass, fric


def scaled_inertia_context(plant, factor: float):
    """A context of ``plant`` with every body's mass and rotational inertia × factor."""
    factor = check_finite_positive("factor", factor)
    context = plant.CreateDefaultContext()
    for index in range(1, plant.num_bodies()):  # body 0 is the world
        body = plant.get_body(BodyIndex(index))
        m = body.default_spatial_inertia()
        body.SetSpatialInertiaInBodyFrame(
            context,
            SpatialInertia(m.get_mass() * factor, m.get_com(), m.get_unit_inertia()),
        )
    return context


def add_energy_monitor(builder, plant, friction, state_port, torque_port,
                       config: MonitorConfig | None = None) -> dict:  # fmt: skip
    """Adds residual → threshold → detector for ``plant`` to ``builder``.

    Args:
        builder: the DiagramBuilder holding the plant.
        plant: the simulated, finalized MultibodyPlant (the monitor models it with
            ``config``'s errors applied to its own copy of the parameters).
        friction: the simulated plant's true friction (the monitor's model is it times
            1 + ``config.model_friction_error``).
        state_port: the plant's state output port.
        torque_port: the commanded actuation (the controller's output).
        config: a :class:`MonitorConfig`.

    Returns:
        {"residual": EnergyResidual, "threshold": EnergyThreshold,
        "detector": FaultDetector} and, with ``config.isolate``, "isolator":
        FaultIsolator.
    """
    config = config or MonitorConfig()
    mass_bound, friction_bound = config.bounds()
    model_context = scaled_inertia_context(plant, 1.0 + config.model_mass_error)
    model_friction = friction.scaled(1.0 + config.model_friction_error)
    residual = builder.AddNamedSystem(
        "energy_residual",
        EnergyResidual(plant, model_friction, window=config.window,
                       sample_period=config.window_sample_period, plant_context=model_context),
    )  # fmt: skip
    bounds = {}
    if mass_bound > 0 or friction_bound > 0:
        bounds = relative_uncertainty_bounds(
            plant, model_friction, mass_error=mass_bound, friction_error=friction_bound,
            plant_context=model_context,
        )  # fmt: skip
    threshold = builder.AddNamedSystem(
        "energy_threshold",
        EnergyThreshold(plant, window=config.window, floor=config.floor,
                        sample_period=config.window_sample_period, **bounds),
    )  # fmt: skip
    detector = builder.AddNamedSystem(
        "fault_detector",
        FaultDetector(sample_period=config.sample_period, localization=config.localization),
    )
    builder.Connect(state_port, residual.GetInputPort("state"))
    builder.Connect(torque_port, residual.GetInputPort("torque"))
    builder.Connect(state_port, threshold.GetInputPort("state"))
    builder.Connect(residual.GetOutputPort("residual"), detector.GetInputPort("residual"))
    builder.Connect(threshold.GetOutputPort("threshold"), detector.GetInputPort("threshold"))
    blocks = {"residual": residual, "threshold": threshold, "detector": detector}
    if config.isolate:
        isolator = builder.AddNamedSystem(
            "fault_isolator",
            FaultIsolator(
                plant, FaultPatterns(plant, velocity_tolerance=getattr(
                    friction, "velocity_tolerance", DEFAULT_VELOCITY_TOLERANCE)),
                horizon=config.horizon, correlation_threshold=config.correlation_threshold,
                significance=config.significance, fit_threshold=config.fit_threshold,
                sample_period=config.sample_period, comparison=config.comparison,
            ),
        )  # fmt: skip
        builder.Connect(state_port, isolator.GetInputPort("state"))
        builder.Connect(torque_port, isolator.GetInputPort("torque"))
        builder.Connect(residual.GetOutputPort("fault_energy"),
                        isolator.GetInputPort("fault_energy"))  # fmt: skip
        builder.Connect(detector.GetOutputPort("detection_time"),
                        isolator.GetInputPort("detection_time"))  # fmt: skip
        blocks["isolator"] = isolator
    return blocks


def default_simulator_config() -> SimulatorConfig:
    """RK3, error control at accuracy 1e-5, steps ≤ 1/1024 s: max |r_E| ≈ 7e-8 J (paper run)."""
    return SimulatorConfig(
        integration_scheme="runge_kutta3",
        accuracy=1e-5,
        max_step_size=DEFAULT_LOG_PERIOD,
        use_error_control=True,
    )


@dataclass
class ArmDiagram:
    """Handles of a diagram built by :func:`build_arm_diagram`.

    Attributes:
        diagram: the built Diagram.
        plant: the arm's MultibodyPlant (owned by ``diagram``).
        controller: the PidController (output ``control`` = commanded torque).
        injector: the FaultInjector (outputs ``torque`` and ``fault_torque``).
        friction: the JointFriction block applying eq. (2) to the plant.
        trajectory: the reference q_d(t); the TrajectorySource outputs [q_d; q̇_d].
        monitor: the monitor's blocks by name (empty when ``monitor=False``).
        signals: logged signal name -> (VectorLogSink, slice of its vector).
    """

    diagram: object
    plant: object
    controller: object
    injector: object
    friction: object
    trajectory: object
    monitor: dict = field(default_factory=dict)
    signals: dict = field(default_factory=dict)

    def create_simulator(self, config: SimulatorConfig | None = None) -> Simulator:
        """A Simulator for the diagram, configured with ``config`` (default:
        :func:`default_simulator_config`), with the accuracy set in its context."""
        config = config or default_simulator_config()
        simulator = Simulator(self.diagram)
        ApplySimulatorConfig(config, simulator)
        # Witness functions (FaultDetector) need the accuracy in the context too.
        simulator.get_mutable_context().SetAccuracy(config.accuracy)
        return simulator

    def collect(self, context, **metadata) -> SimulationResult:
        """The logged signals of a finished simulation in ``context``."""
        data, time = {}, None
        for name, (logger, index) in self.signals.items():
            log = logger.FindLog(context)
            if time is None:
                time = log.sample_times().copy()
            data[name] = log.data()[index].T.copy()
        return SimulationResult(time=time, data=data, metadata=metadata)


@dataclass
class SimulationResult:
    """Logged signals of one run: ``result.time`` (N,), ``result[name]`` (N, k).

    ``result.names`` lists the signals; ``metadata`` holds the run's parameters.
    """

    time: np.ndarray
    data: dict
    metadata: dict = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        return list(self.data)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[name]
        except KeyError:
            raise KeyError(f"no signal {name!r}; available: {self.names}") from None

    def __contains__(self, name: str) -> bool:
        return name in self.data

    def save(self, path) -> None:
        """Writes all signals, ``time`` and the metadata (as JSON) to an ``.npz`` file."""
        meta = np.array(json.dumps(self.metadata, default=float))
        np.savez_compressed(path, time=self.time, metadata=meta, **self.data)

    @classmethod
    def load(cls, path) -> SimulationResult:
        """Reads a file written by :meth:`save`."""
        with np.load(path) as f:
            data = {k: f[k] for k in f.files if k not in ("time", "metadata")}
            meta = json.loads(str(f["metadata"])) if "metadata" in f.files else {}
            return cls(time=f["time"], data=data, metadata=meta)


def _log(builder, signals, port, period, names):
    """Logs ``port`` and registers each (name, slice) of it in ``signals``."""
    logger = LogVectorOutput(port, builder, publish_period=period)
    for name, index in names:
        signals[name] = (logger, index)
    return logger


def build_arm_diagram(
    faults: Sequence = (),
    *,
    monitor: bool = True,
    friction: CoulombViscousFriction = PAPER_FRICTION,
    gains: PidGains | None = None,
    trajectory=None,
    log_period: float = DEFAULT_LOG_PERIOD,
    monitor_config: MonitorConfig | None = None,
    log_monitor: bool = True,
    builder: DiagramBuilder | None = None,
) -> ArmDiagram:
    """Builds the paper's experiment: arm + friction + PID tracking + fault injection.

    Args:
        faults: fault objects (see :mod:`drake_fdi.faults`) injected at the actuators.
        monitor: add the energy monitor chain (residual, threshold, detector).
        friction: the plant's true joint friction (eq. 2).
        gains: PID gains (default :class:`PidGains`).
        trajectory: reference q_d(t) as a PiecewisePolynomial (default: the paper's).
        log_period: period of every VectorLogSink (s), > 0.
        monitor_config: the monitor's model errors, bounds and window
            (:class:`MonitorConfig`).
        log_monitor: log the monitor's signals too (False: only the plant's and the
            injector's, e.g. to time the monitor with identical logging).
        builder: an existing DiagramBuilder to add to (a new one by default).

    Logged signals: ``q``, ``v``, ``q_desired``, ``v_desired``, ``torque_commanded``,
    ``torque`` (delivered, τ + f) and ``fault_torque`` (f); with the monitor also
    ``fault_energy``, ``residual``, ``threshold``, ``detected`` and ``detection_time``.
    """
    log_period = check_finite_positive("log_period", log_period)
    gains = gains or PidGains()
    builder = builder or DiagramBuilder()
    plant = add_two_link_arm(builder)
    n = plant.num_velocities()
    trajectory = trajectory if trajectory is not None else paper_trajectory()
    if trajectory.rows() != n or trajectory.cols() != 1:
        raise ValueError(
            f"trajectory must be a column vector of {n} joint positions, got "
            f"{trajectory.rows()}x{trajectory.cols()}"
        )

    joint_friction = builder.AddNamedSystem("joint_friction", JointFriction(plant, friction))
    source = builder.AddNamedSystem("reference", TrajectorySource(trajectory, 1))
    controller = builder.AddNamedSystem(
        "pid",
        PidController(
            kp=as_finite_vector("gains.kp", gains.kp, n),
            ki=as_finite_vector("gains.ki", gains.ki, n),
            kd=as_finite_vector("gains.kd", gains.kd, n),
        ),
    )
    injector = builder.AddNamedSystem("fault_injector", FaultInjector(plant, faults))

    state = plant.get_state_output_port()
    builder.Connect(state, joint_friction.get_input_port())
    builder.Connect(
        joint_friction.get_output_port(), plant.get_applied_generalized_force_input_port()
    )
    builder.Connect(state, controller.get_input_port_estimated_state())
    builder.Connect(source.get_output_port(), controller.get_input_port_desired_state())
    builder.Connect(controller.get_output_port_control(), injector.GetInputPort("commanded_torque"))
    builder.Connect(state, injector.GetInputPort("state"))
    builder.Connect(injector.GetOutputPort("torque"), plant.get_actuation_input_port())

    signals: dict = {}
    nq = plant.num_positions()
    _log(builder, signals, state, log_period, [("q", slice(0, nq)), ("v", slice(nq, None))])
    _log(
        builder,
        signals,
        source.get_output_port(),
        log_period,
        [("q_desired", slice(0, n)), ("v_desired", slice(n, None))],
    )
    _log(builder, signals, controller.get_output_port_control(), log_period,
         [("torque_commanded", slice(None))])  # fmt: skip
    _log(builder, signals, injector.GetOutputPort("torque"), log_period,
         [("torque", slice(None))])  # fmt: skip
    _log(builder, signals, injector.GetOutputPort("fault_torque"), log_period,
         [("fault_torque", slice(None))])  # fmt: skip

    blocks = {}
    if monitor:
        blocks = add_energy_monitor(
            builder, plant, friction, state, controller.get_output_port_control(),
            monitor_config,
        )  # fmt: skip
        for name, block, port in (
            []
            if not log_monitor
            else [
                ("fault_energy", "residual", "fault_energy"),
                ("residual", "residual", "residual"),
                ("threshold", "threshold", "threshold"),
                ("detected", "detector", "detected"),
                ("detection_time", "detector", "detection_time"),
            ]
            + [(name, "isolator", name) for name in _ISOLATION_SIGNALS if "isolator" in blocks]
        ):
            _log(builder, signals, blocks[block].GetOutputPort(port), log_period,
                 [(name, slice(None))])  # fmt: skip

    diagram = builder.Build()
    diagram.set_name("drake_fdi_arm")
    return ArmDiagram(
        diagram=diagram,
        plant=plant,
        controller=controller,
        injector=injector,
        friction=joint_friction,
        trajectory=trajectory,
        monitor=blocks,
        signals=signals,
    )


def simulate_arm(
    faults: Sequence = (),
    *,
    duration: float = PAPER_DURATION,
    monitor: bool = True,
    simulator_config: SimulatorConfig | None = None,
    progress: Callable[[float, float], None] | None = None,
    **build_options,
) -> SimulationResult:
    """Simulates the paper's experiment and returns every logged signal.

    Args:
        faults: fault objects to inject.
        duration: simulated time (s), > 0.
        monitor: add the energy monitor (see :func:`build_arm_diagram`).
        simulator_config: Drake SimulatorConfig (default: :func:`default_simulator_config`).
        progress: called as ``progress(t, duration)`` as the simulation advances.
        **build_options: passed to :func:`build_arm_diagram` (friction, gains, ...).

    Returns:
        A :class:`SimulationResult`; ``result.metadata["wall_time"]`` is the time spent
        in the simulator (s).
    """
    duration = check_duration(duration)
    handles = build_arm_diagram(faults, monitor=monitor, **build_options)
    simulator = handles.create_simulator(simulator_config)
    context = simulator.get_mutable_context()
    plant_context = handles.plant.GetMyMutableContextFromRoot(context)
    q0 = handles.trajectory.value(handles.trajectory.start_time()).ravel()
    handles.plant.SetPositions(plant_context, q0)

    start = _time.perf_counter()
    simulator.Initialize()
    chunk = max(duration / 100.0, 0.05) if progress else duration
    t = 0.0
    while t < duration:
        t = min(t + chunk, duration)
        simulator.AdvanceTo(t)
        if progress:
            progress(t, duration)
    wall = _time.perf_counter() - start
    return handles.collect(
        context,
        wall_time=wall,
        duration=duration,
        faults=[f.to_dict() for f in faults],
    )
