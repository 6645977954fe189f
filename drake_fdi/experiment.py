"""A tracking experiment as one Drake Diagram: plant, friction, PID, faults, monitor, logs.

:func:`build_tracking_diagram` wires the blocks around any fully actuated, continuous
MultibodyPlant already in a builder; :func:`build_arm_diagram` does it for the paper's
2-link arm; :meth:`ExperimentDiagram.simulate` runs either and returns a
:class:`~drake_fdi.results.SimulationResult` of every logged signal and the monitor's
diagnosis. :func:`simulate_arm` is both in one call.
"""

import math
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.controllers import PidController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, MatrixGain, TrajectorySource

from drake_fdi._deprecation import warn_renamed
from drake_fdi._plant import actuator_joint_names, position_names
from drake_fdi._validation import (
    as_finite_vector,
    check_finite,
    check_finite_positive,
    check_range,
    configured,
)
from drake_fdi.arm import PAPER_DURATION, PAPER_FRICTION, add_two_link_arm, paper_trajectory
from drake_fdi.friction import CoulombViscousFriction, check_friction
from drake_fdi.injector import FaultInjector
from drake_fdi.joint_friction import JointFriction
from drake_fdi.model import EnergyModel, scaled_inertia_context
from drake_fdi.monitor import EnergyMonitor, MonitorConfig, add_energy_monitor
from drake_fdi.results import SimulationError, SimulationResult
from drake_fdi.sampled import MonitorFeed
from drake_fdi.sensing import Sensing, SensingConfig, add_sensing

__all__ = [
    "DEFAULT_LOG_PERIOD",
    "ExperimentDiagram",
    "InverseDynamicsGains",
    "PidGains",
    "add_controller",
    "SimulationError",
    "build_arm_diagram",
    "build_tracking_diagram",
    "default_simulator_config",
    "simulate_arm",
]

#: Default log period: binary-exact (1/1024 s), so sample times are exact multiples.
DEFAULT_LOG_PERIOD = 1.0 / 1024.0

#: Smallest step the error-controlled integrator may choose (s). Dynamics that need
#: smaller steps (a 1e6 N m resistance, a runaway) stop with a SimulationError within
#: milliseconds of wall time instead of crawling for minutes; the paper's runs step at
#: ~1e-3 s, the stiffest locked joint (1e6 N m/rad) at ~1e-4 s.
MINIMUM_STEP = 1e-7

#: A vibration needs at least this many integrator steps per period.
STEPS_PER_VIBRATION_PERIOD = 8


@dataclass
class PidGains:
    """Gains of Drake's PidController, per joint (defaults: the paper's arm).

    Args:
        kp: proportional gains (N m/rad).
        ki: integral gains (N m/(rad s)).
        kd: derivative gains (N m s/rad).
    """

    kp: list[float] = field(default_factory=lambda: [1.0e4, 4.0e3])
    ki: list[float] = field(default_factory=lambda: [1.0e4, 4.0e3])
    kd: list[float] = field(default_factory=lambda: [600.0, 200.0])

    #: Plausible upper bounds per gain (N m/rad, N m/(rad s), N m s/rad): 10⁴× the
    #: paper's arm's; larger gains make any robot's loop too stiff to integrate.
    BOUNDS = {"kp": 1e8, "ki": 1e8, "kd": 1e7}

    def validate(self, where: str = "controller") -> None:
        """ValueError naming the first gain that is not a finite number in [0, bound]
        (:attr:`BOUNDS`).

        Args:
            where: what the errors name the gains by (``"controller"`` in a Scenario).
        """
        _check_gains(self, where, "!PidGains")


