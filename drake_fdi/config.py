"""The monitor's options as plain dataclasses (pure Python: the command line and YAML
read them without building anything).

- :class:`DetectorConfig` — how the detector locates the crossing |r_E| = th;
- :class:`IsolatorConfig` — the one isolation rule after a detection (horizon, the
  paper's correlation threshold, significance, fit threshold, noise window), shared by
  the energy isolator and the momentum observer's diagnoser, and the energy isolator's
  sampling;
- :class:`ObserverConfig` — the momentum observer (gain, period, per-joint thresholds);
- :class:`MonitorConfig` — the whole monitor: window, floor, model-error bounds, the
  detector's :class:`DetectorConfig`, the two above, and how it runs
  (sampled or continuous).

No ``from __future__ import annotations`` here: pydrake's ``yaml_load_typed`` reads the
field types at run time.
"""

from dataclasses import dataclass, field

import numpy as np

from drake_fdi._validation import (
    as_finite_vector,
    check_choice,
    check_finite_nonnegative,
    check_finite_positive,
    check_open_fraction,
    check_range,
    check_window,
    configured,
)

__all__ = [
    "DEFAULT_SAMPLE_PERIOD",
    "DEFAULT_WINDOW_SAMPLE_PERIOD",
    "MAX_WINDOW_SAMPLES",
    "DetectorConfig",
    "check_window_samples",
    "DEFAULT_BATCH_PERIOD",
    "DEFAULT_MONITOR_SAMPLE_PERIOD",
    "DEFAULT_OBSERVER_PERIOD",
    "IMPLEMENTATIONS",
    "IsolatorConfig",
    "MonitorConfig",
    "ObserverConfig",
]

#: Default sampling period of the monitor's decisions and isolation (s), binary-exact.
#: Every decision of the continuous chain is a Drake discrete update (event handling
#: plus the Python that evaluates the residual), so its cost grows with the rate
#: (measured with drake_fdi 0.1 on the paper's 20 s run: deciding at 1 kHz added
#: ~1.3 s, at 1/128 s ~0.2 s). At 1/128 s the decision lags the crossing by at most
#: 7.8 ms and the detection instant is still located to ~1e-5 s by interpolation
#: between the decisions (see FaultDetector).
DEFAULT_SAMPLE_PERIOD = 1.0 / 128.0

#: Default sampling period of the window delay lines (s). The simulator copies the whole
#: discrete state at every update, so a 1 s window sampled at 1 kHz (2 × 1024 samples a
#: block) made the monitored run 3× slower (drake_fdi 0.1); at 1/64 s the lines hold 64
#: samples. W is smooth, so the linear interpolation between samples errs by at most
#: h²/8 · max|dP_f/dt| (≈ 3e-5 J per W/s of fault-power rate), and nothing without a
#: fault (W ≡ 0).
DEFAULT_WINDOW_SAMPLE_PERIOD = 1.0 / 64.0


#: Most samples a window's delay line may hold: each holds a few floats and the
#: simulator copies every delay line at each update (2**16 samples of 1/64 s: a 17 min
#: window).
MAX_WINDOW_SAMPLES = 2**16


def check_window_samples(window, sample_period) -> int:
    """T/h, validated: ``window`` a multiple of ``sample_period``, ≥ 2 and at most
    :data:`MAX_WINDOW_SAMPLES` samples.

    Args:
        window: T (s), finite and > 0.
        sample_period: h (s), finite and > 0, of the window's delay line.

    Raises:
        ValueError: naming ``window`` or ``sample_period``.
    """
    check_finite_positive("window", window)
    check_finite_positive("sample_period", sample_period)
    if window / sample_period > MAX_WINDOW_SAMPLES:
        raise ValueError(
            f"window must span at most {MAX_WINDOW_SAMPLES} samples of {sample_period!r} s "
            f"({MAX_WINDOW_SAMPLES * sample_period:g} s; the delay line holds every sample "
            f"and is copied at each update), got {window!r} s"
        )
    m = check_window("window", window, sample_period)
    if m < 2:
        raise ValueError(
            f"window must span at least 2 sample periods ({2 * sample_period!r} s), "
            f"got {window!r} s"
        )
    return m


