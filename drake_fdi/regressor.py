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

Rigid groups. Bodies welded to a moving body (a URDF's ``fixed`` joints: tool frames such
as the UR5's ``ee_link`` and ``tool0``, the Panda's ``panda_link8`` and hand) move with
it: their energy is the parent's row times their inertia expressed about the parent's
origin in the parent's frame. So the columns are per :class:`RigidGroup` — a moving body
(its joint is revolute or prismatic) and everything welded to it — and the group's π is
the composite spatial inertia of its bodies about the root's origin, in the root's frame.
Fitting a massless tool frame as a free body would give it columns that are exact linear
combinations of its parent's (the fit then splits the parent's mass between them and
returns negative masses). Bodies welded to the world do not move: their potential energy
is the constant :meth:`EnergyRegressor.static_energy`.

Writing π back (:meth:`EnergyRegressor.set_parameters`) puts each group's composite on
its root body and zeroes the welded ones: the plant's M(q), C(q, q̇), g(q) and energy
depend on the bodies of a group only through their composite, so this plant is the same
dynamical system as one that keeps the welded bodies' own inertias (measured: the same
energy to round-off), and every body it writes is physically consistent when the group
is (keeping the welded bodies' URDF inertias and writing the root as composite − welded
can leave a root that is no body: measured on the shared Panda run, panda_link7 would get
a central principal moment of −0.014 kg m²).

Choice: the poses and velocities are computed by forward kinematics in numpy, one
rotation/translation per joint for all samples at once (in blocks of 1024 samples), from
the joint data of the MultibodyPlant (revolute, prismatic and weld joints; others raise).
``benchmarks/offline_speed.py`` measures its speed (rows per second on 20 480 random
states: ``benchmarks/results/offline_speed.json["samples_per_s"]["regressor_arm"]``, and
``benchmarks/results/offline_speed.json["samples_per_s"]["regressor_panda"]`` for the
Panda) against the alternative of one plant call per sample
(``benchmarks/results/offline_speed.json["ratio_regressor_over_plant_calls_arm"]`` on
the arm). The other alternative, a symbolic trace through ``plant.ToSymbolic()`` +
``to_sympy`` + ``lambdify``, was fast to run but took 47 s to build for the 9-dof Panda
(measured once, drake_fdi 0.2). The
batched kinematics is exact to round-off (tests compare it with ``CalcKineticEnergy +
CalcPotentialEnergy`` for random inertias on every body) and needs no build step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.tree import BodyIndex, SpatialInertia, UnitInertia

from drake_fdi._plant import check_plant_nq_equals_nv

__all__ = [
    "PARAMETER_NAMES",
    "EnergyRegressor",
    "RigidGroup",
    "inconsistency",
    "inertial_parameters",
    "pseudo_inertia",
    "spatial_inertia",
    "transform_parameters",
]

#: Samples per block of :meth:`EnergyRegressor.rows` (arrays of a block stay in cache).
ROWS_BLOCK = 1024

#: The ten inertial parameters of a body, in the order of its columns of Y.
PARAMETER_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")


def inertial_parameters(spatial_inertia) -> np.ndarray:
    """π of a Drake SpatialInertia about Bo, expressed in B (the order of PARAMETER_NAMES).

    Args:
        spatial_inertia: a pydrake ``SpatialInertia`` of a body B about its origin Bo,
            expressed in B.
    """
    m = spatial_inertia.get_mass()
    h = m * np.asarray(spatial_inertia.get_com())
    i = spatial_inertia.CalcRotationalInertia().CopyToFullMatrix3()
    return np.array([m, *h, i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])


def spatial_inertia(parameters) -> SpatialInertia:
    """The Drake SpatialInertia about Bo of π (mass > 0, or π = 0: a massless body).

    Args:
        parameters: π (10,), in the order of :data:`PARAMETER_NAMES`.

    Raises:
        ValueError: a mass ≤ 0 with other parameters not 0.
    """
    m, hx, hy, hz, ixx, iyy, izz, ixy, ixz, iyz = (float(p) for p in parameters)
    if m == 0.0 and not np.any(np.asarray(parameters, dtype=float)):
        return SpatialInertia.Zero()
    if not m > 0:
        raise ValueError(f"mass must be > 0, got {m}")
    unit = UnitInertia(ixx / m, iyy / m, izz / m, ixy / m, ixz / m, iyz / m)
    return SpatialInertia(m, np.array([hx, hy, hz]) / m, unit, skip_validity_check=True)


