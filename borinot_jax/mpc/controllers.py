"""Receding-horizon controllers: Rail-MPC (the paper's), Weighted-MPC and Carrot-MPC.

Every controller solves a fixed-shape problem of ``horizon`` nodes of ``dt`` seconds from
the measured state, with a fixed number of box-FDDP iterations (constant latency), warm-
started from its previous plan shifted by the elapsed time. They differ only in the
per-node cost data they build at time t (all traced: no retracing between ticks):

- **rail**: 1/2 |x_k (-) x_ref(t_k)|^2_Wx + 1/2 |u_k - u_ref|^2_Wu with x_ref interpolated on
  the manifold from the offline solution and a hover hold after its end (u_ref: hover
  controls, or zero).
- **weighted** (eagle-mpc's WeightedMpc): the mission's own stage costs at the node's
  stage (navigation stages merged into the following task stage), task terms weighted by
  beta exp(alpha (t_k - t_end)), regularization terms (the mission's ``defaults``) as is.
- **carrot** (eagle-mpc's CarrotMpc): full-state tracking of the reference only at nodes in
  task stages and at the horizon end (the carrot), a tail cost on the final hover after the
  mission, plus regularization and the mission's joint limits. Deliberate fix of eagle-mpc:
  the state regularization pulls toward the reference, not toward the origin.

:func:`mpc_step` is the pure tick; :class:`MPC` holds the compiled tick and its data.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._choices import StageKind
from .._struct import static_field, struct
from ..costs import Cost, CostData, CostStack, make_residual
from ..problem import Problem, RobotDynamics
from ..solvers import BoxFDDP, Status
from ..solvers import fddp as _fddp
from .reference import Reference, hover_hold, resample, shift_plan, state_at

KINDS = ("rail", "weighted", "carrot")

# Default Rail-MPC weights (tangent layout: base position, attitude, joints, linear
# velocity, angular velocity, joint rates), after eagle-mpc's hexacopter370_flying_arm_3
# rail weights (80/1 split between position-like and rate terms) scaled for Borinot.
RAIL_STATE_WEIGHTS = (1000.0,) * 3 + (500.0,) * 3 + (50.0,) * 2 + (50.0,) * 3 + (20.0,) * 3 + (2.0,) * 2
RAIL_CONTROL_WEIGHT = 0.1


@struct
class MPCParams:
    """Traced data of a controller (change it without recompiling).

    Attributes:
      reference: the offline trajectory. state_w (ndx,), control_w (nu,): Rail / Carrot
        weights. terminal_factor: terminal state weight multiplier.
      stage_*: Weighted / Carrot tables (per mission stage, see ``_stage_tables``).
      alpha, beta: Weighted-MPC time-weighting constants.
      u_lb, u_ub: (nu,) actuator bounds.
    """

    reference: Reference
    state_w: jax.Array
    control_w: jax.Array
    terminal_factor: jax.Array
    stage_start: jax.Array
    stage_end: jax.Array
    stage_task: jax.Array
    stage_refs: Any
    stage_weights: jax.Array
    stage_lb: jax.Array
    stage_ub: jax.Array
    stage_task_mask: jax.Array
    terminal_slots: jax.Array
    alpha: jax.Array
    beta: jax.Array
    u_lb: jax.Array
    u_ub: jax.Array


@struct
class MPCState:
    """The controller's memory: the last plan (xs (N+1, nx), us (N, nu), K) started at t."""

    xs: jax.Array
    us: jax.Array
    K: jax.Array
    t: jax.Array
    ticks: jax.Array


@struct
class MPCStats:
    cost: jax.Array
    iterations: jax.Array
    status: jax.Array
    stop: jax.Array
    gap: jax.Array
    fallback: jax.Array


@struct
class MPCOutput:
    """u0 (nu,), the plan xs (N+1, nx) / us (N, nu) / K (N, nu, ndx), the new state, stats."""

    u0: jax.Array
    xs: jax.Array
    us: jax.Array
    K: jax.Array
    state: MPCState
    stats: MPCStats


@struct
class MPCConfig:
    """Static settings of a controller (changing them recompiles)."""

    kind: str = static_field(default="rail")
    horizon: int = static_field(default=35)
    iterations: int = static_field(default=1)
    dt: float = static_field(default=0.02)
    integrator: str = static_field(default="euler")
    qp_iterations: int = static_field(default=5)


# ---------------------------------------------------------------------------------------
# Per-node cost data
# ---------------------------------------------------------------------------------------


def _node_times(cfg: MPCConfig, t):
    return t + cfg.dt * jnp.arange(cfg.horizon + 1)


