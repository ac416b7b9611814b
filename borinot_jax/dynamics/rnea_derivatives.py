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

Implementation: in the world frame the per-body recursions are sums over ancestors
(velocities, accelerations: one product with a constant 0/1 table) or over a subtree
(composites, forces), and the row/column cases above are constant masks, so the derivatives
are a handful of (nv, 6) x (6, nv) products instead of O(nb^2) small blocks; only the
placements are composed body by body. For Borinot this halves the compiled program of the
Euler step with its Jacobians (7.4k -> 5.2k XLA ops, compile 5.0 -> 2.4 s vmapped over 256
nodes; benchmarks/RESULTS.md).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._struct import struct
from ..linalg import small_matmul as mm
from . import spatial as sp
from .model import RobotModel
from .rigid_body import forward_kinematics


def _motion_cross_matrix(m):
    """(..., 6, 6) [m x] with [m x] n = m x n for twists (linear, angular); m (..., 6)."""
    L, W = sp.skew(m[..., :3]), sp.skew(m[..., 3:])
    Z = jnp.zeros_like(L)
    return jnp.concatenate([jnp.concatenate([W, L], -1), jnp.concatenate([Z, W], -1)], -2)


def _force_cross_matrix(m):
    """(..., 6, 6) [m x*] with [m x*] f = m x* f (= -[m x]^T)."""
    L, W = sp.skew(m[..., :3]), sp.skew(m[..., 3:])
    Z = jnp.zeros_like(L)
    return jnp.concatenate([jnp.concatenate([W, Z], -1), jnp.concatenate([L, W], -1)], -2)


def _wrench_cross_matrix(h):
    """(..., 6, 6) X(h) with X(h) u = u x* h."""
    L, W = sp.skew(h[..., :3]), sp.skew(h[..., 3:])
    Z = jnp.zeros_like(L)
    return jnp.concatenate([jnp.concatenate([Z, -L], -1), jnp.concatenate([-L, -W], -1)], -2)


def _mcross(m, n):
    """m x n for twists (..., 6), row-wise."""
    return jnp.concatenate(sp.motion_cross_motion(m[..., :3], m[..., 3:], n[..., :3], n[..., 3:]), axis=-1)


def _fcross(m, f):
    """m x* f for a twist and a wrench (..., 6), row-wise."""
    return jnp.concatenate(sp.motion_cross_force(m[..., :3], m[..., 3:], f[..., :3], f[..., 3:]), axis=-1)


def _mv6(A, x):
    """A @ x over leading dimensions: A (..., 6, 6), x (..., 6)."""
    return jnp.einsum("...ab,...b->...a", A, x)


@struct
class _Tree:
    """Constant tables of a topology (numpy, so static under jit); 0/1 tables in the dtype.

    col_parent (nv,): the parent of the body each tangent column moves, ``nb`` for the base
      columns (an appended row: zero velocity, gravity-offset acceleration).
    anc_col (nb, nv): column c moves body b or one of its ancestors.
    in_subtree (nv, nv): row r's body is in the subtree of column c's body (or is it).
    strict_ancestor (nv, nv): row r's body is a strict ancestor of column c's body.
    """

    col_parent: np.ndarray
    anc_col: np.ndarray
    in_subtree: np.ndarray
    strict_ancestor: np.ndarray


def _tree(model: RobotModel, dtype) -> _Tree:
    """The tables of ``model``'s topology."""
    return _tree_tables(model.parents, np.dtype(dtype).name)


@functools.cache
def _tree_tables(parents: tuple[int, ...], dtype: str) -> _Tree:
    nb = len(parents)
    anc = np.zeros((nb, nb), bool)  # anc[b, k]: k is an ancestor of b or b itself
    for b in range(nb):
        k = b
        while k >= 0:
            anc[b, k] = True
            k = parents[k]
    rb = np.array([0] * 6 + list(range(1, nb)))  # the body of each tangent column
    col_parent = np.array([nb if parents[b] < 0 else parents[b] for b in rb], dtype=np.int32)
    in_subtree = anc[rb[:, None], rb[None, :]]
    strict = anc[rb[None, :], rb[:, None]] & (rb[:, None] != rb[None, :])
    return _Tree(col_parent, anc[:, rb].astype(dtype), in_subtree.astype(dtype), strict.astype(dtype))


