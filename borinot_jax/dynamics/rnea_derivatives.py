"""Analytical derivatives of inverse dynamics (RNEA) in the world frame.

For ``tau = ID(q, v, a) = M(q) a + b(q, v)`` this computes ``dtau/dq`` (tangent, Pinocchio's
LOCAL free-flyer convention), ``dtau/dv`` and ``M`` in one pass over the tree, in the spirit
of Carpentier & Mansard, "Analytical derivatives of rigid body dynamics algorithms"
(RSS 2018), which Pinocchio's ``computeRNEADerivatives`` implements. It costs a few RNEA
passes instead of the 2 nv passes of forward-mode autodiff.

Notation: all spatial vectors are 6-vectors (linear, angular) expressed in the world frame at
the world origin; ``S_c`` is the world-frame motion axis of tangent column c; ``v_k`` and
``a_k`` are body k's spatial velocity and acceleration (``a`` includes the gravity offset
``-g``); ``I_k`` the world-frame spatial inertia; ``h_k = I_k v_k``;
``f_k = I_k a_k + v_k x* h_k``. Sums over the subtree of body i are composites:
``Y_i = sum I_k``, ``D_i = sum B_k`` with ``B_k = [v_k x*] I_k - I_k [v_k x] + X(h_k)``
(``X(h) u = u x* h``), ``F_i = sum f_k``.

For a column c of joint j (parent p = parent(j)):

    u_c     = v_p x S_c                      (velocity change under a q_c perturbation)
    dAdq_c  = a_p x S_c + v_p x u_c
    dAdv_c  = v_j x S_c + u_c

and for a row i (tau_i = S_i^T F_i):

    i in subtree(j):  dtau_i/dq_c = S_i^T (Y_i dAdq_c + D_i u_c)
                      dtau_i/dv_c = S_i^T (Y_i dAdv_c + D_i S_c)
    i ancestor of j:  dtau_i/dq_c = S_i^T (Y_j dAdq_c + D_j u_c + S_c x* F_j)
                      dtau_i/dv_c = S_i^T (Y_j dAdv_c + D_j S_c)
    otherwise 0;      M_ic = S_i^T Y_deeper(i,j) S_c.

The free-flyer's *configuration* columns are closed form instead: with body-frame base
velocities, ID depends on the base pose only through gravity in the base frame,
g_b = R^T g, so dtau/d(base position) = 0 and dtau/d(base rotation) = -M[:, :3] [g_b]x.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._struct import struct

from . import spatial as sp
from .model import RobotModel
from .rigid_body import _inertia_matrix, _inertia_origin, _inertia_to_parent, forward_kinematics, joint_subspace


def _motion_cross_matrix(m):
    """6x6 [m x] with [m x] n = m x n for twists (linear, angular)."""
    L, W = sp.skew(m[:3]), sp.skew(m[3:])
    Z = jnp.zeros_like(L)
    return jnp.concatenate([jnp.concatenate([W, L], -1), jnp.concatenate([Z, W], -1)], -2)


def _force_cross_matrix(m):
    """6x6 [m x*] with [m x*] f = m x* f (= -[m x]^T)."""
    L, W = sp.skew(m[:3]), sp.skew(m[3:])
    Z = jnp.zeros_like(L)
    return jnp.concatenate([jnp.concatenate([W, Z], -1), jnp.concatenate([L, W], -1)], -2)


def _wrench_cross_matrix(h):
    """6x6 X(h) with X(h) u = u x* h."""
    L, W = sp.skew(h[:3]), sp.skew(h[3:])
    Z = jnp.zeros_like(L)
    return jnp.concatenate([jnp.concatenate([Z, -L], -1), jnp.concatenate([-L, -W], -1)], -2)


def _mcross(m, n):
    """m x n for twists, on 6-vectors or on the columns of n (6, k)."""
    if n.ndim == 1:
        return jnp.concatenate(sp.motion_cross_motion(m[:3], m[3:], n[:3], n[3:]))
    return _motion_cross_matrix(m) @ n


def _world_inertia(R, p, m, h, Io):
    """6x6 world-frame spatial inertia of a body at placement (R, p)."""
    return _inertia_matrix(*_inertia_to_parent(R, p, m, h, Io))


def _ancestors(model: RobotModel, b: int) -> set[int]:
    out = set()
    while b >= 0:
        out.add(b)
        b = model.parents[b]
    return out


def _deeper(model: RobotModel, i: int, j: int):
    """The deeper of bodies i and j if one is an ancestor of (or equal to) the other, else None."""
    if i in _ancestors(model, j):
        return j
    if j in _ancestors(model, i):
        return i
    return None


@struct
class WorldKinematics:
    """World-frame quantities of one (q, v): placements, motion subspaces, velocities,
    inertias, composite inertias and the mass matrix. Lists are indexed by body."""

    world: list
    S: list  # (6, n_b) world-frame motion subspace of each body's joint
    vel: list  # (6,) world-frame spatial velocity
    inertia: list  # (6, 6) world-frame spatial inertia
    composite: list  # (6, 6) subtree sums of inertia
    M: jax.Array  # (nv, nv)


def world_kinematics(model: RobotModel, q, v) -> WorldKinematics:
    """Forward kinematics, velocities, inertias, composites and M at (q, v)."""
    world = forward_kinematics(model, q)
    nb = model.nb
    R0, p0 = world[0]
    S = [sp.adjoint(R0, p0)]  # local base twist -> world twist
    for b in range(1, nb):
        S_l, S_a = joint_subspace(model, b)
        R, p = world[b]
        S_w_a = sp.mv(R, S_a)
        S.append(jnp.concatenate([sp.mv(R, S_l) + sp.cross(p, S_w_a), S_w_a])[:, None])
    vel = [S[0] @ v[:6]]
    for b in range(1, nb):
        vel.append(vel[model.parents[b]] + S[b][:, 0] * v[5 + b])
    inertia = [_world_inertia(*world[b], *_inertia_origin(model, b)) for b in range(nb)]
    Y = list(inertia)
    for b in range(nb - 1, 0, -1):
        Y[model.parents[b]] = Y[model.parents[b]] + Y[b]
    rows = []
    for i in range(nb):
        row = []
        for j in range(nb):
            d = _deeper(model, i, j)
            row.append(S[i].T @ Y[d] @ S[j] if d is not None else jnp.zeros((S[i].shape[1], S[j].shape[1]), q.dtype))
        rows.append(jnp.concatenate(row, axis=1))
    return WorldKinematics(world, S, vel, inertia, Y, jnp.concatenate(rows, axis=0))


def _gravity_offset(model: RobotModel):
    return jnp.concatenate([-model.gravity, jnp.zeros(3, model.gravity.dtype)])


def _accelerations(model: RobotModel, wk: WorldKinematics, v, a):
    """World-frame spatial accelerations (with the -g offset) of every body."""
    acc = [_gravity_offset(model) + wk.S[0] @ a[:6]]  # base: d/dt(S v) = S a (v x v = 0)
    for b in range(1, model.nb):
        Sb = wk.S[b][:, 0]
        acc.append(acc[model.parents[b]] + Sb * a[5 + b] + _mcross(wk.vel[b], Sb) * v[5 + b])
    return acc


def _body_forces(model: RobotModel, wk: WorldKinematics, acc):
    """f_k = I_k a_k + v_k x* I_k v_k and subtree sums F_i (world frame)."""
    f = []
    for b in range(model.nb):
        h = wk.inertia[b] @ wk.vel[b]
        vb = wk.vel[b]
        f.append(wk.inertia[b] @ acc[b] + jnp.concatenate(sp.motion_cross_force(vb[:3], vb[3:], h[:3], h[3:])))
    F = list(f)
    for b in range(model.nb - 1, 0, -1):
        F[model.parents[b]] = F[model.parents[b]] + F[b]
    return F


def inverse_dynamics(model: RobotModel, wk: WorldKinematics, v, a):
    """tau = M a + b at the (q, v) of ``wk`` (world-frame RNEA)."""
    F = _body_forces(model, wk, _accelerations(model, wk, v, a))
    return jnp.concatenate([wk.S[b].T @ F[b] for b in range(model.nb)])


def rnea_derivatives(model: RobotModel, wk: WorldKinematics, v, a):
    """(tau, dtau/dq, dtau/dv) at the (q, v) of ``wk`` and acceleration a."""
    nb, nv = model.nb, model.nv
    S, vel, Y = wk.S, wk.vel, wk.composite
    dtype = v.dtype
    acc = _accelerations(model, wk, v, a)
    F = _body_forces(model, wk, acc)
    D = []
    for b in range(nb):
        I = wk.inertia[b]
        D.append(_force_cross_matrix(vel[b]) @ I - I @ _motion_cross_matrix(vel[b]) + _wrench_cross_matrix(I @ vel[b]))
    for b in range(nb - 1, 0, -1):
        D[model.parents[b]] = D[model.parents[b]] + D[b]
    tau = jnp.concatenate([S[b].T @ F[b] for b in range(nb)])

    zero6 = jnp.zeros(6, dtype)
    dq_blocks = [[None] * nb for _ in range(nb)]  # [row body i][column body j]
    dv_blocks = [[None] * nb for _ in range(nb)]
    for j in range(nb):
        par = model.parents[j]
        Sj = S[j]
        v_par = vel[par] if par >= 0 else zero6
        a_par = acc[par] if par >= 0 else _gravity_offset(model)
        u = _mcross(v_par, Sj)
        dAdq = _mcross(a_par, Sj) + _mcross(v_par, u)
        dAdv = _mcross(vel[j], Sj) + u
        for i in range(nb):
            if j in _ancestors(model, i):  # row i in the subtree of column j
                if j > 0:
                    dq_blocks[i][j] = S[i].T @ (Y[i] @ dAdq + D[i] @ u)
                dv_blocks[i][j] = S[i].T @ (Y[i] @ dAdv + D[i] @ Sj)
            elif i in _ancestors(model, j):  # row i a strict ancestor of column j
                rot = _force_cross_matrix(Sj[:, 0]) @ F[j] if Sj.shape[1] == 1 else None
                if j > 0:
                    dq_blocks[i][j] = S[i].T @ (Y[j] @ dAdq + D[j] @ u + rot[:, None])
                dv_blocks[i][j] = S[i].T @ (Y[j] @ dAdv + D[j] @ Sj)
            else:
                shape = (S[i].shape[1], Sj.shape[1])
                if j > 0:
                    dq_blocks[i][j] = jnp.zeros(shape, dtype)
                dv_blocks[i][j] = jnp.zeros(shape, dtype)
    # Free-flyer configuration columns, closed form: with body-frame velocities ID depends on
    # the base pose only through g_b = R^T g, so d/d(position) = 0 and
    # d/d(rotation) = -M[:, :3] [g_b]x.
    g_b = sp.mtv(wk.world[0][0], model.gravity)
    base_q = jnp.concatenate([jnp.zeros((nv, 3), dtype), -wk.M[:, :3] @ sp.skew(g_b)], axis=1)
    dtau_dq = base_q
    if nb > 1:
        joint_q = jnp.concatenate(
            [jnp.concatenate([dq_blocks[i][j] for j in range(1, nb)], axis=1) for i in range(nb)], axis=0
        )
        dtau_dq = jnp.concatenate([base_q, joint_q], axis=1)
    dtau_dv = jnp.concatenate([jnp.concatenate([dv_blocks[i][j] for j in range(nb)], axis=1) for i in range(nb)], axis=0)
    return tau, dtau_dq, dtau_dv


def rnea_with_derivatives(model: RobotModel, q, v, a):
    """tau, dtau/dq (nv, nv), dtau/dv (nv, nv) and M (nv, nv) at (q, v, a)."""
    wk = world_kinematics(model, q, v)
    tau, dq, dv = rnea_derivatives(model, wk, v, a)
    return tau, dq, dv, wk.M
