r"""The sampled monitor as a Drake block: samples collected in C++, decided in batches.

:class:`SampledMonitor` takes the monitored ``state`` [q; q̇] and ``commanded_actuation``
u, samples them every ``sample_period`` h (1/1024 s by default, or the sensors' period)
and runs :class:`~drake_fdi.kernel.MonitorKernel` — the computation
:func:`~drake_fdi.offline.analyze_log` and the live monitor run too — on every batch of
N = ``batch_period``/h samples::

    [x; u] ─► ZeroOrderHold(h, N·n) ◄─┐   the last N samples (newest first), shifted in
                 │     └─ Demux ─ Mux ┘   by a C++ loop: one discrete update per sample
                 ▼
            monitor core (Python, every batch_period): the kernel on the batch

No Python of the monitor runs in derivative evaluations (by default only the supplied
energy's C++ integrand does, see below), and none runs per sample: per sample, one C++
``ZeroOrderHold`` update; per batch, one Python event. The kernel
keeps its whole state in the core's discrete state, so the block is an ordinary Drake
system (any number of contexts, simulations restarted from a context). Its outputs are
state outputs (held between batches; a logger reads them without running Python). By
default (``MonitorConfig.supplied_energy="continuous"``) the supplied energy
∫q̇ᵀ(Bu − τ_F − Dq̇) is integrated in C++ by the simulator (exact to its accuracy, at one
C++ evaluation per derivative evaluation: ``benchmarks/monitor_overhead.py`` times it,
variant ``sampled`` against ``sampled_on_samples``) and collected with the samples;
with ``supplied_energy="samples"`` it is the trapezoid of the samples, as offline.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer, Multiplexer, ZeroOrderHold

from drake_fdi._numeric import tracing
from drake_fdi._plant import check_actuated, check_continuous_plant
from drake_fdi._symbolic import add_symbolic_system, sanitized, variables
from drake_fdi._validation import check_choice, check_finite_positive
from drake_fdi.config import MonitorConfig
from drake_fdi.diagnosis import Diagnosis
from drake_fdi.kernel import MonitorKernel, ThresholdModel

__all__ = ["READ_PERIOD", "MonitorFeed", "SampledMonitor"]

_SUPPLIED = ("samples", "continuous")

#: How often (s of simulated time) a simulation reads the log feeding its monitor, at
#: least: larger batches amortize numpy's per-call cost (the kernel's cost per sample on
#: the Panda: ``benchmarks/results/live_latency.json["medians"]["kernel_16_us"]``
#: in batches of 16, ``benchmarks/results/live_latency.json["medians"]["kernel_256_us"]``
#: in batches of 256; docs/live.md#speed).
READ_PERIOD = 0.25


class _Core(LeafSystem):
    """Runs the kernel on each batch of the ring; holds the kernel's state and outputs."""

    def __init__(self, kernel: MonitorKernel, *, n, batch, h, continuous):
        super().__init__()
        self._kernel, self._n, self._batch, self._h = kernel, n, batch, h
        self._nx, self._nu = kernel.nx, kernel.nu
        self._continuous = continuous
        self._ring = self.DeclareVectorInputPort("ring", n * batch)
        self._sample = self.DeclareVectorInputPort("sample", n)
        self._state = self.DeclareDiscreteState(kernel.initial_state())
        sizes = kernel.output_sizes()
        self._outputs = self.DeclareDiscreteState(kernel.outputs(kernel.initial_state()))
        self.DeclareStateOutputPort("signals", self._outputs)
        self.output_sizes = sizes
        self.DeclarePeriodicDiscreteUpdateEvent(batch * h, batch * h, self._update)

    def _pending(self, context, state):
        """The samples not yet fed: the ring's (oldest first) and the current one."""
        t = context.get_time()
        rows = self._ring.Eval(context).reshape(self._batch, self._n)[::-1]
        times = t - self._h * np.arange(self._batch, 0, -1)
        last = self._kernel.last_time(state)
        new = times > last + 0.5 * self._h
        samples = np.vstack([rows[new], self._sample.Eval(context)[None, :]])
        return np.concatenate([times[new], [t]]), samples

    def _feed(self, state, times, samples):
        nx, nu = self._nx, self._nu
        supplied = samples[:, nx + nu] if self._continuous else None
        self._kernel.update(
            state, times, samples[:, :nx], samples[:, nx : nx + nu], supplied_energy=supplied
        )

    def _update(self, context, discrete_state):
        state = discrete_state.get_mutable_vector(self._state).get_mutable_value()
        times, samples = self._pending(context, state)
        self._feed(state, times, samples)
        discrete_state.get_mutable_vector(self._outputs).SetFromVector(self._kernel.outputs(state))

    def final_state(self, context) -> np.ndarray:
        """The kernel's state with the samples since the last batch fed too (a copy:
        the context is left as it is), for the verdict at the end of a run."""
        state = context.get_discrete_state(self._state).value().copy()
        t = context.get_time()
        last = self._kernel.last_time(state)
        if t > last + 0.5 * self._h:
            # the ring holds the samples up to the last sampling instant before t
            rows = self._ring.Eval(context).reshape(self._batch, self._n)[::-1]
            k = math.floor(t / self._h + 1e-9)
            times = self._h * np.arange(k - self._batch + 1, k + 1)
            new = times > last + 0.5 * self._h
            if new.any():
                self._feed(state, times[new], rows[new])
        return state


