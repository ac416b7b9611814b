"""A converged status is checked, not trusted (issue 19 item 2): after the loop the solver
evaluates the final trajectory's dynamic defects and control-bound violation itself and
reports ``INFEASIBLE`` when either exceeds ``th_gap``. These tests doctor final loop states
(a defect, a control outside its box) and check the verdict, and check that honest
solutions (float64 and float32) keep ``CONVERGED`` with the defect actually measured."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from borinot_jax import solvers
from borinot_jax.problem import gaps
from borinot_jax.solvers import Status
from borinot_jax.solvers import fddp as _fddp

from .test_solver_lqr import lqr_problem, pendulum_problem

pytestmark = pytest.mark.timeout(300)


def final_state(problem, solver):
    """The loop state at the end of a solve of ``problem`` (before :func:`fddp.finish`)."""
    xs, us = solvers.default_guess(problem)
    s0 = _fddp.initial_state(problem, solver, xs, us, False)
    loop = jax.jit(lambda p, s: jax.lax.while_loop(lambda s: _fddp.is_running(solver, s),
                                                   lambda s: _fddp.step(p, solver, s), s))
    return loop(problem, s0)


@pytest.fixture(scope="module")
def pendulum_converged():
    problem = pendulum_problem().replace(x0=jnp.array([2.5, 0.0]))  # converges in 21 iterations
    solver = solvers.BoxFDDP(max_iter=200)
    s = final_state(problem, solver)
    assert int(s.status) == Status.CONVERGED and bool(s.is_feasible)
    return problem, solver, s


def test_an_honest_solution_stays_converged_with_its_defects_measured(pendulum_converged):
    problem, solver, s = pendulum_converged
    sol = _fddp.finish(problem, solver, s)
    assert int(sol.status) == Status.CONVERGED
    true_gap = float(jnp.max(jnp.abs(gaps(problem, sol.xs, sol.us))))
    assert float(sol.gap) == pytest.approx(true_gap, abs=1e-15) and true_gap <= 1e-12
    assert float(sol.bound_violation) == 0.0
    assert int(solvers.solve(problem, solver).status) == Status.CONVERGED  # the jitted path agrees


def test_a_defect_left_in_the_final_trajectory_is_not_called_converged(pendulum_converged):
    problem, solver, s = pendulum_converged
    doctored = s.replace(xs=s.xs.at[7, 0].add(1e-6))  # the flags still say feasible and converged
    sol = _fddp.finish(problem, solver, doctored)
    assert int(sol.status) == Status.INFEASIBLE, Status(int(sol.status))
    assert float(sol.gap) == pytest.approx(1e-6, rel=0.05)  # the defects into and out of node 7
    # below th_gap it is rounding, not a defect
    sol = _fddp.finish(problem, solver, s.replace(xs=s.xs.at[7, 0].add(1e-11)))
    assert int(sol.status) == Status.CONVERGED
    # the check is the solver's own: without it the flag is trusted (the MPC ticks' setting)
    sol = _fddp.finish(problem, solver.replace(verify=False), doctored)
    assert int(sol.status) == Status.CONVERGED and float(sol.gap) == 0.0


@pytest.mark.parametrize("make, verdict", [(solvers.BoxFDDP, Status.INFEASIBLE),
                                           (solvers.UnconstrainedFDDP, Status.CONVERGED)])
def test_controls_outside_the_box_are_not_called_converged_by_a_box_solver(make, verdict):
    """A box solver promises the bounds; an unconstrained one reports the violation only."""
    problem = lqr_problem(seed=1, bounds=0.3)
    solver = make(max_iter=30)  # converges at its 20th iteration (a claim at reg 0.1, below reg_recheck)
    s = final_state(problem, solver)
    assert int(s.status) == Status.CONVERGED
    ub = np.asarray(problem.u_ub)
    us = s.us.at[3, 1].set(ub[3, 1] + 0.05)
    # re-roll the states so only the bound is wrong, not the dynamics
    xs = [problem.x0]
    for k in range(problem.horizon):
        xs.append(problem.dynamics.step(problem.params, xs[-1], us[k], problem.dt[k]))
    sol = _fddp.finish(problem, solver, s.replace(xs=jnp.stack(xs), us=us))
    assert float(sol.gap) <= 1e-12
    excess = np.max(np.maximum(np.asarray(problem.u_lb) - np.asarray(us), np.asarray(us) - ub))
    assert excess >= 0.05 - 1e-12  # the box solver's own controls were inside; the unconstrained ones beyond
    assert float(sol.bound_violation) == pytest.approx(excess, rel=1e-12)
    assert int(sol.status) == verdict


def test_float32_solutions_are_not_false_alarms():
    """The rounding allowance (1000 eps (1 + max |x|)) keeps honest float32 solves converged."""
    problem = jax.tree_util.tree_map(lambda a: a.astype(jnp.float32) if jnp.issubdtype(a.dtype, jnp.floating) else a,
                                     pendulum_problem().replace(x0=jnp.array([2.5, 0.0])))
    sol = solvers.solve(problem, solvers.BoxFDDP(max_iter=200, th_stop=1e-4))
    assert sol.xs.dtype == jnp.float32
    assert int(sol.status) == Status.CONVERGED, (Status(int(sol.status)), float(sol.gap))
    assert 0.0 <= float(sol.gap) <= 1e3 * np.finfo(np.float32).eps * (1 + float(jnp.max(jnp.abs(sol.xs))))


def test_a_solve_that_would_not_fit_is_refused_before_compiling(monkeypatch):
    """The estimate (solvers.memory) against the free memory, checked before any trace."""
    import importlib

    from borinot_jax.solvers.memory import InsufficientMemoryError, estimate

    solve_module = importlib.import_module("borinot_jax.solvers.solve")
    problem = lqr_problem(seed=3)
    est = estimate(problem.horizon, 4, 4, 2, problem.x0.dtype)
    assert 10_000 < est.needed < 100_000  # 13 nodes x ~2.6 kB
    before = solve_module._solve_jit._cache_size()
    monkeypatch.setenv("BORINOT_MEMORY_LIMIT_BYTES", str(est.needed // 2))
    with pytest.raises(InsufficientMemoryError, match=r"needs about .* GB \(1 problem\(s\) x 12 nodes"):
        solvers.solve(problem, solvers.BoxFDDP(max_iter=3))
    batch = solvers.stack_problems([problem] * 4)
    with pytest.raises(InsufficientMemoryError, match=r"4 problem\(s\)"):
        solvers.solve_batch(batch, solvers.BoxFDDP(max_iter=3), schedule="fused")
    assert solve_module._solve_jit._cache_size() == before  # nothing was compiled
    monkeypatch.setenv("BORINOT_MEMORY_LIMIT_BYTES", str(est.needed * 2))
    assert int(solvers.solve(problem, solvers.BoxFDDP(max_iter=3)).status) in (Status.CONVERGED, Status.MAX_ITERATIONS)


def test_the_cli_refuses_a_mission_too_large_for_the_memory(tmp_path):
    import os
    import subprocess
    import sys

    env = dict(os.environ, BORINOT_MEMORY_LIMIT_BYTES="1000000", BORINOT_CACHE_DIR=str(tmp_path / "cache"))
    p = subprocess.run([sys.executable, "-m", "borinot_jax.cli", "solve", "hover", "--out", str(tmp_path / "t.npz")],
                       capture_output=True, text=True, env=env, timeout=240)
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert "needs about" in p.stderr and "available on this machine" in p.stderr, p.stderr[-2000:]
    assert "Traceback" not in p.stderr and "compiled in" not in p.stderr
    assert not (tmp_path / "t.npz").exists()


def test_task_distances_measure_frame_targets_with_pinocchio():
    """The command line's missed-target check: the distance of each frame-position target
    from the frame (Pinocchio FK), masked components ignored, worst node of each term."""
    from borinot_jax.missions import load_mission
    from borinot_jax.missions.task_report import task_distances, task_misses

    spec = load_mission("hover")  # base_placement at (0, 0, 1) over the hover stage and at the end
    xs = np.tile(spec.x0, (spec.n_nodes + 1, 1))
    d = {(m.stage, m.term): m for m in task_distances(spec, xs)}
    assert d[("hover", "base_placement")].distance_m == pytest.approx(1.0, abs=1e-12)
    assert d[("terminal", "base_placement")].node == spec.n_nodes
    xs[:, 2] = 1.0 + 0.05 * np.sin(np.arange(len(xs)))  # at the target to 5 cm: not missed
    assert task_misses(spec, xs) == []
    xs[80, 2] = 1.3  # one node of the hover stage 30 cm off: its worst node is reported
    (miss,) = task_misses(spec, xs)
    assert (miss.stage, miss.node) == ("hover", 80) and miss.distance_m == pytest.approx(0.3, abs=1e-9)
    jump = load_mission("jump_70")  # foot_on_ground: z only, the foot standing at z = 0 in x0
    xs = np.tile(jump.x0, (jump.n_nodes + 1, 1))
    xs[:, 0] += 5.0  # 5 m along x: not a target component of the z-only term
    assert all(m.distance_m < 1e-6 for m in task_distances(jump, xs) if m.term == "foot_on_ground")
    assert [m.target_m[:2] for m in task_distances(jump, xs) if m.term == "foot_on_ground"][0] == (None, None)


@pytest.mark.parametrize("which", ["pendulum", "lqr"])
def test_a_stop_under_heavy_damping_is_rechecked_undamped(which):
    """A Levenberg-damped direction is short, so its expected improvement |d0 + d1/2| is small
    far from any optimum (the campaign's false convergence, issue 19: a claim at reg = 1e6
    with 66x Crocoddyl's cost). Started at reg = 1e8, the stop held at the second iteration
    (before the re-check: pendulum cost 682 for an optimum of 627, LQR 79 for 54). The claim
    is re-checked from reg_min, and the solve ends at the undamped start's optimum."""
    assert solvers.BoxFDDP().reg_recheck < 1e8
    problem = pendulum_problem().replace(x0=jnp.array([2.5, 0.0])) if which == "pendulum" else lqr_problem()
    reference = solvers.solve(problem, solvers.BoxFDDP(max_iter=200))
    damped_start = solvers.solve(problem, solvers.BoxFDDP(max_iter=200, reg_init=1e8))
    assert int(reference.status) == int(damped_start.status) == Status.CONVERGED
    assert float(damped_start.cost) == pytest.approx(float(reference.cost), rel=1e-6)
    np.testing.assert_allclose(damped_start.us, reference.us, atol=1e-3 * float(jnp.max(jnp.abs(reference.us))))
    # the stop that ended it was computed with at most reg_recheck: the log's last regularization
    last = int(damped_start.iterations) - 1
    assert float(damped_start.log.reg[last]) <= solvers.BoxFDDP().reg_recheck * (1 + 1e-12)
    assert float(damped_start.log.reg[0]) == 1e8  # it did start damped