_LOCALIZATIONS = ("witness", "sampled")


@dataclass
class DetectorConfig:
    """Options of :class:`FaultDetector` (the one place their defaults live).

    Args:
        localization: how the crossing |r_E| = th is located: ``"witness"`` (a Drake
            witness function, exact to the integrator's accuracy) or ``"sampled"``
            (decisions every ``sample_period``, interpolated; cheaper).
        sample_period: period (s) of the decisions with ``"sampled"``.
    """

    localization: str = "witness"
    sample_period: float = DEFAULT_SAMPLE_PERIOD

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        check_choice("localization", self.localization, _LOCALIZATIONS)
        self.sample_period = check_finite_positive("sample_period", self.sample_period)


_COMPARISONS = ("increments", "cumulative")


@dataclass
class IsolatorConfig:
    """The isolation rule after a detection (the one place its defaults live), for the
    energy isolator (:class:`~drake_fdi.isolation.FaultIsolator`, the sampled monitor)
    and the momentum observer's diagnoser alike, and the energy isolator's sampling.

    Args:
        horizon: T_F (s) > 0, the isolation period after the detection. 2 s by default;
            the paper's experiment uses 9.5 s (faults at 10 s, runs end at 20 s). A run
            that ends earlier still gets a diagnosis of what it saw, marked partial.
        correlation_threshold: th1 ∈ (0, 1) of the paper's live rule σ > th1.
        significance: share of ‖Δr‖ a pattern must explain in the final fit, ∈ (0, 1).
        fit_threshold: uncentred R² the final fit must reach, ∈ (0, 1); else unknown.
        sample_period: h (s) of the samples.
        comparison: ``"increments"`` (default) or ``"cumulative"``.
        noise_window: τ (s) of the running mean of Δr² before the detection, the
            residual's noise (sensor noise and model error) that the final fit sets
            aside (see :func:`~drake_fdi._statistics.isolate_from_sums`); 0: assume
            noise-free data. Increments only.
        noise_floor: ν_0 ≥ 0 (J² per increment of ``sample_period``): the residual's
            noise calibrated on nominal data (:func:`~drake_fdi.calibration.
            calibrate_isolator_noise`); the energy isolator sets aside the larger of it
            and the running estimate before the detection — which underestimates the
            noise when the fault starts in a phase of the motion noisier than the 2 s
            before it. 0: the estimate alone.
        parsimony: ≥ 0, < 1: the R² a further pattern must add to the final fit to be
            named beside the first (see :func:`~drake_fdi._statistics.isolate_from_sums`):
            one fault named for one. 0: every pattern the stepwise test admits.
    """

    horizon: float = 2.0
    correlation_threshold: float = 0.5
    significance: float = 0.02
    fit_threshold: float = 0.9
    sample_period: float = DEFAULT_SAMPLE_PERIOD
    comparison: str = "increments"
    noise_window: float = 2.0
    noise_floor: float = 0.0
    parsimony: float = 0.0

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        self.horizon = check_finite_positive("horizon", self.horizon)
        self.noise_floor = check_finite_nonnegative("noise_floor", self.noise_floor)
        self.noise_window = check_range("noise_window", self.noise_window, 0.0, 1e6, low_open=False)
        self.parsimony = check_range("parsimony", self.parsimony, 0.0, 0.99, low_open=False)
        for name in ("correlation_threshold", "significance", "fit_threshold"):
            setattr(self, name, check_open_fraction(name, getattr(self, name)))
        self.sample_period = check_finite_positive("sample_period", self.sample_period)
        check_choice("comparison", self.comparison, _COMPARISONS)

    def rule(self, parsimony: float | None = None) -> dict:
        """The decision rule's keyword arguments for ``isolate_from_sums``.

        Args:
            parsimony: the observer's (:attr:`ObserverConfig.parsimony`) in place of
                this config's; None: this config's.
        """
        return dict(
            correlation_threshold=self.correlation_threshold,
            significance=self.significance,
            fit_threshold=self.fit_threshold,
            parsimony=self.parsimony if parsimony is None else parsimony,
        )


#: Default sampling period of the observer (s): binary-exact, close to the 1 kHz of
#: a robot's controller; see ObserverConfig.
DEFAULT_OBSERVER_PERIOD = 1.0 / 256.0