@dataclass
class InverseDynamicsGains:
    """Gains of Drake's InverseDynamicsController, per joint (one value: every joint).

    The controller commands the generalized force M(q)(q̈_d + k_p e + k_i ∫e + k_d ė) +
    C(q, q̇)q̇ − τ_g(q) with e = q_d − q, the reference's acceleration fed forward — the
    gains are in acceleration units, so one set suits a robot whatever its inertias. It
    models the plant without friction: friction is a disturbance the gains reject.

    Args:
        kp: position gains (1/s²).
        ki: integral gains (1/s³).
        kd: velocity gains (1/s).
    """

    kp: list[float] = field(default_factory=lambda: [400.0])
    ki: list[float] = field(default_factory=lambda: [0.0])
    kd: list[float] = field(default_factory=lambda: [40.0])

    #: Plausible upper bounds per gain (1/s², 1/s³, 1/s): a natural frequency √kp of at
    #: most 1000 rad/s, what a 1 kHz loop can follow, and its critical damping 2√kp.
    BOUNDS = {"kp": 1e6, "ki": 1e9, "kd": 2e3}

    def validate(self, where: str = "controller") -> None:
        """ValueError naming the first gain that is not a finite number in [0, bound]
        (:attr:`BOUNDS`).

        Args:
            where: what the errors name the gains by (``"controller"`` in a Scenario).
        """
        _check_gains(self, where, "!InverseDynamicsGains")


def _check_gains(gains, where: str, tag: str) -> None:
    """ValueError naming the first gain of ``gains`` outside [0, its bound]."""
    for name, bound in gains.BOUNDS.items():
        values = getattr(gains, name)
        values = as_finite_vector(f"{where}.{name}", values if np.ndim(values) else [values])
        for i, value in enumerate(values):
            if 0.0 <= value <= bound:
                continue
            label = f"{where}.{name}" + (f"[{i}]" if len(values) > 1 else "")
            why = (
                "a negative gain pushes the joint away from its reference"
                if value < 0
                else "a plausible bound: larger gains make the loop too stiff to simulate"
            )
            raise ValueError(f"{label} ({tag}) must be in [0, {bound:g}], got {value:g} ({why})")


def check_gain_rates(plant, gains, q, where: str = "gains") -> None:
    """ValueError naming the first :class:`PidGains` gain that, divided by its joint's
    inertia at ``q`` (the mass matrix's diagonal), exceeds the plausible rates of
    :attr:`InverseDynamicsGains.BOUNDS` (kp/M ≤ 1e6 1/s², ki/M ≤ 1e9 1/s³, kd/M ≤ 2e3
    1/s): a loop that stiff crawls (steps of microseconds) or cannot start. Nothing to
    check for :class:`InverseDynamicsGains` (already in those units).

    Args:
        plant: the finalized plant the gains drive.
        gains: the controller's gains.
        q: the positions the run starts from (nq,).
        where: what the errors name (``"controller"`` in a Scenario).
    """
    if not isinstance(gains, PidGains):
        return
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.asarray(q, dtype=float))
    inertia = np.diag(plant.CalcMassMatrix(context))
    names = position_names(plant)
    n = plant.num_velocities()
    units = {"kp": "1/s²", "ki": "1/s³", "kd": "1/s"}
    for name, bound in InverseDynamicsGains.BOUNDS.items():
        values = _gains(f"{where}.{name}", getattr(gains, name), n)
        for i, value in enumerate(values):
            if inertia[i] > 0 and value / inertia[i] > bound:
                raise ValueError(
                    f"{where}.{name} (!PidGains) = {value:g} on joint {names[i]!r} is "
                    f"{value / inertia[i]:.3g} {units[name]} over its inertia {inertia[i]:.3g} "
                    f"at the start: above {bound:g} {units[name]}, a plausible bound (the loop "
                    "would be too stiff to simulate); lower it"
                )


def _gains(name: str, values, n: int) -> np.ndarray:
    """Per-joint gains: one value for every joint, or n values."""
    values = np.asarray(values, dtype=float).ravel() if not np.isscalar(values) else values
    if np.ndim(values) == 1 and len(values) == 1:
        values = values[0]
    return as_finite_vector(name, values, n)