def _rotational(pi) -> np.ndarray:
    """The rotational inertia about the origin of π, as a 3×3 matrix."""
    return np.array([[pi[4], pi[7], pi[8]], [pi[7], pi[5], pi[9]], [pi[8], pi[9], pi[6]]])


def pseudo_inertia(parameters) -> np.ndarray:
    """J = [[Σ, h], [hᵀ, m]] of π (Σ = ½ tr(I)·1 − I, h = m c; Wensing et al. 2017): π is
    realizable by a mass distribution iff J ⪰ 0.

    Args:
        parameters: π (10,), in the order of :data:`PARAMETER_NAMES`.
    """
    pi = np.asarray(parameters, dtype=float)
    i_o = _rotational(pi)
    sigma = 0.5 * np.trace(i_o) * np.eye(3) - i_o
    return np.block([[sigma, pi[1:4, None]], [pi[None, 1:4], np.array([[pi[0]]])]])


#: Relative tolerance of :func:`inconsistency` (round-off of a file's decimal digits).
CONSISTENCY_TOLERANCE = 1e-9


def inconsistency(parameters) -> str:
    """What makes π physically inconsistent (J ⪰ 0 fails), or "" if nothing: a mass ≤ 0
    (unless all ten parameters are 0: a massless frame), a central rotational inertia
    with a negative principal moment, or one principal moment larger than the sum of the
    other two (the triangle inequality). Tolerance: :data:`CONSISTENCY_TOLERANCE` of the
    trace of the rotational inertia about the origin (a point mass, J singular, passes).

    Args:
        parameters: π (10,), in the order of :data:`PARAMETER_NAMES`.
    """
    pi = np.asarray(parameters, dtype=float)
    if not np.all(np.isfinite(pi)):
        return f"parameters are not finite: {pi}"
    if not pi.any():
        return ""
    m = pi[0]
    if not m > 0:
        return f"mass {m:.4g} <= 0"
    c = pi[1:4] / m
    i_o = _rotational(pi)
    i_c = i_o - m * (c @ c * np.eye(3) - np.outer(c, c))  # parallel-axis theorem
    moments = np.linalg.eigvalsh(i_c)
    # Relative to the inertia about the origin: the round-off of the subtraction above.
    tolerance = CONSISTENCY_TOLERANCE * max(np.trace(i_o), abs(moments).max(), 1e-300)
    if moments[0] < -tolerance:
        return f"central inertia not positive semi-definite (principal moments {moments})"
    if moments[2] > moments[0] + moments[1] + tolerance:
        return f"principal moments {moments} violate the triangle inequality"
    return ""


def transform_parameters(parameters, rotation, translation) -> np.ndarray:
    """π of a body about Ro in R from its π about Bo in B, for X_RB = (R_RB, p_RoBo_R).

    The mass stays; m c moves to R_RB·h + m p; the rotational inertia is re-expressed
    and shifted from Bo to Ro: R I Rᵀ + m(|p|²1 − p pᵀ) + 2(p·h')1 − p h'ᵀ − h' pᵀ
    (h' = R_RB·h, the first moment about Bo in R). Linear in π.

    Args:
        parameters: π of the body B about Bo, in B (the order of PARAMETER_NAMES).
        rotation: R_RB, 3×3.
        translation: p_RoBo expressed in R, (3,).
    """
    pi = np.asarray(parameters, dtype=float)
    r, p = np.asarray(rotation, dtype=float), np.asarray(translation, dtype=float)
    m, h = pi[0], r @ pi[1:4]
    i = r @ _rotational(pi) @ r.T
    i = i + m * (p @ p * np.eye(3) - np.outer(p, p))
    i = i + 2.0 * (p @ h) * np.eye(3) - np.outer(p, h) - np.outer(h, p)
    first = h + m * p
    return np.array([m, *first, i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])