#: Observer gains above this (1/s) would make K_O h large at any practical period.
MAX_GAIN = 1e4

#: The shortest sampling period (s): 100 kHz, beyond any robot's sensors (and the
#: simulator would stop at every sample).
MIN_SAMPLE_PERIOD = 1e-5


@dataclass
class ObserverConfig:
    """Options of the momentum observer and its decision (the one place their defaults
    live).

    Args:
        gain: K_O (1/s) > 0: the residual's bandwidth (r = K_O/(s + K_O)·f). 50 by
            default (peers: 50 on 2-link arms, 40–90 per joint on a UR10).
        sample_period: h (s) of the observer's samples; K_O·h must be ≤ 1.
        threshold: th (N m or N) on every |r_i|.
        joint_thresholds: one th_i per generalized velocity, overriding ``threshold``
            (empty: all ``threshold``).
        speed_gains: a_i ≥ 0 per generalized velocity (N m per rad/s, or N per m/s):
            the band of |r_i| grows by a_i |q̇_i| (empty: 0).
        torque_gains: b_i ≥ 0 per generalized velocity (dimensionless): the band grows
            by b_i |(Bu)_i| too (empty: 0). With them the band follows the motion,
            th_i(t) = th_i + a_i |q̇_i(t)| + b_i |(Bu)_i(t)|: tight at rest, wide where
            the model's errors and the noise grow with speed and torque
            (:func:`~drake_fdi.calibration.calibrate_observer_bands` fits them); the
            sampled monitor only.
        parsimony: the observer's :attr:`IsolatorConfig.parsimony` (0.02 by default,
            where the energy isolator's is 0): the R² a further pattern must add to be
            named. The observer's residual is joint-wise, and a model's joint-wise error
            fits a tiny second pattern beside the true one (on the UR5, a 0.4 % loss on
            another joint in 26 of 90 detections); on two UR5 motions it was not chosen
            on, 0.02 named the one right pattern in 23 of 23 detections.

    The isolation after a detection follows the monitor's one rule,
    :class:`IsolatorConfig` (horizon, correlation threshold, significance, fit threshold,
    noise window), applied to r against the filtered patterns (the noise: the running
    mean of (r_i/th_i)² before the detection), with the observer's ``parsimony``.
    """

    gain: float = 50.0
    sample_period: float = DEFAULT_OBSERVER_PERIOD
    threshold: float = 0.1
    joint_thresholds: list[float] = field(default_factory=list)
    speed_gains: list[float] = field(default_factory=list)
    torque_gains: list[float] = field(default_factory=list)
    parsimony: float = 0.02

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        self.gain = check_range("gain", self.gain, 0.0, MAX_GAIN)
        self.parsimony = check_range("parsimony", self.parsimony, 0.0, 0.99, low_open=False)
        self.sample_period = check_range("sample_period", self.sample_period, 0.0, 1.0)
        if self.sample_period < MIN_SAMPLE_PERIOD:
            raise ValueError(
                f"sample_period must be >= {MIN_SAMPLE_PERIOD} s (100 kHz), "
                f"got {self.sample_period!r}"
            )
        if self.gain * self.sample_period > 1.0:
            raise ValueError(
                f"gain × sample_period must be <= 1 (the filter would lag its own samples), "
                f"got {self.gain!r} × {self.sample_period!r}"
            )
        self.threshold = check_finite_positive("threshold", self.threshold)
        if not isinstance(self.joint_thresholds, (list, tuple, np.ndarray)):
            raise ValueError(
                f"joint_thresholds must be a list of thresholds > 0, got {self.joint_thresholds!r}"
            )
        self.joint_thresholds = [
            check_finite_positive(f"joint_thresholds[{i}]", th)
            for i, th in enumerate(self.joint_thresholds)
        ]
        for name in ("speed_gains", "torque_gains"):
            values = getattr(self, name)
            if not isinstance(values, (list, tuple)):
                raise ValueError(f"{name} must be a list of gains >= 0, got {values!r}")
            setattr(
                self,
                name,
                [check_finite_nonnegative(f"{name}[{i}]", g) for i, g in enumerate(values)],
            )

    @property
    def follows_motion(self) -> bool:
        """True when the band grows with speed or torque (some gain > 0)."""
        return any(self.speed_gains) or any(self.torque_gains)

    def gains(self, nv: int) -> tuple[np.ndarray, np.ndarray]:
        """(a_i, b_i) per generalized velocity (zeros where not given).

        Args:
            nv: the plant's number of generalized velocities.
        """
        out = []
        for name in ("speed_gains", "torque_gains"):
            values = getattr(self, name)
            out.append(as_finite_vector(name, values, nv) if values else np.zeros(nv))
        return out[0], out[1]

    def thresholds(self, nv: int) -> np.ndarray:
        """th_i per generalized velocity.

        Args:
            nv: the plant's number of generalized velocities: the length
                ``joint_thresholds`` must have when it is given (ValueError otherwise);
                without it, ``threshold`` is repeated nv times.
        """
        sequence = isinstance(self.joint_thresholds, (list, tuple, np.ndarray))
        if self.joint_thresholds is None or (sequence and np.size(self.joint_thresholds) == 0):
            return np.full(nv, self.threshold)
        if not sequence:
            raise ValueError(
                f"joint_thresholds must be a list of {nv} thresholds, got {self.joint_thresholds!r}"
            )
        return as_finite_vector("joint_thresholds", self.joint_thresholds, nv)