def add_controller(builder, plant, gains, *, trajectory):
    """The tracking controller of ``gains`` (PidGains: Drake's PidController;
    InverseDynamicsGains: its InverseDynamicsController with the reference's
    acceleration) and the reference source; returns (controller, source, the
    generalized-force port, the estimated-state input port).

    Args:
        builder: the DiagramBuilder holding ``plant``; the source (``"reference"``) and
            the controller (``"pid"``, or ``"inverse_dynamics"`` and
            ``"reference_split"``) are added to it, the reference connected.
        plant: the finalized MultibodyPlant; the InverseDynamicsController models it.
        gains: :class:`PidGains` or :class:`InverseDynamicsGains`, each gain one value
            for every joint or one per generalized velocity (ValueError otherwise, or
            for another type).
        trajectory: the reference q_d(t), a PiecewisePolynomial of the positions; the
            source outputs [q_d; q̇_d] (and q̈_d, fed forward, with inverse dynamics).
    """
    from pydrake.systems.controllers import InverseDynamicsController
    from pydrake.systems.primitives import Demultiplexer

    n = plant.num_velocities()
    if isinstance(gains, InverseDynamicsGains | PidGains):
        gains.validate("gains")
        check_gain_rates(plant, gains, trajectory.value(trajectory.start_time()).ravel())
    if isinstance(gains, InverseDynamicsGains):
        source = builder.AddNamedSystem("reference", TrajectorySource(trajectory, 2))
        controller = builder.AddNamedSystem(
            "inverse_dynamics",
            InverseDynamicsController(
                plant,
                kp=_gains("gains.kp", gains.kp, n),
                ki=_gains("gains.ki", gains.ki, n),
                kd=_gains("gains.kd", gains.kd, n),
                has_reference_acceleration=True,
            ),
        )
        split = builder.AddNamedSystem("reference_split", Demultiplexer([2 * n, n]))
        builder.Connect(source.get_output_port(), split.get_input_port())
        builder.Connect(split.get_output_port(0), controller.get_input_port_desired_state())
        builder.Connect(split.get_output_port(1), controller.get_input_port_desired_acceleration())
        force = controller.get_output_port_generalized_force()
    elif isinstance(gains, PidGains):
        source = builder.AddNamedSystem("reference", TrajectorySource(trajectory, 1))
        controller = builder.AddNamedSystem(
            "pid",
            PidController(
                kp=_gains("gains.kp", gains.kp, n),
                ki=_gains("gains.ki", gains.ki, n),
                kd=_gains("gains.kd", gains.kd, n),
            ),
        )
        builder.Connect(source.get_output_port(), controller.get_input_port_desired_state())
        force = controller.get_output_port_control()
    else:
        raise ValueError(
            f"gains must be a PidGains or an InverseDynamicsGains, got {type(gains).__name__}"
        )
    return controller, source, force, controller.get_input_port_estimated_state()


def default_simulator_config() -> SimulatorConfig:
    """RK3, error control at accuracy 1e-5, steps ≤ 1/1024 s: max |r_E| ≈ 7e-8 J (paper run)."""
    return SimulatorConfig(
        integration_scheme="runge_kutta3",
        accuracy=1e-5,
        max_step_size=DEFAULT_LOG_PERIOD,
        use_error_control=True,
    )


def _cover(name: str, error) -> float:
    """The smallest relative bound ε with |true/model − 1| ≤ ε for model = true (1 + e)
    and either sign of e (a bound of relative_uncertainty_bounds' kind)."""
    e = check_finite(name, error)
    if not -1.0 < e < 1.0:
        raise ValueError(f"{name} must be in (-1, 1), got {error!r}")
    return abs(e) / (1.0 - abs(e))


