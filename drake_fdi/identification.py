r"""Identification of the monitor's energy model from a nominal log.

The windowed energy balance of a fault-free run,

    r(t) = E(t) − E(t − T) − ∫_{t−T}^t q̇ᵀ(Bu − τ_F − Dq̇) dξ = 0,

is linear in each moving body's ten inertial parameters π (E = Y(q, q̇)·π,
:mod:`drake_fdi.regressor`) and in a per-joint Coulomb + viscous correction
δ = (δF_C, δF_V) of the prior friction τ_F⁰:

    r(t) = ΔY(t)·π + Σᵢ δF_C,ᵢ ∫ q̇ᵢ sgn_ε(q̇ᵢ) + δF_V,ᵢ ∫ q̇ᵢ²  −  ∫ q̇ᵀ(Bu − τ_F⁰ − Dq̇)
         = A(t)·θ − b(t),   θ = [π; δ].

So θ is fitted by least squares over windows ending at every ``stride``-th sample,
regularized toward the prior θ₀ = [π⁰; 0]: ridge λ‖θ − θ₀‖² in SI units (kg, kg m,
kg m², N m; λ in J² per unit²), so that directions the data does not excite —
base-parameter combinations, a planar arm's out-of-plane inertias — stay at the prior.
(Measured on the shared Panda run: ridge in SI units left a held-out residual std of
0.30–0.32 J, the same ridge on columns scaled to unit RMS 0.46–0.48 J.) λ is chosen by
blocked cross-validation: the log is cut into contiguous blocks of ``block`` s
(adjacent samples are correlated; random splits would leak), alternating blocks form two
folds, each fold is fitted and evaluated on the other, and the λ with the smallest
held-out RMS wins; the final fit uses all windows.

Physical consistency. A body's parameters are realizable by a mass distribution iff its
pseudo-inertia J = [[Σ, h], [hᵀ, m]] ⪰ 0 (Σ = ½ tr(I)·1 − I, h = m c; Wensing et al.
2017): this holds the mass > 0, the central inertia positive definite and the triangle
inequality together. When the ridge solution has inconsistent bodies, the fit is redone
with every body parameterized as J = L Lᵀ (scipy's least_squares on the same objective,
started from the ridge solution projected onto J ⪰ 0), so the result is consistent by
construction; the report names the bodies that were not and the cost of the constraint.
"""

from __future__ import annotations

import numpy as np

from drake_fdi._plant import check_plant_nq_equals_nv, joint_damping, one_dof_joint_mask
from drake_fdi._validation import as_log, check_finite_positive, check_range
from drake_fdi.friction import (
    DEFAULT_VELOCITY_TOLERANCE,
    CorrectedFriction,
    CoulombViscousFriction,
    check_friction,
    smooth_sign,
)
from drake_fdi.model import EnergyModel
from drake_fdi.regressor import EnergyRegressor

__all__ = ["identify_energy_model", "inconsistent_bodies"]
#: The λ grid of the ridge (J² per SI unit² of the parameters).
DEFAULT_REGULARIZATION = tuple(np.logspace(-6, 5, 23))
#: Windows to fit at most by default (the stride is chosen to stay below): overlapping
#: 1 s windows every few ms carry the same information as every 1 ms.
DEFAULT_MAX_WINDOWS = 4000


def inconsistent_bodies(regressor: EnergyRegressor, parameters) -> dict[str, str]:
    """{body name: what is wrong} for the bodies whose π is not physically consistent:
    mass ≤ 0, or a central rotational inertia that is not positive definite or violates
    the triangle inequality (each principal moment ≤ the sum of the other two). Massless
    bodies (all ten parameters 0, e.g. a tool frame) are fine."""
    problems = {}
    for body, pi in zip(regressor.bodies, np.asarray(parameters).reshape(-1, 10), strict=True):
        if not pi.any():
            continue  # a massless frame body (a tool point): nothing to realize
        reason = _inconsistency(pi)
        if reason:
            problems[body.name()] = reason
    return problems


