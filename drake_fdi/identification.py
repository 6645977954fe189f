r"""Identification of the monitor's energy model from a nominal log.

The windowed energy balance of a fault-free run (:class:`~drake_fdi.energy.EnergyBalance`,
eqs. 15–16),

    r(t) = E(t) − E(t − T) − ∫_{t−T}^t q̇ᵀ(Bu − τ_F − Dq̇) dξ = 0,

is linear in each rigid group's ten inertial parameters π (E = Y(q, q̇)·π,
:mod:`drake_fdi.regressor`; a group is a moving body and the bodies welded to it) and in
a per-joint Coulomb + viscous correction δ = (δF_C, δF_V) of the prior friction τ_F⁰:

    r(t) = ΔY(t)·π + Σᵢ δF_C,ᵢ Δ∫ q̇ᵢ sgn_ε(q̇ᵢ) + δF_V,ᵢ Δ∫ q̇ᵢ²  −  Δ∫ q̇ᵀ(Bu − τ_F⁰ − Dq̇)
         = A(t)·θ − b(t),   θ = [π; δ]

(Δ the windowed difference c(t) − c(t − T) of :func:`~drake_fdi._signals.
windowed_difference`, the same kernel as the residual's; the supplied power is
:meth:`EnergyBalance.supplied_power` of the prior). Groups that are massless in the prior
(a tool frame alone on a joint) stay massless and have no columns.

The steps of :func:`identify_energy_model`:

1. :class:`_Windows`: A and b for windows ending at every ``stride``-th sample.
2. :func:`_cross_validate`: θ is fitted by ridge least squares toward the prior θ₀ =
   [π⁰; 0], λ‖θ − θ₀‖² in SI units (kg, kg m, kg m², N m; λ in J² per unit²), so that
   directions the data does not excite — base-parameter combinations, a planar arm's
   out-of-plane inertias — stay at the prior. (Measured on the shared Panda run with
   drake_fdi 0.2: ridge in SI units left a held-out residual std of 0.30–0.32 J, the
   same ridge on columns scaled to unit RMS 0.46–0.48 J.) λ is chosen by blocked
   cross-validation: the log is cut into contiguous blocks of ``block`` s (adjacent
   samples are correlated; random splits would leak), alternating blocks form two folds,
   each fold is fitted and evaluated on the windows wholly inside the other's blocks,
   and the λ with the smallest held-out RMS wins.
3. :func:`_consistent_fit`: the fit at that λ, physically consistent (below), on each
   fold (for the held-out figures) and on all windows (the returned model) alike.
4. :func:`_excitation`: which parameter directions the log excited (singular values,
   rank, and per group the data weight of each parameter).
5. :func:`_model_of` writes θ into a plant context; :func:`_report` evaluates the
   returned model and the prior on the log through :class:`EnergyBalance` itself.

Physical consistency. A group's parameters are realizable by a mass distribution iff its
pseudo-inertia J = [[Σ, h], [hᵀ, m]] ⪰ 0 (Σ = ½ tr(I)·1 − I, h = m c; Wensing et al.
2017): this holds the mass > 0, the central inertia positive semi-definite and the
triangle inequality together. J is linear in π, so the ridge objective under J_g ⪰ 0 for
every group is a convex problem (a semidefinite program). When the ridge solution has
inconsistent groups, :func:`_barrier_fit` solves it to its global optimum by the log-det
barrier method (Newton steps from the prior, which is consistent); the report names the
groups that were inconsistent and what the constraint cost. (Measured on the shared
Panda run with drake_fdi 0.3: 0.2 s per fit; the earlier Cholesky-factored least squares
stopped at its 250 evaluations after 4–10 s with a 2–3 % higher objective, and similar
held-out figures.)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from drake_fdi._plant import check_plant_nq_equals_nv, one_dof_joint_mask
from drake_fdi._signals import windowed_difference
from drake_fdi._validation import as_log, check_finite, check_finite_positive, check_range
from drake_fdi.friction import (
    DEFAULT_VELOCITY_TOLERANCE,
    CorrectedFriction,
    CoulombViscousFriction,
    check_friction,
    smooth_sign,
)
from drake_fdi.model import EnergyModel, resolve_model
from drake_fdi.regressor import PARAMETER_NAMES, EnergyRegressor, inconsistency, pseudo_inertia

__all__ = [
    "DEFAULT_MAX_WINDOWS",
    "DEFAULT_REGULARIZATION",
    "identify_energy_model",
    "inconsistent_bodies",
]
#: The λ grid of the ridge (J² per SI unit² of the parameters).
DEFAULT_REGULARIZATION = tuple(np.logspace(-6, 5, 23))
#: Windows to fit at most by default (the stride is chosen to stay below): overlapping
#: 1 s windows every few ms carry the same information as every 1 ms.
DEFAULT_MAX_WINDOWS = 4000
#: A parameter whose data weight (the diagonal of the ridge's (AᵀA + λ)⁻¹AᵀA) is at
#: least this is "identified"; at most :data:`PRIOR_WEIGHT`, "left at the prior"; in
#: between, it is known only in combinations with others (base parameters).
IDENTIFIED_WEIGHT = 0.99
PRIOR_WEIGHT = 0.01
#: Singular values below this × the largest count as not excited (the report's
#: ``excitation.rank``; of A with its columns scaled to unit RMS, so that the rank does
#: not depend on the units — the fit itself is in SI units, see the module docstring).
RANK_TOLERANCE = 1e-8


def inconsistent_bodies(regressor: EnergyRegressor, parameters) -> dict[str, str]:
    """{group name: what is wrong} for the rigid groups whose π is not physically
    consistent (:func:`~drake_fdi.regressor.inconsistency`: mass ≤ 0, or a central
    rotational inertia that is not positive semi-definite or violates the triangle
    inequality). Massless groups (all ten parameters 0, e.g. a tool frame) are fine.

    Args:
        regressor: the plant's :class:`~drake_fdi.regressor.EnergyRegressor`.
        parameters: π of every group (10·groups,), in the regressor's column order.
    """
    problems = {}
    for group, pi in zip(regressor.groups, np.asarray(parameters).reshape(-1, 10), strict=True):
        reason = inconsistency(pi)
        if reason:
            problems[group.name] = reason
    return problems


def _cumulative(t, f) -> np.ndarray:
    """∫_{t0}^t f dξ by the trapezoidal rule (as EnergyBalance.fault_energy), f (N, k)."""
    steps = 0.5 * (f[1:] + f[:-1]) * np.diff(t)[:, None]
    return np.vstack([np.zeros((1, f.shape[1])), np.cumsum(steps, axis=0)])


def energy_window_matrix(
    regressor: EnergyRegressor,
    t,
    x,
    *,
    window: float,
    joints,
    velocity_tolerance: float = DEFAULT_VELOCITY_TOLERANCE,
    columns=None,
    ends=None,
    extra=None,
):
    """A of the windowed energy balance (module docstring) on a log: rows are windows.

    The kernel the identification and :mod:`drake_fdi.excitation`'s design share; its
    arguments are not checked (its callers have).

    Args:
        regressor: the plant's :class:`~drake_fdi.regressor.EnergyRegressor`.
        t: sample times (N,), increasing.
        x: states (N, nq + nv).
        window: T (s).
        joints: the velocity indices whose friction is corrected (two columns each:
            Δ∫ q̇ sgn_ε(q̇) and Δ∫ q̇²).
        velocity_tolerance: ε of the smoothed sign.
        columns: the regressor's columns to keep (default all).
        ends: the sample indices where the windows end (default every sample at least
            T after the first).
        extra: more integrands (N, k) whose windowed integrals are returned too.

    Returns:
        (A, ends) or, with ``extra``, (A, ends, Δ∫ extra).
    """
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    v = x[:, regressor.nq :][:, joints]
    integrands = [v * smooth_sign(v, velocity_tolerance), v * v]
    if extra is not None:
        integrands.append(np.asarray(extra, dtype=float).reshape(len(t), -1))
    cumulative = _cumulative(t, np.hstack(integrands))
    y = regressor.rows(x)
    if columns is not None:
        y = y[:, columns]
    if ends is None:
        ends = np.flatnonzero(t - t[0] >= window - 1e-12)
    n_friction = 2 * len(joints)
    delta = windowed_difference(t, np.hstack([y, cumulative]), window)[ends]
    a = delta[:, : y.shape[1] + n_friction]
    if extra is None:
        return a, ends
    return a, ends, delta[:, y.shape[1] + n_friction :]


#: The complex step of the regressor's derivatives (as :mod:`drake_fdi._lagrangian`).
_COMPLEX_STEP = 1e-30
#: The momentum balance's plant terms are integrated on a grid of at most this spacing
#: (s): ∂L/∂q is a smooth function of the state; Bu − τ_F is integrated at every sample.
MOMENTUM_GRID = 1.0 / 256.0
#: Grid points whose complex-step rows are evaluated at once (bounded memory).
_MOMENTUM_CHUNK = 256


def _momentum_rows(regressor: EnergyRegressor, x, columns) -> tuple[np.ndarray, np.ndarray]:
    """(∂Y/∂q̇, ∂(K − P)/∂q) rows of states x (n, nq + nv): (n, nv, p) and (n, nq, p), the
    regressor's ``columns``, by complex steps (exact: Y is analytic in x). K = Y(q, q̇) −
    Y(q, 0) and P = Y(q, 0), so p = M(q)q̇ = ∂Y/∂q̇·π and ∂L/∂q = (∂Y/∂q − 2∂P/∂q)·π."""
    n, nq = len(x), regressor.nq
    nx = x.shape[1]
    eye = _COMPLEX_STEP * np.eye(nx)
    rest = x.copy()
    rest[:, nq:] = 0.0
    moved = (x[None, :, :] + 1j * eye[:, None, :]).reshape(-1, nx)
    moved_rest = (rest[None, :, :] + 1j * eye[:nq, None, :]).reshape(-1, nx)
    rows = regressor.rows(np.concatenate([moved, moved_rest]))[:, columns].imag / _COMPLEX_STEP
    grad = rows[: nx * n].reshape(nx, n, -1)  # ∂Y/∂x_k, k over [q; v]
    grad_p = rows[nx * n :].reshape(nq, n, -1)  # ∂P/∂q_k
    momentum = np.swapaxes(grad[nq:], 0, 1)  # (n, nv, p)
    lagrangian_q = np.swapaxes(grad[:nq] - 2.0 * grad_p, 0, 1)  # (n, nq, p)
    return momentum, lagrangian_q


def momentum_window_matrix(
    regressor: EnergyRegressor,
    t,
    x,
    *,
    window: float,
    joints,
    velocity_tolerance: float,
    columns,
    ends,
    supplied_torque,
):
    r"""A and b of the windowed momentum balance on a log: one equation per window and
    generalized velocity j,

        Δp_j − Δ∫ ∂L/∂q_j = Δ∫ (Bu − τ_F⁰ − Dq̇)_j,   p = ∂L/∂q̇ = M(q)q̇,

    (the Euler–Lagrange equations integrated over the window: no accelerations), linear
    in the same π as the energy balance, and in the same friction corrections: joint f's
    (δF_C, δF_V) add Δ∫ sgn_ε(q̇_f) and Δ∫ q̇_f to its own equation. p is evaluated at
    the window ends, ∂L/∂q on a grid of :data:`MOMENTUM_GRID` (trapezoid), the supplied
    torque at every sample.

    Args:
        regressor: the plant's :class:`~drake_fdi.regressor.EnergyRegressor`.
        t: sample times (N,), increasing.
        x: states (N, nq + nv).
        window: T (s).
        joints: the velocity indices whose friction is corrected.
        velocity_tolerance: ε of the smoothed sign.
        columns: the regressor's columns to keep.
        ends: the sample indices where the windows end (each at least T after t[0]).
        supplied_torque: Bu − τ_F⁰ − Dq̇ of the prior at every sample (N, nv).

    Returns:
        (A (windows, nv, p), b (windows, nv)), p = len(columns) + 2·len(joints) in the
        energy design's column order.
    """
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    nq, nv = regressor.nq, x.shape[1] - regressor.nq
    columns = np.asarray(columns, dtype=int)
    step = max(1, int(round(MOMENTUM_GRID / max(float(np.median(np.diff(t))), 1e-12))))
    grid = np.unique(np.concatenate([np.arange(0, len(t), step), [len(t) - 1]]))
    lq = np.empty((len(grid), nq, len(columns)))
    p_grid = np.empty((len(grid), nv, len(columns)))
    for k in range(0, len(grid), _MOMENTUM_CHUNK):
        part = grid[k : k + _MOMENTUM_CHUNK]
        p_grid[k : k + len(part)], lq[k : k + len(part)] = _momentum_rows(
            regressor, x[part], columns
        )
    tg = t[grid]
    steps = 0.5 * (lq[1:] + lq[:-1]) * np.diff(tg)[:, None, None]
    lq_integral = np.concatenate([np.zeros((1,) + lq.shape[1:]), np.cumsum(steps, axis=0)])
    t_end = t[ends]
    t_start = t_end - window
    flat = lq_integral.reshape(len(tg), -1)

    def at(times, values):
        return np.stack([np.interp(times, tg, values[:, i]) for i in range(values.shape[1])], 1)

    lq_window = (at(t_end, flat) - at(t_start, flat)).reshape(len(ends), nq, len(columns))
    momentum_end = np.concatenate(
        [
            _momentum_rows(regressor, x[ends[k : k + _MOMENTUM_CHUNK]], columns)[0]
            for k in range(0, len(ends), _MOMENTUM_CHUNK)
        ]
    )
    # p at the window starts: on the grid, interpolated (p is smooth)
    momentum_start = at(t_start, p_grid.reshape(len(tg), -1)).reshape(momentum_end.shape)
    inertial = momentum_end - momentum_start - lq_window  # (W, nv, p_inertial)
    v = x[:, nq:]
    joints = np.asarray(joints, dtype=int)
    fine = _cumulative(
        t,
        np.hstack([smooth_sign(v[:, joints], velocity_tolerance), v[:, joints], supplied_torque]),
    )
    delta = windowed_difference(t, fine, window)[ends]
    nj = len(joints)
    friction = np.zeros((len(ends), nv, 2 * nj))
    for f, j in enumerate(joints):
        friction[:, j, f] = delta[:, f]
        friction[:, j, nj + f] = delta[:, nj + f]
    return np.concatenate([inertial, friction], axis=2), delta[:, 2 * nj :]


class _Windows:
    """Step 1: A(t) and b(t) of every window (see the module docstring), in SI units.

    Attributes:
        regressor: the plant's EnergyRegressor.
        columns: the regressor columns that are fitted (the groups massive in the prior).
        groups: the fitted groups, in θ's order (10 entries each).
        friction_joints: the velocity indices of the 1-dof joints that move.
        a, b: the windows' A and b; t_end, t_start their end and start times.
        theta0: the prior θ₀; prior_parameters: the prior's π of every group.
        excited: per column of A, whether any window excites it.
    """

    def __init__(self, plant, t, x, u, *, prior: EnergyModel, window, stride, momentum=False):
        from drake_fdi.energy import EnergyBalance

        self.regressor = regressor = EnergyRegressor(plant)
        self.prior_parameters = regressor.parameters(prior.plant_context)
        masses = self.prior_parameters[0::10]
        self.groups = [g for g, m in zip(regressor.groups, masses, strict=True) if m > 0]
        self.massless = [g.name for g, m in zip(regressor.groups, masses, strict=True) if m <= 0]
        self.columns = np.concatenate(
            [np.arange(10 * k, 10 * k + 10) for k, m in enumerate(masses) if m > 0]
            or [np.zeros(0, dtype=int)]
        )
        ends = np.flatnonzero(t - t[0] >= window - 1e-12)[::stride]
        if len(ends) < 10:
            raise ValueError(
                f"the log must span well over one window: it lasts {t[-1] - t[0]:g} s and "
                f"holds {len(ends)} windows of {window:g} s"
            )
        nq = plant.num_positions()
        v = x[:, nq:]
        if not np.any(v):
            raise ValueError(
                "x: the robot does not move in the log (every velocity is 0): "
                "identification needs a log in which the robot moves (e.g. along "
                "drake_fdi.excitation.design_excitation's trajectory)"
            )
        self.friction_joints = np.flatnonzero(one_dof_joint_mask(plant) & np.any(v, axis=0))
        eps = getattr(prior.friction, "velocity_tolerance", DEFAULT_VELOCITY_TOLERANCE)
        power = EnergyBalance(plant, prior).supplied_power(x, u)
        self.a, self.ends, supplied = energy_window_matrix(
            regressor,
            t,
            x,
            window=window,
            joints=self.friction_joints,
            velocity_tolerance=eps,
            columns=self.columns,
            ends=ends,
            extra=power,
        )
        self.b = supplied[:, 0]
        # The momentum balance (one equation per window and joint), when asked for; the
        # weights of the two balances are set by identify_energy_model (1 and 0: energy).
        self.am = self.bm = None
        self.energy_weight, self.momentum_weights = 1.0, np.zeros(0)
        if momentum:
            self.am, self.bm = momentum_window_matrix(
                regressor,
                t,
                x,
                window=window,
                joints=self.friction_joints,
                velocity_tolerance=eps,
                columns=self.columns,
                ends=self.ends,
                supplied_torque=EnergyBalance(plant, prior).supplied_torque(x, u),
            )
            self.momentum_weights = np.zeros(self.am.shape[1])
        self.t_end = t[self.ends]
        self.t_start = self.t_end - window
        self.theta0 = np.concatenate(
            [self.prior_parameters[self.columns], np.zeros(2 * len(self.friction_joints))]
        )
        design = (
            self.a if self.am is None else np.vstack([self.a, self.am.reshape(-1, self.a.shape[1])])
        )
        scale = np.sqrt(np.mean(design**2, axis=0))
        self.excited = scale > 1e-9 * scale.max() if scale.max() > 0 else scale > 0
        if not self.excited.any():
            raise ValueError(
                "x: the robot's energy does not change in the log: identification needs "
                "a log in which the robot moves"
            )
        joint_names = _joint_names_of_velocities(plant, self.friction_joints)
        self.labels = [regressor.labels[c] for c in self.columns] + [
            f"{name}.{kind}" for kind in ("coulomb", "viscous") for name in joint_names
        ]
        self.joint_names = joint_names

    @property
    def num_inertial(self) -> int:
        return len(self.columns)

    def full_parameters(self, theta) -> np.ndarray:
        """π of every group of the regressor from θ (massless groups stay 0)."""
        pi = self.prior_parameters.copy()
        pi[self.columns] = theta[: self.num_inertial]
        return pi

    def residual(self, theta, rows=slice(None)):
        """The energy balance's residual (J) of θ on the windows ``rows``."""
        return self.a[rows] @ theta - self.b[rows]

    def momentum_residual(self, theta, rows=slice(None)):
        """The momentum balance's residual (N m s) of θ, (windows, nv)."""
        return np.einsum("wjp,p->wj", self.am[rows], theta) - self.bm[rows]

    def stacked(self, rows=slice(None)):
        """(A, b) of the fitted equations on the windows ``rows``: the energy balance ×
        ``energy_weight`` and, with the momentum balance, each joint's equation × its
        weight (so that each is in units of the energy balance's noise)."""
        a, b = self.energy_weight * self.a[rows], self.energy_weight * self.b[rows]
        if self.am is None or not self.momentum_weights.any():
            return a, b
        w = self.momentum_weights
        am = (self.am[rows] * w[None, :, None]).reshape(-1, a.shape[1])
        return np.vstack([a, am]), np.concatenate([b, (self.bm[rows] * w).ravel()])

    def normal(self, rows=slice(None)):
        """(AᵀA, Aᵀb) of :meth:`stacked` on ``rows``, kept for the weights and rows they
        were formed with (the cross-validation, the consistent fits and the barrier use
        the same few sets of windows)."""
        key = (
            "all" if isinstance(rows, slice) else np.asarray(rows).tobytes(),
            self.energy_weight,
            self.momentum_weights.tobytes(),
        )
        cache = self.__dict__.setdefault("_normal", {})
        if key not in cache:
            a, b = self.stacked(rows)
            cache[key] = (a.T @ a, a.T @ b)
        return cache[key]

    def fit(self, rows, lambdas):
        """θ(λ) for every λ: ridge toward θ₀ in SI units, from one eigendecomposition."""
        gram, moment = self.normal(rows)
        eigenvalues, vectors = np.linalg.eigh(gram)
        projected = vectors.T @ (moment - gram @ self.theta0)
        return [self.theta0 + vectors @ (projected / (eigenvalues + lam)) for lam in lambdas]

    def fitted_residual(self, theta, rows=slice(None)):
        """The residual of the fitted (weighted) equations."""
        a, b = self.stacked(rows)
        return a @ theta - b

    def cost(self, theta, rows, lam) -> float:
        r = self.fitted_residual(theta, rows)
        d = theta - self.theta0
        return float(r @ r + lam * d @ d)