@dataclass
class ExperimentDiagram:
    """Handles of a diagram built by :func:`build_tracking_diagram`.

    Attributes:
        diagram: the built Diagram.
        plant: the MultibodyPlant (owned by ``diagram``).
        controller: the PidController or InverseDynamicsController.
        injector: the FaultInjector (outputs ``actuation`` and ``fault_actuation``).
        joint_friction: the :class:`~drake_fdi.joint_friction.JointFriction` block
            applying the plant's true friction (eq. 2). (``friction``, its name in 0.2.0,
            still reads it, with a deprecation warning.)
        trajectory: the reference q_d(t); the TrajectorySource outputs [q_d; q̇_d].
        monitor: the :class:`~drake_fdi.monitor.EnergyMonitor`, or None.
        signals: logged signal name -> (VectorLogSink, slice of its vector).
        metadata: plain data describing the run (names, faults), copied into results.
        sensing: the :class:`~drake_fdi.sensing.Sensing` between plant and readers, or
            None (they read the true state).
        seed: the seed of every random source (noise) of the diagram.
        log_period: the period of its VectorLogSinks (s).
    """

    diagram: object
    plant: object
    controller: object
    injector: object
    joint_friction: object
    trajectory: object
    monitor: EnergyMonitor | None = None
    signals: dict = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    sensing: Sensing | None = None
    seed: int = 0
    log_period: float = DEFAULT_LOG_PERIOD

    @property
    def friction(self):
        """Deprecated: :attr:`joint_friction` (the block, not a friction model)."""
        warn_renamed("ExperimentDiagram.friction", "ExperimentDiagram.joint_friction")
        return self.joint_friction

    def create_simulator(self, config: SimulatorConfig | None = None) -> Simulator:
        """A Simulator for the diagram, configured with ``config`` (default:
        :func:`default_simulator_config`), with the accuracy set in its context (the
        detector's witness function needs it) and the plant at q_d(t0), at rest.

        With error control the integrator may not go below :data:`MINIMUM_STEP`: it
        throws instead of crawling. A vibration fault faster than the steps can follow
        (fewer than :data:`STEPS_PER_VIBRATION_PERIOD` steps per period at
        ``max_step_size``) is refused with a ValueError.

        Args:
            config: the SimulatorConfig (integrator, accuracy, ``max_step_size``, error
                control); None: :func:`default_simulator_config`.
        """
        config = config or default_simulator_config()
        for fault in self.injector.faults:
            frequency = getattr(fault, "frequency", None)
            if frequency and frequency * STEPS_PER_VIBRATION_PERIOD * config.max_step_size > 1:
                raise ValueError(
                    f"vibration frequency {frequency:g} Hz needs integrator steps <= "
                    f"1/({STEPS_PER_VIBRATION_PERIOD} f) = "
                    f"{1e3 / (STEPS_PER_VIBRATION_PERIOD * frequency):.3g} ms, but the "
                    f"simulator's max_step_size is {1e3 * config.max_step_size:.3g} ms: lower "
                    f"the frequency or SimulatorConfig.max_step_size"
                )
        simulator = Simulator(self.diagram)
        ApplySimulatorConfig(config, simulator)
        if self.monitor is not None and self.monitor.feed is not None:
            self.monitor.feed.reset()  # the monitor follows this simulator
        # Every random source from the run's own seed (Drake's defaults repeat across
        # processes): same seed, bitwise the same run.
        self.diagram.SetRandomContext(simulator.get_mutable_context(), RandomGenerator(self.seed))
        if config.use_error_control:
            simulator.get_mutable_integrator().set_requested_minimum_step_size(MINIMUM_STEP)
            simulator.get_mutable_integrator().set_throw_on_minimum_step_size_violation(True)
        context = simulator.get_mutable_context()
        context.SetAccuracy(config.accuracy)
        q0 = self.trajectory.value(self.trajectory.start_time()).ravel()
        self.plant.SetPositions(self.plant.GetMyMutableContextFromRoot(context), q0)
        if self.sensing is not None:
            self.sensing.initialize(
                context, q0, self.plant.num_velocities(), _holding(self.plant, context)
            )
        return simulator

    def check_cost(self, duration: float) -> None:
        """ValueError with the estimate (memory, wall time) if a run of ``duration`` would
        exceed what the machine holds (:mod:`drake_fdi.campaign.cost`).

        Args:
            duration: simulated time (s).
        """
        from drake_fdi.campaign.cost import RunCost

        RunCost(
            duration=duration, log_period=self.log_period, logged_values=self.logged_values()
        ).check(what="duration")

    def logged_values(self) -> int:
        """Values the result holds per log instant (every logged signal), for memory
        estimates."""
        loggers = {id(logger): logger for logger, _ in self.signals.values()}
        values = sum(logger.get_input_port().size() for logger in loggers.values())
        feed = None if self.monitor is None else self.monitor.feed
        return values + (0 if feed is None else feed.logged_values())

    def collect(self, context, **metadata) -> SimulationResult:
        """The logged signals of a finished simulation in ``context``, its metadata and
        (with a monitor) the diagnosis.

        Args:
            context: the root context of the simulation of ``diagram`` (the Simulator's).
            **metadata: entries of the result's metadata, over the diagram's own
                (:meth:`simulate` gives ``wall_time`` and ``duration``); plain data.
        """
        data, time = {}, None
        for name, (logger, index) in self.signals.items():
            log = logger.FindLog(context)
            if time is None:
                time = log.sample_times().copy()
            data[name] = log.data()[index].T.copy()
        feed = None if self.monitor is None else self.monitor.feed
        if feed is not None and time is not None:
            data.update(feed.logged_signals(context, time))
        meta = {**self.metadata, **metadata}
        if self.monitor is not None:
            meta["diagnosis"] = self.monitor.diagnose(context).to_dict()
            if self.monitor.observes:
                meta["observer_diagnosis"] = self.monitor.diagnose_observer(context).to_dict()
        return SimulationResult(time=time, data=data, metadata=meta)

    def simulate(
        self,
        duration: float,
        *,
        simulator_config: SimulatorConfig | None = None,
        progress: Callable[[float, float], None] | None = None,
    ) -> SimulationResult:
        """Simulates ``duration`` s from q_d(t0) at rest; returns every logged signal.

        ``progress(t, duration)`` is called as the simulation advances;
        ``result.metadata["wall_time"]`` is the time spent in the simulator (s).

        Args:
            duration: simulated time (s), in (0, 1e7].
            simulator_config: as for :meth:`create_simulator` (None: its default).
            progress: called with the simulated time reached and ``duration`` every
                1 % of ``duration`` (at least 0.05 s of simulated time apart) and at the
                end; None: not called.

        Raises:
            SimulationError: the integrator failed, saying when and the likely cause.
        """
        duration = check_range("duration", duration, 0.0, 1e7)
        simulator = self.create_simulator(simulator_config)
        start = _time.perf_counter()
        report = max(duration / 100.0, 0.05) if progress else math.inf
        feed = None if self.monitor is None else self.monitor.feed
        # The monitor reads its samples every read period: its verdict does not depend
        # on it (the kernel's result is the same however the samples are cut), only
        # when it is known during the run.
        read = math.inf if feed is None else feed.read_period
        chunk = min(report, read, duration)
        t, reported, was_read = 0.0, 0.0, 0.0
        context = simulator.get_context()
        try:
            simulator.Initialize()
            while t < duration:
                t = min(t + chunk, duration)
                simulator.AdvanceTo(t)
                if feed is not None and (t - was_read >= read - 1e-12 or t >= duration):
                    was_read = t
                    feed.advance(context)
                if progress and (t - reported >= report - 1e-12 or t >= duration):
                    reported = t
                    progress(t, duration)
        except RuntimeError as e:
            raise self._failure(simulator, e) from e
        wall = _time.perf_counter() - start
        return self.collect(simulator.get_context(), wall_time=wall, duration=duration)

    def _failure(self, simulator, error) -> SimulationError:
        """A SimulationError saying when the run stopped and the likely cause."""
        t = simulator.get_context().get_time()
        first = str(error).strip().split(". ")[0].splitlines()[0]
        if simulator.get_num_steps_taken() == 0:  # the setup, or stiff from t = 0
            if "step smaller than minimum" in first:
                return SimulationError(
                    f"the simulation could not start ({first}): the dynamics are too stiff "
                    "from t = 0; likely cause: the controller's gains (controller.kp, ki, "
                    "kd) or the model's inertias: lower the gains"
                )
            return SimulationError(f"the simulation could not start: {first}")
        active = [
            f.label(self.metadata["actuator_names"]) for f in self.injector.faults if f.active(t)
        ]
        cause = (
            f"the active faults ({', '.join(active)}) or the gains make the dynamics "
            "too stiff or unstable: lower their magnitudes"
            if active
            else "the gains, the trajectory or the model make the dynamics too stiff or unstable"
        )
        return SimulationError(
            f"the simulation stopped at t = {t:.6g} s ({first}); likely cause: {cause}"
        )


