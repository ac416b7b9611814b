"""Solver properties on small Euclidean problems (fast to compile): exactness on LQR,
bounds, infeasible starts, batching, failure codes, adjoints, and no retracing."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from borinot_jax import solvers
from borinot_jax.costs import Cost, CostData
from borinot_jax.problem import EuclideanDynamics, Problem

N, NX, NU = 12, 4, 2


def linear(p, x, u, dt):
    return p["A"] @ x + p["B"] @ u


def pendulum(p, x, u, dt):
    """Damped pendulum on a cart-free pivot: x = (angle, rate), u = torque."""
    th, om = x[0], x[1]
    acc = (u[0] - p["m"] * 9.81 * p["l"] * jnp.sin(th) - p["c"] * om) / (p["m"] * p["l"] ** 2)
    om1 = om + dt * acc
    return jnp.stack([th + dt * om1, om1])


def tracking_residual(p, x, u, refs):
    return jnp.concatenate([x - refs["x"], u])


def terminal_residual(p, x, refs):
    return x - refs["x"]


LINEAR = EuclideanDynamics(linear)
PENDULUM = EuclideanDynamics(pendulum)


def with_cost(p, **changes):
    """The problem with some fields of its cost replaced (running, terminal, residual...)."""
    return p.replace(cost=p.cost.replace(**changes))


def quadratic(n_nodes, nr, w=1.0):
    return jnp.full((n_nodes, nr), w), jnp.zeros((n_nodes, nr)), jnp.zeros((n_nodes, nr))


def lqr_problem(seed=0, bounds=np.inf):
    rng = np.random.default_rng(seed)
    A = np.eye(NX) + 0.2 * rng.normal(size=(NX, NX))
    B = 0.5 * rng.normal(size=(NX, NU))
    w, lb, ub = quadratic(N, NX + NU)
    w = w * jnp.asarray(rng.uniform(0.5, 2.0, NX + NU))
    return Problem(
        x0=jnp.asarray(rng.normal(size=NX)), params={"A": jnp.asarray(A), "B": jnp.asarray(B)}, dt=jnp.ones(N),
        cost=Cost(
            CostData({"x": jnp.asarray(rng.normal(size=(N, NX)))}, w, lb, ub),
            CostData({"x": jnp.asarray(rng.normal(size=NX))}, 5.0 * jnp.ones(NX), jnp.zeros(NX), jnp.zeros(NX)),
            tracking_residual, terminal_residual,
        ),
        u_lb=jnp.full((N, NU), -bounds), u_ub=jnp.full((N, NU), bounds), dynamics=LINEAR,
    )


def pendulum_problem(N_=30):
    w, lb, ub = quadratic(N_, 3)
    w = w * jnp.array([0.1, 0.1, 0.01])
    return Problem(
        x0=jnp.array([0.1, 0.0]), params={"m": jnp.asarray(1.0), "l": jnp.asarray(0.8), "c": jnp.asarray(0.1)},
        dt=jnp.full(N_, 0.05),
        cost=Cost(
            CostData({"x": jnp.tile(jnp.array([np.pi, 0.0]), (N_, 1))}, w, lb, ub),
            CostData({"x": jnp.array([np.pi, 0.0])}, jnp.array([100.0, 10.0]), jnp.zeros(2), jnp.zeros(2)),
            tracking_residual, terminal_residual,
        ),
        u_lb=jnp.full((N_, 1), -4.0), u_ub=jnp.full((N_, 1), 4.0), dynamics=PENDULUM,
    )


def dense_kkt(problem: Problem):
    """Solve the LQR as one equality-constrained QP with a dense KKT system (numpy)."""
    A, B = np.asarray(problem.params["A"]), np.asarray(problem.params["B"])
    w = np.asarray(problem.cost.running.weights)
    xr, xT = np.asarray(problem.cost.running.refs["x"]), np.asarray(problem.cost.terminal.refs["x"])
    wT = np.asarray(problem.cost.terminal.weights)
    nz = (N + 1) * NX + N * NU
    H, g = np.zeros((nz, nz)), np.zeros(nz)
    xi = lambda k: slice(k * NX, (k + 1) * NX)  # noqa: E731
    ui = lambda k: slice((N + 1) * NX + k * NU, (N + 1) * NX + (k + 1) * NU)  # noqa: E731
    for k in range(N):
        H[xi(k), xi(k)] += np.diag(w[k, :NX])
        g[xi(k)] -= w[k, :NX] * xr[k]
        H[ui(k), ui(k)] += np.diag(w[k, NX:])
    H[xi(N), xi(N)] += np.diag(wT)
    g[xi(N)] -= wT * xT
    C = np.zeros(((N + 1) * NX, nz))
    d = np.zeros((N + 1) * NX)
    C[:NX, xi(0)] = np.eye(NX)
    d[:NX] = np.asarray(problem.x0)
    for k in range(N):
        rows = slice((k + 1) * NX, (k + 2) * NX)
        C[rows, xi(k + 1)] = np.eye(NX)
        C[rows, xi(k)] = -A
        C[rows, ui(k)] = -B
    K = np.block([[H, C.T], [C, np.zeros((C.shape[0], C.shape[0]))]])
    z = np.linalg.solve(K, np.concatenate([-g, d]))[:nz]
    xs = np.stack([z[xi(k)] for k in range(N + 1)])
    us = np.stack([z[ui(k)] for k in range(N)])
    return xs, us


@pytest.mark.parametrize("solver", [solvers.BoxFDDP(max_iter=1), solvers.UnconstrainedFDDP(max_iter=1), solvers.DDP(max_iter=1)],
                         ids=["box-fddp", "fddp", "ddp"])
def test_lqr_solved_exactly_in_one_iteration(solver):
    pb = lqr_problem(seed=1)
    xs_ref, us_ref = dense_kkt(pb)
    sol = solvers.solve(pb, solver)  # cold, infeasible start: xs = x0 everywhere
    assert int(sol.iterations) == 1
    np.testing.assert_allclose(sol.xs, xs_ref, atol=1e-10)
    np.testing.assert_allclose(sol.us, us_ref, atol=1e-10)
    assert float(sol.gap) < 1e-12


def test_lqr_converges_and_reports_it():
    sol = solvers.solve(lqr_problem(seed=2), solvers.BoxFDDP())
    assert int(sol.status) == solvers.Status.CONVERGED and bool(sol.feasible)
    assert int(sol.iterations) == 2  # one step, one confirmation (Crocoddyl's behaviour)


@pytest.mark.parametrize("seed", range(4))
def test_box_constraints_never_violated(seed):
    pb = lqr_problem(seed=10 + seed, bounds=0.3)
    sol = solvers.solve(pb, solvers.BoxFDDP(max_iter=100))
    assert int(sol.status) == solvers.Status.CONVERGED
    assert float(jnp.max(jnp.abs(sol.us))) <= 0.3 + 1e-12
    assert float(jnp.max(jnp.abs(sol.us))) >= 0.3 - 1e-9, "the test needs active bounds"
    # the box costs something: the unconstrained optimum is cheaper
    free = pb.replace(u_lb=jnp.full_like(pb.u_lb, -jnp.inf), u_ub=jnp.full_like(pb.u_ub, jnp.inf))
    unconstrained = solvers.solve(free, solvers.UnconstrainedFDDP())
    assert float(sol.cost) >= float(unconstrained.cost) - 1e-9


def test_every_iterate_respects_the_box():
    """Iterate by iterate (one-iteration solves, each warm-started at the previous iterate)."""
    pb = lqr_problem(seed=11, bounds=0.3)
    one = solvers.BoxFDDP(max_iter=1)
    xs, us = solvers.default_guess(pb)
    for _ in range(12):
        sol = solvers.solve(pb, one, xs, us)
        assert float(jnp.max(jnp.abs(sol.us))) <= 0.3 + 1e-12
        xs, us = sol.xs, sol.us
    assert float(jnp.max(jnp.abs(us))) >= 0.3 - 1e-9, "the test needs active bounds"


def test_infeasible_warm_start_closes_its_gaps():
    pb = pendulum_problem()
    rng = np.random.default_rng(3)
    xs0 = jnp.asarray(rng.normal(size=(31, 2)))  # far from any rollout
    us0 = jnp.asarray(rng.uniform(-1, 1, (30, 1)))
    sol = solvers.solve(pb, solvers.BoxFDDP(max_iter=200), xs0, us0)
    assert int(sol.status) == solvers.Status.CONVERGED
    assert float(sol.gap) < 1e-12 and bool(sol.feasible)
    gaps_log = np.asarray(sol.log.gap[: int(sol.iterations)])
    assert gaps_log[0] > 0.1 and gaps_log[-1] == 0.0


def test_nan_in_data_gives_nonfinite_status():
    pb = pendulum_problem()
    bad = pb.replace(x0=pb.x0.at[0].set(jnp.nan))
    sol = solvers.solve(bad, solvers.BoxFDDP())
    assert int(sol.status) == solvers.Status.NONFINITE
    bad_ref = with_cost(pb, terminal=pb.cost.terminal.replace(refs={"x": jnp.array([jnp.nan, 0.0])}))
    assert int(solvers.solve(bad_ref, solvers.BoxFDDP()).status) == solvers.Status.NONFINITE


PENDULUM_X0S = jnp.array([[0.1, 0.0], [0.5, -0.2], [-0.3, 1.0], [1.0, 0.0], [2.5, 0.3], [0.0, 3.0], [-1.5, -2.0]])


@pytest.fixture(scope="module")
def pendulum_singles():
    base = pendulum_problem()
    return [solvers.solve(base.replace(x0=x0), solvers.BoxFDDP(max_iter=100)) for x0 in PENDULUM_X0S]


@pytest.mark.parametrize("schedule, width, chunk, shrink", [
    ("fused", None, 4, None), ("pool", 1, 1, None), ("pool", 3, 2, None), ("auto", None, 4, None),
    ("pool", 7, 3, 2), ("pool", 4, None, 4)])
def test_batched_equals_unbatched(pendulum_singles, schedule, width, chunk, shrink, monkeypatch):
    """Every element of a batch as if solved alone (iterates, cost, iterations, status), for the
    fused vmap and for the pool (one slot, three slots refilled every two iterations; seven
    slots shrinking 7 -> 3 -> 1 as elements finish; four slots straight to one)."""
    from borinot_jax.solvers import pool as _pool

    widths = []
    compact = _pool._compact
    monkeypatch.setattr(_pool, "_compact", lambda pool, width: widths.append(width) or compact(pool, width))
    base = pendulum_problem()
    problems = solvers.stack_problems([base.replace(x0=x0) for x0 in PENDULUM_X0S])
    batched = solvers.solve_batch(problems, solvers.BoxFDDP(max_iter=100), schedule=schedule, pool_width=width, chunk=chunk,
                                  pool_shrink=shrink)
    if shrink:  # the pool did move into narrower widths, each time the busy slots fit
        assert widths and widths == sorted(widths, reverse=True) and widths[-1] == 1, widths
    else:
        assert widths == []
    for i, single in enumerate(pendulum_singles):
        np.testing.assert_allclose(batched.xs[i], single.xs, atol=1e-12)
        np.testing.assert_allclose(batched.us[i], single.us, atol=1e-12)
        np.testing.assert_allclose(batched.cost[i], single.cost, rtol=1e-12)
        np.testing.assert_allclose(batched.log.cost[i], single.log.cost, rtol=1e-12)
        assert int(batched.iterations[i]) == int(single.iterations)
        assert int(batched.status[i]) == int(single.status)
    assert len(set(np.asarray(batched.iterations).tolist())) > 2, "elements should converge independently"


@pytest.mark.parametrize("options, tol", [
    (dict(sweep_unroll=4), 1e-12),
    (dict(branch_free=True), 1e-12),
    (dict(line_search="parallel", qp_fixed=True, branch_free=True, sweep_unroll=5), 1e-9),
    (solvers.GPU_LOOP_FORM, 1e-12),
], ids=["unrolled-sweeps", "branch-free", "sync-free", "gpu-loop-form"])
def test_loop_forms_take_the_same_iterates(pendulum_singles, options, tol):
    """The GPU's loop forms (sweeps unrolled, no branch per node, every step length at once,
    a fixed box-QP count) solve the same problem as the defaults with the same gain rule
    (``GPU_LOOP_FORM`` has Crocoddyl's): same iterations, status and optimum (a fixed box-QP
    count polishes the QP past its 1e-9 gradient stop: 1e-9)."""
    base = pendulum_problem()
    solver = solvers.BoxFDDP(max_iter=100, **options)
    if solver.bound_feedback != solvers.BoxFDDP().bound_feedback:
        reference = solvers.BoxFDDP(max_iter=100, bound_feedback=solver.bound_feedback)
        pendulum_singles = [solvers.solve(base.replace(x0=x0), reference) for x0 in PENDULUM_X0S]
    for x0, single in zip(PENDULUM_X0S, pendulum_singles, strict=True):
        sol = solvers.solve(base.replace(x0=x0), solver)
        assert int(sol.iterations) == int(single.iterations) and int(sol.status) == int(single.status)
        np.testing.assert_allclose(sol.us, single.us, atol=tol)
        np.testing.assert_allclose(sol.cost, single.cost, rtol=tol)
    assert any(float(jnp.max(jnp.abs(s.us))) >= 4.0 - 1e-9 for s in pendulum_singles), "the test needs active bounds"


def test_the_narrower_pool_width_rule():
    from borinot_jax.solvers.pool import narrower_width

    assert narrower_width(1024, 300, 4) == 1024  # 300 busy slots do not fit in 256
    assert narrower_width(1024, 256, 4) == 256
    assert narrower_width(1024, 17, 4) == 64
    assert narrower_width(1024, 1, 4) == 1
    assert narrower_width(7, 3, 2) == 3 and narrower_width(3, 1, 2) == 1 and narrower_width(1, 1, 2) == 1
    problems = solvers.stack_problems([pendulum_problem()] * 2)
    with pytest.raises(ValueError, match="pool_shrink: expected an integer >= 2"):
        solvers.solve_batch(problems, solvers.BoxFDDP(), schedule="pool", pool_width=2, pool_shrink=1)


def test_solver_options_are_checked():
    with pytest.raises(ValueError, match="sweep_unroll"):
        solvers.BoxFDDP(sweep_unroll=0)


def test_the_pool_is_refused_under_a_transformation_and_auto_differentiates():
    base = pendulum_problem()
    problems = solvers.stack_problems([base.replace(x0=x0) for x0 in PENDULUM_X0S[:3]])

    def total_cost(x0s, schedule):
        return jnp.sum(solvers.solve_batch(problems.replace(x0=x0s), solvers.BoxFDDP(), schedule=schedule).cost)

    with pytest.raises(ValueError, match="schedule='fused'"):
        jax.grad(total_cost)(PENDULUM_X0S[:3], "pool")
    g = jax.grad(total_cost)(PENDULUM_X0S[:3], "auto")  # the fused vmap, with the implicit adjoint
    g_fused = jax.grad(total_cost)(PENDULUM_X0S[:3], "fused")
    np.testing.assert_allclose(g, g_fused, rtol=1e-12)
    assert np.all(np.isfinite(g)) and float(jnp.max(jnp.abs(g))) > 0


TRACE_COUNT = [0]


@dataclasses.dataclass(frozen=True)
class CountingResidual:
    """tracking_residual, counting how often it is traced (Python runs only while tracing)."""

    def __call__(self, p, x, u, refs):
        TRACE_COUNT[0] += 1
        return tracking_residual(p, x, u, refs)


def test_no_retrace_when_only_data_changes():
    pb = with_cost(pendulum_problem(), residual=CountingResidual())
    s = solvers.BoxFDDP(max_iter=50)
    solvers.solve(pb, s)
    after_first = TRACE_COUNT[0]
    assert after_first > 0
    solvers.solve(pb.replace(x0=jnp.array([0.4, 0.3])), s)  # new initial state
    solvers.solve(pb.replace(params=dict(pb.params, m=jnp.asarray(1.3))), s)  # new parameters
    solvers.solve(with_cost(pb, running=pb.cost.running.replace(weights=2 * pb.cost.running.weights)), s)  # weights
    solvers.solve(with_cost(pb, terminal=pb.cost.terminal.replace(refs={"x": jnp.array([3.0, 0.1])})), s)  # references
    solvers.solve(pb.replace(dt=pb.dt * 0.9), s)  # time steps
    solvers.solve(pb, s.replace(th_stop=1e-7, reg_init=1e-6))  # tolerances are data too
    solvers.solve(with_cost(pb, residual=CountingResidual()), s)  # an equal (not identical) structure
    assert TRACE_COUNT[0] == after_first
    solvers.solve(pb, s.replace(max_iter=51))  # a structural change does retrace
    assert TRACE_COUNT[0] > after_first


# -- differentiation through the solver ---------------------------------------------------

def pendulum_loss(pb, adjoint):
    sol = solvers.solve(pb, solvers.BoxFDDP(max_iter=200, th_stop=1e-14), adjoint=adjoint)
    return jnp.sum(sol.xs[:, 0] ** 2) + 0.1 * jnp.sum(sol.us ** 2) + sol.cost


PARAM_CASES = [
    ("mass", lambda p: p.params["m"], lambda p, v: p.replace(params=dict(p.params, m=v)), lambda g: g.params["m"]),
    ("length", lambda p: p.params["l"], lambda p, v: p.replace(params=dict(p.params, l=v)), lambda g: g.params["l"]),
    ("x0 angle", lambda p: p.x0[0], lambda p, v: p.replace(x0=p.x0.at[0].set(v)), lambda g: g.x0[0]),
    ("terminal ref", lambda p: p.cost.terminal.refs["x"][0],
     lambda p, v: with_cost(p, terminal=p.cost.terminal.replace(refs={"x": p.cost.terminal.refs["x"].at[0].set(v)})),
     lambda g: g.cost.terminal.refs["x"][0]),
    ("control weight", lambda p: p.cost.running.weights[0, 2],
     lambda p, v: with_cost(p, running=p.cost.running.replace(weights=p.cost.running.weights.at[0, 2].set(v))),
     lambda g: g.cost.running.weights[0, 2]),
]


@pytest.fixture(scope="module")
def pendulum_gradients():
    pb = pendulum_problem()
    implicit = jax.grad(pendulum_loss)(pb, solvers.ImplicitAdjoint())
    unrolled = jax.grad(pendulum_loss)(pb, solvers.UnrolledAdjoint())
    loss = jax.jit(lambda p: pendulum_loss(p, solvers.ImplicitAdjoint()))
    return pb, implicit, unrolled, loss


@pytest.mark.parametrize("name,get,set_,pick", PARAM_CASES, ids=[c[0] for c in PARAM_CASES])
def test_implicit_adjoint_matches_unrolled_and_finite_differences(pendulum_gradients, name, get, set_, pick):
    pb, implicit, unrolled, loss = pendulum_gradients
    v = float(get(pb))
    eps = 1e-6 * max(1.0, abs(v))
    fd = float((loss(set_(pb, v + eps)) - loss(set_(pb, v - eps))) / (2 * eps))
    gi, gu = float(pick(implicit)), float(pick(unrolled))
    assert abs(gi - fd) <= 1e-4 * max(1.0, abs(fd)), f"{name}: implicit {gi} vs FD {fd}"
    assert abs(gi - gu) <= 1e-4 * max(1.0, abs(gu)), f"{name}: implicit {gi} vs unrolled {gu}"


def test_implicit_adjoint_with_active_bounds():
    """Swing-up with a tight torque limit: the active set is frozen in the adjoint."""
    pb = pendulum_problem().replace(u_lb=jnp.full((30, 1), -1.5), u_ub=jnp.full((30, 1), 1.5))
    sol = solvers.solve(pb, solvers.BoxFDDP(max_iter=300, th_stop=1e-14))
    assert int(sol.status) == solvers.Status.CONVERGED
    assert np.any(np.abs(np.asarray(sol.us)) >= 1.5 - 1e-9), "the test needs active bounds"
    g = jax.grad(pendulum_loss)(pb, solvers.ImplicitAdjoint())
    loss = jax.jit(lambda p: pendulum_loss(p, solvers.ImplicitAdjoint()))
    for name, get, set_, pick in PARAM_CASES[:3]:
        v = float(get(pb))
        eps = 1e-6
        fd = float((loss(set_(pb, v + eps)) - loss(set_(pb, v - eps))) / (2 * eps))
        assert abs(float(pick(g)) - fd) <= 1e-4 * max(1.0, abs(fd)), name


@pytest.mark.parametrize("bounded", [False, True], ids=["free", "active_bounds"])
def test_the_matrix_free_adjoint_equals_the_one_with_hessian_matrices(bounded):
    """The adjoint's two solves of its LQR system (``_adjoint.STAGE_HESSIAN``): conjugate
    gradients with Hessian-vector products ("matrix_free") against the stage Hessians as
    matrices and one Riccati sweep, on random cotangents of the whole trajectory and the cost
    (each route traced by its own jit: the route is read when tracing), to 1e-7 of each leaf."""
    from borinot_jax.solvers import _adjoint

    limit = 1.5 if bounded else 100.0  # 1.5 N m: the swing-up saturates; 100: no control on a bound
    pb = pendulum_problem().replace(u_lb=jnp.full((30, 1), -limit), u_ub=jnp.full((30, 1), limit))
    sol = solvers.solve(pb, solvers.BoxFDDP(max_iter=300, th_stop=1e-12))
    assert int(sol.status) == solvers.Status.CONVERGED, sol.describe()
    rng = np.random.default_rng(7)
    g_xs, g_us = jnp.asarray(rng.normal(size=sol.xs.shape)), jnp.asarray(rng.normal(size=sol.us.shape))
    out = {}
    for route in ("forward_over_reverse", "matrix_free"):
        previous, _adjoint.STAGE_HESSIAN = _adjoint.STAGE_HESSIAN, route
        try:
            out[route] = jax.jit(lambda p, x, u, a, b: _adjoint.implicit_gradient(p, x, u, a, b, 0.7))(
                pb, sol.xs, sol.us, g_xs, g_us)
        finally:
            _adjoint.STAGE_HESSIAN = previous
    leaves = [jax.tree_util.tree_leaves(out[r]) for r in out]
    checked = 0
    for a, b in zip(*leaves, strict=True):
        a, b = np.asarray(a), np.asarray(b)
        if a.size and np.abs(a).max() > 0:
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-7 * np.abs(a).max())  # CG_RTOL 1e-10: 2e-9 seen
            checked += 1
    assert checked >= 3
    assert np.any(np.abs(np.asarray(sol.us)) >= limit - 1e-9) == bounded


def test_the_optimal_costs_gradient_skips_the_sensitivity_solve_and_is_the_same(monkeypatch):
    """A loss of the optimal cost alone leaves the trajectory's cotangents symbolically zero
    (``custom_vjp(symbolic_zeros=True)``): the adjoint then takes the envelope theorem alone,
    no stage Hessians. The same gradient as with the trajectory in the loss times zero (a
    materialised zero cotangent: the whole adjoint), and as a central difference."""
    pb = pendulum_problem().replace(u_lb=jnp.full((30, 1), -1.5), u_ub=jnp.full((30, 1), 1.5))
    solver = solvers.BoxFDDP(max_iter=300, th_stop=1e-14)

    def cost_only(p):
        return solvers.solve(p, solver).cost

    def cost_and_zero_trajectory(p):
        sol = solvers.solve(p, solver)
        return sol.cost + 0.0 * (jnp.sum(sol.xs) + jnp.sum(sol.us))

    from borinot_jax.solvers import _adjoint

    traced = []
    sensitivity = _adjoint._sensitivity
    monkeypatch.setattr(_adjoint, "_sensitivity", lambda *a: traced.append(1) or sensitivity(*a))
    g = jax.jit(jax.grad(cost_only))(pb)
    assert traced == [], "the optimal cost's gradient traced the sensitivity solve"
    full = jax.jit(jax.grad(cost_and_zero_trajectory))(pb)
    assert traced == [1]
    for name, get, set_, pick in PARAM_CASES:
        np.testing.assert_allclose(float(pick(g)), float(pick(full)), rtol=1e-9, atol=1e-12, err_msg=name)
    loss = jax.jit(cost_only)
    for name, get, set_, pick in PARAM_CASES[:3]:
        v, eps = float(get(pb)), 1e-6
        fd = float((loss(set_(pb, v + eps)) - loss(set_(pb, v - eps))) / (2 * eps))
        assert abs(float(pick(g)) - fd) <= 1e-4 * max(1.0, abs(fd)), name


def test_solve_with_progress_reports_every_iteration_and_equals_solve():
    pb = pendulum_problem()
    solver = solvers.BoxFDDP(max_iter=200)
    rng = np.random.default_rng(3)  # the infeasible start of test_infeasible_warm_start_closes_its_gaps
    xs0, us0 = jnp.asarray(rng.normal(size=(31, 2))), jnp.asarray(rng.uniform(-1, 1, (30, 1)))
    records, compiled = [], []
    sol, compile_s, solve_s = solvers.solve_with_progress(pb, solver, xs0, us0, on_iteration=records.append,
                                                          on_compiled=compiled.append)
    ref = solvers.solve(pb, solver, xs0, us0)
    assert int(sol.status) == int(ref.status) == solvers.Status.CONVERGED
    n = int(sol.iterations)
    assert n == int(ref.iterations) > 2 and [r.iteration for r in records] == list(range(n))
    np.testing.assert_allclose(sol.xs, ref.xs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(float(sol.cost), float(ref.cost), rtol=1e-13)
    for field in ("cost", "stop", "step", "reg", "gap"):
        np.testing.assert_array_equal([getattr(r, field) for r in records], np.asarray(getattr(sol.log, field))[:n])
    assert compiled == [compile_s] and compile_s > 0 and solve_s > 0
    assert records[0].line().split()[0] == "0" and len(records[0].line().split()) == 6

    short = solvers.solve_with_progress(pb, solver, xs0, us0, max_iter=2)  # the same programs, stopped early
    assert int(short.solution.iterations) == 2 and int(short.solution.status) == solvers.Status.MAX_ITERATIONS


def pad(problem, n_pad):
    """The problem with ``n_pad`` zero-duration, cost-free nodes before the terminal node
    (what a mission's horizon bucket appends)."""
    def extend(a, fill):
        return jnp.concatenate([a, jnp.broadcast_to(fill, (n_pad,) + a.shape[1:])], axis=0)

    run = problem.cost.running
    padded_run = run.replace(refs=jax.tree_util.tree_map(lambda a: extend(a, a[-1]), run.refs),
                             weights=extend(run.weights, 0.0), lb=extend(run.lb, 0.0), ub=extend(run.ub, 0.0))
    return with_cost(problem, running=padded_run).replace(
        dt=extend(problem.dt, 0.0), u_lb=extend(problem.u_lb, problem.u_lb[-1]), u_ub=extend(problem.u_ub, problem.u_ub[-1]))


@pytest.mark.parametrize("make", [solvers.BoxFDDP, solvers.UnconstrainedFDDP, solvers.DDP, solvers.BoxDDP],
                         ids=["box-fddp", "fddp", "ddp", "box-ddp"])
def test_padding_is_neutral(make):
    """Padded and unpadded problems take the same iterates (per-iteration log and solution)."""
    pb = pendulum_problem()
    solver = make(max_iter=80)
    a = solvers.solve(pb, solver)
    b = solvers.solve(pad(pb, 7), solver)
    assert int(a.iterations) == int(b.iterations) > 3 and int(a.status) == int(b.status)
    n = int(a.iterations)
    for field in ("cost", "stop", "step", "reg", "gap"):
        np.testing.assert_allclose(getattr(b.log, field)[:n], getattr(a.log, field)[:n], rtol=1e-12, atol=1e-14,
                                   err_msg=field)
    np.testing.assert_allclose(b.xs[: pb.horizon + 1], a.xs, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(b.xs[pb.horizon + 1 :], jnp.broadcast_to(a.xs[-1], (7, 2)), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(b.us[: pb.horizon], a.us, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(float(b.cost), float(a.cost), rtol=1e-12)


def test_bound_feedback_off_changes_nothing_where_no_free_control_sits_on_a_bound():
    """``bound_feedback=False`` (``drop``, the default) only drops the feedback of free controls
    on their bound. With none (the box-QP active inside the bounds' interior, us = 0 in
    [-0.3, 0.3]), its backward pass with the closed-loop value Hessian is Crocoddyl's (``keep``)
    to rounding: the closed-loop Hessian of any K, Qxx + K'Quu K + K'Qxu' + Qxu K, equals the
    optimal-K shortcut Qxx + Qxu K; with the shortcut (the default) it is Crocoddyl's bit for bit."""
    from borinot_jax.solvers._riccati import backward_pass, linearize

    pb = lqr_problem(seed=11, bounds=0.3)
    xs, us = solvers.default_guess(pb)
    lin = linearize(pb, xs, us)
    fs = jnp.zeros_like(lin.fs)
    passes = [backward_pass(lin, fs, pb.u_lb - us, pb.u_ub - us, 1e-6, 10, bound_feedback=True),
              backward_pass(lin, fs, pb.u_lb - us, pb.u_ub - us, 1e-6, 10, bound_feedback=False,
                            value_hessian="closed_loop")]
    assert not bool(jnp.all(passes[0].free)), "the test needs the box-QP to clamp"
    for a, b in zip(jax.tree_util.tree_leaves(passes[0]), jax.tree_util.tree_leaves(passes[1]), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)
    # with the shortcut Hessian such a node takes keep's branch: the default's pass bit for bit
    cheap = backward_pass(lin, fs, pb.u_lb - us, pb.u_ub - us, 1e-6, 10, bound_feedback=False, value_hessian="shortcut")
    for a, b in zip(jax.tree_util.tree_leaves(passes[0]), jax.tree_util.tree_leaves(cheap), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("seed", range(3))
def test_bound_feedback_off_reaches_the_same_box_constrained_optimum(seed):
    """A convex box-constrained LQR has one optimum: both gain rules reach it (iterates that
    sit on the bounds, free ones among them, from the second iteration on)."""
    pb = lqr_problem(seed=10 + seed, bounds=0.3)
    ref = solvers.solve(pb, solvers.BoxFDDP(max_iter=100, bound_feedback="keep"))
    off = solvers.solve(pb, solvers.BoxFDDP(max_iter=100, bound_feedback=False, value_hessian="closed_loop"))
    cheap = solvers.solve(pb, solvers.BoxFDDP(max_iter=100))  # the default: drop, the shortcut where nothing drops
    assert int(ref.status) == int(off.status) == int(cheap.status) == solvers.Status.CONVERGED
    assert float(jnp.max(jnp.abs(off.us))) >= 0.3 - 1e-9, "the test needs active bounds"
    for sol in (off, cheap):
        np.testing.assert_allclose(sol.cost, ref.cost, rtol=1e-9)
        np.testing.assert_allclose(sol.us, ref.us, atol=1e-5)


@pytest.mark.parametrize("seed", range(3))
def test_the_closed_loop_value_hessian_is_the_shortcuts_but_for_rounding(seed):
    """``value_hessian="closed_loop"`` forms Vxx = Qxx + K'Quu K + K'Qxu' + Qxu K instead of
    Crocoddyl's Qxx + Qxu K: equal for the box-QP's K (optimal on its free set, zero rows on
    the clamped ones), so one backward pass agrees to rounding and a convex box-constrained
    LQR reaches the same optimum in the same iterations."""
    from borinot_jax.solvers._riccati import backward_pass, linearize

    pb = lqr_problem(seed=10 + seed, bounds=0.3)
    xs, us = solvers.default_guess(pb)
    lin = linearize(pb, xs, us)
    passes = [backward_pass(lin, lin.fs, pb.u_lb - us, pb.u_ub - us, 1e-6, 10, bound_feedback="keep", value_hessian=v)
              for v in ("shortcut", "closed_loop")]
    assert not bool(jnp.all(passes[0].free)), "the test needs the box-QP to clamp"
    scale = float(jnp.max(jnp.abs(passes[0].Vxx)))
    np.testing.assert_allclose(passes[1].Vxx, passes[0].Vxx, rtol=0, atol=1e-12 * scale)
    ref = solvers.solve(pb, solvers.BoxFDDP(max_iter=100, bound_feedback="keep"))
    closed = solvers.solve(pb, solvers.BoxFDDP(max_iter=100, bound_feedback="keep", value_hessian="closed_loop"))
    assert int(closed.status) == int(ref.status) == solvers.Status.CONVERGED
    assert int(closed.iterations) == int(ref.iterations)
    np.testing.assert_allclose(closed.cost, ref.cost, rtol=1e-10)
    with pytest.raises(ValueError, match="closed_loop"):
        solvers.BoxFDDP(value_hessian="closed")


@pytest.mark.parametrize("make", [lambda: lqr_problem(seed=11, bounds=0.3),
                                  lambda: pendulum_problem().replace(x0=jnp.array([2.5, 0.0]))], ids=["lqr", "pendulum"])
def test_bound_feedback_on_stall_is_crocoddyls_solver_until_a_stall(make):
    """``on_stall`` computes both gain rules and selects Crocoddyl's until the solve would end
    STALLED: where it does not, every iterate is ``keep``'s bit for bit."""
    pb = make()
    keep = solvers.solve(pb, solvers.BoxFDDP(max_iter=200, bound_feedback="keep"))
    on_stall = solvers.solve(pb, solvers.BoxFDDP(max_iter=200, bound_feedback="on_stall"))
    assert int(keep.status) == solvers.Status.CONVERGED
    for a, b in zip(jax.tree_util.tree_leaves(keep), jax.tree_util.tree_leaves(on_stall), strict=True):
        np.testing.assert_array_equal(a, b)
