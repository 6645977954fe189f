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
import math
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
    "CALIBRATION_RANGES",
    "DEFAULT_FALSE_ALARM_RATE",
    "MIN_RMS_SPEED",
    "ObserverBands",
    "ThresholdCalibration",
    "calibrate_isolator_noise",
    "calibrate_observer_bands",
    "calibrate_observer_thresholds",
    "calibrate_observer_thresholds_on_runs",
    "calibrate_threshold",
    "calibrate_threshold_on_runs",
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


#: The plausible range of each number of a calibration file (:meth:`ThresholdCalibration.
#: from_dict`): (low, high, low included). Energies in J, a window in s.
CALIBRATION_RANGES = {
    "floor": (0.0, 1e6, True),
    "window": (0.0, 3600.0, False),
    "quantile": (0.0, 1.0, False),
    "margin": (1.0, 1e6, True),  # the rate rule writes the factor it gave: may exceed 1e3
    "covered": (0.0, 1e6, True),
    "model_error_covered": (0.0, 1e6, True),
    "false_alarm_rate": (0.0, 0.5, True),
    "predicted_rate": (0.0, 1.0, True),
    "rate_duration": (0.0, 1e7, True),
}
#: The default false-alarm rate of :func:`calibrate_threshold`: per nominal run.
DEFAULT_FALSE_ALARM_RATE = 0.01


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
        margin: the factor on that quantile: ``floor`` = ``margin`` × ``covered`` (with
            a stated false-alarm rate, the factor the rate gave).
        covered: the nominal |r_E| quantile it was computed from (J), the largest over
            the calibration runs.
        model_error_covered: s₀ (J), the largest predicted model error on the log
            (:mod:`drake_fdi.uncertainty`) when the model carries an uncertainty: the
            floor covers the model error up to it; where the robot later moves so that
            the predicted error exceeds it, the monitor's band grows (z·(s − s₀),
            :attr:`~drake_fdi.config.MonitorConfig.model_error_sigmas`). 0 otherwise.
        false_alarm_rate: the rate the floor was set for (per nominal run of
            ``rate_duration`` s); 0: the ``margin`` rule.
        predicted_rate: the false-alarm rate the fitted tail predicts at ``floor`` per
            run of ``rate_duration`` s (≤ ``false_alarm_rate``: the floor is never below
            a calibration maximum); 0 with the margin rule.
        predicted_rate_interval: its 95 % interval (the scale's χ² interval).
        rate_duration: the run duration (s) the rates are per.
        runs: the nominal runs it was calibrated on.
        degrees_of_freedom: of the tail's scale (below 10: too little nominal data).
    """

    floor: float
    speed_gain: tuple[float, ...] = ()
    window: float = 1.0
    quantile: float = 1.0
    margin: float = 1.5
    covered: float = 0.0
    model_error_covered: float = 0.0
    false_alarm_rate: float = 0.0
    predicted_rate: float = 0.0
    predicted_rate_interval: tuple[float, ...] = ()
    rate_duration: float = 0.0
    runs: int = 1
    degrees_of_freedom: int = 0

    @property
    def enough_data(self) -> bool:
        """False when a stated rate rests on fewer than 10 degrees of freedom (too few
        or too short nominal runs to fit the maximum's tail)."""
        from drake_fdi._extremes import MIN_DEGREES_OF_FREEDOM

        return not self.false_alarm_rate or self.degrees_of_freedom >= MIN_DEGREES_OF_FREEDOM

    def describe_rate(self) -> str:
        """One line on the stated and predicted false-alarm rates (empty for the margin
        rule), e.g. ``false alarms: 1 % stated per 10 s run, 0.42 % predicted (95 %:
        0.1-1.3 %) from 3 runs``."""
        if not self.false_alarm_rate:
            return ""
        from drake_fdi._extremes import runs_to_check

        low, high = (self.predicted_rate_interval or (math.nan, math.nan))[:2]
        line = (
            f"false alarms: {100 * self.false_alarm_rate:.3g} % stated per "
            f"{self.rate_duration:.4g} s run, {100 * self.predicted_rate:.2g} % predicted "
            f"(95 %: {100 * low:.2g}-{100 * high:.2g} %) from {self.runs} nominal "
            f"run{'s' if self.runs != 1 else ''}; checking it takes "
            f"{runs_to_check(self.false_alarm_rate)} alarm-free runs"
        )
        if not self.enough_data:
            line += (
                f"; too little nominal data: the tail rests on {self.degrees_of_freedom} "
                "degrees of freedom (at least 10: more or longer calibration runs)"
            )
        return line

    def threshold_kwargs(self) -> dict:
        """Keyword arguments for :class:`~drake_fdi.threshold.EnergyThreshold` (with
        ``window``)."""
        out = {"floor": self.floor, "window": self.window}
        if any(self.speed_gain):
            out["friction_bound"] = np.asarray(self.speed_gain, dtype=float)
        return out

    def to_dict(self) -> dict:
        """Plain data (JSON-ready)."""
        return {
            **asdict(self),
            "speed_gain": [float(k) for k in self.speed_gain],
            "predicted_rate_interval": [float(k) for k in self.predicted_rate_interval],
        }

    @classmethod
    def from_dict(cls, data: dict) -> ThresholdCalibration:
        """The inverse of :meth:`to_dict`; ValueError for a missing or bad field.

        Args:
            data: a dict as :meth:`to_dict` gives, or as read from a calibration file
                (its ``format`` entry is ignored): ``floor`` (J) is needed; every other
                field defaults to the field default. Every number must lie in its
                plausible range, :data:`CALIBRATION_RANGES` (a floor of 1e300 J would
                mask any fault, a margin of 0 is no calibration); ``speed_gain``
                entries in [0, 1e6]; ``runs`` and ``degrees_of_freedom`` whole numbers
                ≥ 1 and ≥ 0. Another key is an error.
        """
        if not isinstance(data, dict) or "floor" not in data:
            raise ValueError("a threshold calibration needs a 'floor' (J)")
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known - {"format"})
        if unknown:
            raise ValueError(f"unknown field(s) {unknown} of a threshold calibration")
        fields = {k: data[k] for k in known if k in data}
        for name, (low, high, closed) in CALIBRATION_RANGES.items():
            if name in fields:
                fields[name] = check_range(name, fields[name], low, high, low_open=not closed)
        for name in ("speed_gain", "predicted_rate_interval"):
            values = fields.get(name, ())
            if not isinstance(values, list | tuple):
                raise ValueError(f"{name} must be a list of numbers, got {values!r}")
            high = 1e6 if name == "speed_gain" else 1.0
            fields[name] = tuple(
                check_range(f"{name}[{i}]", k, 0.0, high, low_open=False)
                for i, k in enumerate(values)
            )
        for name, low in (("runs", 1), ("degrees_of_freedom", 0)):
            value = fields.get(name, low)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} must be a whole number >= {low}, got {value!r}")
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


