"""Small dense SPD solves that vectorize well under vmap on CPU.

For the n <= 12 systems of a floating-base robot (mass matrix 8x8, box-QP Hessians 8x8)
a Cholesky factorisation written out as straight-line scalar code fuses into a few XLA
loops under ``vmap``, where a LAPACK call per batch element would not. Larger systems use
``jnp.linalg.cholesky``.
"""

from __future__ import annotations

import jax.numpy as jnp
import jax.scipy.linalg as jsl

UNROLL_MAX = 12


def cholesky(A):
    """Lower Cholesky factor L (A = L L^T) of an SPD matrix A (..., n, n)."""
    n = A.shape[-1]
    if n > UNROLL_MAX:
        return jnp.linalg.cholesky(A)
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        s = A[..., j, j]
        for k in range(j):
            s = s - L[j][k] * L[j][k]
        d = jnp.sqrt(s)
        L[j][j] = d
        inv_d = 1.0 / d
        for i in range(j + 1, n):
            s = A[..., i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k]
            L[i][j] = s * inv_d
    zero = jnp.zeros_like(A[..., 0, 0])
    return jnp.stack([jnp.stack([L[i][j] if j <= i else zero for j in range(n)], -1) for i in range(n)], -2)


def cho_solve(L, B):
    """Solve (L L^T) X = B for X; B (..., n) or (..., n, k)."""
    n = L.shape[-1]
    vec = B.ndim == L.ndim - 1
    if vec:
        B = B[..., None]
    if n > UNROLL_MAX:
        X = jsl.cho_solve((L, True), B)
        return X[..., 0] if vec else X
    # forward substitution L Y = B
    Y = []
    for i in range(n):
        s = B[..., i, :]
        for k in range(i):
            s = s - L[..., i, k, None] * Y[k]
        Y.append(s / L[..., i, i, None])
    # back substitution L^T X = Y
    X = [None] * n
    for i in range(n - 1, -1, -1):
        s = Y[i]
        for k in range(i + 1, n):
            s = s - L[..., k, i, None] * X[k]
        X[i] = s / L[..., i, i, None]
    X = jnp.stack(X, axis=-2)
    return X[..., 0] if vec else X


def small_matmul(A, B):
    """A @ B for small matrices (..., m, k) x (..., k, n) as a sum of k outer products.

    XLA:CPU implements a matrix-matrix ``dot`` larger than about 6 x 6 x 6 by a call into
    Eigen, and a loop whose body holds such a call is not compiled into one kernel (its
    ``SmallWhileLoopHoisting`` pass, enabled by ``_cpu.py``'s
    ``xla_cpu_small_while_loop_byte_threshold``): every op of the body is then dispatched on
    its own, ≈ 0.5-1 µs each. A broadcast product reduced over k is rewritten into the same
    dot by XLA's simplifier; an explicit sum of outer products is not, and fuses into one loop.
    For the sweeps' products (at most 24 x 16 x 24).
    """
    k = A.shape[-1]
    out = A[..., :, 0, None] * B[..., None, 0, :]
    for j in range(1, k):
        out = out + A[..., :, j, None] * B[..., None, j, :]
    return out
