"""The reference a run's robot tracks, as plain data (a Scenario's ``trajectory:``).

- :class:`PaperTrajectory` — the paper's 20 s profile of the 2-link arm (Fig. 1);
- :class:`Waypoints` — a smooth path through positions at given times (a C² cubic
  spline at rest at both ends), for any robot;
- :class:`RandomWaypoints` — waypoints drawn from a seed inside the joint limits: a motion
  nobody tuned for, to judge a decision rule on;
- :class:`~drake_fdi.excitation.ExcitationConfig` — a Fourier excitation designed for
  identification (:mod:`drake_fdi.excitation`), around the robot's ``q0``.

``reference(spec, plant, q0)`` builds the ``PiecewisePolynomial`` q(t) of the plant's
positions. No ``from __future__ import annotations`` here: pydrake's
``yaml_load_typed`` reads the field types at run time.
"""

from dataclasses import dataclass, field

import numpy as np

from drake_fdi._validation import as_finite_vector

__all__ = ["PaperTrajectory", "RandomWaypoints", "Waypoints", "reference"]


@dataclass
class PaperTrajectory:
    """The paper's 20 s reference of its 2-link arm (Fig. 1), started ``q0_offset`` from
    the hanging pose (a second path for validation runs).

    Args:
        q0_offset: per joint (rad), added to the hanging pose [−π/2, 0].
    """

    q0_offset: list[float] = field(default_factory=lambda: [0.0, 0.0])

    def validate(self) -> None:
        as_finite_vector("trajectory.q0_offset", self.q0_offset, 2)


@dataclass
class Waypoints:
    """A path through ``positions`` at ``times``: a cubic spline with continuous
    acceleration, at rest at the first and the last waypoint.

    Args:
        times: increasing times (s), the first 0.
        positions: one row per time, one value per tracked joint (in the plant's
            position order). Each segment's speed must stay within the joint's velocity
            limit (the model's; 50 rad/s or m/s where it states none) and its
            acceleration within 1000 rad/s² or m/s² (plausible bounds): the reference
            is refused naming the waypoint otherwise.
    """

    times: list[float] = field(default_factory=list)
    positions: list[list[float]] = field(default_factory=list)

    def validate(self) -> None:
        t = as_finite_vector("trajectory.times", self.times)
        if len(t) < 2 or t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise ValueError(
                f"trajectory.times must increase from 0 with >= 2 entries, got {self.times!r}"
            )
        if len(self.positions) != len(t):
            raise ValueError(
                f"trajectory.positions must have one row per time ({len(t)}), got "
                f"{len(self.positions)}"
            )
        widths = {len(row) for row in self.positions}
        if len(widths) != 1:
            raise ValueError("trajectory.positions: every row must have the same length")
        for i, row in enumerate(self.positions):
            as_finite_vector(f"trajectory.positions[{i}]", row)


