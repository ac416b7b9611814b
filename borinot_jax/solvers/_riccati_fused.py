"""The box-DDP backward pass as one GPU kernel (Pallas on Triton): every node in one launch.

Why: on a GPU the ``lax.scan`` form of :func:`~borinot_jax.solvers._riccati.backward_pass`
launches one small kernel per op group of each node, ≈ 40-65 a node at 3-7 µs each, plus a
host round trip per box-QP iteration (the early exit): 42 ms for the 255-node mission on an
H100, where the arithmetic is a few µs (benchmarks/RESULTS.md, "Where a GPU iteration's time
goes"). Here one Triton program per problem walks the nodes backwards with the value function
in registers; under ``vmap`` the batch becomes the launch grid (one program per problem).

What: the same recursion as the scan form with ``bound_feedback="keep"`` and the
``"shortcut"`` value Hessian (Crocoddyl's gains): the unconstrained gains from one Cholesky
factorisation, and where their step leaves the bounds the projected-Newton box-QP
(:mod:`._box_qp`: same clamping rule, 10 halving step lengths, Armijo 0.1, gradient stop
1e-9, at most ``qp_iterations``), warm-started there. Equal to the scan form to rounding
(sums are taken in another order): tests/test_riccati_fused.py.

Shapes: matrices are register tiles whose sides must be powers of two in Triton, so the
state tangent (ndx) and control (nu) dimensions are zero-padded up to the next power of two
(a padded control has ``Quu = 1``, gradient 0 and bounds (-1, 1): its gain is 0; a padded
state row of Fx, Fu is 0: it never couples). Products are broadcast-multiply-reduce
(exact float32/float64 FMA sums, no tensor-core rounding).

On a host without a GPU the kernel runs in Pallas's interpreter (correct, slow: for tests).
Not differentiable itself (a custom call): the solver refuses it with ``unrolled``; gradients
through a solve go through the implicit adjoint (its own sweep), which works with it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._box_qp import ARMIJO, N_ALPHAS

#: Triton warps per program (one problem) when the caller names none (measured: RESULTS.md)
DEFAULT_NUM_WARPS = 4
QP_TH_GRAD = 1e-9  # solve_box_qp's default gradient stop, as the scan form uses it
_ALPHA_ROWS = 1 << (N_ALPHAS - 1).bit_length()  # step lengths padded to a power of two


def _pow2(n: int) -> int:
    return 1 << max(n - 1, 0).bit_length()


# -- register-tile helpers (inside the kernel; every shape static) -----------------------------

def _iota(shape, axis):
    return jax.lax.broadcasted_iota(jnp.int32, shape, axis)


def _mm(A, B):  # (m, k) @ (k, n)
    return jnp.sum(A[:, :, None] * B[None, :, :], axis=1)


def _mtm(A, B):  # A^T @ B, A (k, m), B (k, n)
    return jnp.sum(A[:, :, None] * B[:, None, :], axis=0)


def _mv(A, x):  # A @ x
    return jnp.sum(A * x[None, :], axis=1)


def _mtv(A, x):  # A^T @ x
    return jnp.sum(A * x[:, None], axis=0)


def _entry(v, i):  # v[i] of a vector, i static or traced
    return jnp.sum(jnp.where(_iota(v.shape, 0) == i, v, 0.0))


def _row(A, i):
    return jnp.sum(jnp.where(_iota(A.shape, 0) == i, A, 0.0), axis=0)


def _col(A, j):
    return jnp.sum(jnp.where(_iota(A.shape, 1) == j, A, 0.0), axis=1)


def _cholesky(A):
    """Lower factor of an SPD tile, one column at a time (n static: unrolled)."""
    n = A.shape[0]
    cols = _iota(A.shape, 1)
    idx = _iota((n,), 0)
    L = jnp.zeros_like(A)
    for j in range(n):
        l_j = _row(L, j)  # L[j, :j], zero from column j on
        s = _col(A, j) - _mv(L, l_j)
        d = jnp.sqrt(_entry(s, j))
        col = jnp.where(idx > j, s / d, jnp.where(idx == j, d, 0.0))
        L = jnp.where(cols == j, col[:, None], L)
    return L


def _cho_solve(L, B):
    """(L L^T)^-1 B for a vector (n,) or a tile (n, m) B."""
    n = L.shape[0]
    vec = B.ndim == 1
    B2 = B[:, None] if vec else B
    rows = _iota(B2.shape, 0)
    Y = jnp.zeros_like(B2)
    for i in range(n):  # forward substitution: rows >= i of Y still zero
        l_i = _row(L, i)
        y = (_row(B2, i) - _mtv(Y, l_i)) / _entry(l_i, i)
        Y = jnp.where(rows == i, y[None, :], Y)
    X = jnp.zeros_like(B2)
    for i in range(n - 1, -1, -1):  # back substitution: rows <= i of X still zero
        c_i = _col(L, i)
        x = (_row(Y, i) - _mtv(X, c_i)) / _entry(c_i, i)
        X = jnp.where(rows == i, x[None, :], X)
    return X[:, 0] if vec else X


def _box_qp(H, q, lb, ub, x0, iterations: int):
    """Projected Newton on 1/2 x'Hx + q'x, lb <= x <= ub (as ``_box_qp.solve_box_qp``).

    Returns (x, free as 0/1 floats, Cholesky factor of the masked Hessian)."""
    eye = (_iota(H.shape, 0) == _iota(H.shape, 1)).astype(H.dtype)
    a_idx = _iota((_ALPHA_ROWS,), 0)
    alphas = jnp.where(a_idx < N_ALPHAS, jnp.exp2(-a_idx.astype(H.dtype)), 0.0)

    def free_of(x, g):
        clamped = ((x <= lb) & (g > 0)) | ((x >= ub) & (g < 0))
        return jnp.where(clamped, 0.0, 1.0).astype(x.dtype)

    def masked_chol(f):
        return _cholesky(H * (f[:, None] * f[None, :]) + eye * (1.0 - f)[None, :])

    def cond(carry):
        i, x = carry
        g = q + _mv(H, x)
        return (i < iterations) & (jnp.max(jnp.abs(g) * free_of(x, g)) > QP_TH_GRAD)

    def body(carry):
        i, x = carry
        g = q + _mv(H, x)
        f = free_of(x, g)
        dx = -_cho_solve(masked_chol(f), g * f)
        trial = jnp.clip(x[None, :] + alphas[:, None] * dx[None, :], lb[None, :], ub[None, :])
        f_trial = 0.5 * jnp.sum(_mm(trial, H) * trial, axis=1) + jnp.sum(trial * q[None, :], axis=1)
        f_x = 0.5 * jnp.sum(x * _mv(H, x)) + jnp.sum(q * x)
        decrease = jnp.sum((x[None, :] - trial) * g[None, :], axis=1)
        ok = (f_x - f_trial > ARMIJO * decrease) & (a_idx < N_ALPHAS)
        first = jnp.min(jnp.where(ok, a_idx, _ALPHA_ROWS))
        x = jnp.where(first < _ALPHA_ROWS, _row(trial, first), x)
        return i + 1, x

    _, x = jax.lax.while_loop(cond, body, (jnp.int32(0), jnp.clip(x0, lb, ub)))
    f = free_of(x, q + _mv(H, x))
    return x, f, masked_chol(f)


def _kernel(qp_iterations, Fx_ref, Fu_ref, lx_ref, lu_ref, lxx_ref, lxu_ref, luu_ref, f_ref, lb_ref, ub_ref,
            timed_ref, reg_ref, VxN_ref, VxxN_ref,
            k_ref, K_ref, Vx_ref, Vxx_ref, Qu_ref, free_ref, dg_ref, dq_ref):
    N, P, U = Fu_ref.shape
    reg = reg_ref[0]
    eye_x = (_iota((P, P), 0) == _iota((P, P), 1)).astype(VxxN_ref.dtype)
    eye_u = (_iota((U, U), 0) == _iota((U, U), 1)).astype(VxxN_ref.dtype)

    def node(t, carry):
        Vx, Vxx = carry
        n = N - 1 - t
        Fx, Fu, lb, ub = Fx_ref[n], Fu_ref[n], lb_ref[n], ub_ref[n]
        VFx, VFu = _mm(Vxx, Fx), _mm(Vxx, Fu)
        Qxx = lxx_ref[n] + _mtm(Fx, VFx)
        Qxu = lxu_ref[n] + _mtm(Fx, VFu)
        Quu = luu_ref[n] + _mtm(Fu, VFu) + reg * eye_u
        Quu = 0.5 * (Quu + Quu.T)
        Qx = lx_ref[n] + _mtv(Fx, Vx)
        Qu = lu_ref[n] + _mtv(Fu, Vx)
        Qux = Qxu.T
        L = _cholesky(Quu)
        k_free = -_cho_solve(L, Qu)
        inside = jnp.min(jnp.where((k_free > lb) & (k_free < ub), 1, 0)) > 0

        def unconstrained():
            return k_free, -_cho_solve(L, Qux), jnp.ones_like(k_free)

        def constrained():
            x, free, chol = _box_qp(Quu, Qu, lb, ub, k_free, qp_iterations)
            return x, -_cho_solve(chol, Qux * free[:, None]), free

        k, K, free = jax.lax.cond(inside, unconstrained, constrained)
        Qu_c = Qu * free
        Vxx_new = Qxx + _mm(Qxu, K)
        Vxx_new = 0.5 * (Vxx_new + Vxx_new.T) + (timed_ref[n] * reg) * eye_x
        Vx_new = Qx + _mtv(K, Qu_c) + _mv(Vxx_new, f_ref[n])
        k_ref[n], K_ref[n], Vx_ref[n], Vxx_ref[n], Qu_ref[n], free_ref[n] = k, K, Vx_new, Vxx_new, Qu_c, free
        dg_ref[n] = -jnp.sum(Qu_c * k)
        dq_ref[n] = -jnp.sum(k * _mv(Quu, k))
        return Vx_new, Vxx_new

    jax.lax.fori_loop(0, N, node, (VxN_ref[...], VxxN_ref[...]))


def fused_backward_pass(lin, fs, du_lb, du_ub, reg, qp_iterations: int, timed=None, *, interpret: bool | None = None,
                        num_warps: int | None = None):
    """:func:`~borinot_jax.solvers._riccati.backward_pass` (``keep``, ``shortcut``) as one kernel.

    Args: as ``backward_pass``. ``interpret``: run in Pallas's interpreter (default: when
    tracing for the CPU). ``num_warps``: Triton warps per program (problem;
    default :data:`DEFAULT_NUM_WARPS`).

    Returns:
      :class:`~borinot_jax.solvers._riccati.BackwardPass`.
    """
    from jax.experimental import pallas as pl

    from .._cpu import tracing_for_cpu
    from ._riccati import assemble_backward_pass, terminal_value

    if interpret is None:
        interpret = tracing_for_cpu()
    c = lin.costs
    N, ndx, nu = lin.Fu.shape
    dtype = lin.Fx.dtype
    P, U = _pow2(ndx), _pow2(nu)
    px, pu = P - ndx, U - nu

    def pad(a, *widths):  # zero-pad the trailing axes
        return jnp.pad(a, [(0, 0)] * (a.ndim - len(widths)) + [(0, w) for w in widths])

    luu = pad(c.luu, pu, pu)
    if pu:
        luu = luu + jnp.diag(jnp.concatenate([jnp.zeros(nu, dtype), jnp.ones(pu, dtype)]))
    lb = jnp.concatenate([du_lb, jnp.full((N, pu), -1.0, dtype)], axis=1) if pu else du_lb
    ub = jnp.concatenate([du_ub, jnp.full((N, pu), 1.0, dtype)], axis=1) if pu else du_ub
    if timed is None:
        timed = jnp.ones((N,), bool)
    VxN, VxxN = terminal_value(lin, fs, reg)
    inputs = (pad(lin.Fx, px, px), pad(lin.Fu, px, pu), pad(c.lx, px), pad(c.lu, pu), pad(c.lxx, px, px),
              pad(c.lxu, px, pu), luu, pad(fs[:-1], px), lb, ub, timed.astype(dtype),
              jnp.reshape(jnp.asarray(reg, dtype), (1,)), pad(VxN, px), pad(VxxN, px, px))
    S = jax.ShapeDtypeStruct
    out_shape = (S((N, U), dtype), S((N, U, P), dtype), S((N, P), dtype), S((N, P, P), dtype), S((N, U), dtype),
                 S((N, U), dtype), S((N,), dtype), S((N,), dtype))
    kw = {}
    if not interpret:
        from jax.experimental.pallas import triton as pl_triton

        kw["compiler_params"] = pl_triton.CompilerParams(num_warps=num_warps or DEFAULT_NUM_WARPS)
    k, K, Vx, Vxx, Qu, free, dg_k, dq_k = pl.pallas_call(
        lambda *refs: _kernel(qp_iterations, *refs), out_shape=out_shape, interpret=interpret,
        name="box_ddp_backward_pass", **kw)(*inputs)
    return assemble_backward_pass(k[:, :nu], K[:, :nu, :ndx], Vx[:, :ndx], Vxx[:, :ndx, :ndx], Qu[:, :nu],
                                  free[:, :nu] > 0.5, jnp.sum(dg_k), jnp.sum(dq_k), VxN, VxxN, fs)
