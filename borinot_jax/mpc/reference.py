"""A reference trajectory sampled at any time, on the state manifold (traced data).

``state_at(ref, t)`` interpolates between the offline nodes i and i+1 around t on the
manifold, x_i (+) a (x_{i+1} (-) x_i) with a = (t - t_i)/dt (not eagle-mpc's zero-order
hold, whose integer division made a = 0). Past the end it holds a hover at the last
position: yaw-only attitude, joints as at the end, zero velocities (eagle-mpc's Rail MPC
rule). Controls interpolate linearly and become ``u_hover`` past the end.

:func:`locate` and :func:`interpolate` are the one implementation of "where is t in a
node sequence, and the state there on the manifold", shared with the tracking controller.
Shapes: xs (M+1, nx), us (M, nu); times in seconds.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._struct import struct
from ..dynamics import state as st
from ..dynamics.contact import ContactMode


@struct
class Reference:
    """xs (M+1, nx), us (M, nu) at times t0 + k dt; u_hover (nu,). All traced.

    ``modes``: the offline plan's contact schedule, M stacked
    :class:`~borinot_jax.dynamics.contact.ContactMode` (one per node: which rows hold over its
    step, their references and gains), or None for a plan without contacts; ``forces``: (M,
    nc) the plan's contact forces at its nodes (their contacts' axes). A controller with
    contact dynamics samples both at its node times (:func:`modes_at`, :func:`forces_at`).
    ``u_lb``, ``u_ub``: (M, nu) the plan's per-node control bounds (a mission stage's
    ``thrust_bounds_n``), or None; a controller intersects them with the actuator's
    (:func:`bounds_at`).
    """

    xs: jax.Array
    us: jax.Array
    dt: jax.Array
    t0: jax.Array
    u_hover: jax.Array
    modes: ContactMode | None = None
    forces: jax.Array | None = None
    u_lb: jax.Array | None = None
    u_ub: jax.Array | None = None

    @property
    def duration(self):
        return self.dt * self.us.shape[0]


def quat_yaw(q, xp=jnp):
    """Yaw [rad] of a quaternion (x, y, z, w) (the Z of a ZYX decomposition)."""
    return xp.arctan2(2 * (q[3] * q[2] + q[0] * q[1]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))


def hover_hold(x, nj: int, xp=jnp):
    """x with roll and pitch removed (yaw kept) and zero velocities.

    ``xp``: the array namespace (``numpy`` where a traced-free, per-call-cheap version is
    wanted: the runtime's hold points, 400 times a second)."""
    yaw = quat_yaw(x[3:7], xp)
    qy = xp.stack([xp.zeros_like(yaw), xp.zeros_like(yaw), xp.sin(0.5 * yaw), xp.cos(0.5 * yaw)])
    return xp.concatenate([x[:3], qy, x[7 : 7 + nj], xp.zeros(6 + nj, x.dtype)])


def locate(M: int, t0, dt, t):
    """Where time t [s] falls in M intervals of dt from t0: (interval i in [0, M-1],
    fraction a in [0, 1] within it, whether t is at or past the end)."""
    s = (t - t0) / dt
    i = jnp.clip(jnp.floor(s).astype(jnp.int32), 0, M - 1)
    a = jnp.clip(s - i, 0.0, 1.0)
    return i, a, s >= M


def interpolate(xs, i, a):
    """x_i (+) a (x_{i+1} (-) x_i): the state a of the way from node i to i+1 (nx,)."""
    x0, x1 = xs[i], xs[i + 1]
    return st.integrate(x0, a * st.difference(x0, x1))


def _locate(ref: Reference, t):
    return locate(ref.us.shape[0], ref.t0, ref.dt, t)


def state_at(ref: Reference, t):
    """Reference state (nx,) at time t [s]."""
    i, a, past = _locate(ref, t)
    return jnp.where(past, hover_hold(ref.xs[-1], st.nj_of(ref.xs)), interpolate(ref.xs, i, a))


def control_at(ref: Reference, t):
    """Reference control (nu,) at time t [s] (the node's control held, linear blend)."""
    i, a, past = _locate(ref, t)
    M = ref.us.shape[0]
    u1 = ref.us[jnp.minimum(i + 1, M - 1)]
    u = (1 - a) * ref.us[i] + a * u1
    return jnp.where(past, ref.u_hover, u)


def resample(ref: Reference, times):
    """(states, controls) at an array of times (vmapped)."""
    return jax.vmap(lambda t: state_at(ref, t))(times), jax.vmap(lambda t: control_at(ref, t))(times)


def shift_plan(xs, us, t_plan, dt, t, ref: Reference, ref_samples=None):
    """Warm start for a plan starting at t from a previous plan (xs, us) that started at t_plan.

    The previous plan is re-sampled at t + k dt on the manifold; beyond its end the
    reference is used (``ref_samples``: the reference already resampled at those times).
    """
    N = us.shape[0]
    plan = Reference(xs, us, dt, t_plan, ref.u_hover)
    times = t + dt * jnp.arange(N + 1)
    xs_new, us_new = resample(plan, times)
    beyond = times > t_plan + dt * N
    xr, ur = resample(ref, times) if ref_samples is None else ref_samples
    xs_new = jnp.where(beyond[:, None], xr, xs_new)
    us_new = jnp.where(beyond[:-1, None], ur[:-1], us_new[:-1])
    return xs_new, us_new


def _plan_node(ref: Reference, times):
    """The offline node containing each time (the last one after the plan's end)."""
    s = (times - ref.t0) / ref.dt
    return jnp.clip(jnp.floor(s + 1e-6).astype(jnp.int32), 0, ref.us.shape[0] - 1)  # 1e-6: a node time on the grid is its node's


def bounds_at(ref: Reference, times, lb, ub):
    """(lb, ub) (len(times), nu): the actuator bounds lb, ub (nu,) intersected with the plan's
    bounds at the offline node containing each time (the last node's after its end); the
    actuator bounds alone for a reference without them."""
    n = jnp.shape(times)[0]
    if ref.u_lb is None:
        return jnp.broadcast_to(lb, (n, lb.shape[0])), jnp.broadcast_to(ub, (n, ub.shape[0]))
    i = _plan_node(ref, times)
    return jnp.maximum(lb, ref.u_lb[i]), jnp.minimum(ub, ref.u_ub[i])


def forces_at(ref: Reference, times):
    """(len(times), nc) the plan's contact forces at the offline node containing each time."""
    return ref.forces[_plan_node(ref, times)]


def modes_at(ref: Reference, times) -> ContactMode:
    """The contact modes (N,) of the N steps between N+1 node times [s], from the reference's
    schedule: step k holds the offline plan's contact state at t_k (the offline node
    containing t_k; the last one after the plan's end), and ends with an impact on every
    row held at t_{k+1} when a row starts there (a touch-down inside the step: the impact
    comes at its end, at most one node dt from the plan's). Traced: a new schedule or
    reference time does not recompile."""
    modes = ref.modes
    i = _plan_node(ref, times)
    state = jax.tree.map(lambda a: a[i], modes.state)
    held, held_next = state.active[:-1], state.active[1:]
    touch = jnp.any((held_next > 0) & (held == 0), axis=1, keepdims=True)
    return ContactMode(jax.tree.map(lambda a: a[:-1], state), jnp.where(touch, held_next, 0.0), modes.restitution[i[:-1]])
