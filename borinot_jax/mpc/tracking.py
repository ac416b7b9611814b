"""The tracking controller that runs between MPC updates (400 Hz on Borinot).

Given the latest MPC plan (xs, us, K from time t_plan, node dt), at time t:

- ``riccati``: u = clip(u_ff + K_i (x (-) x_plan(t)), u_lb, u_ub), the solver's feedback gains;
- ``pd``: u = clip(u_ff + [0; Kp (q_plan - q) + Kd (dq_plan - dq)], ...), joint impedance on
  the limb (the ODRI drivers' tau = tau_ref + Kp (q_ref - q) + Kd (v_ref - v)), rotor
  thrusts feed-forward only.

u_ff is the plan's control of the node containing t (zero-order hold) and x_plan(t) the plan
interpolated on the manifold (:func:`~borinot_jax.mpc.reference.interpolate`; held at the
plan's last node past its end). Shapes: xs (N+1, nx), us (N, nu), K (N, nu, ndx), x (nx,);
t, t_plan, dt in seconds; kp [N m/rad], kd [N m s/rad] (prismatic joints: N/m, N s/m).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..dynamics import state as st
from .reference import interpolate, locate

MODES = ("riccati", "pd")


def tracking_control(xs, us, K, t_plan, dt, x, t, u_lb, u_ub, mode: str = "riccati", kp=2.0, kd=0.1):
    """Control (nu,) at time t from the plan; see the module docstring."""
    i, a, _ = locate(us.shape[0], t_plan, dt, t)
    x_plan = interpolate(xs, i, a)
    u = us[i]
    if mode == "riccati":
        u = u + K[i] @ st.difference(x_plan, x)
    elif mode == "pd":
        nj = st.nj_of(x)
        nq = 7 + nj
        dq_err = x_plan[7:nq] - x[7:nq]
        dv_err = x_plan[nq + 6 :] - x[nq + 6 :]
        u = u.at[u.shape[0] - nj :].add(kp * dq_err + kd * dv_err)
    else:
        raise ValueError(f"unknown tracking mode {mode!r}; expected one of {MODES}")
    return jnp.clip(u, u_lb, u_ub)
