"""Weighted-MPC (eagle-mpc's WeightedMpc): the mission's own stage costs, time-weighted.

Each node at time t_k [s] takes the running cost of the mission stage containing t_k, with
navigation stages merged into the task stage that follows (that stage's cost data and end
time t_end). The stage's task terms are weighted by

    beta exp(alpha min(t_k - t_end, 0))        (beta after the mission's end)

so a task's cost grows as its time approaches; the mission's ``defaults`` (regularisation)
terms keep their weights. The terminal node takes the same data without the control terms.
The per-stage data come from :meth:`~borinot_jax.missions.compile.CompiledMission.stage_tables`;
the cost structure is the mission's own running residual stack.
"""

from __future__ import annotations

from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .._struct import struct
from ..costs import CostData, CostStack
from .tick import (
    MPC,
    ControllerKind,
    MPCConfig,
    MPCParams,
    StageSchedule,
    actuator_bounds,
    free_flight_only,
    make_reference,
    template_problem,
)


@struct
class WeightedParams(MPCParams):
    """Traced data of a Weighted-MPC, S mission stages, nr running residual components.

    Attributes (besides reference, u_lb, u_ub):
      stages: :class:`~borinot_jax.mpc.tick.StageSchedule` (start, end [s], governing stage).
      refs: slot -> (S, ref_size); weights, lb, ub: (S, nr): each stage's running cost data.
      task_mask: (S, nr) bool, the components of task terms (time-weighted).
      terminal_slots: (nr_N,) int, the running components kept at the terminal node.
      alpha [1/s], beta: time-weighting constants.
    """

    stages: StageSchedule
    refs: Any
    weights: jax.Array
    lb: jax.Array
    ub: jax.Array
    task_mask: jax.Array
    terminal_slots: jax.Array
    alpha: jax.Array
    beta: jax.Array

    kind: ClassVar[ControllerKind] = ControllerKind.WEIGHTED

    def node_data(self, cfg, times, ref_samples):
        return weighted_data(cfg, self, times, ref_samples)


def weighted_stacks(mission) -> tuple[CostStack, CostStack]:
    """(running, terminal): the mission's running stack, and it without control terms."""
    running = mission.problem.cost.residual
    names = tuple(n for n, r in zip(running.names, running.residuals) if not r.uses_control)
    terminal = CostStack(names, tuple(r for r in running.residuals if not r.uses_control), terminal=True)
    return running, terminal


def weighted_data(cfg: MPCConfig, p: WeightedParams, times, ref_samples):
    """Per-node cost data (see the module docstring) at the node times (N+1,)."""
    s = p.stages.index(times)
    # navigation stages are merged into the next task stage (its data and end time)
    target = p.stages.governing[s]  # index of the task stage governing each node
    t_end = p.stages.end[target]
    factor = jnp.where(times > p.stages.end[-1], p.beta, p.beta * jnp.exp(p.alpha * jnp.minimum(times - t_end, 0.0)))
    w = p.weights[target] * jnp.where(p.task_mask[target], factor[:, None], 1.0)
    refs = jax.tree_util.tree_map(lambda a: a[target], p.refs)
    N = cfg.horizon
    running = CostData(jax.tree_util.tree_map(lambda a: a[:N], refs), w[:N], p.lb[target][:N], p.ub[target][:N])
    keep = p.terminal_slots
    terminal = CostData({k: v[N] for k, v in refs.items() if not k.startswith("control")},
                        w[N][keep], p.lb[target][N][keep], p.ub[target][N][keep])
    return running, terminal


def weighted_mpc(mission, xs_ref, us_ref, *, horizon: int = 35, dt: float = 0.02, iterations: int = 1,
                 alpha: float = 7.0, beta: float = 1.0) -> MPC:
    """Weighted-MPC on a compiled mission's own costs.

    Args:
      mission: a :class:`~borinot_jax.missions.compile.CompiledMission`. xs_ref (M+1, nx),
        us_ref (M, nu): its (trimmed) solution, the warm start beyond the plan.
      horizon, dt [s], iterations: N nodes of dt, solver iterations per tick.
      alpha [1/s], beta: the time weighting.

    alpha = 7, beta = 1 are eagle-mpc's hexacopter370 MPC settings (Borinot's propulsion).
    With its code default alpha = 20 the task costs of a 2 s leg stay negligible until
    ~0.2 s before the task (the robot arrives late); alpha = 3 made the 5 m sagittal legs
    unstable with one iteration per tick. A 0.7 s horizon that cannot see the task is the
    formulation's limit: prefer Rail-MPC for long legs.
    """
    free_flight_only(mission, "weighted_mpc")
    model = mission.model
    dtype = model.dtype
    cfg = MPCConfig(ControllerKind.WEIGHTED, horizon, iterations, dt, mission.spec.integrator)
    running, terminal = weighted_stacks(mission)
    tables = mission.stage_tables()
    sl = tables.slices
    keep = np.concatenate([np.arange(sl[n].start, sl[n].stop) for n in terminal.names] or [np.zeros(0, int)])
    a = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    params = WeightedParams(
        reference=make_reference(model, xs_ref, us_ref, mission.spec.dt, mission.u_hover), **actuator_bounds(model),
        stages=StageSchedule.of(tables, dtype), refs={k: a(v) for k, v in tables.refs.items()},
        weights=a(tables.weights), lb=a(tables.lb), ub=a(tables.ub), task_mask=jnp.asarray(tables.task_mask),
        terminal_slots=jnp.asarray(keep, jnp.int32), alpha=a(alpha), beta=a(beta))
    return MPC(cfg, template_problem(model, cfg, running, terminal, xs_ref[0]), params, np.asarray(mission.u_hover))
