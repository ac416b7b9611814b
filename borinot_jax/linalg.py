"""Small dense SPD solves that vectorize well under vmap on CPU.

For the n <= 12 systems of a floating-base robot (mass matrix 8x8, box-QP Hessians 8x8)
a Cholesky factorisation written out as straight-line scalar code fuses into a few XLA
loops under ``vmap``, where a LAPACK call per batch element would not. Larger systems use,
when tracing for the CPU, a column loop of elementwise ops (a LAPACK call is a custom call,
which keeps an enclosing solver loop from compiling into one kernel: ``_cpu.py``), and
``jnp.linalg`` elsewhere.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl

from ._cpu import tracing_for_cpu

UNROLL_MAX = 12


def cholesky(A):
    """Lower Cholesky factor L (A = L L^T) of an SPD matrix A (..., n, n)."""
    n = A.shape[-1]
    if n > UNROLL_MAX:
        return _cholesky_loop(A) if tracing_for_cpu() else jnp.linalg.cholesky(A)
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
        X = _cho_solve_loop(L, B) if tracing_for_cpu() else jsl.cho_solve((L, True), B)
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


def _cholesky_loop(A):
    """Lower Cholesky factor of A (..., n, n), one column per iteration of a ``fori_loop``:
    L[:, j] = (A[:, j] - L[:, :j] L[j, :j]) / L[j, j] below the diagonal. Rows and columns are
    picked by one-hot masks (no gather or scatter), so the loop stays elementwise."""
    n = A.shape[-1]
    idx = jnp.arange(n)

    def column(j, L):
        e = (idx == j).astype(A.dtype)
        row = jnp.sum(L * e[:, None], axis=-2)  # L[j, :], zero from column j on
        a = jnp.sum(A * e, axis=-1)  # A[:, j]
        d = jnp.sqrt(jnp.sum(a * e, axis=-1) - jnp.sum(row * row, axis=-1))
        col = (a - jnp.sum(L * row[..., None, :], axis=-1)) / d[..., None]
        col = jnp.where(idx > j, col, 0.0) + e * d[..., None]
        return L + col[..., :, None] * e

    return jax.lax.fori_loop(0, n, column, jnp.zeros_like(A))


def _cho_solve_loop(L, B):
    """Solve (L L^T) X = B, B (..., n, k), by loops of forward and back substitution."""
    n = L.shape[-1]
    idx = jnp.arange(n)
    diag = jnp.diagonal(L, axis1=-2, axis2=-1)

    def forward(i, Y):  # y_i = (b_i - L[i, :i] y_:i) / L[i, i]; rows >= i of Y still zero
        e = (idx == i).astype(L.dtype)
        row = jnp.sum(L * e[:, None], axis=-2)
        b = jnp.sum(B * e[:, None], axis=-2)
        y = (b - jnp.sum(row[..., :, None] * Y, axis=-2)) / jnp.sum(diag * e, axis=-1)[..., None]
        return Y + e[:, None] * y[..., None, :]

    Y = jax.lax.fori_loop(0, n, forward, jnp.zeros_like(B))

    def backward(t, X):  # x_i = (y_i - L[i+1:, i] . x_i+1:) / L[i, i]; rows <= i of X still zero
        e = (idx == n - 1 - t).astype(L.dtype)
        col = jnp.sum(L * e, axis=-1)  # L[:, i], zero above the diagonal
        y = jnp.sum(Y * e[:, None], axis=-2)
        x = (y - jnp.sum(col[..., :, None] * X, axis=-2)) / jnp.sum(diag * e, axis=-1)[..., None]
        return X + e[:, None] * x[..., None, :]

    return jax.lax.fori_loop(0, n, backward, jnp.zeros_like(B))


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
