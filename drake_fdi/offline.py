"""The whole FDI pipeline on a recorded log: residual → threshold → detection →
isolation → identification, with the kernels the blocks use.

Nothing here is written twice: the residual is :class:`~drake_fdi.energy.EnergyBalance`
(the block's kernel, evaluated on whole arrays), the threshold a constant or a
:class:`~drake_fdi.calibration.ThresholdCalibration`, the detection instant
:func:`~drake_fdi.detection.crossing_time` (the sampled detector's), the patterns
:meth:`FaultPatterns.energies`, the isolator's samples
:func:`~drake_fdi._statistics.sample_signals` and its decision
:func:`~drake_fdi._statistics.isolate_from_sums` on the same streaming sums.
"""

from __future__ import annotations

import math

import numpy as np

from drake_fdi._plant import actuator_joint_names, position_names
from drake_fdi._statistics import (
    correlations_from_sums,
    isolate_from_sums,
    noise_level,
    sample_signals,
    sample_times,
    sums_of,
)
from drake_fdi._validation import as_log, check_choice, check_finite_positive, configured
from drake_fdi._window import DEFAULT_SAMPLE_PERIOD
from drake_fdi.calibration import ThresholdCalibration
from drake_fdi.detection import crossing_time
from drake_fdi.diagnosis import Diagnosis, Status
from drake_fdi.energy import EnergyBalance, invalid_stretches
from drake_fdi.isolation import IsolatorConfig
from drake_fdi.patterns import FaultPatterns
from drake_fdi.results import SimulationResult

__all__ = ["analyze_log"]


def analyze_log(
    plant,
    t,
    x,
    u,
    *,
    model,
    window: float = 1.0,
    threshold=0.02,
    patterns: FaultPatterns | None = None,
    isolator: IsolatorConfig | None = None,
    detection_period: float = DEFAULT_SAMPLE_PERIOD,
    invalid: str = "raise",
) -> SimulationResult:
    """Runs the monitor on a recorded log; returns what a simulation returns.

    Args:
        plant: the robot's finalized MultibodyPlant (nq = nv).
        t: sample times (N,), increasing (irregular sampling is fine).
        x: the state [q; v] (N, nq + nv); u: the commanded actuation (N, nu).
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (e.g.
            identified) or a friction model (with the plant's own inertias).
        window: T (s) of the residual.
        threshold: a constant th (J) or a
            :class:`~drake_fdi.calibration.ThresholdCalibration`.
        patterns: the pattern set (default: f1 and f2 per actuator, the plant's names).
        isolator: the isolation options (default :class:`IsolatorConfig`).
        detection_period: the decisions' period (s): the detection instant is located
            between decisions as by the sampled FaultDetector.
        invalid: ``"raise"`` a ValueError naming the first NaN/inf sample, or ``"skip"``
            the invalid stretches (reported in the metadata) and analyse the rest.

    Returns:
        A :class:`~drake_fdi.results.SimulationResult` with ``q``, ``v``,
        ``commanded_actuation``, ``fault_energy``, ``residual``, ``threshold``,
        ``valid``, ``detected``, ``detection_time``, the isolator's ``correlation``,
        ``isolated``, ``magnitude``, ``status``, ``best_fit``, ``fit_quality``,
        ``pattern_energy``; labels and the diagnosis in its metadata.
    """
    check_choice("invalid", invalid, ("raise", "skip"))
    nq, nv, nu = plant.num_positions(), plant.num_velocities(), plant.num_actuators()
    t, x, u = as_log(t, x, u, nx=nq + nv, nu=nu, allow_invalid=invalid == "skip")
    window = check_finite_positive("window", window)
    detection_period = check_finite_positive("detection_period", detection_period)
    config = configured(IsolatorConfig, isolator, {}, who="analyze_log: isolator")
    balance = EnergyBalance(plant, model)
    patterns = patterns or FaultPatterns(plant, model=getattr(model, "friction", model))
    if not patterns.matches_plant(plant):
        raise ValueError("patterns were made for a plant of other sizes than plant")

    w = balance.fault_energy(t, x, u, invalid=invalid)
    r = balance.residual(t, x, u, window=window, invalid=invalid)
    valid = np.isfinite(w)
    if isinstance(threshold, ThresholdCalibration):
        th = threshold.on_log(t, np.where(valid[:, None], x, 0.0), nq)
    else:
        th = np.full(len(t), check_finite_positive("threshold", threshold))
    t_f = _detection_time(t, r, th, detection_period)

    x0, u0 = np.where(valid[:, None], x, 0.0), np.where(valid[:, None], u, 0.0)
    e = patterns.energies(t, x0, u0)
    m = len(patterns)
    outputs = {
        name: np.zeros((len(t), m)) for name in ("correlation", "isolated", "magnitude", "best_fit")
    }
    status = np.zeros((len(t), 1))
    fit_quality = np.zeros((len(t), 1))
    diagnosis = Diagnosis(
        status=Status.NO_FAULT, horizon=config.horizon, labels=tuple(patterns.labels)
    )
    if t_f is not None:
        diagnosis = _isolate(t, w, e, t_f, config, patterns, outputs, status, fit_quality)
    stretches = invalid_stretches(t, x, u)
    if stretches:
        resumed = next(
            (float(t[k]) for k in range(len(t)) if valid[k] and t[k] > stretches[-1][1]), None
        )
        diagnosis = _with_stretches(diagnosis, stretches, resumed)
    detected = np.zeros((len(t), 1))
    detection = np.full((len(t), 1), math.nan)
    if t_f is not None:
        detected[t >= t_f] = 1.0
        detection[t >= t_f] = t_f
    data = {
        "q": x[:, :nq],
        "v": x[:, nq:],
        "commanded_actuation": u,
        "fault_energy": w[:, None],
        "residual": r[:, None],
        "threshold": th[:, None],
        "valid": valid[:, None].astype(float),
        "detected": detected,
        "detection_time": detection,
        **outputs,
        "status": status,
        "fit_quality": fit_quality,
        "pattern_energy": e,
    }
    metadata = {
        "source": "analyze_log",
        "window": window,
        "pattern_labels": patterns.labels,
        "actuator_names": actuator_joint_names(plant),
        "position_names": position_names(plant),
        "faults": [],
        "invalid_stretches": stretches,
        "diagnosis": diagnosis.to_dict(),
    }
    return SimulationResult(time=t, data=data, metadata=metadata)