def rail_data(cfg: MPCConfig, p: MPCParams, times, ref_samples):
    xr, _ = ref_samples
    N, nu = cfg.horizon, p.control_w.shape[0]
    u_ref = jnp.broadcast_to(p.reference.u_hover, (N, nu))
    w = jnp.concatenate([p.state_w, p.control_w])
    running = CostData({"track": xr[:N], "reg_control": u_ref}, jnp.broadcast_to(w, (N, w.shape[0])),
                       jnp.zeros((N, w.shape[0])), jnp.zeros((N, w.shape[0])))
    ndx = p.state_w.shape[0]
    terminal = CostData({"track": xr[N]}, p.state_w * p.terminal_factor, jnp.zeros(ndx), jnp.zeros(ndx))
    return running, terminal


def _stage_index(p: MPCParams, times):
    s = jnp.searchsorted(p.stage_start, times, side="right") - 1
    return jnp.clip(s, 0, p.stage_start.shape[0] - 1)


def weighted_data(cfg: MPCConfig, p: MPCParams, times, ref_samples):
    s = _stage_index(p, times)
    # navigation stages are merged into the next task stage (its data and end time)
    target = p.stage_task[s]  # index of the task stage governing each node
    t_end = p.stage_end[target]
    factor = jnp.where(times > p.stage_end[-1], p.beta, p.beta * jnp.exp(p.alpha * jnp.minimum(times - t_end, 0.0)))
    w = p.stage_weights[target] * jnp.where(p.stage_task_mask[target], factor[:, None], 1.0)
    refs = jax.tree_util.tree_map(lambda a: a[target], p.stage_refs)
    N = cfg.horizon
    running = CostData(jax.tree_util.tree_map(lambda a: a[:N], refs), w[:N], p.stage_lb[target][:N], p.stage_ub[target][:N])
    keep = p.terminal_slots
    terminal = CostData({k: v[N] for k, v in refs.items() if not k.startswith("control")},
                        w[N][keep], p.stage_lb[target][N][keep], p.stage_ub[target][N][keep])
    return running, terminal


def carrot_data(cfg: MPCConfig, p: MPCParams, times, ref_samples):
    xr, _ = ref_samples
    s = _stage_index(p, times)
    in_task = p.stage_task[s] == s
    past = times > p.stage_end[-1]
    N, ndx, nu = cfg.horizon, p.state_w.shape[0], p.control_w.shape[0]
    nj = (xr.shape[-1] - 13) // 2
    last = jnp.arange(N + 1) == N
    carrot_on = (in_task | last | past).astype(xr.dtype)
    # the carrot (tracking) weights; the stage tables hold the regularization / limits part
    w_track = carrot_on[:, None] * p.state_w[None, :]
    w_reg = p.stage_weights[s]  # [state_reg (ndx) | control (nu) | limits (nj)]
    running = CostData(
        {"carrot": xr[:N], "state_reg": xr[:N], "reg_control": jnp.broadcast_to(p.reference.u_hover, (N, nu)),
         "limits": jnp.zeros((N, nj), xr.dtype)},
        jnp.concatenate([w_track[:N], w_reg[:N]], axis=1),
        jnp.concatenate([jnp.zeros((N, ndx)), p.stage_lb[s][:N]], axis=1),
        jnp.concatenate([jnp.zeros((N, ndx)), p.stage_ub[s][:N]], axis=1),
    )
    keep = p.terminal_slots
    wN = jnp.concatenate([w_track[N] * p.terminal_factor, p.stage_weights[s[N]]])[keep]
    lbN = jnp.concatenate([jnp.zeros(ndx), p.stage_lb[s[N]]])[keep]
    ubN = jnp.concatenate([jnp.zeros(ndx), p.stage_ub[s[N]]])[keep]
    terminal = CostData({"carrot": xr[N], "state_reg": xr[N], "limits": jnp.zeros(nj, xr.dtype)}, wN, lbN, ubN)
    return running, terminal


_DATA = {"rail": rail_data, "weighted": weighted_data, "carrot": carrot_data}


# ---------------------------------------------------------------------------------------
# The tick
# ---------------------------------------------------------------------------------------


