"""Task-in-the-loop MPC: the Rail-MPC's reference plus the mission's task terms in the horizon.

The paper's Rail-MPC tracks only the offline trajectory ("no task in the MPC loop"): under a
model mismatch the end effector of a manipulation task is off by its tracking error. The
Weighted-MPC carries the task costs but no reference, so it drifts from the plan's timing.
This controller has both. Per running node k at time t_k = t + k dt [s]::

    1/2 |x_k (-) x_ref(t_k)|^2_{Wx,k} + 1/2 |u_k - u_hover|^2_Wu
      + c_k * [the task terms of the mission stage j_k at node k, the mission's own weights]

- **coverage** a_jk in [0, 1]: the fraction of node k's interval [t_k, t_k + dt) inside task
  stage j ([start_j, end_j), one node at least, as compiled). It slides continuously with t,
  so a one-node gate or waypoint is split between the two nodes around its time instead of
  jumping from node to node between ticks. j_k is the task stage covering node k most (its
  references, weights and bounds are the node's task data).
- **ramp** r_j(t) = smoothstep(((t + N dt) - start_j) / ramp_s): a task's weight grows from
  0, when its start first enters the horizon's end, to its full weight ramp_s seconds later
  (the paper reports iteration spikes and divergence when a task enters a horizon at full
  weight; ``benchmarks/paper_e3_task.py`` measures a ramp sweep).
  c_k = a_{j_k k} r_{j_k}(t).
- **tracking relaxed during tasks**: Wx,k = Wx * (1 - c_k (1 - track_in_task)), with
  ``track_in_task`` (ndx,) multipliers per tangent group (default: the attitude, the joints
  and their rates free, the base's position and velocity kept): inside a task the limb and
  the attitude serve the task, the base's path still follows the plan.

The terminal node has the tracking term (times ``terminal_factor``) and the task terms of
node N, without control terms. Which terms are task terms and their data per stage come from
:meth:`~borinot_jax.missions.compile.CompiledMission.stage_tables` (a stage's own terms, not
the mission's ``defaults``). Only the task terms' residuals enter the cost structure: a
navigation-only mission has a Rail-MPC's cost plus nothing.

Measured (``benchmarks/RESULTS.md``, "Beyond the paper" and "Robustness"): on ``ee_hold``
under +5 % mass and a 5 ms rotor lag, with an RK4 plan and horizon, the end effector is held
to 0.78 cm RMS with the base 1.0 cm RMS from the plan (the paper's Rail-MPC: 8.6 cm); but 5 of
50 random plants (a strong gust just before the hold) diverge, where Rail-MPC tracks them all.
"""

from __future__ import annotations

from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .._struct import struct
from ..costs import CostData, CostStack, make_residual
from .rail import RAIL_CONTROL_WEIGHT, rail_state_weights, tangent_group_vector
from .tick import MPC, ControllerKind, MPCConfig, MPCParams, actuator_bounds, make_reference, template_problem

# Tracking-weight multipliers inside a task (per tangent group; see the module docstring).
TASK_TRACK_GROUPS = {
    "base_position": 1.0, "base_orientation": 0.0, "joints": 0.0,
    "base_linear_velocity": 1.0, "base_angular_velocity": 0.0, "joint_velocities": 0.0,
}
DEFAULT_RAMP_S = 0.3


@struct
class TaskParams(MPCParams):
    """Traced data of a task-in-the-loop MPC, J task stages, nt task components.

    Attributes (besides reference, u_lb, u_ub):
      state_w: (ndx,) tracking weights Wx. control_w: (nu,) control weights Wu.
      terminal_factor: () terminal tracking multiplier.
      track_in_task: (ndx,) tracking multipliers at full task weight.
      task_start, task_end: (J,) task stage start / end times [s]. ramp_s: () [s].
      task_refs: slot -> (J, ref_size); task_w, task_lb, task_ub: (J, nt): each task stage's
        data of the task components (weight 0 where a stage lacks a term).

    A mission without task stages gets one that never comes (start = end = +inf): J >= 1.
    """

    state_w: jax.Array
    control_w: jax.Array
    terminal_factor: jax.Array
    track_in_task: jax.Array
    task_start: jax.Array
    task_end: jax.Array
    ramp_s: jax.Array
    task_refs: Any
    task_w: jax.Array
    task_lb: jax.Array
    task_ub: jax.Array

    kind: ClassVar[ControllerKind] = ControllerKind.TASK

    def node_data(self, cfg, times, ref_samples):
        return task_data(cfg, self, times, ref_samples)


