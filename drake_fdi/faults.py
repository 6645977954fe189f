"""Actuator faults, paper eqs. (10)–(14), and the block that injects them.

Each fault is an immutable value object with ``joint`` (0-based actuator index),
``start`` (s) and ``end`` (s, ``None`` = permanent). It is active on
``start <= t < end``. The faulty actuator delivers τ + f (eq. 10) where f is

=====================  ======================================  ==========
fault                  f for the actuated joint i               paper
=====================  ======================================  ==========
IncreasedResistance    −K sgn_ε(q̇_i), K > 0                     eq. (11)
LossOfEfficiency       −K τ_i, K ∈ (0, 1] (1 = free swinging)   eq. (12)
LockedJoint            −τ_i − k_p (q_i − q_L) − k_d q̇_i          eq. (13)
Vibration              K s(2π f (t − start)), s = sin or square eq. (14)
=====================  ======================================  ==========

sgn_ε is the smoothed sign of :mod:`drake_fdi.friction`. The vibration's phase starts
at the onset, so a sine fault switches on without a jump.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import MISSING, dataclass, fields

import numpy as np
from pydrake.multibody.tree import JointActuatorIndex
from pydrake.symbolic import Variable
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem

from drake_fdi._symbolic import add_symbolic_system, as_array, tracing, variables
from drake_fdi._validation import (
    check_finite,
    check_finite_nonnegative,
    check_finite_positive,
    check_plant,
)
from drake_fdi.friction import DEFAULT_VELOCITY_TOLERANCE, smooth_sign

# Period of the events that mark a fault's start or end: far beyond any simulation, so
# each such event fires once.
_ONE_SHOT_PERIOD = 1e12


def _check_window(fault) -> None:
    joint = fault.joint
    if isinstance(joint, bool) or not isinstance(joint, int | np.integer):
        raise ValueError(f"joint must be a non-negative integer, got {joint!r}")
    if joint < 0:
        raise ValueError(f"joint must be a non-negative integer, got {joint!r}")
    object.__setattr__(fault, "joint", int(joint))
    start = check_finite_nonnegative("start", fault.start)
    object.__setattr__(fault, "start", start)
    if fault.end is not None:
        end = check_finite("end", fault.end)
        if end <= start:
            raise ValueError(f"end must be > start ({start!r} s), got {fault.end!r}")
        object.__setattr__(fault, "end", end)


class _FaultBase:
    """Behaviour shared by the fault value objects (not a public type)."""

    kind: str = ""
    pattern_index: int = 0  # the paper's fault-type number j in f_ij (eqs. 11–14)

    def active(self, t):
        """True where ``start <= t < end`` (``t`` scalar or array)."""
        t = np.asarray(t, dtype=float)
        on = t >= self.start
        if self.end is not None:
            on = on & (t < self.end)
        return on if on.ndim else bool(on)

    def switch_times(self) -> tuple[float, ...]:
        """The instants at which the fault switches on or off."""
        return (self.start,) if self.end is None else (self.start, self.end)

    def event_periods(self) -> tuple[tuple[float, float], ...]:
        """(period, offset) of the periodic events the fault needs besides switching."""
        return ()

    def held_value(self, t: float, q: float, previous: float, switched_on: bool) -> float:
        """The value the injector holds in its state for this fault at an event."""
        return 0.0

    @property
    def label(self) -> str:
        """The paper's label, e.g. ``"J1-f2"`` (1-based joint, fault type j)."""
        return f"J{self.joint + 1}-f{self.pattern_index}"

    @property
    def magnitude_value(self) -> float | None:
        """The fault's size K (torque, fraction or amplitude); None for a locked joint."""
        return None

    def to_dict(self) -> dict:
        """Plain data (kind and fields), e.g. for JSON or a worker process."""
        out = {"kind": self.kind}
        out.update({f.name: getattr(self, f.name) for f in fields(self)})
        return out


