"""The generalized-momentum observer and its per-joint decision and isolation.

The observer residual r = K_O/(s + K_O)·f (eqs. M1–M3 of :mod:`drake_fdi.momentum`)
estimates the fault torque itself, one component per generalized velocity, where the
energy residual r_E (eq. 16) sees only the fault's power. :class:`MomentumObserver`
computes it on any finalized continuous MultibodyPlant with nq = nv;
:class:`ObserverDiagnoser` decides (per-joint thresholds |r_i| > th_i), and isolates and
identifies by fitting r to the residuals the fault patterns (f1 resistance, f2 loss of
efficiency per actuator) would give, through the same filter — the non-negative
least-squares rule of :mod:`drake_fdi.isolation`, so the diagnosis is a
:class:`~drake_fdi.diagnosis.Diagnosis` with the same labels as the energy monitor's.
"""

import math
from dataclasses import replace

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer

from drake_fdi._deprecation import deprecated_keyword
from drake_fdi._numeric import is_valid, tracing
from drake_fdi._plant import check_actuated, check_continuous_plant
from drake_fdi._statistics import (
    accumulate_block,
    isolate_from_sums,
    num_sums,
    running_mean,
    unpack,
    update_running_mean,
)
from drake_fdi._symbolic import add_symbolic_system, invalid_time_rate, sanitized, variables
from drake_fdi._validation import (
    configured,
)
from drake_fdi.config import DEFAULT_OBSERVER_PERIOD, IsolatorConfig, ObserverConfig
from drake_fdi.detection import crossing_time
from drake_fdi.diagnosis import Diagnosis, Status
from drake_fdi.friction import DEFAULT_VELOCITY_TOLERANCE, CoulombViscousFriction
from drake_fdi.model import EnergyModel
from drake_fdi.momentum import MomentumBalance, filter_coefficients, momentum_increment
from drake_fdi.patterns import FaultPatterns

__all__ = ["MomentumObserver", "ObserverConfig", "ObserverDiagnoser", "add_momentum_observer"]


class _ObserverCore(LeafSystem):
    """Samples the plant terms every h and runs M2–M3 (see MomentumObserver)."""

    def __init__(self, balance: MomentumBalance, m: int, *, gain, sample_period):
        super().__init__()
        self._balance = balance
        self._nv, self._m = nv, m = balance.nv, m
        self._h = h = float(sample_period)
        self._alpha, self._beta = (float(c) for c in filter_coefficients(h, gain))
        nx = balance.nq + nv
        self._state = self.DeclareVectorInputPort("state", nx)
        self._integrals = self.DeclareVectorInputPort("integrals", nv + m + 1)
        # [t_last, live, g_last, interruptions, restarted, count, I_d (nv), e (nv),
        #  Φ (m), p0 (nv), Ic0 (nv), Φ0 (m), h_{k-3}, h_{k-2}, h_{k-1}, h_k (4 nv)]
        self._layout = _Layout(nv, m)
        start = np.zeros(self._layout.size)
        start[0] = -math.inf
        self._memory = self.DeclareDiscreteState(start)
        # [t_k, valid, r (nv), y (m)]: the public sample
        self._sample = self.DeclareDiscreteState(
            np.concatenate([[math.nan, 0.0], np.full(nv + m, math.nan)])
        )
        self.DeclareStateOutputPort("sample", self._sample)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, self._update)

    def _update(self, context, discrete_state):
        t = context.get_time()
        if t <= context.get_discrete_state(self._memory).value()[0]:
            return  # the initialization event and the periodic one at t0
        lay, nv, m = self._layout, self._nv, self._m
        mem = discrete_state.get_mutable_vector(self._memory).get_mutable_value()
        sample = discrete_state.get_mutable_vector(self._sample).get_mutable_value()
        x = self._state.Eval(context)
        ints = self._integrals.Eval(context)
        g = ints[-1]
        valid = is_valid(x) and g <= mem[2]
        mem[0], mem[2] = t, g
        sample[0] = t
        if not valid:
            if mem[1] > 0.5 or mem[3] == 0:
                mem[3] += 1.0
            mem[1] = 0.0
            sample[1:] = (0.0, *([math.nan] * (nv + m)))
            return
        p, ct_v, tau_g = self._balance._terms(x)
        hist = mem[lay.hist].reshape(4, nv)  # 3 past plant parts and this one (a view)
        hist[3] = ct_v + tau_g
        i_c, phi = ints[:nv], ints[nv : nv + m]
        sample[1] = 1.0
        if mem[1] < 0.5:  # (re)start: e = 0, r = 0 from here
            mem[1], mem[4], mem[5] = 1.0, t, 1.0
            mem[lay.i_d] = mem[lay.e] = mem[lay.phi] = 0.0
            mem[lay.p0], mem[lay.ic0], mem[lay.phi0] = p, i_c, phi
            sample[2:] = 0.0
        else:
            count = int(min(mem[5], 3.0))
            mem[lay.i_d] += momentum_increment(hist[3 - count :], self._h)
            e = p - mem[lay.p0] - (i_c - mem[lay.ic0]) - mem[lay.i_d]
            phi_now = phi - mem[lay.phi0]
            a, b = self._alpha, self._beta
            sample[2 : 2 + nv] = a * sample[2 : 2 + nv] + b * (e - mem[lay.e])
            sample[2 + nv :] = a * sample[2 + nv :] + b * (phi_now - mem[lay.phi])
            mem[lay.e], mem[lay.phi] = e, phi_now
            mem[5] += 1.0
        hist[:3] = hist[1:].copy()

    def health(self, context) -> dict:
        mem = context.get_discrete_state(self._memory).value()
        return {
            "live": bool(mem[1] > 0.5),
            "interruptions": int(mem[3]),
            "invalid_time": float(self._integrals.Eval(context)[-1]),
            "restarted": float(mem[4]),
        }


