"""Fault isolation and identification, paper eqs. (20)–(25) and Remark 2.

After the detection instant t_F, the residual's evolution is compared with the fault
energy patterns e_j(t) = ∫_{t_F}^{t} q̇ᵀB f_j dξ of unit magnitude (21)–(22) of
:class:`~drake_fdi.patterns.FaultPatterns`: the correlation coefficient (23) tells which
pattern the fault follows; the magnitude is the ratio of sums (24) for one pattern, least
squares (25) for several, while isolating, and the least squares (25) at the end of the
horizon (see the decision below).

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
``fit_threshold`` of ‖Δr‖² (uncentred R²); otherwise the fault is *unknown*, and the
best fit and its R² are still reported (``best_fit``, ``fit_quality``). The isolated
magnitudes are the least squares (25) over the isolated set (for one pattern too: the
paper's (24), a ratio of sums, carries the whole noise of the increments in its numerator,
and under realistic sensing gave a negative K for an isolated loss of efficiency). While
isolating (before the horizon ends) the outputs follow the paper's rule
live: isolated = σ > th1, magnitudes by (24)/(25) over those; ``best_fit`` and
``fit_quality`` are 0 until the fit at the end. σ is always reported. The
statistics are the pure functions of :mod:`drake_fdi._statistics`.
"""

import math
import warnings

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer

from drake_fdi._numeric import is_valid, tracing
from drake_fdi._plant import check_actuated, check_plant_nq_equals_nv
from drake_fdi._statistics import (
    accumulate,
    correlations_from_sums,
    isolate_from_sums,
    num_sums,
    running_mean,
    sample_signals,
    sums_of,
    unpack,
    update_running_mean,
)
from drake_fdi._symbolic import add_symbolic_system, invalid_time_rate, sanitized, variables
from drake_fdi._validation import (
    as_log,
    check_choice,
    check_finite,
    check_finite_positive,
    configured,
)
from drake_fdi._window import DEFAULT_SAMPLE_PERIOD
from drake_fdi.config import _COMPARISONS, IsolatorConfig
from drake_fdi.diagnosis import Diagnosis, Status
from drake_fdi.patterns import FaultPatterns

__all__ = ["FaultIsolator", "IsolatorConfig", "isolability"]
_OUTPUTS = ("correlation", "isolated", "magnitude", "status", "best_fit", "fit_quality")