class SampledMonitor(Diagram):
    """The energy monitor (and the momentum observer) of a MultibodyPlant, on samples.

    .. pydrake_system::

        name: SampledMonitor
        input_ports:
        - state
        - commanded_actuation
        output_ports:
        - fault_energy
        - residual
        - threshold
        - valid
        - detected
        - detection_time
        - correlation
        - isolated
        - magnitude
        - status
        - best_fit
        - fit_quality
        - pattern_energy
        - observer_residual (with the observer)
        - observer_valid (with the observer)
        - observer_detected (with the observer)
        - observer_detection_time (with the observer)
        - observer_status (with the observer)
        - signals

    ``state`` is [q; q̇] (or its measurement), ``commanded_actuation`` the controller's
    u. The outputs are those of the continuous chain (:class:`~drake_fdi.energy.
    EnergyResidual` W (15) and r_E (16), :class:`~drake_fdi.threshold.EnergyThreshold`
    th (18–19), :class:`~drake_fdi.detection.FaultDetector` (17),
    :class:`~drake_fdi.isolation.FaultIsolator` (20–25), the observer's (M1–M3)), held at
    their values at the last decision instant of the last batch; ``signals`` is all of
    them in one vector (one logger for the whole monitor). :meth:`diagnose` gives the
    verdict, including the samples since the last batch.

    Args:
        plant: the monitored finalized continuous MultibodyPlant (nq = nv, actuators).
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        config: the :class:`~drake_fdi.monitor.MonitorConfig` (its ``sample_period``,
            ``batch_period`` and ``supplied_energy`` set the sampling).
        threshold: a :class:`~drake_fdi.kernel.ThresholdModel` instead of the config's
            floor and bounds (e.g. a calibrated band).
        plant_context: a context of ``plant`` with the model's parameters.
        sample_period: h (s); default ``config.sample_period`` (1/1024 s).
    """

    def __init__(
        self,
        plant,
        model,
        *,
        config=None,
        threshold: ThresholdModel | None = None,
        plant_context=None,
        sample_period: float | None = None,
    ):
        super().__init__()
        from drake_fdi._validation import configured

        config = configured(MonitorConfig, config, {}, who="SampledMonitor")
        check_actuated(plant, who="SampledMonitor")
        check_continuous_plant(
            plant, allow_discrete=config.allow_discrete_plant, who="SampledMonitor"
        )
        h = check_finite_positive(
            "sample_period", config.sample_period if sample_period is None else sample_period
        )
        batch = round(config.batch_period / h)
        if batch < 1 or abs(batch * h - config.batch_period) > 1e-9 * config.batch_period:
            raise ValueError(
                f"batch_period must be a multiple of the sample period ({h!r} s), got "
                f"{config.batch_period!r} s"
            )
        check_choice("supplied_energy", config.supplied_energy, _SUPPLIED)
        self.kernel = kernel = MonitorKernel(
            plant,
            model,
            config=config,
            threshold=threshold,
            plant_context=plant_context,
            sample_period=h,
        )
        self.config, self.sample_period, self.batch = config, h, batch
        self.labels = list(kernel.labels) if kernel.m else []
        nx, nu = kernel.nx, kernel.nu
        continuous = config.supplied_energy == "continuous"
        n = nx + nu + (1 if continuous else 0)
        builder = DiagramBuilder()
        parts = [nx, nu] + ([1] if continuous else [])
        mux = builder.AddNamedSystem("sample", Multiplexer(parts))
        state = builder.ExportInput(mux.get_input_port(0), "state")
        actuation = builder.ExportInput(mux.get_input_port(1), "commanded_actuation")
        if continuous:
            ins, energy = _add_supplied_energy(builder, kernel)
            builder.ConnectInput(state, ins["state"])
            builder.ConnectInput(actuation, ins["commanded_actuation"])
            builder.Connect(energy, mux.get_input_port(2))
        ring = builder.AddNamedSystem("ring", ZeroOrderHold(h, n * batch))
        self._core = core = builder.AddNamedSystem(
            "monitor_core", _Core(kernel, n=n, batch=batch, h=h, continuous=continuous)
        )
        if batch > 1:
            keep = builder.AddNamedSystem("ring_shift", Demultiplexer([n * (batch - 1), n]))
            shift = builder.AddNamedSystem("ring_input", Multiplexer([n, n * (batch - 1)]))
            builder.Connect(ring.get_output_port(), keep.get_input_port())
            builder.Connect(mux.get_output_port(), shift.get_input_port(0))
            builder.Connect(keep.get_output_port(0), shift.get_input_port(1))
            builder.Connect(shift.get_output_port(), ring.get_input_port())
        else:
            builder.Connect(mux.get_output_port(), ring.get_input_port())
        builder.Connect(ring.get_output_port(), core.GetInputPort("ring"))
        builder.Connect(mux.get_output_port(), core.GetInputPort("sample"))
        sizes = core.output_sizes
        split = builder.AddNamedSystem("signals", Demultiplexer(list(sizes.values())))
        builder.Connect(core.GetOutputPort("signals"), split.get_input_port())
        for i, name in enumerate(sizes):
            builder.ExportOutput(split.get_output_port(i), name)
        builder.ExportOutput(core.GetOutputPort("signals"), "signals")
        builder.BuildInto(self)
        self.set_name("SampledMonitor")
        self.output_sizes = sizes

    def kernel_state(self, root_context) -> np.ndarray:
        """The kernel's state at the end of what ``root_context`` has seen (a copy),
        the samples since the last batch included.

        Args:
            root_context: the whole diagram's context (e.g. ``simulator.get_context()``);
                it is not changed.
        """
        return self._core.final_state(self._core.GetMyContextFromRoot(root_context))

    def diagnose(self, root_context) -> Diagnosis:
        """The energy monitor's verdict in ``root_context`` (the whole diagram's).

        Args:
            root_context: the whole diagram's context (e.g. ``simulator.get_context()``);
                it is not changed.
        """
        return self.kernel.diagnosis(self.kernel_state(root_context))

    def diagnose_observer(self, root_context) -> Diagnosis | None:
        """The momentum observer's verdict (None without the observer).

        Args:
            root_context: the whole diagram's context (e.g. ``simulator.get_context()``);
                it is not changed.
        """
        return self.kernel.observer_diagnosis(self.kernel_state(root_context))


