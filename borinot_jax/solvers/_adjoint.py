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
weighted by the costates included); mu are its costates. It is solved by one Riccati sweep
with the stage Hessians as matrices, or (``STAGE_HESSIAN = "matrix_free"``) without forming
the dynamics curvature: projected conjugate gradients, each iteration one Hessian-vector
product of every stage and one Riccati sweep with the cost Hessians alone (the
preconditioner) — 3x faster for one cotangent on the 255-node mission, slower for a
Jacobian of several metrics (RESULTS.md, "What a gradient costs").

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


#: How the adjoint's LQR system is solved (read when tracing; a benchmark's switch: programs
#: already traced keep the route they were traced with):
#:
#: - "forward_over_reverse": the exact stage Hessians of the Lagrangian as matrices (jacfwd of
#:   a gradient, jax.hessian: n = ndx + nu directions of one reverse pass a node), then one
#:   Riccati sweep;
#: - "forward_over_forward": the same matrices by jacfwd of jacfwd (n^2 second-order
#:   directions; 3.4x slower, RESULTS.md "What a gradient costs");
#: - "matrix_free": no dynamics curvature matrices: conjugate gradients on the sensitivity
#:   system, each iteration one Hessian-vector product of every stage (forward over reverse:
#:   one direction, not n) and one LQR solve with the cost Hessians alone as preconditioner
#:   (its iterates stay on the linearised dynamics: projected CG), to :data:`CG_RTOL`.
#:
#: The default is the matrices: they are computed once for every cotangent of a Jacobian
#: (``jacrev`` of several metrics), where conjugate gradients run once per cotangent. Measured
#: on bench_sagittal (RESULTS.md "What a gradient costs"): one trajectory cotangent 209 vs
#: 632 ms for the adjoint with matrix_free; five metrics and their Jacobian (``borinot study``)
#: 3.40x vs 2.14x the solve with the matrices.
STAGE_HESSIAN = "forward_over_reverse"
_STAGE_HESSIANS = {
    "forward_over_forward": lambda f: jax.jacfwd(jax.jacfwd(f)),
    "forward_over_reverse": lambda f: jax.jacfwd(jax.jacrev(f)),
}
#: matrix_free: stop when sqrt(r.z / r0.z0) (the preconditioned residual's norm, relative)
#: falls below this, or after CG_MAX_ITERATIONS.
CG_RTOL = 1e-10
CG_MAX_ITERATIONS = 100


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


def _stage_cost(problem: Problem, x, u, data, dt, ndx: int):
    """z_k -> dt l_k(x (+) dx, u + du): the node's cost in tangent coordinates (dx: z[:ndx])."""
    return lambda z: node_cost(problem.cost, problem.params, problem.dynamics.integrate(x, z[:ndx]), u + z[ndx:],
                               data, dt)


def _terminal_fn(problem: Problem, x):
    return lambda dx: terminal_cost(problem.cost, problem.params, problem.dynamics.integrate(x, dx))