def _inconsistency(pi) -> str:
    m = pi[0]
    if not m > 0:
        return f"mass {m:.4g} <= 0"
    c = pi[1:4] / m
    i_o = np.array([[pi[4], pi[7], pi[8]], [pi[7], pi[5], pi[9]], [pi[8], pi[9], pi[6]]])
    i_c = i_o - m * (c @ c * np.eye(3) - np.outer(c, c))  # parallel-axis theorem
    moments = np.linalg.eigvalsh(i_c)
    if moments[0] <= 0:
        return f"central inertia not positive definite (principal moments {moments})"
    if moments[2] > moments[0] + moments[1] * (1 + 1e-9):
        return f"principal moments {moments} violate the triangle inequality"
    return ""


class _Windows:
    """A(t) and b(t) of every window (see the module docstring), column-scaled."""

    def __init__(self, plant, t, x, u, *, friction, prior_context, window, stride):
        self.regressor = regressor = EnergyRegressor(plant)
        nq = plant.num_positions()
        v = x[:, nq:]
        mask = one_dof_joint_mask(plant)
        eps = getattr(friction, "velocity_tolerance", DEFAULT_VELOCITY_TOLERANCE)
        b_matrix = np.asarray(plant.MakeActuationMatrix(), dtype=float)
        damping = joint_damping(plant)
        prior_friction = np.where(mask, friction.for_plant(plant).torque(v), 0.0)
        power = np.sum(v * (u @ b_matrix.T - prior_friction - damping * v), axis=1)
        moving = np.flatnonzero(mask & (np.abs(v).max(axis=0) > 0))
        self.friction_joints = moving
        integrands = np.column_stack(
            [power, v[:, moving] * smooth_sign(v[:, moving], eps), v[:, moving] ** 2]
        )
        cumulative = np.vstack(
            [
                np.zeros(integrands.shape[1]),
                np.cumsum(0.5 * (integrands[1:] + integrands[:-1]) * np.diff(t)[:, None], axis=0),
            ]
        )
        y = regressor.rows(x)
        ends = np.flatnonzero(t - t[0] >= window - 1e-12)[::stride]
        if len(ends) < 10:
            raise ValueError(
                f"the log must span well over one window: it lasts {t[-1] - t[0]:g} s and "
                f"holds {len(ends)} windows of {window:g} s"
            )
        starts_t = t[ends] - window
        k = np.searchsorted(t, starts_t, side="right") - 1
        k = np.clip(k, 0, len(t) - 2)
        w = ((starts_t - t[k]) / (t[k + 1] - t[k]))[:, None]

        def delayed(a):
            return a[k] + w * (a[k + 1] - a[k])

        self.t_end, self.t_start = t[ends], starts_t
        dy = y[ends] - delayed(y)
        dc = cumulative[ends] - delayed(cumulative)
        self.a = np.hstack([dy, dc[:, 1:]])
        self.b = dc[:, 0]
        self.theta0 = np.concatenate(
            [regressor.parameters(prior_context), np.zeros(2 * len(moving))]
        )
        scale = np.sqrt(np.mean(self.a**2, axis=0))
        self.excited = scale > 1e-9 * scale.max()  # (the condition number's columns)

    def residual(self, theta, rows=slice(None)):
        return self.a[rows] @ theta - self.b[rows]

    def fit(self, rows, lambdas):
        """θ(λ) for every λ: ridge toward θ₀ in SI units, from one eigendecomposition."""
        a = self.a[rows]
        r0 = self.b[rows] - a @ self.theta0
        eigenvalues, vectors = np.linalg.eigh(a.T @ a)
        projected = vectors.T @ (a.T @ r0)
        return [self.theta0 + vectors @ (projected / (eigenvalues + lam)) for lam in lambdas]

    def cost(self, theta, rows, lam) -> float:
        r = self.residual(theta, rows)
        d = theta - self.theta0
        return float(r @ r + lam * d @ d)


def _stats(r) -> dict:
    return {"std": float(np.std(r)), "max": float(np.abs(r).max())}


