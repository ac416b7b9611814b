"""Rigid-body algorithms on a free-flyer tree: kinematics, RNEA, CRBA, ABA, COM, momentum.

All quantities follow Pinocchio's conventions: ``q = [p, quat xyzw, q_joints]``,
``v = [v_base, w_base, dq]`` with the base twist in the base frame (LOCAL), body twists and
wrenches as (linear, angular) pairs expressed in each body's own frame, gravity
``model.gravity`` in the world frame. Generalized forces ``tau = [base wrench (6) in the base
frame, joint torques]``.

The loops over bodies are Python loops over the static topology (``model.parents``): they
unroll at trace time into straight-line code, so any kinematic tree of revolute/prismatic
joints compiles to a fixed schedule.
"""

from __future__ import annotations

import jax.numpy as jnp

from .. import linalg
from . import spatial as sp
from .model import RobotModel

# ---------------------------------------------------------------------------------------
# Joint motion and kinematics
# ---------------------------------------------------------------------------------------


def _axis_rotation(axis, angle):
    """Rotation by ``angle`` about the unit ``axis`` (Rodrigues, exact for unit axes)."""
    K = sp.skew(axis)
    eye = jnp.eye(3, dtype=axis.dtype)
    return eye + jnp.sin(angle) * K + (1 - jnp.cos(angle)) * sp.mm(K, K)


def joint_placement(model: RobotModel, b: int, qb):
    """Placement (R, p) of body b's frame in its parent's frame at joint position qb."""
    RJ, pJ = model.joint_rotation[b], model.joint_translation[b]
    axis = model.joint_axis[b]
    if model.joint_kinds[b - 1] == "R":
        return sp.mm(RJ, _axis_rotation(axis, qb)), pJ
    return RJ, pJ + sp.mv(RJ, axis * qb)


def joint_subspace(model: RobotModel, b: int):
    """Motion subspace S of body b's joint as a (linear, angular) pair of 3-vectors."""
    axis = model.joint_axis[b]
    zero = jnp.zeros_like(axis)
    return (zero, axis) if model.joint_kinds[b - 1] == "R" else (axis, zero)


def base_placement(q):
    """World placement (R, p) of the base from q."""
    return sp.quat_to_rot(q[3:7]), q[:3]


def local_placements(model: RobotModel, q):
    """Per body: placement in its parent frame (base: in the world). List of (R, p)."""
    out = [base_placement(q)]
    for b in range(1, model.nb):
        out.append(joint_placement(model, b, q[6 + b]))
    return out


def _chain(model: RobotModel, b: int) -> list[int]:
    """Bodies from the base to b (inclusive)."""
    chain = [b]
    while model.parents[chain[-1]] >= 0:
        chain.append(model.parents[chain[-1]])
    return chain[::-1]


def body_placement(model: RobotModel, q, b: int):
    """World placement (R, p) of body b (only its chain is computed)."""
    R, p = base_placement(q)
    for i in _chain(model, b)[1:]:
        Rl, pl = joint_placement(model, i, q[6 + i])
        R, p = sp.se3_compose(R, p, Rl, pl)
    return R, p


def forward_kinematics(model: RobotModel, q):
    """World placements (R, p) of all bodies, as a list indexed by body."""
    local = local_placements(model, q)
    world = [local[0]]
    for b in range(1, model.nb):
        world.append(sp.se3_compose(*world[model.parents[b]], *local[b]))
    return world


def body_velocity(model: RobotModel, q, v, b: int):
    """Twist (linear, angular) of body b in its own frame (LOCAL)."""
    lin, ang = v[:3], v[3:6]
    for i in _chain(model, b)[1:]:
        R, p = joint_placement(model, i, q[6 + i])
        lin, ang = sp.motion_to_child(R, p, lin, ang)
        S_l, S_a = joint_subspace(model, i)
        lin, ang = lin + S_l * v[5 + i], ang + S_a * v[5 + i]
    return lin, ang


# ---------------------------------------------------------------------------------------
# Spatial inertia helpers (mass m, COM c, rotational inertia Ic about the COM)
# ---------------------------------------------------------------------------------------


def _inertia_apply(m, c, Ic, lin, ang):
    """Spatial inertia times a twist: the body momentum (linear, angular) at the frame origin."""
    f = m * (lin - sp.cross(c, ang))
    return f, sp.mv(Ic, ang) + sp.cross(c, f)


def _inertia_origin(model: RobotModel, b: int):
    """(m, h = m c, I_o) of body b: inertia about the body-frame origin."""
    m, c, Ic = model.body_mass[b], model.body_com[b], model.body_inertia[b]
    C = sp.skew(c)
    return m, m * c, Ic - m * sp.mm(C, C)


