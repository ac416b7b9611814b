"""Hover controls within the actuator bounds (numpy and SciPy, eager: mission validation and compile).

The hover controls at a state x = (q, v) cancel its nonlinear effects b(q, v) (gravity,
Coriolis): B u = b, with B (nv, nu) the actuation matrix (:mod:`.actuation`). In general no u
does so exactly (a tilted base needs a sideways force that coplanar rotors cannot give): the
reference is the least-squares, minimum-norm u* = pinv(B) b
(:func:`~borinot_jax.dynamics.hover_controls`), whose generalized force B u* is b projected
on range(B).

Every u = u* + N z, with N an orthonormal basis of B's null space, gives the same force
(a hexacopter's 6 thrusts map to 4 wrench components: N has 2 columns). When u* leaves the
actuator bounds (a limb far out of the base's centre, a spinning start: one rotor asked for
a negative thrust) another of them may not:

    minimise |z|^2   subject to   lo <= u* + N z <= hi

u* is orthogonal to null(B), so |u|^2 = |u*|^2 + |z|^2: this is the minimum-norm allocation
*within the bounds* of the same force, equal to u* whenever u* is inside them. A linear
program (SciPy's HiGHS) first finds the most interior z (or proves that none exists), SLSQP
then takes it to the minimum norm. ``None`` when no allocation within the bounds gives the
hover force: the robot cannot hover there.
"""

from __future__ import annotations

import numpy as np

#: A control within this relative distance of a bound counts as inside it (as the validator's check).
BOUND_TOL = 1e-9


def outside_bounds(u: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(nu,) bool: which controls leave [lo, hi] by more than :data:`BOUND_TOL` (relative)."""
    tol = BOUND_TOL * np.maximum(1.0, np.maximum(np.abs(np.where(np.isfinite(lo), lo, 0.0)),
                                                 np.abs(np.where(np.isfinite(hi), hi, 0.0))))
    return (u > hi + tol) | (u < lo - tol)


def bounded_hover_allocation(B: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
    """The minimum-norm u within [lo, hi] with B u = B pinv(B) b, or None if there is none.

    Args:
      B: (nv, nu) actuation matrix. b: (nv,) nonlinear effects at the state.
      lo, hi: (nu,) control bounds (may be infinite).

    Returns:
      (nu,) controls (float64): ``pinv(B) b`` itself when inside the bounds; else the solution
      of the QP in the module docstring, clipped to the bounds (it leaves them by at most
      :data:`BOUND_TOL`; its force equals B u* to ~1e-9 relative), or None when the QP is
      infeasible. Should SLSQP fail, the LP's most interior point is returned instead
      (within the bounds, the same force, not the minimum norm).
    """
    B = np.asarray(B, float)
    return minimum_norm_within_bounds(B, np.linalg.pinv(B) @ np.asarray(b, float), lo, hi)


def minimum_norm_within_bounds(B: np.ndarray, u_star: np.ndarray, lo, hi) -> np.ndarray | None:
    """:func:`bounded_hover_allocation` from u* = pinv(B) b (B (nv, nu), u* (nu,)) instead of b."""
    from scipy.optimize import linprog, minimize

    B, u_star = np.asarray(B, float), np.asarray(u_star, float)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if not np.any(outside_bounds(u_star, lo, hi)):
        return u_star
    _, s, vt = np.linalg.svd(B)
    rank = int(np.sum(s > s[0] * max(B.shape) * np.finfo(float).eps)) if s.size else 0
    N = vt[rank:].T  # (nu, k): orthonormal basis of null(B)
    k = N.shape[1]
    if k == 0:
        return None
    # rows G z <= h of the bounds: N z <= hi - u*, -N z <= u* - lo (finite ones only)
    up, dn = np.isfinite(hi), np.isfinite(lo)
    G = np.concatenate([N[up], -N[dn]])
    h = np.concatenate([(hi - u_star)[up], (u_star - lo)[dn]])
    scale = np.maximum(1.0, np.abs(np.concatenate([hi[up], lo[dn]])))
    # the most interior point: max t s.t. G z + t scale <= h (t capped: a bounded LP)
    lp = linprog(np.r_[np.zeros(k), -1.0], A_ub=np.c_[G, scale], b_ub=h,
                 bounds=[(None, None)] * k + [(None, 1.0)], method="highs")
    if lp.status != 0 or -lp.fun < -BOUND_TOL:
        return None
    z0 = lp.x[:k]
    qp = minimize(lambda z: 0.5 * z @ z, z0, jac=lambda z: z, method="SLSQP",
                  constraints=[{"type": "ineq", "fun": lambda z: h - G @ z, "jac": lambda z: -G}],
                  options={"ftol": 1e-15, "maxiter": 200})
    z = qp.x if qp.success and np.all(G @ qp.x <= h + BOUND_TOL * scale) else z0
    u = u_star + N @ z
    return np.clip(u, lo, hi)


def hover_allocation(model, x=None, *, u_star=None) -> np.ndarray | None:
    """:func:`bounded_hover_allocation` for a :class:`~borinot_jax.dynamics.RobotModel`.

    Args:
      model: the robot. x: (nx,) the state; or ``u_star``: (nu,) its minimum-norm hover
        controls, already computed (:func:`~borinot_jax.dynamics.hover_controls`).

    Returns:
      (nu,) numpy controls in the model's dtype (u* itself when inside the bounds; the QP in
      float64), or None when no allocation within the bounds gives the hover force.
    """
    import jax.numpy as jnp

    from .actuation import actuation_matrix, hover_controls

    if u_star is None:
        u_star = hover_controls(model, jnp.asarray(x, model.dtype))
    u_star = np.asarray(u_star, float)
    # the bounds in numpy (model.u_lb / u_ub would run eager JAX ops: a compile each, first time)
    thrust, torque = np.asarray(model.thrust_bounds, float), np.asarray(model.torque_bounds, float)
    lo, hi = np.concatenate([thrust[:, 0], torque[:, 0]]), np.concatenate([thrust[:, 1], torque[:, 1]])
    if not np.any(outside_bounds(u_star, lo, hi)):
        return np.asarray(u_star, model.dtype)
    u = minimum_norm_within_bounds(np.asarray(actuation_matrix(model), float), u_star, lo, hi)
    return None if u is None else np.asarray(u, model.dtype)
