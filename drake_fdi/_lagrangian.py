r"""A plant model's energies, momentum and Lagrangian gradient on whole arrays of states.

The sampled monitor (:mod:`drake_fdi.kernel`) evaluates, at every sample, the total
energy E = K + P (the energy residual, eq. 15), the generalized momentum p = M(q)q̇ and
∂L/∂q = C(q, q̇)ᵀq̇ + τ_g(q) (the momentum observer, eq. M1 of :mod:`drake_fdi.momentum`:
ṗ = Bu − τ_F − Dq̇ + ∂L/∂q + f, L = K − P), and for the model-error threshold M(q) and
G(q) = ∂P/∂q (eqs. 18–19). All of them follow from one function, the exact energy
regressor E(q, q̇) = Y(q, q̇)·π (:class:`~drake_fdi.regressor.EnergyRegressor`, batched
forward kinematics in numpy):

- P(q) = E(q, 0), K = E − P;
- ∂E/∂q_j, ∂P/∂q_j and ∂E/∂q̇_j = p_j by the complex step, f'(x) e_j = Im f(x + iδe_j)/δ
  (δ = 1e-30: no subtraction, so exact to round-off — E is analytic in x);
- M(q) by polarization of K, which is exactly quadratic in q̇:
  M_jj = 2K(q, e_j), M_jk = K(q, e_j + e_k) − K(q, e_j) − K(q, e_k).

Every quantity of a batch of N samples is one call of the regressor on a stack of
(complex) states, so the cost per sample falls with N. Plants whose joints the regressor
does not cover (not revolute, prismatic or weld) fall back to one plant evaluation per
sample (the same quantities through MultibodyPlant's own calls).
"""

from __future__ import annotations

import numpy as np

from drake_fdi.regressor import EnergyRegressor

__all__ = ["Lagrangian"]

#: The complex step δ (the imaginary part never meets a subtraction of nearby values).
_STEP = 1e-30


class Lagrangian:
    """E, P, p, ∂L/∂q, M and G of a plant with the model's parameters, batched.

    Args:
        plant: a finalized MultibodyPlant with nq = nv.
        plant_context: a context of ``plant`` holding the model's inertial parameters.
    """

    def __init__(self, plant, plant_context):
        self.plant = plant
        self.nq, self.nv = plant.num_positions(), plant.num_velocities()
        self._context = plant_context
        try:
            self._regressor = EnergyRegressor(plant)
        except ValueError:  # joints the batched kinematics does not cover
            self._regressor = None
            return
        self._parameters = self._regressor.parameters(plant_context)
        self._static = float(self._regressor.static_energy(plant_context))

    @property
    def batched(self) -> bool:
        """True when the quantities come from the batched regressor (else plant calls)."""
        return self._regressor is not None

    def _energy(self, x) -> np.ndarray:
        rows = self._regressor.rows(x)
        if np.iscomplexobj(rows):  # two real products: numpy's complex @ real is slow
            return rows.real @ self._parameters + 1j * (rows.imag @ self._parameters)
        return rows @ self._parameters

    def energy(self, x) -> np.ndarray:
        """E = K + P for valid states (N, nq + nv) → (N,)."""
        if self._regressor is None:
            return self._per_sample(x, lambda c: self._kinetic(c) + self._potential(c))
        return self._energy(x) + self._static

    def momentum_terms(self, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(E (N,), p (N, nv), ∂L/∂q (N, nq)) for valid states (N, nq + nv)."""
        x = np.asarray(x, dtype=float)
        n, nq = len(x), self.nq
        if self._regressor is None:
            return self._momentum_terms_by_plant(x)
        eye = _STEP * np.eye(self.nq + self.nv)
        moved = (x[None, :, :] + 1j * eye[:, None, :]).reshape(-1, x.shape[1])
        at_rest = x.copy()
        at_rest[:, nq:] = 0.0
        moved_rest = (at_rest[None, :, :] + 1j * eye[:nq, None, :]).reshape(-1, x.shape[1])
        values = self._energy(np.concatenate([moved, moved_rest]))
        grad_e = values[: len(moved)].imag.reshape(-1, n).T / _STEP  # (N, nq + nv)
        grad_p = values[len(moved) :].imag.reshape(nq, n).T / _STEP  # (N, nq)
        energy = values[:n].real + self._static  # a complex step leaves the real part exact
        return energy, grad_e[:, nq:], grad_e[:, :nq] - 2.0 * grad_p

    def gravity(self, q) -> np.ndarray:
        """G(q) = ∂P/∂q (the paper's, left-hand side of eq. 1), (N, nq)."""
        q = np.asarray(q, dtype=float)
        if self._regressor is None:
            x = np.hstack([q, np.zeros((len(q), self.nv))])
            return -self._per_sample(x, self.plant.CalcGravityGeneralizedForces)
        n = len(q)
        x = np.hstack([q, np.zeros((n, self.nv))])
        eye = _STEP * np.eye(self.nq + self.nv)[: self.nq]
        moved = (x[None, :, :] + 1j * eye[:, None, :]).reshape(-1, x.shape[1])
        return self._energy(moved).imag.reshape(self.nq, n).T / _STEP

    def mass_matrix(self, q) -> np.ndarray:
        """M(q), (N, nv, nv), by polarization of the kinetic energy."""
        q = np.asarray(q, dtype=float)
        n, nv = len(q), self.nv
        if self._regressor is None:
            x = np.hstack([q, np.zeros((n, nv))])
            return self._per_sample(x, self.plant.CalcMassMatrix)
        pairs = [(j, k) for j in range(nv) for k in range(j, nv)]
        v = np.zeros((len(pairs) + 1, nv))
        for i, (j, k) in enumerate(pairs):
            v[i, j] = 1.0
            v[i, k] += 1.0 if k != j else 0.0
        stack = np.concatenate(
            [np.hstack([q, np.broadcast_to(row, (n, nv))]) for row in v]
        )  # the last block has v = 0: P(q)
        values = self._energy(stack).reshape(len(v), n)
        kinetic = values[:-1] - values[-1]  # K(q, v_i) for every pair
        single = {j: kinetic[i] for i, (j, k) in enumerate(pairs) if j == k}
        m = np.empty((n, nv, nv))
        for i, (j, k) in enumerate(pairs):
            if j == k:
                m[:, j, j] = 2.0 * kinetic[i]
            else:
                m[:, j, k] = m[:, k, j] = kinetic[i] - single[j] - single[k]
        return m

    # -- fallback: one plant evaluation per sample ---------------------------------------
    def _kinetic(self, context):
        return self.plant.CalcKineticEnergy(context)

    def _potential(self, context):
        return self.plant.CalcPotentialEnergy(context)

    def _per_sample(self, x, quantity):
        context = self._context
        out = []
        for row in np.asarray(x, dtype=float):
            self.plant.SetPositionsAndVelocities(context, row)
            out.append(np.asarray(quantity(context)))
        return np.array(out)

    def _momentum_terms_by_plant(self, x):
        from drake_fdi.friction import CoulombViscousFriction
        from drake_fdi.momentum import MomentumBalance

        balance = getattr(self, "_balance", None)
        if balance is None:
            balance = self._balance = MomentumBalance(
                self.plant, CoulombViscousFriction(0.0, 0.0), plant_context=self._context
            )
        p, ct_v, tau_g = balance.terms(x)
        energy = self.energy(x)
        return energy, p, ct_v + tau_g
