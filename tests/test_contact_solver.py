"""Box-FDDP through rigid contacts (problem.ContactDynamics) against Crocoddyl's SolverBoxFDDP.

Two problems on Borinot, built twice (our cost library and contact dynamics; Crocoddyl's
``DifferentialActionModelContactFwdDynamics`` + ``ContactModel3D`` and, for the touch-down,
``ActionModelImpulseFwdDynamics``), solved from the same cold start:

- **perch**: the end effector held at a point (world-aligned point contact with Baumgarte
  terms) while the base moves 10 cm up and 5 cm forward;
- **touch-down**: free flight, an impact of the end effector (our zero-duration node with
  impact rows = Crocoddyl's impulse node), then the point held.
"""

import crocoddyl
import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest

from borinot_jax import dynamics as bd
from borinot_jax import solvers
from borinot_jax.costs import CostStack, TermValues, make_residual
from borinot_jax.dynamics import contact as bc
from borinot_jax.problem import ContactDynamics, assemble_problem, gaps

from .crocoddyl_reference import crocoddyl_models as cm

EE = "flying_arm_2__ee"
DT = 0.02
GAINS = (0.0, 20.0)  # Baumgarte: velocity term only (the reference is where the EE starts)
BASE = "borinot__base_link"
W_STATE, W_CONTROL, W_BASE = 1.0, 0.01, 1000.0


def start_and_target(model):
    """x0 (the arm reaching forward and down) and the base's target position [m]."""
    x0 = np.array(bd.zero_state(model.nj))
    x0[7:9] = [0.6, -1.0]
    return x0, x0[:3] + np.array([0.05, 0.0, 0.10])


def ours(model, schedule, x0, target, impact_at=None):
    """schedule: (N,) 1 where the EE contact holds; impact_at: the zero-duration node whose
    step ends with the touch-down impact (None: no impacts)."""
    N = len(schedule)
    contacts = bc.ContactModel.of(model, (EE, "point", "world"))
    p_ee = np.asarray(bd.frame_placement(model, jnp.asarray(x0[:9]), model.frame_id(EE))[1])
    impact = np.zeros((N, 3))
    if impact_at is not None:
        impact[impact_at] = 1.0
    modes = bc.contact_modes(contacts, np.asarray(schedule, float)[:, None], position=p_ee, gains=GAINS, impact=impact)
    u_h = np.asarray(bd.hover_controls(model, jnp.asarray(x0)))
    running = CostStack(("reg_state", "reg_control"), (make_residual("state"), make_residual("control")))
    base = make_residual("frame_translation", model.frame_id(BASE))
    terminal = CostStack(("reg_state", "base"), (make_residual("state"), base), terminal=True)
    values = [dict(reg_state=TermValues(W_STATE, x0), reg_control=TermValues(W_CONTROL, u_h)) for _ in range(N)]
    terminal_values = dict(reg_state=TermValues(W_STATE, x0), base=TermValues(W_BASE, target))
    dt = np.full(N, DT)
    if impact_at is not None:
        dt[impact_at] = 0.0
    problem = assemble_problem(model, x0, dt, running, values, terminal, terminal_values,
                               dynamics=ContactDynamics(contacts, impacts=impact_at is not None), modes=modes)
    return problem, p_ee, u_h


def crocoddyl_problem(desc, schedule, x0, target, p_ee, u_h, impact_at=None):
    state, actuation = cm.state_and_actuation(desc)
    fid = desc.pin_model.getFrameId(EE)
    lb, ub = cm.control_bounds(desc)

    def costs(terminal):
        c = crocoddyl.CostModelSum(state, actuation.nu)
        reg_state = crocoddyl.ResidualModelState(state, x0, actuation.nu)
        c.addCost("reg_state", crocoddyl.CostModelResidual(state, reg_state), W_STATE)
        if terminal:
            base = crocoddyl.ResidualModelFrameTranslation(state, desc.pin_model.getFrameId(BASE), target, actuation.nu)
            c.addCost("base", crocoddyl.CostModelResidual(state, base), W_BASE)
        else:
            reg_control = crocoddyl.ResidualModelControl(state, u_h)
            c.addCost("reg_control", crocoddyl.CostModelResidual(state, reg_control), W_CONTROL)
        return c

    def contact_set(held):
        contacts = crocoddyl.ContactModelMultiple(state, actuation.nu)
        if held:
            contacts.addContact("ee", crocoddyl.ContactModel3D(state, fid, p_ee, pin.LOCAL_WORLD_ALIGNED, actuation.nu,
                                                               np.array(GAINS)))
        return contacts

    models = []
    for k, held in enumerate(schedule):
        if k == impact_at:
            impulses = crocoddyl.ImpulseModelMultiple(state)
            impulses.addImpulse("ee", crocoddyl.ImpulseModel3D(state, fid, pin.LOCAL_WORLD_ALIGNED))
            models.append(crocoddyl.ActionModelImpulseFwdDynamics(state, impulses, crocoddyl.CostModelSum(state, 0)))
            continue
        dam = crocoddyl.DifferentialActionModelContactFwdDynamics(state, actuation, contact_set(held), costs(False))
        iam = crocoddyl.IntegratedActionModelEuler(dam, DT)
        iam.u_lb, iam.u_ub = lb, ub
        models.append(iam)
    dam_T = crocoddyl.DifferentialActionModelContactFwdDynamics(state, actuation, contact_set(schedule[-1]),
                                                                costs(True))
    terminal = crocoddyl.IntegratedActionModelEuler(dam_T, 0.0)
    return crocoddyl.ShootingProblem(x0, models, terminal)


