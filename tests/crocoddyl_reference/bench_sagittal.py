"""The ``bench_sagittal`` comparison problem, built twice: with our cost library and with
Crocoddyl's own residual/activation classes (independently; only the robot description and
the numbers of the specification are shared).

Specification (issue "Missions", item 5): robot ``borinot``, dt = 0.02 s, semi-implicit
Euler, x0 = hover at the origin (identity attitude, joints 0, zero velocities). Stages
nav_wp [0, 2.0) s, hold_wp [2.0, 2.6), nav_back [2.6, 4.6), hover [4.6, 5.1), terminal node
at 5.1 s (255 running nodes). Costs:

- all nodes: reg_state 0.1 * 1/2 |x (-) x0|^2; limits_state 100 * quadratic barrier on the
  joint angles, bounds +-1.5 rad (joint 1) and +-2.93 rad (joint 2);
- running nodes: reg_control 0.01 * 1/2 |u - u_hover|^2 (u_hover: minimum-norm hover);
- hold_wp, hover and terminal nodes: base placement 2000 * 1/2 |log6(M_ref^-1 M)|^2 with
  M_ref = (I, p), p = (5, 0, 0) m on hold_wp and 0 on hover/terminal; base velocity
  1000 * 1/2 |LOCAL twist|^2.

Bounds: thrusts [0, 16.1] N, torques +-2.5 N m. Cold start xs = x0, us = u_hover.
"""

from __future__ import annotations

import numpy as np

DT = 0.02
STAGES = (("nav_wp", 2.0, None), ("hold_wp", 0.6, (5.0, 0.0, 0.0)), ("nav_back", 2.0, None), ("hover", 0.5, (0.0, 0.0, 0.0)))
JOINT_LIMITS = (1.5, 2.93)
W_STATE, W_LIMITS, W_CONTROL, W_PLACEMENT, W_VELOCITY = 0.1, 100.0, 0.01, 2000.0, 1000.0
BASE_FRAME = "borinot__base_link"


def node_targets(horizon_s: float | None = None) -> list[tuple[float, ...] | None]:
    """Per running node, the base-placement target position (None on navigation nodes)."""
    out = []
    for _, duration, target in STAGES:
        out += [target] * int(round(duration / DT))
    return out


def hover_state_and_controls(model):
    import jax.numpy as jnp

    from borinot_jax import dynamics as bd

    x0 = bd.zero_state(model.nj, model.dtype)
    return x0, bd.hover_controls(model, x0).astype(jnp.float64)


def ours(model, dynamics=None):
    """(Problem, xs_init, us_init) with the borinot_jax cost library."""
    from borinot_jax.costs import CostStack, TermValues, make_residual
    from borinot_jax.problem import assemble_problem

    x0, u_hover = hover_state_and_controls(model)
    x0, u_hover = np.asarray(x0), np.asarray(u_hover)
    base = model.frame_id(BASE_FRAME)
    lim = np.array(JOINT_LIMITS)
    running = CostStack(
        ("reg_state", "limits_state", "reg_control", "base_placement", "base_velocity"),
        (make_residual("state"), make_residual("joint_position"), make_residual("control"),
         make_residual("frame_placement", base), make_residual("frame_velocity", base)),
    )
    terminal = CostStack(
        ("reg_state", "limits_state", "base_placement", "base_velocity"),
        (make_residual("state"), make_residual("joint_position"), make_residual("frame_placement", base), make_residual("frame_velocity", base)),
        terminal=True,
    )
    common = {
        "reg_state": TermValues(W_STATE, x0),
        "limits_state": TermValues(W_LIMITS, np.zeros(2), lb=-lim, ub=lim),
    }

    def task(p):
        return {"base_placement": TermValues(W_PLACEMENT, np.concatenate([p, [0, 0, 0, 1.0]])),
                "base_velocity": TermValues(W_VELOCITY, np.zeros(6))}

    values = []
    for target in node_targets():
        v = dict(common, reg_control=TermValues(W_CONTROL, u_hover))
        if target is not None:
            v.update(task(np.array(target)))
        values.append(v)
    terminal_values = dict(common, **task(np.zeros(3)))
    N = len(values)
    problem = assemble_problem(model, x0, [DT] * N, running, values, terminal, terminal_values, dynamics)
    return problem, np.tile(x0, (N + 1, 1)), np.tile(u_hover, (N, 1))


def crocoddyl_problem(desc, u_hover):
    """(crocoddyl.ShootingProblem, xs_init, us_init), built with Crocoddyl's classes."""
    import crocoddyl
    import pinocchio as pin

    from .crocoddyl_models import shooting_problem, state_and_actuation

    state, actuation = state_and_actuation(desc)
    nu, ndx = actuation.nu, state.ndx
    x0 = state.zero()
    fid = desc.pin_model.getFrameId(BASE_FRAME)
    inf = np.inf
    lb = np.full(ndx, -inf)
    ub = np.full(ndx, inf)
    lb[6:8], ub[6:8] = -np.array(JOINT_LIMITS), np.array(JOINT_LIMITS)

    def common():
        return [
            ("reg_state", crocoddyl.ResidualModelState(state, x0, nu), crocoddyl.ActivationModelQuad(ndx), W_STATE),
            ("limits_state", crocoddyl.ResidualModelState(state, x0, nu),
             crocoddyl.ActivationModelQuadraticBarrier(crocoddyl.ActivationBounds(lb, ub)), W_LIMITS),
        ]

    def task(p):
        return [
            ("base_placement", crocoddyl.ResidualModelFramePlacement(state, fid, pin.SE3(np.eye(3), np.array(p, float)), nu),
             crocoddyl.ActivationModelQuad(6), W_PLACEMENT),
            ("base_velocity", crocoddyl.ResidualModelFrameVelocity(state, fid, pin.Motion.Zero(), pin.LOCAL, nu),
             crocoddyl.ActivationModelQuad(6), W_VELOCITY),
        ]

    running = []
    for target in node_targets():
        terms = common() + [("reg_control", crocoddyl.ResidualModelControl(state, np.asarray(u_hover, float)),
                             crocoddyl.ActivationModelQuad(nu), W_CONTROL)]
        if target is not None:
            terms += task(target)
        running.append(terms)
    problem, _, _ = shooting_problem(desc, x0, [DT] * len(running), running, common() + task((0.0, 0.0, 0.0)))
    N = len(running)
    return problem, [x0.copy() for _ in range(N + 1)], [np.asarray(u_hover, float).copy() for _ in range(N)]
