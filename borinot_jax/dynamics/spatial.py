"""Small-matrix and Lie-group algebra (SO(3), SE(3)) in JAX.

Conventions (Pinocchio's):
- quaternions are ``(x, y, z, w)``;
- a placement ``(R, p)`` maps child coordinates to parent coordinates, ``x_p = R x_c + p``;
- a twist / motion vector is ``(linear, angular)``, a wrench ``(force, moment)``;
- ``exp6``/``log6`` and their Jacobians are *right* (body) ones:
  ``exp6(nu + d) ~= exp6(nu) * exp6(jexp6(nu) @ d)``.

Functions accept leading batch dimensions where it is natural (``cross``, ``mv``...); the
Lie-group functions are written for one element and are meant to be ``vmap``-ed. The 3x3
products are written for speed under ``vmap`` on XLA:CPU (see the note above ``mv``).

Near-singular formulas (``theta -> 0``) use Taylor series selected with the "double where"
pattern, so forward- and reverse-mode derivatives stay finite at exactly zero.
"""

from __future__ import annotations

import jax.numpy as jnp

# ---------------------------------------------------------------------------------------
# 3-vectors and 3x3 matrices
# ---------------------------------------------------------------------------------------


def cross(a, b):
    """Cross product ``a x b`` over the last axis (shape (..., 3))."""
    return jnp.cross(a, b)


def skew(w):
    """The 3x3 matrix ``[w]x`` with ``[w]x @ v == cross(w, v)``."""
    z = jnp.zeros_like(w[..., 0])
    w0, w1, w2 = w[..., 0], w[..., 1], w[..., 2]
    return jnp.stack(
        [
            jnp.stack([z, -w2, w1], -1),
            jnp.stack([w2, z, -w0], -1),
            jnp.stack([-w1, w0, z], -1),
        ],
        -2,
    )


# Small products are written as sums of column (or row) scalings: under vmap on XLA:CPU this
# is 3-11x faster than dot_general or broadcast-and-reduce for 3x3 operands (measured: 560
# mat-vecs 1.2 us vs 3.2 us with `@` and 13 us with multiply-reduce).


def mv(A, v):
    """``A @ v`` for A (..., m, n), v (..., n)."""
    out = A[..., :, 0] * v[..., 0:1]
    for k in range(1, A.shape[-1]):
        out = out + A[..., :, k] * v[..., k : k + 1]
    return out


def mtv(A, v):
    """``A.T @ v`` for A (..., n, m), v (..., n)."""
    out = A[..., 0, :] * v[..., 0:1]
    for k in range(1, A.shape[-2]):
        out = out + A[..., k, :] * v[..., k : k + 1]
    return out


def mm(A, B):
    """``A @ B`` for A (..., m, k), B (..., k, n)."""
    out = A[..., :, 0, None] * B[..., None, 0, :]
    for k in range(1, A.shape[-1]):
        out = out + A[..., :, k, None] * B[..., None, k, :]
    return out


def mtm(A, B):
    """``A.T @ B`` for A (..., k, m), B (..., k, n)."""
    out = A[..., 0, :, None] * B[..., None, 0, :]
    for k in range(1, A.shape[-2]):
        out = out + A[..., k, :, None] * B[..., None, k, :]
    return out


def sq_norm(v):
    return jnp.sum(v * v, axis=-1)


def _safe_theta(w, threshold):
    """(theta^2, safe theta^2, safe theta, is_small) with theta = |w|.

    The safe values are 1 where theta is below ``threshold`` (the Taylor branch is used
    there), so the closed forms neither divide by zero nor give NaN gradients at w = 0.
    """
    t2 = sq_norm(w)
    small = t2 < threshold * threshold
    t2_safe = jnp.where(small, 1.0, t2)
    return t2, t2_safe, jnp.sqrt(t2_safe), small


def _taylor_threshold(dtype) -> float:
    # Below this angle the closed forms lose accuracy to cancellation; the series used
    # (3 terms) are accurate to ~1e-16 (float64) / ~1e-8 (float32) there.
    return 1e-2 if jnp.dtype(dtype) == jnp.float64 else 1e-1


def _series(t2, *coeffs):
    """Horner evaluation of c0 + c1 t2 + c2 t2^2 + ..."""
    out = coeffs[-1]
    for c in reversed(coeffs[:-1]):
        out = c + t2 * out
    return out


# ---------------------------------------------------------------------------------------
# Quaternions (x, y, z, w)
# ---------------------------------------------------------------------------------------


