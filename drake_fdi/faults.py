"""Actuator faults, paper eqs. (10)–(14): plain dataclasses, validated (pure numpy).

Each fault has ``actuator`` (the 0-based index of the plant's actuator it hits),
``start`` (s) and ``end`` (s, ``None`` = permanent); it is active on
``start <= t < end``. The faulty actuator a, driving joint i, delivers u_a + f (eq. 10):

=====================  =========================================  ==========  ====
fault                  f                                          paper       type
=====================  =========================================  ==========  ====
IncreasedResistance    −K sgn_ε(q̇_i), K > 0                       eq. (11)    f1
LossOfEfficiency       −K u_a, K ∈ (0, 1] (1 = free swinging)     eq. (12)    f2
LockedJoint            −u_a − k_p (q_i − q_L) − k_d q̇_i            eq. (13)    f3
Vibration              K s(2π f (t − start)), s = sin or square   eq. (14)    f4
=====================  =========================================  ==========  ====

The paper numbers the fault types j = 1..4 as above; a pattern or fault label
``"J1-f2"`` reads "loss of efficiency (f2) of the actuator of joint J1"
(:data:`FAULT_TYPES`). On a plant with one actuator per joint in order (the paper's arm,
most arms) the actuator index is the joint index; on others (Drake's Acrobot drives only
its elbow) it is not. The block that injects faults is
:class:`~drake_fdi.injector.FaultInjector`.

Each kind's size K is one field, named by the class's ``size_field`` (``magnitude`` of
a resistance, ``fraction`` of a loss of efficiency, ``amplitude`` of a vibration; a locked
joint has none: its ``stiffness`` is how hard it is held, not how large the fault is) and
read as :attr:`~_FaultBase.size`; the command line, campaigns and records use these.

sgn_ε is the smoothed sign of :mod:`drake_fdi.friction`. The vibration's phase starts
at the onset, so a sine fault switches on without a jump.
"""

import math
from dataclasses import dataclass, fields

import numpy as np

from drake_fdi._numeric import as_array
from drake_fdi._validation import check_finite, check_finite_nonnegative, check_range
from drake_fdi.friction import DEFAULT_VELOCITY_TOLERANCE, smooth_sign

__all__ = [
    "FAULT_KINDS",
    "FAULT_TYPES",
    "Fault",
    "IncreasedResistance",
    "LockedJoint",
    "LossOfEfficiency",
    "Vibration",
    "SIZE_FIELDS",
    "describe_pattern",
    "make_fault",
]

#: The paper's fault types j of f_ij (eqs. 11–14), as used in labels "J1-f2".
FAULT_TYPES = {
    1: "increased resistance",
    2: "loss of efficiency",
    3: "locked joint",
    4: "vibration",
}


def describe_pattern(label: str) -> str:
    """``"J1-f2"`` → ``"J1: loss of efficiency"``; other labels are returned as they are.

    Args:
        label: a pattern or fault label, ``"{name}-f{type}"``.
    """
    name, sep, kind = label.rpartition("-f")
    if sep and kind.isdigit() and int(kind) in FAULT_TYPES:
        return f"{name}: {FAULT_TYPES[int(kind)]}"
    return label


#: Limits on fault parameters: beyond them the values are not actuator faults but numbers
#: that overflow the dynamics (a 1e308 N m resistance) or make the integrator crawl.
MAX_GENERALIZED_FORCE = 1e6  # N m or N: far beyond any robot actuator
MAX_STIFFNESS = 1e9  # N m/rad or N/m, and N m s/rad for damping
MAX_POSITION = 1e3  # rad or m
MAX_FREQUENCY = 1e4  # Hz: above a rigid-body model's validity
_OVERFLOW = "larger values overflow the dynamics or stall the integrator"


def _set(fault, name, value) -> None:
    object.__setattr__(fault, name, value)