def _balance_noise(data: _Windows, splits, lambdas) -> dict:
    """Each balance's noise, σ_E (J) and σ_M,j (N m s): the held-out residual std of
    each fitted alone (at its own cross-validated λ); sets the momentum weights
    σ_E/σ_M,j on ``data`` (the energy's weight stays 1)."""

    def heldout(energy_weight, momentum_weights):
        data.energy_weight, data.momentum_weights = energy_weight, momentum_weights
        lam, _ = _cross_validate(data, splits, lambdas)
        thetas = [data.fit(train, [lam])[0] for train, _ in splits]
        return thetas, lam

    nv = data.am.shape[1]
    thetas, _ = heldout(1.0, np.zeros(nv))
    sigma_e = float(
        np.std(
            np.concatenate(
                [data.residual(th, te) for th, (_, te) in zip(thetas, splits, strict=True)]
            )
        )
    )
    thetas, _ = heldout(0.0, np.ones(nv))
    m = np.concatenate(
        [data.momentum_residual(th, te) for th, (_, te) in zip(thetas, splits, strict=True)]
    )
    sigma_m = np.std(m, axis=0)
    floor = 1e-9 * max(float(sigma_m.max()), 1e-300)
    data.energy_weight = 1.0
    data.momentum_weights = np.where(sigma_m > floor, sigma_e / np.maximum(sigma_m, floor), 0.0)
    return {"energy_std": sigma_e, "momentum_std_by_joint": sigma_m.tolist()}


