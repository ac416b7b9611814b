r"""Gradients through the solver by the implicit function theorem (one extra LQR sweep).

At a converged, feasible solution write the OCP in tangent coordinates z = (dx_k, du_k)
around it, with the dynamics constraints in *lifted* form

.. math::  c_0 = \bar x_0(\theta) \ominus x_0 - dx_0, \qquad
           c_{k+1} = f(x_k \oplus dx_k, u_k + du_k; \theta) \ominus x_{k+1} - dx_{k+1},

(the same feasible set as x_{k+1} (+) dx_{k+1} = f(...), but with no curvature across
stages), Lagrangian L = J + sum_k lambda_k . c_k and costates lambda_N = l_x^N,
lambda_k = l_x^k + F_x^T lambda_{k+1}. Controls on an active bound are held fixed.
The KKT conditions G(z, lambda; theta) = 0 give, for a loss with cotangent g on z,

.. math::  \bar\theta = -\nabla_\theta\, [\, w^\top \nabla_z L(0, \lambda; \theta)
                         + \mu^\top c(0; \theta) \,]

where (w, mu) solve the symmetric system H w + C^T mu = g, C w = 0: an equality-
constrained LQR with the exact stage Hessians of the Lagrangian (dynamics curvature
weighted by the costates included), solved by one Riccati sweep; mu are its costates.

The result is a cotangent for every traced leaf of the :class:`~borinot_jax.problem.Problem`:
the initial state, references, weights, time steps and the robot parameters.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import linalg
from .._precision import full_float32
from ..costs.cost import node_cost, terminal_cost
from ..problem import Problem


#: How the adjoint's exact stage Hessians are computed (read when tracing): "forward_over_forward"
#: (jacfwd of jacfwd: n^2 second-order directions of the step per node) or
#: "forward_over_reverse" (jacfwd of a gradient, jax.hessian: n directions of one reverse pass).
#: The same matrices (gradients 5e-9 relative apart on bench_sagittal); forward over reverse
#: runs the adjoint 3.4x faster for 19 % more compile (RESULTS.md, "What a gradient costs").
#: A benchmark's switch: programs already traced keep the route they were traced with.
STAGE_HESSIAN = "forward_over_reverse"
_STAGE_HESSIANS = {
    "forward_over_forward": lambda f: jax.jacfwd(jax.jacfwd(f)),
    "forward_over_reverse": lambda f: jax.jacfwd(jax.jacrev(f)),
}


def _stage_lagrangian(problem: Problem, x, u, x_next_bar, lam_next, data, dt, mode):
    """z_k -> dt l_k(x (+) dx, u + du) + lam_{k+1} . (f(x (+) dx, u + du) (-) x_{k+1})."""
    dyn = problem.dynamics
    ndx = lam_next.shape[-1]

    def fn(z):
        xx = dyn.integrate(x, z[:ndx])
        uu = u + z[ndx:]
        x1 = dyn.step(problem.params, xx, uu, dt, mode)
        return node_cost(problem.cost, problem.params, xx, uu, data, dt) + lam_next @ dyn.difference(x_next_bar, x1)

    return fn


def _terminal_fn(problem: Problem, x):
    return lambda dx: terminal_cost(problem.cost, problem.params, problem.dynamics.integrate(x, dx))


@full_float32
def implicit_gradient(problem: Problem, xs, us, g_xs, g_us, g_cost, box: bool = True):
    """Cotangent of the problem given cotangents on the optimal (xs, us) and cost.

    Args:
      problem: the problem solved. xs (N+1, nx), us (N, nu): its solution.
      g_xs (N+1, nx), g_us (N, nu), g_cost (): incoming cotangents.
      box: whether the solver enforced the control bounds (then controls on a bound are
        held fixed); False for unconstrained solvers.

    Returns:
      A Problem-shaped pytree of cotangents (zeros on non-differentiable data).
    """
    dyn = problem.dynamics
    N, nu = us.shape
    ndx = dyn.difference(xs[0], xs[0]).shape[-1]
    dtype = xs.dtype
    zeros = jnp.zeros(ndx + nu, dtype)

    # Tangent cotangents: g_tangent = (d integrate(x, dx) / d dx)^T g_ambient.
    gx = jax.vmap(lambda x, g: jax.vjp(lambda d: dyn.integrate(x, d), jnp.zeros(ndx, dtype))[1](g)[0])(xs, g_xs)

    # Dynamics Jacobians and cost gradients at the solution, then the costates.
    _, Fx, Fu = jax.vmap(lambda x, u, dt, mode: dyn.step_jacobians(problem.params, x, u, dt, mode))(
        xs[:-1], us, problem.dt, problem.modes)

    def cost_grad(x, u, data, dt):
        return jax.grad(lambda z: node_cost(problem.cost, problem.params, dyn.integrate(x, z[:ndx]), u + z[ndx:], data, dt))(
            zeros
        )

    lg = jax.vmap(cost_grad)(xs[:-1], us, problem.cost.running, problem.dt)
    lxN = jax.grad(_terminal_fn(problem, xs[-1]))(jnp.zeros(ndx, dtype))

    def costate(lam_next, inp):
        lx, Fx_k = inp
        lam = lx + Fx_k.T @ lam_next
        return lam, lam

    _, lam_run = jax.lax.scan(costate, lxN, (lg[:, :ndx], Fx), reverse=True)
    lam = jnp.concatenate([lam_run, lxN[None]], axis=0)  # lambda_0 .. lambda_N

    # Exact stage Hessians of the Lagrangian (STAGE_HESSIAN: which autodiff composition).
    hessian = _STAGE_HESSIANS[STAGE_HESSIAN]

    def stage_hessian(x, u, x_next, lam_next, data, dt, mode):
        return hessian(_stage_lagrangian(problem, x, u, x_next, lam_next, data, dt, mode))(zeros)

    H = jax.vmap(stage_hessian)(xs[:-1], us, xs[1:], lam[1:], problem.cost.running, problem.dt, problem.modes)
    HN = hessian(_terminal_fn(problem, xs[-1]))(jnp.zeros(ndx, dtype))

    # Controls on an active bound are fixed in the sensitivity problem.
    scale = 1e-9 * (1.0 + jnp.abs(us))
    free = ~((us <= problem.u_lb + scale) | (us >= problem.u_ub - scale))
    if not box:
        free = jnp.ones_like(free)
    # A node of zero duration (a mission's horizon padding) has controls that act on
    # nothing (Fu = 0, running cost scaled by dt = 0): hold them fixed too, or its Quu = 0.
    free = free & (problem.dt > 0)[:, None]

    # Adjoint LQR: min 1/2 w^T H w - g^T w  s.t. dx_{k+1} = Fx dx_k + Fu du_k, dx_0 = 0.
    def riccati(carry, inp):
        P, p = carry
        Hk, Fx_k, Fu_k, gxk, guk, f = inp
        fm = f.astype(dtype)
        Qxx = Hk[:ndx, :ndx] + Fx_k.T @ P @ Fx_k
        Qxu = (Hk[:ndx, ndx:] + Fx_k.T @ P @ Fu_k) * fm[None, :]
        Quu = Hk[ndx:, ndx:] + Fu_k.T @ P @ Fu_k
        Quu = Quu * (fm[:, None] * fm[None, :]) + jnp.diag(1.0 - fm)
        qx = -gxk + Fx_k.T @ p
        qu = (-guk + Fu_k.T @ p) * fm
        L = linalg.cholesky(0.5 * (Quu + Quu.T))
        gains = -linalg.cho_solve(L, jnp.concatenate([qu[:, None], Qxu.T], axis=1))
        k, K = gains[:, 0], gains[:, 1:]
        P_new = Qxx + Qxu @ K
        p_new = qx + Qxu @ k
        return (0.5 * (P_new + P_new.T), p_new), (k, K)

    (_, _), (k, K) = jax.lax.scan(riccati, (HN, -gx[-1]), (H, Fx, Fu, gx[:-1], g_us, free), reverse=True)

    def rollout(dx, inp):
        k_k, K_k, Fx_k, Fu_k = inp
        du = k_k + K_k @ dx
        return Fx_k @ dx + Fu_k @ du, (dx, du)

    dxN, (dxs, dus) = jax.lax.scan(rollout, jnp.zeros(ndx, dtype), (k, K, Fx, Fu))
    dxs = jnp.concatenate([dxs, dxN[None]], axis=0)

    # Costates of the adjoint LQR (multipliers mu of the lifted constraints).
    muN = HN @ dxN - gx[-1]

    def mu_step(mu_next, inp):
        Hk, Fx_k, dx, du, gxk = inp
        mu = Hk[:ndx, :ndx] @ dx + Hk[:ndx, ndx:] @ du + Fx_k.T @ mu_next - gxk
        return mu, mu

    _, mu_run = jax.lax.scan(mu_step, muN, (H, Fx, dxs[:-1], dus, gx[:-1]), reverse=True)
    mu = jnp.concatenate([mu_run, muN[None]], axis=0)

    # theta_bar = -grad_theta [w . grad_z L + mu . c]  +  g_cost grad_theta [J + lambda . c]
    # (the second term: the envelope theorem for the optimal cost).
    w = jnp.concatenate([dxs[:-1], dus], axis=1)
    nu_c = mu - g_cost * lam

    def phi(pb: Problem):
        def stage(x, u, x_next, lam_next, mu_next, w_k, data, dt, mode):
            fn = _stage_lagrangian(pb, x, u, x_next, lam_next, data, dt, mode)
            jvp = jax.jvp(fn, (zeros,), (w_k,))[1]
            defect = dyn.difference(x_next, dyn.step(pb.params, x, u, dt, mode))
            return jvp + mu_next @ defect - g_cost * node_cost(pb.cost, pb.params, x, u, data, dt)

        total = jnp.sum(jax.vmap(stage)(xs[:-1], us, xs[1:], lam[1:], nu_c[1:], w, pb.cost.running, pb.dt, pb.modes))
        total += jax.jvp(_terminal_fn(pb, xs[-1]), (jnp.zeros(ndx, dtype),), (dxN,))[1]
        total -= g_cost * terminal_cost(pb.cost, pb.params, xs[-1])
        total += nu_c[0] @ dyn.difference(xs[0], pb.x0)
        return -total

    return jax.grad(phi)(problem)