def _runs(runs) -> list:
    """``runs`` as a list of (t, x, u); ValueError naming what is not one."""
    if isinstance(runs, str | bytes) or not hasattr(runs, "__iter__"):
        raise ValueError(f"runs must be a sequence of nominal logs (t, x, u), got {runs!r:.60}")
    runs = list(runs)
    if not runs:
        raise ValueError("runs must hold at least one nominal log (t, x, u)")
    for i, run in enumerate(runs):
        if not isinstance(run, list | tuple) or len(run) != 3:
            raise ValueError(
                f"runs[{i}] must be a nominal log (t, x, u), got {type(run).__name__}"
                + (f" of {len(run)}" if isinstance(run, list | tuple) else "")
            )
    return runs


def _rule(margin, false_alarm_rate):
    """(margin, None) for the margin rule, (None, rate) for a stated false-alarm rate (1 %
    when neither is given), each range-checked; ValueError when both are given."""
    if margin is not None and false_alarm_rate is not None:
        raise ValueError("margin and false_alarm_rate: give one of them (margin overrides)")
    if margin is not None:
        return check_range("margin", margin, 1.0, 1e3, low_open=False), None
    rate = DEFAULT_FALSE_ALARM_RATE if false_alarm_rate is None else false_alarm_rate
    return None, check_range("false_alarm_rate", rate, 0.0, 0.5)


