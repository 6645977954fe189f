r"""The sampled monitor: one computation on batches of samples (t_k, q_k, q̇_k, u_k).

A robot gives its monitor samples at its control rate; a simulation's monitor gets the
same samples from Drake's C++ parts (:mod:`drake_fdi.sampled`), a log holds them
(:func:`~drake_fdi.offline.analyze_log`), a live robot streams them
(:mod:`drake_fdi.live`). :class:`MonitorKernel` is the computation all three share, on
whole batches with numpy:

- **per sample** (vectorized): validity, the supplied power q̇ᵀ(Bu − τ_F − Dq̇), the
  threshold's integrand and the unit pattern powers (eqs. 20–21), integrated by the
  trapezoidal rule between consecutive valid samples (or, in a simulation, the supplied
  energy's continuous integral collected with the samples);
- **per instant** (the multiples of ``detector.sample_period``, ``isolator.sample_period``
  and ``window_sample_period``; 1/128 s and 1/64 s by default): E(q, q̇) of the model, the
  fault energy W (15) and residual r_E = W(t) − W(t − T) (16), the threshold (18)–(19),
  the margin |r_E| − th (17) and the isolator's increments (23)–(25);
- **per observer instant** (the multiples of ``observer.sample_period``): the momentum
  p and ∂L/∂q (:mod:`drake_fdi._lagrangian`), the momentum observer's residual (M1–M3 of
  :mod:`drake_fdi.momentum`) and its decision.

Values at an instant between two samples are interpolated linearly (W, the integrals,
the state); an instant on a sample takes its values. The decisions are those of the
continuous blocks with sampled localization: the crossing |r_E| = th is located between
decision instants by :func:`~drake_fdi.detection.crossing_time`; W(t − T) is interpolated
between the window's instants (as :mod:`drake_fdi._window`); the isolator compares the
increments of W and of the pattern energies over its instants from t_F (the values at
t_F interpolated between the instants around it) by
:func:`~drake_fdi._statistics.isolate_from_sums`; the observer's diagnosis is
:class:`~drake_fdi.observer.ObserverDiagnoser`'s.

Invalid measurements (NaN, inf or |value| ≥ 1e9 in a sample) are skipped: nothing is
integrated over an interval that touches one, and monitoring restarts at the next valid
sample — W continues from its last good value, the window refills from there, the
isolator skips the gap, the observer restarts — as the continuous blocks do. The
kernel's whole state is one flat float vector (:attr:`MonitorKernel.state_size`), so a
Drake block keeps it in its discrete state, and a log or a stream in an array; a batch
may hold any number of samples, and the result does not depend on how a stream is cut
into batches (to round-off).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from drake_fdi._numeric import VALID_LIMIT_SQUARED
from drake_fdi._plant import check_plant_nq_equals_nv
from drake_fdi._statistics import isolate_from_sums, num_sums, running_mean, unpack
from drake_fdi._validation import check_finite_nonnegative, check_finite_positive, configured
from drake_fdi.config import MonitorConfig
from drake_fdi.detection import crossing_time
from drake_fdi.diagnosis import Diagnosis, Status
from drake_fdi.friction import DEFAULT_VELOCITY_TOLERANCE
from drake_fdi.model import PlantBalance
from drake_fdi.momentum import _ADAMS_MOULTON, filter_coefficients
from drake_fdi.patterns import FaultPatterns

__all__ = ["Batch", "KernelRun", "MonitorKernel", "ThresholdModel"]

#: Up to this many states per call, E comes from plant calls (~5 µs each on the arm);
#: beyond, from the batched regressor (~150 µs per call on the arm, nearly whatever the
#: number of rows up to a few hundred; measured with drake_fdi 0.3.0).
PLANT_CALLS_UP_TO = 24


class ThresholdModel:
    """The threshold of eqs. (18)–(19) as the kernel evaluates it on samples:

        th(t) = floor + ½(κ(t) + κ(t − T)) + B(t) − B(t − T),   B = ∫ b(q, q̇) dξ,

    κ = Δσ(q)|q̇|² (the kinetic-energy bound) and b = |q̇|ᵀ(ΔG(q) + Δτ_F(q̇)) (gravity and
    friction bounds), plus k·|q̇| with per-joint gains k (a band calibrated on nominal
    data, :class:`~drake_fdi.calibration.ThresholdCalibration`).

    Args:
        floor: th_0 ≥ 0 (J).
        mass_error: ε ≥ 0 with the true inertias within the model's × [1 − ε, 1 + ε]:
            Δσ = ε λ_max(M̂(q)), ΔG = ε |Ĝ(q)|
            (:func:`~drake_fdi.threshold.relative_uncertainty_bounds`).
        friction_error: ε_F ≥ 0 with Δτ_F = ε_F |τ̂_F(q̇)|.
        speed_gain: per-joint gains k ≥ 0 (J per rad or m of motion), or empty.
    """

    def __init__(self, *, floor=0.0, mass_error=0.0, friction_error=0.0, speed_gain=()):
        self.floor = check_finite_nonnegative("floor", floor)
        self.mass_error = check_finite_nonnegative("mass_error", mass_error)
        self.friction_error = check_finite_nonnegative("friction_error", friction_error)
        gain = np.asarray(speed_gain, dtype=float).ravel()
        if not np.all(np.isfinite(gain)) or np.any(gain < 0):
            raise ValueError(f"speed_gain must be finite and >= 0, got {speed_gain!r}")
        self.speed_gain = gain if gain.any() else np.zeros(0)
        self.kinetic = self.mass_error > 0
        self.integral = self.mass_error > 0 or self.friction_error > 0 or bool(gain.any())

    def integrand(self, kernel, x, friction_torque) -> np.ndarray:
        """b at valid states x (N, nx), with τ̂_F(q̇) evaluated.

        Args:
            kernel: the :class:`MonitorKernel` (its ``nq``, ``nv`` and model: Ĝ(q) from
                its Lagrangian with a mass error).
            x: valid states [q; q̇] (N, nx).
            friction_torque: the model's τ̂_F(q̇) at them (N, nv); only its magnitude
                counts.
        """
        speed = np.abs(x[:, kernel.nq :])
        b = np.zeros(len(x))
        if self.mass_error > 0:
            gravity = np.abs(kernel.lagrangian.gravity(x[:, : kernel.nq]))
            b += self.mass_error * np.einsum("ij,ij->i", speed, gravity)
        if self.friction_error > 0:
            b += self.friction_error * np.einsum("ij,ij->i", speed, np.abs(friction_torque))
        if self.speed_gain.size:
            b += speed @ np.broadcast_to(self.speed_gain, (kernel.nv,))
        return b

    def kinetic_bound(self, kernel, x) -> np.ndarray:
        """κ = Δσ(q)|q̇|² at states x (N, nx) (zeros without a mass error).

        Args:
            kernel: the :class:`MonitorKernel` (its ``nq`` and model: λ_max(M̂(q)) from
                its Lagrangian).
            x: valid states [q; q̇] (N, nx).
        """
        if not self.kinetic or not len(x):
            return np.zeros(len(x))
        largest = np.linalg.eigvalsh(kernel.lagrangian.mass_matrix(x[:, : kernel.nq]))[:, -1]
        v = x[:, kernel.nq :]
        return self.mass_error * largest * np.einsum("ij,ij->i", v, v)


class _Layout:
    """Named slices of one flat state vector; views are cached per buffer."""

    def __init__(self, fields):
        self.slices, at = {}, 0
        for name, size in fields:
            self.slices[name] = slice(at, at + size)
            at += size
        self.size = at
        self._key, self._view = None, None

    def view(self, buffer) -> SimpleNamespace:
        key = (buffer.__array_interface__["data"][0], buffer.shape)
        if key != self._key or self._view is None:
            self._view = SimpleNamespace(**{n: buffer[s] for n, s in self.slices.items()})
            self._key = key
        return self._view


class KernelRun(SimpleNamespace):
    """A whole log through the kernel (:meth:`MonitorKernel.run`).

    Attributes:
        time: the sample times (N,).
        fault_energy, residual, threshold, valid: W, r_E, th and validity at every sample.
        observer_time, observer_residual, observer_threshold: with the observer, its
            instants (K,), r at them (K, nv) (NaN where it paused on invalid data) and
            the band th_i(t) its detection compared |r_i| with.
        decision_time: the end of each batch (B,); ``decisions``: the monitor's outputs
            after each batch (B, k), in ``sizes``'s order.
        sizes: {signal name: size} of the outputs (:meth:`MonitorKernel.output_sizes`).
        initial: the outputs before the first batch.
        state: the kernel's state at the end.
    """

    def signals(self, time=None) -> dict:
        """Every monitor signal on ``time`` (default the samples' times), as (len, k)
        arrays: W, r_E, th and valid interpolated from the samples; the observer's r held
        from its last instant (its output is sampled; NaN before the first); the
        decisions held at their values after each batch (what the monitor outputs).

        Args:
            time: the times (s) to give the signals at, any order (e.g. a result's log
                instants); before the first sample W, r_E and th are NaN and valid 0,
                after the last they keep its values. None: the samples' times.
        """
        time = self.time if time is None else np.asarray(time, dtype=float)
        out = {
            "fault_energy": np.interp(time, self.time, self.fault_energy, left=np.nan),
            "residual": np.interp(time, self.time, self.residual, left=np.nan),
            "threshold": np.interp(time, self.time, self.threshold, left=np.nan),
            "valid": np.interp(time, self.time, self.valid.astype(float), left=0.0),
        }
        out = {name: values[:, None] for name, values in out.items()}
        observer_time = getattr(self, "observer_time", None)
        if observer_time is not None:
            at = np.searchsorted(observer_time, time + 1e-12, side="right") - 1
            for name in ("observer_residual", "observer_threshold"):
                values = getattr(self, name, None)
                if values is None:
                    continue
                values = values[np.maximum(at, 0)].reshape(len(time), -1).copy()
                values[at < 0] = np.nan
                out[name] = values
        index = np.searchsorted(self.decision_time, time + 1e-12, side="right") - 1
        at = 0
        for name, size in self.sizes.items():
            if name not in out:
                values = self.decisions[np.maximum(index, 0), at : at + size].copy()
                values[index < 0] = self.initial[at : at + size]
                out[name] = values
            at += size
        return out


class Batch(SimpleNamespace):
    """What one :meth:`MonitorKernel.update` computed: at its decision ``instants``, the
    ``fault_energy`` W, ``residual`` r_E, ``threshold`` th and ``valid``; with
    ``detail=True`` the same at every sample (``sample_fault_energy``, ...)."""


class MonitorKernel:
    """The sampled monitor's computation (see the module docstring).

    Args:
        plant: the monitored finalized MultibodyPlant (nq = nv, with actuators).
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        config: a :class:`~drake_fdi.monitor.MonitorConfig` (window, floor, model-error
            bounds, the detector's, isolator's and observer's periods and rules).
        threshold: a :class:`ThresholdModel` instead of ``config``'s floor and bounds.
        plant_context: a context of ``plant`` with the model's inertial parameters
            (with a friction model; default the plant's own).
        patterns: the :class:`~drake_fdi.patterns.FaultPatterns` (default: f1 and f2 per
            actuator, with the friction's ε).
        sample_period: h (s) when the samples come at the multiples of h (a simulation's
            holds): instants on samples are then found by index arithmetic (faster, the
            same values); None: any sample times.
    """

    def __init__(
        self,
        plant,
        model,
        *,
        config=None,
        threshold: ThresholdModel | None = None,
        plant_context=None,
        patterns: FaultPatterns | None = None,
        sample_period: float | None = None,
    ):
        from drake_fdi._lagrangian import Lagrangian

        check_plant_nq_equals_nv(plant)
        config = configured(MonitorConfig, config, {}, who="MonitorKernel")
        self.config = config
        self.balance = b = PlantBalance(plant, model, plant_context, who="MonitorKernel")
        self.plant, self.nq, self.nv, self.nu = plant, b.nq, b.nv, b.nu
        self.nx = b.nq + b.nv
        self.lagrangian = Lagrangian(plant, b.context)
        if threshold is not None and not isinstance(threshold, ThresholdModel):
            raise ValueError(f"threshold must be a ThresholdModel, got {type(threshold).__name__}")
        if config.speed_gains and len(config.speed_gains) not in (1, b.nv):
            raise ValueError(
                f"speed_gains must have 1 or {b.nv} entries (one per generalized velocity), "
                f"got {len(config.speed_gains)}"
            )
        self.threshold = threshold or ThresholdModel(
            floor=config.floor,
            mass_error=config.mass_error_bound,
            friction_error=config.friction_error_bound,
            speed_gain=config.speed_gains,
        )
        self.band = _ModelBand.of(self, model, config)
        self._nf = self.band.nf if self.band else 0
        self._ny = self.band.ny if self.band else 0
        if patterns is None:
            eps = getattr(b.friction, "velocity_tolerance", DEFAULT_VELOCITY_TOLERANCE)
            patterns = FaultPatterns(plant, velocity_tolerance=eps)
        if not isinstance(patterns, FaultPatterns) or not patterns.matches_plant(plant):
            raise ValueError("patterns must be a FaultPatterns of plant")
        self.patterns = patterns
        self.labels = tuple(patterns.labels)
        self.isolate = bool(config.isolate)
        self.m = m = len(patterns) if config.isolate else 0
        self.window = config.window
        self.window_period = config.window_sample_period
        self.detector_period = config.detector.sample_period
        self.isolator_period = config.isolator.sample_period
        iso = config.isolator
        self._horizon = iso.horizon
        self._rule = dict(iso.rule(), upper=patterns.upper_bounds)
        self._bounds = tuple(map(float, patterns.upper_bounds))
        self._noise_floor = iso.noise_floor
        self._increments = iso.comparison == "increments"
        self._noise_decay = (
            math.exp(-iso.sample_period / iso.noise_window)
            if iso.noise_window > 0 and self._increments
            else None
        )
        self.observe = bool(config.observe)
        self.sample_period = (
            None if sample_period is None else check_finite_positive("sample_period", sample_period)
        )
        self._plan_instants()
        self._x_limit = math.sqrt(VALID_LIMIT_SQUARED / self.nx)
        self._u_limit = math.sqrt(VALID_LIMIT_SQUARED / max(self.nu, 1))
        self._ring_size = round(config.window / config.window_sample_period) + 3
        # ring rows: [t, W, κ, B] (+ the band's [F, Y] with a model uncertainty)
        self._ring_width = 4 + self._nf + self._ny
        per_decision = (
            round(self.detector_period / self.sample_period) if self.sample_period else 32
        )
        self._recent_size = max(per_decision, 1) + 2
        nx, nu = self.nx, self.nu
        fields = [
            ("clock", 3),  # t of the last sample (-inf before any), samples fed, last valid
            ("x", nx),  # the last sample
            ("u", nu),
            # [∫p, B, e (m), F (the band's friction integrals)] at the last sample
            ("cumulative", 2 + m + self._nf),
            ("rates", 2 + m + self._nf),  # [p, b, π (m), their integrands]
            # [live, t_restart, E_ref, I_ref, W_ref, W at the last good sample,
            #  interruptions, invalid time]
            ("residual", 8),
            ("ring", self._ring_width * self._ring_size),  # rows at the window instants
            ("ring_count", 1),
            ("detector", 6),  # [detected, t_F, t_a, g_a, t_b, g_b]
            ("outputs", 5),  # [t, W, r_E, th, valid] at the last decision instant
            # the model band: the largest predicted model error s, and up to the detection
            ("band", 2),
            # the last samples [t, valid, x, ∫p, B], oldest first (to locate a crossing
            # between samples); [count]
            ("recent", self._recent_size * (4 + nx)),
            ("recent_count", 1),
        ]
        if m:
            fields += [
                ("iso_phase", 1),  # -1 waiting, 0 isolating, 1 done
                ("iso_prev", 2 + m),  # [t, W, e (m)] at the previous isolator instant
                ("iso_gap", 1),  # 1: invalid data since iso_prev
                ("iso_base", 1 + m),  # [W, e] at t_F (the cumulative comparison)
                ("iso_sums", num_sums(m)),
                ("iso_noise", 2),
                ("iso_out", 4 * m + 2),  # σ, isolated, magnitude, best_fit, status, R²
                ("iso_seen", 1),
            ]
        if self.observe:
            fields += self._observer_fields()
        self.layout = _Layout(fields)
        self.state_size = self.layout.size

    # -- state ------------------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        """The state before any sample (a new float vector)."""
        state = np.zeros(self.state_size)
        s = self.layout.view(state)
        s.clock[:] = (-math.inf, 0.0, 0.0)
        s.residual[1] = math.nan
        s.detector[1:] = math.nan
        # before the first decision: no fault energy seen (W = r_E = 0), not yet live
        s.outputs[:] = (math.nan, 0.0, 0.0, self.threshold.floor, 0.0)
        if self.m:
            s.iso_phase[0] = -1.0
            s.iso_prev[:] = math.nan
        if self.observe:
            self._observer_initial_state(s)
        return state

    def run(self, t, x, u, *, supplied_energy=None, batch_period=None) -> KernelRun:
        """A whole log through the kernel from its initial state, in batches of
        ``batch_period`` (default the config's) — the decisions a monitor with that
        batch period would have held — with W, r_E and th at every sample.

        Args:
            t, x, u: the log: times (N,), increasing; states (N, nx); commanded
                actuations (N, nu), as arrays (invalid rows are skipped, as by
                :meth:`update`).
            supplied_energy: as for :meth:`update`, at the samples (N,); None: the
                trapezoid of the samples.
            batch_period: the batches' period (s), finite and > 0: a batch ends at each
                multiple of it; None: ``config.batch_period``.
        """
        t = np.asarray(t, dtype=float).ravel()
        period = self.config.batch_period if batch_period is None else batch_period
        period = check_finite_positive("batch_period", period)
        state = self.initial_state()
        first = math.floor(t[0] / period + 1e-9) + 1 if len(t) else 0
        last = math.floor(t[-1] / period + 1e-9) if len(t) else -1
        cuts = np.searchsorted(t, period * np.arange(first, last + 1) + 1e-12, side="right")
        cuts = np.unique(np.concatenate([cuts, [len(t)]]))
        parts = {"fault_energy": [], "residual": [], "threshold": [], "valid": []}
        observer = {"observer_time": [], "observer_residual": [], "observer_threshold": []}
        decision_time, decisions, start = [], [], 0
        for stop in cuts.tolist():
            if stop <= start:
                continue
            piece = slice(start, stop)
            batch = self.update(
                state,
                t[piece],
                x[piece],
                u[piece],
                supplied_energy=None if supplied_energy is None else supplied_energy[piece],
                detail=True,
            )
            parts["fault_energy"].append(batch.sample_fault_energy)
            parts["residual"].append(batch.sample_residual)
            parts["threshold"].append(batch.sample_threshold)
            parts["valid"].append(batch.sample_valid)
            if hasattr(batch, "observer_times"):
                observer["observer_time"].append(batch.observer_times)
                observer["observer_residual"].append(batch.observer_residual)
                observer["observer_threshold"].append(batch.observer_threshold)
            decision_time.append(t[stop - 1])
            decisions.append(self.outputs(state))
            start = stop
        empty = np.empty(0)
        if self.observe:
            parts.update(observer)
        return KernelRun(
            time=t,
            **{k: np.concatenate(v) if v else empty for k, v in parts.items()},
            decision_time=np.array(decision_time),
            decisions=np.array(decisions).reshape(len(decisions), -1),
            sizes=self.output_sizes(),
            initial=self.outputs(self.initial_state()),
            state=state,
        )

    def last_time(self, state) -> float:
        """The time of the last sample fed (-inf before any).

        Args:
            state: the kernel's state vector (:meth:`initial_state` fed by
                :meth:`update`, :attr:`KernelRun.state`, or a Drake block's discrete
                state); it is not changed.
        """
        return float(self.layout.view(state).clock[0])

    # -- the batch --------------------------------------------------------------------
    def update(
        self, state, t, x, u, *, supplied_energy=None, detail: bool = False, report_times=None
    ) -> Batch:
        """Feeds samples ``t`` (N,), ``x`` (N, nx), ``u`` (N, nu) — times after the last
        sample fed, increasing — into ``state`` (updated in place).

        Args:
            state: the kernel's state vector (:meth:`initial_state`, or a Drake block's
                discrete state).
            t, x, u: the samples (invalid rows are allowed: they are skipped).
            supplied_energy: the continuous ∫q̇ᵀ(Bu − τ_F − Dq̇) at the samples (a
                simulation that integrates it) instead of the trapezoid of the samples.
            detail: also compute W, r_E and th at every sample (for logs and figures).
            report_times: also compute them at these times (within this batch's span:
                after the last sample fed before it, up to its last sample), e.g. a
                result's log instants (``report_*`` in the Batch).

        Returns:
            the :class:`Batch`.
        """
        s = self.layout.view(state)
        t = np.asarray(t, dtype=float).ravel()
        out = Batch(instants=np.empty(0))
        if not len(t):
            return out
        x = np.asarray(x, dtype=float).reshape(len(t), self.nx)
        u = np.asarray(u, dtype=float).reshape(len(t), self.nu)
        if not t[0] > s.clock[0] or (len(t) > 1 and not np.all(np.diff(t) > 0)):
            raise ValueError(
                f"t must increase and continue after the last sample fed ({s.clock[0]!r} s), "
                f"got {t[0]!r}..{t[-1]!r}"
            )
        pieces = self._pieces(x, u, supplied_energy)
        if pieces is not None:  # valid and invalid samples: each stretch in turn
            return self._update_pieces(
                state, pieces, t, x, u, supplied_energy, detail, report_times
            )
        smp = self._samples(s, t, x, u, supplied_energy)
        self._residual(s, smp, out, detail, report_times)
        if self.m:
            self._isolate(s, smp)
        if self.observe:
            observed = self._observe(s, smp)
            if detail or report_times is not None:  # r and its band at each instant
                out.observer_times, out.observer_residual, out.observer_threshold = observed
        self._keep_recent(s, smp)
        s.clock[0], s.clock[2] = t[-1], float(smp.valid[-1])
        s.clock[1] += len(t)
        s.x[:], s.u[:] = smp.x[-1], smp.u[-1]
        s.cumulative[:] = smp.cumulative[-1]
        s.rates[:] = smp.rates[-1]
        return out

    def _pieces(self, x, u, supplied):
        """None when the samples are all valid or all invalid, else the [start, stop)
        ranges of their stretches: a restart after invalid data then acts only on what
        follows it, whatever the batch (the result does not depend on the batching)."""
        if (
            abs(x).max() < self._x_limit
            and abs(u).max() < self._u_limit
            and (supplied is None or abs(np.asarray(supplied)).max() < VALID_LIMIT_SQUARED)
        ):
            return None
        with np.errstate(invalid="ignore", over="ignore"):
            valid = (np.einsum("ij,ij->i", x, x) < VALID_LIMIT_SQUARED) & (
                np.einsum("ij,ij->i", u, u) < VALID_LIMIT_SQUARED
            )
            if supplied is not None:
                valid &= np.abs(np.asarray(supplied, dtype=float).ravel()) < VALID_LIMIT_SQUARED
        edges = np.flatnonzero(valid[1:] != valid[:-1]) + 1
        if not len(edges):
            return None
        bounds = [0, *edges.tolist(), len(valid)]
        return list(zip(bounds[:-1], bounds[1:], strict=True))

    def _update_pieces(self, state, pieces, t, x, u, supplied, detail, report_times):
        """:meth:`update` on each stretch of ``pieces``; the Batch of them all."""
        parts = []
        report = None if report_times is None else np.asarray(report_times, dtype=float)
        for a, b in pieces:
            times = None
            if report is not None:
                lo = -np.inf if a == 0 else t[a - 1]
                times = report[(report > lo) & (report <= t[b - 1])]
                if a == 0:
                    times = report[report <= t[b - 1]]
            parts.append(
                self.update(
                    state,
                    t[a:b],
                    x[a:b],
                    u[a:b],
                    supplied_energy=None if supplied is None else supplied[a:b],
                    detail=detail,
                    report_times=times,
                )
            )
        out = Batch(instants=np.concatenate([p.instants for p in parts]))
        for name in ("residual", "threshold", "fault_energy", "valid"):
            values = [getattr(p, name) for p in parts if hasattr(p, name)]
            if values:
                setattr(out, name, np.concatenate(values))
        for name in ("observer_times", "observer_residual", "observer_threshold"):
            values = [getattr(p, name) for p in parts if hasattr(p, name)]
            if values:
                setattr(out, name, np.concatenate(values))
        for prefix in ("sample_", "report_"):
            for name in ("fault_energy", "residual", "threshold", "valid", "times"):
                values = [getattr(p, prefix + name) for p in parts if hasattr(p, prefix + name)]
                if values:
                    setattr(out, prefix + name, np.concatenate(values))
        return out

    def _keep_recent(self, s, smp):
        """The last samples, for :meth:`_locate` (a crossing in the next batch may lie
        between samples of this one)."""
        size, nx = self._recent_size, self.nx
        take = min(size, len(smp.t) - 1)
        new = np.empty((take, 4 + nx))
        new[:, 0] = smp.t[-take:]
        new[:, 1] = smp.valid[-take:]
        new[:, 2 : 2 + nx] = smp.x[-take:]
        new[:, 2 + nx] = smp.cumulative[-take:, 0]
        new[:, 3 + nx] = smp.cumulative[-take:, 1]
        recent = s.recent.reshape(size, 4 + nx)
        count = int(s.recent_count[0])
        rows = np.vstack([recent[size - count :], new])[-size:] if count else new
        recent[size - len(rows) :] = rows
        s.recent_count[0] = len(rows)

    def _samples(self, s, t, x, u, supplied):
        """The batch, with the previous batch's last sample in front (row 0): validity,
        integrands and their cumulative integrals."""
        n, m, b = len(t), self.m, self.balance
        if supplied is not None:
            supplied = np.asarray(supplied, dtype=float).ravel()
        # Every row valid when every entry is below VALID_LIMIT / √width (a NaN fails).
        if (
            abs(x).max() < self._x_limit
            and abs(u).max() < self._u_limit
            and (supplied is None or abs(supplied).max() < VALID_LIMIT_SQUARED)
        ):
            valid = np.ones(n, dtype=bool)
        else:
            with np.errstate(invalid="ignore", over="ignore"):
                valid = (np.einsum("ij,ij->i", x, x) < VALID_LIMIT_SQUARED) & (
                    np.einsum("ij,ij->i", u, u) < VALID_LIMIT_SQUARED
                )
                if supplied is not None:
                    valid &= np.abs(supplied) < VALID_LIMIT_SQUARED
        all_valid = bool(valid.all())
        if not all_valid:
            x = np.where(valid[:, None], x, 0.0)
            u = np.where(valid[:, None], u, 0.0)
        v = x[:, self.nq :]
        friction = b.friction.torque(v)
        if not b.joint_mask.all():
            friction = np.where(b.joint_mask, friction, 0.0)
        torque = u @ b.actuation_matrix.T - friction - b.damping * v
        rates = np.empty((n + 1, 2 + m + self._nf))
        rates[0] = s.rates
        rates[1:, 0] = np.einsum("ij,ij->i", v, torque)
        rates[1:, 1] = self.threshold.integrand(self, x, friction) if self.threshold.integral else 0
        if m:
            rates[1:, 2 : 2 + m] = self.patterns.powers(x, u)
        if self._nf:
            rates[1:, 2 + m :] = self.band.uncertainty.integrands(v)
        tt = np.empty(n + 1)
        tt[0], tt[1:] = s.clock[0], t
        started = s.clock[1] > 0
        ok = np.empty(n + 1, dtype=bool)
        ok[0], ok[1:] = started and s.clock[2] > 0.5, valid
        steps = 0.5 * (rates[1:] + rates[:-1]) * np.diff(tt)[:, None] if started else None
        cumulative = np.empty((n + 1, 2 + m + self._nf))
        cumulative[0] = s.cumulative
        if started:
            if not (all_valid and ok[0]):
                steps[~(ok[1:] & ok[:-1])] = 0.0
            cumulative[1:] = s.cumulative + np.cumsum(steps, axis=0)
        else:  # the first sample: integrals start at 0
            steps = 0.5 * (rates[2:] + rates[1:-1]) * np.diff(t)[:, None]
            steps[~(ok[2:] & ok[1:-1])] = 0.0
            cumulative[1] = 0.0
            cumulative[2:] = np.cumsum(steps, axis=0)
        if supplied is not None:
            cumulative[1:, 0] = np.where(valid, supplied, 0.0)
        xx = np.empty((n + 1, self.nx))
        uu = np.empty((n + 1, self.nu))
        xx[0], xx[1:], uu[0], uu[1:] = s.x, x, s.u, u
        return SimpleNamespace(
            t=tt,
            x=xx,
            u=uu,
            valid=ok,
            all_valid=all_valid and bool(ok[0]),
            rates=rates,
            cumulative=cumulative,
            torque=torque,
            started=started,
            energy=_Energy(self, xx),
        )

    # -- residual, window, threshold, detection ----------------------------------------
    def _residual(self, s, smp, out, detail, report_times=None):
        """W and its references per stretch of valid samples, the window's rows, r_E and
        th at the decision instants, the detection."""
        res, cum = s.residual, smp.cumulative
        if smp.all_valid and res[0] > 0.5:  # the usual batch: one live stretch
            refs = np.array([res[4], res[2], res[3]])
            segment = None
        else:
            refs, segment = self._stretches(s, smp)
        smp.segment = segment

        def fault_energy(k):
            """W at sample indices ``k`` (NaN where not live)."""
            r = refs if segment is None else refs[k].T
            return r[0] + smp.energy.at(k) - r[1] - (cum[k, 0] - r[2])

        smp.fault_energy = fault_energy
        times, kinds = self._instants(smp.t)
        values = self._at(smp, times)  # [W, κ, B, e...] at the instants
        smp.instants, smp.kinds, smp.values = times, kinds, values
        ring = s.ring.reshape(self._ring_size, self._ring_width)
        count = int(s.ring_count[0])
        history = ring[self._ring_size - count :]
        window = (kinds & 1).astype(bool) & np.isfinite(values[:, 0])
        m3 = 3 + self.m
        if window.any():
            rows = np.empty((int(window.sum()), self._ring_width))
            rows[:, 0], rows[:, 1:4] = times[window], values[window, :3]
            rows[:, 4:] = values[window, m3:]
            history = np.vstack([history, rows])
        decide = (kinds & 2).astype(bool)
        if decide.any():
            ts, vals = times[decide], values[decide]
            then = _delayed(history, ts - self.window, self.threshold)
            r = vals[:, 0] - then[0]
            th = self.threshold.floor + 0.5 * (vals[:, 1] + then[1]) + vals[:, 2] - then[2]
            searching, seen = s.detector[0] < 0.5, s.band[0] if self.band else 0.0
            band, deviation = (
                self.band.on_instants(s, history, ts, vals[:, m3:], track=True)
                if self.band
                else (0.0, None)
            )
            th = th + band
            crossed = self._detect(s, ts, np.abs(r) - th)
            if deviation is not None and searching and s.detector[0] > 0.5:
                # how far the model had extrapolated when the residual left its band
                j = min(int(np.searchsorted(ts, s.detector[1] - 1e-12)), len(ts) - 1)
                upto = deviation[: j + 1]
                upto = upto[np.isfinite(upto)]
                s.band[1] = max(seen, float(upto.max())) if len(upto) else seen
            if crossed is not None:
                # the model band between samples: its value at the decision after the
                # crossing (it changes little in one decision period)
                at = float(band[np.searchsorted(ts, crossed[2])]) if self.band else 0.0
                self._locate(s, smp, history, *crossed, band=at)
            s.outputs[:] = (ts[-1], vals[-1, 0], r[-1], th[-1], float(r[-1] == r[-1]))
            out.instants, out.residual, out.threshold, out.fault_energy = ts, r, th, vals[:, 0]
            out.valid = np.isfinite(r)
        if detail:
            ts, k = smp.t[1:], np.arange(1, len(smp.t))
            w = fault_energy(k)
            kappa = self.threshold.kinetic_bound(self, smp.x[1:])
            then = _delayed(history, ts - self.window, self.threshold)
            out.sample_fault_energy = w
            out.sample_residual = w - then[0]
            out.sample_threshold = (
                self.threshold.floor + 0.5 * (kappa + then[1]) + cum[1:, 1] - then[2]
            )
            if self.band:
                now = np.hstack([cum[1:, 2 + self.m :], self.band.rows(smp.x[1:])])
                out.sample_threshold = (
                    out.sample_threshold + self.band.on_instants(s, history, ts, now)[0]
                )
            out.sample_valid = np.isfinite(out.sample_residual)
        if report_times is not None:
            ts = np.asarray(report_times, dtype=float)
            vals = self._at(smp, ts)
            then = _delayed(history, ts - self.window, self.threshold)
            out.report_times = ts
            out.report_fault_energy = vals[:, 0]
            out.report_residual = vals[:, 0] - then[0]
            out.report_threshold = (
                self.threshold.floor + 0.5 * (vals[:, 1] + then[1]) + vals[:, 2] - then[2]
            )
            if self.band and len(ts):
                out.report_threshold = (
                    out.report_threshold + self.band.on_instants(s, history, ts, vals[:, m3:])[0]
                )
            out.report_valid = np.isfinite(out.report_residual)
        if len(history) != count or window.any():
            keep = history[-self._ring_size :]
            ring[self._ring_size - len(keep) :] = keep
            s.ring_count[0] = len(keep)

    def _stretches(self, s, smp):
        """The rare batch (a start, invalid samples, a restart): per sample the references
        (W_ref, E_ref, I_ref) of its live stretch (NaN where not live), and the segment
        index of each sample; updates the record of interruptions and restarts."""
        res, valid, cum = s.residual, smp.valid, smp.cumulative
        res[6] += np.count_nonzero(valid[:-1] & ~valid[1:])  # live stretches that ended
        if not smp.started and not valid[1]:
            res[6] += 1  # invalid from the start
        if smp.started:
            bad = ~(valid[1:] & valid[:-1])
            res[7] += float(np.sum(np.diff(smp.t)[bad]))
        segment = np.cumsum(np.concatenate([[0], (valid[1:] & ~valid[:-1]).astype(int)]))
        refs = np.full((len(valid), 3), math.nan)
        if res[0] > 0.5 and valid[0]:
            refs[segment == 0] = (res[4], res[2], res[3])
        for k in np.flatnonzero(valid[1:] & ~valid[:-1]) + 1:  # restarts
            # W at the last good sample before this restart: continue from there
            before = np.flatnonzero(valid[:k])
            if len(before) and np.isfinite(refs[before[-1]]).all():
                j = int(before[-1])
                r = refs[j]
                res[5] = r[0] + smp.energy.at(j) - r[1] - (cum[j, 0] - r[2])
            w0, e0, i0 = res[5], smp.energy.at(k), cum[k, 0]
            refs[segment == segment[k]] = (w0, e0, i0)
            res[1:5] = (smp.t[k], e0, i0, w0)
            self._restart_window(s, smp, k, w0)
            s.detector[2:] = math.nan
            if self.m:
                s.iso_gap[0] = 1.0  # no increment across the gap
            if self.observe:
                s.obs_flags[0] = 0.0  # the observer restarts at its next instant
        if valid[-1]:
            res[0] = 1.0
        else:
            last = np.flatnonzero(valid)
            if len(last) and np.isfinite(refs[last[-1]]).all():
                j = int(last[-1])
                r = refs[j]
                res[5] = r[0] + smp.energy.at(j) - r[1] - (cum[j, 0] - r[2])
            res[0] = 0.0
        return refs, segment

    def _restart_window(self, s, smp, k, w0):
        """The window (re)starts at sample k with W = w0: W(t − T) := w0 until it fills."""
        kappa = float(self.threshold.kinetic_bound(self, smp.x[k : k + 1])[0])
        s.ring[:] = 0.0
        row = s.ring[-self._ring_width :]
        row[:4] = (smp.t[k], w0, kappa, smp.cumulative[k, 1])
        if self.band:
            row[4 : 4 + self._nf] = smp.cumulative[k, 2 + self.m :]
            row[4 + self._nf :] = self.band.rows(smp.x[k : k + 1])[0]
        s.ring_count[0] = 1.0

    def _plan_instants(self):
        """The instants' periods: when each is a multiple of the shortest, the instants
        are that period's multiples, tagged by index arithmetic."""
        periods = [(self.window_period, 1), (self.detector_period, 2)]
        if self.m:
            periods.append((self.isolator_period, 4))
        self._periods = periods
        base = min(p for p, _ in periods)
        ratios = [p / base for p, _ in periods]
        if all(abs(r - round(r)) < 1e-9 * r for r in ratios):
            self._base = (
                base,
                [(round(r), bit) for r, (_, bit) in zip(ratios, periods, strict=True)],
            )
        else:
            self._base = None

    def _instants(self, t):
        """The instants in (t[0], t[-1]] and what each is for (bit 1: window, 2:
        decision, 4: isolation)."""
        if self._base is not None:
            base, ratios = self._base
            first, last = _instant_range(t, base)
            if last < first:
                return np.empty(0), np.zeros(0, dtype=int)
            j = np.arange(first, last + 1)
            kinds = np.zeros(len(j), dtype=int)
            for ratio, bit in ratios:
                kinds[j % ratio == 0] |= bit
            keep = kinds > 0
            return base * j[keep], kinds[keep]
        sets = [(_instants(t, p), bit) for p, bit in self._periods]
        times = np.unique(np.concatenate([ts for ts, _ in sets]))
        kinds = np.zeros(len(times), dtype=int)
        for ts, bit in sets:
            kinds[np.searchsorted(times, ts)] |= bit
        return times, kinds

    def _brackets(self, t, times):
        """:func:`_brackets`, by index arithmetic when the samples are the multiples of
        the kernel's sample period."""
        h = self.sample_period
        n = len(t) - 1
        if h is not None and n > 1:
            j0 = t[1] / h
            aligned = abs(j0 - round(j0)) < 1e-6 and abs((t[-1] - t[1]) / h - (n - 1)) < 1e-6
            if aligned:
                k = (times - t[1]) / h + 1.0
                index = np.rint(k).astype(int)
                if np.all(np.abs(k - index) < 1e-6) and index.min() >= 1:
                    return index, index, np.ones(len(times))
        return _brackets(t, times)

    def _at(self, smp, times):
        """[W, κ, B, e (m)] at instant ``times``, linear between the samples around each
        (NaN where one of them is invalid or a restart lies between them)."""
        width = 3 + self.m + self._nf + self._ny
        values = np.full((len(times), width), math.nan)
        if not len(times):
            return values
        a, b, wb = self._brackets(smp.t, times)
        if smp.segment is not None:
            ok = smp.valid[a] & smp.valid[b] & (smp.segment[a] == smp.segment[b])
            a, b, wb = a[ok], b[ok], wb[ok]
        else:
            ok = slice(None)
        if not len(a):
            return values
        between = wb < 1.0
        w_b = smp.fault_energy(b)
        w = w_b if not between.any() else w_b + (1.0 - wb) * (smp.fault_energy(a) - w_b)
        cum = smp.cumulative
        block = np.empty((len(a), width))
        block[:, 0] = w
        block[:, 2 : width - self._ny] = cum[a, 1:] + wb[:, None] * (cum[b, 1:] - cum[a, 1:])
        if self.threshold.kinetic or self._ny:
            x = smp.x[a] + wb[:, None] * (smp.x[b] - smp.x[a])
        block[:, 1] = self.threshold.kinetic_bound(self, x) if self.threshold.kinetic else 0.0
        if self._ny:
            block[:, width - self._ny :] = self.band.rows(x)
        values[ok] = block
        return values

    def _detect(self, s, times, margins):
        """Latches the first margin > 0, located by crossing_time over the last three
        valid decision instants (the sampled FaultDetector's rule); returns (t_a, g_a,
        t_b, g_b), the decision instants around the crossing, or None."""
        det = s.detector
        if det[0] > 0.5:
            return None
        finite = margins == margins
        if finite.all():  # no invalid decision: find the first crossing at once
            above = np.flatnonzero(margins > 0.0)
            k = int(above[0]) if len(above) else len(margins)
            ts = [ti for ti in (det[2], det[4]) if ti == ti] + times[: k + 1].tolist()
            gs = [gi for ti, gi in ((det[2], det[3]), (det[4], det[5])) if ti == ti]
            gs += margins[: k + 1].tolist()
            if k == len(margins):  # no crossing: keep the last two decisions
                if len(ts) >= 2:
                    det[2:] = (ts[-2], gs[-2], ts[-1], gs[-1])
                elif ts:
                    det[2:] = (math.nan, math.nan, ts[-1], gs[-1])
                return None
            ts, gs = ts[-3:], gs[-3:]
            det[0], det[1] = 1.0, crossing_time(ts, gs) if len(ts) > 1 else ts[-1]
            return (ts[-2], gs[-2], ts[-1], gs[-1]) if len(ts) > 1 else None
        for t_k, g in zip(times.tolist(), margins.tolist(), strict=True):
            if g != g:  # invalid: no decision, no interpolation across it
                det[2:] = math.nan
                continue
            if g > 0.0:
                ts = [ti for ti in (det[2], det[4]) if ti == ti] + [t_k]
                gs = [gi for ti, gi in ((det[2], det[3]), (det[4], det[5])) if ti == ti] + [g]
                det[0], det[1] = 1.0, crossing_time(ts, gs) if len(ts) > 1 else t_k
                return (ts[-2], gs[-2], t_k, g) if len(ts) > 1 else None
            det[2:] = (det[4], det[5], t_k, g)
        return None

    def _locate(self, s, smp, history, t_a, g_a, t_b, g_b, *, band=0.0):
        """The crossing between the samples (not only the decision instants) in
        [t_a, t_b]: the margin at every valid sample there (the recent samples kept in the
        state and this batch's), located by crossing_time over the last three points."""
        recent = s.recent.reshape(self._recent_size, -1)
        count = int(s.recent_count[0])
        rows = recent[self._recent_size - count :]
        nx = self.nx
        res = s.residual
        old = rows[(rows[:, 0] > t_a) & (rows[:, 0] < t_b) & (rows[:, 1] > 0.5)]
        k = np.flatnonzero((smp.t > t_a) & (smp.t < t_b) & smp.valid)
        k = k[k > 0]  # row 0 is in ``recent`` already
        if smp.segment is not None:
            k = k[smp.segment[k] == smp.segment[-1]]
        if not len(old) and not len(k):
            return
        times = np.concatenate([old[:, 0], smp.t[k]])
        x = np.vstack([old[:, 2 : 2 + nx], smp.x[k]])
        integral = np.concatenate([old[:, 2 + nx], smp.cumulative[k, 0]])
        bint = np.concatenate([old[:, 3 + nx], smp.cumulative[k, 1]])
        energy = _Energy(self, x).at(np.arange(len(x)))
        w = res[4] + energy - res[2] - (integral - res[3])
        then = _delayed(history, times - self.window, self.threshold)
        kappa = self.threshold.kinetic_bound(self, x)
        th = self.threshold.floor + 0.5 * (kappa + then[1]) + bint - then[2] + band
        order = np.argsort(times)
        ts = np.concatenate([[t_a], times[order], [t_b]])
        gs = np.concatenate([[g_a], (np.abs(w - then[0]) - th)[order], [g_b]])
        j = int(np.flatnonzero(gs > 0.0)[0])
        if j == 0:
            return
        s.detector[1] = crossing_time(ts[max(0, j - 2) : j + 1], gs[max(0, j - 2) : j + 1])

    # -- isolation ---------------------------------------------------------------------
    def _isolate(self, s, smp):
        """The isolator's instants: the noise before t_F, then the increments of W and the
        pattern energies over (t_F, t_F + T_F], and the rule (eqs. 23–25)."""
        phase = s.iso_phase
        if phase[0] > 0.5:
            return
        m = self.m
        pick = (smp.kinds & 4).astype(bool)
        if not pick.any():
            return
        times = smp.instants[pick]
        values = smp.values[pick][:, [0, *range(3, 3 + m)]]  # [W, e]
        t_f = float(s.detector[1])
        prev, gap = s.iso_prev, s.iso_gap
        before = len(times) if t_f != t_f else int(np.searchsorted(times, t_f, "left"))
        if before and np.isfinite(values[:before]).all():
            self._noise(s, values[:before, 0])  # the usual batch: all before t_F, valid
            prev[0], prev[1:], gap[0] = times[before - 1], values[before - 1], 0.0
            times, values = times[before:], values[before:]
        final = False
        for j, t_j in enumerate(times.tolist()):
            now = values[j]
            w = now[0]
            if not np.isfinite(now).all():
                gap[0] = 1.0
                continue
            if t_f != t_f or t_j < t_f:  # before the detection: the noise
                if self._noise_decay is not None and gap[0] < 0.5 and prev[0] == prev[0]:
                    lam, acc = self._noise_decay, s.iso_noise
                    acc[0] = lam * acc[0] + (1.0 - lam) * (w - prev[1]) ** 2
                    acc[1] = lam * acc[1] + (1.0 - lam)
                prev[0] = t_j
                prev[1:] = now
                gap[0] = 0.0
                continue
            if phase[0] < -0.5:  # the first instant at or after t_F: start from t_F
                at_f = now
                if gap[0] < 0.5 and prev[0] == prev[0] and prev[0] <= t_f < t_j:
                    at_f = prev[1:] + (t_f - prev[0]) / (t_j - prev[0]) * (now - prev[1:])
                phase[0], gap[0] = 0.0, 0.0
                s.iso_base[:] = at_f
                prev[0] = t_f
                prev[1:] = at_f
            elif gap[0] > 0.5:  # resumed after invalid data: no increment across the gap
                if not self._increments:  # cumulative: leave the unobserved change out
                    s.iso_base[:] = s.iso_base + now - prev[1:]
                prev[0] = t_j
                prev[1:] = now
                gap[0] = 0.0
                continue
            if t_j > prev[0]:
                ref = prev[1:] if self._increments else s.iso_base
                r_k, e_k = now[0] - ref[0], now[1:] - ref[1:]
                sums = s.iso_sums
                sums[0] += 1.0
                sums[1] += r_k
                sums[2] += r_k * r_k
                sums[3 : 3 + m] += e_k
                sums[3 + m : 3 + 2 * m] += r_k * e_k
                sums[3 + 2 * m :] += np.outer(e_k, e_k).ravel()
            prev[0] = t_j
            prev[1:] = now
            s.iso_seen[0] = t_j - t_f
            if t_j >= t_f + self._horizon - 1e-9:
                final = True
                break
        if phase[0] < -0.5:
            return
        d = isolate_from_sums(
            *unpack(s.iso_sums, m),
            final=final,
            noise=max(running_mean(s.iso_noise), self._noise_floor),
            **self._rule,
        )
        if final:
            phase[0] = 1.0
        o = s.iso_out
        o[:m], o[m : 2 * m], o[2 * m : 3 * m] = d.sigma, d.isolated, d.magnitude
        o[3 * m : 4 * m], o[4 * m], o[4 * m + 1] = d.best_fit, float(d.status), d.fit_quality

    def _noise(self, s, w):
        """The running mean of ΔW² over valid consecutive instants before t_F, for the
        values ``w`` at this batch's isolator instants (all valid), from ``iso_prev``."""
        lam = self._noise_decay
        if lam is None:
            return
        prev = s.iso_prev
        if s.iso_gap[0] < 0.5 and prev[0] == prev[0]:
            d = np.diff(np.concatenate([[prev[1]], w]))
        else:
            d = np.diff(w)
        if not len(d):
            return
        weights = lam ** np.arange(len(d) - 1, -1, -1.0)
        acc = s.iso_noise
        decay = lam ** len(d)
        acc[0] = decay * acc[0] + (1.0 - lam) * float(weights @ (d * d))
        acc[1] = decay * acc[1] + (1.0 - lam) * float(weights.sum())

    # -- observer ----------------------------------------------------------------------
    def _observer_fields(self):
        obs = self.config.observer
        nv, m = self.nv, len(self.patterns)
        self._om = m
        self.observer_period = obs.sample_period
        self._alpha, self._beta = (
            float(c) for c in filter_coefficients(obs.sample_period, obs.gain)
        )
        self._obs_th = obs.thresholds(nv)
        self._obs_columns = self.patterns.actuation_columns / self._obs_th[:, None]
        # the band th_i + a_i |q̇_i| + b_i |(Bu)_i| of the detection (the isolation keeps
        # the constant th_i as its weights), None when it is constant
        self._obs_gains = obs.gains(nv) if obs.follows_motion else None
        # the one isolation rule (the energy isolator's, with the observer's parsimony),
        # least squares for one pattern: the observer's residual and patterns change sign
        iso = self.config.isolator
        self._obs_rule = dict(
            iso.rule(parsimony=obs.parsimony),
            single="least_squares",
            upper=self.patterns.upper_bounds,
        )
        self._obs_horizon = iso.horizon
        self._obs_decay = (
            math.exp(-obs.sample_period / iso.noise_window) if iso.noise_window > 0 else None
        )
        return [
            # ∫(Bu − τ_F − Dq̇) (nv) and ∫ unit faults (m) at the last sample, and their
            # integrands there
            ("obs_cumulative", nv + m),
            ("obs_rates", nv + m),
            ("obs_flags", 5),  # [live, count, t_last, interruptions, restarted]
            ("obs_id", nv),  # ∫ of the plant part ∂L/∂q (Adams–Moulton)
            ("obs_e", nv),
            ("obs_phi", m),
            ("obs_ref", 2 * nv + m),  # p, ∫(Bu − τ_F − Dq̇), ∫ unit faults at the start
            ("obs_hist", 3 * nv),  # ∂L/∂q at the last three instants
            ("obs_r", nv),
            ("obs_y", m),
            # diagnoser: [t_F, done, decay, seen]; [t, margin] of the last three instants;
            # [y; r] at the last instant before t_F; noise; sums; the final decision
            ("dia_flags", 4),
            ("dia_hist", 6),
            ("dia_ref", m + nv),
            ("dia_noise", 2),
            ("dia_sums", num_sums(m)),
            ("dia_out", 3 * m + 2),  # isolated, magnitude, best_fit, status, R²
        ]

    def _observer_initial_state(self, s):
        s.obs_flags[:] = (0.0, 0.0, -math.inf, 0.0, math.nan)
        s.dia_flags[:] = (math.nan, 0.0, 1.0, 0.0)
        s.dia_hist[:] = math.nan
        s.obs_r[:] = math.nan
        s.obs_y[:] = math.nan

    def _observe(self, s, smp):
        """The observer's instants: p, ∂L/∂q, the impulse (M2), the filter (M3) and the
        diagnoser (per-joint thresholds, the fit of the filtered patterns)."""
        nv, m = self.nv, self._om
        n = len(smp.t) - 1
        rates = np.empty((n + 1, nv + m))
        rates[0] = s.obs_rates
        rates[1:, :nv] = smp.torque
        rates[1:, nv:] = self.patterns.unit_faults(smp.x[1:], smp.u[1:])
        cumulative = np.empty((n + 1, nv + m))
        cumulative[0] = s.obs_cumulative
        if smp.started:
            steps = 0.5 * (rates[1:] + rates[:-1]) * np.diff(smp.t)[:, None]
            if not smp.all_valid:
                steps[~(smp.valid[1:] & smp.valid[:-1])] = 0.0
            cumulative[1:] = s.obs_cumulative + np.cumsum(steps, axis=0)
        else:
            steps = 0.5 * (rates[2:] + rates[1:-1]) * np.diff(smp.t[1:])[:, None]
            steps[~(smp.valid[2:] & smp.valid[1:-1])] = 0.0
            cumulative[1] = 0.0
            cumulative[2:] = np.cumsum(steps, axis=0)
        s.obs_cumulative[:], s.obs_rates[:] = cumulative[-1], rates[-1]
        times = _instants(smp.t, self.observer_period)
        if not len(times):
            return times, np.empty((0, nv)), np.empty((0, nv))
        a, b, wb = self._brackets(smp.t, times)
        ok = smp.valid[a] & smp.valid[b]
        if smp.segment is not None:
            ok &= smp.segment[a] == smp.segment[b]
        states = smp.x[a] + wb[:, None] * (smp.x[b] - smp.x[a])
        ints = cumulative[a] + wb[:, None] * (cumulative[b] - cumulative[a])
        scale = None  # band_i(t) / th_i at the instants, when the band follows the motion
        if self._obs_gains is not None:
            with np.errstate(invalid="ignore"):
                u_at = smp.u[a] + wb[:, None] * (smp.u[b] - smp.u[a])
                speed, torque = self._obs_gains
                band = (
                    self._obs_th
                    + speed * np.abs(states[:, self.nq :])
                    + torque * np.abs(u_at @ self.balance.actuation_matrix.T)
                )
                scale = band / self._obs_th
        bands = np.broadcast_to(self._obs_th, (len(times), nv)) if scale is None else band
        if ok.any():
            p_all, part_all = self._momentum_terms(states[ok])
        flags, hist, h = s.obs_flags, s.obs_hist.reshape(3, nv), self.observer_period
        if ok.all() and flags[0] > 0.5 and flags[1] >= 3 and s.dia_flags[0] != s.dia_flags[0]:
            return times, self._observe_steady(s, times, p_all, part_all, ints, scale), bands
        k = 0
        residuals = np.empty((len(times), nv))
        for j, t_j in enumerate(times.tolist()):
            flags[2] = t_j
            if not ok[j]:
                if flags[0] > 0.5 or flags[3] == 0:
                    flags[3] += 1.0
                flags[0] = 0.0
                s.obs_r[:] = math.nan
                s.obs_y[:] = math.nan
                residuals[j] = math.nan
                continue
            p, part = p_all[k], part_all[k]
            k += 1
            i_c, phi = ints[j, :nv], ints[j, nv:]
            if flags[0] < 0.5:  # (re)start: e = 0, r = 0 from here
                flags[0], flags[1], flags[4] = 1.0, 1.0, t_j
                s.obs_id[:] = 0.0
                s.obs_e[:] = 0.0
                s.obs_phi[:] = 0.0
                s.obs_ref[:nv], s.obs_ref[nv : 2 * nv], s.obs_ref[2 * nv :] = p, i_c, phi
                hist[:] = 0.0
                hist[2] = part
                s.obs_r[:] = 0.0
                s.obs_y[:] = 0.0
                residuals[j] = 0.0
                self._diagnose_instant(s, t_j, None if scale is None else scale[j])
                continue
            count = int(min(flags[1], 3.0))
            window = np.vstack([hist[3 - count :], part[None, :]])
            s.obs_id[:] += h * (_ADAMS_MOULTON[count + 1] @ window)
            ref = s.obs_ref
            e = p - ref[:nv] - (i_c - ref[nv : 2 * nv]) - s.obs_id
            phi_now = phi - ref[2 * nv :]
            s.obs_r[:] = self._alpha * s.obs_r + self._beta * (e - s.obs_e)
            s.obs_y[:] = self._alpha * s.obs_y + self._beta * (phi_now - s.obs_phi)
            s.obs_e[:], s.obs_phi[:] = e, phi_now
            flags[1] += 1.0
            hist[:2] = hist[1:].copy()
            hist[2] = part
            residuals[j] = s.obs_r
            self._diagnose_instant(s, t_j, None if scale is None else scale[j])
        return times, residuals, bands

    def _observe_steady(self, s, times, p, part, ints, scale=None):
        """The usual batch of observer instants, at once: live, no invalid data, no
        detection yet (the same arithmetic as the per-instant path); returns r at
        them."""
        from scipy.signal import lfilter

        nv, m, h = self.nv, self._om, self.observer_period
        hist = s.obs_hist.reshape(3, nv)
        parts = np.vstack([hist, part])
        w = h * _ADAMS_MOULTON[4]
        k = len(times)
        increments = (
            w[0] * parts[0:k] + w[1] * parts[1 : k + 1] + w[2] * parts[2 : k + 2] + w[3] * parts[3:]
        )
        integral = s.obs_id + np.cumsum(increments, axis=0)
        ref = s.obs_ref
        e = p - ref[:nv] - (ints[:, :nv] - ref[nv : 2 * nv]) - integral
        phi = ints[:, nv:] - ref[2 * nv :]
        a, b = self._alpha, self._beta
        de = np.diff(np.vstack([s.obs_e, e]), axis=0)
        dphi = np.diff(np.vstack([s.obs_phi, phi]), axis=0)
        r = lfilter([b], [1.0, -a], de, axis=0, zi=(a * s.obs_r)[None, :])[0]
        y = lfilter([b], [1.0, -a], dphi, axis=0, zi=(a * s.obs_y)[None, :])[0]
        s.obs_id[:], s.obs_e[:], s.obs_phi[:] = integral[-1], e[-1], phi[-1]
        s.obs_r[:], s.obs_y[:] = r[-1], y[-1]
        hist[:] = parts[-3:]
        s.obs_flags[1] += k
        s.obs_flags[2] = times[-1]
        # the diagnoser before a detection: margins, the noise, the reference
        normalized = r / self._obs_th
        bounded = normalized if scale is None else normalized / scale
        margins = np.max(np.abs(bounded), axis=1) - 1.0
        above = np.flatnonzero(margins > 0.0)
        stop = int(above[0]) if len(above) else k
        quiet = slice(0, stop)
        if stop and self._obs_decay is not None:
            lam = self._obs_decay
            values = np.einsum("ij,ij->i", normalized[quiet], normalized[quiet]) / nv
            weights = lam ** np.arange(stop - 1, -1, -1.0)
            decay = lam**stop
            s.dia_noise[0] = decay * s.dia_noise[0] + (1.0 - lam) * float(weights @ values)
            s.dia_noise[1] = decay * s.dia_noise[1] + (1.0 - lam) * float(weights.sum())
        if stop:
            s.dia_ref[:m], s.dia_ref[m:] = y[stop - 1], normalized[stop - 1]
        hist_d = s.dia_hist
        rows = np.concatenate([hist_d.reshape(3, 2), np.column_stack([times, margins])[:stop]])
        hist_d[:] = rows[-3:].ravel()
        if stop == k:
            return r
        # a crossing: the per-instant path from there (its first step locates t_F)
        s.obs_r[:], s.obs_y[:] = r[stop], y[stop]
        s.obs_flags[2] = times[stop]
        self._diagnose_instant(s, float(times[stop]), None if scale is None else scale[stop])
        for j in range(stop + 1, k):
            s.obs_r[:], s.obs_y[:] = r[j], y[j]
            s.obs_flags[2] = times[j]
            self._diagnose_instant(s, float(times[j]), None if scale is None else scale[j])
        s.obs_r[:], s.obs_y[:] = r[-1], y[-1]
        return r

    def _momentum_terms(self, states):
        """(p, ∂L/∂q) at valid states: the batched regressor for many, plant calls for few."""
        if len(states) > PLANT_CALLS_UP_TO // 4 and self.lagrangian.batched:
            _, p, part = self.lagrangian.momentum_terms(states)
            return p, part
        balance = getattr(self, "_momentum", None)
        if balance is None:
            from drake_fdi.momentum import MomentumBalance

            balance = self._momentum = MomentumBalance(
                self.plant, self.balance.friction, plant_context=self.balance.context
            )
        p, ct_v, tau_g = balance.terms(states)
        return np.atleast_2d(p), np.atleast_2d(ct_v + tau_g)

    def _diagnose_instant(self, s, t_k, scale=None):
        """ObserverDiagnoser's step at one observer instant (``scale``: the band over
        th_i there, when it follows the motion)."""
        flags = s.dia_flags
        if flags[1] > 0.5:
            return
        nv, m = self.nv, self._om
        r = s.obs_r / self._obs_th
        y = s.obs_y.copy()
        t_f = flags[0]
        if t_f != t_f:
            hist = s.dia_hist
            margin = float(np.max(np.abs(r if scale is None else r / scale))) - 1.0
            hist[:4] = hist[2:].copy()
            hist[4], hist[5] = t_k, margin
            if margin <= 0.0:
                s.dia_ref[:m], s.dia_ref[m:] = y, r
                if self._obs_decay is not None:
                    lam = self._obs_decay
                    s.dia_noise[0] = lam * s.dia_noise[0] + (1.0 - lam) * (r @ r) / nv
                    s.dia_noise[1] = lam * s.dia_noise[1] + (1.0 - lam)
                return
            times, margins = hist[0::2], hist[1::2]
            known = np.isfinite(times)
            t_f = crossing_time(times[known], margins[known]) if known.sum() > 1 else t_k
            flags[0] = t_f
        # after t_F: the responses to what acts after t_F (the filters' free responses
        # from their state at the last instant before t_F subtracted; the filter is linear)
        flags[2] *= self._alpha
        y = y - flags[2] * s.dia_ref[:m]
        r = r - flags[2] * s.dia_ref[m:]
        e = self._obs_columns * y
        sums = s.dia_sums
        sums[0] += nv
        sums[1] += r.sum()
        sums[2] += r @ r
        sums[3 : 3 + m] += e.sum(axis=0)
        sums[3 + m : 3 + 2 * m] += e.T @ r
        sums[3 + 2 * m :] += (e.T @ e).ravel()
        flags[3] = t_k - t_f
        if t_k >= t_f + self._obs_horizon - 1e-9:
            flags[1] = 1.0
            d = isolate_from_sums(
                *unpack(sums, m), final=True, noise=running_mean(s.dia_noise), **self._obs_rule
            )
            o = s.dia_out
            o[:m], o[m : 2 * m], o[2 * m : 3 * m] = d.isolated, d.magnitude, d.best_fit
            o[3 * m], o[3 * m + 1] = float(d.status), d.fit_quality

    # -- what it concluded ------------------------------------------------------------
    def health(self, state) -> dict:
        """``live``, ``interruptions`` (stretches of invalid samples), ``invalid_time``
        (s) and ``restarted`` (the last (re)start, s) in ``state``; with a model band
        (:mod:`drake_fdi.uncertainty`) also ``model_error``, the largest predicted model
        error s (J), and, with s₀ > 0, ``extrapolation`` = that s / s₀ and, once detected,
        ``extrapolation_at_detection`` (the largest s / s₀ up to the detection).

        Args:
            state: the kernel's state vector (:meth:`initial_state` fed by
                :meth:`update`, :attr:`KernelRun.state`, or a Drake block's discrete
                state); it is not changed.
        """
        s = self.layout.view(state)
        res = s.residual
        health = {
            "live": bool(res[0] > 0.5),
            "interruptions": int(res[6]),
            "invalid_time": float(res[7]),
            "restarted": float(res[1]),
        }
        if self.band:  # the largest predicted model error s (J) and s/s₀
            health["model_error"] = float(s.band[0])
            if self.band.covered > 0:
                health["extrapolation"] = float(s.band[0]) / self.band.covered
                if s.detector[0] > 0.5:
                    health["extrapolation_at_detection"] = float(s.band[1]) / self.band.covered
        return health

    def diagnosis(self, state) -> Diagnosis:
        """The energy monitor's verdict in ``state`` (``partial`` if the isolation horizon
        has not ended: the final rule on what was seen), with its record of invalid
        measurements.

        Args:
            state: the kernel's state vector (:meth:`initial_state` fed by
                :meth:`update`, :attr:`KernelRun.state`, or a Drake block's discrete
                state); it is not changed.
        """
        s = self.layout.view(state)
        t_f = float(s.detector[1])
        health = self.health(state)
        if not self.m:
            return Diagnosis(detection_time=t_f if t_f == t_f else None).with_health(health)
        m = self.m
        common = dict(horizon=self._horizon, labels=self.labels, bounds=self._bounds)
        if t_f != t_f:
            return Diagnosis(status=Status.NO_FAULT, **common).with_health(health)
        done = s.iso_phase[0] > 0.5
        if done:
            o = s.iso_out
            sigma, isolated, magnitude = o[:m], o[m : 2 * m] > 0.5, o[2 * m : 3 * m]
            best, status, quality = o[3 * m : 4 * m], Status(int(o[4 * m])), o[4 * m + 1]
        else:
            d = isolate_from_sums(
                *unpack(s.iso_sums, m),
                final=True,
                noise=max(running_mean(s.iso_noise), self._noise_floor),
                **self._rule,
            )
            sigma, isolated, magnitude, best = d.sigma, d.isolated, d.magnitude, d.best_fit
            status, quality = d.status, d.fit_quality
        diagnosis = Diagnosis(
            detection_time=t_f,
            status=Status(status),
            partial=not done,
            seen=self._horizon if done else float(s.iso_seen[0]),
            correlation=tuple(map(float, sigma)),
            isolated=tuple(map(bool, isolated)),
            magnitude=tuple(map(float, magnitude)),
            best_fit=tuple(map(float, best)),
            fit_quality=float(quality),
            **common,
        )
        return diagnosis.with_health(health)

    def observer_diagnosis(self, state) -> Diagnosis | None:
        """The momentum observer's verdict in ``state`` (None without the observer).

        Args:
            state: the kernel's state vector (:meth:`initial_state` fed by
                :meth:`update`, :attr:`KernelRun.state`, or a Drake block's discrete
                state); it is not changed.
        """
        if not self.observe:
            return None
        s = self.layout.view(state)
        m = self._om
        common = dict(horizon=self._obs_horizon, labels=self.labels, bounds=self._bounds)
        flags = s.dia_flags
        t_f = float(flags[0])
        if t_f != t_f:
            d = Diagnosis(status=Status.NO_FAULT, **common)
        else:
            fit = isolate_from_sums(
                *unpack(s.dia_sums, m),
                final=True,
                noise=running_mean(s.dia_noise),
                **self._obs_rule,
            )
            done = flags[1] > 0.5
            d = Diagnosis(
                detection_time=t_f,
                status=Status(int(s.dia_out[3 * m])) if done else fit.status,
                partial=not done,
                seen=self._obs_horizon if done else float(flags[3]),
                correlation=tuple(map(float, fit.sigma)),
                isolated=tuple(map(bool, fit.isolated)),
                magnitude=tuple(map(float, fit.magnitude)),
                best_fit=tuple(map(float, fit.best_fit)),
                fit_quality=float(fit.fit_quality),
                **common,
            )
        o = s.obs_flags
        health = {
            "live": bool(o[0] > 0.5),
            "interruptions": int(o[3]),
            "invalid_time": float(s.residual[7]),
            "restarted": float(o[4]),
        }
        return d.with_health(health)

    def output_sizes(self) -> dict:
        """The size of each signal of :meth:`outputs`, in order."""
        m, nv = self.m, self.nv
        sizes = {
            "fault_energy": 1,
            "residual": 1,
            "threshold": 1,
            "valid": 1,
            "detected": 1,
            "detection_time": 1,
        }
        if m:
            sizes.update(
                correlation=m,
                isolated=m,
                magnitude=m,
                status=1,
                best_fit=m,
                fit_quality=1,
                pattern_energy=m,
            )
        if self.observe:
            sizes.update(
                observer_residual=nv,
                observer_valid=1,
                observer_detected=1,
                observer_detection_time=1,
                observer_status=1,
            )
        return sizes

    def outputs(self, state) -> np.ndarray:
        """The monitor's signals in ``state``, concatenated in :meth:`output_sizes`'s
        order (what its Drake block outputs): held at their values at the last
        decision instant.

        Args:
            state: the kernel's state vector (:meth:`initial_state` fed by
                :meth:`update`, :attr:`KernelRun.state`, or a Drake block's discrete
                state); it is not changed.
        """
        s = self.layout.view(state)
        m = self.m
        _, w, r, th, valid = s.outputs
        parts = [[w, r, th, valid, s.detector[0], s.detector[1]]]
        if m:
            o = s.iso_out
            status = o[4 * m] if s.iso_phase[0] > -0.5 else 0.0
            parts += [o[:m], o[m : 2 * m], o[2 * m : 3 * m], [status], o[3 * m : 4 * m]]
            parts += [[o[4 * m + 1]], s.cumulative[2 : 2 + m]]
        if self.observe:
            mo, flags = self._om, s.dia_flags
            if flags[1] > 0.5:
                status = s.dia_out[3 * mo]
            else:
                status = float(Status.ISOLATING) if flags[0] == flags[0] else 0.0
            detected = float(flags[0] == flags[0])
            parts += [s.obs_r, [float(s.obs_flags[0] > 0.5), detected, flags[0], status]]
        return np.concatenate(parts)


class _ModelBand:
    """The model-error band z·max(0, s − s₀) on the kernel's instants, s = √(a P aᵀ)
    of the window's row a (:mod:`drake_fdi.uncertainty`): the kernel integrates the
    friction integrals F with its other integrals, keeps [F, Y(x)] in its window rows,
    and a = [ΔY, ΔF] over the window."""

    def __init__(self, kernel, uncertainty, sigmas: float, covered: float):
        from drake_fdi.regressor import EnergyRegressor

        self.uncertainty, self.sigmas, self.covered = uncertainty, sigmas, covered
        self.regressor = EnergyRegressor(kernel.plant)
        self.columns = np.asarray(uncertainty.columns, dtype=int)
        self.nf, self.ny = 2 * len(uncertainty.friction_joints), len(self.columns)
        self.window = kernel.config.window

    @classmethod
    def of(cls, kernel, model, config) -> _ModelBand | None:
        """The band of ``model``'s uncertainty, or None: no uncertainty, z = 0,
        ``model_band`` ``"off"``, or ``"auto"`` without an s₀ (a constant floor)."""
        uncertainty = getattr(model, "uncertainty", None)
        if uncertainty is None or not config.model_error_sigmas > 0:
            return None
        from drake_fdi.regressor import EnergyRegressor

        columns = EnergyRegressor(kernel.plant).num_parameters
        if max(uncertainty.friction_joints, default=-1) >= kernel.nv or (
            max(uncertainty.columns, default=-1) >= columns
        ):
            raise ValueError(
                f"model.uncertainty does not fit the plant: its columns must be < {columns} "
                f"and its friction joints < {kernel.nv}"
            )
        if config.model_band == "off" or (
            config.model_band == "auto" and not config.model_error_covered > 0
        ):
            return None
        return cls(kernel, uncertainty, config.model_error_sigmas, config.model_error_covered)

    def rows(self, x) -> np.ndarray:
        """Y(x) at the uncertainty's columns (N, ny)."""
        return self.regressor.rows(np.asarray(x, dtype=float))[:, self.columns]

    def on_instants(self, s, history, times, now, *, track: bool = False):
        """(band, s) at ``times``, with [F, Y] there (``now``, N × (nf + ny)) and the
        window rows ``history``; ``track``: record the largest s (decisions only)."""
        if not len(times):
            return np.zeros(0), np.zeros(0)
        if not len(history):
            return np.full(len(times), math.nan), np.full(len(times), math.nan)
        then = _interpolated_rows(history[:, 0], history[:, 4:], times - self.window)
        delta = now - then
        a = np.hstack([delta[:, self.nf :], delta[:, : self.nf]])  # θ's order: [Y, F]
        with np.errstate(invalid="ignore"):
            deviation = self.uncertainty.deviation(a)
            band = self.sigmas * np.maximum(deviation - self.covered, 0.0)
            # a window that has not filled since the (re)start has its band, but its s
            # is not compared with s₀ (calibrated on whole windows only)
            deviation[times - self.window < history[0, 0] - 1e-9] = 0.0
        if track:
            finite = deviation[np.isfinite(deviation)]
            if len(finite):
                s.band[0] = max(s.band[0], float(finite.max()))
        return band, deviation


def _interpolated_rows(ht, rows, times) -> np.ndarray:
    """np.interp of every column of ``rows`` (at increasing ``ht``) at ``times``, held
    at the ends."""
    times = np.clip(times, ht[0], ht[-1])
    b = np.clip(np.searchsorted(ht, times, side="right"), 1, max(len(ht) - 1, 1))
    if len(ht) == 1:
        return np.repeat(rows[:1], len(times), axis=0)
    a = b - 1
    span = ht[b] - ht[a]
    weight = np.where(span > 0, (times - ht[a]) / np.where(span > 0, span, 1.0), 1.0)
    return rows[a] + weight[:, None] * (rows[b] - rows[a])


class _Energy:
    """E(x) at a batch's samples, evaluated once where needed (plant calls for a few
    samples, the batched regressor for many)."""

    def __init__(self, kernel, x):
        self._kernel, self._x = kernel, x
        self._values = np.full(len(x), math.nan)

    def at(self, k):
        k = np.asarray(k, dtype=int)
        values = self._values[k]
        missing = np.isnan(values)
        if missing.any():
            todo = k[missing] if k.ndim else k.reshape(1)
            kernel = self._kernel
            if len(todo) <= PLANT_CALLS_UP_TO or not kernel.lagrangian.batched:
                plant, context = kernel.plant, kernel.balance.context
                set_state = plant.SetPositionsAndVelocities
                kinetic, potential = plant.CalcKineticEnergy, plant.CalcPotentialEnergy
                for i in todo.tolist():
                    set_state(context, self._x[i])
                    self._values[i] = kinetic(context) + potential(context)
            else:
                self._values[todo] = kernel.lagrangian.energy(self._x[todo])
            values = self._values[k]
        return float(values) if values.ndim == 0 else values


def _instant_range(t, period):
    """(first, last) j with j·period in (t[0], t[-1]] (t[0] is the previous batch's last
    sample, -inf before any: then from the first sample on)."""
    start = t[0] if t[0] > -math.inf else t[1] - 1e-9 * max(1.0, abs(t[1]))
    return math.floor(start / period + 1e-9) + 1, math.floor(t[-1] / period + 1e-9)


def _instants(t, period):
    """The multiples of ``period`` in (t[0], t[-1]]."""
    first, last = _instant_range(t, period)
    if last < first:
        return np.empty(0)
    return period * np.arange(first, last + 1)


def _brackets(t, times):
    """Per instant: the sample indices a ≤ b around it and the weight of b (an instant
    on a sample: a = b, weight 1)."""
    tol = 1e-9 * np.maximum(1.0, np.abs(times))
    b = np.clip(np.searchsorted(t, times - tol, side="left"), 1, len(t) - 1)
    on = np.abs(t[b] - times) <= tol
    a = np.where(on, b, b - 1)
    span = t[b] - t[a]
    weight = np.where(on, 1.0, (times - t[a]) / np.where(span > 0, span, 1.0))
    return a, b, weight


def _delayed(history, times, threshold):
    """(W, κ, B)(t − T) from the window's rows [t, W, κ, B] (oldest first; before the
    first row — the window's start — its values)."""
    if not len(history):
        nan = np.full(len(times), math.nan)
        return nan, nan, nan
    ht = history[:, 0]
    w = np.interp(times, ht, history[:, 1])
    kappa = np.interp(times, ht, history[:, 2]) if threshold.kinetic else 0.0
    b = np.interp(times, ht, history[:, 3]) if threshold.integral else 0.0
    return w, kappa, b
