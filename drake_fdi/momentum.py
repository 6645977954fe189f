"""The generalized-momentum balance of a MultibodyPlant: the kernel of the momentum
observer (De Luca and Mattone 2003), for the block and for logs.

With p = M(q)q̇ the generalized momentum, the equations of motion with a fault torque f
(generalized, f = B f_u for actuator faults) read

    ṗ = Bu − τ_F(q̇) − Dq̇ + C(q, q̇)ᵀq̇ + τ_g(q) + f                    (M1)

(Ṁ = C + Cᵀ; τ_g = −∂P/∂q is Drake's ``CalcGravityGeneralizedForces``; D the plant's
own joint damping). The *momentum impulse*

    e(t) = p(t) − p(t0) − ∫_{t0}^t (Bu − τ_F − Dq̇ + Cᵀq̇ + τ_g) dξ = ∫_{t0}^t f dξ   (M2)

is the momentum the faults delivered (the analogue of the fault energy W, eq. 15), and
the observer residual is its filtered derivative

    r = K_O s/(s + K_O) · e = K_O/(s + K_O) · f,                                (M3)

the classic r = K_O(p − p(t0) − ∫(Bu − τ_F − Dq̇ + Cᵀq̇ + τ_g + r) dξ), one component
per generalized velocity.

C(q, q̇)ᵀq̇. Drake has no Coriolis matrix (drake#14315), but ``CalcBiasTerm`` gives
C(q, q̇)q̇, and Cᵀq̇ = Ṁq̇ − C(q, q̇)q̇ (equivalently ∂K/∂q, the kinetic energy's
q-gradient: the Euler–Lagrange form of M1 is ṗ = ∂L/∂q + τ). Ṁq̇ is the directional
derivative of M along q̇: here a central difference, Ṁq̇ ≈ (M(q + δq̂) − M(q − δq̂))q̇ /
(2δ/|q̇|), q̂ = q̇/|q̇|, δ = 1e-5 (rad or m). Measured on the paper's arm (drake_fdi 0.2): it
agrees with the exact AutoDiffXd directional derivative of ``CalcMassMatrix`` to 7e-11 N m
(1.1e-10 on a UR5) and costs 26 µs per sample instead of 180 µs (41 µs instead of 640 on
the UR5).

Sampling. The terms of M2 that need the plant (p and Cᵀq̇ + τ_g, smooth functions of
the state) are evaluated at sampling instants t_k = t0 + kh and integrated by the
Adams–Moulton rule of order 4 (trapezoid and order 3 for the first two steps, and on
irregular logs the trapezoid); the rest, Bu − τ_F − Dq̇ (u and the friction's smoothed
sign switch fast), is integrated continuously by the block. The filter (M3) is applied
exactly for an impulse e that is linear between samples:

    r_{k+1} = α r_k + (1 − α)(e_{k+1} − e_k)/h,   α = exp(−K_O h),

so r_k is K_O/(s + K_O) of the fault torque averaged over each sample interval.
"""

from __future__ import annotations

import math

import numpy as np

from drake_fdi._deprecation import deprecated_keyword
from drake_fdi._validation import as_log, check_finite_positive
from drake_fdi.friction import CoulombViscousFriction
from drake_fdi.model import EnergyModel, PlantBalance

__all__ = ["MomentumBalance", "filter_coefficients", "filter_impulse", "momentum_increment"]

#: The step δ (rad or m) of the central difference of M along q̇.
MASS_MATRIX_STEP = 1e-5

#: Adams–Moulton weights (oldest sample first, then the new one), × h.
_ADAMS_MOULTON = {
    2: np.array([1.0, 1.0]) / 2.0,
    3: np.array([-1.0, 8.0, 5.0]) / 12.0,
    4: np.array([1.0, -5.0, 19.0, 9.0]) / 24.0,
}


def momentum_increment(samples, h: float) -> np.ndarray:
    """∫ over the last sample interval of a smooth signal sampled every ``h`` (order k
    Adams–Moulton).

    Args:
        samples: the signal's last k ∈ {2, 3, 4} samples (k, ...), oldest first.
        h: the sample period (s).
    """
    samples = np.asarray(samples)
    w = _ADAMS_MOULTON[len(samples)]
    return h * (w @ samples if samples.ndim <= 2 else np.tensordot(w, samples, axes=1))


def filter_coefficients(h, gain):
    """(α, β) of the exact sampled filter r_{k+1} = α r_k + β (e_{k+1} − e_k) (M3).

    Args:
        h: the sample interval (s), a scalar or an array of intervals.
        gain: K_O (1/s).
    """
    decay = gain * np.asarray(h, dtype=float)
    return np.exp(-decay), -np.expm1(-decay) / h