def _momentum_report(data: _Windows, splits, fold_fits, noise) -> dict:
    """The momentum balance's held-out residual per joint (N m s) of the fold fits and
    of the prior, and the weights each joint's equations had."""
    held = np.concatenate(
        [data.momentum_residual(f.theta, te) for f, (_, te) in zip(fold_fits, splits, strict=True)]
    )
    prior = np.concatenate([data.momentum_residual(data.theta0, te) for _, te in splits])
    return {
        "heldout_std_by_joint": np.std(held, axis=0).tolist(),
        "heldout_max_by_joint": np.abs(held).max(axis=0).tolist(),
        "prior_heldout_std_by_joint": np.std(prior, axis=0).tolist(),
        "weights": data.momentum_weights.tolist(),
        "noise": noise,
        "equations": int(data.am.shape[0] * data.am.shape[1]),
    }


def _stats(r) -> dict:
    r = np.asarray(r, dtype=float)
    return {
        "std": float(np.std(r)),
        "max": float(np.abs(r).max()),
        "rms": float(np.sqrt(np.mean(r * r))),
        "windows": len(r),
    }


def _folds(data: _Windows, t0: float, *, block: float, window: float):
    """The two (train, test) splits: a window belongs to the block holding it whole."""
    block_of_end = np.floor((data.t_end - t0) / block)
    inside = np.floor((data.t_start - t0) / block) == block_of_end
    fold = (block_of_end % 2).astype(int)
    folds = [np.flatnonzero(inside & (fold == f)) for f in (0, 1)]
    if min(len(f) for f in folds) < 10:
        raise ValueError(
            f"cross-validation needs both folds of alternating {block:g} s blocks to hold "
            f"windows of {window:g} s; the log lasts {data.t_end[-1] - t0:g} s: use a longer "
            "log or a longer block"
        )
    return [(folds[0], folds[1]), (folds[1], folds[0])]


