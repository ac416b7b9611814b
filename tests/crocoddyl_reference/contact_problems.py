"""Contact problems on Borinot built twice: with our cost library and contact dynamics
(``problem.ContactDynamics``), and with Crocoddyl's own contact, impulse, residual and
activation classes (only the robot description and the numbers below are shared). Used by
``tests/test_contact_solver.py`` and ``benchmarks/bench_contact.py``.

- **perch** (``schedule = [1] * N``): the end effector held at the point where it starts
  (world-aligned point contact, Baumgarte velocity gain 20 /s) while the base is asked to move
  5 cm forward and 10 cm up (terminal base-translation cost 1000), state regularisation 1 to
  x0 (arm at (0.6, -1.0) rad), control regularisation 0.01 to the free hover controls, dt 20 ms,
  semi-implicit Euler, the robot's actuator bounds;
- **touch-down**: a schedule with free nodes, then an impact (our zero-duration node whose
  step ends with the impact map = Crocoddyl's ``ActionModelImpulseFwdDynamics`` node), then
  contact nodes;
- ``force_costs=True``: on the contact nodes, a contact-force term (weight 1 to the push
  ``F_PUSH`` [N], world) and a friction cone (weight 100: mu 0.5 inner 4-facet pyramid
  about ``NORMAL``, normal force >= 1 N) as Crocoddyl's ``ResidualModelContactForce`` and
  ``ResidualModelContactFrictionCone`` with its quadratic-barrier activation.
"""

import crocoddyl
import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin

from borinot_jax import dynamics as bd
from borinot_jax import solvers
from borinot_jax.costs import CostStack, TermValues, make_residual
from borinot_jax.costs.residuals.contact import surface_rotation
from borinot_jax.dynamics import contact as bc
from borinot_jax.problem import ContactDynamics, assemble_problem

from . import crocoddyl_models as cm

EE = "flying_arm_2__ee"
DT = 0.02
GAINS = (0.0, 20.0)  # Baumgarte: velocity term only (the reference is where the EE starts)
BASE = "borinot__base_link"
W_STATE, W_CONTROL, W_BASE = 1.0, 0.01, 1000.0
W_FORCE, W_CONE, F_PUSH, NORMAL, MU, MIN_NORMAL = 1.0, 100.0, np.array([0.5, 0.0, 3.0]), np.array([0.0, 0.3, 1.0]), 0.5, 1.0


def start_and_target(model):
    """x0 (the arm reaching forward and down) and the base's target position [m]."""
    x0 = np.array(bd.zero_state(model.nj))
    x0[7:9] = [0.6, -1.0]
    return x0, x0[:3] + np.array([0.05, 0.0, 0.10])


def ours(model, schedule, x0, target, impact_at=None, force_costs=False):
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
    names, residuals = ("reg_state", "reg_control"), (make_residual("state"), make_residual("control"))
    if force_costs:
        fid = model.frame_id(EE)
        names += ("force", "cone")
        residuals += (make_residual("contact_force", fid, contacts), make_residual("friction_cone", fid, contacts))
    running = CostStack(names, residuals)
    base = make_residual("frame_translation", model.frame_id(BASE))
    terminal = CostStack(("reg_state", "base"), (make_residual("state"), base), terminal=True)
    values = [dict(reg_state=TermValues(W_STATE, x0), reg_control=TermValues(W_CONTROL, u_h)) for _ in range(N)]
    if force_costs:
        lb = np.r_[np.full(4, -np.inf), MIN_NORMAL]
        ub = np.r_[np.zeros(4), np.inf]
        cone_own = np.r_[MU * np.cos(np.pi / 4), surface_rotation(NORMAL).ravel()]
        for k, held in enumerate(schedule):
            if held:
                state = jax.tree_util.tree_map(lambda a, k=k: np.asarray(a)[k], modes.state)
                values[k]["force"] = TermValues(W_FORCE, residuals[2].with_contact_state(F_PUSH, state))
                values[k]["cone"] = TermValues(W_CONE, residuals[3].with_contact_state(cone_own, state), lb=lb, ub=ub)
    terminal_values = dict(reg_state=TermValues(W_STATE, x0), base=TermValues(W_BASE, target))
    dt = np.full(N, DT)
    if impact_at is not None:
        dt[impact_at] = 0.0
    problem = assemble_problem(model, x0, dt, running, values, terminal, terminal_values,
                               dynamics=ContactDynamics(contacts, impacts=impact_at is not None), modes=modes)
    return problem, p_ee, u_h


def crocoddyl_problem(desc, schedule, x0, target, p_ee, u_h, impact_at=None, force_costs=False):
    state, actuation = cm.state_and_actuation(desc)
    fid = desc.pin_model.getFrameId(EE)
    lb, ub = cm.control_bounds(desc)

    def costs(terminal, held=False):
        c = crocoddyl.CostModelSum(state, actuation.nu)
        if force_costs and held and not terminal:
            force = crocoddyl.ResidualModelContactForce(state, fid, pin.Force(np.r_[F_PUSH, np.zeros(3)]), 3, actuation.nu)
            c.addCost("force", crocoddyl.CostModelResidual(state, force), W_FORCE)
            cone = crocoddyl.FrictionCone(surface_rotation(NORMAL), MU, 4, True, MIN_NORMAL)
            barrier = crocoddyl.ActivationModelQuadraticBarrier(crocoddyl.ActivationBounds(cone.lb, cone.ub))
            residual = crocoddyl.ResidualModelContactFrictionCone(state, fid, cone, actuation.nu)
            c.addCost("cone", crocoddyl.CostModelResidual(state, barrier, residual), W_CONE)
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
        # enable_force: Crocoddyl's residuals of the contact force need its force derivatives
        dam = crocoddyl.DifferentialActionModelContactFwdDynamics(state, actuation, contact_set(held), costs(False, held),
                                                                  0.0, force_costs)
        iam = crocoddyl.IntegratedActionModelEuler(dam, DT)
        iam.u_lb, iam.u_ub = lb, ub
        models.append(iam)
    dam_T = crocoddyl.DifferentialActionModelContactFwdDynamics(state, actuation, contact_set(schedule[-1]),
                                                                costs(True))
    terminal = crocoddyl.IntegratedActionModelEuler(dam_T, 0.0)
    return crocoddyl.ShootingProblem(x0, models, terminal)


def solve_both(borinot_desc, borinot, schedule, impact_at=None, max_iter=200, force_costs=False,
               bound_feedback="keep"):
    """Ours and Crocoddyl's ``SolverBoxFDDP`` from the same cold start; ours with Crocoddyl's gain
    rule by default (``keep``: the same algorithm, iterate for iterate)."""
    x0, target = start_and_target(borinot)
    problem, p_ee, u_h = ours(borinot, schedule, x0, target, impact_at, force_costs)
    N = len(schedule)
    xs0 = jnp.tile(jnp.asarray(x0), (N + 1, 1))
    us0 = jnp.tile(jnp.asarray(u_h), (N, 1))
    sol = solvers.solve(problem, solvers.BoxFDDP(max_iter=max_iter, bound_feedback=bound_feedback), xs0, us0)
    cp = crocoddyl_problem(borinot_desc, schedule, x0, target, p_ee, u_h, impact_at, force_costs)
    croc = crocoddyl.SolverBoxFDDP(cp)
    us_c = [np.zeros(0) if k == impact_at else u_h for k in range(N)]
    converged = croc.solve([x0] * (N + 1), us_c, max_iter, False)
    return problem, sol, croc, converged, p_ee