@dataclass
class RandomWaypoints:
    """``count`` waypoints drawn from ``seed``, evenly spaced over ``duration``, from the
    robot's ``q0`` and back to it: a smooth motion nobody tuned for (a cubic spline with
    continuous acceleration through them, as :class:`Waypoints`).

    Each joint's waypoints are drawn independently (so no two joints move in proportion,
    which would make their patterns the same signal: Remark 2), uniformly in q0 ±
    ``amplitude`` × half the joint's range, and clipped to its limits less ``margin`` ×
    its range on each side. A joint without finite limits counts a range of 2π rad (2 m
    for a prismatic joint). The path's speeds must stay within the joint's velocity
    limits (as for :class:`Waypoints`): a draw that does not is refused naming it.

    Args:
        seed: the draw, an integer in [0, 2³²).
        count: waypoints between the start and the end, 1–100.
        duration: s, > 0 (up to 1e5).
        amplitude: the share of each joint's half range the waypoints span, in (0, 1].
        margin: the share of each joint's range kept from either limit, in [0, 0.5).
    """

    seed: int = 0
    count: int = 5
    duration: float = 10.0
    amplitude: float = 0.3
    margin: float = 0.1

    def validate(self) -> None:
        from drake_fdi._validation import check_range

        for name, value, high in (("seed", self.seed, 2**32 - 1), ("count", self.count, 100)):
            low = 0 if name == "seed" else 1
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ValueError(
                    f"trajectory.{name} must be an integer in [{low}, {high}], got {value!r}"
                )
        self.duration = check_range("trajectory.duration", self.duration, 0.0, 1e5)
        self.amplitude = check_range("trajectory.amplitude", self.amplitude, 0.0, 1.0)
        self.margin = check_range("trajectory.margin", self.margin, 0.0, 0.5, low_open=False)
        if self.margin == 0.5:
            raise ValueError("trajectory.margin must be below 0.5 (it leaves no range), got 0.5")

    def waypoints(self, plant, q0) -> Waypoints:
        """The :class:`Waypoints` of this draw.

        Args:
            plant: the finalized MultibodyPlant whose joint limits bound the draw.
            q0: the start and end pose (nq,).
        """
        self.validate()
        q0 = np.asarray(q0, dtype=float)
        lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
        finite = np.isfinite(lower) & np.isfinite(upper)
        span = np.full(len(q0), 2.0 * np.pi)
        for index in plant.GetJointIndices():
            joint = plant.get_joint(index)
            if joint.num_positions() == 1 and joint.type_name() == "prismatic":
                span[joint.position_start()] = 2.0
        span = np.where(finite, upper - lower, span)
        low = np.where(finite, lower + self.margin * span, -np.inf)
        high = np.where(finite, upper - self.margin * span, np.inf)
        rng = np.random.default_rng(self.seed)
        draws = rng.uniform(-1.0, 1.0, size=(self.count, len(q0)))
        inner = np.clip(q0 + self.amplitude * 0.5 * span * draws, low, high)
        times = np.linspace(0.0, self.duration, self.count + 2)
        positions = np.vstack([q0, inner, q0])
        return Waypoints(times=times.tolist(), positions=positions.tolist())


def reference(spec, plant, q0=None):
    """q(t) (a PiecewisePolynomial of the plant's positions) of a trajectory spec.

    Args:
        spec: a :class:`PaperTrajectory`, :class:`Waypoints`, :class:`RandomWaypoints`
            or :class:`~drake_fdi.excitation.ExcitationConfig`.
        plant: the finalized MultibodyPlant whose positions the reference gives.
        q0: the home pose an excitation moves around and random waypoints start from
            (nq,); default 0 (the other specs do not use it).

    Raises:
        ValueError: a spec of another type, or one that does not fit the plant (sizes,
            joint limits).
    """
    from pydrake.trajectories import PiecewisePolynomial

    from drake_fdi.arm import ARM_INITIAL_POSITION, paper_trajectory

    n = plant.num_positions()
    if isinstance(spec, PaperTrajectory):
        spec.validate()
        if n != 2:
            raise ValueError(
                f"trajectory: the paper's trajectory is the 2-link arm's; this robot has {n} "
                "joints (give waypoints or an excitation)"
            )
        return paper_trajectory(ARM_INITIAL_POSITION + np.asarray(spec.q0_offset, dtype=float))
    if isinstance(spec, RandomWaypoints):
        q0 = np.zeros(n) if q0 is None else q0
        try:
            return reference(spec.waypoints(plant, q0), plant)
        except ValueError as e:
            if str(e).startswith("trajectory: waypoint"):  # the draw, not a typed waypoint
                raise ValueError(
                    f"trajectory: !RandomWaypoints seed {spec.seed}: {e}: fewer waypoints "
                    "(count), a smaller amplitude or a longer duration"
                ) from None
            raise
    if isinstance(spec, Waypoints):
        spec.validate()
        q = np.asarray(spec.positions, dtype=float)
        if q.shape[1] != n:
            names = plant.GetPositionNames(add_model_instance_prefix=False, always_add_suffix=False)
            raise ValueError(
                f"trajectory.positions rows must have one value per joint ({n}: "
                f"{', '.join(names)}), got {q.shape[1]}; robot.joints selects the joints a "
                "run tracks and actuates (the others are welded at q0, e.g. a gripper's "
                "fingers)"
            )
        _check_limits(plant, q, "trajectory.positions")
        path = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
            np.asarray(spec.times, dtype=float), q.T, np.zeros(n), np.zeros(n)
        )
        _check_rates(plant, path, spec.times)
        return path
    from drake_fdi.excitation import ExcitationConfig

    if isinstance(spec, ExcitationConfig):
        return _excitation(plant, spec, q0)
    raise ValueError(
        f"trajectory must be a PaperTrajectory, Waypoints, RandomWaypoints or an "
        f"excitation, got "
        f"{type(spec).__name__}"
    )