def _log(builder, signals, port, period, names):
    """Logs ``port`` and registers each (name, slice) of it in ``signals``."""
    logger = LogVectorOutput(port, builder, publish_period=period)
    for name, index in names:
        signals[name] = (logger, index)
    return logger


def build_tracking_diagram(
    builder,
    plant,
    *,
    trajectory,
    gains: PidGains | InverseDynamicsGains,
    friction,
    faults: Sequence = (),
    monitor: bool = True,
    monitor_config: MonitorConfig | None = None,
    model_mass_error: float = 0.0,
    model_friction_error: float = 0.0,
    monitor_model: EnergyModel | CoulombViscousFriction | None = None,
    sensing: SensingConfig | None = None,
    seed: int = 0,
    log_period: float | None = None,
    log_monitor: bool = True,
    monitor_block: bool = False,
) -> ExperimentDiagram:
    """Wires a fault experiment around ``plant``: friction, PID tracking, faults, monitor.

    Args:
        builder: the DiagramBuilder that holds ``plant``; it is built here.
        plant: a finalized, continuous MultibodyPlant with one actuator per velocity
            (nq = nv = nu; the PID's generalized torques are mapped through B⁻¹).
        trajectory: reference q_d(t), a PiecewisePolynomial column of nq positions.
        gains: the controller: :class:`PidGains` (Drake's PidController) or
            :class:`InverseDynamicsGains` (its InverseDynamicsController), per joint.
        friction: the plant's true joint friction (eq. 2).
        faults: fault objects (see :mod:`drake_fdi.faults`) injected at the actuators.
        monitor: add the energy monitor (see :func:`~drake_fdi.monitor.add_energy_monitor`).
        monitor_config: the monitor's :class:`~drake_fdi.monitor.MonitorConfig`.
        model_mass_error: the monitor's inertias are the plant's × (1 + this), in (−1, 1).
        model_friction_error: the monitor's friction is the plant's × (1 + this).
            The threshold always covers these errors: its relative bounds are at least
            |e| / (1 − |e|) (more if ``monitor_config`` asks for more).
        monitor_model: the monitor's own model, of the type of
            :func:`~drake_fdi.monitor.add_energy_monitor`'s ``model``: an
            :class:`~drake_fdi.model.EnergyModel` (inertias and friction, e.g. identified
            from a nominal run) or a friction model (eq. 2; the plant's own inertias).
            It replaces the plant's parameters with the errors above (which must then be
            0); its threshold is ``monitor_config``'s. (Not ``model``: this function's
            plant and ``friction`` are the true ones.)
        sensing: a :class:`~drake_fdi.sensing.SensingConfig`: encoders, noise, velocity
            estimated from the measured positions, sampling; the controller and the
            monitor then read the measured signals. None: both read the true state.
        seed: the seed of the sensing's random sources.
        log_period: period of every VectorLogSink (s), > 0; default 1/1024 s, or the
            sensors' period with ``sensing`` (each logger stops the integrator at its
            samples: sharing the sensors' instants halves the steps).
        log_monitor: log the monitor's signals too (False: only the plant's, the
            reference's and the injector's, e.g. to time the monitor alone).
        monitor_block: with the sampled monitor, wire it as a
            :class:`~drake_fdi.sampled.SampledMonitor` block (its outputs are ports of the
            diagram, its decisions taken by Drake events) instead of the default log feed
            (:class:`~drake_fdi.sampled.MonitorFeed`: the same verdict, cheaper).

    Logged signals: ``q``, ``v``, ``q_desired``, ``v_desired``, ``commanded_actuation``
    (u, the PID's), ``actuation`` (delivered, u + f) and ``fault_actuation`` (f); with
    ``sensing`` also what the monitor reads, ``q_measured``, ``v_measured`` and
    ``actuation_measured``; with
    the monitor also ``fault_energy``, ``residual``, ``threshold``, ``detected``,
    ``detection_time`` and the isolator's ``correlation``, ``isolated``, ``magnitude``,
    ``status``, ``best_fit``, ``fit_quality``.
    """
    if log_period is None:
        log_period = DEFAULT_LOG_PERIOD if sensing is None else 1.0 / sensing.rate
    log_period = check_finite_positive("log_period", log_period)
    check_friction(friction)
    mass_cover = _cover("model_mass_error", model_mass_error)
    friction_cover = _cover("model_friction_error", model_friction_error)
    n, nu = plant.num_velocities(), plant.num_actuators()
    if plant.num_positions() != n or nu != n:
        raise ValueError(
            f"plant must have one actuator per velocity and nq = nv for tracking; got "
            f"nq = {plant.num_positions()}, nv = {n}, nu = {nu}"
        )
    if trajectory.rows() != n or trajectory.cols() != 1:
        raise ValueError(
            f"trajectory must be a column vector of {n} joint positions, got "
            f"{trajectory.rows()}x{trajectory.cols()}"
        )
    joint_friction = builder.AddNamedSystem("joint_friction", JointFriction(plant, friction))
    controller, source, command, estimated = add_controller(
        builder, plant, gains, trajectory=trajectory
    )
    injector = builder.AddNamedSystem("fault_injector", FaultInjector(plant, faults))
    state = plant.get_state_output_port()
    b = np.asarray(plant.MakeActuationMatrix(), dtype=float)
    if not np.array_equal(b, np.eye(n)):  # generalized torques -> actuator commands
        to_actuators = builder.AddNamedSystem("to_actuators", MatrixGain(np.linalg.inv(b)))
        builder.Connect(command, to_actuators.get_input_port())
        command = to_actuators.get_output_port()
    builder.Connect(state, joint_friction.get_input_port())
    builder.Connect(
        joint_friction.get_output_port(), plant.get_applied_generalized_force_input_port()
    )
    measured_state, sensed = state, None
    if sensing is not None:
        sensed = add_sensing(
            builder, state=state, command=command, nq=n, nv=n, nu=nu, config=sensing
        )
        measured_state, command = sensed.controller_state, sensed.commanded_actuation
    builder.Connect(measured_state, estimated)
    builder.Connect(command, injector.GetInputPort("commanded_actuation"))
    builder.Connect(state, injector.GetInputPort("state"))
    builder.Connect(injector.GetOutputPort("actuation"), plant.get_actuation_input_port())

    signals: dict = {}
    _log(builder, signals, state, log_period, [("q", slice(0, n)), ("v", slice(n, None))])
    _log(
        builder,
        signals,
        source.get_output_port(),
        log_period,
        [("q_desired", slice(0, n)), ("v_desired", slice(n, 2 * n))],
    )
    for name, port in [
        ("commanded_actuation", command),
        ("actuation", injector.GetOutputPort("actuation")),
        ("fault_actuation", injector.GetOutputPort("fault_actuation")),
    ]:
        _log(builder, signals, port, log_period, [(name, slice(None))])

    if sensed is not None:  # what the monitor reads: for identification from measurements
        _log(
            builder,
            signals,
            sensed.monitor_state,
            log_period,
            [("q_measured", slice(0, n)), ("v_measured", slice(n, None))],
        )
        _log(
            builder,
            signals,
            sensed.monitor_actuation,
            log_period,
            [("actuation_measured", slice(None))],
        )
    actuators = actuator_joint_names(plant)
    metadata = {
        "actuator_names": actuators,
        "position_names": position_names(plant),
        "faults": [{**f.to_dict(), "label": f.label(actuators)} for f in faults],
        "model_mass_error": float(model_mass_error),
        "model_friction_error": float(model_friction_error),
    }
    blocks = None
    if monitor_model is not None and (model_mass_error or model_friction_error):
        raise ValueError("monitor_model: give either a monitor model or model errors, not both")
    if monitor:
        config = replace(
            configured(
                MonitorConfig, monitor_config, {}, who="build_tracking_diagram: monitor_config"
            )
        )
        config.mass_error_bound = max(config.mass_error_bound, mass_cover)
        config.friction_error_bound = max(config.friction_error_bound, friction_cover)
        if sensed is not None and config.implementation == "sampled":
            # the monitor samples what the sensors give, at their instants
            h = 1.0 / sensing.rate
            config.sample_period = h
            config.batch_period = max(1, round(config.batch_period / h)) * h
        if monitor_model is not None:
            model, context = monitor_model, None
        else:
            model = friction.scaled(1.0 + model_friction_error)
            context = scaled_inertia_context(plant, 1.0 + model_mass_error)
        monitor_state = state if sensed is None else sensed.monitor_state
        monitor_actuation = command if sensed is None else sensed.monitor_actuation
        if config.implementation == "sampled" and not monitor_block:
            feed = MonitorFeed(
                builder,
                plant,
                model,
                state=monitor_state,
                commanded_actuation=monitor_actuation,
                config=config,
                plant_context=context,
                record=log_monitor,
                report_period=log_period,
            )
            blocks = EnergyMonitor(feed=feed)
        else:
            blocks = add_energy_monitor(
                builder,
                plant,
                model,
                state=monitor_state,
                commanded_actuation=monitor_actuation,
                config=config,
                plant_context=context,
            )
        metadata["pattern_labels"] = blocks.labels
        if config.observe:
            nv = plant.num_velocities()
            metadata["observer_thresholds"] = config.observer.thresholds(nv).tolist()
        if log_monitor and blocks.feed is None:
            for name, port in blocks.output_ports().items():
                _log(builder, signals, port, log_period, [(name, slice(None))])

    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not (0 <= seed < 2**32):
        raise ValueError(f"seed must be an integer in [0, 2**32), got {seed!r}")
    metadata["seed"] = int(seed)
    diagram = builder.Build()
    return ExperimentDiagram(
        diagram=diagram,
        plant=plant,
        controller=controller,
        injector=injector,
        joint_friction=joint_friction,
        trajectory=trajectory,
        monitor=blocks,
        signals=signals,
        metadata=metadata,
        sensing=sensed,
        seed=int(seed),
        log_period=log_period,
    )