def task_coverage(times, dt, start, end):
    """(len(times), J): the fraction of each node's interval [t_k, t_k + dt) inside each task
    stage [start_j, end_j)."""
    lo = jnp.maximum(times[:, None], start[None, :])
    hi = jnp.minimum(times[:, None] + dt, end[None, :])
    return jnp.clip(hi - lo, 0.0, dt) / dt


def task_ramp(t, horizon_s, start, ramp_s):
    """(J,): smoothstep of how long each task's start has been inside the horizon, over ramp_s."""
    s = jnp.clip((t + horizon_s - start) / ramp_s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def task_data(cfg: MPCConfig, p: TaskParams, times, ref_samples):
    """Per-node cost data (see the module docstring) at the node times (N+1,)."""
    xr, _ = ref_samples
    N, nu = cfg.horizon, p.control_w.shape[0]
    cover = task_coverage(times, cfg.dt, p.task_start, p.task_end)  # (N+1, J)
    j = jnp.argmax(cover, axis=1)
    c = jnp.take_along_axis(cover, j[:, None], axis=1)[:, 0] * task_ramp(times[0], N * cfg.dt, p.task_start, p.ramp_s)[j]
    w_track = p.state_w[None, :] * (1.0 - c[:, None] * (1.0 - p.track_in_task[None, :]))  # (N+1, ndx)
    w_task = p.task_w[j] * c[:, None]  # (N+1, nt)
    refs = jax.tree_util.tree_map(lambda a: a[j], p.task_refs)
    ndx = p.state_w.shape[0]
    zx = jnp.zeros((N + 1, ndx), xr.dtype)
    zu = jnp.zeros((N, nu), xr.dtype)
    running = CostData(
        {"track": xr[:N], "reg_control": jnp.broadcast_to(p.reference.u_hover, (N, nu)),
         **jax.tree_util.tree_map(lambda a: a[:N], refs)},
        jnp.concatenate([w_track[:N], jnp.broadcast_to(p.control_w, (N, nu)), w_task[:N]], axis=1),
        jnp.concatenate([zx[:N], zu, p.task_lb[j][:N]], axis=1),
        jnp.concatenate([zx[:N], zu, p.task_ub[j][:N]], axis=1),
    )
    terminal = CostData({"track": xr[N], **{k: v[N] for k, v in refs.items()}},
                        jnp.concatenate([w_track[N] * p.terminal_factor, w_task[N]]),
                        jnp.concatenate([zx[N], p.task_lb[j[N]]]), jnp.concatenate([zx[N], p.task_ub[j[N]]]))
    return running, terminal


def task_slots(mission) -> tuple[str, ...]:
    """The mission's running slots that hold some task stage's own terms, in cost order (a
    navigation stage's own terms are not tasks: Rail's reference covers them).

    Task terms on the control (a ``control`` term in a task stage) are left out: the Rail
    part already regularises the control toward hover, and the terminal node has none."""
    tables = mission.stage_tables()
    stack = mission.problem.cost.residual
    own = [slots for kind, slots in zip(tables.kinds, tables.task_slots, strict=True) if kind == "task"]
    used = set().union(*own)
    return tuple(n for n, r in zip(stack.names, stack.residuals, strict=True) if n in used and not r.uses_control)


def task_stacks(mission) -> tuple[CostStack, CostStack]:
    """(running, terminal): [track, reg_control, task terms...] and [track, task terms...]."""
    stack = mission.problem.cost.residual
    by_name = dict(zip(stack.names, stack.residuals, strict=True))
    names = task_slots(mission)
    tasks = tuple(by_name[n] for n in names)
    running = CostStack(("track", "reg_control") + names, (make_residual("state"), make_residual("control")) + tasks)
    terminal = CostStack(("track",) + names, (make_residual("state"),) + tasks, terminal=True)
    return running, terminal


def task_mpc(mission, xs_ref, us_ref, *, horizon: int = 35, dt: float = 0.02, iterations: int = 1,
             state_weights=None, control_weight: float = RAIL_CONTROL_WEIGHT, terminal_factor: float = 10.0,
             ramp_s: float = DEFAULT_RAMP_S, track_in_task=None, task_scale: float = 1.0,
             integrator: str | None = None) -> MPC:
    """Task-in-the-loop MPC on a compiled mission and its offline solution.

    Args:
      mission: a :class:`~borinot_jax.missions.compile.CompiledMission`. xs_ref (M+1, nx),
        us_ref (M, nu): its (trimmed) solution at the mission's dt, the tracked reference.
      horizon, dt [s], iterations: N nodes of dt, solver iterations per tick.
      state_weights: (ndx,) Wx; default the Rail-MPC's :func:`~borinot_jax.mpc.rail.rail_state_weights`.
      control_weight: Wu = control_weight * ones(nu) (toward the hover controls).
      terminal_factor: terminal tracking multiplier.
      ramp_s: [s] how long a task's weight takes to grow to full once its start enters the
        horizon (> 0).
      track_in_task: (ndx,) or a dict tangent group -> multiplier of Wx at full task weight;
        default :data:`TASK_TRACK_GROUPS` (attitude and joints free, base position tracked).
      task_scale: multiplier of the mission's task weights.
      integrator: ``"euler"`` | ``"rk4"`` of the horizon; default the mission's.
    """
    if not ramp_s > 0:
        raise ValueError(f"ramp_s: expected a duration > 0 s, got {ramp_s!r}")
    model = mission.model
    dtype = model.dtype
    nj = model.nj
    cfg = MPCConfig(ControllerKind.TASK, horizon, iterations, dt, integrator or mission.spec.integrator)
    running, terminal = task_stacks(mission)
    tables = mission.stage_tables()
    names = task_slots(mission)
    is_task = [k == "task" and bool(s & set(names)) for k, s in zip(tables.kinds, tables.task_slots, strict=True)]
    jj = np.flatnonzero(is_task)
    if state_weights is None:
        state_weights = rail_state_weights(nj)
    if track_in_task is None or isinstance(track_in_task, dict):
        try:
            track_in_task = tangent_group_vector(nj, {**TASK_TRACK_GROUPS, **(track_in_task or {})})
        except ValueError as err:
            raise ValueError(f"track_in_task: {err}") from None
    sl = tables.slices
    cols = np.concatenate([np.arange(sl[n].start, sl[n].stop) for n in names] or [np.zeros(0, int)])
    # a stage's weight on a task slot it does not own is 0 (its defaults' weight, if any, is not a task)
    own = np.zeros((len(jj), cols.size), bool)
    for r, j in enumerate(jj):
        own[r] = np.concatenate([np.full(sl[n].stop - sl[n].start, n in tables.task_slots[j]) for n in names]
                                or [np.zeros(0, bool)])
    start, end = tables.start[jj], tables.end[jj]
    weights, lb, ub = np.where(own, tables.weights[jj][:, cols], 0.0), tables.lb[jj][:, cols], tables.ub[jj][:, cols]
    refs = {n: tables.refs[n][jj] for n in names}
    if jj.size == 0:  # no task: one that never comes (keeps every shape >= 1)
        start, end = np.full(1, np.inf), np.full(1, np.inf)
        refs = {n: np.zeros((1,) + tables.refs[n].shape[1:]) for n in names}
        weights, lb, ub = np.zeros((1, cols.size)), np.zeros((1, cols.size)), np.zeros((1, cols.size))
    a = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    params = TaskParams(
        reference=make_reference(model, xs_ref, us_ref, mission.spec.dt, mission.u_hover), **actuator_bounds(model),
        state_w=a(state_weights), control_w=a(control_weight * np.ones(model.nu)), terminal_factor=a(terminal_factor),
        track_in_task=a(track_in_task), task_start=a(start), task_end=a(end), ramp_s=a(ramp_s),
        task_refs={n: a(v) for n, v in refs.items()}, task_w=a(task_scale * weights), task_lb=a(lb), task_ub=a(ub))
    return MPC(cfg, template_problem(model, cfg, running, terminal, xs_ref[0]), params, np.asarray(mission.u_hover))
