"""Forward passes: the FDDP gap-closing rollout and the DDP (single-shooting) rollout.

FDDP (Mastalli et al. 2020), step length alpha, defects fs:

    x_try_0 = x0 (+) (alpha - 1) fs_0
    u_try_k = clip(u_k + alpha k_k + K_k (x_try_k (-) x_k), u_lb, u_ub)
    x_try_{k+1} = f(x_try_k, u_try_k) (+) (alpha - 1) fs_{k+1}

so alpha = 1 closes every gap (a feasible rollout) and alpha -> 0 keeps the current
trajectory. DDP rolls out from x0 with no gap terms. Costs are evaluated after the rollout,
vectorized over the nodes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._struct import struct
from ..problem import Problem, total_cost


@struct
class Trial:
    """A candidate trajectory: xs (N+1, nx), us (N, nu), its cost, and the FDDP term
    dv = -sum_k fs_k . Vxx_k (xs_k (-) xs_try_k) of the expected improvement."""

    xs: jax.Array
    us: jax.Array
    cost: jax.Array
    dv: jax.Array

    @staticmethod
    def zeros(N: int, nx: int, nu: int, dtype) -> Trial:
        return Trial(jnp.zeros((N + 1, nx), dtype), jnp.zeros((N, nu), dtype), jnp.zeros((), dtype), jnp.zeros((), dtype))


def forward_pass(problem: Problem, xs, us, k, K, fs, Vxx, alpha, clamp: bool, close_gaps: bool,
                 unroll: int = 1) -> Trial:
    """The trial at step length alpha (``unroll``: nodes per iteration of the compiled loop)."""
    dyn = problem.dynamics
    close = alpha - 1.0

    def shift(x, f):
        return dyn.integrate(x, close * f) if close_gaps else x

    def node(x_next, inp):
        x_bar, u_bar, kk, KK, f, lb, ub, dt, mode = inp
        x_try = shift(x_next, f)
        u_try = u_bar + alpha * kk + KK @ dyn.difference(x_bar, x_try)
        if clamp:
            u_try = jnp.clip(u_try, lb, ub)
        return dyn.step(problem.params, x_try, u_try, dt, mode), (x_try, u_try)

    inputs = (xs[:-1], us, k, K, fs[:-1], problem.u_lb, problem.u_ub, problem.dt, problem.modes)
    x_last, (x_try, u_try) = jax.lax.scan(node, problem.x0, inputs, unroll=unroll)
    xs_try = jnp.concatenate([x_try, shift(x_last, fs[-1])[None]], axis=0)
    cost = total_cost(problem, xs_try, u_try)
    dx = jax.vmap(dyn.difference)(xs_try, xs)
    dv = -jnp.sum(fs * jnp.einsum("nij,nj->ni", Vxx, dx))
    return Trial(xs_try, u_try, cost, dv)