def calibrate_threshold(
    plant,
    t,
    x,
    u,
    *,
    model,
    window: float = 1.0,
    quantile: float = 1.0,
    margin: float | None = None,
    grow_with_speed: bool = False,
    false_alarm_rate: float | None = None,
    rate_duration: float | None = None,
) -> ThresholdCalibration:
    """A threshold from one nominal (fault-free) log: :func:`calibrate_threshold_on_runs`
    of the single run (t, x, u), with the same options.

    Args:
        plant, t, x, u: the nominal log (as for :func:`~drake_fdi.offline.analyze_log`).
        model: the monitor's model (an EnergyModel or a friction model).
        window: T (s), the residual's window.
        quantile: in (0, 1], of |r_E| over the log (the margin rule only).
        margin: ≥ 1, the factor on it; None: the false-alarm rate rule.
        grow_with_speed: fit the speed-proportional part too.
        false_alarm_rate: in (0, 0.5], per nominal run of ``rate_duration`` s; None: 1 %
            unless ``margin`` is given.
        rate_duration: the run duration (s) the rate is per; default the log's.
    """
    return calibrate_threshold_on_runs(
        plant,
        [(t, x, u)],
        model=model,
        window=window,
        quantile=quantile,
        margin=margin,
        grow_with_speed=grow_with_speed,
        false_alarm_rate=false_alarm_rate,
        rate_duration=rate_duration,
    )