@dataclass(frozen=True)
class IncreasedResistance(_FaultBase):
    """Increased motion resistance, f = −K sgn_ε(q̇) (paper eq. 11).

    Args:
        joint: 0-based actuator index.
        magnitude: K > 0 (N m, or N for a prismatic joint).
        start: onset time (s), ≥ 0.
        end: time the fault disappears (s, > start), or None for permanent.
        velocity_tolerance: ε of the smoothed sign tanh(q̇/ε).
    """

    joint: int
    magnitude: float
    start: float
    end: float | None = None
    velocity_tolerance: float = DEFAULT_VELOCITY_TOLERANCE

    kind = "resistance"
    pattern_index = 1

    def __post_init__(self):
        _check_window(self)
        object.__setattr__(self, "magnitude", check_finite_positive("magnitude", self.magnitude))
        check_finite_positive("velocity_tolerance", self.velocity_tolerance)

    @property
    def magnitude_value(self) -> float:
        return self.magnitude

    def torque(self, t, q, v, tau, held=0.0):
        """f while active, for the joint's position ``q``, velocity ``v``, command ``tau``."""
        return -self.magnitude * smooth_sign(v, self.velocity_tolerance)


@dataclass(frozen=True)
class LossOfEfficiency(_FaultBase):
    """Loss of actuator efficiency, f = −K τ (paper eq. 12); K = 1 is a free joint.

    Args:
        joint: 0-based actuator index.
        fraction: K ∈ (0, 1], the lost fraction of the commanded torque.
        start: onset time (s), ≥ 0.
        end: time the fault disappears (s, > start), or None for permanent.
    """

    joint: int
    fraction: float
    start: float
    end: float | None = None

    kind = "efficiency"
    pattern_index = 2

    def __post_init__(self):
        _check_window(self)
        k = check_finite("fraction", self.fraction)
        if not 0.0 < k <= 1.0:
            raise ValueError(f"fraction must be in (0, 1], got {self.fraction!r}")
        object.__setattr__(self, "fraction", k)

    @property
    def magnitude_value(self) -> float:
        return self.fraction

    def torque(self, t, q, v, tau, held=0.0):
        return -self.fraction * as_array(tau)


@dataclass(frozen=True)
class LockedJoint(_FaultBase):
    """Locked joint, f = −τ + u(q, q_L), u = −k_p (q − q_L) − k_d q̇ (paper eq. 13).

    The actuator's command is cancelled and a stiff PD law holds the joint at q_L.

    Args:
        joint: 0-based actuator index.
        start: onset time (s), ≥ 0.
        end: time the joint is released (s, > start), or None for permanent.
        position: q_L (rad or m). None: the joint's position at the onset, captured by
            a Drake event at ``start``.
        stiffness: k_p > 0 (N m/rad or N/m).
        damping: k_d ≥ 0 (N m s/rad or N s/m).
    """

    joint: int
    start: float
    end: float | None = None
    position: float | None = None
    stiffness: float = 1e6
    damping: float = 6e3

    kind = "locked"
    pattern_index = 3

    def __post_init__(self):
        _check_window(self)
        if self.position is not None:
            object.__setattr__(self, "position", check_finite("position", self.position))
        object.__setattr__(self, "stiffness", check_finite_positive("stiffness", self.stiffness))
        object.__setattr__(self, "damping", check_finite_nonnegative("damping", self.damping))

    def held_value(self, t, q, previous, switched_on):
        if not switched_on:
            return previous
        return q if self.position is None else self.position

    def torque(self, t, q, v, tau, held=0.0):
        """f while active; ``held`` is the locked position q_L."""
        q_lock = held if self.position is None else self.position
        return -as_array(tau) - self.stiffness * (as_array(q) - q_lock) - self.damping * as_array(v)


_WAVEFORMS = ("sine", "square")


