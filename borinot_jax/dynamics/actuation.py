"""Actuation: controls u = [rotor thrusts (nr) [N], joint torques (nj) [N m]] -> tau.

A rotor k at position r_k with unit thrust axis n_k (base frame), spin s_k and moment ratio
c_k = cm/cf applies to the base the wrench

    force  = f_k n_k,      moment = r_k x (f_k n_k) + s_k c_k f_k n_k

(s = +1: clockwise seen from above, +axis drag moment). With rotors fixed to the base the
generalized force is linear in u: tau = B u with B (nv, nu) constant in the base frame.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import spatial as sp
from .model import RobotModel
from .rigid_body import nonlinear_effects


def allocation_matrix(model: RobotModel):
    """(6, nr) base wrench (force, moment) per unit rotor thrust."""
    n = model.rotor_axis
    moment = sp.cross(model.rotor_position, n) + (model.rotor_spin * model.rotor_moment_ratio)[:, None] * n
    return jnp.concatenate([n, moment], axis=-1).T


def actuation_matrix(model: RobotModel):
    """(nv, nu) matrix B with tau = B u."""
    A = allocation_matrix(model)
    nj, nr = model.nj, model.nr
    top = jnp.concatenate([A, jnp.zeros((6, nj), A.dtype)], axis=1)
    bottom = jnp.concatenate([jnp.zeros((nj, nr), A.dtype), jnp.eye(nj, dtype=A.dtype)], axis=1)
    return jnp.concatenate([top, bottom], axis=0)


def generalized_force(model: RobotModel, u):
    """tau = B u (nv,)."""
    return actuation_matrix(model) @ u


@jax.jit
def hover_controls(model: RobotModel, x):
    """Minimum-norm controls giving zero acceleration at state x (exact when achievable).

    Solves B u = b(q, v) in the least-squares, minimum-norm sense. Jitted: called eagerly
    (as when a mission is compiled) it is one cached program, not ~80 tiny ones (3.7 s).
    """
    q, v = x[: model.nq], x[model.nq :]
    b = nonlinear_effects(model, q, v)
    return jnp.linalg.pinv(actuation_matrix(model)) @ b