def _cross_validate(data: _Windows, splits, lambdas):
    """Step 2: (λ with the smallest mean held-out RMS, that RMS per λ)."""
    heldout = np.zeros((len(splits), len(lambdas)))
    for f, (train, test) in enumerate(splits):
        a, b = data.stacked(test)  # once per fold: with the momentum balance, n rows a window
        thetas = np.array(data.fit(train, lambdas))
        heldout[f] = np.sqrt(np.mean((thetas @ a.T - b) ** 2, axis=1))
    rms = heldout.mean(axis=0)
    return float(lambdas[int(np.argmin(rms))]), rms


@dataclass
class _Fit:
    theta: np.ndarray
    consistency: dict


def _consistent_fit(data: _Windows, rows, lam) -> _Fit:
    """Step 3: the ridge fit on ``rows`` at λ, made physically consistent."""
    theta = data.fit(rows, [lam])[0]
    problems = _problems(data, theta)
    if not problems:
        return _Fit(theta, {})
    constrained, steps = _barrier_fit(data, rows, lam, theta)
    cost = (data.cost(constrained, rows, lam), data.cost(theta, rows, lam))
    rms = [np.sqrt(np.mean(data.residual(th, rows) ** 2)) for th in (constrained, theta)]
    return _Fit(
        constrained,
        {
            "inconsistent_in_ridge_fit": problems,
            "cost_of_consistency": cost[0] / cost[1] - 1.0,
            "residual_rms_increase": float(rms[0] / rms[1] - 1.0),
            "newton_steps": steps,
        },
    )


