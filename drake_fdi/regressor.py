r"""The energy regressor: E(q, q̇) = Y(q, q̇)·π, exact, evaluated on whole arrays.

The kinetic plus potential energy of a rigid-body tree is linear in each body's ten
inertial parameters, in Drake's own parameterization of a body's SpatialInertia about
its origin Bo, expressed in its frame B::

    π_B = [m, m c_x, m c_y, m c_z, I_xx, I_yy, I_zz, I_xy, I_xz, I_yz]

(c the centre of mass from Bo, I the rotational inertia about Bo; ``RigidBody.
CalcSpatialInertiaInBodyFrame``). With ω and v the angular velocity of B and the velocity
of Bo, both expressed in B, and g the gravity vector in the world W:

    K_B = ½ m |v|² + (v × ω)·(m c) + ½ ωᵀ I ω
    P_B = −m g·p_WBo − (R_WBᵀ g)·(m c)

so the row of body B is [½|v|² − g·p_WBo, v × ω − R_WBᵀg, ½ω_x², ½ω_y², ½ω_z², ω_xω_y,
ω_xω_z, ω_yω_z] (the ½ on the squares, not on the products, since ωᵀIω counts each
product twice).

Choice (measured, see benchmarks/energy_regressor.py): the poses and velocities are
computed by forward kinematics in numpy, one rotation/translation per joint for all
samples at once, from the joint data of the MultibodyPlant (revolute, prismatic and weld
joints; others raise). Alternatives measured by earlier sessions: one plant call per
sample (5.9e4 samples/s on the paper's arm, 1.8e4 on the Panda), and a symbolic trace
through ``plant.ToSymbolic()`` + ``to_sympy`` + ``lambdify`` (fast to run, but 47 s to
build for the 9-dof Panda). The batched kinematics is exact to round-off (tests compare it
with ``CalcKineticEnergy + CalcPotentialEnergy`` for random π) and needs no build step.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import BodyIndex, SpatialInertia, UnitInertia

from drake_fdi._plant import check_plant_nq_equals_nv

__all__ = ["PARAMETER_NAMES", "EnergyRegressor", "inertial_parameters", "spatial_inertia"]

#: The ten inertial parameters of a body, in the order of its columns of Y.
PARAMETER_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")


def inertial_parameters(spatial_inertia) -> np.ndarray:
    """π of a Drake SpatialInertia about Bo, expressed in B (the order of PARAMETER_NAMES)."""
    m = spatial_inertia.get_mass()
    h = m * np.asarray(spatial_inertia.get_com())
    i = spatial_inertia.CalcRotationalInertia().CopyToFullMatrix3()
    return np.array([m, *h, i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])


def spatial_inertia(parameters) -> SpatialInertia:
    """The Drake SpatialInertia about Bo of π (mass > 0)."""
    m, hx, hy, hz, ixx, iyy, izz, ixy, ixz, iyz = (float(p) for p in parameters)
    if not m > 0:
        raise ValueError(f"mass must be > 0, got {m}")
    unit = UnitInertia(ixx / m, iyy / m, izz / m, ixy / m, ixz / m, iyz / m)
    return SpatialInertia(m, np.array([hx, hy, hz]) / m, unit, skip_validity_check=True)


def _skew(axis: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])


def _real_matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b for a complex ``a`` and a real ``b``: two real BLAS products (numpy's
    complex-by-real product takes a slow path)."""
    if np.iscomplexobj(a):
        return (a.real @ b) + 1j * (a.imag @ b)
    return a @ b


def _right(r: np.ndarray, c: np.ndarray) -> np.ndarray:
    """r (N, 3, 3) @ c (3, 3) as one matrix product (stacks of 3×3 matmuls are slow)."""
    return _real_matmul(r.reshape(-1, 3), c).reshape(r.shape)


def _apply(r: np.ndarray, p: np.ndarray) -> np.ndarray:
    """r (N, 3, 3) @ p (3,) → (N, 3)."""
    return _real_matmul(r.reshape(-1, 3), p).reshape(-1, 3)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a × b for (N, 3) arrays."""
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    bx, by, bz = b[:, 0], b[:, 1], b[:, 2]
    return np.column_stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])


def _in_body(r: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Rᵀ w row-wise: a world vector (N, 3) expressed in the body frame."""
    return np.einsum("nji,nj->ni", r, w, optimize=False)


