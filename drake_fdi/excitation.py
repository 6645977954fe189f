r"""Excitation trajectories for identification: finite Fourier series, optimized.

A model identified from one motion holds on another only in the parameter directions
the first motion excited (:func:`~drake_fdi.identification.identify_energy_model`'s
``report["excitation"]`` says which). :func:`design_excitation` designs a motion that
excites as many as the robot allows, evenly: per joint a finite Fourier series (Swevers
et al., IEEE T-RA 1997)

    q_i(t) = q0_i + Σ_{l=1..L} a_il sin(l ω t) + b_il (cos(l ω t) − 1),   ω = 2π f,

starting and ending at rest at q0 (q̇ = q̈ = 0 at t = 0 and at the duration: linear
constraints on the coefficients, so the series lives in their null space), inside the
joints' position limits and velocity limits (where the URDF gives them; a joint without
position limits stays within ``max_excursion`` of q0). The coefficients minimize the
condition number of the identification's own window matrix A (the windowed energy
balance, :func:`~drake_fdi.identification.energy_window_matrix`, evaluated on the
reference as if tracked perfectly) with its columns scaled to unit RMS, over the
directions any motion can excite (the structural rank, found once from random states:
a vertical first axis never shows its link's mass, whatever the motion), by SLSQP with
the limits as linear constraints on a grid; the result is scaled back inside the limits
on a fine grid if the grid missed an overshoot.

:class:`ExcitationConfig` is a plain dataclass (YAML-loadable: this module does not use
``from __future__ import annotations``). The result's :meth:`Excitation.trajectory` is a
``PiecewisePolynomial`` for :func:`~drake_fdi.experiment.build_tracking_diagram`.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from drake_fdi._validation import check_range
from drake_fdi.friction import DEFAULT_VELOCITY_TOLERANCE

__all__ = ["Excitation", "ExcitationConfig", "design_excitation"]

#: Samples per period of the highest harmonic where the limits are imposed (then
#: checked on a 1 kHz grid).
CONSTRAINT_SAMPLES_PER_PERIOD = 20
#: The limits enter the optimization as one smooth constraint per joint and bound: a
#: log-sum-exp over the grid of this sharpness (per band width), which keeps the motion
#: within log(samples)/sharpness ≈ 2 % of the band inside its bounds.
LIMIT_SHARPNESS = 300.0
#: The design evaluates A on the reference sampled at this rate (Hz), with windows
#: ending every WINDOW_STRIDE samples.
DESIGN_RATE = 25.0
WINDOW_STRIDE = 2


@dataclass
class ExcitationConfig:
    """An excitation trajectory's design (see the module docstring).

    Args:
        duration: length of the motion (s), > 0.
        harmonics: L, the number of harmonics per joint (≥ 3: five linear rest
            conditions leave 2L − 5 free coefficients when the duration is not a whole
            number of periods).
        base_frequency: f (Hz) of the first harmonic; the highest is L·f.
        amplitude: the fraction of each joint's range (between its position limits,
            centred) and of its velocity limit the motion may use, in (0, 1].
        max_excursion: the farthest a joint goes from q0 (rad or m), > 0: bounds the
            joints without position limits (the paper's arm) and those with wide ones
            (the UR5's ±2π).
        window: T (s) of the identification's windows whose matrix is conditioned.
        iterations: at most this many SLSQP iterations (≥ 0; 0 keeps the random start).
        seed: the seed of the random start (the design is deterministic given it).
    """

    duration: float = 10.0
    harmonics: int = 5
    base_frequency: float = 0.1
    amplitude: float = 0.8
    max_excursion: float = 1.0
    window: float = 1.0
    iterations: int = 100
    seed: int = 0

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        check_range("duration", self.duration, 0.0, 1e5)
        _check_integer("harmonics", self.harmonics, 3, 100)
        check_range("base_frequency", self.base_frequency, 0.0, 1e3)
        check_range("amplitude", self.amplitude, 0.0, 1.0)
        check_range("max_excursion", self.max_excursion, 0.0, 1e3)
        check_range("window", self.window, 0.0, 1e5)
        if self.window >= self.duration:
            raise ValueError(
                f"window must be shorter than duration ({self.duration!r} s), got {self.window!r}"
            )
        _check_integer("iterations", self.iterations, 0, 100000)
        _check_integer("seed", self.seed, 0, 2**32 - 1)
        if self.harmonics * self.base_frequency * 2 * self.window > 1e3:
            raise ValueError(
                f"base_frequency: the highest harmonic ({self.harmonics} × "
                f"{self.base_frequency!r} Hz) is absurdly fast"
            )


def _check_integer(name, value, low, high) -> int:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | np.integer)
        or not (low <= value <= high)
    ):
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
    return int(value)


@dataclass
class Excitation:
    """A designed excitation trajectory (what :func:`design_excitation` returns).

    Attributes:
        config: the design's :class:`ExcitationConfig`.
        q0: the rest position at the start and the end (nq,).
        coefficients: (nq, L, 2): a_il (sine) and b_il (cosine − 1) per joint and
            harmonic.
        condition_number: of the scaled window matrix over the structurally excitable
            directions, on the designed reference.
        initial_condition_number: the same for the random start.
        structural_rank: how many parameter directions any motion excites (inertial
            and friction).
        lower, upper: the position band the motion stays in (nq,).
        velocity_limit: the speed bound per joint (inf where none).
        wall_time: the design's wall time (s).
        history: log(condition number) at every evaluation of the optimization.
    """

    config: ExcitationConfig
    q0: np.ndarray
    coefficients: np.ndarray
    condition_number: float
    initial_condition_number: float
    structural_rank: int
    lower: np.ndarray
    upper: np.ndarray
    velocity_limit: np.ndarray
    wall_time: float = 0.0
    history: list = field(default_factory=list, repr=False)

    def _basis(self, t, derivative: int):
        return _fourier(np.asarray(t, dtype=float), self.config, derivative)

    def positions(self, t) -> np.ndarray:
        """q(t), (N, nq): the series, also beyond the duration (:meth:`trajectory` holds
        q0 there).

        Args:
            t: times (N,) in s.
        """
        return self.q0 + _evaluate(self._basis(t, 0), self.coefficients)

    def velocities(self, t) -> np.ndarray:
        """q̇(t), (N, nq).

        Args:
            t: times (N,) in s.
        """
        return _evaluate(self._basis(t, 1), self.coefficients)

    def accelerations(self, t) -> np.ndarray:
        """q̈(t), (N, nq).

        Args:
            t: times (N,) in s.
        """
        return _evaluate(self._basis(t, 2), self.coefficients)

    def trajectory(self, *, sample_period: float = 1.0 / 128.0):
        """The motion as a cubic Hermite ``PiecewisePolynomial`` through the exact q and
        q̇ every ``sample_period`` s (error O(h⁴): < 1e-9 rad at the default for the
        default config), holding q0 at rest after the duration.

        Args:
            sample_period: the knots' spacing (s), in (0, duration / 4].
        """
        from pydrake.trajectories import PiecewisePolynomial

        duration = self.config.duration
        sample_period = check_range("sample_period", sample_period, 0.0, duration / 4)
        count = int(np.ceil(duration / sample_period)) + 1
        t = np.linspace(0.0, duration, count)
        q, v = self.positions(t), self.velocities(t)
        q[-1], v[-1] = self.q0, 0.0  # exactly at rest (round-off of the series)
        return PiecewisePolynomial.CubicHermite(t, q.T, v.T)


def _fourier(t, config: ExcitationConfig, derivative: int) -> np.ndarray:
    """(N, 2L) basis: the sine and (cosine − 1) terms of each harmonic, differentiated."""
    omega = 2 * np.pi * config.base_frequency * np.arange(1, config.harmonics + 1)
    phase = np.outer(t, omega)
    s, c = np.sin(phase), np.cos(phase)
    if derivative == 0:
        return np.hstack([s, c - 1.0])
    if derivative == 1:
        return np.hstack([omega * c, -omega * s])
    return np.hstack([-(omega**2) * s, -(omega**2) * c])


def _evaluate(basis, coefficients) -> np.ndarray:
    """Σ_l a_il sin + b_il (cos − 1) (or derivatives): (N, 2L) × (nq, L, 2) → (N, nq)."""
    flat = np.concatenate([coefficients[:, :, 0], coefficients[:, :, 1]], axis=1)  # (nq, 2L)
    return basis @ flat.T


def _rest_null_space(config: ExcitationConfig) -> np.ndarray:
    """(2L, k): the coefficient vectors with q̇ = q̈ = 0 at 0 and q = q0, q̇ = q̈ = 0 at
    the duration (q(0) = q0 holds by construction)."""
    zero, end = np.array([0.0]), np.array([config.duration])
    top = 2 * np.pi * config.base_frequency * config.harmonics  # rows of derivative d ÷ top^d
    rows = np.vstack(
        [_fourier(zero, config, d) / top**d for d in (1, 2)]
        + [_fourier(end, config, d) / top**d for d in (0, 1, 2)]
    )
    _, singular, vt = np.linalg.svd(rows)
    rank = int(np.sum(singular > 1e-10 * singular[0]))
    return vt[rank:].T


def _band(plant, config: ExcitationConfig, q0):
    """(lower, upper, velocity limit) per joint; ValueError if q0 is outside."""
    lower = np.asarray(plant.GetPositionLowerLimits(), dtype=float)
    upper = np.asarray(plant.GetPositionUpperLimits(), dtype=float)
    limited = np.isfinite(lower) & np.isfinite(upper)
    lower, upper = np.where(limited, lower, 0.0), np.where(limited, upper, 0.0)
    centre = np.where(limited, 0.5 * (lower + upper), q0)
    half = np.where(limited, 0.5 * (upper - lower) * config.amplitude, np.inf)
    low = np.maximum(centre - half, q0 - config.max_excursion)
    high = np.minimum(centre + half, q0 + config.max_excursion)
    outside = np.flatnonzero(~((low < q0) & (q0 < high)))
    if len(outside):
        i = outside[0]
        raise ValueError(
            f"q0[{i}] = {q0[i]:g} must be inside the band the motion may use, "
            f"({low[i]:g}, {high[i]:g}) (the central {config.amplitude:g} of the joint's "
            "limits): move q0 or raise amplitude"
        )
    velocity = np.asarray(plant.GetVelocityUpperLimits(), dtype=float) * config.amplitude
    velocity = np.where(np.isfinite(velocity) & (velocity > 0), velocity, np.inf)
    return low, high, velocity


class _Design:
    """The design problem: the objective and the limits, in the free coefficients w."""

    def __init__(self, plant, config: ExcitationConfig, q0):
        from drake_fdi._plant import one_dof_joint_mask
        from drake_fdi.regressor import EnergyRegressor

        self.config, self.q0, self.nq = config, q0, plant.num_positions()
        self.regressor = regressor = EnergyRegressor(plant)
        masses = regressor.parameters()[0::10]
        self.columns = np.concatenate(
            [np.arange(10 * k, 10 * k + 10) for k, m in enumerate(masses) if m > 0]
            or [np.zeros(0, dtype=int)]
        )
        self.joints = np.flatnonzero(one_dof_joint_mask(plant))
        self.lower, self.upper, self.velocity = _band(plant, config, q0)
        self.null = _rest_null_space(config)  # (2L, k)
        self.k = self.null.shape[1]
        if self.k == 0:
            raise ValueError(
                f"harmonics: {config.harmonics} harmonics leave no free coefficient once "
                "the motion starts and ends at rest; use more"
            )
        self.t = np.arange(0.0, config.duration + 1e-12, 1.0 / DESIGN_RATE)
        # Windows end at every other sample: consecutive 1 s windows 40 ms apart overlap
        # by 96 %, and a matrix of half the rows stays below the size at which LAPACK's
        # SVD starts threads (measured 30× slower on a loaded 2-core machine).
        self.ends = np.flatnonzero(self.t >= config.window - 1e-12)[::WINDOW_STRIDE]
        self.basis = [_fourier(self.t, config, d) @ self.null for d in (0, 1)]
        highest = config.harmonics * config.base_frequency
        count = int(np.ceil(config.duration * highest * CONSTRAINT_SAMPLES_PER_PERIOD)) + 1
        grid = np.linspace(0.0, config.duration, max(count, 50))
        self.grid = [_fourier(grid, config, d) @ self.null for d in (0, 1)]
        self.columns_excitable, self.structural_rank = self._structure(plant)

    def _structure(self, plant):
        """(columns any motion excites, structural rank of the scaled A): from energy
        differences between random states (inertial) plus two friction columns per joint."""
        rng = np.random.default_rng(12345)
        n = 4 * len(self.columns) + 100  # pairs of states: several per column
        span = np.where(np.isfinite(self.upper - self.lower), self.upper - self.lower, 2.0)
        q = self.lower + rng.uniform(size=(2 * n, self.nq)) * span
        v = rng.uniform(-1.0, 1.0, size=(2 * n, self.nq))
        y = self.regressor.rows(np.hstack([q, v]))[:, self.columns]
        dy = y[:n] - y[n:]
        scale = np.sqrt(np.mean(dy**2, axis=0))
        excitable = scale > 1e-9 * scale.max()
        singular = np.linalg.svd(dy[:, excitable] / scale[excitable], compute_uv=False)
        rank = int(np.sum(singular > 1e-8 * singular[0]))
        excitable = np.concatenate([excitable, np.ones(2 * len(self.joints), dtype=bool)])
        return excitable, rank + 2 * len(self.joints)

    def coefficients(self, w) -> np.ndarray:
        """(nq, L, 2) from the free coefficients w (nq·k,)."""
        full = w.reshape(self.nq, self.k) @ self.null.T  # (nq, 2L)
        L = self.config.harmonics
        return np.stack([full[:, :L], full[:, L:]], axis=2)

    def window_matrix(self, w) -> np.ndarray:
        from drake_fdi.identification import energy_window_matrix

        z = w.reshape(self.nq, self.k)
        x = np.hstack([self.q0 + self.basis[0] @ z.T, self.basis[1] @ z.T])
        a, _ = energy_window_matrix(
            self.regressor,
            self.t,
            x,
            window=self.config.window,
            joints=self.joints,
            velocity_tolerance=DEFAULT_VELOCITY_TOLERANCE,
            columns=self.columns,
            ends=self.ends,
        )
        return a

    def condition(self, w) -> float:
        """σ_1 / σ_r of A with unit-RMS columns (r the structural rank)."""
        a = self.window_matrix(w)[:, self.columns_excitable]
        scale = np.sqrt(np.mean(a**2, axis=0))
        if not np.all(scale > 0):
            return np.inf
        singular = np.linalg.svd(a / scale, compute_uv=False)
        smallest = singular[self.structural_rank - 1]
        return float(singular[0] / smallest) if smallest > 0 else np.inf

    def limits(self, w):
        """(margins, Jacobian): per joint, a smooth lower bound (log-sum-exp, sharpness
        :data:`LIMIT_SHARPNESS`) of the smallest margin to its upper and lower position
        bounds and speed limit on the constraint grid, relative to the band (≥ 0: inside,
        with a little to spare)."""
        z = w.reshape(self.nq, self.k)
        values, jacobian = [], []
        for i in range(self.nq):
            width = self.upper[i] - self.lower[i]
            q = self.q0[i] + self.grid[0] @ z[i]
            bounds = [
                ((q - self.upper[i]) / width, self.grid[0] / width),
                ((self.lower[i] - q) / width, -self.grid[0] / width),
            ]
            if np.isfinite(self.velocity[i]):
                v = self.grid[1] @ z[i]
                scale = 2.0 * self.velocity[i]
                bounds += [
                    ((v - self.velocity[i]) / scale, self.grid[1] / scale),
                    ((-self.velocity[i] - v) / scale, -self.grid[1] / scale),
                ]
            for excess, derivative in bounds:  # excess <= 0 inside
                top = excess.max()
                weights = np.exp(LIMIT_SHARPNESS * (excess - top))
                total = weights.sum()
                values.append(-(top + np.log(total) / LIMIT_SHARPNESS))
                row = np.zeros((self.nq, self.k))
                row[i] = -(weights / total) @ derivative
                jacobian.append(row.ravel())
        return np.array(values), np.array(jacobian)

    def feasible_scale(self, w, grid) -> float:
        """The largest s ≤ 1 with s·w inside the limits on ``grid`` (q0 is inside)."""
        z = w.reshape(self.nq, self.k)
        dq, v = grid[0] @ z.T, grid[1] @ z.T
        s = 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            s = min(s, np.min(np.where(dq > 0, (self.upper - self.q0) / dq, np.inf)))
            s = min(s, np.min(np.where(dq < 0, (self.lower - self.q0) / dq, np.inf)))
            s = min(s, np.min(np.where(np.abs(v) > 0, self.velocity / np.abs(v), np.inf)))
        return float(s)


def design_excitation(plant, config: ExcitationConfig | None = None, *, q0=None) -> Excitation:
    """Designs an excitation trajectory for identifying ``plant`` (module docstring).

    Args:
        plant: a finalized MultibodyPlant with nq = nv (revolute, prismatic and weld
            joints), e.g. the plant :func:`~drake_fdi.experiment.build_tracking_diagram`
            will track the trajectory on.
        config: the :class:`ExcitationConfig` (default ``ExcitationConfig()``).
        q0: the rest position at the start and the end (nq,); default the plant's
            default positions.

    Returns:
        An :class:`Excitation`; ``.trajectory()`` is the tracking reference.
    """
    from scipy.optimize import minimize

    from drake_fdi._plant import check_plant_nq_equals_nv
    from drake_fdi._validation import as_finite_vector

    check_plant_nq_equals_nv(plant)
    config = ExcitationConfig() if config is None else config
    if not isinstance(config, ExcitationConfig):
        raise ValueError(f"config must be an ExcitationConfig, got {type(config).__name__}")
    config.validate()
    nq = plant.num_positions()
    if q0 is None:
        q0 = np.asarray(plant.GetDefaultPositions(), dtype=float)
    q0 = as_finite_vector("q0", q0, nq)
    start = time.perf_counter()
    design = _Design(plant, config, q0)
    rng = np.random.default_rng(config.seed)
    w0 = rng.normal(size=nq * design.k)
    w0 *= 0.9 * design.feasible_scale(w0, design.grid)
    history = []

    def objective(w):
        value = np.log(design.condition(w))
        history.append(float(value))
        return value if np.isfinite(value) else 1e6

    initial = design.condition(w0)
    w = w0
    if config.iterations > 0:
        result = minimize(
            objective,
            w0,
            method="SLSQP",
            constraints=[
                {
                    "type": "ineq",
                    "fun": lambda w: design.limits(w)[0],
                    "jac": lambda w: design.limits(w)[1],
                }
            ],
            options={"maxiter": config.iterations, "ftol": 1e-6},
        )
        w = result.x if design.condition(result.x) <= initial else w0
    fine = np.linspace(0.0, config.duration, int(config.duration * 1000) + 1)
    fine_basis = [_fourier(fine, config, d) @ design.null for d in (0, 1)]
    w = w * min(1.0, design.feasible_scale(w, fine_basis))
    return Excitation(
        config=config,
        q0=q0,
        coefficients=design.coefficients(w),
        condition_number=design.condition(w),
        initial_condition_number=initial,
        structural_rank=design.structural_rank,
        lower=design.lower,
        upper=design.upper,
        velocity_limit=design.velocity,
        wall_time=time.perf_counter() - start,
        history=history,
    )