def calibrate_threshold_on_runs(
    plant,
    runs,
    *,
    model,
    window: float = 1.0,
    quantile: float = 1.0,
    margin: float | None = None,
    grow_with_speed: bool = False,
    false_alarm_rate: float | None = None,
    rate_duration: float | None = None,
) -> ThresholdCalibration:
    """A threshold from nominal (fault-free) runs, for a stated false-alarm rate or by
    a margin on their largest residual.

    By default (neither ``margin`` nor ``false_alarm_rate``) the floor is set for a
    false-alarm rate of :data:`DEFAULT_FALSE_ALARM_RATE` (1 %) per nominal run: the
    runs' block maxima of |r_E| (blocks of one window) are fitted with the tail model of
    :mod:`drake_fdi._extremes` — several runs of one motion separate the model's
    repeatable error along the motion from the run-to-run spread; one run is taken as
    exchangeable blocks — and the floor is the threshold whose predicted rate is the
    stated one, never below the largest calibration maximum. The result carries the
    rate it predicts at its floor, with a 95 % interval, and the degrees of freedom the
    tail rests on (below 10: too little data; :meth:`ThresholdCalibration.describe_rate`
    says so). ``margin`` instead sets the floor to ``margin`` × the ``quantile`` of |r_E|
    (the largest over the runs), the rule before drake_fdi 0.4: one maximum is one draw,
    so the rate that gives is unknown (1/(N + 1) of new runs exceed the largest of N
    maxima before the margin).

    Calibrate on data the model was *not* fitted to (nominal runs after the
    identification run, or its held-out blocks): the training residual of an identified
    model is far smaller than what it leaves on new data. The trade: a lower rate raises
    the energy a fault must inject per window before it is seen (a loss of efficiency K
    is seen once its window energy K·∫|q̇ᵀBu| exceeds th). With ``grow_with_speed`` the
    band is th_0 + k ∫|q̇|₁: k is fitted to the upper envelope of |r_E| against the
    joints' motion in the window (model errors scale with motion), so that slow phases
    keep a tight band; the rate or margin then applies to what is left above k·motion.

    Args:
        plant: the robot's finalized MultibodyPlant.
        runs: a sequence of nominal logs (t, x, u) (as for
            :func:`~drake_fdi.offline.analyze_log`): repeats of one motion, or one log.
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        window: T (s), the residual's window.
        quantile: in (0, 1], of |r_E| over each run (the margin rule only).
        margin: ≥ 1, the factor on it; None: the false-alarm rate rule.
        grow_with_speed: fit the speed-proportional part too.
        false_alarm_rate: the probability in (0, 0.5] that one nominal run of
            ``rate_duration`` s alarms; None: 1 % unless ``margin`` is given.
        rate_duration: the run duration (s) the rate is per; default the calibration
            runs' (the shortest). E.g. 3600 for a rate per hour of operation.

    Raises:
        ValueError: a bad log (naming the run, array and sample), a robot that does not
            move in a run (RMS joint speed below :data:`MIN_RMS_SPEED`, with the measured
            value), a residual of 0 on every run (a band of 0 calibrates nothing),
            ``margin`` and ``false_alarm_rate`` both given, a ``quantile`` other than 1
            with a rate, or runs shorter than two windows for a rate.
    """
    from drake_fdi._extremes import fit_block_maxima
    from drake_fdi.energy import EnergyBalance

    quantile = check_range("quantile", quantile, 0.0, 1.0)
    margin, false_alarm_rate = _rule(margin, false_alarm_rate)
    if margin is None and quantile != 1.0:
        raise ValueError(
            f"quantile must be 1 with a false-alarm rate (the tail of the maxima sets "
            f"the floor), got {quantile!r}; quantile applies to the margin rule"
        )
    if rate_duration is not None:
        rate_duration = check_range("rate_duration", rate_duration, 0.0, 1e7)
    runs = _runs(runs)
    balance = EnergyBalance(plant, model)
    nq, nv = plant.num_positions(), plant.num_velocities()
    logs, residuals, motions = [], [], []
    for i, (t, x, u) in enumerate(runs):
        who = "calibrate_threshold" if len(runs) == 1 else f"calibrate_threshold: run {i}"
        try:
            t, x, u = as_log(t, x, u, nx=nq + nv, nu=plant.num_actuators())
        except ValueError as e:
            raise ValueError(e if len(runs) == 1 else f"run {i}: {e}") from None
        require_motion(t, x, nq, who=who)
        logs.append((t, x, u))
        residuals.append(np.abs(balance.residual(t, x, u, window=window)))
        if grow_with_speed:
            speed = np.abs(x[:, nq:]).sum(axis=1)
            integral = np.concatenate(
                [[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))]
            )
            motions.append(windowed_difference(t, integral, window))
    gain = np.zeros(nv)
    if grow_with_speed:
        # The upper envelope through the origin: the smallest k with |r| <= k·motion on
        # the 90 % of the samples with the most motion, half of it as the gain.
        motion, r = np.concatenate(motions), np.concatenate(residuals)
        moving = motion > np.quantile(motion, 0.1)
        k = float(np.quantile(r[moving] / motion[moving], quantile)) if moving.any() else 0.0
        gain[:] = 0.5 * k
        residuals = [
            np.maximum(r - 0.5 * k * m, 0.0) for r, m in zip(residuals, motions, strict=True)
        ]
    covered = max(float(np.quantile(r, quantile)) for r in residuals)
    if not (covered > 0.0 or gain.any()):
        raise ValueError(
            "calibrate_threshold: the energy residual is 0 on the whole log: a band of 0 "
            "would call any model error a fault (is the log the model's own simulation?)"
        )
    rates: dict = {}
    if margin is None:
        try:
            tail = fit_block_maxima(
                [(log[0], r) for log, r in zip(logs, residuals, strict=True)], block=window
            )
        except ValueError as e:
            raise ValueError(f"calibrate_threshold: false_alarm_rate: {e}") from None
        duration = tail.duration if rate_duration is None else rate_duration
        floor = max(tail.threshold(false_alarm_rate, duration=duration), tail.largest)
        margin = floor / covered if covered > 0 else 1.0
        rates = dict(
            false_alarm_rate=false_alarm_rate,
            predicted_rate=tail.rate(floor, duration=duration),
            predicted_rate_interval=tail.rate_interval(floor, duration=duration),
            rate_duration=duration,
            degrees_of_freedom=tail.degrees_of_freedom,
        )
    else:
        floor = margin * covered
    model_error = 0.0
    uncertainty = getattr(model, "uncertainty", None)
    if uncertainty is not None:  # s₀: what the floor covers of the model's error
        from drake_fdi.regressor import EnergyRegressor

        regressor = EnergyRegressor(plant)
        for t, x, _ in logs:
            _, deviation = uncertainty.on_log(regressor, t, x)
            model_error = max(model_error, float(deviation.max()) if len(deviation) else 0.0)
    return ThresholdCalibration(
        floor=floor,
        speed_gain=tuple(margin * gain),
        window=float(window),
        quantile=quantile,
        margin=margin,
        covered=covered,
        model_error_covered=model_error,
        runs=len(logs),
        **rates,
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
    margin: float | None = None,
    false_alarm_rate: float | None = None,
) -> list[float]:
    """Per-joint thresholds th_i of the momentum observer from one nominal log:
    :func:`calibrate_observer_thresholds_on_runs` of the single run.

    Args:
        plant, t, x, u: the nominal log (as for :func:`~drake_fdi.offline.analyze_log`).
        model: the monitor's model (an EnergyModel or a friction model).
        gain: the observer's K_O (1/s); default :class:`~drake_fdi.observer.
            ObserverConfig`'s.
        sample_period: the observer's period (s); default ObserverConfig's.
        quantile: in (0, 1], of |r_i| over the log (the margin rule only).
        margin: ≥ 1, the factor on it; None: the false-alarm rate rule.
        false_alarm_rate: in (0, 0.5], that any joint alarms on a nominal run of the
            log's length; None: 1 % unless ``margin`` is given.
    """
    return calibrate_observer_thresholds_on_runs(
        plant,
        [(t, x, u)],
        model=model,
        gain=gain,
        sample_period=sample_period,
        quantile=quantile,
        margin=margin,
        false_alarm_rate=false_alarm_rate,
    )