class _Step:
    """One joint of the tree, with its constant transforms (None where identity/zero)."""

    def __init__(self, child, parent, x_pf, x_mc, kind, axis, qi):
        self.child, self.parent, self.kind, self.qi = child, parent, kind, qi
        r_pf, r_mc = x_pf.rotation().matrix(), x_mc.rotation().matrix()
        self.r_pf = None if np.array_equal(r_pf, np.eye(3)) else r_pf
        self.r_mc = None if np.array_equal(r_mc, np.eye(3)) else r_mc
        p_pf, p_mc = np.asarray(x_pf.translation()), np.asarray(x_mc.translation())
        self.p_pf = None if not p_pf.any() else p_pf
        self.p_mc = None if not p_mc.any() else p_mc
        self.axis = axis
        if kind == "revolute":
            self.k = _skew(axis)
            self.k2 = self.k @ self.k


class EnergyRegressor:
    """Y(q, q̇) of a plant's energy, batched, and the plant's π in its parameterization.

    Args:
        plant: a finalized MultibodyPlant with nq = nv whose joints are revolute,
            prismatic or weld joints (a tree; bodies without a joint are welded to the
            world by Drake only if they are... not supported: ValueError).

    Attributes:
        bodies: the moving bodies, in column order (10 columns each).
        labels: ``"{body}.{parameter}"`` per column, e.g. ``"link1.m"``.
    """

    def __init__(self, plant):
        check_plant_nq_equals_nv(plant)
        self.plant = plant
        self.nq = plant.num_positions()
        self.gravity = np.asarray(plant.gravity_field().gravity_vector(), dtype=float)
        joints = {}
        for index in plant.GetJointIndices():
            joint = plant.get_joint(index)
            joints[int(joint.child_body().index())] = joint
        self._steps = []  # (child, parent, X_PF, X_MC, kind, axis, q index), parents first
        moving = set()
        order = self._order(plant, joints)
        for child in order:
            joint = joints[child]
            kind = joint.type_name()
            parent = int(joint.parent_body().index())
            x_pf = joint.frame_on_parent().GetFixedPoseInBodyFrame()
            x_cm = joint.frame_on_child().GetFixedPoseInBodyFrame()
            x_mc = x_cm.inverse()
            if kind == "revolute":
                axis = np.asarray(joint.revolute_axis(), dtype=float)
            elif kind == "prismatic":
                axis = np.asarray(joint.translation_axis(), dtype=float)
            elif kind == "weld":
                axis = None
            else:
                raise ValueError(
                    f"EnergyRegressor: joint {joint.name()!r} is a {kind} joint; expected "
                    "revolute, prismatic or weld joints"
                )
            if kind != "weld" or parent in moving:
                moving.add(child)
            self._steps.append(
                _Step(
                    child,
                    parent,
                    x_pf,
                    x_mc,
                    kind,
                    axis,
                    joint.position_start() if axis is not None else -1,
                )
            )
        self.bodies = [plant.get_body(BodyIndex(b)) for b in order if b in moving]
        self._moving = [int(b.index()) for b in self.bodies]
        self.labels = [f"{b.name()}.{p}" for b in self.bodies for p in PARAMETER_NAMES]

    @staticmethod
    def _order(plant, joints) -> list[int]:
        """Body indices with every parent before its children (world excluded)."""
        children: dict[int, list[int]] = {}
        for child, joint in joints.items():
            children.setdefault(int(joint.parent_body().index()), []).append(child)
        order, stack = [], [0]
        while stack:
            for child in sorted(children.get(stack.pop(), [])):
                order.append(child)
                stack.append(child)
        missing = sorted(set(range(1, plant.num_bodies())) - set(order))
        if missing:
            names = [plant.get_body(BodyIndex(b)).name() for b in missing]
            raise ValueError(f"EnergyRegressor: bodies {names} are not connected to the world")
        return order

    @property
    def num_parameters(self) -> int:
        return 10 * len(self.bodies)

    def parameters(self, plant_context=None) -> np.ndarray:
        """π of every moving body in ``plant_context`` (default: the plant's defaults)."""
        context = plant_context or self.plant.CreateDefaultContext()
        return np.concatenate(
            [inertial_parameters(b.CalcSpatialInertiaInBodyFrame(context)) for b in self.bodies]
        )

    def set_parameters(self, plant_context, parameters) -> None:
        """Writes π into ``plant_context`` (each body's SpatialInertia about Bo)."""
        parameters = np.asarray(parameters, dtype=float).reshape(len(self.bodies), 10)
        for body, pi in zip(self.bodies, parameters, strict=True):
            if not pi.any():  # a massless body (a frame such as a tool point) stays so
                body.SetSpatialInertiaInBodyFrame(plant_context, SpatialInertia.Zero())
                continue
            body.SetSpatialInertiaInBodyFrame(plant_context, spatial_inertia(pi))

    def rows(self, x) -> np.ndarray:
        """Y(x) of shape (N, 10·bodies) for states ``x`` (N, nq + nv) (or (nx,) → (10·b,)).

        Complex states give complex rows (every operation is analytic in x): the
        complex-step derivatives of :mod:`drake_fdi._lagrangian` use this.
        """
        x = np.asarray(x)
        x = x.astype(complex if np.iscomplexobj(x) else float, copy=False)
        single = x.ndim == 1
        x = np.atleast_2d(x)
        n, nq = len(x), self.nq
        q, qd = x[:, :nq], x[:, nq:]
        zero = np.zeros((n, 3))
        pose = {0: (np.broadcast_to(np.eye(3), (n, 3, 3)), zero, zero, zero)}
        for st in self._steps:  # R_WB, p_WBo, ω_WB (W), v_WBo (W), parents first
            r_wp, p_wp, w_wp, v_wp = pose[st.parent]
            r_wf = r_wp if st.r_pf is None else _right(r_wp, st.r_pf)
            p_wf = p_wp if st.p_pf is None else p_wp + _apply(r_wp, st.p_pf)
            w_wc, spin = w_wp, None
            if st.kind == "revolute":
                angle = q[:, st.qi]
                # R_FM = I + sin(θ) K + (1 − cos θ) K² (Rodrigues), K the axis' skew matrix.
                r_wm = (
                    r_wf
                    + np.sin(angle)[:, None, None] * _right(r_wf, st.k)
                    + (1.0 - np.cos(angle))[:, None, None] * _right(r_wf, st.k2)
                )
                p_wm = p_wf
                spin = _apply(r_wf, st.axis) * qd[:, st.qi, None]  # ω_FM in W
                w_wc = w_wp + spin
            elif st.kind == "prismatic":
                r_wm = r_wf
                axis_w = _apply(r_wf, st.axis)
                p_wm = p_wf + axis_w * q[:, st.qi, None]
            else:
                r_wm, p_wm = r_wf, p_wf
            r_wc = r_wm if st.r_mc is None else _right(r_wm, st.r_mc)
            p_wc = p_wm if st.p_mc is None else p_wm + _apply(r_wm, st.p_mc)
            v_wc = v_wp if w_wp is zero else v_wp + _cross(w_wp, p_wc - p_wp)
            if spin is not None and st.p_mc is not None:
                v_wc = v_wc + _cross(spin, p_wc - p_wm)
            if st.kind == "prismatic":
                v_wc = v_wc + axis_w * qd[:, st.qi, None]
            pose[st.child] = (r_wc, p_wc, w_wc, v_wc)
        y = np.empty((n, 10 * len(self._moving)), dtype=x.dtype)
        g = self.gravity
        for k, b in enumerate(self._moving):
            r, p, w_w, v_w = pose[b]
            w, v = _in_body(r, w_w), _in_body(r, v_w)
            cols = y[:, 10 * k : 10 * k + 10]
            cols[:, 0] = 0.5 * np.einsum("ni,ni->n", v, v) - _real_matmul(p, g)
            gravity_in_body = _real_matmul(np.swapaxes(r, 1, 2).reshape(-1, 3), g)
            cols[:, 1:4] = _cross(v, w) - gravity_in_body.reshape(-1, 3)
            cols[:, 4:7] = 0.5 * w * w
            cols[:, 7] = w[:, 0] * w[:, 1]
            cols[:, 8] = w[:, 0] * w[:, 2]
            cols[:, 9] = w[:, 1] * w[:, 2]
        return y[0] if single else y

    def static_energy(self, plant_context=None) -> float:
        """The potential energy of the bodies that do not move (welded to the world): the
        constant that ``energy`` leaves out of E and that cancels in every difference."""
        context = plant_context or self.plant.CreateDefaultContext()
        total = 0.0
        for index in range(1, self.plant.num_bodies()):
            if index in self._moving:
                continue
            body = self.plant.get_body(BodyIndex(index))
            m = body.CalcSpatialInertiaInBodyFrame(context).get_mass()
            p = self.plant.EvalBodyPoseInWorld(context, body).multiply(
                body.CalcCenterOfMassInBodyFrame(context)
            )
            total -= m * float(self.gravity @ p)
        return total

    def energy(self, x, parameters) -> np.ndarray:
        """E = Y(x)·π for states ``x`` (N, nx) or (nx,)."""
        return self.rows(x) @ np.asarray(parameters, dtype=float)