def build_arm_diagram(
    faults: Sequence = (),
    *,
    friction=PAPER_FRICTION,
    gains: PidGains | None = None,
    trajectory=None,
    builder: DiagramBuilder | None = None,
    **options,
) -> ExperimentDiagram:
    """The paper's experiment: its 2-link arm, friction, PID and trajectory.

    Args:
        faults: fault objects injected at the actuators (actuator i drives joint Ji+1).
        friction: the arm's true joint friction (default: the paper's, F_C = F_V = 1).
        gains: PID gains (default :class:`PidGains`, the paper's).
        trajectory: reference q_d(t) (default: :func:`~drake_fdi.arm.paper_trajectory`).
        builder: an existing DiagramBuilder to add to (a new one by default).
        **options: the keyword options of :func:`build_tracking_diagram` (monitor,
            monitor_config, model_mass_error, model_friction_error, log_period,
            log_monitor, monitor_model: the monitor's model, of the type of
            :func:`~drake_fdi.monitor.add_energy_monitor`'s ``model``).
    """
    if "scenario" in options:
        raise TypeError(
            "build_arm_diagram(scenario=) is gone: use drake_fdi.scenario_diagram(scenario)"
        )
    builder = builder or DiagramBuilder()
    plant = add_two_link_arm(builder)
    handles = build_tracking_diagram(
        builder,
        plant,
        trajectory=trajectory if trajectory is not None else paper_trajectory(),
        gains=gains or PidGains(),
        friction=friction,
        faults=faults,
        **options,
    )
    handles.diagram.set_name("drake_fdi_arm")
    return handles