def _subtree_sum(parents: tuple[int, ...], X):
    """Subtree sums over the leading (body) axis: out[i] = sum of X[k], k in subtree(i)."""
    rows = [X[b] for b in range(len(parents))]
    for b in range(len(parents) - 1, 0, -1):
        rows[parents[b]] = rows[parents[b]] + rows[b]
    return jnp.stack(rows)


def _by_column(X):
    """Rows of a per-body array (nb, ...) for every tangent column (nv, ...): the base's
    row six times, then one row per joint (slices, not a gather)."""
    base = jnp.broadcast_to(X[:1], (6,) + X.shape[1:])
    return jnp.concatenate([base, X[1:]], axis=0)


def _world_inertias(model: RobotModel, R, p):
    """(nb, 6, 6) world-frame spatial inertias at the world origin of bodies placed at (R, p)."""
    m, c, Ic = model.body_mass, model.body_com, model.body_inertia
    C = sp.skew(c)
    Io = Ic - m[:, None, None] * sp.mm(C, C)  # about each body's origin, body axes
    Rh = sp.mv(R, m[:, None] * c)
    P, RH = sp.skew(p), sp.skew(Rh)
    Io_w = sp.mm(sp.mm(R, Io), jnp.swapaxes(R, -1, -2)) - sp.mm(RH, P) - sp.mm(P, RH) - m[:, None, None] * sp.mm(P, P)
    H = sp.skew(Rh + m[:, None] * p)
    mI = m[:, None, None] * jnp.eye(3, dtype=R.dtype)
    return jnp.concatenate([jnp.concatenate([mI, -H], -1), jnp.concatenate([H, Io_w], -1)], -2)


def _world_subspace(model: RobotModel, R, p):
    """(nv, 6) world-frame motion axis of every tangent column (rows: columns)."""
    base = sp.adjoint(R[0], p[0]).T  # local base twist -> world twist, as rows
    if model.nb == 1:
        return base
    revolute = np.array([k == "R" for k in model.joint_kinds], dtype=R.dtype)[:, None]
    axis = model.joint_axis[1:]
    ang = sp.mv(R[1:], axis * revolute)
    lin = sp.mv(R[1:], axis * (1.0 - revolute)) + sp.cross(p[1:], ang)
    return jnp.concatenate([base, jnp.concatenate([lin, ang], -1)], axis=0)


@struct
class WorldKinematics:
    """World-frame quantities of one (q, v), stacked by body (b) or tangent column (c).

    base_rotation: (3, 3) world rotation of the base. S: (nv, 6) motion axis of each column.
    vel: (nb, 6) spatial velocity of each body. inertia, composite: (nb, 6, 6) spatial inertia
    and its subtree sum. YS: (nv, 6) composite of each column's body times its axis, Y_j S_c.
    M: (nv, nv) mass matrix.
    """

    base_rotation: jax.Array
    S: jax.Array
    YS: jax.Array
    vel: jax.Array
    inertia: jax.Array
    composite: jax.Array
    M: jax.Array


def world_kinematics(model: RobotModel, q, v) -> WorldKinematics:
    """Forward kinematics, velocities, inertias, composites and M at (q, v)."""
    t = _tree(model, q.dtype)
    world = forward_kinematics(model, q)
    R = jnp.stack([w[0] for w in world])
    p = jnp.stack([w[1] for w in world])
    S = _world_subspace(model, R, p)
    vel = mm(t.anc_col * v, S)  # sum of the ancestors' S_c v_c
    inertia = _world_inertias(model, R, p)
    Y = _subtree_sum(model.parents, inertia)
    YS = _mv6(_by_column(Y), S)  # (nv, 6): Y of column c's body times S_c
    T = mm(S, YS.T)  # T[r, c] = S_r . Y_{body c} S_c
    M = t.in_subtree.T * T + t.strict_ancestor.T * T.T
    return WorldKinematics(R[0], S, YS, vel, inertia, Y, M)


def _gravity_offset(model: RobotModel):
    return jnp.concatenate([-model.gravity, jnp.zeros(3, model.gravity.dtype)])