def mpc_step(cfg: MPCConfig, template: Problem, params: MPCParams, state: MPCState, x_meas, t) -> MPCOutput:
    """One MPC tick: build the node data at time t, warm start, solve, output u0.

    On a solver failure (non-finite data or derivatives, failed backward pass) or a
    non-finite control, the previous plan shifted to t is kept and its first control is
    output (the hover controls if there is none yet); ``stats.fallback`` says so.
    """
    times = _node_times(cfg, t)
    ref_samples = resample(params.reference, times)  # once per tick: node data and warm start
    running, terminal = _DATA[cfg.kind](cfg, params, times, ref_samples)
    problem = template.replace(x0=x_meas, cost=template.cost.replace(running=running, terminal=terminal),
                               u_lb=jnp.broadcast_to(params.u_lb, template.u_lb.shape),
                               u_ub=jnp.broadcast_to(params.u_ub, template.u_ub.shape))
    xs_ws, us_ws = shift_plan(state.xs, state.us, state.t, cfg.dt, t, params.reference, ref_samples)
    solver = BoxFDDP(max_iter=cfg.iterations, terminate=False, qp_iterations=cfg.qp_iterations)
    sol = _fddp.run(problem, solver, xs_ws, us_ws, False)
    failed = (sol.status == Status.NONFINITE) | (sol.status == Status.BACKWARD_PASS_FAILED)
    ok = ~failed & jnp.all(jnp.isfinite(sol.us[0])) & jnp.all(jnp.isfinite(sol.xs))
    fallback_u = jnp.where(state.ticks > 0, us_ws[0], params.reference.u_hover)
    xs = jnp.where(ok, sol.xs, xs_ws)
    us = jnp.where(ok, sol.us, us_ws)
    K = jnp.where(ok, sol.K, state.K)
    u0 = jnp.clip(jnp.where(ok, sol.us[0], fallback_u), params.u_lb, params.u_ub)
    new_state = MPCState(xs, us, K, jnp.asarray(t, xs.dtype), state.ticks + 1)
    stats = MPCStats(sol.cost, sol.iterations, sol.status, sol.stop, sol.gap, ~ok)
    return MPCOutput(u0, xs, us, K, new_state, stats)


# ---------------------------------------------------------------------------------------
# Building controllers
# ---------------------------------------------------------------------------------------


def _rail_template(model, cfg: MPCConfig):
    running = CostStack(("track", "reg_control"), (make_residual("state"), make_residual("control")))
    terminal = CostStack(("track",), (make_residual("state"),), terminal=True)
    return running, terminal


def _carrot_template(model, cfg: MPCConfig):
    running = CostStack(("carrot", "state_reg", "reg_control", "limits"),
                        (make_residual("state"), make_residual("state"), make_residual("control"), make_residual("joint_position")))
    terminal = CostStack(("carrot", "state_reg", "limits"), (make_residual("state"), make_residual("state"), make_residual("joint_position")), terminal=True)
    return running, terminal


def _mission_stage_tables(mission):
    """Per mission stage: start/end times [s], the task stage governing it (a navigation
    stage is governed by the next task stage, eagle-mpc's merge), and its first node."""
    spec = mission.spec
    starts, ends, first = [], [], []
    t, k = 0.0, 0
    for s in spec.stages:
        starts.append(t)
        ends.append(t + s.nodes * spec.dt)
        first.append(k)
        t += s.nodes * spec.dt
        k += s.nodes
    S = len(starts)
    task = np.arange(S)
    for i in range(S - 2, -1, -1):
        if spec.stages[i].kind is not StageKind.TASK:
            task[i] = task[i + 1]
    first = np.minimum(first, mission.n_nodes - 1)
    return np.array(starts), np.array(ends), task, first


@dataclasses.dataclass
class MPC:
    """A compiled controller and its data (see the module docstring).

    Build with :func:`rail_mpc`, :func:`weighted_mpc` or :func:`carrot_mpc`; call
    :meth:`init` once, then :meth:`step` every control period. :meth:`compile` compiles
    ahead of time (call it at start-up so the first tick pays no compilation).
    """

    config: MPCConfig
    template: Problem
    params: MPCParams
    u_hover: np.ndarray

    def __post_init__(self):
        self._step = jax.jit(lambda p, s, x, t: mpc_step(self.config, self.template, p, s, x, t))
        self._compiled = None

    def init(self, x, t: float = 0.0) -> MPCState:
        """Initial state: the plan is the reference over the first horizon."""
        cfg = self.config
        times = t + cfg.dt * jnp.arange(cfg.horizon + 1)
        xs, us = resample(self.params.reference, times)
        nu, ndx = us.shape[-1], xs.shape[-1] - 1
        dtype = self.params.reference.xs.dtype
        return MPCState(xs, us[:-1], jnp.zeros((cfg.horizon, nu, ndx), dtype), jnp.asarray(t, dtype), jnp.asarray(0))

    def compile(self, x, t: float = 0.0):
        state = self.init(x, t)
        dtype = state.xs.dtype
        self._compiled = self._step.lower(self.params, state, jnp.asarray(x, dtype), jnp.asarray(t, dtype)).compile()
        return self

    def step(self, state: MPCState, x_meas, t) -> MPCOutput:
        dtype = state.xs.dtype
        fn = self._compiled or self._step
        return fn(self.params, state, jnp.asarray(x_meas, dtype), jnp.asarray(t, dtype))


