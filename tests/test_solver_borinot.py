"""Box-FDDP on Borinot: the bench_sagittal mission against Crocoddyl's SolverBoxFDDP, and
gradients through the solver with respect to robot parameters."""

import crocoddyl
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from borinot_jax import dynamics as bd
from borinot_jax import solvers
from borinot_jax.costs import CostStack, TermValues, make_residual
from borinot_jax.problem import assemble_problem
from .crocoddyl_reference import bench_sagittal


@pytest.fixture(scope="module")
def bench_solutions(borinot_desc, borinot):
    """(problem, ours with Crocoddyl's gain rule, Crocoddyl, its convergence, ours with the default rule)."""
    problem, xs0, us0 = bench_sagittal.ours(borinot)
    ours = solvers.solve(problem, solvers.BoxFDDP(max_iter=200, bound_feedback="keep"), xs0, us0)
    default = solvers.solve(problem, solvers.BoxFDDP(max_iter=200), xs0, us0)
    cp, cxs, cus = bench_sagittal.crocoddyl_problem(borinot_desc, np.asarray(us0[0]))
    croc = crocoddyl.SolverBoxFDDP(cp)
    converged = croc.solve(cxs, cus, 200, False)
    return problem, ours, croc, converged, default


def test_bench_sagittal_same_optimum_as_crocoddyl(bench_solutions):
    """Crocoddyl's algorithm (``bound_feedback="keep"``): its optimum, iterate for iterate."""
    problem, ours, croc, croc_converged, _ = bench_solutions
    assert problem.horizon == 255
    assert croc_converged and int(ours.status) == solvers.Status.CONVERGED
    assert abs(float(ours.cost) - croc.cost) <= 1e-6 * croc.cost
    dx = jax.vmap(bd.difference)(jnp.asarray(np.array(croc.xs)), ours.xs)
    assert float(jnp.max(jnp.abs(dx))) < 1e-6
    assert float(np.max(np.abs(np.array(croc.us) - np.asarray(ours.us)))) < 1e-5
    assert abs(int(ours.iterations) - (croc.iter + 1)) <= 1  # Crocoddyl's iter is 0-based


def test_bench_sagittal_default_gain_rule_reaches_crocoddyls_cost(bench_solutions):
    """The default rule (no feedback on free controls sitting on their bound) parts from
    Crocoddyl's path where thrusts touch their bounds, and stops at Crocoddyl's cost to the
    stop tolerance's resolution (measured: 2.4e-7 lower, 1e-3 apart in the state, the same 14
    iterations)."""
    problem, _, croc, croc_converged, default = bench_solutions
    assert croc_converged and int(default.status) == solvers.Status.CONVERGED
    assert abs(float(default.cost) - croc.cost) <= 1e-6 * croc.cost, (float(default.cost), croc.cost)
    assert abs(int(default.iterations) - (croc.iter + 1)) <= 1


def test_bench_sagittal_solution_is_physical(bench_solutions, borinot):
    problem, ours, _, _, _ = bench_solutions
    us = np.asarray(ours.us)
    assert np.all(us >= np.asarray(problem.u_lb) - 1e-12) and np.all(us <= np.asarray(problem.u_ub) + 1e-12)
    xs = np.asarray(ours.xs)
    k_hold = int(2.3 / 0.02)  # middle of the hold stage: at the waypoint
    np.testing.assert_allclose(xs[k_hold, :3], [5.0, 0.0, 0.0], atol=0.05)
    np.testing.assert_allclose(xs[-1, :3], [0.0, 0.0, 0.0], atol=0.05)
    assert float(ours.gap) < 1e-10


def tail_problem(model, padding: int = 0):
    """A 12-node lift-and-reach problem whose optimum depends on every limb parameter;
    ``padding`` appends that many zero-duration, cost-free nodes (a mission's bucket padding)."""
    x0 = np.asarray(bd.zero_state(model.nj))
    u_hover = np.asarray(bd.hover_controls(model, jnp.asarray(x0)))
    base, ee = model.frame_id("borinot__base_link"), model.frame_id("flying_arm_2__ee")
    running = CostStack(("reg_state", "reg_control"), (make_residual("state"), make_residual("control")))
    terminal = CostStack(("base", "base_velocity", "ee"),
                         (make_residual("frame_placement", base), make_residual("frame_velocity", base), make_residual("frame_translation", ee)),
                         terminal=True)
    N = 12
    values = [dict(reg_state=TermValues(1.0, x0), reg_control=TermValues(0.1, u_hover)) for _ in range(N)]
    terminal_values = dict(base=TermValues(100.0, np.array([0.3, 0.1, 0.2, 0, 0, 0, 1.0])),
                           base_velocity=TermValues(10.0, np.zeros(6)), ee=TermValues(10.0, np.array([0.45, 0.05, -0.05])))
    values += [{}] * padding
    problem = assemble_problem(model, x0, [0.05] * N + [0.0] * padding, running, values, terminal, terminal_values)
    N += padding
    return problem, np.tile(x0, (N + 1, 1)), np.tile(u_hover, (N, 1))