def _inertia_to_parent(R, p, m, h, Io):
    """Express an inertia (m, h, I_o) of a child frame in its parent frame."""
    Rh = sp.mv(R, h)
    P, RH = sp.skew(p), sp.skew(Rh)
    Io_p = sp.mm(sp.mm(R, Io), jnp.swapaxes(R, -1, -2)) - sp.mm(RH, P) - sp.mm(P, RH) - m * sp.mm(P, P)
    return m, Rh + m * p, Io_p


def _inertia_matrix(m, h, Io):
    """6x6 spatial inertia matrix (linear, angular) from (m, h, I_o)."""
    H = sp.skew(h)
    top = jnp.concatenate([m * jnp.eye(3, dtype=Io.dtype), -H], -1)
    return jnp.concatenate([top, jnp.concatenate([H, Io], -1)], -2)


# ---------------------------------------------------------------------------------------
# Inverse dynamics, mass matrix, forward dynamics
# ---------------------------------------------------------------------------------------


def rnea(model: RobotModel, q, v, a):
    """Inverse dynamics tau = M(q) a + b(q, v) (recursive Newton-Euler), Pinocchio's ``rnea``."""
    local = local_placements(model, q)
    R_wb = local[0][0]
    g_b = sp.mtv(R_wb, model.gravity)
    vel = [(v[:3], v[3:6])]
    acc = [(a[:3] - g_b, a[3:6])]  # gravity as a fictitious base acceleration
    for b in range(1, model.nb):
        R, p = local[b]
        vl, va = sp.motion_to_child(R, p, *vel[model.parents[b]])
        al, aa = sp.motion_to_child(R, p, *acc[model.parents[b]])
        S_l, S_a = joint_subspace(model, b)
        dq, ddq = v[5 + b], a[5 + b]
        vl, va = vl + S_l * dq, va + S_a * dq
        cl, ca = sp.motion_cross_motion(vl, va, S_l * dq, S_a * dq)
        vel.append((vl, va))
        acc.append((al + S_l * ddq + cl, aa + S_a * ddq + ca))
    forces = []
    for b in range(model.nb):
        m, c, Ic = model.body_mass[b], model.body_com[b], model.body_inertia[b]
        fl, fa = _inertia_apply(m, c, Ic, *acc[b])
        hl, ha = _inertia_apply(m, c, Ic, *vel[b])
        xl, xa = sp.motion_cross_force(*vel[b], hl, ha)
        forces.append([fl + xl, fa + xa])
    tau_j = [None] * model.nb
    for b in range(model.nb - 1, 0, -1):
        S_l, S_a = joint_subspace(model, b)
        fl, fa = forces[b]
        tau_j[b] = jnp.sum(S_l * fl) + jnp.sum(S_a * fa)
        pl, pa = sp.force_to_parent(*local[b], fl, fa)
        par = model.parents[b]
        forces[par] = [forces[par][0] + pl, forces[par][1] + pa]
    return jnp.concatenate([forces[0][0], forces[0][1], jnp.stack(tau_j[1:]) if model.nb > 1 else jnp.zeros(0, q.dtype)])


def nonlinear_effects(model: RobotModel, q, v):
    """b(q, v) = C(q, v) v + g(q): Coriolis, centrifugal and gravity terms."""
    return rnea(model, q, v, jnp.zeros_like(v))


def _composite_inertias(model: RobotModel, local):
    comp = [_inertia_origin(model, b) for b in range(model.nb)]
    for b in range(model.nb - 1, 0, -1):
        m, h, Io = _inertia_to_parent(*local[b], *comp[b])
        pm, ph, pI = comp[model.parents[b]]
        comp[model.parents[b]] = (pm + m, ph + h, pI + Io)
    return comp


def crba(model: RobotModel, q):
    """Joint-space mass matrix M(q) (nv, nv), composite rigid-body algorithm."""
    local = local_placements(model, q)
    comp = _composite_inertias(model, local)
    nv, nb = model.nv, model.nb
    M_bb = _inertia_matrix(*comp[0])
    if nb == 1:
        return M_bb
    base_cols = []  # (6,) column of M[:6, 6+j]
    joint_rows = [[jnp.zeros((), q.dtype)] * (nb - 1) for _ in range(nb - 1)]
    for b in range(1, nb):
        m, h, Io = comp[b]
        S_l, S_a = joint_subspace(model, b)
        # F = I_c S (force at the body origin)
        fl = m * S_l - sp.cross(h, S_a)
        fa = sp.mv(Io, S_a) + sp.cross(h, S_l)
        joint_rows[b - 1][b - 1] = jnp.sum(S_l * fl) + jnp.sum(S_a * fa)
        j = b
        while model.parents[j] > 0:
            fl, fa = sp.force_to_parent(*local[j], fl, fa)
            j = model.parents[j]
            Jl, Ja = joint_subspace(model, j)
            val = jnp.sum(Jl * fl) + jnp.sum(Ja * fa)
            joint_rows[b - 1][j - 1] = val
            joint_rows[j - 1][b - 1] = val
        fl, fa = sp.force_to_parent(*local[j], fl, fa)
        base_cols.append(jnp.concatenate([fl, fa]))
    M_bj = jnp.stack(base_cols, axis=-1)  # (6, nj)
    M_jj = jnp.stack([jnp.stack(row) for row in joint_rows])
    del nv
    return jnp.concatenate(
        [jnp.concatenate([M_bb, M_bj], -1), jnp.concatenate([M_bj.T, M_jj], -1)], -2
    )


