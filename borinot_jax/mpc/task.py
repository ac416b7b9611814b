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

- **integral action on the task error** (:func:`task_integral`, offset-free task tracking):
  while the tick is inside a task stage that weighs a ``frame_translation`` term, the measured
  error of that frame, e = p(x_meas) - ref [m], is integrated, z <- clip(z + k_i dt e, +-z_max),
  and the stage's reference in the horizon is shifted to ref - z; z is reset outside tasks.
  ``integral_gain`` k_i [1/s] and ``integral_limit`` z_max [m] are traced data; the integral
  lives in the tick's state (``MPCState.memory``), so the closed loop and the onboard runtime
  need nothing more.

The terminal node has the tracking term (times ``terminal_factor``) and the task terms of
node N, without control terms. Which terms are task terms and their data per stage come from
:meth:`~borinot_jax.missions.compile.CompiledMission.stage_tables` (a stage's own terms, not
the mission's ``defaults``). Only the task terms' residuals enter the cost structure: a
navigation-only mission has a Rail-MPC's cost plus nothing.

Measured (``benchmarks/RESULTS.md``, "Beyond the paper" and "Robustness"): on ``ee_hold``
under +5 % mass and a 5 ms rotor lag, with an RK4 plan and horizon, the end effector is held
to 0.64 cm RMS / 1.57 cm max (0.78 / 1.58 without the integral action, k_i = 40 /s, z_max =
1 cm) with the base 1.0 cm RMS from the plan (the paper's Rail-MPC: 8.6 cm). Most of the
residual is not the mass/lag mismatch (a nominal plant: 0.69 / 1.53 cm without the integral)
but a slow settling after the EE's arrival and, for the max, the departure at the hold's
last 15 ms (the plan's last hold state is at 1.68 s, its first leave state 1.7 cm away at
1.70 s). 5 of 50 random plants (a strong gust just before the hold) diverge with or without
the integral, where Rail-MPC tracks them all.
"""

from __future__ import annotations

from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .._struct import struct
from ..costs import CostData, CostStack, make_residual
from .rail import RAIL_CONTROL_WEIGHT, rail_state_weights, tangent_group_vector
from .tick import (
    MPC,
    ControllerKind,
    MPCConfig,
    MPCParams,
    actuator_bounds,
    free_flight_only,
    make_reference,
    template_problem,
)

# Tracking-weight multipliers inside a task (per tangent group; see the module docstring).
TASK_TRACK_GROUPS = {
    "base_position": 1.0, "base_orientation": 0.0, "joints": 0.0,
    "base_linear_velocity": 1.0, "base_angular_velocity": 0.0, "joint_velocities": 0.0,
}
DEFAULT_RAMP_S = 0.3
DEFAULT_INTEGRAL_GAIN = 40.0  # [1/s] (benchmarks/RESULTS.md, "Beyond the paper": a sweep)
DEFAULT_INTEGRAL_LIMIT = 0.01  # [m]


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
      integral_gain: () [1/s], integral_limit: () [m]: the integral action on the measured
        frame-position task error (:func:`task_integral`; gain 0: none).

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
    integral_gain: jax.Array
    integral_limit: jax.Array

    kind: ClassVar[ControllerKind] = ControllerKind.TASK

    def node_data(self, cfg, times, ref_samples):
        return task_data(cfg, self, times, ref_samples)

    def init_memory(self, template):
        return ({n: jnp.zeros(3, self.task_w.dtype) for n in integral_slots(template)}, jnp.asarray(-1, jnp.int32))

    def observe(self, template, memory, x_meas, t, elapsed):
        return task_integral(template, self, memory, x_meas, t, elapsed)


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
    ramp = task_ramp(times[0], N * cfg.dt, p.task_start, p.ramp_s)
    c = jnp.take_along_axis(cover, j[:, None], axis=1)[:, 0] * ramp[j]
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


def integral_slots(template) -> tuple[str, ...]:
    """The task slots of a controller's template whose references the integral action shifts:
    its ``frame_translation`` terms (a frame's world position, residual p - ref [m])."""
    stack = template.cost.residual
    return tuple(n for n, r in zip(stack.names, stack.residuals, strict=True) if r.kind == "frame_translation")


def task_integral(template, p: TaskParams, memory, x_meas, t, elapsed):
    """Integral action on the measured task error (offset-free task tracking): (params, memory).

    While the tick's time t [s] is inside task stage j ([start_j, end_j)) and that stage
    weighs a ``frame_translation`` term, that term's error at the measured state,
    e = p_frame(x_meas) - ref_j [m] (world frame), is integrated,
    z <- clip(z + integral_gain * elapsed * e, -integral_limit, integral_limit) per component
    (the clip is the anti-windup), and the stage's reference in the horizon is shifted,
    ref_j - z: a steady error the model does not predict is driven to zero. z is reset to 0
    outside tasks and when the stage changes (memory: ({slot: z (3,)}, the stage of the last
    tick or -1)). Other task terms, and the other stages' references, are left as they are.
    """
    names = integral_slots(template)
    if not names:
        return p, memory
    model = template.params
    sl = template.cost.residual.slices(model)
    off = sl["reg_control"].stop  # task_w's columns start after the tracking and control terms
    z_prev, j_prev = memory
    inside = (t >= p.task_start) & (t < p.task_end)
    j = jnp.argmax(inside).astype(jnp.int32)
    stage = jnp.where(jnp.any(inside), j, -1).astype(jnp.int32)
    by_name = dict(zip(template.cost.residual.names, template.cost.residual.residuals, strict=True))
    refs, z_new = dict(p.task_refs), {}
    for n in names:
        weighed = jnp.any(p.task_w[j, sl[n].start - off:sl[n].stop - off] > 0)
        e = by_name[n](model, x_meas, jnp.zeros(model.nu, x_meas.dtype), p.task_refs[n][j])
        e = jnp.where(jnp.all(jnp.isfinite(e)), e, 0.0)  # a non-finite measurement integrates nothing
        z = jnp.clip(z_prev[n] + p.integral_gain * elapsed * e, -p.integral_limit, p.integral_limit)
        z = jnp.where((stage >= 0) & (stage == j_prev) & weighed, z, 0.0)
        z_new[n] = z
        refs[n] = p.task_refs[n].at[j].add(-z)
    return p.replace(task_refs=refs), (z_new, stage)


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
             integral_gain: float = DEFAULT_INTEGRAL_GAIN, integral_limit: float = DEFAULT_INTEGRAL_LIMIT,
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
      integral_gain: [1/s] gain of the integral action on the measured frame-position error
        of the task in progress (:func:`task_integral`); 0 turns it off.
      integral_limit: [m] its anti-windup bound, per component of the reference shift (> 0).
      integrator: ``"euler"`` | ``"rk4"`` of the horizon; default the mission's.
    """
    free_flight_only(mission, "task_mpc")
    if not ramp_s > 0:
        raise ValueError(f"ramp_s: expected a duration > 0 s, got {ramp_s!r}")
    if not integral_gain >= 0:
        raise ValueError(f"integral_gain: expected a gain >= 0 1/s, got {integral_gain!r}")
    if not integral_limit > 0:
        raise ValueError(f"integral_limit: expected a bound > 0 m, got {integral_limit!r}")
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
        task_refs={n: a(v) for n, v in refs.items()}, task_w=a(task_scale * weights), task_lb=a(lb), task_ub=a(ub),
        integral_gain=a(integral_gain), integral_limit=a(integral_limit))
    return MPC(cfg, template_problem(model, cfg, running, terminal, xs_ref[0]), params, np.asarray(mission.u_hover))