class MomentumBalance(PlantBalance):
    """The monitor's model of a plant's momentum balance (M1), shared by the
    :class:`~drake_fdi.observer.MomentumObserver` block and the analysis of logs.

    Args:
        plant: a finalized MultibodyPlant with nq = nv (revolute and prismatic joints).
        model: the monitor's model: an :class:`~drake_fdi.model.EnergyModel` (inertias
            and friction, e.g. identified) or a friction model (eq. 2; the plant's own
            inertias).
        plant_context: with a friction model, a context of ``plant`` with the model's
            inertias (copied); default the plant's own.
    """

    @deprecated_keyword("friction", "model")
    def __init__(self, plant, model: EnergyModel | CoulombViscousFriction, *, plant_context=None):
        super().__init__(plant, model, plant_context, who="MomentumBalance")
        c = self.context
        self._set_state = lambda x: plant.SetPositionsAndVelocities(c, x)
        self._set_q = lambda q: plant.SetPositions(c, q)
        self._mass, self._bias = plant.CalcMassMatrix, plant.CalcBiasTerm
        self._gravity = plant.CalcGravityGeneralizedForces

    def _terms(self, row):
        """(p, Cᵀq̇, τ_g) for one valid state (the block's call)."""
        q, v = row[: self.nq], row[self.nq :]
        c = self.context
        self._set_state(row)
        mass = self._mass(c)
        p = mass @ v
        ct_v = -self._bias(c)
        tau_g = self._gravity(c)
        speed = math.sqrt(v @ v)
        if speed > 0.0:
            step = MASS_MATRIX_STEP / speed
            self._set_q(q + step * v)
            ahead = self._mass(c)
            self._set_q(q - step * v)
            ct_v = ct_v + (ahead - self._mass(c)) @ v / (2.0 * step)
        return p, ct_v, tau_g

    def terms(self, x):
        """(p, Cᵀq̇, τ_g): the momentum M(q)q̇, the term C(q, q̇)ᵀq̇ = Ṁq̇ − C(q, q̇)q̇ and
        the gravity forces −∂P/∂q (one plant evaluation per sample).

        Args:
            x: a state [q; v] (nx,) or a log of states (N, nx).

        Raises:
            ValueError: for a wrong size or an invalid sample.
        """
        x, rows = self.checked_states(x)
        out = np.empty((3, len(rows), self.nv))
        for i, row in enumerate(rows):
            out[:, i] = self._terms(row)
        return tuple(o[0] for o in out) if x.ndim == 1 else tuple(out)

    def momentum_impulse(self, t, x, u):
        """Offline e(t) of M2 on a log, (N, nv).

        Bu − τ_F − Dq̇ by the trapezoidal rule; Cᵀq̇ + τ_g by Adams–Moulton of order 4
        on uniformly sampled logs (as the block), by the trapezoid on irregular ones.

        Args:
            t: sample times (N,), increasing.
            x: states [q; v] (N, nx).
            u: commanded actuations (N, nu).
        """
        t, x, u = as_log(t, x, u, nx=self.nq + self.nv, nu=self.nu)
        p, ct_v, tau_g = self.terms(x)
        plant_part = ct_v + tau_g
        supplied = self.supplied_torque(x, u)
        dt = np.diff(t)
        increments = 0.5 * (supplied[1:] + supplied[:-1]) * dt[:, None]
        if len(t) > 1 and np.ptp(dt) <= 1e-9 * dt.max():
            h = float(dt.mean())
            steps = np.empty_like(increments)
            for k in range(min(2, len(steps))):  # the first two steps: orders 2 and 3
                steps[k] = momentum_increment(plant_part[: k + 2], h)
            if len(steps) > 2:  # order 4, vectorized over the log
                w = h * _ADAMS_MOULTON[4]
                n = len(plant_part)
                steps[2:] = (
                    w[0] * plant_part[0 : n - 3]
                    + w[1] * plant_part[1 : n - 2]
                    + w[2] * plant_part[2 : n - 1]
                    + w[3] * plant_part[3:n]
                )
            increments += steps
        else:
            increments += 0.5 * (plant_part[1:] + plant_part[:-1]) * dt[:, None]
        integral = np.concatenate([np.zeros((1, self.nv)), np.cumsum(increments, axis=0)])
        return p - p[0] - integral

    def observer_residual(self, t, x, u, *, gain: float):
        """Offline observer residual r (M3) on a log, (N, nv), r(t0) = 0.

        Args:
            t, x, u: the log, as for :meth:`momentum_impulse`.
            gain: K_O (1/s) > 0.
        """
        gain = check_finite_positive("gain", gain)
        e = self.momentum_impulse(t, x, u)
        return filter_impulse(np.asarray(t, dtype=float), e, gain)


def filter_impulse(t, e, gain: float):
    """r_k of M3 from an impulse e: the exact sampled filter, r_0 = 0.

    Args:
        t: sample times (N,), increasing (irregular sampling is fine).
        e: the momentum impulse at those times (N, ...).
        gain: K_O (1/s).
    """
    r = np.zeros_like(np.asarray(e, dtype=float))
    if len(t) < 2:
        return r
    alpha, beta = filter_coefficients(np.diff(t), gain)
    de = np.diff(e, axis=0)
    if np.ptp(np.diff(t)) <= 1e-9 * np.diff(t).max():
        from scipy.signal import lfilter

        r[1:] = lfilter([beta[0]], [1.0, -alpha[0]], de, axis=0)
        return r
    for k in range(len(de)):
        r[k + 1] = alpha[k] * r[k] + beta[k] * de[k]
    return r