#: The block (s) of the observer residual's maxima (it has no window of its own).
OBSERVER_BLOCK = 1.0


def calibrate_observer_thresholds_on_runs(
    plant,
    runs,
    *,
    model,
    gain: float | None = None,
    sample_period: float | None = None,
    quantile: float = 1.0,
    margin: float | None = None,
    false_alarm_rate: float | None = None,
) -> list[float]:
    """Per-joint thresholds th_i of the momentum observer from nominal runs, for
    :class:`~drake_fdi.observer.ObserverConfig`'s ``joint_thresholds``: the offline
    observer (:meth:`~drake_fdi.momentum.MomentumBalance.observer_residual`) on each run
    resampled at the observer's ``sample_period``.

    By default the thresholds are set for a false-alarm rate of 1 % per nominal run for
    the observer as a whole: each joint gets the rate divided by the number of joints
    (a union bound), from the tail of its |r_i| maxima over blocks of
    :data:`OBSERVER_BLOCK` s (:mod:`drake_fdi._extremes`, as :func:`calibrate_threshold_on_runs`),
    and never below its largest calibration value. ``margin`` instead gives ``margin`` ×
    the ``quantile`` of |r_i| (the largest over the runs). As for
    :func:`calibrate_threshold`, calibrate on data the model was not fitted to.

    Args:
        plant: the robot's finalized MultibodyPlant.
        runs: a sequence of nominal logs (t, x, u), repeats of one motion or one log.
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        gain: the observer's K_O (1/s); default :class:`~drake_fdi.observer.
            ObserverConfig`'s.
        sample_period: the observer's period (s); default ObserverConfig's.
        quantile: in (0, 1], of |r_i| over each run (the margin rule only).
        margin: ≥ 1, the factor on it; None: the false-alarm rate rule.
        false_alarm_rate: in (0, 0.5], that any joint alarms on a nominal run; None: 1 %
            unless ``margin`` is given.

    Raises:
        ValueError: a bad log, a log in which the robot does not move (RMS joint speed
            below :data:`MIN_RMS_SPEED`), a residual that is 0 on the whole log, or runs
            too short for the tail (under two blocks).
    """
    from drake_fdi._extremes import fit_block_maxima

    quantile = check_range("quantile", quantile, 0.0, 1.0)
    margin, false_alarm_rate = _rule(margin, false_alarm_rate)
    traces = [
        _observer_log(
            plant, t, x, u, model, gain, sample_period, who="calibrate_observer_thresholds"
        )
        for t, x, u in _runs(runs)
    ]
    nv = traces[0][3].shape[1]
    if margin is not None:
        return [
            float(margin * max(np.quantile(r[:, i], quantile) for _, _, _, r in traces))
            for i in range(nv)
        ]
    thresholds = []
    for i in range(nv):
        try:
            tail = fit_block_maxima([(ts, r[:, i]) for ts, _, _, r in traces], block=OBSERVER_BLOCK)
        except ValueError as e:
            raise ValueError(f"calibrate_observer_thresholds: false_alarm_rate: {e}") from None
        thresholds.append(float(max(tail.threshold(false_alarm_rate / nv), tail.largest)))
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