class _Layout:
    """Slices of the observer core's memory vector."""

    def __init__(self, nv, m):
        sizes = [
            ("i_d", nv),
            ("e", nv),
            ("phi", m),
            ("p0", nv),
            ("ic0", nv),
            ("phi0", m),
            ("hist", 4 * nv),
        ]
        at = 6
        for name, n in sizes:
            setattr(self, name, slice(at, at + n))
            at += n
        self.size = at


class MomentumObserver(Diagram):
    """Generalized-momentum observer of a MultibodyPlant (De Luca and Mattone 2003).

    .. pydrake_system::

        name: MomentumObserver
        input_ports:
        - state
        - commanded_actuation
        output_ports:
        - residual
        - pattern_residual
        - valid
        - sample

    ``state`` is the plant's state [q; v], ``commanded_actuation`` the commanded u (size
    nu), as for :class:`~drake_fdi.energy.EnergyResidual`. ``residual`` (size nv, N m
    or N) is r = K_O/(s + K_O)·f, the estimate of the generalized fault torque (eqs.
    M1–M3 of :mod:`drake_fdi.momentum`); ``pattern_residual`` (one per pattern) is what
    r_a would be for a unit fault of each pattern on its actuator (the pattern's actuator
    fault through the same filter: multiply by ``patterns.actuation_columns`` for the
    generalized torque); ``valid`` is 1 while the inputs are valid and the observer is
    live. ``sample`` is [t_k, valid, residual, pattern_residual] for
    :class:`ObserverDiagnoser`. The outputs are held between samples (state outputs).

    Internals: Bu − τ_F − Dq̇ and the patterns' unit actuator faults are integrated
    continuously by a C++ SymbolicVectorSystem (the kernels
    :meth:`MomentumBalance.supplied_torque` and :meth:`FaultPatterns.unit_faults`
    traced once); no plant call and no Python runs in derivative evaluations. A Python
    core samples every ``sample_period`` h: one plant evaluation of p, C(q, q̇)ᵀq̇ and τ_g
    (:meth:`MomentumBalance.terms`), their Adams–Moulton integral and the exact
    sampled filter (see :mod:`drake_fdi.momentum`). On the paper's arm, noise-free with
    the exact model, the observer residual equals the injected fault torque through the
    same sampled filter and stays near 0 fault-free: docs/observer.md ("Noise-free,
    exact model") has the measured figures.

    Invalid measurements (NaN, inf, |value| ≥ 1e9 in ``state`` or
    ``commanded_actuation``) never reach the plant: the integrands read them as 0 and
    integrate the invalid time beside them; while any sample interval holds invalid
    data, ``residual`` is NaN and ``valid`` 0; at the first clean sample the observer
    restarts (e = 0, r = 0 from there, as at the initial time).

    Args:
        plant: a finalized continuous MultibodyPlant with nq = nv and actuators.
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        gain: K_O (1/s).
        sample_period: h (s); K_O·h ≤ 1.
        plant_context: a context of ``plant`` with the model's parameters.
        patterns: the :class:`~drake_fdi.patterns.FaultPatterns` to filter (default f1,
            f2 per actuator, with the friction's ε).
        allow_discrete_plant: accept a plant with time_step > 0.
    """

    @deprecated_keyword("friction", "model")
    def __init__(
        self,
        plant,
        model: EnergyModel | CoulombViscousFriction,
        *,
        gain: float = 50.0,
        sample_period: float = DEFAULT_OBSERVER_PERIOD,
        plant_context=None,
        patterns: FaultPatterns | None = None,
        allow_discrete_plant: bool = False,
    ):
        super().__init__()
        ObserverConfig(gain=gain, sample_period=sample_period).validate()
        self.balance = b = MomentumBalance(plant, model, plant_context=plant_context)
        check_actuated(plant, who="MomentumObserver")
        check_continuous_plant(plant, allow_discrete=allow_discrete_plant, who="MomentumObserver")
        if patterns is None:
            tolerance = getattr(b.friction, "velocity_tolerance", DEFAULT_VELOCITY_TOLERANCE)
            patterns = FaultPatterns(plant, velocity_tolerance=tolerance)
        if not isinstance(patterns, FaultPatterns) or not patterns.matches_plant(plant):
            raise ValueError("patterns must be a FaultPatterns of plant")
        self.patterns, self.labels = patterns, patterns.labels
        self.gain, self.sample_period = float(gain), float(sample_period)
        nv, m = b.nv, len(patterns)
        x, u = variables("x", b.nq + nv), variables("u", b.nu)
        z = variables("impulse", nv + m + 1)
        with tracing():
            rates = sanitized(
                np.concatenate([b.supplied_torque(x, u), patterns.unit_faults(x, u).reshape(-1)]),
                [*x, *u],
            )
        builder = DiagramBuilder()
        _, ins, outs = add_symbolic_system(
            builder,
            "supplied_impulse",
            inputs=[("state", x), ("commanded_actuation", u)],
            outputs=[("integrals", z)],
            state=z,
            dynamics=np.concatenate([rates, [invalid_time_rate(x, u)]]),
        )
        self._core = core = builder.AddNamedSystem(
            "observer_core", _ObserverCore(b, m, gain=gain, sample_period=sample_period)
        )
        builder.Connect(outs["integrals"], core.GetInputPort("integrals"))
        state = builder.ExportInput(ins["state"], "state")
        builder.ConnectInput(state, core.GetInputPort("state"))
        builder.ExportInput(ins["commanded_actuation"], "commanded_actuation")
        demux = builder.AddNamedSystem("outputs", Demultiplexer([1, 1, nv, m]))
        builder.Connect(core.GetOutputPort("sample"), demux.get_input_port())
        builder.ExportOutput(demux.get_output_port(2), "residual")
        builder.ExportOutput(demux.get_output_port(3), "pattern_residual")
        builder.ExportOutput(demux.get_output_port(1), "valid")
        builder.ExportOutput(core.GetOutputPort("sample"), "sample")
        builder.BuildInto(self)
        self.set_name("MomentumObserver")

    def health(self, root_context) -> dict:
        """``live``, ``interruptions``, ``invalid_time``, ``restarted`` in
        ``root_context`` (as :meth:`EnergyResidual.health`).

        Args:
            root_context: the context of the whole diagram holding this block (e.g.
                ``simulator.get_context()``).
        """
        return self._core.health(self._core.GetMyContextFromRoot(root_context))