def quat_to_rot(q):
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)], -1),
            jnp.stack([2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)], -1),
            jnp.stack([2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)], -1),
        ],
        -2,
    )


def quat_mul(a, b):
    """Hamilton product ``a * b`` of quaternions (x, y, z, w)."""
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    v = aw * bv + bw * av + cross(av, bv)
    w = aw * bw - jnp.sum(av * bv, axis=-1, keepdims=True)
    return jnp.concatenate([v, w], axis=-1)


def quat_conj(q):
    return jnp.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_normalize(q):
    return q / jnp.sqrt(jnp.sum(q * q, axis=-1, keepdims=True))


def quat_exp(w):
    """Unit quaternion of the rotation vector ``w`` (= exp3(w) as a quaternion)."""
    t2, t2s, ts, small = _safe_theta(w, _taylor_threshold(w.dtype))
    half_sinc = jnp.where(small, _series(t2, 0.5, -1.0 / 48.0, 1.0 / 3840.0), jnp.sin(0.5 * ts) / ts)
    cos_half = jnp.where(small, _series(t2, 1.0, -1.0 / 8.0, 1.0 / 384.0), jnp.cos(0.5 * ts))
    return jnp.concatenate([half_sinc[..., None] * w, cos_half[..., None]], axis=-1)


def quat_log(q):
    """Rotation vector of a unit quaternion, with angle in [0, pi] (= log3)."""
    sign = jnp.where(q[..., 3:] < 0, -1.0, 1.0).astype(q.dtype)
    qv, c = sign * q[..., :3], sign[..., 0] * q[..., 3]
    s2 = sq_norm(qv)
    threshold = _taylor_threshold(q.dtype)
    small = s2 < threshold * threshold
    s_safe = jnp.sqrt(jnp.where(small, 1.0, s2))
    c_safe = jnp.where(small, c, 1.0)
    # theta / sin(theta/2) = 2 atan2(s, c) / s; series in t = s / c for small s.
    t2 = s2 / (c_safe * c_safe)
    factor = jnp.where(
        small,
        2.0 / c_safe * _series(t2, 1.0, -1.0 / 3.0, 1.0 / 5.0),
        2.0 * jnp.arctan2(s_safe, c) / s_safe,
    )
    return factor[..., None] * qv