class _IsolatorCore(LeafSystem):
    """Samples W and the pattern energies after t_F and keeps the streaming sums."""

    def __init__(self, m, config: IsolatorConfig, upper):
        super().__init__()
        self._m = m
        self._config = config
        self._rule = dict(config.rule(), upper=np.asarray(upper, dtype=float))
        self._increments = config.comparison == "increments"
        # [∫ unit pattern powers (m), invalid time]
        self._patterns = self.DeclareVectorInputPort("pattern_energy", m + 1)
        self._energy = self.DeclareVectorInputPort("fault_energy", 1)
        self._t_f = self.DeclareVectorInputPort("detection_time", 1)
        nan = math.nan
        # [t, W, P...] of the last two valid samples (a sampled detector latches t_F up to
        # a sample late); [invalid time g at the last sample, gap]
        # (gap = 1: invalid data since the last valid sample); [done, W_F, P_F...] at t_F
        # (done: -1 not started, 0 isolating, 1 finished); the streaming sums.
        self._prev = self.DeclareDiscreteState(np.full(2 * (m + 2), nan))  # last two
        self._gap = self.DeclareDiscreteState(np.zeros(2))
        self._base = self.DeclareDiscreteState(np.concatenate([[-1.0], np.zeros(m + 1)]))
        self._sums = self.DeclareDiscreteState(np.zeros(num_sums(m)))
        # the running mean of Δr² before t_F: [Σ λ^k Δr², Σ λ^k]
        self._noise = self.DeclareDiscreteState(np.zeros(2))
        self._lambda = (
            math.exp(-config.sample_period / config.noise_window)
            if config.noise_window > 0 and self._increments
            else None
        )
        self._groups = {
            name: self.DeclareDiscreteState(np.zeros(1 if name in ("status", "fit_quality") else m))
            for name in _OUTPUTS
        }
        for name, group in self._groups.items():
            self.DeclareStateOutputPort(name, group)
        self.DeclarePeriodicDiscreteUpdateEvent(config.sample_period, 0.0, self._update)

    def _update(self, context, discrete_state):
        base = context.get_discrete_state(self._base).value()
        if base[0] > 0.5:  # finished
            return
        t = context.get_time()
        t_f = self._t_f.Eval(context)[0]
        patterns = self._patterns.Eval(context)
        now = np.concatenate([[t, self._energy.Eval(context)[0]], patterns[:-1]])
        history = context.get_discrete_state(self._prev).value()
        size = len(now)
        prev, prev2 = history[:size], history[size:]
        g_prev, gap = context.get_discrete_state(self._gap).value()
        g = patterns[-1]
        # Invalid data since the last sample (or a NaN residual): skip this interval, and
        # re-reference at the next valid sample, so that W and the patterns both exclude
        # the stretch the residual could not observe.
        if g > g_prev or not is_valid(now):
            discrete_state.get_mutable_vector(self._gap).SetFromVector([g, 1.0])
            return
        discrete_state.get_mutable_vector(self._gap).SetFromVector([g, 0.0])
        discrete_state.get_mutable_vector(self._prev).SetFromVector(np.concatenate([now, prev]))
        if not math.isfinite(t_f) or t < t_f:
            if self._lambda is not None and gap < 0.5 and math.isfinite(prev[1]):
                lam = self._lambda
                acc = discrete_state.get_mutable_vector(self._noise).get_mutable_value()
                update_running_mean(acc, (now[1] - prev[1]) ** 2, lam)
            return
        samples = [now]
        if base[0] < -0.5:  # first sample after the detection: the values at t_F
            at_f = now[1:]
            if gap < 0.5 and math.isfinite(prev[0]) and prev[0] <= t_f < t:
                at_f = prev[1:] + (t_f - prev[0]) / (t - prev[0]) * (now[1:] - prev[1:])
            elif gap < 0.5 and math.isfinite(prev2[0]) and prev2[0] <= t_f < prev[0]:
                # t_F fell before the last sample (decided a sample late): two increments
                at_f = prev2[1:] + (t_f - prev2[0]) / (prev[0] - prev2[0]) * (prev[1:] - prev2[1:])
                samples = [prev, now]
            base = np.concatenate([[0.0], at_f])
            prev = np.concatenate([[t_f], at_f])
        elif gap > 0.5:  # resume after invalid data: shift the reference past the gap
            base = np.concatenate([[base[0]], base[1:] + now[1:] - prev[1:]])
            discrete_state.get_mutable_vector(self._base).SetFromVector(base)
            return
        sums = context.get_discrete_state(self._sums).value().copy()
        for sample in samples:
            ref = prev[1:] if self._increments else base[1:]
            accumulate(sums, sample[1] - ref[0], sample[2:] - ref[1:])
            prev = sample
        final = t >= t_f + self._config.horizon - 1e-9
        decision = isolate_from_sums(
            *unpack(sums, self._m), final=final, noise=self._noise_level(context), **self._rule
        )
        if final:
            base = base.copy()
            base[0] = 1.0
        discrete_state.get_mutable_vector(self._base).SetFromVector(base)
        discrete_state.get_mutable_vector(self._sums).SetFromVector(sums)
        values = dict(
            zip(
                _OUTPUTS,
                (
                    decision.sigma,
                    decision.isolated.astype(float),
                    decision.magnitude,
                    [float(decision.status)],
                    decision.best_fit,
                    [decision.fit_quality],
                ),
                strict=True,
            )
        )
        for name, value in values.items():
            discrete_state.get_mutable_vector(self._groups[name]).SetFromVector(value)

    def _noise_level(self, context) -> float:
        estimate = running_mean(context.get_discrete_state(self._noise).value())
        return max(estimate, self._config.noise_floor)

    def diagnose(self, context, labels) -> Diagnosis:
        """The diagnosis from this core's ``context`` (see FaultIsolator.diagnose)."""
        t_f = self._t_f.Eval(context)[0]
        common = dict(
            horizon=self._config.horizon,
            labels=tuple(labels),
            bounds=tuple(map(float, self._rule["upper"])),
        )
        if not math.isfinite(t_f):
            return Diagnosis(status=Status.NO_FAULT, **common)
        base = context.get_discrete_state(self._base).value()
        sums = context.get_discrete_state(self._sums).value()
        if base[0] > 0.5:
            get = {name: context.get_discrete_state(g).value() for name, g in self._groups.items()}
            decision = (
                get["correlation"],
                get["isolated"] > 0.5,
                get["magnitude"],
                Status(int(get["status"][0])),
                get["best_fit"],
                get["fit_quality"][0],
            )
            partial, seen = False, self._config.horizon
        else:  # the run ended inside the horizon: the final rule on what was seen
            decision = isolate_from_sums(
                *unpack(sums, self._m), final=True, noise=self._noise_level(context), **self._rule
            )
            last = context.get_discrete_state(self._prev).value()[0]  # the last sample's t
            partial, seen = True, float(max(0.0, last - t_f)) if math.isfinite(last) else 0.0
        sigma, isolated, magnitude, status, best_fit, fit_quality = decision
        return Diagnosis(
            detection_time=float(t_f),
            status=Status(status),
            partial=partial,
            seen=seen,
            correlation=tuple(map(float, sigma)),
            isolated=tuple(map(bool, isolated)),
            magnitude=tuple(map(float, magnitude)),
            best_fit=tuple(map(float, best_fit)),
            fit_quality=float(fit_quality),
            **common,
        )


