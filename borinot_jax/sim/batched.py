"""Many closed-loop simulations at once: MJX plants and the MPC in one jitted scan, vmapped.

Each batch element is a plant variant (mass/inertia scale, initial-state offset, a force
pulse on the base) tracked by the same controller. The whole mission runs inside one
``lax.scan`` over MPC ticks; each tick scans the 1 kHz plant steps and applies the 400 Hz
tracking controller at the plant steps where a 2.5 ms period starts. Use it on a GPU for
Monte-Carlo robustness studies; on CPU, C MuJoCo (:mod:`~borinot_jax.sim.closed_loop`) is
faster for a single run.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..mpc import MPC, mpc_step, state_at, tracking_control
from .mujoco_model import build_mujoco, from_mujoco, to_mujoco


def to_mujoco_jnp(x, nj: int):
    """:func:`~borinot_jax.sim.mujoco_model.to_mujoco` in jax.numpy (traceable)."""
    return to_mujoco(x, nj, xp=jnp)


def from_mujoco_jnp(qpos, qvel, nj: int):
    """:func:`~borinot_jax.sim.mujoco_model.from_mujoco` in jax.numpy (traceable)."""
    return from_mujoco(qpos, qvel, nj, xp=jnp)


@dataclasses.dataclass(frozen=True)
class BatchResult:
    """Per element b and MPC tick m: position error [m], solve status, fallbacks."""

    tick_t: np.ndarray
    position: np.ndarray  # (B, M, 3)
    position_ref: np.ndarray  # (M, 3)
    status: np.ndarray  # (B, M)
    fallback: np.ndarray  # (B, M)

    @property
    def position_rms(self) -> np.ndarray:
        e = np.linalg.norm(self.position - self.position_ref[None], axis=-1)
        return np.sqrt(np.mean(e**2, axis=1))


def make_batched_runner(ctrl: MPC, robot, duration_s: float, *, plant_dt: float = 1e-3, mpc_rate_hz: float = 100.0,
                        tracking_rate_hz: float = 400.0):
    """A jitted ``run(mass_scale (B,), dx0 (B, 3), force (B, 3), pulse (2,)) -> outputs``.

    ``robot`` is a :class:`RobotDescription` or an MJCF string from
    :func:`~borinot_jax.sim.mujoco_model.mjcf` (no Pinocchio needed then; its timestep is
    used). ``dx0`` offsets the initial base position [m]; ``force`` [N, world] acts on the
    base during ``pulse = (start_s, duration_s)``.
    """
    import mujoco
    from mujoco import mjx

    if isinstance(robot, str):
        mj = mujoco.MjModel.from_xml_string(robot)
        plant_dt = float(mj.opt.timestep)
    else:
        mj = build_mujoco(robot, timestep=plant_dt)
    model0 = mjx.put_model(mj)
    nj = mj.nv - 6
    steps = int(round(1.0 / (mpc_rate_hz * plant_dt)))
    ticks = int(round(duration_s * mpc_rate_hz))
    # plant steps of a tick at which a tracking period starts (t >= k * 2.5 ms)
    period = 1.0 / tracking_rate_hz
    starts = np.zeros(steps, bool)
    nxt = 0.0
    for s in range(steps):
        if s * plant_dt >= nxt - 1e-12:
            starts[s] = True
            nxt += period
    starts = jnp.asarray(starts)
    cfg, template, params = ctrl.config, ctrl.template, ctrl.params
    base = 1  # body 0 is the world
    dtype = params.reference.xs.dtype

    def one(mass_scale, dx0, force, pulse):
        m = model0.replace(body_mass=model0.body_mass * mass_scale, body_inertia=model0.body_inertia * mass_scale)
        x0 = params.reference.xs[0].at[:3].add(dx0)
        d = mjx.make_data(m)
        qpos, qvel = to_mujoco_jnp(x0, nj)
        d = d.replace(qpos=qpos, qvel=qvel)
        state = ctrl.init(x0, 0.0)

        def plant_step(carry, s_start):
            d, u, plan, t = carry
            x = from_mujoco_jnp(d.qpos, d.qvel, nj)
            u = jnp.where(s_start, tracking_control(*plan, cfg.dt, x, t, params.u_lb, params.u_ub), u)
            on = (t >= pulse[0]) & (t < pulse[0] + pulse[1])
            xfrc = d.xfrc_applied.at[base, :3].set(jnp.where(on, force, 0.0))
            d = mjx.step(m, d.replace(ctrl=u, xfrc_applied=xfrc))
            return (d, u, plan, t + plant_dt), None

        def tick(carry, k):
            d, state, u = carry
            t = k * (1.0 / mpc_rate_hz)
            x = from_mujoco_jnp(d.qpos, d.qvel, nj)
            out = mpc_step(cfg, template, params, state, x.astype(dtype), jnp.asarray(t, dtype))
            plan = (out.xs, out.us, out.K, jnp.asarray(t, dtype))
            (d, u, _, _), _ = jax.lax.scan(plant_step, (d, u, plan, t), starts)
            return (d, out.state, u), (x[:3], out.stats.status, out.stats.fallback)

        (_, _, _), (pos, status, fb) = jax.lax.scan(tick, (d, state, params.reference.u_hover), jnp.arange(ticks))
        return pos, status, fb

    run = jax.jit(jax.vmap(one, in_axes=(0, 0, 0, None)))
    tick_t = np.arange(ticks) / mpc_rate_hz
    ref = jax.jit(jax.vmap(lambda t: state_at(params.reference, t)[:3]))(jnp.asarray(tick_t, dtype))

    def runner(mass_scale, dx0, force, pulse=(0.0, 0.0)):
        pos, status, fb = run(jnp.asarray(mass_scale, dtype), jnp.asarray(dx0, dtype), jnp.asarray(force, dtype), jnp.asarray(pulse, dtype))
        return BatchResult(tick_t, np.asarray(pos), np.asarray(ref), np.asarray(status), np.asarray(fb))

    runner.jitted = run
    return runner