def rot_to_quat(R):
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method)."""
    r00, r11, r22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = r00 + r11 + r22
    # The four candidates 4*w^2, 4*x^2, 4*y^2, 4*z^2 (each >= 0 up to rounding).
    cands = jnp.stack([1 + tr, 1 + r00 - r11 - r22, 1 - r00 + r11 - r22, 1 - r00 - r11 + r22], -1)
    k = jnp.argmax(cands, axis=-1)
    # Select the largest candidate by index, not with jnp.max: max's JVP divides by the number
    # of entries equal to the max, and XLA may recompute `cands` in two differently
    # vectorized loops that disagree in the last bit, giving 0/0 = NaN in wide batches.
    largest = jnp.take_along_axis(cands, k[..., None], axis=-1)[..., 0]
    d = jnp.sqrt(jnp.maximum(largest, 1e-30))  # = 2 * |largest component|
    r01, r02, r10, r12, r20, r21 = R[..., 0, 1], R[..., 0, 2], R[..., 1, 0], R[..., 1, 2], R[..., 2, 0], R[..., 2, 1]
    qw = jnp.stack([r21 - r12, r02 - r20, r10 - r01, d * d], -1) / (2 * d)[..., None]
    qx = jnp.stack([d * d, r01 + r10, r02 + r20, r21 - r12], -1) / (2 * d)[..., None]
    qy = jnp.stack([r01 + r10, d * d, r12 + r21, r02 - r20], -1) / (2 * d)[..., None]
    qz = jnp.stack([r02 + r20, r12 + r21, d * d, r10 - r01], -1) / (2 * d)[..., None]
    q = jnp.select(
        [k[..., None] == 0, k[..., None] == 1, k[..., None] == 2], [qw, qx, qy], qz
    )
    q = jnp.where(q[..., 3:] < 0, -q, q)
    return quat_normalize(q)


# ---------------------------------------------------------------------------------------
# SO(3)
# ---------------------------------------------------------------------------------------


def _so3_coeffs(w):
    """a = sin t / t, b = (1 - cos t)/t^2, c = (t - sin t)/t^3 (Taylor-safe)."""
    t2, t2s, ts, small = _safe_theta(w, _taylor_threshold(w.dtype))
    st, ct = jnp.sin(ts), jnp.cos(ts)
    a = jnp.where(small, _series(t2, 1.0, -1.0 / 6.0, 1.0 / 120.0), st / ts)
    b = jnp.where(small, _series(t2, 0.5, -1.0 / 24.0, 1.0 / 720.0), (1 - ct) / t2s)
    c = jnp.where(small, _series(t2, 1.0 / 6.0, -1.0 / 120.0, 1.0 / 5040.0), (ts - st) / (t2s * ts))
    return a, b, c


def _so3_inv_coeff(w):
    """d = (1 - (t/2) cot(t/2)) / t^2, the [w]x^2 coefficient of the inverse Jacobians."""
    t2, t2s, ts, small = _safe_theta(w, _taylor_threshold(w.dtype))
    h = 0.5 * ts
    d_closed = (1 - h * jnp.cos(h) / jnp.sin(h)) / t2s
    return jnp.where(small, _series(t2, 1.0 / 12.0, 1.0 / 720.0, 1.0 / 30240.0), d_closed)


def exp3(w):
    """Rotation matrix exp([w]x) (Rodrigues)."""
    a, b, _ = _so3_coeffs(w)
    W = skew(w)
    eye = jnp.eye(3, dtype=w.dtype)
    return eye + a[..., None, None] * W + b[..., None, None] * mm(W, W)


def log3(R):
    """Rotation vector of R, angle in [0, pi]."""
    return quat_log(rot_to_quat(R))


def jexp3(w):
    """Right Jacobian of exp3: exp3(w + d) ~= exp3(w) exp3(jexp3(w) d)."""
    _, b, c = _so3_coeffs(w)
    W = skew(w)
    eye = jnp.eye(3, dtype=w.dtype)
    return eye - b[..., None, None] * W + c[..., None, None] * mm(W, W)


def jlog3_of(w):
    """Inverse of ``jexp3(w)``: the right Jacobian of log3 at R = exp3(w)."""
    d = _so3_inv_coeff(w)
    W = skew(w)
    eye = jnp.eye(3, dtype=w.dtype)
    return eye + 0.5 * W + d[..., None, None] * mm(W, W)


def left_jacobian3(w):
    """V(w) = jexp3(-w), the translation map of exp6."""
    _, b, c = _so3_coeffs(w)
    W = skew(w)
    eye = jnp.eye(3, dtype=w.dtype)
    return eye + b[..., None, None] * W + c[..., None, None] * mm(W, W)


def left_jacobian3_inv(w):
    """V(w)^-1."""
    d = _so3_inv_coeff(w)
    W = skew(w)
    eye = jnp.eye(3, dtype=w.dtype)
    return eye - 0.5 * W + d[..., None, None] * mm(W, W)


# ---------------------------------------------------------------------------------------
# SE(3): placements (R, p), twists nu = (v, w)
# ---------------------------------------------------------------------------------------


def se3_compose(R1, p1, R2, p2):
    """(R1, p1) * (R2, p2)."""
    return mm(R1, R2), p1 + mv(R1, p2)


def se3_inverse(R, p):
    """(R, p)^-1 = (R^T, -R^T p)."""
    Rt = jnp.swapaxes(R, -1, -2)
    return Rt, -mv(Rt, p)


def se3_inv_compose(R1, p1, R2, p2):
    """(R1, p1)^-1 * (R2, p2)."""
    return mtm(R1, R2), mtv(R1, p2 - p1)


def exp6(nu):
    """Placement (R, p) = exp of the twist nu = (v, w)."""
    v, w = nu[..., :3], nu[..., 3:]
    return exp3(w), mv(left_jacobian3(w), v)


def log6(R, p):
    """Twist (v, w) with exp6(nu) == (R, p)."""
    w = log3(R)
    return jnp.concatenate([mv(left_jacobian3_inv(w), p), w], axis=-1)


def log6_quat(quat, p):
    """log6 of a placement given by a quaternion (x, y, z, w) and a translation."""
    w = quat_log(quat)
    return jnp.concatenate([mv(left_jacobian3_inv(w), p), w], axis=-1)


def _se3_q_block(v, w):
    """Top-right block of the right Jacobian of exp6 (Barfoot's Q(-v, -w))."""
    # These coefficients cancel to order t^5 in closed form: use 4-term series up to a
    # larger angle than the SO(3) ones (error < 1e-15 in float64 on both sides).
    threshold = 1e-1 if jnp.dtype(w.dtype) == jnp.float64 else 3e-1
    t2, t2s, ts, small = _safe_theta(w, threshold)
    st, ct = jnp.sin(ts), jnp.cos(ts)
    t4 = t2s * t2s
    a1 = jnp.where(
        small, _series(t2, 1.0 / 6.0, -1.0 / 120.0, 1.0 / 5040.0, -1.0 / 362880.0), (ts - st) / (t2s * ts)
    )
    a2 = jnp.where(
        small, _series(t2, 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0, -1.0 / 3628800.0), (t2s + 2 * ct - 2) / (2 * t4)
    )
    a3 = jnp.where(
        small,
        _series(t2, 1.0 / 120.0, -1.0 / 2520.0, 1.0 / 120960.0, -1.0 / 9979200.0),
        (2 * ts - 3 * st + ts * ct) / (2 * t4 * ts),
    )
    V, W = skew(v), skew(w)
    WV, VW = mm(W, V), mm(V, W)
    WVW = mm(WV, W)
    WWV, VWW = mm(W, WV), mm(VW, W)
    WVWW, WWVW = mm(WVW, W), mm(W, WVW)
    e = lambda c: c[..., None, None]  # noqa: E731
    return -0.5 * V + e(a1) * (WV + VW - WVW) + e(a2) * (-WWV - VWW + 3 * WVW) + e(a3) * (WVWW + WWVW)


def jexp6(nu):
    """Right Jacobian (6x6) of exp6 at nu = (v, w): exp6(nu + d) ~= exp6(nu) exp6(J d)."""
    v, w = nu[..., :3], nu[..., 3:]
    Jr = jexp3(w)
    Q = _se3_q_block(v, w)
    Z = jnp.zeros_like(Jr)
    return jnp.concatenate([jnp.concatenate([Jr, Q], -1), jnp.concatenate([Z, Jr], -1)], -2)


def jlog6_of(nu):
    """Inverse of jexp6(nu): the right Jacobian of log6 at exp6(nu)."""
    v, w = nu[..., :3], nu[..., 3:]
    Ji = jlog3_of(w)
    Q = _se3_q_block(v, w)
    Z = jnp.zeros_like(Ji)
    top_right = -mm(mm(Ji, Q), Ji)
    return jnp.concatenate([jnp.concatenate([Ji, top_right], -1), jnp.concatenate([Z, Ji], -1)], -2)


def adjoint(R, p):
    """6x6 action matrix of (R, p) on twists (v, w): [[R, [p]x R], [0, R]]."""
    Z = jnp.zeros_like(R)
    return jnp.concatenate([jnp.concatenate([R, mm(skew(p), R)], -1), jnp.concatenate([Z, R], -1)], -2)


def adjoint_inv(R, p):
    """6x6 action matrix of (R, p)^-1 on twists: [[R^T, -R^T [p]x], [0, R^T]]."""
    Rt = jnp.swapaxes(R, -1, -2)
    Z = jnp.zeros_like(R)
    return jnp.concatenate([jnp.concatenate([Rt, -mm(Rt, skew(p))], -1), jnp.concatenate([Z, Rt], -1)], -2)


# ---------------------------------------------------------------------------------------
# Spatial motion/force algebra on (linear, angular) pairs
# ---------------------------------------------------------------------------------------


def motion_to_parent(R, p, v, w):
    """Express a twist given in a child frame in its parent frame: X(R, p) . (v, w)."""
    w_p = mv(R, w)
    return mv(R, v) + cross(p, w_p), w_p


def motion_to_child(R, p, v, w):
    """X(R, p)^-1 . (v, w): a parent-frame twist in child coordinates."""
    return mtv(R, v - cross(p, w)), mtv(R, w)


def force_to_parent(R, p, f, n):
    """Express a wrench (f, n) given in a child frame in its parent frame."""
    f_p = mv(R, f)
    return f_p, mv(R, n) + cross(p, f_p)


def motion_cross_motion(v, w, mv_, mw):
    """(v, w) x (mv, mw): spatial cross product of twists."""
    return cross(w, mv_) + cross(v, mw), cross(w, mw)


def motion_cross_force(v, w, f, n):
    """(v, w) x* (f, n): dual cross product (twist acting on a wrench)."""
    return cross(w, f), cross(w, n) + cross(v, f)