_DECISIONS = ("isolated", "magnitude", "best_fit")


class ObserverDiagnoser(LeafSystem):
    """Per-joint detection, isolation and identification from a MomentumObserver.

    .. pydrake_system::

        name: ObserverDiagnoser
        input_ports:
        - sample
        output_ports:
        - detected
        - detection_time
        - status
        - isolated
        - magnitude
        - best_fit
        - fit_quality

    Detection: the first sample with |r_i| > th_i on some joint i; the instant is
    located on the margin max_i(|r_i|/th_i) − 1 by :func:`~drake_fdi.detection.
    crossing_time` (interpolation between the observer's samples). Isolation over the
    samples in (t_F, t_F + horizon]: each joint's r_i/th_i against the patterns' residuals
    B_ia y_j/th_i (joints weighted by their thresholds), reduced by the streaming sums
    and the non-negative least-squares rule of :mod:`drake_fdi.isolation`; magnitudes
    are the fitted K (fraction for f2, N m for f1). ``status`` is a
    :class:`~drake_fdi.diagnosis.Status` value. The samples are read one observer
    period late (Drake updates both at the same instants from the previous state), with
    their own times, so the located instant is not delayed.

    Args:
        observer: the :class:`MomentumObserver` whose ``sample`` this reads.
        config: an :class:`ObserverConfig` (its thresholds; gain and period are the
            observer's).
        rule: the isolation rule (:class:`~drake_fdi.config.IsolatorConfig`: horizon,
            correlation threshold, significance, fit threshold, noise window), the energy
            isolator's; default its defaults.
        **options: fields of :class:`ObserverConfig` overriding ``config``'s.
    """

    def __init__(
        self,
        observer: MomentumObserver,
        config: ObserverConfig | None = None,
        *,
        rule: IsolatorConfig | None = None,
        **options,
    ):
        super().__init__()
        if not isinstance(observer, MomentumObserver):
            raise ValueError(f"observer must be a MomentumObserver, got {type(observer).__name__}")
        config = configured(ObserverConfig, config, options, who="ObserverDiagnoser")
        rule = configured(IsolatorConfig, rule, {}, who="ObserverDiagnoser: rule")
        for name in ("gain", "sample_period"):
            if name in options and getattr(config, name) != getattr(observer, name):
                raise ValueError(
                    f"ObserverDiagnoser: {name} is the observer's ({getattr(observer, name)!r}), "
                    f"got {options[name]!r}"
                )
        config = replace(config, gain=observer.gain, sample_period=observer.sample_period)
        if config.follows_motion:
            raise ValueError(
                "ObserverDiagnoser: speed_gains and torque_gains (a band that follows the "
                "motion) need the sampled monitor (MonitorConfig(implementation='sampled'))"
            )
        nv, m = observer.balance.nv, len(observer.labels)
        self.config, self.labels = config, observer.labels
        self._nv, self._m = nv, m
        self._inverse_threshold = 1.0 / config.thresholds(nv)
        self._columns = observer.patterns.actuation_columns * self._inverse_threshold[:, None]
        self.rule = rule
        self._rule = dict(
            rule.rule(parsimony=config.parsimony),
            single="least_squares",
            upper=observer.patterns.upper_bounds,
        )
        self._input = self.DeclareVectorInputPort("sample", 2 + nv + m)
        self._alpha = float(filter_coefficients(observer.sample_period, observer.gain)[0])
        # [t, margin] of the last three valid samples; [t_F, done, t_last, decay];
        # [y; r] of the last valid sample, then (after t_F) at the last sample before t_F
        self._history = self.DeclareDiscreteState(np.full(6, math.nan))
        self._flags = self.DeclareDiscreteState(np.array([math.nan, 0.0, -math.inf, 1.0]))
        self._reference = self.DeclareDiscreteState(np.zeros(m + nv))
        # the running mean of (r_i/th_i)² before t_F: [Σ λ^k mean_i, Σ λ^k]
        self._noise = self.DeclareDiscreteState(np.zeros(2))
        self._lambda = (
            math.exp(-observer.sample_period / rule.noise_window) if rule.noise_window > 0 else None
        )
        self._sums = self.DeclareDiscreteState(np.zeros(num_sums(m)))
        self._detected = self.DeclareDiscreteState(1)
        self._time = self.DeclareDiscreteState(np.array([math.nan]))
        self._status = self.DeclareDiscreteState(np.array([float(Status.NO_FAULT)]))
        self._groups = {name: self.DeclareDiscreteState(m) for name in _DECISIONS}
        self._quality = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("detected", self._detected)
        self.DeclareStateOutputPort("detection_time", self._time)
        self.DeclareStateOutputPort("status", self._status)
        for name, group in self._groups.items():
            self.DeclareStateOutputPort(name, group)
        self.DeclareStateOutputPort("fit_quality", self._quality)
        self.DeclarePeriodicDiscreteUpdateEvent(observer.sample_period, 0.0, self._update)
        self._horizon = rule.horizon

    def _update(self, context, discrete_state):
        sample = self._input.Eval(context)
        t_k, valid = sample[0], sample[1]
        flags = context.get_discrete_state(self._flags).value().copy()
        if not t_k > flags[2] or flags[1] > 0.5:  # no new sample, or finished
            return
        flags[2] = t_k
        discrete_state.get_mutable_vector(self._flags).SetFromVector(flags)
        if valid < 0.5:
            return
        nv = self._nv
        r = sample[2 : 2 + nv] * self._inverse_threshold
        y = sample[2 + nv :]
        t_f = flags[0]
        if not math.isfinite(t_f):
            history = context.get_discrete_state(self._history).value()
            margin = float(np.max(np.abs(r))) - 1.0
            history = np.concatenate([history[2:], [t_k, margin]])
            discrete_state.get_mutable_vector(self._history).SetFromVector(history)
            if margin <= 0.0:
                reference = discrete_state.get_mutable_vector(self._reference)
                reference.SetFromVector(np.concatenate([y, r]))
                if self._lambda is not None:
                    lam = self._lambda
                    acc = discrete_state.get_mutable_vector(self._noise).get_mutable_value()
                    update_running_mean(acc, (r @ r) / nv, lam)
                return
            times, margins = history[0::2], history[1::2]
            known = np.isfinite(times)
            t_f = crossing_time(times[known], margins[known]) if known.sum() > 1 else t_k
            flags[0] = t_f
            discrete_state.get_mutable_vector(self._flags).SetFromVector(flags)
            discrete_state.get_mutable_vector(self._detected).SetFromVector([1.0])
            discrete_state.get_mutable_vector(self._time).SetFromVector([t_f])
            discrete_state.get_mutable_vector(self._status).SetFromVector([float(Status.ISOLATING)])
        # Residual and patterns as responses to what acts after t_F: each minus the free
        # response of its filter state at the last sample before t_F (the filter is
        # linear), so that a fault that started before t_F is matched by patterns that
        # start at t_F.
        flags[3] *= self._alpha
        reference = context.get_discrete_state(self._reference).value()
        y = y - flags[3] * reference[: self._m]
        r = r - flags[3] * reference[self._m :]
        discrete_state.get_mutable_vector(self._flags).SetFromVector(flags)
        sums = context.get_discrete_state(self._sums).value().copy()
        accumulate_block(sums, r, self._columns * y)
        discrete_state.get_mutable_vector(self._sums).SetFromVector(sums)
        final = t_k >= t_f + self._horizon - 1e-9
        if final:
            flags[1] = 1.0
            discrete_state.get_mutable_vector(self._flags).SetFromVector(flags)
            decision = isolate_from_sums(
                *unpack(sums, self._m), final=True, noise=self._noise_level(context), **self._rule
            )
            discrete_state.get_mutable_vector(self._status).SetFromVector([float(decision.status)])
            for name in _DECISIONS:
                value = getattr(decision, name)
                discrete_state.get_mutable_vector(self._groups[name]).SetFromVector(
                    np.asarray(value, dtype=float)
                )
            discrete_state.get_mutable_vector(self._quality).SetFromVector([decision.fit_quality])

    def _noise_level(self, context) -> float:
        return running_mean(context.get_discrete_state(self._noise).value())

    def diagnose(self, root_context) -> Diagnosis:
        """The verdict in ``root_context`` (the whole diagram's), partial if the horizon
        has not ended (the final rule on the samples seen).

        Args:
            root_context: the context of the whole diagram holding this block (e.g.
                ``simulator.get_context()``).
        """
        context = self.GetMyContextFromRoot(root_context)
        flags = context.get_discrete_state(self._flags).value()
        common = dict(
            horizon=self._horizon,
            labels=tuple(self.labels),
            bounds=tuple(map(float, self._rule["upper"])),
        )
        t_f = flags[0]
        if not math.isfinite(t_f):
            return Diagnosis(status=Status.NO_FAULT, **common)
        sums = context.get_discrete_state(self._sums).value()
        d = isolate_from_sums(
            *unpack(sums, self._m), final=True, noise=self._noise_level(context), **self._rule
        )
        done = flags[1] > 0.5
        if done:
            status = Status(int(context.get_discrete_state(self._status).GetAtIndex(0)))
        else:
            status = d.status
        return Diagnosis(
            detection_time=float(t_f),
            status=status,
            partial=not done,
            seen=self._horizon if done else float(max(0.0, flags[2] - t_f)),
            correlation=tuple(map(float, d.sigma)),
            isolated=tuple(map(bool, d.isolated)),
            magnitude=tuple(map(float, d.magnitude)),
            best_fit=tuple(map(float, d.best_fit)),
            fit_quality=float(d.fit_quality),
            **common,
        )


