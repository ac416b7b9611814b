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

import enum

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


class RolloutKernel(enum.StrEnum):
    """How the forward pass's rollout is compiled (a static solver setting).

    ``scan``: a ``lax.scan`` over the nodes (every device; on a GPU each node costs ≈ 34
    small kernel launches). The two others write the node's step out as scalar code
    (:mod:`borinot_jax._scalar_program`) over *lanes*, one lane per (problem, step length):
    ``fused`` runs it as one Pallas/Triton kernel for all nodes, one GPU thread per lane (on
    a CPU in Pallas's interpreter: correct, slow); ``lanes`` runs it as XLA ops on lane
    vectors in a ``lax.scan`` (every op elementwise on one shape, for XLA to fuse). Both need
    a dynamics step without loops or linear-algebra primitives and are not differentiable;
    measured (benchmarks/RESULTS.md): ``fused`` compiles for more than 4.6 minutes for the
    Borinot step on an H200 (not usable yet), ``lanes`` not yet on a GPU.
    """

    SCAN = "scan"
    FUSED = "fused"
    LANES = "lanes"


def forward_pass(problem: Problem, xs, us, k, K, fs, Vxx, alpha, clamp: bool, close_gaps: bool,
                 unroll: int = 1, kernel: RolloutKernel = RolloutKernel.SCAN) -> Trial:
    """The trial at step length alpha (``unroll``: nodes per iteration of the compiled loop of
    the ``scan`` and ``lanes`` kernels)."""
    dyn = problem.dynamics

    def shift(x, f, close):  # close = alpha - 1
        return dyn.integrate(x, close * f) if close_gaps else x

    def node(x_next, x_bar, u_bar, kk, KK, f, lb, ub, dt, mode, alpha, close, params):
        x_try = shift(x_next, f, close)
        u_try = u_bar + alpha * kk + KK @ dyn.difference(x_bar, x_try)
        if clamp:
            u_try = jnp.clip(u_try, lb, ub)
        return dyn.step(params, x_try, u_try, dt, mode), x_try, u_try

    alpha = jnp.asarray(alpha, xs.dtype)
    close = alpha - 1.0
    inputs = (xs[:-1], us, k, K, fs[:-1], problem.u_lb, problem.u_ub, problem.dt)
    if kernel in (RolloutKernel.FUSED, RolloutKernel.LANES):
        from ._rollout_fused import batched_rollout

        mode_leaves, mode_tree = jax.tree_util.tree_flatten(problem.modes)
        param_leaves, param_tree = jax.tree_util.tree_flatten(problem.params)
        n_node, n_mode = len(inputs), len(mode_leaves)

        def flat_node(x, *leaves):
            node_in, mode_in = leaves[:n_node], leaves[n_node:n_node + n_mode]
            alpha_in, param_in = leaves[n_node + n_mode], leaves[n_node + n_mode + 1:]
            return node(x, *node_in, jax.tree_util.tree_unflatten(mode_tree, mode_in), alpha_in, alpha_in - 1.0,
                        jax.tree_util.tree_unflatten(param_tree, param_in))

        backend = "triton" if kernel == RolloutKernel.FUSED else "xla"
        x_try, u_try, x_last = batched_rollout(flat_node, backend=backend, unroll=unroll)(
            problem.x0, inputs + tuple(mode_leaves), (alpha,) + tuple(param_leaves))
    else:
        def body(x_next, inp):
            x_next, x_try, u_try = node(x_next, *inp, alpha, close, problem.params)
            return x_next, (x_try, u_try)

        x_last, (x_try, u_try) = jax.lax.scan(body, problem.x0, inputs + (problem.modes,), unroll=unroll)
    xs_try = jnp.concatenate([x_try, shift(x_last, fs[-1], close)[None]], axis=0)
    cost = total_cost(problem, xs_try, u_try)
    dx = jax.vmap(dyn.difference)(xs_try, xs)
    dv = -jnp.sum(fs * jnp.einsum("nij,nj->ni", Vxx, dx))
    return Trial(xs_try, u_try, cost, dv)