def _check_actuator_and_times(fault) -> None:
    """Validates a fault's actuator index and its start and end times (s), in place."""
    actuator = fault.actuator
    if isinstance(actuator, bool) or not isinstance(actuator, int | np.integer) or actuator < 0:
        raise ValueError(
            f"actuator must be a non-negative integer (the 0-based index of the plant's "
            f"actuator), got {actuator!r}"
        )
    _set(fault, "actuator", int(actuator))
    start = check_finite_nonnegative("start", fault.start)
    _set(fault, "start", start)
    if fault.end is not None:
        end = check_finite("end", fault.end)
        if end <= start:
            raise ValueError(f"end must be > start ({start!r} s), got {fault.end!r}")
        _set(fault, "end", end)


class _FaultBase:
    """Behaviour shared by the fault dataclasses (not a public type)."""

    kind: str = ""
    pattern_index: int = 0  # the paper's fault-type number j in f_ij (eqs. 11–14)
    required: tuple = ()  # the fields plain data (make_fault, the CLI) must give
    size_field: str | None = None  # the field holding the fault's size K (None: no size)

    def active(self, t):
        """True where ``start <= t < end``.

        Args:
            t: a time (s) or an array of times.
        """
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
        """The value the injector holds in its state for this fault at an event (0 for
        the faults that hold nothing).

        Args:
            t: the event's time (s).
            q: the position of the joint the fault's actuator drives.
            previous: the value held until the event.
            switched_on: whether the fault switches on at this event.
        """
        return 0.0

    def label(self, names=None) -> str:
        """The fault's label, ``"{name of its actuator}-f{type}"``, e.g. ``"J1-f2"``.

        Args:
            names: one name per actuator (e.g. the names of the joints they drive);
                default: J1, J2, ... by actuator index, as in the paper.
        """
        name = f"J{self.actuator + 1}" if names is None else names[self.actuator]
        return f"{name}-f{self.pattern_index}"

    @property
    def size(self) -> float | None:
        """The fault's size K, the field named by ``size_field`` (torque, fraction or
        amplitude); None for a locked joint."""
        return None if self.size_field is None else float(getattr(self, self.size_field))

    @property
    def magnitude_value(self) -> float | None:
        """Deprecated: :attr:`size`."""
        from drake_fdi._deprecation import warn_renamed

        warn_renamed("Fault.magnitude_value", "Fault.size")
        return self.size

    def to_dict(self) -> dict:
        """Plain data (kind and fields), e.g. for JSON or a worker process."""
        out = {"kind": self.kind}
        out.update({f.name: getattr(self, f.name) for f in fields(self)})
        return out


@dataclass
class IncreasedResistance(_FaultBase):
    """Increased motion resistance, f = −K sgn_ε(q̇) (paper eq. 11).

    Args:
        actuator: 0-based index of the plant's actuator (not of a joint).
        magnitude: K > 0 (N m, or N for a prismatic joint).
        start: onset time (s), ≥ 0.
        end: time the fault disappears (s, > start), or None for permanent.
        velocity_tolerance: ε of the smoothed sign tanh(q̇/ε).
    """

    actuator: int = 0
    magnitude: float = 1.0
    start: float = 0.0
    end: float | None = None
    velocity_tolerance: float = DEFAULT_VELOCITY_TOLERANCE

    required = ("actuator", "magnitude", "start")
    size_field = "magnitude"
    kind = "resistance"
    pattern_index = 1

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """ValueError naming the first bad field; converts the fields (as construction does,
        e.g. after a YAML loader set them one by one)."""
        _check_actuator_and_times(self)
        _set(
            self,
            "magnitude",
            check_range("magnitude", self.magnitude, 0.0, MAX_GENERALIZED_FORCE, why=_OVERFLOW),
        )
        tolerance = check_range("velocity_tolerance", self.velocity_tolerance, 0.0, 1e3)
        _set(self, "velocity_tolerance", tolerance)

    def torque(self, t, q, v, u, held=0.0):
        """f = −K sgn_ε(q̇) while active (numeric or pydrake.symbolic).

        Args:
            t: the time (s).
            q: the position of the joint the actuator drives.
            v: that joint's velocity.
            u: the actuator's commanded actuation.
            held: the value :class:`~drake_fdi.injector.FaultModes` holds for the fault (unused).
        """
        return -self.magnitude * smooth_sign(v, self.velocity_tolerance)