def simulate_arm(
    faults: Sequence = (),
    *,
    duration: float = PAPER_DURATION,
    simulator_config: SimulatorConfig | None = None,
    progress: Callable[[float, float], None] | None = None,
    **build_options,
) -> SimulationResult:
    """Simulates the paper's experiment and returns every logged signal.

    Args:
        faults: fault objects to inject.
        duration: simulated time (s), > 0 (default: the paper's 20 s).
        simulator_config: Drake SimulatorConfig (default: :func:`default_simulator_config`).
        progress: called as ``progress(t, duration)`` as the simulation advances.
        **build_options: passed to :func:`build_arm_diagram` (monitor, monitor_config,
            friction, gains, model_mass_error, ...; monitor_model is the monitor's model,
            of the type of :func:`~drake_fdi.monitor.add_energy_monitor`'s ``model``).

    Returns:
        A :class:`~drake_fdi.results.SimulationResult`; ``result.diagnosis`` is the
        monitor's verdict, ``result.metadata["wall_time"]`` the time spent simulating.
    """
    if "scenario" in build_options:
        raise TypeError(
            "simulate_arm(scenario=) is gone: use drake_fdi.simulate_scenario(scenario)"
        )
    duration = check_range("duration", duration, 0.0, 1e7)
    handles = build_arm_diagram(faults, **build_options)
    handles.check_cost(duration)  # refuses what the machine cannot hold
    return handles.simulate(duration, simulator_config=simulator_config, progress=progress)


def _holding(plant, root_context) -> np.ndarray:
    """The actuation u with Bu = −τ_g(q) at the plant's positions in ``root_context``:
    what holds the robot at rest against gravity (least squares for a non-square B)."""
    context = plant.GetMyContextFromRoot(root_context)
    gravity = plant.CalcGravityGeneralizedForces(context)
    b = plant.MakeActuationMatrix()
    return np.linalg.lstsq(b, -gravity, rcond=None)[0]
