"""The state manifold SE(3) x R^nj x R^nv of a free-flying multibody.

Layout (Pinocchio's free-flyer layout)::

    x  = [ p (3) | quat xyzw (4) | q_joints (nj) | v_base (3) | w_base (3) | dq_joints (nj) ]
         \\______________ q: nq = 7 + nj _____________/ \\_________ v: nv = 6 + nj __________/
    dx = [ base twist (6) | dq_joints (nj) | dv (nv) ]            tangent, ndx = 2 nv

``p`` is the base origin in the world frame [m]; ``quat`` the base orientation (base-to-world);
``v_base``, ``w_base`` the base linear [m/s] and angular [rad/s] velocity *in the base frame*
(Pinocchio LOCAL). The base part of ``dx`` is a body-frame twist, so

    integrate(x, dx):  M' = M * exp6(dx_base),  q_j' = q_j + dq_j,  v' = v + dv
    difference(x0, x1) = dx  with  integrate(x0, dx) == x1

exactly as ``pinocchio.integrate`` / ``pinocchio.difference`` on a free-flyer model.
All functions act on one state; ``vmap`` them over trajectories.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import spatial as sp


def split(x, nj: int):
    """Split x into (p, quat, q_joints, v (nv,))."""
    return x[:3], x[3:7], x[7 : 7 + nj], x[7 + nj :]


def nj_of(x) -> int:
    """Number of joints from the state length (nx = 13 + 2 nj); x: (..., nx)."""
    return (x.shape[-1] - 13) // 2


TANGENT_GROUPS = ("base_position", "base_orientation", "joints", "base_linear_velocity", "base_angular_velocity",
                  "joint_velocities")


def tangent_groups(nj: int) -> dict[str, int]:
    """The groups of the tangent dx (ndx,) in order, with their sizes: base position 3 [m],
    base orientation 3 [rad], joints nj, base linear 3 and angular 3 velocity, joint rates nj."""
    return dict(zip(TANGENT_GROUPS, (3, 3, nj, 3, 3, nj)))


def zero(nj: int, dtype=jnp.float64):
    """The identity state: origin, identity attitude, zero joints and velocities."""
    x = jnp.zeros(13 + 2 * nj, dtype)
    return x.at[6].set(1.0)


def integrate_configuration(q, dq):
    """q (+) dq for a configuration q (nq,) and a velocity-space tangent dq (nv,)."""
    p, quat, qj = q[:3], q[3:7], q[7:]
    d_base, d_qj = dq[:6], dq[6:]
    R = sp.quat_to_rot(quat)
    t = sp.mv(sp.left_jacobian3(d_base[3:]), d_base[:3])  # translation of exp6(d_base)
    quat_new = sp.quat_mul(quat, sp.quat_exp(d_base[3:]))
    # Same hemisphere as the input quaternion (Pinocchio's convention), then unit norm.
    quat_new = jnp.where(jnp.sum(quat_new * quat) < 0, -quat_new, quat_new)
    quat_new = sp.quat_normalize(quat_new)
    return jnp.concatenate([p + sp.mv(R, t), quat_new, qj + d_qj])


def integrate(x, dx):
    """x (+) dx on the manifold. x: (nx,), dx: (ndx,) -> (nx,)."""
    nv = dx.shape[-1] // 2
    nq = nv + 1
    return jnp.concatenate([integrate_configuration(x[:nq], dx[:nv]), x[nq:] + dx[nv:]])


def difference(x0, x1):
    """x1 (-) x0: the tangent dx with integrate(x0, dx) == x1. -> (ndx,)."""
    nj = nj_of(x0)
    p0, q0, qj0, v0 = split(x0, nj)
    p1, q1, qj1, v1 = split(x1, nj)
    q_rel = sp.quat_mul(sp.quat_conj(q0), q1)
    R0 = sp.quat_to_rot(q0)
    d_base = sp.log6_quat(q_rel, sp.mtv(R0, p1 - p0))
    return jnp.concatenate([d_base, qj1 - qj0, v1 - v0])


def _block_diag_base(J6, nv: int, dtype):
    """ndx x ndx identity with the 6x6 base block replaced by J6."""
    J = jnp.eye(2 * nv, dtype=dtype)
    return J.at[:6, :6].set(J6)


def integrate_base_jacobians(dx):
    """The base blocks (Ad(exp6(w))^-1, Jexp6(w)), each (6, 6), of integrate's Jacobians.

    With w = dx[:6]: the only non-identity blocks of d integrate(x, dx) / d x and / d dx
    (joints and velocities integrate linearly). :func:`jintegrate` builds the dense
    Jacobians from them; the step derivatives apply them to row blocks directly.
    """
    R, p = sp.exp6(dx[:6])
    return sp.adjoint_inv(R, p), sp.jexp6(dx[:6])


def jintegrate(x, dx):
    """Jacobians of integrate(x, dx) in the tangent spaces.

    Returns:
      (J_x, J_dx), each (ndx, ndx): d integrate / d x (tangent at x) and d / d dx,
      both expressed in the tangent space at integrate(x, dx). Equal to
      ``pinocchio.dIntegrate(..., ARG0 / ARG1)`` on the configuration part.
    """
    nv = dx.shape[-1] // 2
    J_x6, J_dx6 = integrate_base_jacobians(dx)
    return _block_diag_base(J_x6, nv, dx.dtype), _block_diag_base(J_dx6, nv, dx.dtype)


def jdifference(x0, x1):
    """Jacobians of difference(x0, x1) w.r.t. x0 and x1 (tangent spaces).

    Returns:
      (J_x0, J_x1), each (ndx, ndx), as ``pinocchio.dDifference(..., ARG0 / ARG1)``.
    """
    dx = difference(x0, x1)
    nv = dx.shape[-1] // 2
    Jlog = sp.jlog6_of(dx[:6])
    R, p = sp.exp6(dx[:6])  # M0^-1 M1
    J_x1 = _block_diag_base(Jlog, nv, dx.dtype)
    J_x0 = -_block_diag_base(Jlog @ sp.adjoint_inv(R, p), nv, dx.dtype)
    return J_x0, J_x1
