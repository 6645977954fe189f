"""Fault isolation and identification, paper eqs. (20)–(25) and Remark 2.

After the detection instant t_F, the residual's evolution is compared with the fault
energy patterns e_j(t) = ∫_{t_F}^{t} q̇_i f_ji dξ of unit magnitude (21)–(22): the
correlation coefficient (23) tells which pattern the fault follows; the magnitude is
the ratio of sums (24) for one pattern, least squares (25) for several.

Comparison: *increments*, not cumulative energies. The residual and the patterns are
sampled every ``sample_period`` h over (t_F, t_F + horizon] and compared through their
increments over each sample interval, Δr_k = W(t_k) − W(t_{k−1}) and
Δe_jk = e_j(t_k) − e_j(t_{k−1}) (the energy each injects per interval; a window T = h
of eq. 16). Both are linear in the magnitudes, so (24)–(25) hold unchanged. Measured on
the paper's arm (faults at 10 s, 10 s horizon): cumulative energies are nearly monotone
and correlate with each other, e.g. σ(J1-f1, J2-f1) = 0.98 and a J1-f1 fault gives
σ = 0.98 on J2-f1 and −0.91 on J2-f2, so they cannot isolate; with increments the true
pattern gets 1.000 and the others ≤ 0.31. A 1 s window (the paper's r_E of eq. 16)
separates about as well as increments (others ≤ 0.26 in magnitude) but needs a delay
line of every pattern; increments need only the previous sample. ``comparison=
"cumulative"`` is available for comparison.

Decision (documented refinement of the paper's rule). The paper isolates every pattern
with σ > th1. With two simultaneous faults of different size, the smaller one's σ can
fall far below th1 (J1-f2 + J2-f1: σ = 0.85 and 0.29) while an inactive pattern can
exceed it. So at the end of the horizon the isolator fits the residual increments by
non-negative least squares over all patterns (magnitudes are positive by definition,
eqs. 11–14), from the streaming sums alone (scipy.optimize.nnls on the Cholesky factor
of the Gram matrix), and isolates the patterns whose fitted share of the residual,
K_j ‖Δe_j‖ / ‖Δr‖, is at least ``significance``, provided the fit explains at least
``fit_threshold`` of ‖Δr‖² (uncentred R²); otherwise the fault is *unknown*. Their
magnitudes are then (24) for one pattern and the least squares (25) over the isolated
set for several. While isolating (before the horizon ends) the outputs follow the
paper's rule live: isolated = σ > th1, magnitudes by (24)/(25) over those. σ is always
reported.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from scipy.optimize import nnls

from drake_fdi._symbolic import add_symbolic_system, as_array, tracing, variables
from drake_fdi._validation import (
    as_log,
    check_finite,
    check_finite_positive,
    check_plant_nq_equals_nv,
)
from drake_fdi._window import DEFAULT_SAMPLE_PERIOD
from drake_fdi.faults import actuated_joint_indices
from drake_fdi.friction import DEFAULT_VELOCITY_TOLERANCE, smooth_sign

#: Status codes of :class:`FaultIsolator`'s ``status`` output.
STATUS_NAMES = {0: "no fault", 1: "isolating", 2: "isolated", 3: "unknown"}
NO_FAULT, ISOLATING, ISOLATED, UNKNOWN = 0, 1, 2, 3

_COMPARISONS = ("increments", "cumulative")


class FaultPatterns:
    """The set of fault patterns (20): unit-magnitude fault powers q̇_i f_ji(q, q̇, τ).

    By default, for every actuator a (driving joint i), increased resistance
    ``"J{a+1}-f1"`` (f = −sgn_ε(q̇_i), eq. 11) and loss of efficiency ``"J{a+1}-f2"``
    (f = −τ_a, eq. 12), in the paper's Table I order. The power of a unit fault f_a on
    actuator a is (Bᵀq̇)_a f_a (B the actuation matrix).

    Args:
        plant: a finalized MultibodyPlant with nq = nv.
        velocity_tolerance: ε of the smoothed sign in the resistance patterns (use the
            same as the faults and friction).
        kinds: which default kinds to include: ``"resistance"`` and/or ``"efficiency"``.
    """

    def __init__(self, plant, *, velocity_tolerance: float = DEFAULT_VELOCITY_TOLERANCE,
                 kinds: Sequence[str] = ("resistance", "efficiency")):  # fmt: skip
        check_plant_nq_equals_nv(plant)
        check_finite_positive("velocity_tolerance", velocity_tolerance)
        unknown = sorted(set(kinds) - {"resistance", "efficiency"})
        if unknown:
            raise ValueError(f"kinds must be 'resistance' and/or 'efficiency', got {unknown}")
        self.nq, self.nv, self.nu = (
            plant.num_positions(),
            plant.num_velocities(),
            plant.num_actuators(),
        )
        self._actuation_t = np.asarray(plant.MakeActuationMatrix(), dtype=float).T
        _, v_index = actuated_joint_indices(plant)
        self._labels: list[str] = []
        self._powers: list[Callable] = []
        eps = velocity_tolerance
        for a in range(self.nu):
            vi = self.nq + int(v_index[a])
            if "resistance" in kinds:
                self._add(f"J{a + 1}-f1", _resistance_power(self._actuation_t[a], vi, eps, self.nq))
            if "efficiency" in kinds:
                self._add(f"J{a + 1}-f2", _efficiency_power(self._actuation_t[a], a, self.nq))

    def _add(self, label, power):
        self._labels.append(label)
        self._powers.append(power)

    def add(self, label: str, power: Callable) -> FaultPatterns:
        """Adds a user pattern: ``power(x, u)`` → the unit fault's power (a scalar).

        ``x`` is the plant state [q; v], ``u`` the commanded actuation; write it with
        numpy ufuncs: it is traced once with pydrake.symbolic. Returns self.
        """
        if not isinstance(label, str) or not label:
            raise ValueError(f"label must be a non-empty string, got {label!r}")
        if label in self._labels:
            raise ValueError(f"label {label!r} is already a pattern; labels: {self._labels}")
        if not callable(power):
            raise ValueError(f"power must be a callable power(x, u), got {type(power).__name__}")
        try:
            with tracing():
                traced = np.asarray(power(variables("x", self.nq + self.nv),
                                          variables("u", self.nu)), dtype=object)  # fmt: skip
        except Exception as e:  # noqa: BLE001 - report any failure to trace
            raise ValueError(
                f"power of pattern {label!r} must accept numpy arrays of pydrake.symbolic "
                f"variables (write it with numpy ufuncs); tracing failed: {e}"
            ) from None
        if traced.size != 1:
            raise ValueError(f"power of pattern {label!r} must return a scalar, got {traced.shape}")
        self._add(label, power)
        return self

    @property
    def labels(self) -> list[str]:
        """Pattern labels in order, e.g. ``["J1-f1", "J1-f2", "J2-f1", "J2-f2"]``."""
        return list(self._labels)

    def __len__(self) -> int:
        return len(self._labels)

    def index(self, label: str) -> int:
        """Position of ``label``; ValueError naming the known labels if absent."""
        try:
            return self._labels.index(label)
        except ValueError:
            raise ValueError(f"unknown pattern label {label!r}; labels: {self._labels}") from None

    def subset(self, labels: Sequence[str]) -> FaultPatterns:
        """A pattern set with only ``labels`` (in this set's order)."""
        keep = {self.index(label) for label in labels}
        out = object.__new__(FaultPatterns)
        out.__dict__.update(self.__dict__)
        out._labels = [lab for i, lab in enumerate(self._labels) if i in keep]
        out._powers = [p for i, p in enumerate(self._powers) if i in keep]
        return out

    def powers(self, x, u) -> np.ndarray:
        """Unit fault powers, shape (..., m), for states (..., nx) and commands (..., nu).

        Numeric or pydrake.symbolic: the kernel of FaultIsolator and of offline analysis.
        """
        x, u = as_array(x), as_array(u)
        return np.stack([np.asarray(p(x, u)) for p in self._powers], axis=-1)

    def energies(self, t, x, u, *, t_start: float | None = None) -> np.ndarray:
        """Offline pattern energies e_j(t) = ∫_{t_start}^t p_j (trapezoid), (N, m)."""
        t = np.asarray(t, dtype=float)
        p = self.powers(x, u).astype(float)
        e = np.concatenate(
            [np.zeros((1, len(self))), np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t)[:, None], 0)]
        )
        if t_start is not None:
            e = e - np.array([np.interp(t_start, t, e[:, j]) for j in range(len(self))])
        return e


