"""Box-FDDP through rigid contacts (problem.ContactDynamics) against Crocoddyl's SolverBoxFDDP,
on the problems of ``tests/crocoddyl_reference/contact_problems.py`` (a held end effector;
flight, impact, contact), solved from the same cold start."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from borinot_jax import dynamics as bd
from borinot_jax import solvers
from borinot_jax.dynamics import contact as bc
from borinot_jax.problem import ContactDynamics, gaps

from .crocoddyl_reference.contact_problems import EE, ours, solve_both, start_and_target


def _compare(problem, sol, croc, converged, skip_u=(), x_tol=1e-6, u_tol=1e-5):
    assert converged and int(sol.status) == solvers.Status.CONVERGED
    assert abs(float(sol.cost) - croc.cost) <= 1e-6 * croc.cost
    dx = jax.vmap(bd.difference)(jnp.asarray(np.array(croc.xs)), sol.xs)
    us_c = [u for k, u in enumerate(croc.us) if k not in skip_u]
    us = np.delete(np.asarray(sol.us), list(skip_u), axis=0)
    print(f"max |dx| {float(jnp.max(jnp.abs(dx))):.2e}, max |du| {np.max(np.abs(np.array(us_c) - us)):.2e}")
    assert float(jnp.max(jnp.abs(dx))) < x_tol
    assert np.max(np.abs(np.array(us_c) - us)) < u_tol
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


def test_contact_force_and_friction_cone_costs_same_optimum_as_crocoddyl(borinot_desc, borinot):
    """The held end effector with a pushing force asked of it and its friction cone:
    Crocoddyl's contact-force residual and friction-cone barrier on the same problem."""
    from .crocoddyl_reference.contact_problems import F_PUSH, MIN_NORMAL, MU, NORMAL

    problem, sol, croc, converged, _ = solve_both(borinot_desc, borinot, [1] * 30, force_costs=True)
    # the same cost to 1e-6; the optimum is flat along the cone's facets (the barrier's
    # Gauss-Newton curvature is zero inside): the trajectories agree to 1e-4 (measured: states 7.8e-5, controls 9.9e-5)
    _compare(problem, sol, croc, converged, x_tol=2e-4, u_tol=5e-4)
    f = jax.vmap(lambda x, u, s: bc.contact_forces(borinot, problem.dynamics.contacts, s, x, u))(
        sol.xs[:-1], sol.us, problem.modes.state)
    n = NORMAL / np.linalg.norm(NORMAL)
    fn = np.asarray(f) @ n
    ft = np.linalg.norm(np.asarray(f) - fn[:, None] * n, axis=1)
    assert np.all(fn >= MIN_NORMAL - 0.05) and np.all(ft <= MU * fn + 0.05)  # inside the cone, to its barrier's slack
    assert np.linalg.norm(np.asarray(f).mean(0) - F_PUSH) < 1.0  # near the asked push


def test_a_touch_down_with_an_impact_same_optimum_as_crocoddyl(borinot_desc, borinot):
    """10 nodes of flight, the impulse node, 15 nodes of contact (the EE starts on the point,
    so the flight leaves it and the contact brings it back: the impact matters)."""
    schedule = [0] * 10 + [0] + [1] * 15
    problem, sol, croc, converged, _ = solve_both(borinot_desc, borinot, schedule, impact_at=10)
    _compare(problem, sol, croc, converged, skip_u=(10,))
    # after the impact the held point does not move
    J = bc.contact_jacobian(borinot, problem.dynamics.contacts, sol.xs[11, :9])
    assert float(jnp.max(jnp.abs(J @ sol.xs[11, 9:]))) < 1e-9


TRACES = [0]


class CountingContactDynamics(ContactDynamics):
    """ContactDynamics that counts how often its step Jacobians are traced."""

    def step_jacobians(self, params, x, u, dt, mode):
        TRACES[0] += 1
        return super().step_jacobians(params, x, u, dt, mode)


def test_a_new_contact_schedule_reference_or_gain_does_not_recompile(borinot):
    """The contact schedule, references, Baumgarte gains and restitution are data."""
    x0, target = start_and_target(borinot)
    problem, p_ee, u_h = ours(borinot, [1] * 12, x0, target)
    problem = problem.replace(dynamics=CountingContactDynamics(problem.dynamics.contacts))
    s = solvers.BoxFDDP(max_iter=3)
    xs0, us0 = jnp.tile(jnp.asarray(x0), (13, 1)), jnp.tile(jnp.asarray(u_h), (12, 1))
    solvers.solve(problem, s, xs0, us0)
    first = TRACES[0]
    assert first > 0
    contacts = problem.dynamics.contacts
    late = np.r_[np.zeros(4), np.ones(8)][:, None]
    for modes in (bc.contact_modes(contacts, late, position=p_ee, impact=np.zeros((12, 3))),
                  bc.contact_modes(contacts, np.ones((12, 1)), position=p_ee + 0.01, gains=(50.0, 10.0)),
                  bc.contact_modes(contacts, np.zeros((12, 1)), restitution=0.5)):
        sol = solvers.solve(problem.replace(modes=modes), s, xs0, us0)
        assert np.all(np.isfinite(np.asarray(sol.xs)))
    assert TRACES[0] == first