@full_float32
def implicit_gradient(problem: Problem, xs, us, g_xs, g_us, g_cost, box: bool = True):
    """Cotangent of the problem given cotangents on the optimal (xs, us) and cost.

    Args:
      problem: the problem solved. xs (N+1, nx), us (N, nu): its solution.
      g_xs (N+1, nx), g_us (N, nu), g_cost (): incoming cotangents. g_xs and g_us may both
        be None (no cotangent on the trajectory, e.g. a loss of the optimal cost alone): the
        adjoint LQR's right-hand side is then zero, so w = mu = 0 and only the envelope
        theorem's term is computed, without stage Hessians (the solve passes None for
        symbolic zeros).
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

    trajectory_cotangent = g_xs is not None or g_us is not None
    g_xs = jnp.zeros_like(xs) if g_xs is None else g_xs
    g_us = jnp.zeros_like(us) if g_us is None else g_us
    g_cost = jnp.zeros((), dtype) if g_cost is None else g_cost

    # Dynamics Jacobians and cost gradients at the solution, then the costates.
    _, Fx, Fu = jax.vmap(lambda x, u, dt, mode: dyn.step_jacobians(problem.params, x, u, dt, mode))(
        xs[:-1], us, problem.dt, problem.modes)

    def cost_grad(x, u, data, dt):
        return jax.grad(_stage_cost(problem, x, u, data, dt, ndx))(zeros)

    lg = jax.vmap(cost_grad)(xs[:-1], us, problem.cost.running, problem.dt)
    lxN = jax.grad(_terminal_fn(problem, xs[-1]))(jnp.zeros(ndx, dtype))

    def costate(lam_next, inp):
        lx, Fx_k = inp
        lam = lx + Fx_k.T @ lam_next
        return lam, lam

    _, lam_run = jax.lax.scan(costate, lxN, (lg[:, :ndx], Fx), reverse=True)
    lam = jnp.concatenate([lam_run, lxN[None]], axis=0)  # lambda_0 .. lambda_N

    if trajectory_cotangent:
        w, dxN, mu = _sensitivity(problem, xs, us, g_xs, g_us, lam, Fx, Fu, box)
    else:
        w, dxN, mu = jnp.zeros((N, ndx + nu), dtype), jnp.zeros(ndx, dtype), jnp.zeros_like(lam)

    # theta_bar = -grad_theta [w . grad_z L + mu . c]  +  g_cost grad_theta [J + lambda . c]
    # (the second term: the envelope theorem for the optimal cost).
    nu_c = mu - g_cost * lam

    def phi(pb: Problem):
        def stage(x, u, x_next, lam_next, mu_next, w_k, data, dt, mode):
            fn = _stage_lagrangian(pb, x, u, x_next, lam_next, data, dt, mode)
            jvp = jax.jvp(fn, (zeros,), (w_k,))[1] if trajectory_cotangent else 0.0  # w = 0: no second order
            defect = dyn.difference(x_next, dyn.step(pb.params, x, u, dt, mode))
            return jvp + mu_next @ defect - g_cost * node_cost(pb.cost, pb.params, x, u, data, dt)

        total = jnp.sum(jax.vmap(stage)(xs[:-1], us, xs[1:], lam[1:], nu_c[1:], w, pb.cost.running, pb.dt, pb.modes))
        if trajectory_cotangent:
            total += jax.jvp(_terminal_fn(pb, xs[-1]), (jnp.zeros(ndx, dtype),), (dxN,))[1]
        total -= g_cost * terminal_cost(pb.cost, pb.params, xs[-1])
        total += nu_c[0] @ dyn.difference(xs[0], pb.x0)
        return -total

    return jax.grad(phi)(problem)


def _sensitivity(problem: Problem, xs, us, g_xs, g_us, lam, Fx, Fu, box):
    """The adjoint LQR's solution w = (dx_k, du_k) (N, n), dx_N and its costates mu (N+1, ndx)
    for the trajectory cotangents (g_xs, g_us), by the route :data:`STAGE_HESSIAN`."""
    dyn = problem.dynamics
    ndx = lam.shape[-1]
    dtype = xs.dtype
    zeros = jnp.zeros(ndx + us.shape[-1], dtype)
    # Tangent cotangents: g_tangent = (d integrate(x, dx) / d dx)^T g_ambient.
    gx = jax.vmap(lambda x, g: jax.vjp(lambda d: dyn.integrate(x, d), jnp.zeros(ndx, dtype))[1](g)[0])(xs, g_xs)

    # Controls on an active bound are fixed in the sensitivity problem.
    scale = 1e-9 * (1.0 + jnp.abs(us))
    free = ~((us <= problem.u_lb + scale) | (us >= problem.u_ub - scale))
    if not box:
        free = jnp.ones_like(free)
    # A node of zero duration (a mission's horizon padding) has controls that act on
    # nothing (Fu = 0, running cost scaled by dt = 0): hold them fixed too, or its Quu = 0.
    free = free & (problem.dt > 0)[:, None]
    fm = free.astype(dtype)
    stage_args = (xs[:-1], us, xs[1:], lam[1:], problem.cost.running, problem.dt, problem.modes)
    HN = jax.hessian(_terminal_fn(problem, xs[-1]))(jnp.zeros(ndx, dtype))

    # Adjoint LQR: min 1/2 w^T H w - g^T w  s.t. dx_{k+1} = Fx dx_k + Fu du_k, dx_0 = 0, fixed
    # controls du = 0; (w, mu) its solution and costates.
    if STAGE_HESSIAN == "matrix_free":
        def stage_cost_hessian(x, u, x_next, lam_next, data, dt, mode):
            return jax.hessian(_stage_cost(problem, x, u, data, dt, ndx))(zeros)

        def stage_hvp(x, u, x_next, lam_next, data, dt, mode, w_k):
            fn = _stage_lagrangian(problem, x, u, x_next, lam_next, data, dt, mode)
            return jax.jvp(jax.grad(fn), (zeros,), (w_k,))[1]

        def hvp(w, wN):  # (H w) of every stage and the terminal
            return jax.vmap(stage_hvp)(*stage_args, w), HN @ wN

        factor = _riccati_factor(jax.vmap(stage_cost_hessian)(*stage_args), HN, Fx, Fu, fm, ndx)
        g = jnp.concatenate([gx[:-1], g_us * fm], axis=1)
        w, dxN, Hw, HwN = _projected_cg(hvp, lambda r, rN: _riccati_solve(factor, Fx, Fu, fm, ndx, r, rN),
                                        g, gx[-1], fm, ndx)
    else:
        hessian = _STAGE_HESSIANS[STAGE_HESSIAN]

        def stage_hessian(x, u, x_next, lam_next, data, dt, mode):
            return hessian(_stage_lagrangian(problem, x, u, x_next, lam_next, data, dt, mode))(zeros)

        H = jax.vmap(stage_hessian)(*stage_args)
        factor = _riccati_factor(H, HN, Fx, Fu, fm, ndx)
        w, dxN = _riccati_solve(factor, Fx, Fu, fm, ndx, jnp.concatenate([gx[:-1], g_us], axis=1), gx[-1])
        Hw, HwN = jnp.einsum("nij,nj->ni", H, w), HN @ dxN

    # Costates of the adjoint LQR (multipliers mu of the lifted constraints):
    # mu_k = (H w)_k^x + Fx_k^T mu_{k+1} - g_k^x, mu_N = H_N dx_N - g_N^x.
    muN = HwN - gx[-1]

    def mu_step(mu_next, inp):
        Hw_x, Fx_k, gxk = inp
        mu = Hw_x + Fx_k.T @ mu_next - gxk
        return mu, mu

    _, mu_run = jax.lax.scan(mu_step, muN, (Hw[:, :ndx], Fx, gx[:-1]), reverse=True)
    mu = jnp.concatenate([mu_run, muN[None]], axis=0)
    return w, dxN, mu


def _riccati_factor(H, HN, Fx, Fu, fm, ndx):
    """The adjoint LQR's backward pass for stage Hessians H (N, n, n), terminal HN: the
    Cholesky factors of Quu (fixed controls' rows and columns replaced by the identity), the
    feedback gains K and Qxu of every node. The affine part is :func:`_riccati_solve`'s."""
    def step(P, inp):
        Hk, Fx_k, Fu_k, f = inp
        Qxx = Hk[:ndx, :ndx] + Fx_k.T @ P @ Fx_k
        Qxu = (Hk[:ndx, ndx:] + Fx_k.T @ P @ Fu_k) * f[None, :]
        Quu = Hk[ndx:, ndx:] + Fu_k.T @ P @ Fu_k
        Quu = Quu * (f[:, None] * f[None, :]) + jnp.diag(1.0 - f)
        L = linalg.cholesky(0.5 * (Quu + Quu.T))
        K = -linalg.cho_solve(L, Qxu.T)
        P_new = Qxx + Qxu @ K
        return 0.5 * (P_new + P_new.T), (L, K, Qxu)

    _, factor = jax.lax.scan(step, HN, (H, Fx, Fu, fm), reverse=True)
    return factor


def _riccati_solve(factor, Fx, Fu, fm, ndx, g, gN):
    """w = (dx_k, du_k) (N, n) and dx_N minimising 1/2 w^T H w - g^T w on the linearised
    dynamics from dx_0 = 0 (fixed controls du = 0), H the factor's."""
    L, K, Qxu = factor

    def back(p, inp):
        L_k, Qxu_k, Fx_k, Fu_k, g_k, f = inp
        qx = -g_k[:ndx] + Fx_k.T @ p
        qu = (-g_k[ndx:] + Fu_k.T @ p) * f
        k = -linalg.cho_solve(L_k, qu[:, None])[:, 0]
        return qx + Qxu_k @ k, k

    _, k = jax.lax.scan(back, -gN, (L, Qxu, Fx, Fu, g, fm), reverse=True)

    def rollout(dx, inp):
        k_k, K_k, Fx_k, Fu_k = inp
        du = k_k + K_k @ dx
        return Fx_k @ dx + Fu_k @ du, jnp.concatenate([dx, du])

    dxN, w = jax.lax.scan(rollout, jnp.zeros(ndx, g.dtype), (k, K, Fx, Fu))
    return w, dxN


def _projected_cg(hvp, precondition, g, gN, fm, ndx):
    """Conjugate gradients on H w = g over the trajectories of the linearised dynamics
    (Gould, Hribar & Nocedal's projected CG: the preconditioner, an LQR solve, returns such a
    trajectory, so every iterate is one). Returns w, dx_N and H w (stages, terminal); NaN
    where it did not converge."""
    def mask(r):  # fixed controls carry no residual
        return r.at[:, ndx:].multiply(fm)

    def dot(a, aN, b, bN):
        return jnp.sum(a * b) + aN @ bN

    z, zN = precondition(g, gN)
    rz0 = dot(g, gN, z, zN)
    zeros, zerosN = jnp.zeros_like(g), jnp.zeros_like(gN)
    # carry: iteration, w, dx_N, H w, H w_N, r, r_N, z, z_N, p, p_N, r.z
    init = (0, zeros, zerosN, zeros, zerosN, g, gN, z, zN, z, zN, rz0)

    def cond(c):
        return (c[0] < CG_MAX_ITERATIONS) & (c[-1] > (CG_RTOL ** 2) * rz0) & (rz0 > 0)

    def body(c):
        it, w, wN, Hw, HwN, r, rN, z, zN, p, pN, rz = c
        Hp, HpN = hvp(p, pN)
        a = rz / dot(p, pN, Hp, HpN)
        w, wN, Hw, HwN = w + a * p, wN + a * pN, Hw + a * Hp, HwN + a * HpN
        r, rN = mask(r - a * Hp), rN - a * HpN
        z, zN = precondition(r, rN)
        rz_new = dot(r, rN, z, zN)
        b = rz_new / rz
        return it + 1, w, wN, Hw, HwN, r, rN, z, zN, z + b * p, zN + b * pN, rz_new

    out = jax.lax.while_loop(cond, body, init)
    # not converged in CG_MAX_ITERATIONS (a reduced Hessian that is not positive definite, as
    # the matrix route's Cholesky would also meet): NaN, never a silently wrong gradient
    ok = out[-1] <= (CG_RTOL ** 2) * rz0
    return tuple(jnp.where(ok, a, jnp.nan) for a in out[1:5])