def _problems(data: _Windows, theta) -> dict[str, str]:
    problems = {}
    for k, group in enumerate(data.groups):
        reason = inconsistency(theta[10 * k : 10 * k + 10])
        if reason:
            problems[group.name] = reason
    return problems


def _excitation(data: _Windows, lam: float) -> dict:
    """Step 4: which parameter directions the windows excite.

    ``singular_values`` of A with its columns scaled to unit RMS, divided by √windows
    (dimensionless; unexcited columns are left out and count as rank 0), ``rank`` the
    number above :data:`RANK_TOLERANCE` × the largest, ``condition_number`` the ratio of
    the largest to the smallest of those. Per parameter, the data weight w =
    diag((AᵀA + λ)⁻¹AᵀA) in SI units: how much of its estimate comes from the data (1)
    rather than the prior (0). Per group (and per friction joint) the parameters are
    sorted into ``identified`` (w ≥ 0.99), ``combinations`` (known only together with
    others: base parameters) and ``prior`` (w ≤ 0.01).
    """
    a, _ = data.stacked()
    scale = np.sqrt(np.mean(a**2, axis=0))
    excited = data.excited
    singular = np.linalg.svd(a[:, excited] / scale[excited], compute_uv=False) / np.sqrt(len(a))
    rank = int(np.sum(singular > RANK_TOLERANCE * singular[0]))
    eigenvalues, vectors = np.linalg.eigh(a.T @ a)
    eigenvalues = np.maximum(eigenvalues, 0.0)
    shrink = eigenvalues / (eigenvalues + lam) if lam > 0 else (eigenvalues > 0).astype(float)
    weight = (vectors**2) @ shrink

    def sort(names, weights):
        out = {"identified": [], "combinations": [], "prior": []}
        for name, w in zip(names, weights, strict=True):
            kind = (
                "identified"
                if w >= IDENTIFIED_WEIGHT
                else ("prior" if w <= PRIOR_WEIGHT else "combinations")
            )
            out[kind].append(name)
        out["data_weight"] = {n: float(w) for n, w in zip(names, weights, strict=True)}
        return out

    groups = {
        group.name: sort(PARAMETER_NAMES, weight[10 * k : 10 * k + 10])
        for k, group in enumerate(data.groups)
    }
    nj = len(data.friction_joints)
    friction = {
        name: sort(("coulomb", "viscous"), weight[data.num_inertial + np.array([j, nj + j])])
        for j, name in enumerate(data.joint_names)
    }
    return {
        "singular_values": singular.tolist(),
        "rank": rank,
        "parameters": len(data.theta0),
        "condition_number": float(singular[0] / singular[rank - 1]),
        "effective_parameters": float(shrink.sum()),
        "groups": groups,
        "friction": friction,
        "massless_groups": data.massless,
    }


def _model_of(plant, data: _Windows, theta, prior_friction, report: dict) -> EnergyModel:
    """Step 5: the EnergyModel of θ (the inertias written into a plant context)."""
    context = plant.CreateDefaultContext()
    data.regressor.set_parameters(context, data.full_parameters(theta))
    return EnergyModel(
        plant=plant,
        plant_context=context,
        friction=_corrected(
            plant, prior_friction, data.friction_joints, theta[data.num_inertial :]
        ),
        report=report,
    )


