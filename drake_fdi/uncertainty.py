r"""How well an identified model is known along a motion: its predicted error in r_E.

An identified model (:func:`~drake_fdi.identification.identify_energy_model`) is known
well in the parameter directions its identification run excited, and only as well as its
prior in the others. The identification's windows give the design A (one row a per
window: the windowed differences of the energy regressor Y(q, q̇) and of the friction
integrals ∫q̇ sgn_ε(q̇), ∫q̇², :func:`~drake_fdi.identification.energy_window_matrix`) and
its held-out residual σ. With the prior's errors θ − θ₀ ~ N(0, Σ₀) and the windows' noise
of variance σ² (each instant of data shared by T/Δ overlapping windows, Δ their spacing),
what the data and the prior together say of θ has the covariance

    P = (AᵀA · Δ/(T σ²) + Σ₀⁻¹)⁻¹,

never larger than the prior's Σ₀, small in the directions the run excited. A model file
states Σ₀ (``prior_deviation``) beside P; loading checks P ⪯ Σ₀ (a P wider than its
prior, e.g. 1e300·I, would widen the monitor's band until it swallows any fault). (The error
covariance of the ridge estimate itself grows without bound in the weakly excited
directions when λ is small, beyond what the prior allows: on the UR5 it put 1 kg·m² of
doubt on inertias of 0.01 kg·m².)

Σ₀ is diagonal: per rigid group, e_m × |mass|, e_m × |first moment| (at least 0.1 of the
group's largest) and e_m × |inertia| (at least 0.1 of its largest moment); per friction
joint, e_F × the prior's Coulomb and viscous coefficients (:func:`prior_deviations`).

On any window of any motion, with row a, the model's error in the energy residual has the
standard deviation

    s = √(a P aᵀ)    (J),

small where the motion leans on what the identification excited, large where it leans on
the prior (other poses, faster motions, joints that hardly moved). Measured on the
paper's arm (good encoders, identified from the paper's motion, masses 5 % and friction
20 % off in the prior, noise-free replays for the model's own error): the largest
|model error| / s was 1.38 on the commissioning motion and 1.38–1.76 on four others (an
offset start, two waypoint paths, an excitation trajectory); 3 s covered every window.

The monitor (:class:`~drake_fdi.kernel.MonitorKernel`) widens its band by
``z·max(0, s − s₀)`` (:attr:`~drake_fdi.config.MonitorConfig.model_error_sigmas` z and
:attr:`~drake_fdi.config.MonitorConfig.model_error_covered` s₀, the largest s on the
calibration runs, which the calibrated floor already covers) and reports the largest
s/s₀ of a run as :attr:`~drake_fdi.diagnosis.Diagnosis.extrapolation`: above
:data:`EXTRAPOLATING`, the robot moved where its model was not commissioned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_fdi._validation import check_finite_positive
from drake_fdi.friction import MAX_FRICTION, smooth_sign

__all__ = ["EXTRAPOLATING", "ModelUncertainty", "prior_deviations"]

#: A run whose largest s/s₀ exceeds this moved where its model was not commissioned
#: (the monitor says it is extrapolating). On the commissioning's own motion s/s₀ stays
#: within a few per cent of 1 (the same motion, other noise).
EXTRAPOLATING = 1.2

#: The prior's relative errors (mass and inertia, friction) taken where the prior
#: states none.
DEFAULT_PRIOR_ERRORS = (0.1, 0.3)
#: P ⪯ Σ₀ is checked up to this: the largest eigenvalue of Σ₀^-½ P Σ₀^-½ may reach
#: 1 + this (a file rounds P to 8 significant digits).
PRIOR_TOLERANCE = 1e-5
#: An eigenvalue of P may be negative by this × its largest (rounding), no more.
PSD_TOLERANCE = 1e-6
#: The most prior a file may state (and, without one, a file of drake_fdi before 0.4,
#: the bound of P): the prior the model's own parameters and stated errors give, × this
#: in standard deviation (the identified parameters are not the prior's).
LEGACY_PRIOR_FACTOR = 10.0


def check_bounded(covariance, deviation, what: str) -> None:
    """ValueError naming ``uncertainty.covariance`` unless P ⪯ diag(deviation)².

    Args:
        covariance: P (p × p).
        deviation: the bound's square root per parameter (p,), > 0; np.inf leaves a
            parameter unbounded.
        what: what the bound is (e.g. "the prior_deviation it holds").
    """
    if not len(deviation):
        return
    with np.errstate(over="ignore", invalid="ignore"):
        scaled = covariance / deviation[:, None] / deviation[None, :]
    scaled = np.where(np.isinf(deviation)[:, None] | np.isinf(deviation)[None, :], 0.0, scaled)
    if np.all(np.isfinite(scaled)):
        largest = float(np.linalg.eigvalsh(0.5 * (scaled + scaled.T))[-1])
    else:  # beyond any float: 1e300 over a prior of 1e-6
        largest = math.inf
    if not largest <= 1.0 + PRIOR_TOLERANCE:
        raise ValueError(
            f"uncertainty.covariance exceeds the prior that bounds it ({what}): the largest "
            f"eigenvalue of Σ0^-1/2 P Σ0^-1/2 is {largest:.3g}, more than 1 (the posterior "
            "is never wider than the prior)"
        )


def prior_deviations(theta0, groups: int, coulomb, viscous, *, mass_error, friction_error):
    """Σ₀'s square root (the prior's standard deviation) per parameter of θ.

    Args:
        theta0: the prior θ₀: 10 inertial parameters per fitted group, then the Coulomb
            and viscous coefficients' corrections (0) per friction joint.
        groups: the number of fitted groups.
        coulomb, viscous: the prior's coefficients at the friction joints.
        mass_error, friction_error: the prior's relative errors e_m, e_F (> 0).
    """
    theta0 = np.asarray(theta0, dtype=float)
    sigma = np.empty_like(theta0)
    for k in range(groups):
        th = theta0[10 * k : 10 * k + 10]
        moment, inertia = np.abs(th[1:4]), np.abs(th[4:10])
        sigma[10 * k] = mass_error * abs(th[0])
        sigma[10 * k + 1 : 10 * k + 4] = mass_error * np.maximum(moment, 0.1 * moment.max())
        sigma[10 * k + 4 : 10 * k + 10] = mass_error * np.maximum(inertia, 0.1 * inertia[:3].max())
    coulomb, viscous = np.abs(np.asarray(coulomb, float)), np.abs(np.asarray(viscous, float))
    sigma[10 * groups :] = friction_error * np.concatenate([coulomb, viscous])
    # a parameter the prior puts at 0 with nothing to scale it by: a tiny, positive σ
    return np.maximum(sigma, 1e-12)


@dataclass(frozen=True)
class ModelUncertainty:
    """The error covariance P of an identified model's parameters (module docstring).

    Attributes:
        columns: the energy regressor's columns θ's inertial part holds (10 per fitted
            group).
        friction_joints: the velocity indices whose friction θ corrects.
        velocity_tolerance: ε of the smoothed sign in the friction integrals.
        window: T (s) of the windows the identification used (s is a property of a
            window of this length).
        covariance: P (p × p), p = len(columns) + 2·len(friction_joints), in θ's order.
        prior_deviation: Σ₀'s square root per parameter (p,), the prior that bounds P
            (P ⪯ Σ₀, checked), or None (a file of drake_fdi before 0.4).
    """

    columns: tuple[int, ...]
    friction_joints: tuple[int, ...]
    velocity_tolerance: float
    window: float
    covariance: np.ndarray
    prior_deviation: np.ndarray | None = None

    def __post_init__(self):
        check_finite_positive("uncertainty.velocity_tolerance", self.velocity_tolerance)
        check_finite_positive("uncertainty.window", self.window)
        for name in ("columns", "friction_joints"):
            values = list(getattr(self, name))
            repeated = sorted({c for c in values if values.count(c) > 1})
            if repeated:
                raise ValueError(
                    f"uncertainty.{name} must not repeat an entry; {repeated[0]} is given "
                    f"{values.count(repeated[0])} times"
                )
        covariance = np.asarray(self.covariance, dtype=float)
        p = self.size
        if covariance.shape != (p, p) or not np.all(np.isfinite(covariance)):
            raise ValueError(
                f"uncertainty.covariance must be a finite {p} x {p} matrix, got shape "
                f"{covariance.shape}"
            )
        scale = float(np.abs(covariance).max()) if covariance.size else 0.0
        if np.any(np.diag(covariance) < -1e-9 * scale) or np.any(
            np.abs(covariance - covariance.T) > 1e-6 * scale
        ):
            raise ValueError("uncertainty.covariance must be symmetric with a diagonal >= 0")
        if p:
            values = np.linalg.eigvalsh(0.5 * (covariance + covariance.T))
            if values[0] < -PSD_TOLERANCE * max(values[-1], 0.0):
                raise ValueError(
                    "uncertainty.covariance must be positive semi-definite; its smallest "
                    f"eigenvalue is {values[0]:.3g} (its largest {values[-1]:.3g})"
                )
        object.__setattr__(self, "covariance", covariance)
        if self.prior_deviation is not None:
            prior = np.asarray(self.prior_deviation, dtype=float).ravel()
            if prior.shape != (p,) or not np.all(np.isfinite(prior)) or np.any(prior <= 0):
                raise ValueError(
                    f"uncertainty.prior_deviation must hold {p} finite values > 0 (one per "
                    "parameter)"
                )
            object.__setattr__(self, "prior_deviation", prior)
            check_bounded(covariance, prior, "the prior_deviation it holds")

    def checked_against(self, deviation, what: str) -> None:
        """ValueError unless P ⪯ diag(``deviation``)² (up to :data:`PRIOR_TOLERANCE`).

        Args:
            deviation: a bound's square root per parameter (p,), each > 0 (np.inf: no
                bound on that parameter).
            what: what the bound is, for the error.
        """
        check_bounded(self.covariance, np.asarray(deviation, dtype=float), what)

    @classmethod
    def of_fit(
        cls,
        a,
        *,
        prior_deviation,
        noise: float,
        spacing: float,
        window: float,
        columns,
        friction_joints,
        velocity_tolerance: float,
    ) -> ModelUncertainty:
        """P of a fit on the windows ``a`` (module docstring).

        Args:
            a: the design A (windows × p).
            prior_deviation: Σ₀'s square root per parameter (:func:`prior_deviations`),
                each > 0.
            noise: σ, the held-out residual's standard deviation (J), > 0.
            spacing: Δ, the windows' spacing (s).
            window: T (s).
            columns, friction_joints, velocity_tolerance: the attributes.
        """
        a = np.asarray(a, dtype=float)
        noise = check_finite_positive("noise", noise)
        weight = check_finite_positive("spacing", spacing) / (
            check_finite_positive("window", window) * noise**2
        )
        prior = np.asarray(prior_deviation, dtype=float).ravel()
        if prior.shape != (a.shape[1],) or not np.all(np.isfinite(prior)) or np.any(prior <= 0):
            raise ValueError(
                f"prior_deviation must hold {a.shape[1]} finite values > 0 (one per column "
                f"of a), got {prior_deviation!r}"
            )
        # P = Σ₀^½ (Σ₀^½ AᵀA Σ₀^½ w + I)⁻¹ Σ₀^½: well conditioned whatever the scales
        scaled = a * prior
        values, vectors = np.linalg.eigh(weight * (scaled.T @ scaled))
        inner = (vectors / (np.maximum(values, 0.0) + 1.0)) @ vectors.T
        covariance = prior[:, None] * inner * prior[None, :]
        return cls(
            columns=tuple(int(c) for c in columns),
            friction_joints=tuple(int(j) for j in friction_joints),
            velocity_tolerance=float(velocity_tolerance),
            window=float(window),
            covariance=0.5 * (covariance + covariance.T),
            prior_deviation=prior,
        )

    @property
    def size(self) -> int:
        """p: the number of parameters."""
        return len(self.columns) + 2 * len(self.friction_joints)

    def integrands(self, v) -> np.ndarray:
        """[q̇ sgn_ε(q̇), q̇²] at the friction joints (N, 2·joints).

        Args:
            v: velocities (N, nv).
        """
        v = np.asarray(v)[:, list(self.friction_joints)]
        return np.hstack([v * smooth_sign(v, self.velocity_tolerance), v * v])

    def deviation(self, a) -> np.ndarray:
        """s = √(a P aᵀ) (J) per row of ``a``.

        Args:
            a: windows' rows (N, p) or one row (p,), as
                :func:`~drake_fdi.identification.energy_window_matrix` builds them.
        """
        a = np.atleast_2d(np.asarray(a, dtype=float))
        return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", a, self.covariance, a), 0.0))

    def on_log(self, regressor, t, x) -> tuple[np.ndarray, np.ndarray]:
        """s at every window of a log: (window end times, s).

        Args:
            regressor: the plant's :class:`~drake_fdi.regressor.EnergyRegressor`.
            t: sample times (N,), increasing.
            x: states (N, nq + nv), finite.
        """
        from drake_fdi.identification import energy_window_matrix

        t = np.asarray(t, dtype=float)
        a, ends = energy_window_matrix(
            regressor,
            t,
            x,
            window=self.window,
            joints=list(self.friction_joints),
            velocity_tolerance=self.velocity_tolerance,
            columns=list(self.columns),
        )
        return t[ends], self.deviation(a)

    def to_dict(self) -> dict:
        """Plain data (P rounded to 8 significant digits)."""
        return {
            "columns": list(self.columns),
            "friction_joints": list(self.friction_joints),
            "velocity_tolerance": self.velocity_tolerance,
            "window": self.window,
            "covariance": [[float(f"{v:.8g}") for v in row] for row in self.covariance],
            **(
                {}
                if self.prior_deviation is None
                else {"prior_deviation": [float(v) for v in self.prior_deviation]}
            ),
        }

    @classmethod
    def from_dict(cls, data: dict, *, num_parameters: int, nv: int) -> ModelUncertainty:
        """The inverse of :meth:`to_dict`, checked against the plant.

        Args:
            data: what :meth:`to_dict` gave.
            num_parameters: the plant's regressor columns (10 per rigid group).
            nv: its number of velocities.

        Raises:
            ValueError: naming what does not fit the plant or is not a covariance.
        """
        try:
            columns = [int(c) for c in data["columns"]]
            joints = [int(j) for j in data["friction_joints"]]
            eps = check_finite_positive(
                "uncertainty.velocity_tolerance", data["velocity_tolerance"]
            )
            window = check_finite_positive("uncertainty.window", data["window"])
            covariance = data["covariance"]
            prior = data.get("prior_deviation")
        except (KeyError, TypeError, AttributeError) as e:
            raise ValueError(f"uncertainty: malformed ({e})") from None
        try:
            covariance = np.asarray(covariance, dtype=float)
        except (TypeError, ValueError):
            raise ValueError("uncertainty.covariance must be a matrix of numbers") from None
        if prior is not None:
            try:
                prior = np.asarray(prior, dtype=float)
            except (TypeError, ValueError):
                raise ValueError("uncertainty.prior_deviation must be a list of numbers") from None
        if any(not 0 <= c < num_parameters for c in columns):
            raise ValueError(
                f"uncertainty.columns must index the plant's {num_parameters} regressor "
                f"columns, got {columns}"
            )
        if any(not 0 <= j < nv for j in joints):
            raise ValueError(f"uncertainty.friction_joints must be velocity indices < {nv}")
        blocks = [columns[k : k + 10] for k in range(0, len(columns), 10)]
        whole = all(len(b) == 10 and b == list(range(b[0], b[0] + 10)) for b in blocks)
        # (a repeated column is named as such by the class)
        if len(set(columns)) == len(columns) and not (
            whole and all(b[0] % 10 == 0 for b in blocks)
        ):
            raise ValueError(
                "uncertainty.columns must be whole rigid groups (10 consecutive regressor "
                f"columns from a multiple of 10 each), got {columns}"
            )
        return cls(
            columns=tuple(columns),
            friction_joints=tuple(joints),
            velocity_tolerance=eps,
            window=window,
            covariance=covariance,
            prior_deviation=prior,
        )

    def prior_of_model(self, parameters, report) -> np.ndarray:
        """The most prior a model file may state, per parameter: :data:`LEGACY_PRIOR_FACTOR`
        × the stated mass error × the robot's largest |parameter| of the kind (masses,
        first moments, rotational inertias) — Σ₀ of :func:`prior_deviations` scales each
        by the parameter's own size, but an identification may move a small body's far
        from the prior's (measured on the Panda: a hand's mass to 1/50 of it) —; and
        :data:`~drake_fdi.friction.MAX_FRICTION` for the friction coefficients (likewise:
        a Coulomb coefficient of 0.005 identified as 1e-4).

        Args:
            parameters: π of every rigid group of the plant (10 per group).
            report: the model's report (its ``prior_model`` states the prior's errors).
        """
        stated = report.get("prior_model") if isinstance(report, dict) else None
        stated = stated if isinstance(stated, dict) else {}
        try:
            mass_error = abs(float(stated.get("mass_error") or 0.0))
        except (TypeError, ValueError):
            mass_error = 0.0
        if not 0 < mass_error < 1:
            mass_error = DEFAULT_PRIOR_ERRORS[0]
        n = len(self.columns)
        sigma = np.full(self.size, MAX_FRICTION)
        if n:
            pis = np.abs(np.asarray(parameters, dtype=float)[list(self.columns)]).reshape(-1, 10)
            kind = np.repeat([pis[:, 0].max(), pis[:, 1:4].max(), pis[:, 4:].max()], [1, 3, 6])
            sigma[:n] = np.tile(LEGACY_PRIOR_FACTOR * mass_error * np.maximum(kind, 1e-12), n // 10)
        return sigma

    def check_prior_of_model(self, parameters, report) -> None:
        """ValueError naming the field unless P is bounded by a plausible prior: by the
        ``prior_deviation`` the file states, itself within :meth:`prior_of_model`, or (a
        file without it, before 0.4) by :meth:`prior_of_model`.

        Args:
            parameters, report: as for :meth:`prior_of_model`.
        """
        most = self.prior_of_model(parameters, report)
        if self.prior_deviation is None:
            self.checked_against(most, "none stated: the most plausible one")
            return
        over = np.flatnonzero(self.prior_deviation > most)
        if len(over):
            k = int(over[0])
            raise ValueError(
                f"uncertainty.prior_deviation[{k}] is {self.prior_deviation[k]:.3g}, more than "
                f"the plausible {most[k]:.3g} ({LEGACY_PRIOR_FACTOR:g} x the stated mass error x "
                f"the model's largest parameter of its kind; {MAX_FRICTION:g} for a "
                "friction coefficient)"
            )