#: The monitor's implementations (see MonitorConfig.implementation).
IMPLEMENTATIONS = ("sampled", "continuous")
#: The sampled monitor's default sample and batch periods (s): binary-exact, so that
#: the decision instants (1/128 s) and the window's (1/64 s) fall on samples.
DEFAULT_MONITOR_SAMPLE_PERIOD = 1.0 / 1024.0
DEFAULT_BATCH_PERIOD = 1.0 / 16.0


#: What ``MonitorConfig.model_band`` may choose.
MODEL_BANDS = ("auto", "on", "off")


@dataclass
class MonitorConfig:
    """Options of the whole energy monitor; it composes the blocks' own configs.

    Args:
        window: T (s) of the residual (16) and threshold, a multiple of
            ``window_sample_period`` spanning at least 2 of them.
        window_sample_period: sampling period (s) of the window delay lines.
        floor: th_0 (J) added to the threshold for integration and sensor error.
        mass_error_bound: ε ≥ 0 such that the true inertias (masses and rotational
            inertias) lie within the model's × [1 − ε, 1 + ε]; the threshold covers it
            (eqs. 18–19 via :func:`~drake_fdi.threshold.relative_uncertainty_bounds`).
            0: the model is exact.
        friction_error_bound: the same for the friction coefficients.
        speed_gains: k_i ≥ 0 per generalized velocity (J per rad or m of motion): the
            band grows by Σ k_i ∫|q̇_i| over the window (empty: 0) — a band that follows
            the motion, for the model errors and noise that grow with it
            (:func:`~drake_fdi.calibration.calibrate_threshold` with ``grow_with_speed``
            fits them; its ``speed_gain``).
        detector: the :class:`~drake_fdi.detection.DetectorConfig`.
        isolate: add the :class:`~drake_fdi.isolation.FaultIsolator` with the default
            patterns (f1, f2 per actuator).
        isolator: the :class:`~drake_fdi.isolation.IsolatorConfig`.
        allow_discrete_plant: accept a discrete plant (see
            :class:`~drake_fdi.energy.EnergyResidual`).
        observe: add the generalized-momentum observer beside the energy residual
            (:class:`~drake_fdi.observer.MomentumObserver` and its
            :class:`~drake_fdi.observer.ObserverDiagnoser`), on the same signals.
        observer: the :class:`~drake_fdi.observer.ObserverConfig`.
        implementation: ``"sampled"`` (default): the whole monitor runs on samples of
            ``state`` and ``commanded_actuation`` taken every ``sample_period``, in batches
            every ``batch_period`` (:class:`~drake_fdi.sampled.SampledMonitor`, the
            computation of logs and of the live monitor); ``"continuous"``: the chain of
            continuous-time blocks (EnergyResidual, EnergyThreshold, FaultDetector,
            FaultIsolator; the observer samples at its own period), with the detector's
            ``localization``.
        sample_period: h (s) of the sampled monitor's samples (the sensors' period when
            the robot has sensing; 1/1024 s by default).
        batch_period: how often the sampled monitor runs (s), a multiple of
            ``sample_period``: its decisions lag the samples by up to this much (the
            detection instant itself is located between the decision instants).
        model_error_sigmas: z ≥ 0: with a model that carries an uncertainty (an
            identified one, :class:`~drake_fdi.uncertainty.ModelUncertainty`), the
            sampled monitor's band grows by z·max(0, s − ``model_error_covered``), s the
            model's predicted error in r_E on the current window — wide where the robot
            moves where its model was not identified; 0: off.
        model_error_covered: s₀ ≥ 0 (J): the predicted model error the floor already
            covers (commissioning sets it to the largest s on its calibration runs);
            with it, :attr:`~drake_fdi.diagnosis.Diagnosis.extrapolation` reports a run's
            largest s/s₀.
        model_band: when the model-error band applies (with a model that carries an
            uncertainty and z > 0): ``"auto"`` (default) when ``model_error_covered``
            > 0, i.e. a calibration or commissioning says what the floor covers — a
            constant floor alone stays constant; ``"on"`` always (s₀ =
            ``model_error_covered``, 0 included: the whole predicted error on top of
            the floor); ``"off"`` never.
        supplied_energy: the sampled monitor's ∫q̇ᵀ(Bu − τ_F − Dq̇) in a simulation:
            ``"continuous"`` (default: a continuous state integrated by the simulator,
            exact to its accuracy, at one C++ evaluation per derivative evaluation) or
            ``"samples"`` (the trapezoid of the samples, as logs and a live robot give
            it: no cost in derivative evaluations, ~1e-4 J of quadrature error on the
            paper's run at 1/1024 s).
    """

    window: float = 1.0
    window_sample_period: float = DEFAULT_WINDOW_SAMPLE_PERIOD
    floor: float = 0.02
    mass_error_bound: float = 0.0
    friction_error_bound: float = 0.0
    speed_gains: list[float] = field(default_factory=list)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    isolate: bool = True
    isolator: IsolatorConfig = field(default_factory=IsolatorConfig)
    allow_discrete_plant: bool = False
    observe: bool = False
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    implementation: str = "sampled"
    sample_period: float = DEFAULT_MONITOR_SAMPLE_PERIOD
    batch_period: float = DEFAULT_BATCH_PERIOD
    supplied_energy: str = "continuous"
    model_error_sigmas: float = 3.0
    model_error_covered: float = 0.0
    model_band: str = "auto"

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        check_choice("implementation", self.implementation, IMPLEMENTATIONS)
        check_choice("supplied_energy", self.supplied_energy, ("samples", "continuous"))
        check_choice("model_band", self.model_band, MODEL_BANDS)
        self.sample_period = check_range(
            "sample_period",
            self.sample_period,
            1e-5,
            1.0,
            low_open=False,
            why="at most 1 s; at least 1e-5 s (100 kHz)",
        )
        self.batch_period = check_range("batch_period", self.batch_period, 0.0, 10.0)
        check_window_samples(self.window, self.window_sample_period)
        self.model_error_sigmas = check_range(
            "model_error_sigmas", self.model_error_sigmas, 0.0, 100.0, low_open=False
        )
        for name in ("floor", "mass_error_bound", "friction_error_bound", "model_error_covered"):
            setattr(self, name, check_finite_nonnegative(name, getattr(self, name)))
        if not isinstance(self.speed_gains, (list, tuple)):
            raise ValueError(f"speed_gains must be a list of gains >= 0, got {self.speed_gains!r}")
        self.speed_gains = [
            check_finite_nonnegative(f"speed_gains[{i}]", k) for i, k in enumerate(self.speed_gains)
        ]
        self.detector = configured(DetectorConfig, self.detector, {}, who="MonitorConfig.detector")
        self.isolator = configured(IsolatorConfig, self.isolator, {}, who="MonitorConfig.isolator")
        self.observer = configured(ObserverConfig, self.observer, {}, who="MonitorConfig.observer")