class FaultIsolator(Diagram):
    """Correlation-based isolation and identification of actuator faults (eqs. 20–25).

    .. pydrake_system::

        name: FaultIsolator
        input_ports:
        - state
        - commanded_actuation
        - fault_energy
        - detection_time
        output_ports:
        - correlation
        - isolated
        - magnitude
        - status
        - best_fit
        - fit_quality
        - pattern_energy

    Inputs: the plant's ``state``, the ``commanded_actuation`` u, ``fault_energy`` W(t)
    from :class:`~drake_fdi.energy.EnergyResidual` and ``detection_time`` t_F from
    :class:`~drake_fdi.detection.FaultDetector` (NaN until a detection).

    The unit pattern energies ∫ q̇ᵀB f_j dξ are continuous states of a C++
    SymbolicVectorSystem (the kernel :meth:`FaultPatterns.powers` traced once); a
    Python core samples them and W every ``sample_period`` over (t_F, t_F + horizon],
    the first sample referred to the values at t_F, and reduces them by streaming sums
    (no buffer that grows with time). See :mod:`drake_fdi.isolation` for the
    comparison (increments) and the decision rule. Invalid measurements (NaN, inf or
    absurd values in ``state`` or ``commanded_actuation``, or a NaN ``fault_energy``)
    are read as 0 by the pattern integrals in C++, and the sample intervals that touch
    them are skipped: residual and patterns are compared on the valid data only.

    Outputs (state output ports, one entry per pattern in ``patterns.labels`` order):
    ``correlation`` σ (23), live while isolating and final after the horizon;
    ``isolated`` 0/1; ``magnitude`` K_F (while isolating (24) for one isolated pattern,
    (25) for several; at the end of the horizon (25); 0 for the rest); ``status`` a
    :class:`~drake_fdi.diagnosis.Status` value (0 no fault, 1 isolating, 2 isolated,
    3 unknown fault); ``best_fit`` the non-negative least-squares magnitudes over all
    patterns and ``fit_quality`` their uncentred R² (size 1), what the monitor thinks
    also when it says *unknown*; ``pattern_energy`` the unit pattern energies
    ∫₀ᵗ q̇ᵀB f_j dξ (continuous, for logs and figures: e_j of eq. 21 is its increase
    since t_F). :meth:`diagnose` reads all
    of it, for a finished or an unfinished horizon.

    Args:
        plant: the monitor's finalized MultibodyPlant.
        patterns: a :class:`~drake_fdi.patterns.FaultPatterns` of ``plant``.
        config: an :class:`IsolatorConfig` (default: its defaults).
        **options: fields of :class:`IsolatorConfig` overriding ``config``'s.
    """

    def __init__(
        self, plant, patterns: FaultPatterns, config: IsolatorConfig | None = None, **options
    ):
        super().__init__()
        check_plant_nq_equals_nv(plant)
        check_actuated(plant, who="FaultIsolator")
        if not isinstance(patterns, FaultPatterns):
            raise ValueError(f"patterns must be a FaultPatterns, got {type(patterns).__name__}")
        if len(patterns) == 0:
            raise ValueError("patterns must hold at least one pattern")
        if not patterns.matches_plant(plant):
            raise ValueError("patterns were made for a plant of other sizes than plant")
        config = configured(IsolatorConfig, config, options, who="FaultIsolator")
        self.config = config
        self.patterns = patterns
        self.labels = patterns.labels
        self.horizon = config.horizon
        m = len(patterns)
        nx = plant.num_positions() + plant.num_velocities()
        x, u, p = variables("x", nx), variables("u", plant.num_actuators()), variables("e", m + 1)
        with tracing():
            powers = sanitized(patterns.powers(x, u), [*x, *u])
        builder = DiagramBuilder()
        _, ins, outs = add_symbolic_system(
            builder,
            "pattern_powers",
            inputs=[("state", x), ("commanded_actuation", u)],
            outputs=[("pattern_energy", p)],
            state=p,
            dynamics=np.concatenate([powers, [invalid_time_rate(x, u)]]),
        )
        self._core = builder.AddNamedSystem(
            "isolator_core", _IsolatorCore(m, config, patterns.upper_bounds)
        )
        builder.Connect(outs["pattern_energy"], self._core.GetInputPort("pattern_energy"))
        # The exported pattern energies, without the invalid time.
        public = builder.AddNamedSystem("pattern_energy", Demultiplexer([m, 1]))
        builder.Connect(outs["pattern_energy"], public.get_input_port())
        builder.ExportInput(ins["state"], "state")
        builder.ExportInput(ins["commanded_actuation"], "commanded_actuation")
        builder.ExportInput(self._core.GetInputPort("fault_energy"), "fault_energy")
        builder.ExportInput(self._core.GetInputPort("detection_time"), "detection_time")
        for name in _OUTPUTS:
            builder.ExportOutput(self._core.GetOutputPort(name), name)
        builder.ExportOutput(public.get_output_port(0), "pattern_energy")
        builder.BuildInto(self)
        self.set_name("FaultIsolator")

    def diagnose(self, root_context) -> Diagnosis:
        """The isolator's verdict in ``root_context`` (the context of the whole diagram,
        e.g. ``simulator.get_context()``).

        After the horizon: the final outputs. Before it (the run stopped early): the
        final rule applied to the sums seen so far, marked ``partial``.

        Args:
            root_context: the context of the whole diagram holding this block (e.g.
                ``simulator.get_context()``).
        """
        context = self._core.GetMyContextFromRoot(root_context)
        return self._core.diagnose(context, self.labels)