def aba(model: RobotModel, q, v, tau):
    """Forward dynamics by the articulated-body algorithm: a with M a + b = tau."""
    local = local_placements(model, q)
    R_wb = local[0][0]
    g_b = sp.mtv(R_wb, model.gravity)
    nb = model.nb
    Xinv = [None] + [sp.adjoint_inv(*local[b]) for b in range(1, nb)]  # parent -> child motion
    vel = [v[:6]]
    bias = [jnp.zeros(6, q.dtype)]
    S = [None]
    for b in range(1, nb):
        S_l, S_a = joint_subspace(model, b)
        Sb = jnp.concatenate([S_l, S_a])
        S.append(Sb)
        vb = Xinv[b] @ vel[model.parents[b]] + Sb * v[5 + b]
        vel.append(vb)
        cl, ca = sp.motion_cross_motion(vb[:3], vb[3:], Sb[:3] * v[5 + b], Sb[3:] * v[5 + b])
        bias.append(jnp.concatenate([cl, ca]))
    IA, pA = [], []
    for b in range(nb):
        I6 = _inertia_matrix(*_inertia_origin(model, b))
        IA.append(I6)
        h = I6 @ vel[b]
        xl, xa = sp.motion_cross_force(vel[b][:3], vel[b][3:], h[:3], h[3:])
        pA.append(jnp.concatenate([xl, xa]))
    U, D, u = [None] * nb, [None] * nb, [None] * nb
    for b in range(nb - 1, 0, -1):
        U[b] = IA[b] @ S[b]
        D[b] = S[b] @ U[b]
        u[b] = tau[5 + b] - S[b] @ pA[b]
        Ia = IA[b] - jnp.outer(U[b], U[b]) / D[b]
        pa = pA[b] + Ia @ bias[b] + U[b] * (u[b] / D[b])
        par = model.parents[b]
        IA[par] = IA[par] + Xinv[b].T @ Ia @ Xinv[b]
        pA[par] = pA[par] + Xinv[b].T @ pa
    # base acceleration with gravity offset; IA[0] (6x6) is SPD: the unrolled Cholesky, which
    # fuses under vmap and leaves no LAPACK call in the program (solvers/programs.py)
    a0 = linalg.cho_solve(linalg.cholesky(IA[0]), tau[:6] - pA[0])
    acc = [a0]
    ddq = []
    for b in range(1, nb):
        ap = Xinv[b] @ acc[model.parents[b]] + bias[b]
        qdd = (u[b] - U[b] @ ap) / D[b]
        ddq.append(qdd)
        acc.append(ap + S[b] * qdd)
    a_base = a0 + jnp.concatenate([g_b, jnp.zeros(3, q.dtype)])
    return jnp.concatenate([a_base, jnp.stack(ddq)]) if ddq else a_base


# ---------------------------------------------------------------------------------------
# Centre of mass and momentum
# ---------------------------------------------------------------------------------------


def center_of_mass(model: RobotModel, q):
    """Whole-body centre of mass in the world frame [m]."""
    world = forward_kinematics(model, q)
    total = jnp.zeros(3, q.dtype)
    for b in range(model.nb):
        R, p = world[b]
        total = total + model.body_mass[b] * (p + sp.mv(R, model.body_com[b]))
    return total / jnp.sum(model.body_mass)


def centroidal_momentum(model: RobotModel, q, v):
    """Spatial momentum (linear [kg m/s], angular [kg m^2/s]) about the COM, world-aligned axes.

    Equal to Pinocchio's ``computeCentroidalMomentum``.
    """
    world = forward_kinematics(model, q)
    c = center_of_mass(model, q)
    lin = jnp.zeros(3, q.dtype)
    ang = jnp.zeros(3, q.dtype)
    for b in range(model.nb):
        R, p = world[b]
        vl, va = body_velocity(model, q, v, b)
        hl, ha = _inertia_apply(model.body_mass[b], model.body_com[b], model.body_inertia[b], vl, va)
        hl_w, ha_w = sp.mv(R, hl), sp.mv(R, ha)
        lin = lin + hl_w
        ang = ang + ha_w + sp.cross(p - c, hl_w)
    return lin, ang