SOLVER = solvers.BoxFDDP(max_iter=500, th_stop=5e-14)  # tight: the FD reference needs it

LEAVES = [
    ("tail mass", lambda m: m.body_mass[2], lambda m, v: m.replace(body_mass=m.body_mass.at[2].set(v))),
    ("link-1 length", lambda m: m.joint_translation[2, 1], lambda m, v: m.replace(joint_translation=m.joint_translation.at[2, 1].set(v))),
    ("rotor moment ratio", lambda m: m.rotor_moment_ratio[3], lambda m, v: m.replace(rotor_moment_ratio=m.rotor_moment_ratio.at[3].set(v))),
]


@pytest.fixture(scope="module")
def tail_gradient(borinot):
    problem, xs0, us0 = tail_problem(borinot)

    def loss(pb):
        sol = solvers.solve(pb, SOLVER, xs0, us0)
        return jnp.sum(sol.xs[:, 7]) + 10.0 * sol.xs[-1, 0] + 0.01 * jnp.sum(sol.us[:, :6] ** 2)

    sol = solvers.solve(problem, SOLVER, xs0, us0)
    return problem, sol, jax.grad(loss)(problem), jax.jit(loss)


@pytest.mark.parametrize("name,get,set_", LEAVES, ids=[leaf[0] for leaf in LEAVES])
def test_gradient_wrt_robot_parameters_through_the_solver(tail_gradient, name, get, set_):
    problem, sol, grad, loss = tail_gradient
    assert int(sol.status) == solvers.Status.CONVERGED
    v = float(get(problem.params))
    eps = 1e-6 * max(1.0, abs(v))
    plus = problem.replace(params=set_(problem.params, v + eps))
    minus = problem.replace(params=set_(problem.params, v - eps))
    fd = float((loss(plus) - loss(minus)) / (2 * eps))
    g = float(get(grad.params))
    assert abs(g - fd) <= 1e-4 * max(1.0, abs(fd)), f"{name}: implicit {g:.8e} vs FD {fd:.8e}"
    assert abs(fd) > 1e-6, f"{name}: the loss should depend on it"


def test_gradient_through_a_padded_horizon_equals_the_unpadded_one(borinot, tail_gradient):
    """Zero-duration padding nodes (missions' horizon buckets) change neither the optimum nor
    its gradient; their controls act on nothing, which once made the adjoint's Quu singular."""
    _, _, grad, _ = tail_gradient
    problem, xs0, us0 = tail_problem(borinot, padding=4)

    def loss(pb):  # the same loss as tail_gradient's, on the first 12 nodes and the end state
        sol = solvers.solve(pb, SOLVER, xs0, us0)
        return jnp.sum(sol.xs[:13, 7]) + 10.0 * sol.xs[-1, 0] + 0.01 * jnp.sum(sol.us[:12, :6] ** 2)

    padded = jax.grad(loss)(problem)
    for name, get, _ in LEAVES:
        g, g_ref = float(get(padded.params)), float(get(grad.params))
        assert np.isfinite(g), name
        assert abs(g - g_ref) <= 1e-6 * max(1.0, abs(g_ref)), f"{name}: padded {g:.8e} vs {g_ref:.8e}"


def test_padding_takes_the_unpadded_iterates_on_the_robot(borinot, tail_gradient):
    """On the state manifold too: a padded horizon converges along the unpadded path."""
    _, sol, _, _ = tail_gradient
    problem, xs0, us0 = tail_problem(borinot, padding=4)
    padded = solvers.solve(problem, SOLVER, xs0, us0)
    n = int(sol.iterations)
    assert int(padded.iterations) == n and int(padded.status) == int(sol.status)
    for field in ("cost", "stop", "reg"):  # round-off only (the quaternion's renormalisation at each step)
        ref = np.asarray(getattr(sol.log, field)[:n])
        np.testing.assert_allclose(getattr(padded.log, field)[:n], ref, rtol=1e-9, atol=1e-12 * abs(ref[0]), err_msg=field)
    np.testing.assert_allclose(padded.xs[:13], sol.xs, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(padded.us[:12], sol.us, rtol=1e-9, atol=1e-12)