def _template(model, cfg: MPCConfig, running: CostStack, terminal: CostStack, x0) -> Problem:
    N = cfg.horizon
    dtype = model.dtype
    nr = running.dim(model)
    nt = terminal.dim(model)

    def zero_refs(stack, lead):
        return {n: jnp.zeros(lead + (r.ref_size(model),), dtype) for n, r in zip(stack.names, stack.residuals)}

    z = lambda *s: jnp.zeros(s, dtype)  # noqa: E731
    return Problem(
        x0=jnp.asarray(x0, dtype), params=model, dt=jnp.full(N, cfg.dt, dtype),
        cost=Cost(CostData(zero_refs(running, (N,)), z(N, nr), z(N, nr), z(N, nr)),
                  CostData(zero_refs(terminal, ()), z(nt), z(nt), z(nt)), running, terminal),
        u_lb=jnp.broadcast_to(model.u_lb, (N, model.nu)), u_ub=jnp.broadcast_to(model.u_ub, (N, model.nu)),
        dynamics=RobotDynamics(cfg.integrator),
    )


def _params(model, reference: Reference, state_w, control_w, terminal_factor, **tables) -> MPCParams:
    dtype = model.dtype
    a = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    empty = dict(stage_start=a([0.0]), stage_end=a([reference.duration]), stage_task=jnp.zeros(1, jnp.int32),
                 stage_refs={}, stage_weights=a(np.zeros((1, 0))), stage_lb=a(np.zeros((1, 0))),
                 stage_ub=a(np.zeros((1, 0))), stage_task_mask=jnp.zeros((1, 0), bool),
                 terminal_slots=jnp.zeros(0, jnp.int32), alpha=a(0.0), beta=a(1.0))
    empty.update(tables)
    return MPCParams(reference=reference, state_w=a(state_w), control_w=a(control_w), terminal_factor=a(terminal_factor),
                     u_lb=a(model.u_lb), u_ub=a(model.u_ub), **empty)


def make_reference(model, xs, us, dt: float, u_hover, t0: float = 0.0) -> Reference:
    dtype = model.dtype
    return Reference(jnp.asarray(xs, dtype), jnp.asarray(us, dtype), jnp.asarray(dt, dtype), jnp.asarray(t0, dtype),
                     jnp.asarray(u_hover, dtype))


def rail_mpc(model, xs_ref, us_ref, dt_ref: float, u_hover, *, horizon: int = 35, dt: float = 0.02, iterations: int = 1,
             state_weights=RAIL_STATE_WEIGHTS, control_weight: float = RAIL_CONTROL_WEIGHT, control_ref: str = "hover",
             terminal_factor: float = 10.0, integrator: str = "euler") -> MPC:
    """Rail-MPC tracking an offline trajectory (xs_ref (M+1, nx), us_ref (M, nu))."""
    cfg = MPCConfig("rail", horizon, iterations, dt, integrator)
    running, terminal = _rail_template(model, cfg)
    u_ref = np.asarray(u_hover) if control_ref == "hover" else np.zeros(model.nu)
    ref = make_reference(model, xs_ref, us_ref, dt_ref, u_ref)
    cw = control_weight * np.ones(model.nu)
    return MPC(cfg, _template(model, cfg, running, terminal, xs_ref[0]), _params(model, ref, state_weights, cw, terminal_factor),
               np.asarray(u_hover))