def _resistance_power(b_row, v_index, eps, nq):
    def power(x, u):
        return (x[..., nq:] @ b_row) * (-smooth_sign(x[..., v_index], eps))

    return power


def _efficiency_power(b_row, a, nq):
    def power(x, u):
        return (x[..., nq:] @ b_row) * (-u[..., a])

    return power


# --- the statistics, written once for the block (streaming) and offline --------------


def correlations_from_sums(n, s_r, s_rr, s_e, s_ee_diag, s_re) -> np.ndarray:
    """σ of eq. (23) for every pattern from the streaming sums; 0 where undefined."""
    num = n * s_re - s_r * s_e
    den_r = n * s_rr - s_r * s_r
    den_e = n * s_ee_diag - s_e * s_e
    den = np.sqrt(np.maximum(den_r, 0.0) * np.maximum(den_e, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma = np.where(den > 1e-300, num / np.where(den > 0, den, 1.0), 0.0)
    return np.clip(sigma, -1.0, 1.0)


def least_squares_from_sums(gram, s_re, subset) -> np.ndarray:
    """Magnitudes K minimizing Σ(r − Σ K_l e_l)² over ``subset`` (eq. 25), 0 elsewhere."""
    k = np.zeros(len(s_re))
    idx = np.flatnonzero(subset)
    if len(idx):
        g = gram[np.ix_(idx, idx)]
        k[idx] = np.linalg.lstsq(g, s_re[idx], rcond=None)[0]
    return k


def nonnegative_fit_from_sums(gram, s_re, s_rr):
    """NNLS of r on all patterns from sums: (K ≥ 0, uncentred R²)."""
    m = len(s_re)
    # ‖r − EK‖² = s_rr − 2 s_reᵀK + KᵀGK = ‖LᵀK − L⁻¹s_re‖² + s_rr − ‖L⁻¹s_re‖².
    scale = np.sqrt(np.maximum(np.diag(gram), 1e-300))
    g = gram / np.outer(scale, scale) + 1e-12 * np.eye(m)
    lower = np.linalg.cholesky(g)
    rhs = np.linalg.solve(lower, s_re / scale)
    k_scaled, _ = nnls(lower.T, rhs)
    k = k_scaled / scale
    ssr = s_rr - 2.0 * s_re @ k + k @ gram @ k
    r2 = 1.0 - ssr / s_rr if s_rr > 0 else 0.0
    return k, float(r2)


def isolate_from_sums(n, s_r, s_rr, s_e, s_re, gram, *, correlation_threshold, significance,
                      fit_threshold, final: bool):  # fmt: skip
    """The isolation decision from streaming sums (see the module docstring).

    Returns (sigma, isolated (bool m), magnitude (m), status).
    """
    m = len(s_e)
    sigma = correlations_from_sums(n, s_r, s_rr, s_e, np.diag(gram), s_re)
    if n < 2 or s_rr <= 0:
        return sigma, np.zeros(m, bool), np.zeros(m), ISOLATING if not final else UNKNOWN
    if not final:
        isolated = sigma > correlation_threshold
        status = ISOLATING
    else:
        k, r2 = nonnegative_fit_from_sums(gram, s_re, s_rr)
        share = k * np.sqrt(np.maximum(np.diag(gram), 0.0)) / math.sqrt(s_rr)
        isolated = (share >= significance) if r2 >= fit_threshold else np.zeros(m, bool)
        status = ISOLATED if isolated.any() else UNKNOWN
    if isolated.sum() == 1:
        j = int(np.flatnonzero(isolated)[0])
        magnitude = np.zeros(m)
        magnitude[j] = s_r / s_e[j] if s_e[j] != 0 else 0.0  # eq. (24)
    else:
        magnitude = least_squares_from_sums(gram, s_re, isolated)  # eq. (25)
    return sigma, isolated, magnitude, status


def sample_signals(t, fault_energy, pattern_energies, *, t_f, horizon, sample_period,
                   comparison="increments"):  # fmt: skip
    """Offline: the samples the isolator compares, from logs (linear interpolation).

    Returns (r (N,), e (N, m)) over the sampling instants in (t_F, t_F + horizon].
    """
    t = np.asarray(t, dtype=float)
    first = math.floor(t_f / sample_period) + 1
    last = math.floor((t_f + horizon) / sample_period + 1e-9)
    ts = sample_period * np.arange(first, last + 1)
    ts = ts[ts <= t[-1] + 1e-12]
    w = np.interp(np.concatenate([[t_f], ts]), t, fault_energy)
    e = np.stack(
        [np.interp(np.concatenate([[t_f], ts]), t, pattern_energies[:, j])
         for j in range(pattern_energies.shape[1])], axis=1,
    )  # fmt: skip
    if comparison == "increments":
        return np.diff(w), np.diff(e, axis=0)
    return w[1:] - w[0], e[1:] - e[0]


def sums_of(r, e):
    """The streaming sums of samples r (N,), e (N, m): (n, Σr, Σr², Σe, Σre, Σeeᵀ)."""
    return len(r), r.sum(), r @ r, e.sum(axis=0), e.T @ r, e.T @ e


# --- the block -------------------------------------------------------------------------


class _IsolatorCore(LeafSystem):
    """Samples W and the pattern energies after t_F and keeps the streaming sums."""

    def __init__(self, m, *, horizon, correlation_threshold, significance, fit_threshold,
                 sample_period, comparison):  # fmt: skip
        super().__init__()
        self._m = m
        self._horizon = horizon
        self._options = dict(correlation_threshold=correlation_threshold,
                             significance=significance, fit_threshold=fit_threshold)  # fmt: skip
        self._increments = comparison == "increments"
        self._patterns = self.DeclareVectorInputPort("pattern_energy", m)
        self._energy = self.DeclareVectorInputPort("fault_energy", 1)
        self._t_f = self.DeclareVectorInputPort("detection_time", 1)
        nan = math.nan
        # [t, W, P...] of the previous sample; [done, W_F, P_F...] at t_F (done: -1 not
        # started, 0 isolating, 1 finished); [n, Σr, Σr², Σe, Σre, Σee] streaming sums.
        self._prev = self.DeclareDiscreteState(np.full(m + 2, nan))
        self._base = self.DeclareDiscreteState(np.concatenate([[-1.0], np.zeros(m + 1)]))
        self._sums = self.DeclareDiscreteState(np.zeros(3 + 2 * m + m * m))
        self._sigma = self.DeclareDiscreteState(np.zeros(m))
        self._isolated = self.DeclareDiscreteState(np.zeros(m))
        self._magnitude = self.DeclareDiscreteState(np.zeros(m))
        self._status = self.DeclareDiscreteState(np.zeros(1))
        for name, group in [("correlation", self._sigma), ("isolated", self._isolated),
                            ("magnitude", self._magnitude), ("status", self._status)]:  # fmt: skip
            self.DeclareStateOutputPort(name, group)
        self.DeclarePeriodicDiscreteUpdateEvent(sample_period, 0.0, self._update)

    def _update(self, context, discrete_state):
        base = context.get_discrete_state(self._base).value()
        if base[0] > 0.5:  # finished
            return
        t = context.get_time()
        t_f = self._t_f.Eval(context)[0]
        now = np.concatenate([[t, self._energy.Eval(context)[0]],
                              self._patterns.Eval(context)])  # fmt: skip
        prev = context.get_discrete_state(self._prev).value()
        discrete_state.get_mutable_vector(self._prev).SetFromVector(now)
        if not math.isfinite(t_f) or t < t_f:
            return
        m = self._m
        if base[0] < -0.5:  # first sample after the detection: the values at t_F
            if math.isfinite(prev[0]) and prev[0] <= t_f < t:
                w = (t_f - prev[0]) / (t - prev[0])
                at_f = prev[1:] + w * (now[1:] - prev[1:])
            else:
                at_f = now[1:]
            base = np.concatenate([[0.0], at_f])
            prev = np.concatenate([[t_f], at_f])
        ref = prev[1:] if self._increments else base[1:]
        r = now[1] - ref[0]
        e = now[2:] - ref[1:]
        sums = context.get_discrete_state(self._sums).value().copy()
        sums[0] += 1.0
        sums[1] += r
        sums[2] += r * r
        sums[3 : 3 + m] += e
        sums[3 + m : 3 + 2 * m] += r * e
        sums[3 + 2 * m :] += np.outer(e, e).ravel()
        final = t >= t_f + self._horizon - 1e-9
        sigma, isolated, magnitude, status = isolate_from_sums(
            sums[0], sums[1], sums[2], sums[3 : 3 + m], sums[3 + m : 3 + 2 * m],
            sums[3 + 2 * m :].reshape(m, m), final=final, **self._options,
        )  # fmt: skip
        if final:
            base = base.copy()
            base[0] = 1.0
        discrete_state.get_mutable_vector(self._base).SetFromVector(base)
        discrete_state.get_mutable_vector(self._sums).SetFromVector(sums)
        discrete_state.get_mutable_vector(self._sigma).SetFromVector(sigma)
        discrete_state.get_mutable_vector(self._isolated).SetFromVector(isolated.astype(float))
        discrete_state.get_mutable_vector(self._magnitude).SetFromVector(magnitude)
        discrete_state.get_mutable_vector(self._status).SetAtIndex(0, float(status))


class FaultIsolator(Diagram):
    """Correlation-based isolation and identification of actuator faults (eqs. 20–25).

    .. pydrake_system::

        name: FaultIsolator
        input_ports:
        - state
        - torque
        - fault_energy
        - detection_time
        output_ports:
        - correlation
        - isolated
        - magnitude
        - status

    Inputs: the plant's ``state``, the commanded ``torque`` u, ``fault_energy`` W(t)
    from :class:`~drake_fdi.energy.EnergyResidual` and ``detection_time`` t_F from
    :class:`~drake_fdi.detection.FaultDetector` (NaN until a detection).

    The unit pattern energies ∫ q̇_i f_ji dξ are continuous states of a C++
    SymbolicVectorSystem (the kernel :meth:`FaultPatterns.powers` traced once); a
    Python core samples them and W every ``sample_period`` over (t_F, t_F + horizon],
    the first sample referred to the values at t_F, and reduces them by streaming sums
    (no buffer that grows with time). See :mod:`drake_fdi.isolation` for the
    comparison (increments) and the decision rule.

    Outputs (state output ports, one entry per pattern in ``patterns.labels`` order):
    ``correlation`` σ (23), live while isolating and final after the horizon;
    ``isolated`` 0/1; ``magnitude`` K_F ((24) for one isolated pattern, (25) for
    several, 0 for the rest); ``status`` 0 no fault, 1 isolating, 2 isolated,
    3 unknown fault.

    Args:
        plant: the monitor's finalized MultibodyPlant.
        patterns: a :class:`FaultPatterns` of ``plant``.
        horizon: T_F (s) > 0, the isolation period after t_F.
        correlation_threshold: th1 ∈ (0, 1) of the paper's rule σ > th1.
        significance: share of ‖Δr‖ a pattern must explain in the final fit, ∈ (0, 1).
        fit_threshold: uncentred R² the final fit must reach, ∈ (0, 1); else unknown.
        sample_period: h (s) of the samples.
        comparison: ``"increments"`` (default) or ``"cumulative"``.
    """

    def __init__(self, plant, patterns: FaultPatterns, *, horizon: float = 10.0,
                 correlation_threshold: float = 0.5, significance: float = 0.02,
                 fit_threshold: float = 0.9, sample_period: float = DEFAULT_SAMPLE_PERIOD,
                 comparison: str = "increments"):  # fmt: skip
        super().__init__()
        check_plant_nq_equals_nv(plant)
        if not isinstance(patterns, FaultPatterns):
            raise ValueError(f"patterns must be a FaultPatterns, got {type(patterns).__name__}")
        if len(patterns) == 0:
            raise ValueError("patterns must hold at least one pattern")
        if (patterns.nq, patterns.nv, patterns.nu) != (
            plant.num_positions(),
            plant.num_velocities(),
            plant.num_actuators(),
        ):
            raise ValueError("patterns were made for a plant of other sizes than plant")
        horizon = check_finite_positive("horizon", horizon)
        fractions = [
            ("correlation_threshold", correlation_threshold),
            ("significance", significance),
            ("fit_threshold", fit_threshold),
        ]
        for name, value in fractions:
            value = check_finite(name, value)
            if not 0.0 < value < 1.0:
                raise ValueError(f"{name} must be in (0, 1), got {value!r}")
        sample_period = check_finite_positive("sample_period", sample_period)
        if comparison not in _COMPARISONS:
            raise ValueError(f"comparison must be one of {_COMPARISONS}, got {comparison!r}")
        self.patterns = patterns
        self.labels = patterns.labels
        self.horizon = horizon
        m = len(patterns)
        nx = plant.num_positions() + plant.num_velocities()
        x, u, p = variables("x", nx), variables("u", plant.num_actuators()), variables("e", m)
        with tracing():
            powers = patterns.powers(x, u)
        builder = DiagramBuilder()
        _, ins, outs = add_symbolic_system(
            builder, "pattern_powers", inputs=[("state", x), ("torque", u)],
            outputs=[("pattern_energy", p)], state=p, dynamics=powers,
        )  # fmt: skip
        core = builder.AddNamedSystem(
            "isolator_core",
            _IsolatorCore(m, horizon=horizon, correlation_threshold=correlation_threshold,
                          significance=significance, fit_threshold=fit_threshold,
                          sample_period=sample_period, comparison=comparison),
        )  # fmt: skip
        builder.Connect(outs["pattern_energy"], core.GetInputPort("pattern_energy"))
        builder.ExportInput(ins["state"], "state")
        builder.ExportInput(ins["torque"], "torque")
        builder.ExportInput(core.GetInputPort("fault_energy"), "fault_energy")
        builder.ExportInput(core.GetInputPort("detection_time"), "detection_time")
        for name in ("correlation", "isolated", "magnitude", "status"):
            builder.ExportOutput(core.GetOutputPort(name), name)
        builder.BuildInto(self)
        self.set_name("FaultIsolator")


# --- isolability (Remark 2) ------------------------------------------------------------


def isolability(result_or_logs, patterns: FaultPatterns, *, t_start: float, t_end: float,
                similarity: float = 0.95, sample_period: float = DEFAULT_SAMPLE_PERIOD,
                comparison: str = "increments"):  # fmt: skip
    """Pairwise pattern correlations on a fault-free run, and the truncated set (Remark 2).

    Args:
        result_or_logs: a SimulationResult (uses ``q``, ``v``, ``torque_commanded``) or
            a tuple (t, x, u) of arrays.
        patterns: the pattern set.
        t_start, t_end: the isolation interval (t_F, t_F + T_F) to test.
        similarity: |σ| above which two patterns are not distinguishable, in (0, 1].
        sample_period, comparison: as in :class:`FaultIsolator`.

    Returns:
        (matrix (m, m) of σ between patterns, truncated FaultPatterns): for each pair
        above ``similarity`` the later pattern is dropped, and a warning is issued.
    """
    similarity = check_finite("similarity", similarity)
    if not 0.0 < similarity <= 1.0:
        raise ValueError(f"similarity must be in (0, 1], got {similarity!r}")
    if not t_end > t_start:
        raise ValueError(f"t_end must be > t_start ({t_start!r}), got {t_end!r}")
    if hasattr(result_or_logs, "time"):
        r = result_or_logs
        t, x, u = r.time, np.hstack([r["q"], r["v"]]), r["torque_commanded"]
    else:
        t, x, u = result_or_logs
    t, x, u = as_log(t, x, u, nx=patterns.nq + patterns.nv, nu=patterns.nu)
    e = patterns.energies(t, x, u)
    _, samples = sample_signals(t, np.zeros(len(t)), e, t_f=t_start, horizon=t_end - t_start,
                                sample_period=sample_period, comparison=comparison)  # fmt: skip
    m = len(patterns)
    matrix = np.eye(m)
    for i in range(m):
        for j in range(i + 1, m):
            n, s_r, s_rr, s_e, s_re, gram = sums_of(samples[:, i], samples[:, j : j + 1])
            matrix[i, j] = matrix[j, i] = correlations_from_sums(
                n, s_r, s_rr, s_e, np.diag(gram), s_re
            )[0]
    labels = patterns.labels
    dropped = set()
    for i in range(m):
        for j in range(i + 1, m):
            if abs(matrix[i, j]) > similarity and i not in dropped and j not in dropped:
                warnings.warn(
                    f"patterns {labels[i]} and {labels[j]} are not isolable on "
                    f"[{t_start:g}, {t_end:g}] s (sigma = {matrix[i, j]:.3f}); dropping "
                    f"{labels[j]}",
                    stacklevel=2,
                )
                dropped.add(j)
    return matrix, patterns.subset([lab for k, lab in enumerate(labels) if k not in dropped])