# --- isolability (Remark 2) ------------------------------------------------------------


def isolability(
    result_or_logs,
    patterns: FaultPatterns,
    *,
    t_start: float,
    t_end: float,
    similarity: float = 0.95,
    sample_period: float = DEFAULT_SAMPLE_PERIOD,
    comparison: str = "increments",
):
    """Pairwise pattern correlations on a fault-free run, and the truncated set (Remark 2).

    Args:
        result_or_logs: a SimulationResult (uses ``q``, ``v``, ``commanded_actuation``)
            or a tuple (t, x, u) of arrays.
        patterns: the pattern set.
        t_start, t_end: the isolation interval (t_F, t_F + T_F) to test.
        similarity: |σ| above which two patterns are not distinguishable, in (0, 1].
        sample_period, comparison: as in :class:`IsolatorConfig`.

    Returns:
        (matrix (m, m) of σ between patterns, truncated FaultPatterns): for each pair
        above ``similarity`` the later pattern is dropped, and a warning is issued.
    """
    similarity = check_finite("similarity", similarity)
    if not 0.0 < similarity <= 1.0:
        raise ValueError(f"similarity must be in (0, 1], got {similarity!r}")
    if not t_end > t_start:
        raise ValueError(f"t_end must be > t_start ({t_start!r}), got {t_end!r}")
    check_choice("comparison", comparison, _COMPARISONS)
    sample_period = check_finite_positive("sample_period", sample_period)
    if hasattr(result_or_logs, "time"):
        r = result_or_logs
        t, x, u = r.time, np.hstack([r["q"], r["v"]]), r["commanded_actuation"]
    else:
        t, x, u = result_or_logs
    t, x, u = as_log(t, x, u, nx=patterns.nq + patterns.nv, nu=patterns.nu)
    if not t[0] <= t_start < t[-1]:
        raise ValueError(
            f"t_start must lie in the log's span [{t[0]:g}, {t[-1]:g}) s, got {t_start!r}"
        )
    e = patterns.energies(t, x, u)
    _, samples = sample_signals(
        t,
        np.zeros(len(t)),
        e,
        t_f=t_start,
        horizon=t_end - t_start,
        sample_period=sample_period,
        comparison=comparison,
    )
    if len(samples) < 3:
        raise ValueError(
            f"the interval [{t_start:g}, {min(t_end, t[-1]):g}] s holds {len(samples)} "
            f"sample(s) of sample_period = {sample_period:g} s; correlations need >= 3"
        )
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
