"""Hot-path math as Drake C++ systems.

The simulator evaluates the blocks that feed a plant (friction, fault torques, the
monitor's power integrands) in every derivative call. A Python LeafSystem costs ~13 µs
of framework overhead per evaluation; the same formula compiled once into a
``SymbolicVectorSystem`` costs ~3.5 µs (measured once with drake_fdi 0.1 on the paper's
20 s run, this project's 2 shared cores: why these blocks are C++). The formulas stay in
one place: the numpy kernels of the package are written with ufuncs (``np.tanh``,
``np.abs``, ``np.sin``) that accept pydrake.symbolic arrays, so each kernel is traced
once into an Expression here and evaluated numerically offline (helpers in
:mod:`drake_fdi._numeric`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.symbolic import (
    Expression,
    Formula,
    MakeVectorVariable,
    Variable,
    if_then_else,
)
from pydrake.symbolic import abs as sym_abs
from pydrake.systems.primitives import Demultiplexer, Multiplexer, SymbolicVectorSystem

from drake_fdi._numeric import VALID_LIMIT

__all__ = ["add_symbolic_system", "invalid_time_rate", "sanitized", "valid_formula", "variables"]


def variables(name: str, size: int) -> np.ndarray:
    """A vector of ``size`` fresh symbolic variables."""
    return MakeVectorVariable(size, name) if size else np.array([], dtype=object)


def valid_formula(*vectors) -> Formula:
    """The Formula Σ v² < VALID_LIMIT² over every entry: all finite and not absurd.

    Evaluated by Drake in C++: a NaN or an infinity makes the sum NaN or infinite and the
    comparison false. The same test as :func:`drake_fdi._numeric.is_valid`.
    """
    entries = [
        Expression(v) if isinstance(v, Variable) else v
        for vec in vectors
        for v in np.asarray(vec, dtype=object).ravel()
    ]
    if not entries:
        return Formula.True_()
    total = entries[0] * entries[0]
    for v in entries[1:]:
        total = total + v * v
    return total < VALID_LIMIT**2


def sanitized(expressions, inputs) -> np.ndarray:
    """``expressions`` with each of ``variables`` replaced by ITE(|v| < VALID_LIMIT, v, 0).

    A NaN, infinite or absurd input then contributes 0 instead of poisoning an integral
    for good; each condition involves one variable, so the cost is a few nodes per
    occurrence (a global validity formula in every integrand cost ~0.3 µs per copy per
    evaluation, measured with drake_fdi 0.2). What such an integral accumulates while
    inputs are invalid is never used: the blocks re-reference it when monitoring
    resumes.
    """
    env = {
        v: if_then_else(sym_abs(v) < VALID_LIMIT, Expression(v), Expression(0.0))
        for v in np.asarray(inputs, dtype=object).ravel()
    }
    return np.array([e.Substitute(env) for e in _expressions(expressions)], dtype=object)


def invalid_time_rate(*vectors) -> Expression:
    """d/dt of the invalid time: 1 while an entry of ``vectors`` is invalid, else 0."""
    return if_then_else(valid_formula(*vectors), Expression(0.0), Expression(1.0))


def _expressions(values) -> np.ndarray:
    """A 1-D object array of Expressions (floats and Variables are promoted)."""
    items = np.atleast_1d(np.asarray(values, dtype=object)).ravel()
    out = np.empty(len(items), dtype=object)
    for i, v in enumerate(items):
        out[i] = v if isinstance(v, Expression) else Expression(v)
    return out


def add_symbolic_system(
    builder,
    name: str,
    *,
    inputs: Sequence[tuple[str, np.ndarray]],
    outputs: Sequence[tuple[str, np.ndarray]],
    state: np.ndarray | None = None,
    dynamics: np.ndarray | None = None,
    time: Variable | None = None,
):
    """Adds a SymbolicVectorSystem with named, split inputs and outputs to ``builder``.

    Args:
        builder: the DiagramBuilder.
        name: name of the system (and prefix of its mux/demux).
        inputs: (port name, variables) in order; several are multiplexed.
        outputs: (port name, expressions) in order; several are demultiplexed.
        state, dynamics: continuous state variables and their time derivatives.
        time: the variable standing for time in the expressions, if any.

    Returns:
        (system, {input name: InputPort}, {output name: OutputPort}).
    """
    input_vars = [np.asarray(v, dtype=object).ravel() for _, v in inputs]
    out_exprs = [_expressions(e) for _, e in outputs]
    if state is None or len(state) == 0:
        # pydrake 1.51's SymbolicVectorSystem asserts a non-empty state in
        # DoCalcTimeDerivatives, which a Diagram calls on every child: give a stateless
        # block one constant state (ż = 0, so it costs and perturbs nothing).
        state = np.array([Variable(f"{name}_unused")], dtype=object)
        dynamics = np.array([Expression(0.0)], dtype=object)
    system = builder.AddNamedSystem(
        name,
        SymbolicVectorSystem(
            time=time,
            state=np.asarray(state if state is not None else [], dtype=object),
            input=np.concatenate(input_vars) if input_vars else np.array([], dtype=object),
            dynamics=np.asarray(dynamics if dynamics is not None else [], dtype=object),
            output=np.concatenate(out_exprs),
        ),
    )
    in_ports = {}
    if len(inputs) == 1:
        in_ports[inputs[0][0]] = system.get_input_port()
    elif inputs:
        mux = builder.AddNamedSystem(f"{name}_inputs", Multiplexer([len(v) for v in input_vars]))
        builder.Connect(mux.get_output_port(), system.get_input_port())
        in_ports = {n: mux.get_input_port(i) for i, (n, _) in enumerate(inputs)}
    out_ports = {}
    if len(outputs) == 1:
        out_ports[outputs[0][0]] = system.get_output_port()
    else:
        demux = builder.AddNamedSystem(
            f"{name}_outputs", Demultiplexer([len(e) for e in out_exprs])
        )
        builder.Connect(system.get_output_port(), demux.get_input_port())
        out_ports = {n: demux.get_output_port(i) for i, (n, _) in enumerate(outputs)}
    return system, in_ports, out_ports