def _detection_time(t, r, th, period) -> float | None:
    """The first crossing |r| > th at the decision instants (every ``period``), located
    between the last decisions by :func:`crossing_time` — the sampled detector's rule."""
    decisions = np.arange(math.ceil(t[0] / period), math.floor(t[-1] / period) + 1) * period
    margin = np.interp(decisions, t, np.abs(r) - th)
    finite = np.isfinite(margin)
    above = np.flatnonzero(finite & (margin > 0))
    if not len(above):
        return None
    k = above[0]
    if k == 0 or not finite[k - 1]:
        return float(decisions[k])
    lo = k - 2 if k >= 2 and finite[k - 2] else k - 1
    return crossing_time(decisions[lo : k + 1], margin[lo : k + 1])


def _isolate(t, w, e, t_f, config, patterns, outputs, status, fit_quality) -> Diagnosis:
    """The isolator's samples after t_F, its streaming sums as cumulative sums (the live
    outputs at every sample) and its final decision; fills the output arrays."""
    r_k, e_k = sample_signals(
        t,
        w,
        e,
        t_f=t_f,
        horizon=config.horizon,
        sample_period=config.sample_period,
        comparison=config.comparison,
    )
    times = sample_times(t[-1], t_f=t_f, horizon=config.horizon, sample_period=config.sample_period)
    keep = np.isfinite(r_k) & np.all(np.isfinite(e_k), axis=1)  # invalid intervals skipped
    r_k, e_k, times = r_k[keep], e_k[keep], times[keep]
    labels = tuple(patterns.labels)
    if len(r_k) == 0:
        return Diagnosis(
            detection_time=t_f,
            status=Status.ISOLATING,
            partial=True,
            horizon=config.horizon,
            labels=labels,
        )
    # The live rule (σ > th1) at every sample, from cumulative sums (vectorized).
    n = np.arange(1, len(r_k) + 1)
    s_r, s_rr = np.cumsum(r_k), np.cumsum(r_k * r_k)
    s_e, s_re = np.cumsum(e_k, axis=0), np.cumsum(e_k * r_k[:, None], axis=0)
    s_ee = np.cumsum(e_k * e_k, axis=0)
    sigma = correlations_from_sums(n[:, None], s_r[:, None], s_rr[:, None], s_e, s_ee, s_re)
    final_reached = times[-1] >= t_f + config.horizon - 1e-9 or t[-1] >= t_f + config.horizon
    noise = 0.0
    if config.comparison == "increments" and config.noise_window > 0:
        h = config.sample_period
        before = np.arange(math.ceil(t[0] / h), math.floor(t_f / h) + 1) * h
        before = before[before < t_f]
        noise = noise_level(
            np.diff(np.interp(before, t, w)), sample_period=h, window=config.noise_window
        )
    decision = isolate_from_sums(*sums_of(r_k, e_k), final=True, noise=noise, **config.rule())
    index = np.searchsorted(times, t, side="right") - 1  # the last sample at or before t
    live = (index >= 0) & (t >= t_f)
    after = t >= t_f + config.horizon - 1e-9
    status[live] = float(Status.ISOLATING)
    outputs["correlation"][live] = sigma[index[live]]
    outputs["isolated"][live] = sigma[index[live]] > config.correlation_threshold
    if final_reached:
        status[after] = float(decision.status)
        outputs["correlation"][after] = decision.sigma
        outputs["isolated"][after] = decision.isolated
        outputs["magnitude"][after] = decision.magnitude
        outputs["best_fit"][after] = decision.best_fit
        fit_quality[after] = decision.fit_quality
    return Diagnosis(
        detection_time=float(t_f),
        status=Status(decision.status),
        partial=not final_reached,
        seen=float(min(times[-1], t_f + config.horizon) - t_f),
        horizon=config.horizon,
        labels=labels,
        correlation=tuple(map(float, decision.sigma)),
        isolated=tuple(map(bool, decision.isolated)),
        magnitude=tuple(map(float, decision.magnitude)),
        best_fit=tuple(map(float, decision.best_fit)),
        fit_quality=float(decision.fit_quality),
    )


def _with_stretches(diagnosis: Diagnosis, stretches, resumed) -> Diagnosis:
    from dataclasses import replace

    invalid_time = float(sum(b - a for a, b in stretches))
    return replace(
        diagnosis, interruptions=len(stretches), invalid_time=invalid_time, resumed=resumed
    )
