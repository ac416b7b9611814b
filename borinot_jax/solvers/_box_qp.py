"""Box-constrained QP  min 1/2 x^T H x + q^T x  s.t. lb <= x <= ub, by projected Newton.

Bertsekas' projected-Newton method as in Crocoddyl's ``BoxQP`` (Tassa et al. 2014), with
fixed shapes: the free / clamped sets are boolean masks, and the Newton step on the free
subspace solves the masked system ``(H o ff^T + diag(1 - f)) y = g o f`` (identity on the
clamped rows), so nothing is gathered by index. A component is clamped when it sits on a
bound and the gradient pushes it outward. The step is the largest of alpha = 1, 1/2, ...,
2^-9 satisfying Armijo's condition (all tried at once).

Infinite bounds are allowed; with no finite bound the first step is the exact Newton step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._struct import struct
from .. import linalg

N_ALPHAS = 10
ARMIJO = 0.1


@struct
class BoxQPSolution:
    """x: the minimiser; free: (n,) bool mask of unclamped components; chol: Cholesky factor
    of the masked Hessian (identity rows/columns on clamped components)."""

    x: jax.Array
    free: jax.Array
    chol: jax.Array


def _masked_hessian(H, free):
    f = free.astype(H.dtype)
    return H * (f[:, None] * f[None, :]) + jnp.diag(1.0 - f)


def _clamped(x, g, lb, ub):
    return ((x <= lb) & (g > 0)) | ((x >= ub) & (g < 0))


def solve_box_qp(H, q, lb, ub, x_init, iterations: int = 10, th_grad: float = 1e-9, fixed: bool = False):
    """Minimise 1/2 x^T H x + q^T x on [lb, ub] (H symmetric positive definite, (n, n)).

    Args:
      iterations: maximum projected-Newton iterations (each costs one n x n Cholesky).
      th_grad: stop when the free-subspace gradient max-norm is below this.
      fixed: run exactly ``iterations`` iterations (reverse-mode differentiable, constant
        latency) instead of a while loop with early exit.

    Returns:
      :class:`BoxQPSolution`.
    """
    alphas = 0.5 ** jnp.arange(N_ALPHAS, dtype=H.dtype)

    def objective(x):
        return 0.5 * x @ (H @ x) + q @ x

    def newton_step(x):
        g = q + H @ x
        free = ~_clamped(x, g, lb, ub)
        L = linalg.cholesky(_masked_hessian(H, free))
        dx = -linalg.cho_solve(L, g * free)
        trial = jnp.clip(x[None, :] + alphas[:, None] * dx[None, :], lb, ub)
        f_trial = 0.5 * jnp.sum(linalg.small_matmul(trial, H) * trial, axis=-1) + trial @ q
        ok = objective(x) - f_trial > ARMIJO * ((x[None, :] - trial) @ g)
        first = jnp.argmax(ok)
        return jnp.where(jnp.any(ok), trial[first], x)

    def converged(x):
        g = q + H @ x
        free = ~_clamped(x, g, lb, ub)
        return jnp.max(jnp.abs(g) * free) <= th_grad

    x = jnp.clip(x_init, lb, ub)
    if fixed:
        x = jax.lax.fori_loop(0, iterations, lambda i, x: newton_step(x), x)
    else:
        def cond(carry):
            i, x = carry
            return (i < iterations) & ~converged(x)

        _, x = jax.lax.while_loop(cond, lambda c: (c[0] + 1, newton_step(c[1])), (0, x))
    g = q + H @ x
    free = ~_clamped(x, g, lb, ub)
    return BoxQPSolution(x, free, linalg.cholesky(_masked_hessian(H, free)))
