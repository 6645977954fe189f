"""The reference a run's robot tracks, as plain data (a Scenario's ``trajectory:``).

- :class:`PaperTrajectory` — the paper's 20 s profile of the 2-link arm (Fig. 1);
- :class:`Waypoints` — a smooth path through positions at given times (a C² cubic
  spline at rest at both ends), for any robot;
- :class:`~drake_fdi.excitation.ExcitationConfig` — a Fourier excitation designed for
  identification (:mod:`drake_fdi.excitation`), around the robot's ``q0``.

``reference(spec, plant, q0)`` builds the ``PiecewisePolynomial`` q(t) of the plant's
positions. No ``from __future__ import annotations`` here: pydrake's
``yaml_load_typed`` reads the field types at run time.
"""

from dataclasses import dataclass, field

import numpy as np

from drake_fdi._validation import as_finite_vector

__all__ = ["PaperTrajectory", "Waypoints", "reference"]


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
            position order).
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


def reference(spec, plant, q0=None):
    """q(t) (a PiecewisePolynomial of the plant's positions) of a trajectory spec.

    Args:
        spec: a :class:`PaperTrajectory`, :class:`Waypoints` or
            :class:`~drake_fdi.excitation.ExcitationConfig`.
        plant: the finalized MultibodyPlant whose positions the reference gives.
        q0: the home pose an excitation moves around (nq,); default 0 (the other specs
            do not use it).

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
    if isinstance(spec, Waypoints):
        spec.validate()
        q = np.asarray(spec.positions, dtype=float)
        if q.shape[1] != n:
            raise ValueError(
                f"trajectory.positions rows must have one value per joint ({n}), got {q.shape[1]}"
            )
        _check_limits(plant, q, "trajectory.positions")
        return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
            np.asarray(spec.times, dtype=float), q.T, np.zeros(n), np.zeros(n)
        )
    from drake_fdi.excitation import ExcitationConfig

    if isinstance(spec, ExcitationConfig):
        return _excitation(plant, spec, q0)
    raise ValueError(
        f"trajectory must be a PaperTrajectory, Waypoints or an excitation, got "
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


def _check_limits(plant, q, name) -> None:
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    below = np.flatnonzero(np.any(q < lower - 1e-9, axis=0))
    above = np.flatnonzero(np.any(q > upper + 1e-9, axis=0))
    for index in (*below, *above):
        names = plant.GetPositionNames(add_model_instance_prefix=False, always_add_suffix=False)
        raise ValueError(
            f"{name}: joint {names[index]!r} leaves its limits [{lower[index]:g}, {upper[index]:g}]"
        )
