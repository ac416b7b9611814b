"""Derivatives of the dynamics in the tangent space.

Two ways to get the discrete-step Jacobians ``Fx = d x' / d x`` (ndx, ndx) and
``Fu = d x' / d u`` (ndx, nu), both in Crocoddyl's convention (input tangent at x, output
tangent at x' = f(x, u)):

- ``method="structured"`` (default, fast): the forward dynamics is linear in u and
  ``M(q) a + b(q, v) = B u`` gives, at the solution a,

      da/du = M^-1 B,   da/dq = -M^-1 dID/dq |_a,   da/dv = -M^-1 dID/dv |_a,

  where ``dID/dq`` and ``dID/dv`` are the analytical RNEA derivatives of
  :mod:`.rnea_derivatives` (Carpentier & Mansard's recursion, as Pinocchio's
  ``computeRNEADerivatives``), and all three use one Cholesky factorisation of M. The step's manifold Jacobians (exp6 and its adjoint) are applied in
  closed form on the 6x6 base block.
- ``method="autodiff"`` (reference): ``jax.jacfwd`` of ``x (+) dx -> step(...) (-) x'``.

Both are verified against Crocoddyl and finite differences in the tests.
"""

from __future__ import annotations

import enum

import jax
import jax.numpy as jnp

from .. import linalg
from .._choices import parse
from .actuation import actuation_matrix
from .integrators import RK4_C, Integrator, step
from .model import RobotModel
from .rnea_derivatives import inverse_dynamics, rnea_derivatives, world_kinematics
from .state import difference, integrate, integrate_base_jacobians



class JacobianMethod(enum.StrEnum):
    """How step Jacobians are computed (a static choice)."""

    STRUCTURED = "structured"
    AUTODIFF = "autodiff"


METHODS = tuple(m.value for m in JacobianMethod)


def acceleration_derivatives(model: RobotModel, x, u):
    """Forward dynamics and its derivatives.

    Returns:
      a (nv,), da_dx (nv, ndx) (tangent: [dq, dv]), da_du (nv, nu).
    """
    nq, nv = model.nq, model.nv
    q, v = x[:nq], x[nq:]
    B = actuation_matrix(model)
    wk = world_kinematics(model, q, v)
    L = linalg.cholesky(wk.M)
    a = linalg.cho_solve(L, B @ u - inverse_dynamics(model, wk, v, jnp.zeros_like(v)))
    _, dID_dq, dID_dv = rnea_derivatives(model, wk, v, a)
    sol = linalg.cho_solve(L, jnp.concatenate([-dID_dq, -dID_dv, B], axis=1))
    return a, sol[:, : 2 * nv], sol[:, 2 * nv :]


def _base_rows(J6, M, nv):
    """Apply blockdiag(J6, I) (nv x nv) to the rows of M (nv, k)."""
    return jnp.concatenate([linalg.small_matmul(J6, M[:6]), M[6:nv]], axis=0)


def _integrate_x_jacobians(x, dx, nv):
    """Jacobians of integrate(x, dx) w.r.t. x and dx, as functions applied to (ndx, k) blocks."""
    J_x6, J_dx6 = integrate_base_jacobians(dx)

    def apply_x(M):
        return jnp.concatenate([_base_rows(J_x6, M[:nv], nv), M[nv:]], axis=0)

    def apply_dx(M):
        return jnp.concatenate([_base_rows(J_dx6, M[:nv], nv), M[nv:]], axis=0)

    return apply_x, apply_dx


def euler_step_jacobians(model: RobotModel, x, u, dt):
    """Semi-implicit Euler step and its Jacobians (structured). -> (x', Fx, Fu)."""
    return euler_step_jacobians_of(lambda y: acceleration_derivatives(model, y, u), x, dt, model.nq)