_DESIGNS: dict = {}


def _excitation(plant, config, q0):
    """The designed excitation's reference (designs cached per process: a campaign's runs
    share their base's design)."""
    from drake_fdi.excitation import design_excitation
    from drake_fdi.regressor import EnergyRegressor

    q0 = np.zeros(plant.num_positions()) if q0 is None else np.asarray(q0, dtype=float)
    regressor = EnergyRegressor(plant)
    key = (
        tuple(regressor.labels),
        tuple(np.round(regressor.parameters(), 12)),
        tuple(plant.GetPositionLowerLimits()),
        tuple(plant.GetPositionUpperLimits()),
        tuple(q0),
        repr(config),
    )
    if key not in _DESIGNS:
        _DESIGNS[key] = design_excitation(plant, config, q0=q0)
    return _DESIGNS[key].trajectory()


#: Plausible bounds on a waypoint path's speed and acceleration where the model states
#: no velocity limit (rad/s or m/s, rad/s² or m/s²): industrial arms reach ~3-6 rad/s
#: and tens of rad/s²; a path past them is a typo (a jump between two close times).
PLAUSIBLE_SPEED = 50.0
PLAUSIBLE_ACCELERATION = 1000.0


def _check_rates(plant, path, times) -> None:
    """ValueError naming the waypoint a segment of ``path`` reaches at a speed above the
    joint's velocity limit (the model's, or :data:`PLAUSIBLE_SPEED` where it states
    none), or at an acceleration above :data:`PLAUSIBLE_ACCELERATION`."""
    names = plant.GetPositionNames(add_model_instance_prefix=False, always_add_suffix=False)
    limits = np.minimum(
        np.abs(plant.GetVelocityLowerLimits()), np.abs(plant.GetVelocityUpperLimits())
    )
    stated = np.isfinite(limits) & (limits > 0)
    limits = np.where(stated, limits, PLAUSIBLE_SPEED)
    unit = ["rad"] * plant.num_positions()
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_positions() == 1 and joint.type_name() == "prismatic":
            unit[joint.position_start()] = "m"
    velocity, acceleration = path.derivative(1), path.derivative(2)
    for i in range(len(times) - 1):
        t = np.linspace(times[i], times[i + 1], 33)
        v = np.abs(np.column_stack([velocity.value(x).ravel() for x in t]))
        a = np.abs(np.column_stack([acceleration.value(x).ravel() for x in t]))
        where = f"trajectory: waypoint {i + 1} (t = {times[i + 1]:g} s)"
        fast = np.flatnonzero(v.max(axis=1) > limits * (1 + 1e-9))
        if fast.size:
            j = fast[0]
            u = f"{unit[j]}/s"
            bound = (
                f"its velocity limit {limits[j]:g} {u} (the model's)"
                if stated[j]
                else f"{PLAUSIBLE_SPEED:g} {u}, a plausible bound (the model states no limit)"
            )
            raise ValueError(
                f"{where} needs joint {names[j]!r} at {v[j].max():.3g} {u} on the way from "
                f"waypoint {i}, above {bound}: move the waypoint or give more time"
            )
        fast = np.flatnonzero(a.max(axis=1) > PLAUSIBLE_ACCELERATION)
        if fast.size:
            j = fast[0]
            raise ValueError(
                f"{where} needs joint {names[j]!r} to accelerate at {a[j].max():.3g} "
                f"{unit[j]}/s² on the way from waypoint {i}, above "
                f"{PLAUSIBLE_ACCELERATION:g} {unit[j]}/s², a plausible bound: move the "
                "waypoint or give more time"
            )


def _check_limits(plant, q, name) -> None:
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    below = np.flatnonzero(np.any(q < lower - 1e-9, axis=0))
    above = np.flatnonzero(np.any(q > upper + 1e-9, axis=0))
    for index in (*below, *above):
        names = plant.GetPositionNames(add_model_instance_prefix=False, always_add_suffix=False)
        raise ValueError(
            f"{name}: joint {names[index]!r} leaves its limits [{lower[index]:g}, {upper[index]:g}]"
        )