def _accelerations(model: RobotModel, wk: WorldKinematics, v, a):
    """(nb, 6) world-frame spatial accelerations (with the -g offset) of every body:
    the sum over ancestor columns of S_c a_c + (v_body(c) x S_c) v_c."""
    t = _tree(model, v.dtype)
    Z = wk.S * a[:, None] + _mcross(_by_column(wk.vel), wk.S) * v[:, None]
    return _gravity_offset(model) + mm(t.anc_col, Z)


def _body_forces(model: RobotModel, wk: WorldKinematics, acc):
    """(nb, 6) subtree sums F_i of f_k = I_k a_k + v_k x* I_k v_k (world frame)."""
    f = _mv6(wk.inertia, acc) + _fcross(wk.vel, _mv6(wk.inertia, wk.vel))
    return _subtree_sum(model.parents, f)


def inverse_dynamics(model: RobotModel, wk: WorldKinematics, v, a):
    """tau = M a + b at the (q, v) of ``wk`` (world-frame RNEA)."""
    F = _body_forces(model, wk, _accelerations(model, wk, v, a))
    return jnp.sum(wk.S * _by_column(F), axis=-1)


def rnea_derivatives(model: RobotModel, wk: WorldKinematics, v, a):
    """(tau, dtau/dq, dtau/dv) at the (q, v) of ``wk`` and acceleration a."""
    t = _tree(model, v.dtype)
    nv, dtype = model.nv, v.dtype
    S, vel, Y, inertia = wk.S, wk.vel, wk.composite, wk.inertia
    acc = _accelerations(model, wk, v, a)
    F = _body_forces(model, wk, acc)
    inertia = wk.inertia
    D = (_force_cross_matrix(vel) @ inertia - inertia @ _motion_cross_matrix(vel)
         + _wrench_cross_matrix(_mv6(inertia, vel)))
    D = _subtree_sum(model.parents, D)
    Fc = _by_column(F)
    tau = jnp.sum(S * Fc, axis=-1)

    # per column c (joint body j, parent p): u_c, dA/dq_c, dA/dv_c (rows of (nv, 6))
    v_par = jnp.concatenate([vel, jnp.zeros((1, 6), dtype)])[t.col_parent]
    a_par = jnp.concatenate([acc, _gravity_offset(model)[None]])[t.col_parent]
    u = _mcross(v_par, S)
    dAdq = _mcross(a_par, S) + _mcross(v_par, u)
    dAdv = _mcross(_by_column(vel), S) + u
    # rows r in the subtree of the column's body: S_r^T (Y_i dA_c + D_i x_c), i the row's
    # body, = (Y_i S_r) . dA_c + (D_i^T S_r) . x_c (Y symmetric)
    Dr = _by_column(D)  # (nv, 6, 6): D of the body of each index
    DtS = jnp.einsum("rba,rb->ra", Dr, S)
    # rows at strict ancestors: S_r^T (Y_j dA_c + D_j x_c [+ S_c x* F_j]), j the column's body
    Yc = _by_column(Y)
    Qq = _mv6(Yc, dAdq) + _mv6(Dr, u) + _fcross(S, Fc)
    Qv = _mv6(Yc, dAdv) + _mv6(Dr, S)
    YS = wk.YS
    dq = t.in_subtree * (mm(YS, dAdq.T) + mm(DtS, u.T)) + t.strict_ancestor * mm(S, Qq.T)
    dtau_dv = t.in_subtree * (mm(YS, dAdv.T) + mm(DtS, S.T)) + t.strict_ancestor * mm(S, Qv.T)
    # Free-flyer configuration columns, closed form: with body-frame velocities ID depends on
    # the base pose only through g_b = R^T g, so d/d(position) = 0 and
    # d/d(rotation) = -M[:, :3] [g_b]x.
    g_b = sp.mtv(wk.base_rotation, model.gravity)
    base_q = jnp.concatenate([jnp.zeros((nv, 3), dtype), -mm(wk.M[:, :3], sp.skew(g_b))], axis=1)
    dtau_dq = jnp.concatenate([base_q, dq[:, 6:]], axis=1)
    return tau, dtau_dq, dtau_dv


def rnea_with_derivatives(model: RobotModel, q, v, a):
    """tau, dtau/dq (nv, nv), dtau/dv (nv, nv) and M (nv, nv) at (q, v, a)."""
    wk = world_kinematics(model, q, v)
    tau, dq, dv = rnea_derivatives(model, wk, v, a)
    return tau, dq, dv, wk.M
