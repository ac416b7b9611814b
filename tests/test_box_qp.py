"""The box-QP (solvers/_box_qp.py) against SciPy's bounded least squares and the KKT conditions.

min 1/2 x^T H x + q^T x on [lb, ub] equals min 1/2 |L^T x + L^-1 q|^2 with H = L L^T, which
``scipy.optimize.lsq_linear`` (BVLS, an independent implementation) solves.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from borinot_jax.solvers._box_qp import solve_box_qp


def random_qp(seed, n=8, box=0.3):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    H = A @ A.T + 0.1 * np.eye(n)
    q = 2.0 * rng.normal(size=n)
    lb, ub = -box * rng.uniform(0.5, 1.5, n), box * rng.uniform(0.5, 1.5, n)
    return H, q, lb, ub


def reference(H, q, lb, ub):
    L = np.linalg.cholesky(H)
    b = -scipy.linalg.solve_triangular(L, q, lower=True)
    return scipy.optimize.lsq_linear(L.T, b, bounds=(lb, ub), method="bvls", tol=1e-14).x


solve = jax.jit(solve_box_qp, static_argnames=("iterations", "fixed"))


@pytest.mark.parametrize("seed", range(6))
def test_matches_bounded_least_squares(seed):
    H, q, lb, ub = random_qp(seed)
    x_ref = reference(H, q, lb, ub)
    assert np.any(np.isclose(x_ref, lb) | np.isclose(x_ref, ub)), "the test needs active bounds"
    sol = solve(*map(jnp.asarray, (H, q, lb, ub)), jnp.zeros(8), iterations=50)
    np.testing.assert_allclose(sol.x, x_ref, atol=1e-8)


@pytest.mark.parametrize("seed", range(6))
def test_kkt_conditions_and_the_free_set(seed):
    H, q, lb, ub = random_qp(seed)
    sol = solve(*map(jnp.asarray, (H, q, lb, ub)), jnp.zeros(8), iterations=50)
    x, free = np.asarray(sol.x), np.asarray(sol.free)
    g = q + H @ x
    assert np.all(x >= lb - 1e-15) and np.all(x <= ub + 1e-15)
    np.testing.assert_allclose(g[free], 0.0, atol=1e-8)  # stationary on the free set
    at_lb, at_ub = ~free & np.isclose(x, lb), ~free & np.isclose(x, ub)
    assert np.all((at_lb | at_ub)[~free]) and (~free).any()  # a clamped component sits on a bound...
    assert np.all(g[at_lb] > 0) and np.all(g[at_ub] < 0)  # ...and the gradient pushes it out
    # the returned factor is the masked Hessian's: identity on clamped rows and columns
    Lc = np.asarray(sol.chol)
    M = Lc @ Lc.T
    np.testing.assert_allclose(M[np.ix_(free, free)], H[np.ix_(free, free)], atol=1e-10)
    np.testing.assert_allclose(M[np.ix_(~free, ~free)], np.eye(int((~free).sum())), atol=1e-12)


def test_without_bounds_the_first_step_is_newtons():
    H, q, _, _ = random_qp(0)
    inf = jnp.full(8, jnp.inf)
    sol = solve(jnp.asarray(H), jnp.asarray(q), -inf, inf, jnp.zeros(8), iterations=1)
    np.testing.assert_allclose(sol.x, -np.linalg.solve(H, q), rtol=1e-10)
    assert bool(jnp.all(sol.free))


def test_fixed_iterations_reach_the_same_minimiser():
    H, q, lb, ub = random_qp(3)
    args = (*map(jnp.asarray, (H, q, lb, ub)), jnp.zeros(8))
    np.testing.assert_allclose(solve(*args, iterations=30, fixed=True).x, solve(*args, iterations=30).x, atol=1e-12)


def test_a_start_outside_the_box_is_projected():
    H, q, lb, ub = random_qp(4)
    sol = solve(*map(jnp.asarray, (H, q, lb, ub)), jnp.full(8, 10.0), iterations=0)
    np.testing.assert_allclose(sol.x, ub)
