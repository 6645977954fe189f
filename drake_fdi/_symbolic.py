"""Hot-path math as Drake C++ systems.

The simulator evaluates the blocks that feed a plant (friction, fault torques, the
monitor's power integrands) in every derivative call. A Python LeafSystem costs
~13 µs of framework overhead per evaluation; the same formula compiled once into a
``SymbolicVectorSystem`` costs ~3.5 µs (measured on the paper's 20 s run, 2 shared
cores). The formulas stay in one place: the numpy kernels of the package are written
with ufuncs (``np.tanh``, ``np.abs``, ``np.sin``) that accept pydrake.symbolic arrays,
so each kernel is traced once into an Expression here and evaluated numerically
offline (helpers in :mod:`drake_fdi._numeric`).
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
    logical_and,
)
from pydrake.symbolic import abs as sym_abs
from pydrake.systems.primitives import Demultiplexer, Multiplexer, SymbolicVectorSystem

from drake_fdi._numeric import VALID_LIMIT

__all__ = ["add_symbolic_system", "gated", "valid_formula", "validity_dynamics", "variables"]


def variables(name: str, size: int) -> np.ndarray:
    """A vector of ``size`` fresh symbolic variables."""
    return MakeVectorVariable(size, name) if size else np.array([], dtype=object)


def valid_formula(*vectors) -> Formula:
    """The Formula "every entry is finite and below VALID_LIMIT in magnitude".

    Evaluated by Drake in C++: NaN < limit and inf < limit are false, so the formula is
    false for NaN and inf entries (where arithmetic on them would poison an integral).
    """
    entries = [v for vec in vectors for v in np.asarray(vec, dtype=object).ravel()]
    formulas = [sym_abs(v) < VALID_LIMIT for v in entries]
    if not formulas:
        return Formula.True_()
    return formulas[0] if len(formulas) == 1 else logical_and(*formulas)


def gated(ok: Formula, values) -> np.ndarray:
    """``values`` where ``ok`` holds, 0 elsewhere (element-wise, as Expressions)."""
    return np.array([if_then_else(ok, e, Expression(0.0)) for e in _expressions(values)],
                    dtype=object)  # fmt: skip


def validity_dynamics(ok: Formula):
    """(d/dt invalid time, validity flag): 1 and 0 while ``ok`` fails, 0 and 1 otherwise."""
    return (if_then_else(ok, Expression(0.0), Expression(1.0)),
            if_then_else(ok, Expression(1.0), Expression(0.0)))  # fmt: skip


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