def weighted_mpc(mission, xs_ref, us_ref, *, horizon: int = 35, dt: float = 0.02, iterations: int = 1,
                 alpha: float = 7.0, beta: float = 1.0) -> MPC:
    """Weighted-MPC on a compiled mission's own costs.

    alpha = 7, beta = 1 are eagle-mpc's hexacopter370 MPC settings (Borinot's propulsion).
    With its code default alpha = 20 the task costs of a 2 s leg stay negligible until
    ~0.2 s before the task (the robot arrives late); alpha = 3 made the 5 m sagittal legs
    unstable with one iteration per tick. A 0.7 s horizon that cannot see the task is the
    formulation's limit: prefer Rail-MPC for long legs.
    """
    model = mission.model
    cfg = MPCConfig("weighted", horizon, iterations, dt, mission.spec.integrator)
    pb = mission.problem
    running = pb.cost.residual
    term_names = tuple(n for n, r in zip(running.names, running.residuals) if not r.uses_control)
    terminal = CostStack(term_names, tuple(r for r in running.residuals if not r.uses_control), terminal=True)
    starts, ends, task, first = _mission_stage_tables(mission)
    rd = pb.cost.running
    take = lambda a: jnp.asarray(np.asarray(a)[first])  # noqa: E731
    sl = running.slices(model)
    task_mask = np.zeros((len(first), running.dim(model)), bool)
    for i, stage in enumerate(mission.spec.stages):
        for term_name, slot in mission.slots[stage.name].items():
            if term_name not in mission.spec.default_terms:
                task_mask[i, sl[slot]] = True
    keep = np.concatenate([np.arange(sl[n].start, sl[n].stop) for n in term_names]) if term_names else np.zeros(0, int)
    tables = dict(stage_start=jnp.asarray(starts, model.dtype), stage_end=jnp.asarray(ends, model.dtype),
                  stage_task=jnp.asarray(task, jnp.int32), stage_refs={k: take(v) for k, v in rd.refs.items()},
                  stage_weights=take(rd.weights), stage_lb=take(rd.lb), stage_ub=take(rd.ub),
                  stage_task_mask=jnp.asarray(task_mask), terminal_slots=jnp.asarray(keep, jnp.int32),
                  alpha=jnp.asarray(alpha, model.dtype), beta=jnp.asarray(beta, model.dtype))
    ref = make_reference(model, xs_ref, us_ref, mission.spec.dt, mission.u_hover)
    params = _params(model, ref, np.zeros(model.ndx), np.zeros(model.nu), 1.0, **tables)
    return MPC(cfg, _template(model, cfg, running, terminal, xs_ref[0]), params, np.asarray(mission.u_hover))


def carrot_mpc(mission, xs_ref, us_ref, *, horizon: int = 35, dt: float = 0.02, iterations: int = 1,
               carrot_weights=RAIL_STATE_WEIGHTS, state_reg_weight: float = 1.0, control_weight: float = RAIL_CONTROL_WEIGHT,
               limits_weight: float = 100.0, terminal_factor: float = 10.0) -> MPC:
    """Carrot-MPC: track the reference in task stages and at the horizon end."""
    model = mission.model
    cfg = MPCConfig("carrot", horizon, iterations, dt, mission.spec.integrator)
    running, terminal = _carrot_template(model, cfg)
    starts, ends, task, _ = _mission_stage_tables(mission)
    ndx, nu, nj = model.ndx, model.nu, model.nj
    # the mission's joint limits (a barrier on joint_position) if it has one, else none
    lb, ub = np.full(nj, -np.inf), np.full(nj, np.inf)
    for stage in mission.spec.stages:
        for t in stage.terms:
            if t.kind == "joint_position" and t.lb is not None:
                lb, ub = t.lb, t.ub
    S = len(starts)
    reg = np.concatenate([state_reg_weight * np.ones(ndx), control_weight * np.ones(nu), limits_weight * np.ones(nj)])
    lbs = np.concatenate([np.zeros(ndx), np.zeros(nu), lb])
    ubs = np.concatenate([np.zeros(ndx), np.zeros(nu), ub])
    keep = np.concatenate([np.arange(ndx), ndx + np.arange(ndx), 2 * ndx + nu + np.arange(nj)])
    tables = dict(stage_start=jnp.asarray(starts, model.dtype), stage_end=jnp.asarray(ends, model.dtype),
                  stage_task=jnp.asarray(task, jnp.int32), stage_weights=jnp.asarray(np.tile(reg, (S, 1)), model.dtype),
                  stage_lb=jnp.asarray(np.tile(lbs, (S, 1)), model.dtype), stage_ub=jnp.asarray(np.tile(ubs, (S, 1)), model.dtype),
                  terminal_slots=jnp.asarray(keep, jnp.int32))
    ref = make_reference(model, xs_ref, us_ref, mission.spec.dt, mission.u_hover)
    params = _params(model, ref, carrot_weights, np.zeros(nu), terminal_factor, **tables)
    return MPC(cfg, _template(model, cfg, running, terminal, xs_ref[0]), params, np.asarray(mission.u_hover))


__all__ = ["KINDS", "MPC", "MPCConfig", "MPCOutput", "MPCParams", "MPCState", "MPCStats", "carrot_mpc", "hover_hold",
           "mpc_step", "rail_mpc", "state_at", "weighted_mpc"]
