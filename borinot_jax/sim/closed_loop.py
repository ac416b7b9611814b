"""Closed-loop simulation: MuJoCo plant (1 kHz), tracking controller (400 Hz), MPC (100 Hz).

The loop is synchronous: at each MPC time the controller is solved from the current
estimate and its plan is used at once (its measured wall-clock solve time is recorded, and
an *overrun* is a solve longer than the MPC period). Between MPC updates the tracking
controller computes the control from the latest plan at 400 Hz; the plant holds it.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from ..mpc import MPC, state_at, tracking_control
from ..mpc.reference import bounds_at
from .mujoco_model import Surface, scene_of


@dataclasses.dataclass
class ClosedLoopResult:
    """Logs of a closed-loop run (plant rate unless noted) and summary metrics.

    Attributes:
      t: (K,) plant times [s]; xs: (K, nx) true states; us: (K, nu) applied controls;
      x_ref: (K, nx) reference states.
      mpc_t: (M,) MPC tick times; solve_ms: (M,) wall-clock solve times [ms];
      status: (M,) solver status per tick; fallback: (M,) bool, a tick fell back.
      surface_forces: (K, S, 3) world force [N] each of the plant's S contact surfaces
        exerts on the robot after each step (None: a plant without surfaces).
    """

    t: np.ndarray
    xs: np.ndarray
    us: np.ndarray
    x_ref: np.ndarray
    mpc_t: np.ndarray
    solve_ms: np.ndarray
    status: np.ndarray
    fallback: np.ndarray
    saturated: np.ndarray
    mpc_period_s: float
    surface_forces: np.ndarray | None = None

    @property
    def position_error(self) -> np.ndarray:
        return np.linalg.norm(self.xs[:, :3] - self.x_ref[:, :3], axis=1)

    def summary(self) -> dict:
        e = self.position_error
        ms = self.solve_ms
        return {
            "pos_rms_m": float(np.sqrt(np.mean(e**2))), "pos_max_m": float(e.max()),
            "solve_ms": {"median": float(np.median(ms)), "p90": float(np.percentile(ms, 90)),
                         "p99": float(np.percentile(ms, 99)), "max": float(ms.max())},
            "overruns": int(np.sum(ms > 1e3 * self.mpc_period_s)), "ticks": int(ms.size),
            "fallbacks": int(np.sum(self.fallback)), "saturation_fraction": float(np.mean(self.saturated)),
        }


def run_closed_loop(mpc: MPC, plant, duration_s: float, *, mpc_rate_hz: float = 100.0, tracking_rate_hz: float = 400.0,
                    tracking_mode: str = "riccati", x0=None, t0: float = 0.0, measurement_hook=None) -> ClosedLoopResult:
    """Run the loop for ``duration_s`` seconds.

    Args:
      mpc: a controller (compiled at start-up here, if not already).
      plant: a :class:`~borinot_jax.sim.plant.MujocoPlant` (already reset to its start).
      measurement_hook: optional ``f(tick, x_meas) -> x_meas`` applied to the MPC's input
        (fault injection in tests).
    """
    dtype = mpc.params.reference.xs.dtype
    lb, ub = np.asarray(mpc.params.u_lb), np.asarray(mpc.params.u_ub)
    x = plant.measure() if x0 is None else np.asarray(x0)
    if mpc._compiled is None:
        mpc.compile(x, t0)
    state = mpc.init(x, t0)
    cfg = mpc.config
    def track_at(xs, us, K, tp, x, t):  # the plan's stage bounds too (a stage's pinned thrust)
        lb_t, ub_t = bounds_at(mpc.params.reference, t[None], mpc.params.u_lb, mpc.params.u_ub)
        return tracking_control(xs, us, K, tp, cfg.dt, x, t, lb_t[0], ub_t[0], tracking_mode)

    track = jax.jit(track_at)
    ref_at = jax.jit(lambda t: state_at(mpc.params.reference, t))
    dt_plant = plant.options.timestep_s
    n = int(round(duration_s / dt_plant))
    nx, nu = state.xs.shape[-1], state.us.shape[-1]
    log_x, log_u, log_ref = np.zeros((n, nx)), np.zeros((n, nu)), np.zeros((n, nx))
    surfaces = getattr(plant, "surfaces", ())
    log_f = np.zeros((n, len(surfaces), 3)) if surfaces else None
    mpc_t, solve_ms, status, fallback, saturated = [], [], [], [], []
    next_mpc, next_track = t0, t0
    plan = None
    u = np.asarray(mpc.u_hover, float)
    for k in range(n):
        t = t0 + k * dt_plant
        if t >= next_mpc - 1e-12:
            x_meas = plant.measure()
            if measurement_hook is not None:
                x_meas = measurement_hook(len(mpc_t), x_meas)
            start = time.perf_counter()
            out = mpc.step(state, jnp.asarray(x_meas, dtype), t)
            jax.block_until_ready(out.u0)
            solve_ms.append(1e3 * (time.perf_counter() - start))
            state = out.state
            plan = (out.xs, out.us, out.K, jnp.asarray(t, dtype))
            mpc_t.append(t)
            status.append(int(out.stats.status))
            fallback.append(bool(out.stats.fallback))
            next_mpc += 1.0 / mpc_rate_hz
        if t >= next_track - 1e-12:
            x_meas = plant.measure()
            u = np.asarray(track(*plan, jnp.asarray(x_meas, dtype), jnp.asarray(t, dtype)))
            if not np.all(np.isfinite(u)):
                u = np.clip(np.asarray(plan[1][0]), lb, ub)  # never crash the loop
            saturated.append(bool(np.any((u <= lb + 1e-9) | (u >= ub - 1e-9))))
            next_track += 1.0 / tracking_rate_hz
        log_x[k] = plant.state()
        log_ref[k] = np.asarray(ref_at(jnp.asarray(t, dtype)))
        log_u[k] = plant.step(u)
        if log_f is not None:
            log_f[k] = plant.surface_forces()
    return ClosedLoopResult(t0 + np.arange(n) * dt_plant, log_x, log_u, log_ref, np.array(mpc_t), np.array(solve_ms),
                            np.array(status), np.array(fallback), np.array(saturated), 1.0 / mpc_rate_hz, log_f)


def contact_tracking(mission, xs, us, result: ClosedLoopResult, touch_threshold_n: float = 0.5) -> dict:
    """How a closed loop with contact surfaces kept the plan's contacts (a mission with point
    contacts on its plant's surfaces, :func:`~borinot_jax.sim.mujoco_model.scene_of`; a rail
    has no force log and is left out).

    Per surface (the mission's contact of that name): the planned touch-down (the first
    contact phase that follows a free one; a contact held from t = 0 has none) and the
    measured one (the plant's force first above ``touch_threshold_n`` after the free phase
    began) [s] and their difference (NaN without a touch-down); during the planned contact
    phases, the RMS and max of |F_plant - F_plan| [N]
    (world force on the robot; the plan's at the node containing t), the mean normal force of
    both, and ``contact_fraction``, the share of the planned phase with the plant touching.
    xs, us: the plan (trimmed). Returns {contact name: metrics}.
    """
    surfaces = [sf for sf in scene_of(mission.spec) if isinstance(sf, Surface)]  # as the plant orders them
    k = np.clip(np.floor(result.t / mission.spec.dt + 1e-6).astype(int), 0, mission.n_nodes - 1)
    out = {}
    for s, (name, tp, fp, held_plan, n) in enumerate(plan_contacts(mission, xs, us, surfaces)):
        if not held_plan.any():
            continue
        held = held_plan[k]
        f_plan, f_meas = fp[k], result.surface_forces[:, s]
        err = np.linalg.norm(f_meas - f_plan, axis=1)[held]
        touching = np.linalg.norm(f_meas, axis=1) > touch_threshold_n
        starts = np.flatnonzero(held_plan[1:] & ~held_plan[:-1]) + 1  # touch-downs after a free phase
        t_plan = t_meas = float("nan")
        if starts.size:
            free_from = tp[np.flatnonzero(~held_plan[: starts[0]])[0]]
            t_plan = float(tp[starts[0]])
            after = touching & (result.t >= free_from)
            t_meas = float(result.t[np.argmax(after)]) if after.any() else float("nan")
        out[name] = {"touch_planned_s": t_plan, "touch_measured_s": t_meas, "touch_error_s": t_meas - t_plan,
                     "force_error_rms_n": float(np.sqrt(np.mean(err**2))), "force_error_max_n": float(err.max()),
                     "normal_force_plan_mean_n": float(np.mean(f_plan[held] @ n)),
                     "normal_force_plant_mean_n": float(np.mean(f_meas[held] @ n)),
                     "contact_fraction": float(np.mean(touching[held]))}
    return out


def plan_contacts(mission, xs, us, surfaces) -> list:
    """The plan's side of a closed loop's contacts (:func:`contact_tracking`, the contact
    figure of :func:`~borinot_jax.plots.closed_loop_figures`): per surface (name, node times
    (N,) [s], planned force on the robot (N, 3) [N, world: a surface's contact has world
    axes], held (N,) bool, normal (3,))."""
    if not surfaces:
        return []
    forces, active = mission.contact_forces(xs, us)
    table = {row[0]: row for row in mission.contact_table()}
    t = np.arange(mission.n_nodes) * mission.spec.dt
    out = []
    for sf in surfaces:
        first, dim = table[sf.name][4], table[sf.name][5]
        rows = slice(first, first + dim)
        out.append((sf.name, t, forces[:, rows], np.any(active[:, rows] > 0, axis=1), np.asarray(sf.normal)))
    return out