@dataclass(frozen=True)
class RigidGroup:
    """A moving body and every body welded to it (directly or through other welds): one
    rigid body for the energy, with one set of ten parameters.

    Attributes:
        root: the moving body (its joint is revolute or prismatic); the group's
            parameters are about its origin, in its frame.
        welded: the bodies welded to it, parents first.
        poses: X_RB (rotation matrix, translation) of each welded body B in the root R.
    """

    root: object
    welded: tuple = ()
    poses: tuple = ()

    @property
    def name(self) -> str:
        """The root body's name (the group's name in labels and model files)."""
        return self.root.name()

    @property
    def welded_names(self) -> list[str]:
        return [b.name() for b in self.welded]

    def composite(self, plant_context) -> np.ndarray:
        """π of the group: its bodies' spatial inertias about the root's origin, in the
        root's frame, summed.

        Args:
            plant_context: a context of the plant whose inertias are read.
        """
        total = inertial_parameters(self.root.CalcSpatialInertiaInBodyFrame(plant_context))
        for body, (rotation, translation) in zip(self.welded, self.poses, strict=True):
            pi = inertial_parameters(body.CalcSpatialInertiaInBodyFrame(plant_context))
            if pi.any():
                total = total + transform_parameters(pi, rotation, translation)
        return total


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

    The columns are per :class:`RigidGroup` (a moving body and the bodies welded to it),
    ten each, in the order of ``groups``; bodies welded to the world have none (their
    potential energy is :meth:`static_energy`).

    Args:
        plant: a finalized MultibodyPlant with nq = nv whose joints are revolute,
            prismatic or weld joints, every body connected to the world through them.

    Attributes:
        groups: the rigid groups, in column order (parents first).
        bodies: the groups' root bodies, in column order.
        labels: ``"{root body}.{parameter}"`` per column, e.g. ``"link1.m"``.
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
        group_of: dict[int, int] = {}  # moving body index -> its group's root index
        members: dict[int, list[int]] = {}  # root index -> welded body indices
        order = self._order(plant, joints)
        for child in order:
            joint = joints[child]
            kind = joint.type_name()
            parent = int(joint.parent_body().index())
            x_pf = joint.frame_on_parent().GetFixedPoseInBodyFrame()
            x_cm = joint.frame_on_child().GetFixedPoseInBodyFrame()
            if kind == "revolute":
                axis = np.asarray(joint.revolute_axis(), dtype=float)
            elif kind == "prismatic":
                axis = np.asarray(joint.translation_axis(), dtype=float)
            elif kind == "weld":
                axis = None
                x_pf = x_pf.multiply(joint.X_FM())  # a weld's fixed X_FM
            else:
                raise ValueError(
                    f"EnergyRegressor: joint {joint.name()!r} is a {kind} joint; expected "
                    "revolute, prismatic or weld joints"
                )
            if axis is not None:
                group_of[child] = child
                members[child] = []
            elif parent in group_of:  # welded to a moving body: part of its group
                group_of[child] = group_of[parent]
                members[group_of[parent]].append(child)
            self._steps.append(
                _Step(
                    child,
                    parent,
                    x_pf,
                    x_cm.inverse(),
                    kind,
                    axis,
                    joint.position_start() if axis is not None else -1,
                )
            )
        context = plant.CreateDefaultContext()
        self.groups = []
        for root in (b for b in order if b in members):
            root_body = plant.get_body(BodyIndex(root))
            welded = tuple(plant.get_body(BodyIndex(b)) for b in members[root])
            poses = []
            for body in welded:
                x_rb = plant.CalcRelativeTransform(
                    context, root_body.body_frame(), body.body_frame()
                )
                poses.append((x_rb.rotation().matrix(), np.asarray(x_rb.translation())))
            self.groups.append(RigidGroup(root_body, welded, tuple(poses)))
        self.bodies = [g.root for g in self.groups]
        self._roots = [int(b.index()) for b in self.bodies]
        # Only the joints on the way to a group's root need kinematics (not the welded
        # tool frames at the tips).
        needed = set(self._roots)
        for st in reversed(self._steps):
            if st.child in needed:
                needed.add(st.parent)
        self._steps = [st for st in self._steps if st.child in needed]
        self._moving = set(group_of)
        self.labels = [f"{g.name}.{p}" for g in self.groups for p in PARAMETER_NAMES]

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
        return 10 * len(self.groups)

    def group_named(self, name: str) -> RigidGroup:
        """The group whose root body is ``name``.

        Args:
            name: the root body's name.

        Raises:
            ValueError: naming the groups, when none has that root.
        """
        for group in self.groups:
            if group.name == name:
                return group
        raise ValueError(f"no rigid group {name!r}; groups: {[g.name for g in self.groups]}")

    def parameters(self, plant_context=None) -> np.ndarray:
        """π of every group (10·groups,): the composite of its bodies about the root's
        origin, in the root's frame.

        Args:
            plant_context: a context of the plant whose inertias are read (default: the
                plant's defaults).
        """
        context = plant_context or self.plant.CreateDefaultContext()
        if not self.groups:
            return np.zeros(0)
        return np.concatenate([g.composite(context) for g in self.groups])

    def set_parameters(self, plant_context, parameters) -> None:
        """Writes π into a context: each group's composite on its root body, the welded
        bodies' inertias zeroed (the same energy and dynamics; see the module
        docstring). A group with π = 0 is massless.

        Args:
            plant_context: a context of the plant (modified).
            parameters: π of every group (10·groups,), in column order.
        """
        parameters = np.asarray(parameters, dtype=float).reshape(len(self.groups), 10)
        for group, pi in zip(self.groups, parameters, strict=True):
            group.root.SetSpatialInertiaInBodyFrame(plant_context, spatial_inertia(pi))
            for body in group.welded:
                body.SetSpatialInertiaInBodyFrame(plant_context, SpatialInertia.Zero())

    def rows(self, x) -> np.ndarray:
        """Y(x) of shape (N, 10·groups) (or (10·groups,) for one state).

        Long logs are computed in blocks of :data:`ROWS_BLOCK` samples, whose arrays stay
        in cache (the choice of blocks, measured once on the UR5 with drake_fdi 0.3:
        7.9e5 samples/s in blocks of 1000 against 1.2e5 for 20 000 samples at once).

        Args:
            x: states [q; v] (N, nq + nv) or (nq + nv,). Complex states give complex rows
                (every operation is analytic in x): the complex-step derivatives of
                :mod:`drake_fdi._lagrangian` use this.
        """
        x = np.asarray(x)
        x = x.astype(complex if np.iscomplexobj(x) else float, copy=False)
        single = x.ndim == 1
        x = np.atleast_2d(x)
        if len(x) > ROWS_BLOCK:
            return np.vstack(
                [self._rows(x[k : k + ROWS_BLOCK]) for k in range(0, len(x), ROWS_BLOCK)]
            )
        y = self._rows(x)
        return y[0] if single else y

    def _rows(self, x) -> np.ndarray:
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
        y = np.empty((n, 10 * len(self._roots)), dtype=x.dtype)
        g = self.gravity
        for k, b in enumerate(self._roots):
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
        return y

    def static_energy(self, plant_context=None) -> float:
        """The potential energy of the bodies that do not move (welded to the world): the
        constant that ``energy`` leaves out of E and that cancels in every difference.

        Args:
            plant_context: a context of the plant whose inertias are read (default: the
                plant's defaults).
        """
        context = plant_context or self.plant.CreateDefaultContext()
        total = 0.0
        for index in range(1, self.plant.num_bodies()):
            if index in self._moving:
                continue
            body = self.plant.get_body(BodyIndex(index))
            m = body.CalcSpatialInertiaInBodyFrame(context).get_mass()
            if m == 0.0:
                continue
            p = self.plant.EvalBodyPoseInWorld(context, body).multiply(
                body.CalcCenterOfMassInBodyFrame(context)
            )
            total -= m * float(self.gravity @ p)
        return total

    def energy(self, x, parameters) -> np.ndarray:
        """E = Y(x)·π, less :meth:`static_energy`.

        Args:
            x: states [q; v] (N, nx) or (nx,).
            parameters: π of every group (10·groups,).
        """
        return self.rows(x) @ np.asarray(parameters, dtype=float)