@dataclass(frozen=True)
class Vibration(_FaultBase):
    """Vibration, f = K s(ω (t − start)), ω = 2π ``frequency`` (paper eq. 14).

    The square wave is +K for the first half period after the onset and switches
    at exact instants marked by Drake events (no integrator stumbling on edges).

    Args:
        joint: 0-based actuator index.
        amplitude: K > 0 (N m or N).
        frequency: f > 0 in Hz.
        start: onset time (s), ≥ 0.
        end: time the vibration stops (s, > start), or None for permanent.
        waveform: ``"sine"`` or ``"square"``.
    """

    joint: int
    amplitude: float
    frequency: float
    start: float
    end: float | None = None
    waveform: str = "sine"

    kind = "vibration"
    pattern_index = 4

    def __post_init__(self):
        _check_window(self)
        object.__setattr__(self, "amplitude", check_finite_positive("amplitude", self.amplitude))
        object.__setattr__(self, "frequency", check_finite_positive("frequency", self.frequency))
        if self.waveform not in _WAVEFORMS:
            raise ValueError(f"waveform must be one of {_WAVEFORMS}, got {self.waveform!r}")

    @property
    def magnitude_value(self) -> float:
        return self.amplitude

    def event_periods(self):
        if self.waveform == "square":
            return ((0.5 / self.frequency, self.start),)
        return ()

    def square_level(self, t):
        """±1: the square wave on [start + k/(2f), start + (k+1)/(2f)) is (−1)^k."""
        k = np.floor((np.asarray(t, dtype=float) - self.start) * 2.0 * self.frequency + 1e-6)
        return 1.0 - 2.0 * np.mod(k, 2.0)

    def held_value(self, t, q, previous, switched_on):
        return float(self.square_level(t)) if self.waveform == "square" else 0.0

    def torque(self, t, q, v, tau, held=None):
        """f while active; for the square wave ``held`` is the current ±1 level."""
        if self.waveform == "sine":
            phase = 2.0 * math.pi * self.frequency * (as_array(t) - self.start)
            return self.amplitude * np.sin(phase)
        level = self.square_level(t) if held is None else held
        return self.amplitude * as_array(level)


Fault = IncreasedResistance | LossOfEfficiency | LockedJoint | Vibration

#: Fault kinds by the names the CLI and plain-data configs use.
FAULT_KINDS: dict[str, type] = {
    cls.kind: cls for cls in (IncreasedResistance, LossOfEfficiency, LockedJoint, Vibration)
}


def make_fault(kind: str, **fields_) -> Fault:
    """A fault from plain data, e.g. ``make_fault("efficiency", joint=1, fraction=0.05,
    start=10)``. ValueError for an unknown kind or field."""
    try:
        cls = FAULT_KINDS[kind]
    except KeyError:
        raise ValueError(f"kind must be one of {sorted(FAULT_KINDS)}, got {kind!r}") from None
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(fields_) - known)
    if unknown:
        raise ValueError(
            f"unknown field(s) {unknown} for fault kind {kind!r}; expected {sorted(known)}"
        )
    missing = sorted(
        f.name
        for f in fields(cls)
        if f.name not in fields_ and f.default is MISSING and f.default_factory is MISSING
    )
    if missing:
        raise ValueError(f"fault kind {kind!r} needs field(s) {missing}")
    return cls(**fields_)