@dataclass
class LossOfEfficiency(_FaultBase):
    """Loss of actuator efficiency, f = −K u (paper eq. 12); K = 1 is a free joint.

    Args:
        actuator: 0-based index of the plant's actuator (not of a joint).
        fraction: K ∈ (0, 1], the lost fraction of the commanded torque.
        start: onset time (s), ≥ 0.
        end: time the fault disappears (s, > start), or None for permanent.
    """

    actuator: int = 0
    fraction: float = 0.05
    start: float = 0.0
    end: float | None = None

    required = ("actuator", "fraction", "start")
    size_field = "fraction"
    kind = "efficiency"
    pattern_index = 2

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """ValueError naming the first bad field; converts the fields (as construction does,
        e.g. after a YAML loader set them one by one)."""
        _check_actuator_and_times(self)
        _set(self, "fraction", check_range("fraction", self.fraction, 0.0, 1.0))

    def torque(self, t, q, v, u, held=0.0):
        """f = −K u while active (numeric or pydrake.symbolic).

        Args:
            t: the time (s).
            q: the position of the joint the actuator drives.
            v: that joint's velocity.
            u: the actuator's commanded actuation.
            held: the value :class:`~drake_fdi.injector.FaultModes` holds for the fault (unused).
        """
        return -self.fraction * as_array(u)


@dataclass
class LockedJoint(_FaultBase):
    """Locked joint, f = −u − k_p (q − q_L) − k_d q̇ (paper eq. 13).

    The actuator's command is cancelled and a stiff PD law holds the joint it drives
    at q_L.

    Args:
        actuator: 0-based index of the plant's actuator (not of a joint).
        start: onset time (s), ≥ 0.
        end: time the joint is released (s, > start), or None for permanent.
        position: q_L (rad or m). None: the joint's position at the onset, captured by
            a Drake event at ``start``.
        stiffness: k_p > 0 (N m/rad or N/m).
        damping: k_d ≥ 0 (N m s/rad or N s/m).
    """

    actuator: int = 0
    start: float = 0.0
    end: float | None = None
    position: float | None = None
    stiffness: float = 1e6
    damping: float = 6e3

    required = ("actuator", "start")
    kind = "locked"
    pattern_index = 3

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """ValueError naming the first bad field; converts the fields (as construction does,
        e.g. after a YAML loader set them one by one)."""
        _check_actuator_and_times(self)
        if self.position is not None:
            _set(
                self,
                "position",
                check_range("position", self.position, -MAX_POSITION, MAX_POSITION, low_open=False),
            )
        _set(
            self,
            "stiffness",
            check_range("stiffness", self.stiffness, 0.0, MAX_STIFFNESS, why=_OVERFLOW),
        )
        _set(
            self,
            "damping",
            check_range("damping", self.damping, 0.0, MAX_STIFFNESS, low_open=False, why=_OVERFLOW),
        )

    def held_value(self, t, q, previous, switched_on):
        """q_L: the joint's position when the fault switches on (or ``position``), else
        the value held.

        Args:
            t: the event's time (s).
            q: the position of the joint the fault's actuator drives.
            previous: the value held until the event.
            switched_on: whether the fault switches on at this event.
        """
        if not switched_on:
            return previous
        return q if self.position is None else self.position

    def torque(self, t, q, v, u, held=0.0):
        """f = −u − k_p (q − q_L) − k_d q̇ while active (numeric or pydrake.symbolic).

        Args:
            t: the time (s).
            q: the position of the joint the actuator drives.
            v: that joint's velocity.
            u: the actuator's commanded actuation.
            held: the value :class:`~drake_fdi.injector.FaultModes` holds for the fault:
                the locked position q_L captured at the onset (used when ``position`` is
                None).
        """
        q_lock = held if self.position is None else self.position
        return -as_array(u) - self.stiffness * (as_array(q) - q_lock) - self.damping * as_array(v)


_WAVEFORMS = ("sine", "square")