def identify_energy_model(
    plant,
    t,
    x,
    u,
    *,
    friction,
    prior=None,
    window: float = 1.0,
    block: float = 2.0,
    stride: int | None = None,
    regularization=DEFAULT_REGULARIZATION,
) -> EnergyModel:
    """Identifies the energy model of ``plant`` from a nominal (fault-free) log.

    Args:
        plant: a finalized, continuous MultibodyPlant with nq = nv (revolute, prismatic
            and weld joints).
        t: sample times (N,), increasing (irregular sampling is fine).
        x: the plant's state [q; v] (N, nq + nv).
        u: its actuation (N, nu).
        friction: the prior friction model; the result corrects it per joint.
        prior: a context of ``plant`` with the prior inertias (default: the plant's own).
        window: T (s) of the energy balance windows (the monitor's residual window).
        block: length (s) of the contiguous blocks of the cross-validation (alternating
            blocks form two folds).
        stride: use every ``stride``-th window end (default: the smallest stride that
            keeps at most 4000 windows).
        regularization: the grid of ridge weights λ (J² per SI unit²) to choose from.

    Returns:
        An :class:`EnergyModel` with the identified, physically consistent inertias, the
        corrected friction and the report (see :class:`EnergyModel`).
    """
    check_plant_nq_equals_nv(plant)
    check_friction(friction)
    nx = plant.num_positions() + plant.num_velocities()
    t, x, u = as_log(t, x, u, nx=nx, nu=plant.num_actuators())
    window = check_finite_positive("window", window)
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
    prior_context = plant.CreateDefaultContext() if prior is None else prior
    plant.ValidateContext(prior_context)
    data = _Windows(
        plant,
        t,
        x,
        u,
        friction=friction,
        prior_context=prior_context,
        window=window,
        stride=int(stride),
    )
    regressor = data.regressor
    nb = regressor.num_parameters
    prior_problems = inconsistent_bodies(regressor, data.theta0[:nb])
    if prior_problems:
        raise ValueError(
            f"prior: the prior inertias are not physically consistent: {prior_problems}"
        )

    # Blocked cross-validation: a window belongs to the block holding it whole.
    block_of_end = np.floor((data.t_end - t[0]) / block)
    inside = np.floor((data.t_start - t[0]) / block) == block_of_end
    fold = (block_of_end % 2).astype(int)
    folds = [np.flatnonzero(inside & (fold == f)) for f in (0, 1)]
    if min(len(f) for f in folds) < 10:
        raise ValueError(
            f"cross-validation needs both folds of alternating {block:g} s blocks to hold "
            f"windows of {window:g} s; the log lasts {t[-1] - t[0]:g} s: use a longer log or "
            "a longer block"
        )
    splits = [(folds[0], folds[1]), (folds[1], folds[0])]
    heldout = np.zeros((2, len(lambdas)))
    for f, (train, test) in enumerate(splits):
        for k, th in enumerate(data.fit(train, lambdas)):
            heldout[f, k] = np.sqrt(np.mean(data.residual(th, test) ** 2))
    best = int(np.argmin(heldout.mean(axis=0)))
    lam = float(lambdas[best])

    def consistent_fit(rows):
        theta = data.fit(rows, [lam])[0]
        problems = inconsistent_bodies(regressor, theta[:nb])
        if not problems:
            return theta, {}
        mended = _mend_unexcited(regressor, theta, ~data.excited)
        if mended is not None:  # the energies the log saw are unchanged
            return mended, {
                "inconsistent_in_ridge_fit": problems,
                "mended": "unexcited parameters moved (no change of the fit)",
            }
        refined = _consistent_refit(data, rows, lam, theta)
        cost = (data.cost(refined, rows, lam), data.cost(theta, rows, lam))
        return refined, {
            "inconsistent_in_ridge_fit": problems,
            "cost_of_consistency": cost[0] / cost[1] - 1.0,
        }

    report_folds, fold_thetas = [], []
    for train, test in splits:
        th, _ = consistent_fit(train)
        fold_thetas.append(th)
        tr, te = data.residual(th, train), data.residual(th, test)
        prior_te = data.residual(data.theta0, test)
        report_folds.append(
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
    theta, consistency = consistent_fit(np.arange(len(data.b)))
    columns = data.a[:, data.excited] / np.sqrt(np.mean(data.a[:, data.excited] ** 2, axis=0))
    singular = np.linalg.svd(columns, compute_uv=False)
    labels = regressor.labels + [
        f"{plant.get_joint(j).name()}.{kind}"
        for kind in ("coulomb", "viscous")
        for j in _joints_of_velocities(plant, data.friction_joints)
    ]
    change = theta - data.theta0
    relative = np.abs(change) / np.maximum(np.abs(data.theta0), 1e-3)
    order = np.argsort(-relative)
    report = {
        "folds": report_folds,
        "condition_number": float(singular[0] / singular[-1]) if singular[-1] > 0 else float("inf"),
        "rank": int(np.sum(singular > singular[0] * 1e-10)),
        "parameters": len(theta),
        "regularization": lam,
        "regularization_grid": lambdas.tolist(),
        "heldout_rms_by_regularization": heldout.mean(axis=0).tolist(),
        "windows": len(data.b),
        "stride": int(stride),
        "window": window,
        "block": block,
        "moved": [
            {
                "parameter": labels[i],
                "prior": float(data.theta0[i]),
                "identified": float(theta[i]),
                "change": float(change[i]),
            }
            for i in order[:12]
            if relative[i] > 1e-6
        ],
        "consistency": consistency or "the ridge fit was physically consistent",
        "all_windows": _stats(data.residual(theta)),
        "prior_all_windows": _stats(data.residual(data.theta0)),
    }

    def model_of(th, report):
        context = plant.CreateDefaultContext()
        regressor.set_parameters(context, th[:nb])
        return EnergyModel(
            plant=plant,
            plant_context=context,
            friction=_corrected(plant, friction, data.friction_joints, th[nb:]),
            report=report,
        )

    model = model_of(theta, report)
    # The cross-validation's models: folds[f] was fitted on the blocks of parity f and
    # evaluated on the others (to look at held-out residuals; not saved with the model).
    model.folds = [
        model_of(th, {"fold": f, "trained_on_block_parity": f}) for f, th in enumerate(fold_thetas)
    ]
    return model


def _joints_of_velocities(plant, velocities) -> list:
    by_velocity = {}
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_velocities() == 1:
            by_velocity[joint.velocity_start()] = index
    return [by_velocity[int(v)] for v in velocities]


# --- physical consistency: the pseudo-inertia J = L Lᵀ ---------------------------------

# θ_body = _J_TO_PI @ vec(J) for J = [[Σ, h], [hᵀ, m]], I = tr(Σ)·1 − Σ.
_J_TO_PI = np.zeros((10, 16))
for _row, _terms in enumerate(
    [
        {(3, 3): 1},
        {(0, 3): 1},
        {(1, 3): 1},
        {(2, 3): 1},
        {(1, 1): 1, (2, 2): 1},
        {(0, 0): 1, (2, 2): 1},
        {(0, 0): 1, (1, 1): 1},
        {(0, 1): -1},
        {(0, 2): -1},
        {(1, 2): -1},
    ]
):
    for (i, j), c in _terms.items():
        _J_TO_PI[_row, 4 * i + j] = c
_TRIL = np.tril_indices(4)


def _pseudo_inertia(pi) -> np.ndarray:
    m, h, i_o = (
        pi[0],
        pi[1:4],
        np.array([[pi[4], pi[7], pi[8]], [pi[7], pi[5], pi[9]], [pi[8], pi[9], pi[6]]]),
    )
    sigma = 0.5 * np.trace(i_o) * np.eye(3) - i_o
    return np.block([[sigma, h[:, None]], [h[None, :], np.array([[m]])]])


def _pi_of_cholesky(l_entries) -> np.ndarray:
    lower = np.zeros((4, 4))
    lower[_TRIL] = l_entries
    return _J_TO_PI @ (lower @ lower.T).ravel()


def _cholesky_of(pi, floor) -> np.ndarray:
    """L entries of a J ⪰ 0 near π's pseudo-inertia (eigenvalues clipped to ``floor``)."""
    w, v = np.linalg.eigh(_pseudo_inertia(pi))
    j = (v * np.maximum(w, floor)) @ v.T
    return np.linalg.cholesky(j)[_TRIL]


def _mend_unexcited(regressor, theta, free):
    """θ made consistent by moving only parameters no column of the data excites (a
    planar arm's out-of-plane inertias): the smallest such move per body, by SLSQP on
    the pseudo-inertia's eigenvalues; None if some body cannot be mended so."""
    from scipy.optimize import minimize

    theta = theta.copy()
    for k in range(len(regressor.bodies)):
        part = slice(10 * k, 10 * k + 10)
        pi = theta[part]
        if not pi.any() or not _inconsistency(pi):
            continue
        cols = np.flatnonzero(free[part])
        if not len(cols):
            return None
        scale = max(1e-6, float(np.abs(pi[4:7]).max()))

        def full(z, pi=pi, cols=cols):
            out = pi.copy()
            out[cols] += z
            return out

        floor = 1e-9 * scale

        def margins(z, full=full, floor=floor):
            return np.linalg.eigvalsh(_pseudo_inertia(full(z))) - floor

        result = minimize(
            lambda z, scale=scale: float(z @ z) / scale**2,
            np.zeros(len(cols)),
            method="SLSQP",
            constraints=[{"type": "ineq", "fun": margins}],
        )
        candidate = full(result.x)
        if _inconsistency(candidate):
            return None
        theta[part] = candidate
    return theta


def _consistent_refit(data, rows, lam, theta):
    """min ‖Aθ − b‖² + λ‖θ − θ₀‖² with every massive body's θ = π(L Lᵀ) (consistent by
    construction), from ``theta`` projected; friction corrections stay free."""
    from scipy.optimize import least_squares

    nb = data.regressor.num_parameters
    bodies = [k for k in range(nb // 10) if data.theta0[10 * k] > 0]  # massless frames stay
    # ‖Aθ − b‖² = ‖Rθ − Qᵀb‖² + const (A = QR): the same objective on a few hundred rows.
    q, a = np.linalg.qr(data.a[rows])
    b, theta0 = q.T @ data.b[rows], data.theta0
    weight = np.sqrt(lam) if lam > 0 else 0.0

    def unpack(z):
        th = theta0.copy()
        th[nb:] = z[10 * len(bodies) :]
        for n, k in enumerate(bodies):
            th[10 * k : 10 * k + 10] = _pi_of_cholesky(z[10 * n : 10 * n + 10])
        return th

    def residuals(z):
        th = unpack(z)
        return np.concatenate([a @ th - b, weight * (th - theta0)])

    def jacobian(z):  # θ is quadratic in L: central differences are exact
        columns = np.zeros((len(theta0), len(z)))
        for n, k in enumerate(bodies):
            base = z[10 * n : 10 * n + 10]
            for e in range(10):
                step = np.zeros(10)
                step[e] = 1e-4 * max(1.0, abs(base[e]))
                columns[10 * k : 10 * k + 10, 10 * n + e] = (
                    _pi_of_cholesky(base + step) - _pi_of_cholesky(base - step)
                ) / (2 * step[e])
        columns[nb:, 10 * len(bodies) :] = np.eye(len(theta0) - nb)
        return np.vstack([a @ columns, weight * columns])

    z0 = np.concatenate(
        [
            *[
                _cholesky_of(theta[10 * k : 10 * k + 10], 1e-6 * max(theta0[10 * k], 1e-3))
                for k in bodies
            ],
            theta[nb:],
        ]
    )
    result = least_squares(
        residuals, z0, jac=jacobian, method="trf", max_nfev=250, ftol=1e-7, x_scale="jac"
    )
    return unpack(result.x)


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