def _report(
    data: _Windows, log, *, model, prior, splits, fold_fits, fit, lam, lambdas, heldout_rms, options
) -> dict:
    """Step 5: the report; ``fit`` and ``prior`` evaluate the returned and the prior
    model through EnergyBalance on the windows (what a monitor with them computes)."""
    from drake_fdi.energy import EnergyBalance

    t, x, u = log
    window = options["window"]
    folds, heldout = [], []
    for (train, test), fold in zip(splits, fold_fits, strict=True):
        tr, te = data.residual(fold.theta, train), data.residual(fold.theta, test)
        prior_te = data.residual(data.theta0, test)
        heldout.append(te)
        folds.append(
            {
                "train_std": _stats(tr)["std"],
                "train_max": _stats(tr)["max"],
                "heldout_std": _stats(te)["std"],
                "heldout_max": _stats(te)["max"],
                "prior_heldout_std": _stats(prior_te)["std"],
                "prior_heldout_max": _stats(prior_te)["max"],
                "train_windows": len(train),
                "heldout_windows": len(test),
            }
        )
    theta = fit.theta
    change = theta - data.theta0
    relative = np.abs(change) / np.maximum(np.abs(data.theta0), 1e-3)
    order = np.argsort(-relative)
    returned = EnergyBalance(plant=data.regressor.plant, model=model).residual(
        t, x, u, window=window
    )[data.ends]
    before = EnergyBalance(plant=data.regressor.plant, model=prior).residual(
        t, x, u, window=window
    )[data.ends]
    return {
        "kind": "identified",
        "heldout": _stats(np.concatenate(heldout)),
        "fit": _stats(returned),
        "prior": _stats(before),
        "prior_model": prior.report,
        "folds": folds,
        "excitation": _excitation(data, lam),
        "parameters": len(theta),
        "regularization": lam,
        "regularization_grid": list(map(float, lambdas)),
        "heldout_rms_by_regularization": heldout_rms.tolist(),
        "windows": len(data.b),
        **options,
        "moved": [
            {
                "parameter": data.labels[i],
                "prior": float(data.theta0[i]),
                "identified": float(theta[i]),
                "change": float(change[i]),
            }
            for i in order[:12]
            if relative[i] > 1e-6
        ],
        "consistency": fit.consistency or "the ridge fit was physically consistent",
    }


def _prior_model(plant, friction, prior) -> EnergyModel:
    """The prior as an EnergyModel of ``plant`` from identify_energy_model's arguments."""
    if isinstance(prior, EnergyModel):
        if friction is not None:
            raise ValueError(
                "friction: the prior EnergyModel carries the prior friction; pass "
                "friction= only with a plant context (or no) prior"
            )
        check_friction(prior.friction)
        _, context = resolve_model(plant, prior, None, who="identify_energy_model: prior")
        report = {
            k: v for k, v in prior.report.items() if k in ("kind", "mass_error", "friction_error")
        }
        return EnergyModel(
            plant=plant, plant_context=context, friction=prior.friction, report=report
        )
    if friction is None:
        raise ValueError(
            "friction: give the prior friction model (or an EnergyModel as prior=, e.g. "
            "EnergyModel.prior(plant, friction))"
        )
    check_friction(friction)
    if prior is None:
        return EnergyModel.of_plant(plant, friction)
    from pydrake.systems.framework import Context

    if not isinstance(prior, Context):
        raise ValueError(
            "prior must be an EnergyModel (e.g. EnergyModel.prior(plant, friction, "
            f"mass_error=...)) or a context of plant, got {type(prior).__name__}"
        )
    try:
        plant.ValidateContext(prior)
    except RuntimeError:
        raise ValueError("prior: the context is not one of plant") from None
    return EnergyModel.of_plant(plant, friction, prior)


