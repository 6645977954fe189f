"""Thresholds from data: calibrating the detection band on nominal logs.

The model-based threshold (18)–(19) of :class:`~drake_fdi.threshold.EnergyThreshold`
needs bounds on the model's error. With an identified model (or on a real robot) the
error is better measured than bounded: run the model on nominal data it was not fitted
to, and put the band just above what it leaves there.

The robot must move in a calibration log: at rest the energy balance holds exactly
whatever the model's error, the band would be 0 and the first motion a "fault". A log
whose RMS joint speed is below :data:`MIN_RMS_SPEED` is refused (:func:`require_motion`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from drake_fdi._signals import windowed_difference
from drake_fdi._validation import as_log, check_range

#: The most samples the observer's calibration resamples a log to (10 h at 256 Hz).
MAX_RESAMPLED = 10_000_000
#: The ``format`` entry of a calibration file (:meth:`ThresholdCalibration.save`).
CALIBRATION_FORMAT = "drake_fdi threshold calibration 1"
#: The least RMS joint speed (rad/s; m/s for prismatic joints) of a log to calibrate or
#: identify from: √(time average of |v|²) over the log.
MIN_RMS_SPEED = 0.01

__all__ = [
    "CALIBRATION_FORMAT",
    "MIN_RMS_SPEED",
    "ObserverBands",
    "ThresholdCalibration",
    "calibrate_isolator_noise",
    "calibrate_observer_bands",
    "calibrate_observer_thresholds",
    "calibrate_threshold",
    "require_motion",
]


def require_motion(t, x, nq: int, *, who: str, what: str = "a calibration log") -> float:
    """The RMS joint speed of a log (see :data:`MIN_RMS_SPEED`); ValueError if below it.

    Samples with NaN or inf (lost measurements) do not count.

    Args:
        t: sample times (N,), increasing.
        x: the states [q, v] (N, nq + nv).
        nq: the number of positions (v is ``x[:, nq:]``).
        who: what the error message starts with (the function or the file).
        what: what the log is for, in the message.
    """
    t = np.asarray(t, dtype=float)
    speed2 = np.sum(np.asarray(x, dtype=float)[:, nq:] ** 2, axis=1)
    dt = np.diff(t)
    both = np.isfinite(speed2[1:]) & np.isfinite(speed2[:-1]) & np.isfinite(dt)  # NaN: lost
    span = float(np.sum(dt[both]))
    area = np.sum((0.5 * (speed2[1:] + speed2[:-1]) * dt)[both])
    rms = float(np.sqrt(area / span)) if span > 0 else 0.0
    if not rms >= MIN_RMS_SPEED:
        raise ValueError(
            f"{who}: the robot must move in {what}: its RMS joint speed is {rms:.3g} rad/s, "
            f"at least {MIN_RMS_SPEED:g} rad/s is needed (at rest the energy balance holds "
            "whatever the model's error, so the log tells nothing about it)"
        )
    return rms


@dataclass(frozen=True)
class ThresholdCalibration:
    """A threshold calibrated on nominal data (:func:`calibrate_threshold`).

    th(t) = ``floor`` + ∫_{t−T}^t |q̇|ᵀ ``speed_gain`` dξ: a constant, plus (if fitted) a
    part that grows with how much the joints moved in the window. Pass it to
    :class:`EnergyThreshold` as ``**calibration.threshold_kwargs()`` (or
    ``FaultDetector(threshold=calibration.floor)`` when ``speed_gain`` is 0), and to
    :func:`~drake_fdi.offline.analyze_log` as ``threshold=calibration``.

    Attributes:
        floor: th_0 (J).
        speed_gain: per-joint gain (J per rad of motion; Δτ_F of eq. 18 in effect).
        window: the residual window T (s) it was calibrated for.
        quantile: the quantile of |r_E| it covers (1.0: the maximum).
        margin: the factor on that quantile.
        covered: the nominal |r_E| quantile it was computed from (J).
        model_error_covered: s₀ (J), the largest predicted model error on the log
            (:mod:`drake_fdi.uncertainty`) when the model carries an uncertainty: the
            floor covers the model error up to it; where the robot later moves so that
            the predicted error exceeds it, the monitor's band grows (z·(s − s₀),
            :attr:`~drake_fdi.config.MonitorConfig.model_error_sigmas`). 0 otherwise.
    """

    floor: float
    speed_gain: tuple[float, ...] = ()
    window: float = 1.0
    quantile: float = 1.0
    margin: float = 1.5
    covered: float = 0.0
    model_error_covered: float = 0.0

    def threshold_kwargs(self) -> dict:
        """Keyword arguments for :class:`~drake_fdi.threshold.EnergyThreshold` (with
        ``window``)."""
        out = {"floor": self.floor, "window": self.window}
        if any(self.speed_gain):
            out["friction_bound"] = np.asarray(self.speed_gain, dtype=float)
        return out

    def to_dict(self) -> dict:
        """Plain data (JSON-ready)."""
        return {**asdict(self), "speed_gain": [float(k) for k in self.speed_gain]}

    @classmethod
    def from_dict(cls, data: dict) -> ThresholdCalibration:
        """The inverse of :meth:`to_dict`; ValueError for a missing or bad field.

        Args:
            data: a dict as :meth:`to_dict` gives, or as read from a calibration file
                (its ``format`` entry is ignored): ``floor`` (J, finite, ≥ 0) is needed;
                ``speed_gain`` (finite, ≥ 0 each), ``window`` (s, finite, > 0),
                ``quantile``, ``margin``, ``covered`` and ``model_error_covered`` default
                to the field defaults.
                Another key is an error.
        """
        if not isinstance(data, dict) or "floor" not in data:
            raise ValueError("a threshold calibration needs a 'floor' (J)")
        known = {
            "floor",
            "speed_gain",
            "window",
            "quantile",
            "margin",
            "covered",
            "model_error_covered",
        }
        unknown = sorted(set(data) - known - {"format"})
        if unknown:
            raise ValueError(f"unknown field(s) {unknown} of a threshold calibration")
        fields = {k: data[k] for k in known if k in data}
        for name in ("floor", "window", "quantile", "margin", "covered", "model_error_covered"):
            if name in fields:
                value = fields[name]
                if isinstance(value, bool) or not isinstance(value, int | float):
                    raise ValueError(f"{name} must be a number, got {value!r}")
        gain = np.asarray(fields.get("speed_gain", ()), dtype=float).ravel()
        if not np.all(np.isfinite(gain)) or np.any(gain < 0):
            raise ValueError(f"speed_gain must be finite and >= 0, got {fields['speed_gain']!r}")
        fields["speed_gain"] = tuple(map(float, gain))
        if not (np.isfinite(fields["floor"]) and fields["floor"] >= 0):
            raise ValueError(f"floor must be finite and >= 0, got {fields['floor']!r}")
        covered = fields.get("model_error_covered", 0.0)
        if not (np.isfinite(covered) and covered >= 0):
            raise ValueError(f"model_error_covered must be finite and >= 0, got {covered!r}")
        if "window" in fields and not (np.isfinite(fields["window"]) and fields["window"] > 0):
            raise ValueError(f"window must be finite and > 0, got {fields['window']!r}")
        return cls(**fields)

    def save(self, path) -> None:
        """Writes the calibration as JSON (``drake-fdi monitor --threshold FILE``).

        Args:
            path: the file to write (str or Path), replaced if it exists; its folder must
                exist. It holds :meth:`to_dict` and ``"format":``
                :data:`CALIBRATION_FORMAT`.
        """
        Path(path).write_text(
            json.dumps({"format": CALIBRATION_FORMAT, **self.to_dict()}, indent=2) + "\n",
            encoding="utf-8",
        )

    @classmethod
    def load(cls, path) -> ThresholdCalibration:
        """The calibration :meth:`save` wrote; ValueError naming the file otherwise.

        Args:
            path: a JSON file (str or Path) whose ``format`` is
                :data:`CALIBRATION_FORMAT`; an unreadable file, one that is not JSON, of
                another format or with a bad field is a ValueError naming it.
        """
        where = f"the calibration file {str(path)!r}"
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except OSError as e:
            raise ValueError(f"cannot read {where}: {e.strerror or e}") from None
        except ValueError as e:
            raise ValueError(f"{where} is not JSON: {e}") from None
        if not isinstance(data, dict) or data.get("format") != CALIBRATION_FORMAT:
            raise ValueError(
                f"{where} is not a threshold calibration (its format is not "
                f"{CALIBRATION_FORMAT!r}; ThresholdCalibration.save writes one)"
            )
        try:
            return cls.from_dict(data)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: {e}") from None

    def on_log(self, t, x, nq: int) -> np.ndarray:
        """th(t) on a log, as the block computes it.

        Args:
            t: sample times (N,), increasing.
            x: states [q; v] (N, nq + nv).
            nq: the plant's number of positions (where v starts in ``x``).
        """
        if not any(self.speed_gain):
            return np.full(len(t), self.floor)
        speed = np.abs(np.asarray(x)[:, nq:]) @ np.asarray(self.speed_gain, dtype=float)
        integral = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])
        return self.floor + windowed_difference(t, integral, self.window)


def calibrate_threshold(
    plant,
    t,
    x,
    u,
    *,
    model,
    window: float = 1.0,
    quantile: float = 1.0,
    margin: float = 1.5,
    grow_with_speed: bool = False,
) -> ThresholdCalibration:
    """A threshold from nominal (fault-free) data: ``margin`` × the ``quantile`` of |r_E|.

    Calibrate on data the model was *not* fitted to (a second nominal run, or the
    held-out blocks): the training residual of an identified model is far smaller than
    what it leaves on new data. The trade: a larger margin or quantile lowers the false
    alarms on runs like the nominal one (quantile 1.0 with margin > 1 leaves none on the
    calibration data itself) and raises the energy a fault must inject per window before
    it is seen (a loss of efficiency K is seen once its window energy K·∫|q̇ᵀBu| exceeds
    th). With ``grow_with_speed`` the band is th_0 + k ∫|q̇|₁: k is fitted to the upper
    envelope of |r_E| against the joints' motion in the window (model errors scale with
    motion), so that slow phases keep a tight band.

    Args:
        plant, t, x, u: the nominal log (as for :func:`~drake_fdi.offline.analyze_log`).
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        window: T (s), the residual's window.
        quantile: in (0, 1], of |r_E| over the log.
        margin: ≥ 1, the factor on it.
        grow_with_speed: fit the speed-proportional part too.

    Raises:
        ValueError: a bad log (naming the array and sample), the robot does not move in
            it (RMS joint speed below :data:`MIN_RMS_SPEED`, with the measured value), or
            the residual is 0 on the whole log (a band of 0 calibrates nothing).
    """
    from drake_fdi.energy import EnergyBalance

    quantile = check_range("quantile", quantile, 0.0, 1.0)
    margin = check_range("margin", margin, 1.0, 1e3, low_open=False)
    balance = EnergyBalance(plant, model)
    nq = plant.num_positions()
    t, x, u = as_log(t, x, u, nx=nq + plant.num_velocities(), nu=plant.num_actuators())
    require_motion(t, x, nq, who="calibrate_threshold")
    r = np.abs(balance.residual(t, x, u, window=window))
    gain = np.zeros(plant.num_velocities())
    if grow_with_speed:
        speed = np.abs(np.asarray(x)[:, nq:]).sum(axis=1)
        integral = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])
        motion = windowed_difference(t, integral, window)
        # The upper envelope through the origin: the smallest k with |r| <= k·motion on
        # the 90 % of the samples with the most motion, half of it as the gain.
        moving = motion > np.quantile(motion, 0.1)
        k = float(np.quantile(r[moving] / motion[moving], quantile)) if moving.any() else 0.0
        gain[:] = 0.5 * k
        r = np.maximum(r - 0.5 * k * motion, 0.0)
    covered = float(np.quantile(r, quantile))
    if not (covered > 0.0 or gain.any()):
        raise ValueError(
            "calibrate_threshold: the energy residual is 0 on the whole log: a band of 0 "
            "would call any model error a fault (is the log the model's own simulation?)"
        )
    model_error = 0.0
    uncertainty = getattr(model, "uncertainty", None)
    if uncertainty is not None:  # s₀: what the floor covers of the model's error
        from drake_fdi.regressor import EnergyRegressor

        _, deviation = uncertainty.on_log(EnergyRegressor(plant), t, x)
        model_error = float(deviation.max()) if len(deviation) else 0.0
    return ThresholdCalibration(
        floor=margin * covered,
        speed_gain=tuple(margin * gain),
        window=float(window),
        quantile=quantile,
        margin=margin,
        covered=covered,
        model_error_covered=model_error,
    )


def calibrate_observer_thresholds(
    plant,
    t,
    x,
    u,
    *,
    model,
    gain: float | None = None,
    sample_period: float | None = None,
    quantile: float = 1.0,
    margin: float = 1.5,
) -> list[float]:
    """Per-joint thresholds th_i of the momentum observer from nominal data: ``margin`` ×
    the ``quantile`` of |r_i| of the offline observer (:meth:`~drake_fdi.momentum.
    MomentumBalance.observer_residual`) on the log resampled at the observer's
    ``sample_period``, for :class:`~drake_fdi.observer.ObserverConfig`'s
    ``joint_thresholds``. As for :func:`calibrate_threshold`, calibrate on data the model
    was not fitted to.

    Args:
        plant, t, x, u: the nominal log (as for :func:`~drake_fdi.offline.analyze_log`).
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        gain: the observer's K_O (1/s); default :class:`~drake_fdi.observer.
            ObserverConfig`'s.
        sample_period: the observer's period (s); default ObserverConfig's.
        quantile: in (0, 1], of |r_i| over the log.
        margin: ≥ 1, the factor on it.

    Raises:
        ValueError: a bad log, a log in which the robot does not move (RMS joint speed
            below :data:`MIN_RMS_SPEED`), or a residual that is 0 on the whole log.
    """
    quantile = check_range("quantile", quantile, 0.0, 1.0)
    margin = check_range("margin", margin, 1.0, 1e3, low_open=False)
    _, _, _, r = _observer_log(
        plant, t, x, u, model, gain, sample_period, who="calibrate_observer_thresholds"
    )
    thresholds = [float(margin * np.quantile(r[:, i], quantile)) for i in range(r.shape[1])]
    return thresholds


def _observer_log(plant, t, x, u, model, gain, sample_period, *, who):
    """The log resampled at the observer's period: (ts, xs, us, |r|) with r the offline
    observer's residual; ValueError for a log that calibrates nothing."""
    from drake_fdi.momentum import MomentumBalance
    from drake_fdi.observer import ObserverConfig

    observer = ObserverConfig()
    observer.gain = observer.gain if gain is None else gain
    observer.sample_period = observer.sample_period if sample_period is None else sample_period
    observer.validate()
    gain, sample_period = observer.gain, observer.sample_period
    balance = MomentumBalance(plant, model)
    t, x, u = as_log(t, x, u, nx=balance.nq + balance.nv, nu=balance.nu)
    require_motion(t, x, balance.nq, who=who)
    count = int((t[-1] - t[0]) / sample_period) + 1
    if count < 3:
        raise ValueError(
            f"the log spans {t[-1] - t[0]:g} s: too short for sample_period = {sample_period:g} s"
        )
    if count > MAX_RESAMPLED:
        raise ValueError(
            f"the log spans {t[-1] - t[0]:g} s: {count} samples at sample_period "
            f"= {sample_period:g} s, more than {MAX_RESAMPLED}"
        )
    ts = np.arange(t[0], t[-1] + 1e-12, sample_period)
    xs = np.stack([np.interp(ts, t, x[:, i]) for i in range(x.shape[1])], axis=1)
    us = np.stack([np.interp(ts, t, u[:, i]) for i in range(u.shape[1])], axis=1)
    r = np.abs(balance.observer_residual(ts, xs, us, gain=gain))
    for i in range(r.shape[1]):
        if not np.nanmax(r[:, i]) > 0.0:
            raise ValueError(
                f"the observer's |r_{i}| is 0 on the whole log: a nominal log must "
                "move the robot (a constant log calibrates nothing)"
            )
    return ts, xs, us @ balance.actuation_matrix.T, r  # Bu: torque per velocity


@dataclass(frozen=True)
class ObserverBands:
    """The momentum observer's band per joint, th_i(t) = th_i + a_i |q̇_i| + b_i |(Bu)_i|
    (:func:`calibrate_observer_bands`), as :class:`~drake_fdi.observer.ObserverConfig`'s
    ``joint_thresholds``, ``speed_gains`` and ``torque_gains``.

    Args:
        thresholds: th_i (N m or N), > 0.
        speed_gains: a_i ≥ 0 (N m per rad/s).
        torque_gains: b_i ≥ 0.
        margin: the factor the envelope was multiplied by.
    """

    thresholds: tuple[float, ...]
    speed_gains: tuple[float, ...]
    torque_gains: tuple[float, ...]
    margin: float = 1.5

    def observer_fields(self) -> dict:
        """The fields of :class:`~drake_fdi.observer.ObserverConfig` they set."""
        return {
            "joint_thresholds": list(self.thresholds),
            "speed_gains": list(self.speed_gains),
            "torque_gains": list(self.torque_gains),
        }


def calibrate_observer_bands(
    plant,
    t,
    x,
    u,
    *,
    model,
    gain: float | None = None,
    sample_period: float | None = None,
    margin: float = 1.5,
) -> ObserverBands:
    """The observer's per-joint bands that follow the motion, from nominal data.

    For each joint i, the tightest envelope th_i + a_i |q̇_i| + b_i |(Bu)_i| ≥ |r_i| at
    every instant of the offline observer on the log (a linear program: the smallest
    mean band over the log with th_i, a_i, b_i ≥ 0), times ``margin``. At rest only th_i
    and the torque holding the robot remain: the band is tight where the noise is low (a
    loss of efficiency at rest, r ≈ −K u, is seen as soon as K u leaves it), and wide in
    the motion phases where the model's errors and the velocity noise grow. As for
    :func:`calibrate_threshold`, calibrate on data the model was not fitted to.

    Args:
        plant, t, x, u: the nominal log (as for :func:`~drake_fdi.offline.analyze_log`).
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        gain: the observer's K_O (1/s); default ObserverConfig's.
        sample_period: the observer's period (s); default ObserverConfig's.
        margin: ≥ 1, the factor on the envelope.

    Raises:
        ValueError: as :func:`calibrate_observer_thresholds`.
    """
    from scipy.optimize import linprog

    margin = check_range("margin", margin, 1.0, 1e3, low_open=False)
    _, xs, torques, r = _observer_log(
        plant, t, x, u, model, gain, sample_period, who="calibrate_observer_bands"
    )
    nq = xs.shape[1] - r.shape[1]
    rows = []
    for i in range(r.shape[1]):
        keep = np.isfinite(r[:, i])
        features = np.column_stack(
            [np.ones(keep.sum()), np.abs(xs[keep, nq + i]), np.abs(torques[keep, i])]
        )
        scale = np.maximum(features.max(axis=0), 1e-12)  # a well-scaled LP
        a = features / scale
        floor = 1e-3 * float(r[keep, i].max())  # th_i > 0
        fit = linprog(
            a.mean(axis=0),
            A_ub=-a,
            b_ub=-r[keep, i],
            bounds=[(floor, None), (0.0, None), (0.0, None)],
            method="highs",
        )
        if fit.status != 0:  # not expected: a constant band is always feasible
            raise ValueError(f"calibrate_observer_bands: joint {i}: {fit.message}")
        rows.append(margin * fit.x / scale)
    c, speed, torque = np.array(rows).T
    return ObserverBands(
        thresholds=tuple(float(v) for v in c),
        speed_gains=tuple(float(v) for v in speed),
        torque_gains=tuple(float(v) for v in torque),
        margin=margin,
    )


def calibrate_isolator_noise(
    plant,
    t,
    x,
    u,
    *,
    model,
    window: float = 1.0,
    sample_period: float | None = None,
    span: float = 2.0,
    quantile: float = 1.0,
) -> float:
    """The energy isolator's noise floor ν_0 (J² per increment) from nominal data: the
    ``quantile`` over the log of the mean square increment ΔW² of the fault energy W at
    the isolator's instants, averaged over ``span`` seconds — the noise an isolation
    starting anywhere in the motion may meet (for :class:`~drake_fdi.config.
    IsolatorConfig`'s ``noise_floor``).

    On the paper's arm under good encoders the 2 s means differ 20× along the trajectory
    (1.2e-5 to 2.4e-4 J²) and hardly between noise seeds: the increments carry the
    model's error and the filters' distortion along the motion, not only white noise,
    so the estimate in the 2 s before a detection misjudges what follows it.

    Args:
        plant, t, x, u: the nominal log (as for :func:`~drake_fdi.offline.analyze_log`).
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        window: T (s) of the residual.
        sample_period: the isolator's period (s); default IsolatorConfig's.
        span: the averaging span (s), > 0: the isolation horizon's order.
        quantile: in (0, 1], of the span means.

    Raises:
        ValueError: a bad log, a log in which the robot does not move, or one shorter
            than ``span``.
    """
    from drake_fdi.config import IsolatorConfig
    from drake_fdi.offline import monitor_of_log

    quantile = check_range("quantile", quantile, 0.0, 1.0)
    span = check_range("span", span, 0.0, 1e6)
    h = IsolatorConfig().sample_period if sample_period is None else sample_period
    h = check_range("sample_period", h, 0.0, 1.0)
    kernel = monitor_of_log(plant, model=model, window=window)
    t, x, u = as_log(t, x, u, nx=kernel.nx, nu=kernel.nu)
    require_motion(t, x, kernel.nq, who="calibrate_isolator_noise")
    if t[-1] - t[0] < span + h:
        raise ValueError(
            f"calibrate_isolator_noise: the log spans {t[-1] - t[0]:g} s, shorter than "
            f"span = {span:g} s"
        )
    run = kernel.run(t, x, u)
    instants = np.arange(t[0] + h, t[-1], h)
    w = np.interp(instants, run.time, run.fault_energy)
    squares = np.diff(w) ** 2
    per_span = max(1, int(round(span / h)))
    means = np.convolve(squares, np.full(per_span, 1.0 / per_span), mode="valid")
    return float(np.quantile(means, quantile))
