"""The block that injects actuator faults into a plant's actuation, paper eq. (10).

The faults themselves (eqs. 11–14) are the dataclasses of :mod:`drake_fdi.faults`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.symbolic import Variable
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem

from drake_fdi._numeric import as_array, tracing
from drake_fdi._plant import actuated_joint_indices, check_actuated, check_plant
from drake_fdi._symbolic import add_symbolic_system, variables
from drake_fdi.faults import FAULT_KINDS, Fault, _FaultBase

__all__ = ["FaultInjector", "FaultModes", "fault_actuation_expression"]

# Period of the events that mark a fault's start or end: far beyond any simulation, so
# each such event fires once.
_ONE_SHOT_PERIOD = 1e12


class FaultModes(LeafSystem):
    """Which faults are on, and what they hold: the event-driven half of FaultInjector.

    .. pydrake_system::

        name: FaultModes
        input_ports:
        - state
        output_ports:
        - modes

    Discrete state and ``modes`` output: [active flag per fault; held value per fault]
    (the locked position q_L captured at onset, the square-wave level ±1). Updated by
    Drake events at every fault's ``start`` and ``end``, at square-wave edges and at
    initialization, so switching happens at exact instants. ``modes`` is a state output
    port (no Python runs between events). ``state`` is read only in those events.

    Args:
        plant: the finalized MultibodyPlant the faults act on (its sizes, and the
            position each fault's actuator drives).
        faults: the faults, as :class:`FaultInjector` takes them.
    """

    def __init__(self, plant, faults):
        super().__init__()
        self.faults = tuple(faults)
        q_index, _ = actuated_joint_indices(plant)
        self._fault_q = [int(q_index[f.actuator]) for f in self.faults]
        self._state = self.DeclareVectorInputPort(
            "state", plant.num_positions() + plant.num_velocities()
        )
        n = len(self.faults)
        group = self.DeclareDiscreteState(2 * n)
        self.DeclareStateOutputPort("modes", group)
        self.DeclareInitializationDiscreteUpdateEvent(self._update_modes)
        for t in sorted({t for f in self.faults for t in f.switch_times()}):
            self.DeclarePeriodicDiscreteUpdateEvent(_ONE_SHOT_PERIOD, t, self._update_modes)
        for period, offset in sorted({p for f in self.faults for p in f.event_periods()}):
            self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._update_modes)

    def _update_modes(self, context, discrete_state):
        t = context.get_time()
        old = context.get_discrete_state_vector().CopyToVector()
        new = old.copy()
        x = self._state.Eval(context)
        n = len(self.faults)
        for i, fault in enumerate(self.faults):
            on = fault.active(t)
            new[i] = 1.0 if on else 0.0
            switched_on = on and old[i] < 0.5
            new[n + i] = fault.held_value(t, x[self._fault_q[i]], old[n + i], switched_on)
        discrete_state.get_mutable_vector().SetFromVector(new)


def fault_actuation_expression(faults, q_index, v_index, t, x, u, modes) -> np.ndarray:
    """f = Σ_i active_i f_i(t, q, q̇, u, held_i), one entry per actuator (eqs. 10–14).

    The kernel of :class:`FaultInjector`, for numeric or symbolic arguments.

    Args:
        faults: the faults (a sequence of the :mod:`drake_fdi.faults` dataclasses).
        q_index: per actuator, the index in ``x`` of the position of the joint it drives.
        v_index: per actuator, the index in ``x`` of that joint's velocity.
        t: the time (s).
        x: the plant state [q; v].
        u: the commanded actuation (nu,).
        modes: [active flag per fault; held value per fault] (:class:`FaultModes`).
    """
    u = as_array(u)
    n = len(faults)
    f = [0.0] * len(u)
    for i, fault in enumerate(faults):
        a = fault.actuator
        term = fault.torque(t, x[q_index[a]], x[v_index[a]], u[a], modes[n + i])
        f[a] = f[a] + modes[i] * term
    return np.array(f, dtype=object if u.dtype == object else float)


class FaultInjector(Diagram):
    """Adds actuator faults to the commanded actuation (paper eqs. 10–14).

    .. pydrake_system::

        name: FaultInjector
        input_ports:
        - commanded_actuation
        - state
        output_ports:
        - actuation
        - fault_actuation

    ``commanded_actuation`` u (size nu = plant.num_actuators()) is what the controller
    commands; ``state`` is the plant's state [q; v]. ``actuation`` = u + f is what the
    faulty actuators deliver: connect it to the plant's actuation input port.
    ``fault_actuation`` = f is the ground truth to log. A fault's ``actuator`` indexes
    the plant's actuators; the q and q̇ it reads are those of the joint that actuator
    drives, so under-actuated plants work. Faults superpose.

    Faults switch on and off at exactly ``start`` / ``end``: a :class:`FaultModes`
    LeafSystem declares a Drake event at each such instant (and at the edges of square
    vibrations) and holds which faults are on, the locked positions captured at onset
    and the square-wave levels. The fault actuation itself is evaluated in every
    derivative call, so it runs in C++: :func:`fault_actuation_expression` traced once
    into a ``SymbolicVectorSystem``. Both outputs are direct feedthrough of
    ``commanded_actuation`` and ``state``.

    Args:
        plant: a finalized MultibodyPlant whose actuators drive 1-dof joints.
        faults: a sequence of IncreasedResistance, LossOfEfficiency, LockedJoint and
            Vibration (empty: the block passes the command through, f = 0).
    """

    def __init__(self, plant, faults: Sequence[Fault] = ()):
        super().__init__()
        check_plant(plant)
        check_actuated(plant, who="FaultInjector")
        if isinstance(faults, str) or not hasattr(faults, "__iter__"):
            raise ValueError(f"faults must be a sequence of fault objects, got {faults!r}")
        faults = tuple(faults)
        nu = plant.num_actuators()
        for i, fault in enumerate(faults):
            if not isinstance(fault, _FaultBase):
                raise ValueError(
                    f"faults[{i}] must be a fault object (one of "
                    f"{sorted(FAULT_KINDS)}), got {type(fault).__name__}"
                )
            fault.validate()  # fields may have been set one by one (a YAML loader)
            if fault.actuator >= nu:
                raise ValueError(
                    f"faults[{i}].actuator must be an actuator index in [0, {nu - 1}] "
                    f"(the plant has {nu} actuators), got {fault.actuator}"
                )
        self.faults = faults
        q_index, v_index = actuated_joint_indices(plant)
        nq, nx = plant.num_positions(), plant.num_positions() + plant.num_velocities()

        t = Variable("t")
        u, x, modes = (
            variables("u", nu),
            variables("x", nx),
            variables("modes", 2 * len(faults)),
        )
        with tracing():
            f = fault_actuation_expression(faults, q_index, nq + v_index, t, x, u, modes)
            actuation = u + f
        builder = DiagramBuilder()
        inputs = [("commanded_actuation", u), ("state", x)]
        if faults:
            inputs.append(("modes", modes))
        _, ins, outs = add_symbolic_system(
            builder,
            "fault_actuation",
            inputs=inputs,
            outputs=[("actuation", actuation), ("fault_actuation", f)],
            time=t,
        )
        builder.ExportInput(ins["commanded_actuation"], "commanded_actuation")
        if faults:
            self.modes = builder.AddNamedSystem("fault_modes", FaultModes(plant, faults))
            builder.ConnectInput(
                builder.ExportInput(ins["state"], "state"), self.modes.get_input_port()
            )
            builder.Connect(self.modes.get_output_port(), ins["modes"])
        else:
            self.modes = None
            builder.ExportInput(ins["state"], "state")
        builder.ExportOutput(outs["actuation"], "actuation")
        builder.ExportOutput(outs["fault_actuation"], "fault_actuation")
        builder.BuildInto(self)
        self.set_name("FaultInjector")