def actuated_joint_indices(plant) -> tuple[np.ndarray, np.ndarray]:
    """(position index, velocity index) of the joint each actuator drives.

    Raises ValueError for an actuator on a joint with more than one degree of freedom.
    """
    q_index, v_index = [], []
    for a in range(plant.num_actuators()):
        joint = plant.get_joint_actuator(JointActuatorIndex(a)).joint()
        if joint.num_velocities() != 1 or joint.num_positions() != 1:
            raise ValueError(
                f"plant actuator {a} drives joint {joint.name()!r} with "
                f"{joint.num_velocities()} degrees of freedom; expected a "
                "single-degree-of-freedom (revolute or prismatic) joint"
            )
        q_index.append(joint.position_start())
        v_index.append(joint.velocity_start())
    return np.array(q_index, dtype=int), np.array(v_index, dtype=int)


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
    """

    def __init__(self, plant, faults):
        super().__init__()
        self.faults = tuple(faults)
        q_index, _ = actuated_joint_indices(plant)
        self._fault_q = [int(q_index[f.joint]) for f in self.faults]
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


def fault_torque_expression(faults, q_index, v_index, t, x, tau, modes) -> np.ndarray:
    """f = Σ_i active_i f_i(t, q, q̇, τ, held_i), one entry per actuator (eqs. 10–14).

    The kernel of :class:`FaultInjector`, for numeric or symbolic arguments:
    ``x`` the plant state, ``tau`` the commanded torque, ``modes`` = [active; held].
    """
    tau = as_array(tau)
    n = len(faults)
    f = [0.0] * len(tau)
    for i, fault in enumerate(faults):
        a = fault.joint
        term = fault.torque(t, x[q_index[a]], x[v_index[a]], tau[a], modes[n + i])
        f[a] = f[a] + modes[i] * term
    return np.array(f, dtype=object if tau.dtype == object else float)


class FaultInjector(Diagram):
    """Adds actuator fault torques to the commanded torque (paper eqs. 10–14).

    .. pydrake_system::

        name: FaultInjector
        input_ports:
        - commanded_torque
        - state
        output_ports:
        - torque
        - fault_torque

    ``commanded_torque`` (size nu = plant.num_actuators()) is the controller's output;
    ``state`` is the plant's state [q; v]. ``torque`` = τ + f goes to the plant's
    actuation input; ``fault_torque`` = f is the ground truth to log. A fault's
    ``joint`` indexes actuators; the q and q̇ it reads are those of the joint that
    actuator drives, so under-actuated plants work. Faults superpose.

    Faults switch on and off at exactly ``start`` / ``end``: a :class:`FaultModes`
    LeafSystem declares a Drake event at each such instant (and at the edges of square
    vibrations) and holds which faults are on, the locked positions captured at onset
    and the square-wave levels. The torques themselves are evaluated in every
    derivative call, so they run in C++: :func:`fault_torque_expression` traced once
    into a ``SymbolicVectorSystem``. Both outputs are direct feedthrough of
    ``commanded_torque`` and ``state``.

    Args:
        plant: a finalized MultibodyPlant whose actuators drive 1-dof joints.
        faults: a sequence of IncreasedResistance, LossOfEfficiency, LockedJoint and
            Vibration (empty: the block passes the command through, f = 0).
    """

    def __init__(self, plant, faults: Sequence[Fault] = ()):
        super().__init__()
        check_plant(plant)
        faults = tuple(faults)
        nu = plant.num_actuators()
        for i, fault in enumerate(faults):
            if not isinstance(fault, _FaultBase):
                raise ValueError(
                    f"faults[{i}] must be a fault object (one of "
                    f"{sorted(FAULT_KINDS)}), got {type(fault).__name__}"
                )
            if fault.joint >= nu:
                raise ValueError(
                    f"faults[{i}].joint must be an actuator index in [0, {nu - 1}] "
                    f"(the plant has {nu} actuators), got {fault.joint}"
                )
        self.faults = faults
        q_index, v_index = actuated_joint_indices(plant)
        nq, nx = plant.num_positions(), plant.num_positions() + plant.num_velocities()

        t = Variable("t")
        tau, x, modes = (
            variables("tau", nu),
            variables("x", nx),
            variables("modes", 2 * len(faults)),
        )
        with tracing():
            f = fault_torque_expression(faults, q_index, nq + v_index, t, x, tau, modes)
            torque = tau + f
        builder = DiagramBuilder()
        inputs = [("commanded_torque", tau), ("state", x)]
        if faults:
            inputs.append(("modes", modes))
        _, ins, outs = add_symbolic_system(
            builder,
            "fault_torques",
            inputs=inputs,
            outputs=[("torque", torque), ("fault_torque", f)],
            time=t,
        )
        builder.ExportInput(ins["commanded_torque"], "commanded_torque")
        if faults:
            self.modes = builder.AddNamedSystem("fault_modes", FaultModes(plant, faults))
            builder.ConnectInput(
                builder.ExportInput(ins["state"], "state"), self.modes.get_input_port()
            )
            builder.Connect(self.modes.get_output_port(), ins["modes"])
        else:
            self.modes = None
            builder.ExportInput(ins["state"], "state")
        builder.ExportOutput(outs["torque"], "torque")
        builder.ExportOutput(outs["fault_torque"], "fault_torque")
        builder.BuildInto(self)
        self.set_name("FaultInjector")