def solve_both(borinot_desc, borinot, schedule, impact_at=None):
    x0, target = start_and_target(borinot)
    problem, p_ee, u_h = ours(borinot, schedule, x0, target, impact_at)
    N = len(schedule)
    xs0 = jnp.tile(jnp.asarray(x0), (N + 1, 1))
    us0 = jnp.tile(jnp.asarray(u_h), (N, 1))
    sol = solvers.solve(problem, solvers.BoxFDDP(max_iter=200), xs0, us0)
    cp = crocoddyl_problem(borinot_desc, schedule, x0, target, p_ee, u_h, impact_at)
    croc = crocoddyl.SolverBoxFDDP(cp)
    us_c = [np.zeros(0) if k == impact_at else u_h for k in range(N)]
    converged = croc.solve([x0] * (N + 1), us_c, 200, False)
    return problem, sol, croc, converged, p_ee


def _compare(problem, sol, croc, converged, skip_u=()):
    assert converged and int(sol.status) == solvers.Status.CONVERGED
    assert abs(float(sol.cost) - croc.cost) <= 1e-6 * croc.cost
    dx = jax.vmap(bd.difference)(jnp.asarray(np.array(croc.xs)), sol.xs)
    assert float(jnp.max(jnp.abs(dx))) < 1e-6
    us_c = [u for k, u in enumerate(croc.us) if k not in skip_u]
    us = np.delete(np.asarray(sol.us), list(skip_u), axis=0)
    assert np.max(np.abs(np.array(us_c) - us)) < 1e-5
    assert float(jnp.max(jnp.abs(gaps(problem, sol.xs, sol.us)))) < 1e-9


@pytest.fixture(scope="module")
def perch(borinot_desc, borinot):
    return solve_both(borinot_desc, borinot, [1] * 30)


def test_holding_the_end_effector_same_optimum_as_crocoddyl(perch, borinot):
    problem, sol, croc, converged, p_ee = perch
    _compare(problem, sol, croc, converged)
    # the point stays where it was held (to the drift the velocity-only Baumgarte term leaves),
    # while the base moved toward its target
    ee = jax.vmap(lambda x: bd.frame_placement(borinot, x[:9], borinot.frame_id(EE))[1])(sol.xs)
    assert float(jnp.max(jnp.linalg.norm(ee - p_ee, axis=1))) < 1e-3
    x0, target = start_and_target(borinot)
    assert np.linalg.norm(np.asarray(sol.xs[-1, :3]) - target) < 0.5 * np.linalg.norm(x0[:3] - target)


def test_a_touch_down_with_an_impact_same_optimum_as_crocoddyl(borinot_desc, borinot):
    """10 nodes of flight, the impulse node, 15 nodes of contact (the EE starts on the point,
    so the flight leaves it and the contact brings it back: the impact matters)."""
    schedule = [0] * 10 + [0] + [1] * 15
    problem, sol, croc, converged, _ = solve_both(borinot_desc, borinot, schedule, impact_at=10)
    _compare(problem, sol, croc, converged, skip_u=(10,))
    # after the impact the held point does not move
    J = bc.contact_jacobian(borinot, problem.dynamics.contacts, sol.xs[11, :9])
    assert float(jnp.max(jnp.abs(J @ sol.xs[11, 9:]))) < 1e-9
