"""The energy monitor assembled on any MultibodyPlant: residual → threshold → detector →
isolator (one sampled block by default, or the continuous chain), wired into a user's
DiagramBuilder by :func:`add_energy_monitor`."""

from dataclasses import dataclass

import numpy as np

from drake_fdi._deprecation import deprecated_keyword
from drake_fdi._validation import configured
from drake_fdi.config import MonitorConfig
from drake_fdi.detection import FaultDetector
from drake_fdi.diagnosis import Diagnosis
from drake_fdi.energy import EnergyResidual
from drake_fdi.friction import DEFAULT_VELOCITY_TOLERANCE, CoulombViscousFriction
from drake_fdi.isolation import FaultIsolator
from drake_fdi.model import EnergyModel, resolve_model
from drake_fdi.observer import (
    MomentumObserver,
    ObserverDiagnoser,
    add_momentum_observer,
)
from drake_fdi.patterns import FaultPatterns
from drake_fdi.threshold import EnergyThreshold, relative_uncertainty_bounds

__all__ = ["EnergyMonitor", "MonitorConfig", "add_energy_monitor"]


@dataclass
class EnergyMonitor:
    """The blocks :func:`add_energy_monitor` added, and what they concluded.

    Attributes:
        sampled: the :class:`~drake_fdi.sampled.SampledMonitor` block (the default
            implementation in a user's diagram), or None.
        feed: the :class:`~drake_fdi.sampled.MonitorFeed` (the default implementation of
            :func:`~drake_fdi.experiment.build_tracking_diagram`), or None.
        residual: the :class:`~drake_fdi.energy.EnergyResidual` (continuous), or None.
        threshold: the :class:`~drake_fdi.threshold.EnergyThreshold`, or None.
        detector: the :class:`~drake_fdi.detection.FaultDetector`, or None.
        isolator: the :class:`~drake_fdi.isolation.FaultIsolator`, or None.
        observer: the :class:`~drake_fdi.observer.MomentumObserver`, or None.
        observer_diagnoser: its :class:`~drake_fdi.observer.ObserverDiagnoser`, or None.
    """

    sampled: object | None = None
    feed: object | None = None
    residual: EnergyResidual | None = None
    threshold: EnergyThreshold | None = None
    detector: FaultDetector | None = None
    isolator: FaultIsolator | None = None
    observer: MomentumObserver | None = None
    observer_diagnoser: ObserverDiagnoser | None = None

    @property
    def labels(self) -> list[str]:
        """The isolator's pattern labels (empty without an isolator)."""
        sampled = self.sampled or self.feed
        if sampled is not None:
            return list(sampled.labels)
        return [] if self.isolator is None else list(self.isolator.labels)

    @property
    def observes(self) -> bool:
        """True when the momentum observer runs beside the energy residual."""
        sampled = self.sampled or self.feed
        if sampled is not None:
            return sampled.kernel.observe
        return self.observer is not None

    def output_ports(self) -> dict:
        """Every monitor signal by name: ``fault_energy``, ``residual``, ``valid``,
        ``threshold``, ``detected``, ``detection_time``, the isolator's outputs and, with
        the observer, ``observer_residual``, ``observer_valid``, ``observer_detected``,
        ``observer_detection_time`` and ``observer_status`` (for loggers).

        Raises:
            ValueError: for the harness's default monitor (a
                :class:`~drake_fdi.sampled.MonitorFeed`, fed from a log): it has no ports.
        """
        if self.feed is not None:
            raise ValueError(
                "this monitor is fed from a log (the harness's default MonitorFeed) and has "
                "no ports: build the diagram with monitor_block=True (a SampledMonitor "
                "block) or MonitorConfig(implementation='continuous') for ports, or read "
                "the result's logged signals"
            )
        if self.sampled is not None:
            return {name: self.sampled.GetOutputPort(name) for name in self.sampled.output_sizes}
        ports = {
            "fault_energy": self.residual.GetOutputPort("fault_energy"),
            "residual": self.residual.GetOutputPort("residual"),
            "valid": self.residual.GetOutputPort("valid"),
            "threshold": self.threshold.GetOutputPort("threshold"),
            "detected": self.detector.GetOutputPort("detected"),
            "detection_time": self.detector.GetOutputPort("detection_time"),
        }
        if self.isolator is not None:
            for i in range(self.isolator.num_output_ports()):
                port = self.isolator.get_output_port(i)
                ports[port.get_name()] = port
        if self.observer is not None:
            ports["observer_residual"] = self.observer.GetOutputPort("residual")
            ports["observer_valid"] = self.observer.GetOutputPort("valid")
            for name in ("detected", "detection_time", "status"):
                ports[f"observer_{name}"] = self.observer_diagnoser.GetOutputPort(name)
        return ports

    def port(self, name: str):
        """The output port of the monitor signal ``name`` (see :meth:`output_ports`);
        ValueError naming the signals there are.

        Args:
            name: a key of :meth:`output_ports`, e.g. ``"residual"`` or
                ``"observer_detected"``.

        Raises:
            ValueError: for an unknown name, or for the harness's log-fed monitor (see
                :meth:`output_ports`).
        """
        ports = self.output_ports()
        if name not in ports:
            raise ValueError(
                f"name must be one of the monitor's signals {sorted(ports)}, got {name!r}"
            )
        return ports[name]

    def diagnose_observer(self, root_context) -> Diagnosis | None:
        """The momentum observer's verdict (None without the observer), with its record
        of invalid measurements.

        Args:
            root_context: the whole diagram's context (e.g. ``simulator.get_context()``).
        """
        sampled = self.sampled or self.feed
        if sampled is not None:
            return sampled.diagnose_observer(root_context)
        if self.observer is None:
            return None
        return self.observer_diagnoser.diagnose(root_context).with_health(
            self.observer.health(root_context)
        )

    def diagnose(self, root_context) -> Diagnosis:
        """The energy residual's verdict in ``root_context`` (the whole diagram's context,
        e.g. ``simulator.get_context()``), with the record of invalid measurements: the
        detection time, and with the isolator the isolation, ``partial`` if its horizon
        has not ended. The momentum observer's verdict is not in it: see
        :meth:`diagnose_observer` (:func:`~drake_fdi.diagnosis.combine_diagnoses` joins
        the two).

        Args:
            root_context: the whole diagram's context (e.g. ``simulator.get_context()``).
        """
        sampled = self.sampled or self.feed
        if sampled is not None:
            return sampled.diagnose(root_context)
        if self.isolator is not None:
            diagnosis = self.isolator.diagnose(root_context)
        else:
            context = self.detector.GetMyContextFromRoot(root_context)
            t_f = float(self.detector.GetOutputPort("detection_time").Eval(context)[0])
            diagnosis = Diagnosis(detection_time=t_f if t_f == t_f else None)
        return diagnosis.with_health(self.residual.health(root_context))