def euler_step_jacobians_of(acceleration_derivatives_of, x, dt, nq: int):
    """(x', Fx, Fu) of a semi-implicit Euler step, given ``y -> (a, da/dy, da/du)`` (any
    dynamics whose acceleration has tangent-space derivatives, e.g. with contacts)."""
    nv = x.shape[-1] - nq
    v = x[nq:]
    a, a_x, a_u = acceleration_derivatives_of(x)
    dx = jnp.concatenate([(v + a * dt) * dt, a * dt])
    x_next = integrate(x, dx)
    eye = jnp.eye(2 * nv, dtype=x.dtype)
    # d(dx)/dx and d(dx)/du: dx = [v dt + a dt^2, a dt]
    ddx_dx = jnp.concatenate([eye[nv:] * dt + a_x * dt * dt, a_x * dt], axis=0)
    ddx_du = jnp.concatenate([a_u * dt * dt, a_u * dt], axis=0)
    apply_x, apply_dx = _integrate_x_jacobians(x, dx, nv)
    Fx = apply_x(eye) + apply_dx(ddx_dx)
    Fu = apply_dx(ddx_du)
    return x_next, Fx, Fu


def rk4_step_jacobians(model: RobotModel, x, u, dt):
    """RK4 step and its Jacobians (structured chain rule through the 4 stages)."""
    return rk4_step_jacobians_of(lambda y: acceleration_derivatives(model, y, u), x, dt, model.nq)


def rk4_step_jacobians_of(acceleration_derivatives_of, x, dt, nq: int):
    """(x', Fx, Fu) of an RK4 step, given ``y -> (a, da/dy, da/du)`` (see
    :func:`euler_step_jacobians_of`)."""
    nv = x.shape[-1] - nq
    ndx = 2 * nv
    eye = jnp.eye(ndx, dtype=x.dtype)

    def stage(y):
        a, a_y, a_u = acceleration_derivatives_of(y)
        k = jnp.concatenate([y[nq:], a])
        # d k / d y (tangent at y) and d k / d u
        k_y = jnp.concatenate([eye[nv:], a_y], axis=0)
        k_u = jnp.concatenate([jnp.zeros_like(a_u), a_u], axis=0)
        return k, k_y, k_u

    k, k_y, k_u = stage(x)
    ks, kxs, kus = [k], [k_y], [k_u]
    for c in RK4_C[1:]:
        d = c * dt * ks[-1]
        y = integrate(x, d)
        apply_x, apply_dx = _integrate_x_jacobians(x, d, nv)
        y_x = apply_x(eye) + apply_dx(c * dt * kxs[-1])
        y_u = apply_dx(c * dt * kus[-1])
        k, k_y, k_u = stage(y)
        ks.append(k)
        kxs.append(linalg.small_matmul(k_y, y_x))
        kus.append(linalg.small_matmul(k_y, y_u) + k_u)
    w = (1.0, 2.0, 2.0, 1.0)
    dx = dt / 6.0 * sum(wi * ki for wi, ki in zip(w, ks))
    dx_x = dt / 6.0 * sum(wi * ki for wi, ki in zip(w, kxs))
    dx_u = dt / 6.0 * sum(wi * ki for wi, ki in zip(w, kus))
    apply_x, apply_dx = _integrate_x_jacobians(x, dx, nv)
    return integrate(x, dx), apply_x(eye) + apply_dx(dx_x), apply_dx(dx_u)


def step_jacobians_autodiff(model: RobotModel, x, u, dt, integrator: Integrator = Integrator.EULER):
    """Reference: Jacobians of ``step`` by ``jax.jacfwd`` in the tangent space."""
    x_next = step(model, x, u, dt, integrator)

    def perturbed(dx, du):
        return difference(x_next, step(model, integrate(x, dx), u + du, dt, integrator))

    zeros_dx = jnp.zeros(model.ndx, x.dtype)
    zeros_du = jnp.zeros(model.nu, x.dtype)
    Fx, Fu = jax.jacfwd(perturbed, argnums=(0, 1))(zeros_dx, zeros_du)
    return x_next, Fx, Fu


def step_jacobians(
    model: RobotModel,
    x,
    u,
    dt,
    integrator: Integrator = Integrator.EULER,
    method: JacobianMethod = JacobianMethod.STRUCTURED,
):
    """Discrete step and its tangent-space Jacobians: (x' (nx,), Fx (ndx, ndx), Fu (ndx, nu))."""
    integrator = parse(Integrator, integrator)
    if parse(JacobianMethod, method) is JacobianMethod.AUTODIFF:
        return step_jacobians_autodiff(model, x, u, dt, integrator)
    if integrator is Integrator.EULER:
        return euler_step_jacobians(model, x, u, dt)
    return rk4_step_jacobians(model, x, u, dt)