@deprecated_keyword("friction", "model")
def add_momentum_observer(
    builder,
    plant,
    model: EnergyModel | CoulombViscousFriction,
    *,
    state,
    commanded_actuation,
    config: ObserverConfig | None = None,
    rule: IsolatorConfig | None = None,
    plant_context=None,
    allow_discrete_plant: bool = False,
):
    """Adds a :class:`MomentumObserver` and its :class:`ObserverDiagnoser` to
    ``builder``, wired to ``state`` and ``commanded_actuation`` (output ports); returns
    (observer, diagnoser).

    Args:
        builder: the DiagramBuilder holding ``plant``; the blocks are added as
            ``"momentum_observer"`` and ``"observer_diagnoser"``.
        plant: as for :class:`MomentumObserver`.
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        state: the output port of [q; v] the observer reads (the plant's, or measured).
        commanded_actuation: the output port of the commanded u (size nu).
        config: the :class:`ObserverConfig` (gain, sample period, thresholds),
            validated; None: its defaults.
        rule: the isolation rule, as for :class:`ObserverDiagnoser`; None: the
            :class:`~drake_fdi.config.IsolatorConfig` defaults.
        plant_context: as for :class:`MomentumObserver`.
        allow_discrete_plant: as for :class:`MomentumObserver`.
    """
    config = configured(ObserverConfig, config, {}, who="add_momentum_observer")
    observer = builder.AddNamedSystem(
        "momentum_observer",
        MomentumObserver(
            plant,
            model,
            gain=config.gain,
            sample_period=config.sample_period,
            plant_context=plant_context,
            allow_discrete_plant=allow_discrete_plant,
        ),
    )
    diagnoser = builder.AddNamedSystem(
        "observer_diagnoser", ObserverDiagnoser(observer, config, rule=rule)
    )
    builder.Connect(state, observer.GetInputPort("state"))
    builder.Connect(commanded_actuation, observer.GetInputPort("commanded_actuation"))
    builder.Connect(observer.GetOutputPort("sample"), diagnoser.GetInputPort("sample"))
    return observer, diagnoser
