r"""Adaptive detection threshold from model-uncertainty bounds, paper eqs. (18)–(19).

Derivation (the printed (19) misses a ½, absolute values and a sign). Let the monitor's
model be Ĥ, Ĝ = ∇P̂, τ̂_F and the true plant H = Ĥ + δH, G = Ĝ + δG, τ_F = τ̂_F + δτ_F with
(18): σ_max(δH(q)) ≤ Δσ(q), |δG(q)| ≤ ΔG(q), |δτ_F(q̇)| ≤ Δτ_F(q̇) element-wise. The
monitor's residual (16) in total-energy form is r̂ = [Ê]_{t−T}^t − ∫ q̇ᵀ(Bu − τ̂_F) dξ and
the true one r = [E]_{t−T}^t − ∫ q̇ᵀ(Bu − τ_F) dξ = ∫ q̇ᵀ f dξ. Their difference is

    r̂ − r = −[½ q̇ᵀδH q̇]_{t−T}^t − [δP]_{t−T}^t − ∫_{t−T}^t q̇ᵀ δτ_F dξ,

and [δP]_{t−T}^t = ∫ q̇ᵀ δG dξ because ∇δP = δG. Bounding each term,

    |r̂ − r| ≤ ½ Δσ(q(t)) |q̇(t)|² + ½ Δσ(q(t−T)) |q̇(t−T)|²
              + ∫_{t−T}^t |q̇|ᵀ (ΔG(q) + Δτ_F(q̇)) dξ  =: th(t) − th_0.

So without a fault (r = 0) |r̂| ≤ th: ``th`` is a provable bound on the fault-free residual,
and a floor th_0 ≥ 0 covers integration and sensor error. Note both kinetic terms add
(the printed (19) subtracts them, which can make it negative) and carry the ½ of K.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydrake.symbolic import Expression, if_then_else
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, PassThrough

from drake_fdi._deprecation import deprecated_keyword
from drake_fdi._numeric import VALID_LIMIT, VALID_LIMIT_SQUARED, tracing
from drake_fdi._plant import check_plant_nq_equals_nv
from drake_fdi._symbolic import add_symbolic_system, invalid_time_rate, sanitized, variables
from drake_fdi._validation import check_finite_nonnegative
from drake_fdi._window import (
    DEFAULT_WINDOW_SAMPLE_PERIOD,
    WindowedCore,
    add_window,
    check_window_samples,
)
from drake_fdi.friction import CoulombViscousFriction
from drake_fdi.model import EnergyModel, resolve_model

__all__ = ["EnergyThreshold", "relative_uncertainty_bounds"]


def _check_bound_vector(name, value, n, arg):
    """A per-joint bound: a constant ≥ 0 (scalar or length n) or a traceable callable."""
    if callable(value):
        try:
            with tracing():
                traced = np.asarray(value(arg), dtype=object)
        except Exception as e:  # noqa: BLE001 - report any failure to trace
            raise ValueError(
                f"{name} must be a constant or a callable written with numpy ufuncs that "
                f"accepts an array of pydrake.symbolic variables; tracing failed: {e}"
            ) from None
        if traced.shape not in ((n,), ()):
            raise ValueError(f"{name} must return {n} values per call, got shape {traced.shape}")
        return np.broadcast_to(traced, (n,))
    arr = np.asarray(value, dtype=float)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.size != n):
        raise ValueError(f"{name} must be a scalar or have length {n}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{name} must be finite and >= 0, got {arr}")
    return np.broadcast_to(arr, (n,)).astype(float)


def _negative_time_rate(bound) -> Expression:
    """d/dt of the time during which a traced bound has a negative entry (constant
    bounds were checked >= 0 at construction)."""
    terms = [
        if_then_else(b < 0, Expression(1.0), Expression(0.0))
        for b in np.atleast_1d(bound)
        if isinstance(b, Expression)
    ]
    return sum(terms[1:], terms[0]) if terms else Expression(0.0)


class _ThresholdCore(WindowedCore):
    """Python half of EnergyThreshold: kinetic terms and the windowed integral."""

    def __init__(self, nq, nv, mass_bound, floor, *, window, sample_period):
        super().__init__()
        self._nq = nq
        self._mass_bound = mass_bound
        self._floor = floor
        self._state = self.DeclareVectorInputPort("state", nq + nv)
        # [∫|q̇|ᵀ(ΔG + Δτ_F), time where ΔG < 0, time where Δτ_F < 0, invalid time]
        integrals = self.DeclareVectorInputPort("bound_integral", 4)
        self._declare_window(
            window=window,
            sample_period=sample_period,
            num_outputs=1,
            num_cumulative=2,
            prerequisites={self._state.ticket()},
            integrals=integrals,
        )

    def _cumulative(self, context, integrals):
        x = self._state.Eval(context)
        if not x @ x < VALID_LIMIT_SQUARED:  # NaN and inf compare false (is_valid)
            return None
        v = x[self._nq :]
        sigma = self._mass_bound
        if callable(sigma):
            sigma = float(sigma(x[: self._nq]))
            if not 0.0 <= sigma < VALID_LIMIT:
                raise ValueError(
                    f"mass_bound(q) must be finite and >= 0 (eq. 18), got {sigma} "
                    f"at t = {context.get_time():.6g} s"
                )
        return (integrals[0], sigma * float(v @ v))

    def _good_check(self, context, discrete_state, now):
        for name, negative in zip(
            ("gravity_bound", "friction_bound"), self._integrals.Eval(context)[1:3], strict=True
        ):
            if negative > 0.0:
                raise ValueError(
                    f"{name} must be >= 0 (eq. 18), but it was negative for {negative:.3g} s "
                    f"of the run up to t = {context.get_time():.6g} s"
                )

    def _outputs(self, context, now, then):
        return np.array([0.5 * (now[1] + then[1]) + now[0] - then[0] + self._floor])


class EnergyThreshold(Diagram):
    """Adaptive threshold bounding the fault-free energy residual (eqs. 18–19, corrected).

    .. pydrake_system::

        name: EnergyThreshold
        input_ports:
        - state
        output_ports:
        - threshold

    ``state`` is the plant's state [q; v] (or its measurement); ``threshold`` is

        th(t) = ½ Δσ(q(t)) |q̇(t)|² + ½ Δσ(q(t−T)) |q̇(t−T)|²
                + ∫_{t−T}^t |q̇|ᵀ (ΔG(q) + Δτ_F(q̇)) dξ + floor

    (derived in :mod:`drake_fdi.threshold`): an upper bound on |r_E| without faults when
    the true plant differs from the monitor's model within the bounds (18). The integral
    is a continuous state of a C++ SymbolicVectorSystem (the bounds are traced once);
    the window works as in :class:`~drake_fdi.energy.EnergyResidual`, invalid states
    included: while the state is invalid ``threshold`` is NaN (the detector then decides
    nothing) and the window restarts with the residual's. A bound that turns out
    negative on the run raises a ValueError naming it and the time (checked every
    ``sample_period``).

    Args:
        plant: the monitor's finalized MultibodyPlant (nq = nv; only sizes are used).
        window: T (s), the residual's window.
        mass_bound: Δσ ≥ 0 on σ_max(δH): a constant or a callable of q (any Python;
            evaluated at the sampling instants).
        gravity_bound: ΔG ≥ 0 per joint: scalar, length-nv array, or a callable of q
            written with numpy ufuncs (it is traced with pydrake.symbolic).
        friction_bound: Δτ_F ≥ 0 per joint: scalar, array, or a traceable callable of q̇.
        floor: th_0 ≥ 0 (J), for integration and measurement error.
        sample_period: h (s) of the window's delay line.
    """

    def __init__(
        self,
        plant,
        *,
        window: float,
        mass_bound: float | Callable = 0.0,
        gravity_bound=0.0,
        friction_bound=0.0,
        floor: float = 0.0,
        sample_period: float = DEFAULT_WINDOW_SAMPLE_PERIOD,
    ):
        super().__init__()
        check_plant_nq_equals_nv(plant)
        nq, nv = plant.num_positions(), plant.num_velocities()
        if not callable(mass_bound):
            mass_bound = check_finite_nonnegative("mass_bound", mass_bound)
        floor = check_finite_nonnegative("floor", floor)
        x = variables("x", nq + nv)
        q, v = x[:nq], x[nq:]
        g_bound = _check_bound_vector("gravity_bound", gravity_bound, nv, q)
        f_bound = _check_bound_vector("friction_bound", friction_bound, nv, v)
        check_window_samples(window, sample_period)
        self.window = float(window)
        has_integral = any(
            b.dtype == object or np.any(b != 0) for b in (np.asarray(g_bound), np.asarray(f_bound))
        )
        has_kinetic = callable(mass_bound) or mass_bound > 0
        builder = DiagramBuilder()
        if not (has_integral or has_kinetic):
            # No uncertainty: th = floor, a constant (the paper's th of eq. 17); no Python.
            state = builder.ExportInput(
                builder.AddNamedSystem("state_sink", PassThrough(nq + nv)).get_input_port(),
                "state",
            )
            source = builder.AddNamedSystem("floor", ConstantVectorSource([floor]))
            builder.ExportOutput(source.get_output_port(), "threshold")
        else:
            core = builder.AddNamedSystem(
                "threshold_core",
                _ThresholdCore(
                    nq, nv, mass_bound, floor, window=window, sample_period=sample_period
                ),
            )
            outputs = add_window(builder, core, ["threshold"])
            state = builder.ExportInput(core.GetInputPort("state"), "state")
            z = variables("bound_integral", 4)
            with tracing():
                integrand = np.sum(np.abs(v) * (g_bound + f_bound))
                negative = [_negative_time_rate(g_bound), _negative_time_rate(f_bound)]
            _, ins, outs = add_symbolic_system(
                builder,
                "bound_power",
                inputs=[("state", x)],
                outputs=[("bound_integral", z)],
                state=z,
                dynamics=np.concatenate(
                    [sanitized([integrand, *negative], x), [invalid_time_rate(x)]]
                ),
            )
            builder.ConnectInput(state, ins["state"])
            builder.Connect(outs["bound_integral"], core.GetInputPort("bound_integral"))
            builder.ExportOutput(outputs["threshold"], "threshold")
        builder.BuildInto(self)
        self.set_name("EnergyThreshold")


@deprecated_keyword("friction", "model")
@deprecated_keyword("mass_error", "mass_error_bound")
@deprecated_keyword("friction_error", "friction_error_bound")
def relative_uncertainty_bounds(
    plant,
    model: EnergyModel | CoulombViscousFriction,
    *,
    mass_error_bound: float,
    friction_error_bound: float,
    plant_context=None,
) -> dict:
    """Bounds (18) for a monitor whose inertias and friction are off by at most given
    fractions.

    If the true inertial parameters are the model's scaled by a factor in
    [1 − e, 1 + e], e = ``mass_error_bound`` (masses and rotational inertias together),
    and the true friction is the model's scaled within [1 − e_F, 1 + e_F],
    e_F = ``friction_error_bound``, then δH = ε Ĥ, δG = ε Ĝ, δτ_F = ε_F τ̂_F with |ε| ≤ e,
    |ε_F| ≤ e_F, and

        Δσ(q) = e · λ_max(Ĥ(q)),  ΔG(q) = e · |Ĝ(q)|,  Δτ_F(q̇) = e_F · |τ̂_F(q̇)|.

    These are bounds (≥ 0, the error's size in either direction), as
    :class:`~drake_fdi.config.MonitorConfig`'s ``mass_error_bound`` and
    ``friction_error_bound``; a :class:`~drake_fdi.scenario.ModelConfig`'s
    ``mass_error`` is a signed error of the monitor's (model = plant × (1 + e)). A bound
    e covers a ModelConfig ``mass_error`` of ±e to first order (true = model/(1+e));
    exactly, covering ±e takes the bound |e| / (1 − |e|), which
    :func:`~drake_fdi.experiment.build_tracking_diagram` sets.

    ΔG is traced through Drake's symbolic MultibodyPlant (``plant.ToSymbolic()``).

    Args:
        plant: a finalized MultibodyPlant with nq = nv.
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        mass_error_bound: e ≥ 0, the bound on the inertias' relative error.
        friction_error_bound: e_F ≥ 0, the bound on the friction's relative error.
        plant_context: with a friction model, a context of ``plant`` with the model's
            inertias (default the plant's own).

    Returns:
        keyword arguments ``mass_bound``, ``gravity_bound``, ``friction_bound`` for
        :class:`EnergyThreshold`.
    """
    mass_error = check_finite_nonnegative("mass_error_bound", mass_error_bound)
    friction_error = check_finite_nonnegative("friction_error_bound", friction_error_bound)
    check_plant_nq_equals_nv(plant)
    friction, plant_context = resolve_model(
        plant, model, plant_context, who="relative_uncertainty_bounds"
    )
    friction = friction.for_plant(plant)
    context = plant.CreateDefaultContext() if plant_context is None else plant_context.Clone()
    symbolic = plant.ToSymbolic()
    sym_context = symbolic.CreateDefaultContext()
    sym_context.SetTimeStateAndParametersFrom(context)
    nq = plant.num_positions()

    def mass_bound(q):
        plant.SetPositions(context, q)
        return mass_error * float(np.linalg.eigvalsh(plant.CalcMassMatrix(context))[-1])

    def gravity_bound(q):
        symbolic.SetPositions(sym_context, np.asarray(q, dtype=object)[:nq])
        return mass_error * np.abs(symbolic.CalcGravityGeneralizedForces(sym_context))

    def friction_bound(v):
        return friction_error * np.abs(friction.torque(v))

    return dict(mass_bound=mass_bound, gravity_bound=gravity_bound, friction_bound=friction_bound)