def identify_energy_model(
    plant,
    t,
    x,
    u,
    *,
    friction=None,
    prior=None,
    window: float = 1.0,
    block: float = 2.0,
    stride: int | None = None,
    regularization=DEFAULT_REGULARIZATION,
    balances: Sequence[str] = ("energy",),
) -> EnergyModel:
    """Identifies the energy model of ``plant`` from a nominal (fault-free) log.

    Args:
        plant: a finalized, continuous MultibodyPlant with nq = nv (revolute, prismatic
            and weld joints).
        t: sample times (N,), increasing (irregular sampling is fine).
        x: the plant's state [q; v] (N, nq + nv).
        u: its actuation (N, nu).
        friction: the prior friction model (the result corrects it per joint); not with
            an EnergyModel ``prior``, which carries its own.
        prior: the prior: an :class:`~drake_fdi.model.EnergyModel` (e.g.
            ``EnergyModel.prior(plant, friction, mass_error=0.05)``: inertias and
            friction), or a context of ``plant`` with the prior inertias; default the
            plant's own inertias.
        window: T (s) of the energy balance windows (the monitor's residual window).
        block: length (s) of the contiguous blocks of the cross-validation (alternating
            blocks form two folds).
        stride: use every ``stride``-th window end (default: the smallest stride that
            keeps at most 4000 windows).
        regularization: the grid of ridge weights λ (J² per SI unit²) to choose from.
        balances: which balances to fit: ``("energy",)`` (one scalar equation per
            window) or ``("energy", "momentum")``: also the momentum balance of every
            joint (:func:`momentum_window_matrix`, n equations per window, the same
            parameters), which pins the parameters joint by joint — what the momentum
            observer's M, C and g need. Each balance is weighted by its noise: the
            held-out residual std each leaves when fitted alone (σ_E, σ_M,j), the
            momentum equations × σ_E/σ_M,j. The report's ``"momentum"`` entry gives
            the momentum balance's held-out residual per joint, before and after.

    Returns:
        An :class:`~drake_fdi.model.EnergyModel` with the identified, physically
        consistent inertias, the corrected friction, ``folds`` (the cross-validation's
        two fold models), ``uncertainty`` (the estimate's error covariance,
        :class:`~drake_fdi.uncertainty.ModelUncertainty`, from the prior's stated
        errors — :data:`~drake_fdi.uncertainty.DEFAULT_PRIOR_ERRORS` where it states
        none — and the held-out residual) and the report (plain data; ``"kind":
        "identified"``):

        - ``"fit"``: std, max, rms (J) and count of the returned model's residual over
          every window of the log (:meth:`~drake_fdi.energy.EnergyBalance.residual` at
          the window ends); ``"prior"`` the same for the prior model, ``"prior_model"``
          the prior's own report (e.g. its errors).
        - ``"heldout"``: the same for the held-out windows of both folds, each fitted
          like the returned model on the other fold's blocks: what to expect on new
          data of the same motion (calibrate thresholds on held-out data, not on the
          training residual). ``"folds"``: per fold.
        - ``"excitation"``: which parameter directions the log excited (see
          :func:`_excitation`): ``singular_values``, ``rank``, ``condition_number``, and
          per group ``identified`` / ``combinations`` / ``prior`` parameters with their
          ``data_weight``.
        - ``"regularization"`` (λ), its grid and held-out RMS, ``"moved"`` (the
          parameters that changed most), ``"consistency"``, ``"windows"``, ``"stride"``,
          ``"window"``, ``"block"``.

    Raises:
        ValueError: for a bad argument (naming it), a log too short for the folds, or a
            log in which the robot does not move.
    """
    check_plant_nq_equals_nv(plant)
    prior_model = _prior_model(plant, friction, prior)
    nx = plant.num_positions() + plant.num_velocities()
    t, x, u = as_log(t, x, u, nx=nx, nu=plant.num_actuators())
    window = check_finite_positive("window", window)
    if check_finite("block", block) < window:
        raise ValueError(
            "block must be at least the window (a cross-validation block holds whole "
            f"windows): window = {window:g} s, got block = {block!r}"
        )
    block = check_range("block", block, window, 1e9, low_open=False)
    if stride is None:
        stride = max(1, int(np.ceil(len(t) / DEFAULT_MAX_WINDOWS)))
    if isinstance(stride, bool) or not isinstance(stride, int | np.integer) or stride < 1:
        raise ValueError(f"stride must be an integer >= 1, got {stride!r}")
    lambdas = np.asarray(regularization, dtype=float).ravel()
    if len(lambdas) == 0 or not np.all(np.isfinite(lambdas)) or np.any(lambdas < 0):
        raise ValueError(
            f"regularization must be a non-empty grid of finite values >= 0, got {regularization!r}"
        )
    regressor = EnergyRegressor(plant)
    problems = inconsistent_bodies(regressor, regressor.parameters(prior_model.plant_context))
    if problems:
        raise ValueError(f"prior: the prior inertias are not physically consistent: {problems}")

    balances = tuple(balances) if not isinstance(balances, str) else (balances,)
    if balances not in (("energy",), ("energy", "momentum")):
        raise ValueError(
            f"balances must be ('energy',) or ('energy', 'momentum'), got {balances!r}"
        )
    momentum = "momentum" in balances
    data = _Windows(
        plant, t, x, u, prior=prior_model, window=window, stride=int(stride), momentum=momentum
    )
    splits = _folds(data, t[0], block=block, window=window)
    noise = _balance_noise(data, splits, lambdas) if momentum else None
    lam, heldout_rms = _cross_validate(data, splits, lambdas)
    fold_fits = [_consistent_fit(data, train, lam) for train, _ in splits]
    fit = _consistent_fit(data, np.arange(len(data.b)), lam)
    model = _model_of(plant, data, fit.theta, prior_model.friction, {})
    model.report = _report(
        data,
        (t, x, u),
        model=model,
        prior=prior_model,
        splits=splits,
        fold_fits=fold_fits,
        fit=fit,
        lam=lam,
        lambdas=lambdas,
        heldout_rms=heldout_rms,
        options={
            "stride": int(stride),
            "window": window,
            "block": block,
            "balances": list(balances),
        },
    )
    if momentum:
        model.report["momentum"] = _momentum_report(data, splits, fold_fits, noise)
    model.uncertainty = _uncertainty(data, prior_model, x, model.report)
    # The cross-validation's models: folds[f] was fitted on the blocks of parity f and
    # evaluated on the others (to look at held-out residuals; not saved with the model).
    model.folds = [
        _model_of(
            plant, data, f.theta, prior_model.friction, {"fold": k, "trained_on_block_parity": k}
        )
        for k, f in enumerate(fold_fits)
    ]
    return model


def _uncertainty(data: _Windows, prior: EnergyModel, x, report: dict):
    """The fit's :class:`~drake_fdi.uncertainty.ModelUncertainty`: Σ₀ from the prior's
    stated errors (:data:`~drake_fdi.uncertainty.DEFAULT_PRIOR_ERRORS` where it states
    none), σ the held-out residual's standard deviation."""
    from drake_fdi.uncertainty import DEFAULT_PRIOR_ERRORS, ModelUncertainty, prior_deviations

    stated = prior.report if isinstance(prior.report, dict) else {}
    errors = [
        abs(float(stated.get(key) or 0.0)) or default
        for key, default in zip(("mass_error", "friction_error"), DEFAULT_PRIOR_ERRORS, strict=True)
    ]
    joints = data.friction_joints
    friction = prior.friction.for_plant(data.regressor.plant)
    nv = data.regressor.plant.num_velocities()
    if hasattr(friction, "coulomb") and hasattr(friction, "viscous"):
        coulomb = np.broadcast_to(np.asarray(friction.coulomb, float), (nv,))[joints]
        viscous = np.broadcast_to(np.asarray(friction.viscous, float), (nv,))[joints]
    else:  # another law: its torque's size on the log, as Coulomb and viscous scales
        v = x[:, data.regressor.nq :]
        torque = np.sqrt(np.mean(friction.torque(v) ** 2, axis=0))[joints]
        speed = np.sqrt(np.mean(v**2, axis=0))[joints]
        coulomb, viscous = torque, torque / np.maximum(speed, 1e-9)
    sigma0 = prior_deviations(
        data.theta0,
        len(data.groups),
        coulomb,
        viscous,
        mass_error=errors[0],
        friction_error=errors[1],
    )
    spacing = float(np.median(np.diff(data.t_end))) if len(data.t_end) > 1 else report["window"]
    return ModelUncertainty.of_fit(
        data.stacked()[0],  # with the momentum balance: its rows in the energy's noise
        prior_deviation=sigma0,
        noise=float(report["heldout"]["std"]),
        spacing=spacing,
        window=float(report["window"]),
        columns=data.columns,
        friction_joints=joints,
        velocity_tolerance=getattr(friction, "velocity_tolerance", DEFAULT_VELOCITY_TOLERANCE),
    )


