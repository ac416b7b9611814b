"""Gradients and Hessians of a :class:`~borinot_jax.costs.cost.Cost` in the tangent space.

Residual Jacobians come from the residual's own ``jacobians`` method (closed form, the cost
library's residuals) or, for a plain callable, forward-mode autodiff through the manifold's
``integrate``. Hessians are Gauss-Newton (``R^T diag(a'') R``, Crocoddyl's) or exact (autodiff
through the whole node cost; for checks).
"""

from __future__ import annotations

import enum

import jax
import jax.numpy as jnp

from .._struct import struct
from ..linalg import small_matmul
from .activation import activation
from .cost import Cost, CostData, Manifold, node_cost, terminal_cost


class Hessian(enum.StrEnum):
    """How cost Hessians are formed (a static solver setting; compares and hashes as its string)."""

    GAUSS_NEWTON = "gauss_newton"
    EXACT = "exact"


@struct
class CostDerivatives:
    """Quadratic model of the cost at a trajectory (running: leading N; ``_T``: terminal)."""

    l: jax.Array
    lx: jax.Array
    lu: jax.Array
    lxx: jax.Array
    lxu: jax.Array
    luu: jax.Array
    l_T: jax.Array
    lx_T: jax.Array
    lxx_T: jax.Array


def residual_jacobians(cost: Cost, params, manifold: Manifold, x, u, refs):
    """(r, Rx, Ru): the running residual and its tangent-space Jacobians at (x, u)."""
    analytic = getattr(cost.residual, "jacobians", None)
    if analytic is not None:
        return analytic(params, x, u, refs)
    ndx = manifold.difference(x, x).shape[-1]

    def r_of(dx, du):
        return cost.residual(params, manifold.integrate(x, dx), u + du, refs)

    Rx, Ru = jax.jacfwd(r_of, argnums=(0, 1))(jnp.zeros(ndx, x.dtype), jnp.zeros_like(u))
    return cost.residual(params, x, u, refs), Rx, Ru


def terminal_residual_jacobians(cost: Cost, params, manifold: Manifold, x):
    """(r_N, Rx) of the terminal residual at x."""
    refs = cost.terminal.refs
    analytic = getattr(cost.terminal_residual, "jacobians", None)
    if analytic is not None:
        return analytic(params, x, refs)
    ndx = manifold.difference(x, x).shape[-1]
    Rx = jax.jacfwd(lambda dx: cost.terminal_residual(params, manifold.integrate(x, dx), refs))(jnp.zeros(ndx, x.dtype))
    return cost.terminal_residual(params, x, refs), Rx


def _gauss_newton_node(cost: Cost, params, manifold: Manifold, x, u, data: CostData, dt):
    r, Rx, Ru = residual_jacobians(cost, params, manifold, x, u, data.refs)
    value, g, h = activation(r, data.weights, data.lb, data.ub)
    ndx = Rx.shape[-1]
    R = jnp.concatenate([Rx, Ru], axis=1)  # one product for all Hessian blocks
    grad = dt * (R.T @ g)
    hess = dt * small_matmul(R.T, h[:, None] * R)
    return dt * value, grad[:ndx], grad[ndx:], hess[:ndx, :ndx], hess[:ndx, ndx:], hess[ndx:, ndx:]


def _exact_node(cost: Cost, params, manifold: Manifold, x, u, data: CostData, dt):
    ndx = manifold.difference(x, x).shape[-1]

    def f(z):
        return node_cost(cost, params, manifold.integrate(x, z[:ndx]), u + z[ndx:], data, dt)

    z0 = jnp.zeros(ndx + u.shape[-1], x.dtype)
    g, H = jax.grad(f)(z0), jax.hessian(f)(z0)
    return f(z0), g[:ndx], g[ndx:], H[:ndx, :ndx], H[:ndx, ndx:], H[ndx:, ndx:]


def node_cost_derivatives(cost: Cost, params, manifold: Manifold, x, u, data: CostData, dt,
                          hessian: Hessian = Hessian.GAUSS_NEWTON):
    """One running node's (l, lx, lu, lxx, lxu, luu) at (x, u), its data and duration dt [s]."""
    node = _gauss_newton_node if Hessian(hessian) is Hessian.GAUSS_NEWTON else _exact_node
    return node(cost, params, manifold, x, u, data, dt)


def terminal_cost_derivatives(cost: Cost, params, manifold: Manifold, xN, hessian: Hessian = Hessian.GAUSS_NEWTON):
    """The terminal node's (l_T, lx_T, lxx_T) at xN."""
    if Hessian(hessian) is Hessian.GAUSS_NEWTON:
        r, Rx = terminal_residual_jacobians(cost, params, manifold, xN)
        t = cost.terminal
        value, g, h = activation(r, t.weights, t.lb, t.ub)
        return value, Rx.T @ g, small_matmul(Rx.T, h[:, None] * Rx)

    def cT(dx):
        return terminal_cost(cost, params, manifold.integrate(xN, dx))

    z = jnp.zeros(manifold.difference(xN, xN).shape[-1], xN.dtype)
    return cT(z), jax.grad(cT)(z), jax.hessian(cT)(z)


def cost_derivatives(cost: Cost, params, manifold: Manifold, xs, us, dt, hessian: Hessian = Hessian.GAUSS_NEWTON):
    """Every node's cost value, gradients and Hessians at xs (N+1, nx), us (N, nu)."""
    def node(x, u, data, h):
        return node_cost_derivatives(cost, params, manifold, x, u, data, h, hessian)

    running = jax.vmap(node)(xs[:-1], us, cost.running, dt)
    return CostDerivatives(*running, *terminal_cost_derivatives(cost, params, manifold, xs[-1], hessian))
