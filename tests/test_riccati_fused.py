"""The backward pass as one Pallas/Triton kernel (solvers._riccati_fused) against the scan form.

On the CPU the kernel runs in Pallas's interpreter (the same kernel body, executed by XLA:CPU),
so these tests check its arithmetic; the Triton lowering for a GPU is checked by lowering the
kernel for the CUDA platform here (no GPU needed); the GPU's own numbers are in
benchmarks/RESULTS.md (``bench_batch.py phases --variant parallel_ls_fused``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from borinot_jax import solvers
from borinot_jax.costs.derivatives import CostDerivatives
from borinot_jax.solvers._riccati import Linearization, backward_pass
from borinot_jax.solvers._riccati_fused import fused_backward_pass

from .test_solver_lqr import PENDULUM_X0S, pendulum_problem

pytestmark = pytest.mark.timeout(600)


def random_linearization(seed, N, ndx, nu):
    """A random stable-ish linearization with SPD costs and gaps (shapes not powers of two)."""
    rng = np.random.default_rng(seed)
    a = lambda *s: jnp.asarray(rng.normal(size=s))  # noqa: E731

    def spd(*lead, n):
        M = rng.normal(size=(*lead, n, n))
        return jnp.asarray(np.einsum("...ij,...kj->...ik", M, M) / n + 0.1 * np.eye(n))

    Fx = jnp.eye(ndx) + 0.1 * a(N, ndx, ndx)
    Fu = 0.3 * a(N, ndx, nu)
    lxu = 0.05 * a(N, ndx, nu)
    costs = CostDerivatives(jnp.zeros(N), a(N, ndx), 3.0 * a(N, nu), spd(N, n=ndx), lxu, spd(N, n=nu),
                            jnp.asarray(0.0), a(ndx), spd(n=ndx))
    fs = 0.01 * a(N + 1, ndx)
    return Linearization(jnp.zeros((N, ndx)), Fx, Fu, fs, costs, jnp.asarray(0.0)), fs


@pytest.mark.parametrize("seed, N, ndx, nu", [(0, 24, 5, 3), (1, 16, 8, 4), (2, 12, 3, 1)])
def test_fused_backward_pass_equals_the_scan(seed, N, ndx, nu):
    """Same gains, value function, free sets and expected improvement, with many controls
    clamped (bounds narrower than the unconstrained steps) and a zero-duration node."""
    lin, fs = random_linearization(seed, N, ndx, nu)
    rng = np.random.default_rng(100 + seed)
    lb = jnp.asarray(-rng.uniform(0.0, 1.0, (N, nu)))
    ub = jnp.asarray(rng.uniform(0.0, 1.0, (N, nu)))
    lb = lb.at[0].set(-jnp.inf).at[1].set(0.0)  # an unbounded node, a node on its lower bounds
    ub = ub.at[0].set(jnp.inf)
    timed = jnp.ones(N, bool).at[N // 2].set(False)
    reg = jnp.asarray(1e-6)
    ref = backward_pass(lin, fs, lb, ub, reg, 10, timed=timed, bound_feedback="keep")  # the kernel's rule
    fused = jax.jit(lambda lin, fs, lb, ub, reg: fused_backward_pass(lin, fs, lb, ub, reg, 10, timed))
    out = fused(lin, fs, lb, ub, reg)
    clamped = int(np.sum(~np.asarray(ref.free)))
    assert clamped > N * nu // 4, "the test needs clamped controls"
    np.testing.assert_array_equal(np.asarray(out.free), np.asarray(ref.free))
    for name in ("k", "K", "Vx", "Vxx", "Qu"):
        a, b = np.asarray(getattr(out, name)), np.asarray(getattr(ref, name))
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * max(1.0, np.max(np.abs(b))), err_msg=name)
    for name in ("dg_u", "dq_u", "dg_gap", "dq_gap"):
        np.testing.assert_allclose(float(getattr(out, name)), float(getattr(ref, name)), rtol=1e-9, err_msg=name)
    assert bool(out.ok)


def test_fused_backward_pass_in_float32():
    """float32 end to end (the GPU's fast precision): the kernel's arrays stay float32 and
    agree with the float64 scan to float32 rounding."""
    lin, fs = random_linearization(4, 16, 6, 4)
    bound = jnp.full((16, 4), 0.3)
    ref = backward_pass(lin, fs, -bound, bound, jnp.asarray(1e-6), 10, bound_feedback="keep")
    lin32, fs32, b32 = jax.tree_util.tree_map(lambda a: a.astype(jnp.float32), (lin, fs, bound))
    out = fused_backward_pass(lin32, fs32, -b32, b32, jnp.asarray(1e-6, jnp.float32), 10)
    assert out.K.dtype == jnp.float32 and out.Vxx.dtype == jnp.float32
    assert int(np.sum(~np.asarray(ref.free))) > 0
    for name in ("k", "K", "Vxx"):
        a, b = np.asarray(getattr(out, name), float), np.asarray(getattr(ref, name))
        assert np.max(np.abs(a - b)) <= 1e-3 * max(1.0, np.max(np.abs(b))), name


def test_fused_backward_pass_reports_an_indefinite_quu():
    """A negative-definite luu with no regularization: not ok (the solver then raises reg)."""
    lin, fs = random_linearization(3, 8, 4, 2)
    lin = lin.replace(costs=lin.costs.replace(luu=-10.0 * jnp.broadcast_to(jnp.eye(2), (8, 2, 2))))
    inf = jnp.full((8, 2), jnp.inf)
    out = fused_backward_pass(lin, fs, -inf, inf, jnp.asarray(0.0), 10)
    assert not bool(out.ok)


def test_the_solver_takes_the_same_iterates_with_the_fused_kernel():
    """BoxFDDP(**GPU_LOOP_FORM) (the fused kernel, every step length at once, the lane rollout) = the defaults' scan
    form with the same gain rule (Crocoddyl's, the kernel's): iterations, status and optimum, on the bounded pendulum."""
    base = pendulum_problem()
    fused = solvers.BoxFDDP(max_iter=100, **solvers.GPU_LOOP_FORM)
    default = solvers.BoxFDDP(max_iter=100, bound_feedback="keep")
    active = False
    for x0 in (PENDULUM_X0S[0], PENDULUM_X0S[4], PENDULUM_X0S[5]):
        a, b = solvers.solve(base.replace(x0=x0), fused), solvers.solve(base.replace(x0=x0), default)
        assert int(a.iterations) == int(b.iterations) and int(a.status) == int(b.status)
        np.testing.assert_allclose(a.us, b.us, atol=1e-10)
        np.testing.assert_allclose(a.cost, b.cost, rtol=1e-12)
        active |= float(jnp.max(jnp.abs(b.us))) >= 4.0 - 1e-9
    assert active, "the test needs active bounds"


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_the_fused_kernel_lowers_for_a_gpu(dtype):
    """The kernel lowers to Triton for the CUDA platform (every op has a Triton lowering),
    one program per problem under vmap: checked here without a GPU."""
    lin, fs = jax.tree_util.tree_map(lambda a: a.astype(dtype), random_linearization(0, 16, 16, 8))
    inf = jnp.full((16, 8), jnp.inf, dtype)

    def one(lin, fs, reg):
        return fused_backward_pass(lin, fs, -inf, inf, reg, 10, interpret=False)

    batch = jax.tree_util.tree_map(lambda a: jnp.stack([a, a, a]), (lin, fs, jnp.asarray(1e-9, dtype)))
    text = jax.jit(jax.vmap(one)).trace(*batch).lower(lowering_platforms=("cuda",)).as_text()
    assert "__gpu$xla.gpu.triton" in text and "grid_x = 3" in text


def test_the_fused_kernel_refuses_what_it_does_not_implement():
    for options in (dict(bound_feedback="drop"), dict(value_hessian="closed_loop"), dict(qp_fixed=True),
                    dict(unrolled=True, line_search="parallel")):
        with pytest.raises(ValueError, match="backward_kernel='fused'"):
            solvers.BoxFDDP(backward_kernel="fused", **options)
    with pytest.raises(ValueError, match="scan"):
        solvers.BoxFDDP(backward_kernel="pallas")


def test_gradients_through_a_solve_with_the_fused_kernel():
    """The implicit adjoint (its own LQR sweep, not the kernel) differentiates a solve made with
    the GPU's loop form: the same d(cost)/d(mass) as with the defaults."""
    base = pendulum_problem()

    def optimal_cost(mass, options):
        problem = base.replace(params={**base.params, "m": mass})
        return solvers.solve(problem, solvers.BoxFDDP(max_iter=100, **options)).cost

    grad = jax.grad(optimal_cost)
    np.testing.assert_allclose(grad(jnp.asarray(1.0), dict(solvers.GPU_LOOP_FORM)), grad(jnp.asarray(1.0), {"bound_feedback": "keep"}),
                               rtol=1e-10)
