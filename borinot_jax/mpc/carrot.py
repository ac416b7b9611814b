"""Carrot-MPC (eagle-mpc's CarrotMpc): track the reference only where it matters.

Per node at time t_k [s] (ndx tangent, nu controls, nj joints):

- ``carrot``: 1/2 |x_k (-) x_ref(t_k)|^2_Wc at nodes in task stages, at the horizon end (the
  carrot) and after the mission (a tail cost on the final hover); weight 0 elsewhere;
- ``state_reg``: 1/2 |x_k (-) x_ref(t_k)|^2 state_reg_weight. Deliberate fix of eagle-mpc:
  the regularisation pulls toward the reference, not toward the origin;
- ``reg_control``: 1/2 |u_k - u_hover|^2 control_weight;
- ``limits``: a quadratic barrier (weight ``limits_weight``) on the mission's joint limits
  (its ``joint_position`` barrier term, if any).

The terminal node has the carrot (times ``terminal_factor``), state_reg and limits terms.
Which stages are task stages comes from
:meth:`~borinot_jax.missions.compile.CompiledMission.stage_tables`.
"""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .._struct import struct
from ..costs import CostData, CostStack, make_residual
from ..dynamics import state as st
from .rail import RAIL_CONTROL_WEIGHT, rail_state_weights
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
class CarrotParams(MPCParams):
    """Traced data of a Carrot-MPC.

    Attributes (besides reference, u_lb, u_ub):
      stages: :class:`~borinot_jax.mpc.tick.StageSchedule` of the mission.
      state_w: (ndx,) carrot weights Wc. terminal_factor: () terminal carrot multiplier.
      reg_weights, reg_lb, reg_ub: (ndx + nu + nj,) weights and bounds of the
        [state_reg | reg_control | limits] components.
      terminal_slots: (2 ndx + nj,) int, the [carrot | state_reg | reg_control | limits]
        components kept at the terminal node (no control).
    """

    stages: StageSchedule
    state_w: jax.Array
    terminal_factor: jax.Array
    reg_weights: jax.Array
    reg_lb: jax.Array
    reg_ub: jax.Array
    terminal_slots: jax.Array

    kind: ClassVar[ControllerKind] = ControllerKind.CARROT

    def node_data(self, cfg, times, ref_samples):
        return carrot_data(cfg, self, times, ref_samples)


def carrot_stacks() -> tuple[CostStack, CostStack]:
    """The (running, terminal) cost structure of a Carrot-MPC."""
    running = CostStack(("carrot", "state_reg", "reg_control", "limits"),
                        (make_residual("state"), make_residual("state"), make_residual("control"), make_residual("joint_position")))
    terminal = CostStack(("carrot", "state_reg", "limits"),
                         (make_residual("state"), make_residual("state"), make_residual("joint_position")), terminal=True)
    return running, terminal


def carrot_data(cfg: MPCConfig, p: CarrotParams, times, ref_samples):
    """Per-node cost data (see the module docstring) at the node times (N+1,)."""
    xr, _ = ref_samples
    s = p.stages.index(times)
    in_task = p.stages.governing[s] == s
    past = times > p.stages.end[-1]
    N, ndx = cfg.horizon, p.state_w.shape[0]
    nu, nj = p.reference.u_hover.shape[0], st.nj_of(xr)
    last = jnp.arange(N + 1) == N
    carrot_on = (in_task | last | past).astype(xr.dtype)
    # the carrot (tracking) weights; the regularization / limits part is the same at every node
    w_track = carrot_on[:, None] * p.state_w[None, :]
    w_reg = jnp.broadcast_to(p.reg_weights, (N, p.reg_weights.shape[0]))
    running = CostData(
        {"carrot": xr[:N], "state_reg": xr[:N], "reg_control": jnp.broadcast_to(p.reference.u_hover, (N, nu)),
         "limits": jnp.zeros((N, nj), xr.dtype)},
        jnp.concatenate([w_track[:N], w_reg], axis=1),
        jnp.concatenate([jnp.zeros((N, ndx)), jnp.broadcast_to(p.reg_lb, w_reg.shape)], axis=1),
        jnp.concatenate([jnp.zeros((N, ndx)), jnp.broadcast_to(p.reg_ub, w_reg.shape)], axis=1),
    )
    keep = p.terminal_slots
    wN = jnp.concatenate([w_track[N] * p.terminal_factor, p.reg_weights])[keep]
    lbN = jnp.concatenate([jnp.zeros(ndx), p.reg_lb])[keep]
    ubN = jnp.concatenate([jnp.zeros(ndx), p.reg_ub])[keep]
    terminal = CostData({"carrot": xr[N], "state_reg": xr[N], "limits": jnp.zeros(nj, xr.dtype)}, wN, lbN, ubN)
    return running, terminal


def _joint_limits(spec, nj: int):
    """(lb, ub) (nj,) of the mission's joint_position barrier (the last one), else infinite."""
    lb, ub = np.full(nj, -np.inf), np.full(nj, np.inf)
    for stage in spec.stages:
        for t in stage.terms:
            if t.kind == "joint_position" and t.lb is not None:
                lb, ub = t.lb, t.ub
    return lb, ub


def carrot_mpc(mission, xs_ref, us_ref, *, horizon: int = 35, dt: float = 0.02, iterations: int = 1,
               carrot_weights=None, state_reg_weight: float = 1.0, control_weight: float = RAIL_CONTROL_WEIGHT,
               limits_weight: float = 100.0, terminal_factor: float = 10.0) -> MPC:
    """Carrot-MPC: track the reference in task stages and at the horizon end.

    Args:
      mission: a :class:`~borinot_jax.missions.compile.CompiledMission`. xs_ref (M+1, nx),
        us_ref (M, nu): its (trimmed) solution, the tracked reference.
      horizon, dt [s], iterations: N nodes of dt, solver iterations per tick.
      carrot_weights: (ndx,) Wc; default the Rail-MPC's :func:`~borinot_jax.mpc.rail.rail_state_weights`.
      state_reg_weight, control_weight, limits_weight: regularisation and joint-limit
        weights. terminal_factor: terminal carrot multiplier.
    """
    free_flight_only(mission, "carrot_mpc")
    model = mission.model
    dtype = model.dtype
    cfg = MPCConfig(ControllerKind.CARROT, horizon, iterations, dt, mission.spec.integrator)
    running, terminal = carrot_stacks()
    ndx, nu, nj = model.ndx, model.nu, model.nj
    if carrot_weights is None:
        carrot_weights = rail_state_weights(nj)
    lb, ub = _joint_limits(mission.spec, nj)
    reg = np.concatenate([state_reg_weight * np.ones(ndx), control_weight * np.ones(nu), limits_weight * np.ones(nj)])
    lbs = np.concatenate([np.zeros(ndx), np.zeros(nu), lb])
    ubs = np.concatenate([np.zeros(ndx), np.zeros(nu), ub])
    keep = np.concatenate([np.arange(ndx), ndx + np.arange(ndx), 2 * ndx + nu + np.arange(nj)])
    a = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    params = CarrotParams(
        reference=make_reference(model, xs_ref, us_ref, mission.spec.dt, mission.u_hover), **actuator_bounds(model),
        stages=StageSchedule.of(mission.stage_tables(), dtype), state_w=a(carrot_weights),
        terminal_factor=a(terminal_factor),
        reg_weights=a(reg), reg_lb=a(lbs), reg_ub=a(ubs), terminal_slots=jnp.asarray(keep, jnp.int32))
    return MPC(cfg, template_problem(model, cfg, running, terminal, xs_ref[0]), params, np.asarray(mission.u_hover))