def _joint_names_of_velocities(plant, velocities) -> list[str]:
    by_velocity = {}
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_velocities() == 1:
            by_velocity[joint.velocity_start()] = joint.name()
    return [by_velocity[int(v)] for v in velocities]


# --- physical consistency: the constrained fit, a convex problem -----------------------

#: The barrier method's centering stops at Newton decrement²/2 below this; t grows by
#: BARRIER_GROWTH per centering.
NEWTON_TOLERANCE = 1e-8
BARRIER_GROWTH = 50.0
#: ∂J/∂π_i: the pseudo-inertia is linear in π (J = Σᵢ πᵢ Eᵢ).
_DJ = np.stack([pseudo_inertia(e) for e in np.eye(10)])
#: π of J = 1 (m = 1, h = 0, Σ = 1, I = 2·1): the direction of the interior shift.
_PI_OF_IDENTITY = np.array([1.0, 0, 0, 0, 2.0, 2.0, 2.0, 0, 0, 0])


def _pseudo_inertias(theta, groups: int) -> np.ndarray:
    """J of every fitted group of θ, (groups, 4, 4)."""
    return np.einsum("gi,iab->gab", theta[: 10 * groups].reshape(groups, 10), _DJ)


def _barrier_fit(data: _Windows, rows, lam, ridge, *, gap=1e-9, max_newton: int = 2000):
    """(θ, Newton steps): min ‖Aθ − b‖² + λ‖θ − θ₀‖² (its unconstrained minimum is
    ``ridge``) subject to J_g(θ) ⪰ 0 for every fitted group — convex (linear matrix
    inequalities; Wensing et al. 2017) — by the log-det barrier method (Boyd &
    Vandenberghe, ch. 11): Newton steps on t·f(θ) − Σ_g log det J_g(θ) from the prior
    (shifted inside the cone), t × 50 until the duality gap 4·groups / t is below
    ``gap`` × f. The result is strictly inside the cone (every group consistent) and
    within the gap of the global optimum."""
    ng, theta0 = len(data.groups), data.theta0
    # The objective is quadratic: f(θ) = f(θ_r) + (θ − θ_r)ᵀ H (θ − θ_r) about the ridge
    # solution θ_r, H = AᵀA + λ1 — no cancellation when the fit is nearly exact, and no
    # QR of the tall A (LAPACK threads: 0.18 s each on a loaded 2-core machine).
    hessian_f = data.normal(rows)[0] + lam * np.eye(len(theta0))
    f_ridge = data.cost(ridge, rows, lam)

    def f(th):
        d = th - ridge
        return f_ridge + float(d @ hessian_f @ d)

    theta = theta0.copy()
    for k in range(ng):  # strictly inside: J + 1e-6 tr(J)/4 · 1
        trace = np.trace(pseudo_inertia(theta0[10 * k : 10 * k + 10]))
        theta[10 * k : 10 * k + 10] += 0.25e-6 * trace * _PI_OF_IDENTITY
    t = 4 * ng / max(f(theta), 1e-300)
    steps = 0
    while steps < max_newton:
        for _ in range(100):
            j = _pseudo_inertias(theta, ng)
            k = np.einsum("gab,ibc->giac", np.linalg.inv(j), _DJ)  # J⁻¹ ∂J/∂πᵢ
            gradient = 2.0 * t * (hessian_f @ (theta - ridge))
            gradient[: 10 * ng] -= np.einsum("giaa->gi", k).ravel()
            hessian = 2.0 * t * hessian_f
            blocks = np.einsum("giab,gjba->gij", k, k)
            for g in range(ng):
                hessian[10 * g : 10 * g + 10, 10 * g : 10 * g + 10] += blocks[g]
            scale = 1.0 / np.sqrt(np.diag(hessian))
            step = -scale * _solve_positive(hessian * np.outer(scale, scale), gradient * scale)
            decrement = -float(gradient @ step)
            steps += 1
            if decrement <= 2 * NEWTON_TOLERANCE:
                break
            phi = t * f(theta) - np.sum(np.log(np.linalg.eigvalsh(j)))
            size = 1.0
            while size > 1e-20:  # backtracking: stay inside the cone, sufficient decrease
                candidate = theta + size * step
                eigenvalues = np.linalg.eigvalsh(_pseudo_inertias(candidate, ng))
                if np.all(eigenvalues > 0) and (
                    t * f(candidate) - np.sum(np.log(eigenvalues)) <= phi - 0.25 * size * decrement
                ):
                    break
                size *= 0.5
            else:
                break
            theta = candidate
        if 4 * ng / t < gap * max(f(theta), 1e-300):
            break
        t *= BARRIER_GROWTH
    return theta, steps


def _solve_positive(matrix, rhs):
    """matrix⁻¹ rhs for a symmetric positive definite matrix, by Cholesky (LAPACK's LU
    was 40× slower on a loaded 2-core machine: its threads; drake_fdi 0.3); least squares
    if it is not numerically positive definite."""
    from scipy.linalg import LinAlgError, cho_factor, cho_solve

    try:
        return cho_solve(cho_factor(matrix), rhs)
    except LinAlgError:
        return np.linalg.lstsq(matrix, rhs, rcond=None)[0]


def _corrected(plant, friction, joints, delta):
    """The prior friction with the fitted per-joint corrections (same type if possible)."""
    n = plant.num_velocities()
    coulomb, viscous = np.zeros(n), np.zeros(n)
    coulomb[joints], viscous[joints] = delta[: len(joints)], delta[len(joints) :]
    prior = friction.for_plant(plant)
    if isinstance(prior, CoulombViscousFriction):
        new_c, new_v = prior.coulomb + coulomb, prior.viscous + viscous
        if np.all(new_c >= 0) and np.all(new_v >= 0):
            return CoulombViscousFriction(new_c, new_v, prior.velocity_tolerance)
    eps = getattr(prior, "velocity_tolerance", DEFAULT_VELOCITY_TOLERANCE)
    return CorrectedFriction(prior, coulomb, viscous, eps)