class MonitorFeed:
    """The sampled monitor of a diagram that logs its inputs: the kernel fed from one
    C++ VectorLogSink of [q; q̇; u] (and the continuous supplied energy), read and cleared
    in batches by the loop that advances the simulator — no Python, no extra discrete
    update per sample, and memory bounded by one batch.

    What :class:`~drake_fdi.experiment.ExperimentDiagram` uses (``simulate_arm``,
    scenarios, campaigns, the CLI): its ``simulate`` calls :meth:`advance` every
    ``read_period`` of simulated time (``batch_period``, at least :data:`READ_PERIOD`),
    and :meth:`diagnose` feeds what is left. The result's W, r_E and th are the
    kernel's at the result's log instants; its decision signals are held at their values
    after each read. The
    verdict does not depend on how often :meth:`advance` runs (the kernel's result is the
    same however its samples are cut into batches); only its latency does. The kernel's
    state lives here, for the simulator created last (:meth:`reset` at its creation):
    for a monitor whose outputs feed other blocks, use the :class:`SampledMonitor` block.

    Args:
        builder: the DiagramBuilder (before Build).
        plant, model, config, threshold, plant_context: as :class:`SampledMonitor`.
        state, commanded_actuation: the output ports the monitor reads.
        record: keep, for :meth:`logged_signals`, W, r_E and th at the result's log
            instants (every ``report_period``) and the decisions after each read — memory
            that grows with the result, not with the monitor's samples.
        report_period: the result's log period (s).
    """

    def __init__(
        self,
        builder,
        plant,
        model,
        *,
        state,
        commanded_actuation,
        config,
        threshold=None,
        plant_context=None,
        record: bool = True,
        report_period: float | None = None,
    ):
        from pydrake.systems.primitives import LogVectorOutput

        check_actuated(plant, who="MonitorFeed")
        check_continuous_plant(plant, allow_discrete=config.allow_discrete_plant, who="MonitorFeed")
        check_choice("supplied_energy", config.supplied_energy, _SUPPLIED)
        h = config.sample_period
        self.kernel = kernel = MonitorKernel(
            plant,
            model,
            config=config,
            threshold=threshold,
            plant_context=plant_context,
            sample_period=h,
        )
        self.config, self.sample_period = config, h
        self.read_period = max(config.batch_period, READ_PERIOD)
        self.labels = list(kernel.labels) if kernel.m else []
        self.observes = kernel.observe
        nx, nu = kernel.nx, kernel.nu
        self._continuous = config.supplied_energy == "continuous"
        parts = [nx, nu] + ([1] if self._continuous else [])
        mux = builder.AddNamedSystem("monitor_samples", Multiplexer(parts))
        builder.Connect(state, mux.get_input_port(0))
        builder.Connect(commanded_actuation, mux.get_input_port(1))
        if self._continuous:
            ins, energy = _add_supplied_energy(builder, kernel)
            builder.Connect(state, ins["state"])
            builder.Connect(commanded_actuation, ins["commanded_actuation"])
            builder.Connect(energy, mux.get_input_port(2))
        self._logger = LogVectorOutput(mux.get_output_port(), builder, publish_period=h)
        self._logger.set_name("monitor_sample_log")
        self._record = record
        self._report_period = report_period or h
        self.reset()

    def reset(self) -> None:
        """Forgets what was fed (a new simulation starts)."""
        self._state = self.kernel.initial_state()
        self._reports: list = []  # (times, W, r_E, th, valid) per read
        self._observed: list = []  # (observer instants, r) per read
        self._decisions: list = []  # (t, outputs) after each read

    def advance(self, root_context) -> None:
        """Feeds the samples logged since the last call (and clears them from the log).

        Args:
            root_context: the root context of the simulation (of the Simulator created
                last, after :meth:`reset`): its log of samples is read and cleared.
        """
        log = self._logger.FindMutableLog(root_context)
        if not log.num_samples():
            return
        t, data = log.sample_times().copy(), log.data().T.copy()
        log.Clear()
        last = self.kernel.last_time(self._state)
        new = t > last
        t, data = t[new], data[new]
        if not len(t):
            return
        nx, nu = self.kernel.nx, self.kernel.nu
        supplied = data[:, nx + nu] if self._continuous else None
        report = None
        if self._record:
            p = self._report_period
            first = 0 if last == -np.inf else int(np.floor(last / p + 1e-9)) + 1
            report = p * np.arange(first, int(np.floor(t[-1] / p + 1e-9)) + 1)
        batch = self.kernel.update(
            self._state,
            t,
            data[:, :nx],
            data[:, nx : nx + nu],
            supplied_energy=supplied,
            report_times=report,
        )
        if self._record:
            self._reports.append(
                (
                    batch.report_times,
                    batch.report_fault_energy,
                    batch.report_residual,
                    batch.report_threshold,
                    batch.report_valid,
                )
            )
            if self.observes:
                self._observed.append(
                    (batch.observer_times, batch.observer_residual, batch.observer_threshold)
                )
            self._decisions.append((t[-1], self.kernel.outputs(self._state)))

    def state(self, root_context) -> np.ndarray:
        """The kernel's state after feeding everything logged so far (:meth:`advance`;
        the feed's own vector, not a copy).

        Args:
            root_context: the root context of the simulation (of the Simulator created
                last, after :meth:`reset`): its log of samples is read and cleared.
        """
        self.advance(root_context)
        return self._state

    def diagnose(self, root_context) -> Diagnosis:
        """The energy monitor's verdict on everything simulated so far.

        Args:
            root_context: the root context of the simulation (of the Simulator created
                last, after :meth:`reset`): its log of samples is read and cleared.
        """
        return self.kernel.diagnosis(self.state(root_context))

    def diagnose_observer(self, root_context) -> Diagnosis | None:
        """The momentum observer's verdict (None without the observer).

        Args:
            root_context: the root context of the simulation (of the Simulator created
                last, after :meth:`reset`): its log of samples is read and cleared.
        """
        return self.kernel.observer_diagnosis(self.state(root_context))

    def logged_signals(self, root_context, time) -> dict:
        """The monitor's signals on the times ``time`` (the result's log instants): W,
        r_E, th and valid computed there by the kernel as it ran, the observer's r held
        from its last instant; the decisions (detection, isolation, the observer's) held
        at their values after each read of the samples (every ``read_period``).

        Args:
            root_context: as for :meth:`advance` (what is logged is fed first).
            time: the times (s) to give the signals at: the result's log instants
                (every ``report_period``), where W, r_E and th were computed. Without
                ``record`` (or before any sample) the result is empty.
        """
        from drake_fdi.kernel import KernelRun

        self.advance(root_context)
        if not self._reports:
            return {}
        parts = [np.concatenate([r[i] for r in self._reports]) for i in range(5)]
        kernel = self.kernel
        run = KernelRun(
            time=parts[0],
            fault_energy=parts[1],
            residual=parts[2],
            threshold=parts[3],
            valid=parts[4],
            decision_time=np.array([d[0] for d in self._decisions]),
            decisions=np.array([d[1] for d in self._decisions]),
            sizes=kernel.output_sizes(),
            initial=kernel.outputs(kernel.initial_state()),
            state=self._state,
        )
        if self._observed:
            run.observer_time = np.concatenate([o[0] for o in self._observed])
            run.observer_residual = np.concatenate([o[1] for o in self._observed])
            run.observer_threshold = np.concatenate([o[2] for o in self._observed])
        return run.signals(time)

    def logged_values(self) -> int:
        """Values the result holds per log instant for this monitor (its signals)."""
        if not self._record:
            return 0
        band = self.kernel.nv if self.kernel.observe else 0  # observer_threshold
        return sum(self.kernel.output_sizes().values()) + band


def _add_supplied_energy(builder, kernel):
    """The continuous ∫q̇ᵀ(Bu − τ_F − Dq̇) (a C++ SymbolicVectorSystem, the power kernel
    traced once, its inputs sanitized); returns ({input name: port}, its output port)."""
    b, nx, nu = kernel.balance, kernel.nx, kernel.nu
    x, u, z = variables("x", nx), variables("u", nu), variables("supplied", 1)
    with tracing():
        power = sanitized(np.sum(x[nx - kernel.nv :] * b.supplied_torque(x, u)), [*x, *u])
    _, ins, outs = add_symbolic_system(
        builder,
        "supplied_energy",
        inputs=[("state", x), ("commanded_actuation", u)],
        outputs=[("supplied_energy", z)],
        state=z,
        dynamics=power,
    )
    return ins, outs["supplied_energy"]
