"""The hover-hold controller: an infinite-horizon LQR about a hover, for when no plan exists.

The runtime falls back to it when the MPC stops delivering plans (a dead worker, a stale
plan), and flies take-off, the post-mission hover and landing with it. About a hover state
x_h (level attitude, zero velocities) with hover controls u_h, the discrete dynamics of the
MPC's integrator linearise on the tangent space to dx' = A dx + B du (:func:`step_jacobians`,
node duration dt). The gain solves the discrete algebraic Riccati equation

    P = Q + A' P A - A' P B (R + B' P B)^-1 B' P A,     K = -(R + B' P B)^-1 B' P A,

by fixed-point iteration, with Q, R the Rail-MPC's own weights by default, so the fallback
behaves like the MPC it replaces. The control is the tracking controller's Riccati form,
``u = clip(u_h + K (x (-) x_h))`` — the same function with a constant plan
(:func:`hold_plan`). The gain does not depend on the hover position or, to first order, on
its yaw, so one gain serves every hold point.

Shapes: x (nx,), K (nu, ndx) (the layout of :mod:`~borinot_jax.dynamics.state`); dt [s].
"""

from __future__ import annotations

import jax
import numpy as np

from ..dynamics.actuation import hover_controls
from ..dynamics.derivatives import step_jacobians
from .rail import RAIL_CONTROL_WEIGHT, rail_state_weights
from .reference import hover_hold

_step_jacobians = jax.jit(step_jacobians)  # one program, not hundreds of eager ops


def hover_lqr_gain(model, x_hover, dt: float = 0.02, state_weights=None, control_weight: float = RAIL_CONTROL_WEIGHT,
                   *, max_iter: int = 20000, tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Hover controls (nu,) and LQR feedback gain K (nu, ndx) about the hover at x_hover.

    Args:
      model: the robot model. x_hover: (nx,) a state; its roll, pitch and velocities are
        removed (:func:`~borinot_jax.mpc.reference.hover_hold`). dt: node duration [s] of the
        discretisation. state_weights: (ndx,) Q's diagonal (default the Rail-MPC's).
        control_weight: R = control_weight * I.

    Raises:
      ValueError: the Riccati iteration did not converge (the hover is not stabilisable
        with these weights, e.g. a robot that cannot hover).
    """
    x_h = hover_hold(np.asarray(x_hover, float), model.nj, np)
    u_h = np.asarray(hover_controls(model, x_h))
    _, A, B = (np.asarray(a, float) for a in _step_jacobians(model, x_h, u_h, dt))
    Q = np.diag(rail_state_weights(model.nj) if state_weights is None else np.asarray(state_weights, float))
    R = control_weight * np.eye(model.nu)
    P = Q.copy()
    for _ in range(max_iter):
        BtPA = B.T @ P @ A
        gain = np.linalg.solve(R + B.T @ P @ B, BtPA)
        P_new = Q + A.T @ P @ A - BtPA.T @ gain
        P_new = 0.5 * (P_new + P_new.T)
        if np.max(np.abs(P_new - P)) <= tol * max(1.0, np.max(np.abs(P_new))):
            P = P_new
            break
        P = P_new
    else:
        raise ValueError(f"the hover LQR's Riccati iteration did not converge in {max_iter} steps")
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    if not np.all(np.abs(np.linalg.eigvals(A + B @ K)) < 1.0):
        raise ValueError("the hover LQR gain does not stabilise the linearised hover")
    return u_h, K


def hold_plan(x_hold, u_hover, K, horizon: int, nj: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A constant plan (xs (N+1, nx), us (N, nu), K (N, nu, ndx)) that holds the hover at
    x_hold's position and yaw: fed to the tracking controller it gives the LQR hold control."""
    x_h = hover_hold(np.asarray(x_hold, float), nj, np)
    return (np.tile(x_h, (horizon + 1, 1)), np.tile(np.asarray(u_hover, float), (horizon, 1)),
            np.tile(np.asarray(K, float), (horizon, 1, 1)))


__all__ = ["hold_plan", "hover_lqr_gain"]

