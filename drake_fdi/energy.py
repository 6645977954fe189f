"""The energy residual, paper eqs. (6), (15) and (16).

With the faulty model (10), the fault power is q̇ᵀf = dE/dt − q̇ᵀ(Bu − τ_F(q̇)) (from the
total-energy balance (6); B is the actuation matrix, u the commanded actuation). The
running fault energy and the windowed residual are

    W(t)   = E(t) − E(0) − ∫₀ᵗ q̇ᵀ(Bu − τ_F(q̇) − D q̇) dξ  = ∫₀ᵗ q̇ᵀ f dξ        (15)
    r_E(t) = W(t) − W(t − T)                                                    (16)

with E = K + P the plant's kinetic plus potential energy and D the plant's own joint
damping (zero for the paper's arm). This is the paper's (16) rewritten with (6): the
kinetic form (8) integrates q̇ᵀG(q), which needs a plant call in every derivative
evaluation; the total-energy form integrates q̇ᵀ(Bu − τ_F − Dq̇), which needs only q̇ and
u, so the integrator runs in C++ and the plant is called only where the output is
evaluated (at the sampling instants).

:class:`EnergyBalance` is the kernel shared by the block and offline analysis of logs.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder

from drake_fdi._deprecation import deprecated_keyword
from drake_fdi._numeric import VALID_LIMIT_SQUARED, as_array, tracing
from drake_fdi._plant import (
    check_actuated,
    check_continuous_plant,
)
from drake_fdi._signals import windowed_difference
from drake_fdi._symbolic import add_symbolic_system, invalid_time_rate, sanitized, variables
from drake_fdi._validation import as_log, check_choice, check_finite_positive, valid_rows
from drake_fdi._window import (
    DEFAULT_WINDOW_SAMPLE_PERIOD,
    WindowedCore,
    add_window,
    check_window_samples,
)
from drake_fdi.friction import CoulombViscousFriction
from drake_fdi.model import EnergyModel, PlantBalance
from drake_fdi.regressor import EnergyRegressor

__all__ = ["EnergyBalance", "EnergyResidual", "invalid_stretches", "windowed_residual"]


def windowed_residual(t, fault_energy, *, window: float):
    """Offline r_E(t) = W(t) − W(t − T) (eq. 16) from W on a log, with W(t − T) := W(t0)
    before the window fills (as the block does); linear interpolation between samples,
    so irregular sample times are fine.

    Args:
        t: sample times (N,), increasing.
        fault_energy: W at those times (N,) (:meth:`EnergyBalance.fault_energy`).
        window: T (s) > 0.
    """
    window = check_finite_positive("window", window)
    return windowed_difference(t, fault_energy, window)


class EnergyBalance(PlantBalance):
    """The monitor's model of a plant's energy balance, on states and logs.

    What :class:`EnergyResidual` evaluates, and what calibration, identification and the
    command line evaluate on logs (the sampled monitor's
    :class:`~drake_fdi.kernel.MonitorKernel` shares its base,
    :class:`~drake_fdi.model.PlantBalance`). On logs, E = K + P is evaluated on whole
    arrays by the exact energy regressor (:class:`~drake_fdi.regressor.EnergyRegressor`;
    :meth:`residual`'s speed on the paper's arm is
    ``benchmarks/results/offline_speed.json["samples_per_s"]["residual_arm"]``); the
    block evaluates the same E with one plant call per sample.

    Args:
        plant: a finalized MultibodyPlant with nq = nv (revolute/prismatic joints).
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias). Any friction model will do (e.g.
            :class:`~drake_fdi.friction.SigmoidFriction`).
        plant_context: with a friction model, a context of ``plant`` holding the model's
            inertias (e.g. masses changed with ``SetSpatialInertiaInBodyFrame`` to model
            errors); default ``plant.CreateDefaultContext()``. It is copied.
    """

    @deprecated_keyword("friction", "model")
    def __init__(self, plant, model: EnergyModel | CoulombViscousFriction, *, plant_context=None):
        super().__init__(plant, model, plant_context, who="EnergyBalance")
        try:  # the batched, exact E = Y·π for logs (revolute, prismatic, weld joints)
            self._regressor = EnergyRegressor(plant)
            self._parameters = self._regressor.parameters(self.context)
            self._static = self._regressor.static_energy(self.context)
        except ValueError:  # other joints: one plant call per sample
            self._regressor = None

    def supplied_power(self, x, u):
        """q̇ᵀ(Bu − τ_F(q̇) − Dq̇): power in from the actuators less friction losses.

        Args:
            x: states [q; v] (..., nq + nv), numeric or pydrake.symbolic.
            u: actuations (..., nu), likewise.
        """
        x = as_array(x)
        return np.sum(x[..., self.nq :] * self.supplied_torque(x, u), axis=-1)

    def total_energy(self, x):
        """E = K + P for one state (nx,) or a log (N, nx).

        Args:
            x: a state [q; v] (nx,) or states (N, nx).

        Raises:
            ValueError: naming ``x`` (and the first bad sample) for a wrong size or an
                invalid entry: Drake would end the process on a NaN state.
        """
        x, rows = self.checked_states(x)
        if self._regressor is not None and len(rows) > 1:
            energies = self._regressor.rows(rows) @ self._parameters + self._static
            return energies
        set_state, pc = self.plant.SetPositionsAndVelocities, self.context
        kinetic, potential = self.plant.CalcKineticEnergy, self.plant.CalcPotentialEnergy
        energies = np.empty(len(rows))
        for i, row in enumerate(rows):
            set_state(pc, row)
            energies[i] = kinetic(pc) + potential(pc)
        return energies[0] if x.ndim == 1 else energies

    def fault_energy(self, t, x, u, *, invalid: str = "raise"):
        """Offline W(t) (eq. 15) on a log.

        The supplied power is integrated with the trapezoidal rule (error O(h²)); the
        sample times may be irregular.

        Args:
            t: sample times (N,), increasing.
            x: states [q; v] (N, nx).
            u: actuations (N, nu).
            invalid: what a NaN, infinite or absurd sample of x or u does — ``"raise"`` a
                ValueError naming the array and the sample, or ``"skip"`` it as the block
                does online: W is NaN on invalid samples and, after each invalid stretch
                (:func:`invalid_stretches`), continues from its last valid value (the
                unobserved stretch excluded).
        """
        check_choice("invalid", invalid, ("raise", "skip"))
        t, x, u = as_log(t, x, u, nx=self.nq + self.nv, nu=self.nu, allow_invalid=invalid == "skip")
        w = np.full(len(t), np.nan)
        carry = 0.0
        for a, b in _valid_segments(valid_rows(x) & valid_rows(u)):
            seg = slice(a, b)
            p = self.supplied_power(x[seg], u[seg])
            supplied = np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t[seg]))])
            e = self.total_energy(x[seg])
            w[seg] = carry + e - e[0] - supplied
            carry = w[b - 1]
        return w

    def residual(self, t, x, u, *, window: float, invalid: str = "raise"):
        """Offline r_E(t) (eq. 16) on a log: :func:`windowed_residual` of
        :meth:`fault_energy`.

        Args:
            t, x, u: the log, as for :meth:`fault_energy`.
            window: T (s) > 0.
            invalid: as for :meth:`fault_energy`; with ``"skip"`` r_E is NaN on invalid
                samples, and the window restarts after each invalid stretch (as the
                block's does).
        """
        w = self.fault_energy(t, x, u, invalid=invalid)
        if invalid == "raise":
            return windowed_residual(t, w, window=window)
        r = np.full(len(w), np.nan)
        for a, b in _valid_segments(np.isfinite(w)):
            r[a:b] = windowed_residual(t[a:b], w[a:b], window=window) if b - a > 1 else 0.0
        return r


def _valid_segments(valid: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges of the runs of True in ``valid``."""
    edges = np.diff(np.concatenate([[0], valid.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def invalid_stretches(t, x, u) -> list[tuple[float, float]]:
    """The (first, last) sample times of each stretch of a log where x or u is NaN,
    infinite or absurd (what :meth:`EnergyBalance.fault_energy` skips).

    Args:
        t: sample times (N,).
        x: states (N, nx).
        u: actuations (N, nu).
    """
    t = np.asarray(t, dtype=float)
    valid = valid_rows(np.reshape(x, (len(t), -1))) & valid_rows(np.reshape(u, (len(t), -1)))
    return [(float(t[a]), float(t[b - 1])) for a, b in _valid_segments(~valid)]


class _EnergyResidualCore(WindowedCore):
    """Python half of EnergyResidual: W = W_ref + E(x) − E_ref − (∫p − I_ref), r = W(t) − W(t − T).

    (E_ref, I_ref, W_ref) are taken when monitoring (re)starts: at the initial time
    (W_ref = 0) and after invalid measurements (W_ref = W at the last good check), so W
    excludes the stretches it could not observe.
    """

    def __init__(self, balance: EnergyBalance, *, window, sample_period):
        super().__init__()
        self._balance = balance
        # Bound methods: this core runs at every integrator step when a witness watches
        # the residual, so attribute lookups are hoisted out of the calc.
        plant, self._plant_context = balance.plant, balance.context
        self._set_state = plant.SetPositionsAndVelocities
        self._kinetic = plant.CalcKineticEnergy
        self._potential = plant.CalcPotentialEnergy
        self._state = self.DeclareVectorInputPort("state", balance.nq + balance.nv)
        integrals = self.DeclareVectorInputPort("supplied_energy", 2)  # [∫p, invalid time]
        # [E_ref, I_ref, W_ref, W at the last good check]
        self._ref = self.DeclareDiscreteState(4)
        self._declare_window(
            window=window,
            sample_period=sample_period,
            num_outputs=2,
            num_cumulative=1,
            prerequisites={self._state.ticket(), self.discrete_state_ticket(self._ref)},
            integrals=integrals,
        )

    def _energy(self, context):
        """E(x), or None for an invalid state: never handed to the plant, which would end
        the process on a NaN."""
        x = self._state.Eval(context)
        if not x @ x < VALID_LIMIT_SQUARED:  # NaN and inf compare false (is_valid)
            return None
        pc = self._plant_context
        self._set_state(pc, x)
        return self._kinetic(pc) + self._potential(pc)

    def _cumulative(self, context, integrals):
        e = self._energy(context)
        if e is None:
            return None
        e_ref, i_ref, w_ref, _ = context.get_discrete_state(self._ref).value()
        return (w_ref + e - e_ref - (integrals[0] - i_ref),)

    def _good_check(self, context, discrete_state, now):
        discrete_state.get_mutable_vector(self._ref).SetAtIndex(3, now[0])

    def _restart(self, context, discrete_state, now):
        w = context.get_discrete_state(self._ref).GetAtIndex(3)
        supplied = self._integrals.Eval(context)[0]
        discrete_state.get_mutable_vector(self._ref).SetFromVector(
            [self._energy(context), supplied, w, w]
        )
        return (w,)

    def _outputs(self, context, now, then):
        return now[0], now[0] - then[0]


class EnergyResidual(Diagram):
    """Energy residual of a MultibodyPlant (paper eqs. 15–16, total-energy form 6).

    .. pydrake_system::

        name: EnergyResidual
        input_ports:
        - state
        - commanded_actuation
        output_ports:
        - fault_energy
        - residual
        - valid

    ``state`` is the plant's state [q; v]; ``commanded_actuation`` is the actuation u the
    controller commands (size nu: what the monitor knows, not what a faulty actuator
    delivers).
    ``fault_energy`` is W(t) = E(t) − E(0) − ∫₀ᵗ q̇ᵀ(Bu − τ_F − Dq̇) dξ, the energy injected
    by faults since the initial time (15); ``residual`` is r_E(t) = W(t) − W(t − T) (16),
    and W(t) − W(0) while t < T. ``valid`` is 1 while the inputs are valid and the
    residual is live, 0 otherwise.

    Invalid measurements (NaN, inf, or |value| ≥ 1e9 in ``state`` or
    ``commanded_actuation``) never reach the plant or poison the integral: the integrand
    reads them as 0 in C++, the invalid time is integrated beside it, and the Python core
    checks the state before calling the plant. While measurements are invalid (and until
    the next check, every ``sample_period``, finds them valid again) ``fault_energy`` and
    ``residual`` are NaN and ``valid`` is 0: nothing is known about the energy then. At
    that check monitoring resumes: W continues from its value at the last good check (the
    unobserved stretch is excluded) and the window restarts, r_E = W(t) − W(t_restart)
    until it has refilled. :meth:`health` counts the interruptions.

    Internals: ∫ q̇ᵀ(Bu − τ_F − Dq̇) is one continuous state of a C++
    SymbolicVectorSystem (the power kernel :meth:`EnergyBalance.supplied_power` traced
    once), so no plant call and no Python runs in derivative evaluations. W(t − T) comes
    from two DiscreteTimeDelays sampling [W, t] every ``sample_period``, interpolated in
    between (:func:`~drake_fdi._window.window_start_value`; exact at the sampling
    instants). A Python core calls the plant for E(q, v) where the outputs are evaluated
    (measured with drake_fdi 0.1: no slower than E traced into a C++ SymbolicVectorSystem,
    whose Expression evaluation costs as much).
    Both outputs are direct feedthrough of ``state``.

    The energy balance holds for the continuous dynamics: with a *discrete*
    MultibodyPlant (time_step > 0) the time-stepping scheme's own energy error shows in
    the residual as if it were a fault (measured: max |r_E| = 6.9 J on the paper's
    fault-free run at 1 ms, against 7e-8 J with the continuous plant). So a discrete
    ``plant`` is refused unless ``allow_discrete_plant=True`` (for states that do not
    come from simulating it, or a threshold floor that covers the error).

    Args:
        plant: a finalized MultibodyPlant with nq = nv (any number of revolute and
            prismatic joints, any actuation matrix B).
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias). The plant's own joint damping is added to its friction.
        window: T (s), > 0, a multiple of ``sample_period`` spanning ≥ 2 samples.
        sample_period: h (s) of the window's delay line.
        plant_context: a context of ``plant`` with the monitor's model parameters.
        allow_discrete_plant: accept a plant with time_step > 0 (see above).
    """

    @deprecated_keyword("friction", "model")
    def __init__(
        self,
        plant,
        model: EnergyModel | CoulombViscousFriction,
        *,
        window: float,
        sample_period: float = DEFAULT_WINDOW_SAMPLE_PERIOD,
        plant_context=None,
        allow_discrete_plant: bool = False,
    ):
        super().__init__()
        self.balance = EnergyBalance(plant, model, plant_context=plant_context)
        check_actuated(plant, who="EnergyResidual")
        check_continuous_plant(plant, allow_discrete=allow_discrete_plant, who="EnergyResidual")
        b = self.balance
        check_window_samples(window, sample_period)
        self.window = float(window)
        self.sample_period = float(sample_period)
        x, u, z = variables("x", b.nq + b.nv), variables("u", b.nu), variables("supplied", 2)
        with tracing():
            power = sanitized(b.supplied_power(x, u), [*x, *u])[0]
        builder = DiagramBuilder()
        _, power_in, power_out = add_symbolic_system(
            builder,
            "supplied_power",
            inputs=[("state", x), ("commanded_actuation", u)],
            outputs=[("supplied_energy", z)],
            state=z,
            dynamics=np.array([power, invalid_time_rate(x, u)]),
        )
        self._core = core = builder.AddNamedSystem(
            "energy_balance",
            _EnergyResidualCore(b, window=window, sample_period=sample_period),
        )
        builder.Connect(power_out["supplied_energy"], core.GetInputPort("supplied_energy"))
        outputs = add_window(builder, core, ["fault_energy", "residual"])
        state = builder.ExportInput(power_in["state"], "state")
        builder.ConnectInput(state, core.GetInputPort("state"))
        builder.ExportInput(power_in["commanded_actuation"], "commanded_actuation")
        for name in ("fault_energy", "residual", "valid"):
            builder.ExportOutput(outputs[name], name)
        builder.BuildInto(self)
        self.set_name("EnergyResidual")

    def health(self, root_context) -> dict:
        """How monitoring went: ``live`` (monitoring now), ``interruptions`` (stretches of
        invalid measurements), ``invalid_time`` (s of invalid measurements) and
        ``restarted`` (time of the last (re)start of the window).

        Args:
            root_context: the whole diagram's context (e.g. the simulator's).
        """
        return self._core.health(self._core.GetMyContextFromRoot(root_context))
