"""The whole FDI pipeline on a recorded log: residual → threshold → detection →
isolation → identification (and the momentum observer), by the sampled monitor's own
computation.

Nothing here is written twice: :func:`analyze_log` is :class:`~drake_fdi.kernel.
MonitorKernel` — what the monitor runs in a simulation and on a live robot — fed the
log's samples. On the samples a simulation's monitor read, the verdict is the online one
(to round-off); on a robot's log, the monitor that would have run on it.
"""

from __future__ import annotations

from dataclasses import replace

from drake_fdi._plant import actuator_joint_names, position_names
from drake_fdi._validation import as_log, check_choice, check_finite_positive, configured
from drake_fdi.calibration import ThresholdCalibration
from drake_fdi.energy import invalid_stretches
from drake_fdi.isolation import IsolatorConfig
from drake_fdi.kernel import MonitorKernel, ThresholdModel
from drake_fdi.patterns import FaultPatterns
from drake_fdi.results import SimulationResult

__all__ = ["analyze_log", "monitor_of_log"]


def monitor_of_log(
    plant,
    *,
    model,
    window: float | None = None,
    threshold=0.02,
    patterns: FaultPatterns | None = None,
    isolator: IsolatorConfig | None = None,
    detection_period: float | None = None,
    config=None,
) -> MonitorKernel:
    """The :class:`~drake_fdi.kernel.MonitorKernel` :func:`analyze_log` runs (its
    arguments; ``config`` a :class:`~drake_fdi.monitor.MonitorConfig` whose window,
    detector period and isolator ``window``, ``detection_period`` and ``isolator``
    replace when given).

    Args:
        plant: the robot's finalized MultibodyPlant (nq = nv).
        model: the monitor's model, as for :func:`analyze_log`.
        window: T (s) of the residual, finite and > 0; None: ``config``'s (1 s by
            default).
        threshold: a constant th (J, finite and > 0), a
            :class:`~drake_fdi.calibration.ThresholdCalibration` (for this ``window``:
            ValueError otherwise) or a :class:`~drake_fdi.kernel.ThresholdModel`.
        patterns: the pattern set, made for ``plant`` (default: f1 and f2 per actuator,
            with the model's friction).
        isolator: the isolation options; None: ``config``'s.
        detection_period: the decisions' period (s), finite and > 0; None: ``config``'s
            ``detector.sample_period`` (1/128 s by default).
        config: a :class:`~drake_fdi.monitor.MonitorConfig` for everything else; None:
            its defaults.
    """
    from drake_fdi.monitor import MonitorConfig

    config = replace(configured(MonitorConfig, config, {}, who="analyze_log: config"))
    if window is not None:
        config.window = check_finite_positive("window", window)
    if detection_period is not None:
        config.detector = replace(
            config.detector,
            sample_period=check_finite_positive("detection_period", detection_period),
        )
    if isolator is not None:
        config.isolator = configured(IsolatorConfig, isolator, {}, who="analyze_log: isolator")
    config.validate()
    if isinstance(threshold, ThresholdCalibration):
        if abs(threshold.window - config.window) > 1e-12:
            raise ValueError(
                f"threshold: the calibration is for a {threshold.window:g} s window, the "
                f"analysis uses {config.window:g} s"
            )
        band = ThresholdModel(floor=threshold.floor, speed_gain=threshold.speed_gain)
        config.model_error_covered = threshold.model_error_covered
    elif isinstance(threshold, ThresholdModel):
        band = threshold
    else:
        band = ThresholdModel(floor=check_finite_positive("threshold", threshold))
    patterns = patterns or FaultPatterns(plant, model=getattr(model, "friction", model))
    if not patterns.matches_plant(plant):
        raise ValueError("patterns were made for a plant of other sizes than plant")
    return MonitorKernel(plant, model, config=config, threshold=band, patterns=patterns)


def analyze_log(
    plant,
    t,
    x,
    u,
    *,
    model,
    window: float | None = None,
    threshold=0.02,
    patterns: FaultPatterns | None = None,
    isolator: IsolatorConfig | None = None,
    detection_period: float | None = None,
    invalid: str = "raise",
    config=None,
) -> SimulationResult:
    """Runs the monitor on a recorded log; returns what a simulation returns.

    Args:
        plant: the robot's finalized MultibodyPlant (nq = nv).
        t: sample times (N,), increasing (irregular sampling is fine).
        x: the state [q; v] (N, nq + nv).
        u: the commanded actuation (N, nu).
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        window: T (s) of the residual; None: ``config``'s (1 s by default).
        threshold: a constant th (J), a :class:`~drake_fdi.calibration.
            ThresholdCalibration` or a :class:`~drake_fdi.kernel.ThresholdModel`.
        patterns: the pattern set (default: f1 and f2 per actuator, the plant's names).
        isolator: the isolation options; None: ``config``'s (default
            :class:`IsolatorConfig`).
        detection_period: the decisions' period (s); the detection instant is located
            between the samples around the first decision above the threshold. None:
            ``config``'s ``detector.sample_period`` (1/128 s by default).
        invalid: ``"raise"`` a ValueError naming the first NaN/inf sample, or ``"skip"``
            the invalid stretches (reported in the metadata) and analyse the rest.
        config: a :class:`~drake_fdi.monitor.MonitorConfig` for everything else (e.g.
            ``observe=True`` for the momentum observer, its ``batch_period``).

    Returns:
        A :class:`~drake_fdi.results.SimulationResult` with ``q``, ``v``,
        ``commanded_actuation``, ``fault_energy``, ``residual``, ``threshold`` and
        ``valid`` at every sample, and the decisions (``detected``, ``detection_time``,
        the isolator's ``correlation``, ``isolated``, ``magnitude``, ``status``,
        ``best_fit``, ``fit_quality``, ``pattern_energy``; the observer's) as the
        monitor holds them, updated every ``batch_period``; labels, the diagnosis (and
        the observer's) in its metadata.
    """
    check_choice("invalid", invalid, ("raise", "skip"))
    nq, nv, nu = plant.num_positions(), plant.num_velocities(), plant.num_actuators()
    t, x, u = as_log(t, x, u, nx=nq + nv, nu=nu, allow_invalid=invalid == "skip")
    kernel = monitor_of_log(
        plant,
        model=model,
        window=window,
        threshold=threshold,
        patterns=patterns,
        isolator=isolator,
        detection_period=detection_period,
        config=config,
    )
    run = kernel.run(t, x, u)
    data = {"q": x[:, :nq], "v": x[:, nq:], "commanded_actuation": u, **run.signals()}
    diagnosis = kernel.diagnosis(run.state)
    metadata = {
        "source": "analyze_log",
        "window": kernel.window,
        "pattern_labels": list(kernel.labels),
        "actuator_names": actuator_joint_names(plant),
        "position_names": position_names(plant),
        "faults": [],
        "invalid_stretches": invalid_stretches(t, x, u),
        "diagnosis": diagnosis.to_dict(),
        # the model-error band (MonitorConfig.model_band): None when it did not apply
        "model_band": None
        if kernel.band is None
        else {"sigmas": kernel.band.sigmas, "covered": kernel.band.covered},
    }
    if kernel.observe:
        metadata["observer_diagnosis"] = kernel.observer_diagnosis(run.state).to_dict()
    return SimulationResult(time=t, data=data, metadata=metadata)