@deprecated_keyword("friction", "model")
def add_energy_monitor(
    builder,
    plant,
    model: EnergyModel | CoulombViscousFriction,
    *,
    state,
    commanded_actuation,
    config: MonitorConfig | None = None,
    plant_context=None,
    threshold=None,
) -> EnergyMonitor:
    """Adds the energy monitor for ``plant`` to ``builder``: by default
    (``config.implementation == "sampled"``) one
    :class:`~drake_fdi.sampled.SampledMonitor` block named ``"energy_monitor"``
    (the observer, with ``config.observe``, inside it); with ``"continuous"`` the chain
    residual → threshold → detector (→ isolator) (→ momentum observer and diagnoser).

    Args:
        builder: the DiagramBuilder holding the plant.
        plant: the monitored finalized MultibodyPlant (nq = nv; continuous unless
            ``config.allow_discrete_plant``).
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        state: the output port of the plant's state [q; v] (or of its measurement).
        commanded_actuation: the output port of the commanded actuation u (the
            controller's output, not the faulty actuators' delivery).
        config: a :class:`MonitorConfig` (default: its defaults).
        plant_context: with a friction model, a context of ``plant`` holding the
            monitor's inertias (default: the plant's own); not with an EnergyModel.
        threshold: a :class:`~drake_fdi.kernel.ThresholdModel` (the sampled monitor's
            band, e.g. calibrated) instead of the config's floor and bounds.

    Returns:
        An :class:`EnergyMonitor` with the blocks; ``monitor.diagnose(context)`` after a
        simulation gives the verdict.
    """
    config = configured(MonitorConfig, config, {}, who="add_energy_monitor")
    friction, plant_context = resolve_model(plant, model, plant_context, who="add_energy_monitor")
    if config.implementation == "sampled":
        from drake_fdi.sampled import SampledMonitor

        sampled = builder.AddNamedSystem(
            "energy_monitor",
            SampledMonitor(
                plant, friction, config=config, threshold=threshold, plant_context=plant_context
            ),
        )
        builder.Connect(state, sampled.GetInputPort("state"))
        builder.Connect(commanded_actuation, sampled.GetInputPort("commanded_actuation"))
        return EnergyMonitor(sampled=sampled)
    if threshold is not None:
        raise ValueError(
            "threshold: a ThresholdModel is for the sampled monitor; the continuous chain "
            "takes the config's floor and bounds"
        )
    residual = builder.AddNamedSystem(
        "energy_residual",
        EnergyResidual(
            plant,
            friction,
            window=config.window,
            sample_period=config.window_sample_period,
            plant_context=plant_context,
            allow_discrete_plant=config.allow_discrete_plant,
        ),
    )
    bounds = {}
    if config.mass_error_bound > 0 or config.friction_error_bound > 0:
        bounds = relative_uncertainty_bounds(
            plant,
            friction,
            mass_error_bound=config.mass_error_bound,
            friction_error_bound=config.friction_error_bound,
            plant_context=plant_context,
        )
    if config.speed_gains:  # Δτ_F per joint: Σ k_i ∫|q̇_i| over the window
        gains = np.broadcast_to(
            np.asarray(config.speed_gains, dtype=float), (plant.num_velocities(),)
        )
        previous = bounds.get("friction_bound")
        bounds["friction_bound"] = (
            gains if previous is None else (lambda v, f=previous, k=gains: f(v) + k)
        )
    threshold = builder.AddNamedSystem(
        "energy_threshold",
        EnergyThreshold(
            plant,
            window=config.window,
            floor=config.floor,
            sample_period=config.window_sample_period,
            **bounds,
        ),
    )
    detector = builder.AddNamedSystem("fault_detector", FaultDetector(config.detector))
    builder.Connect(state, residual.GetInputPort("state"))
    builder.Connect(commanded_actuation, residual.GetInputPort("commanded_actuation"))
    builder.Connect(state, threshold.GetInputPort("state"))
    builder.Connect(residual.GetOutputPort("residual"), detector.GetInputPort("residual"))
    builder.Connect(threshold.GetOutputPort("threshold"), detector.GetInputPort("threshold"))
    monitor = EnergyMonitor(residual=residual, threshold=threshold, detector=detector)
    if config.isolate:
        tolerance = getattr(friction, "velocity_tolerance", DEFAULT_VELOCITY_TOLERANCE)
        isolator = builder.AddNamedSystem(
            "fault_isolator",
            FaultIsolator(
                plant, FaultPatterns(plant, velocity_tolerance=tolerance), config.isolator
            ),
        )
        builder.Connect(state, isolator.GetInputPort("state"))
        builder.Connect(commanded_actuation, isolator.GetInputPort("commanded_actuation"))
        builder.Connect(
            residual.GetOutputPort("fault_energy"), isolator.GetInputPort("fault_energy")
        )
        builder.Connect(
            detector.GetOutputPort("detection_time"), isolator.GetInputPort("detection_time")
        )
        monitor.isolator = isolator
    if config.observe:
        monitor.observer, monitor.observer_diagnoser = add_momentum_observer(
            builder,
            plant,
            friction,
            state=state,
            commanded_actuation=commanded_actuation,
            config=config.observer,
            rule=config.isolator,
            plant_context=plant_context,
            allow_discrete_plant=config.allow_discrete_plant,
        )
    return monitor