@dataclass
class Vibration(_FaultBase):
    """Vibration, f = K s(ω (t − start)), ω = 2π ``frequency`` (paper eq. 14).

    The square wave is +K for the first half period after the onset and switches
    at exact instants marked by Drake events (no integrator stumbling on edges).

    Args:
        actuator: 0-based index of the plant's actuator (not of a joint).
        amplitude: K > 0 (N m or N).
        frequency: f > 0 in Hz.
        start: onset time (s), ≥ 0.
        end: time the vibration stops (s, > start), or None for permanent.
        waveform: ``"sine"`` or ``"square"``.
    """

    actuator: int = 0
    amplitude: float = 1.0
    frequency: float = 1.0
    start: float = 0.0
    end: float | None = None
    waveform: str = "sine"

    required = ("actuator", "amplitude", "frequency", "start")
    size_field = "amplitude"
    kind = "vibration"
    pattern_index = 4

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """ValueError naming the first bad field; converts the fields (as construction does,
        e.g. after a YAML loader set them one by one)."""
        _check_actuator_and_times(self)
        _set(
            self,
            "amplitude",
            check_range("amplitude", self.amplitude, 0.0, MAX_GENERALIZED_FORCE, why=_OVERFLOW),
        )
        _set(
            self,
            "frequency",
            check_range(
                "frequency",
                self.frequency,
                0.0,
                MAX_FREQUENCY,
                why="beyond a rigid-body model and the simulator's steps",
            ),
        )
        if not isinstance(self.waveform, str) or self.waveform not in _WAVEFORMS:
            raise ValueError(f"waveform must be one of {_WAVEFORMS}, got {self.waveform!r}")

    def event_periods(self):
        if self.waveform == "square":
            return ((0.5 / self.frequency, self.start),)
        return ()

    def square_level(self, t):
        """±1: the square wave on [start + k/(2f), start + (k+1)/(2f)) is (−1)^k.

        Args:
            t: a time (s) or an array of times.
        """
        k = np.floor((np.asarray(t, dtype=float) - self.start) * 2.0 * self.frequency + 1e-6)
        return 1.0 - 2.0 * np.mod(k, 2.0)

    def held_value(self, t, q, previous, switched_on):
        """The square wave's level ±1 at ``t`` (0 for a sine).

        Args:
            t: the event's time (s): an edge of the square wave, or the onset.
            q: the joint's position (unused).
            previous: the value held until the event (unused).
            switched_on: whether the fault switches on at this event (unused).
        """
        return float(self.square_level(t)) if self.waveform == "square" else 0.0

    def torque(self, t, q, v, u, held=None):
        """f = K s(2π f (t − start)) while active (numeric or pydrake.symbolic).

        Args:
            t: the time (s).
            q: the position of the joint the actuator drives.
            v: that joint's velocity.
            u: the actuator's commanded actuation.
            held: the value :class:`~drake_fdi.injector.FaultModes` holds for the fault:
                for the square wave its current ±1 level (None: computed from ``t``);
                unused by a sine.
        """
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

#: The field holding each kind's size K (the kinds that have one).
SIZE_FIELDS: dict[str, str] = {
    kind: cls.size_field for kind, cls in FAULT_KINDS.items() if cls.size_field
}


def make_fault(kind: str, **fields_) -> Fault:
    """A fault from plain data, e.g. ``make_fault("efficiency", actuator=1, fraction=0.05,
    start=10)``.

    Args:
        kind: one of :data:`FAULT_KINDS` (``"resistance"``, ``"efficiency"``,
            ``"locked"``, ``"vibration"``).
        **fields_: the kind's fields; its ``required`` ones must be given (the
            dataclasses give every field a default so that YAML loaders can build them;
            plain data must say what it means).

    Raises:
        ValueError: for an unknown kind or field, or a missing required one.
    """
    try:
        cls = FAULT_KINDS[kind]
    except (KeyError, TypeError):
        raise ValueError(f"kind must be one of {sorted(FAULT_KINDS)}, got {kind!r}") from None
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(fields_) - known)
    if unknown:
        raise ValueError(
            f"unknown field(s) {unknown} for fault kind {kind!r}; expected {sorted(known)}"
        )
    missing = sorted(set(cls.required) - set(fields_))
    if missing:
        raise ValueError(f"fault kind {kind!r} needs field(s) {missing}")
    return cls(**fields_)
