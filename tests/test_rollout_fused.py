"""The FDDP rollout as scalar code over lanes (solvers._rollout_fused: one Pallas/Triton kernel,
or XLA ops on lane vectors) and the scalar-code evaluator under it (borinot_jax._scalar_program),
against the scan form and plain JAX.

On the CPU the kernel runs in Pallas's interpreter (the same kernel body, executed by XLA:CPU),
so these tests check its arithmetic; the Triton lowering for a GPU is checked by lowering for
the CUDA platform here (no GPU needed); the GPU's own numbers are in benchmarks/RESULTS.md
(``bench_batch.py phases --variant fused_sweeps``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from borinot_jax import solvers
from borinot_jax._scalar_program import Lane, op_count, scalar_program
from borinot_jax.solvers import _rollout_fused
from borinot_jax.solvers._forward import forward_pass

from .test_solver_borinot import tail_problem
from .test_solver_lqr import PENDULUM_X0S, pendulum_problem

pytestmark = pytest.mark.timeout(600)
S = jax.ShapeDtypeStruct


def lanes_of(x):
    """(BL, *shape) array -> object array of Lane values."""
    x = jnp.asarray(x)
    out = np.empty(x.shape[1:], object)
    for idx in np.ndindex(*out.shape):
        out[idx] = Lane(x[(slice(None),) + idx])
    return out


def stacked(obj, BL):
    """object array of Lane values / constants -> (BL, *shape) array."""
    flat = [np.broadcast_to(np.asarray(e.v) if isinstance(e, Lane) else e, (BL,)) for e in obj.ravel()]
    return np.stack(flat, -1).reshape((BL,) + obj.shape)


def many_primitives(A, x, n):
    """Batched matrix products, reductions, concatenation and stacking, padding, slicing,
    transposes, a data-dependent cond, selects, powers, transcendental functions, one-hot
    matrices and an integer input."""
    B = jnp.einsum("bij,bjk->bik", A, jnp.transpose(A, (0, 2, 1)))  # dot_general with a batch dimension
    y = jnp.concatenate([x, jnp.stack([jnp.sum(x), jnp.max(x)])])
    y = jnp.pad(y, (1, 2))[1:-1]
    z = jax.lax.cond(x[0] > 0, lambda v: jnp.sin(v) * 2.0, lambda v: jnp.cos(v) ** 3, x)
    w = jnp.where(x > 0.1, jnp.sqrt(jnp.abs(x)), jnp.arctan2(x, 1.0 + x ** 2))
    e = jnp.eye(3) @ x[:3] + jnp.clip(x[3:6], -0.2, 0.2) * n.astype(x.dtype)
    return B.sum(axis=0) @ x[:3], y, z * w, e, jnp.min(B, axis=(1, 2)), jax.nn.sigmoid(x).prod()


def test_a_scalar_program_equals_the_function_it_was_traced_from():
    rng = np.random.default_rng(0)
    BL = 8
    A, x, n = rng.normal(size=(BL, 2, 3, 3)), rng.normal(size=(BL, 6)), rng.integers(-3, 3, size=(BL,))
    run = scalar_program(many_primitives, S((2, 3, 3), jnp.float64), S((6,), jnp.float64), S((), n.dtype))
    got = run(BL, lanes_of(A), lanes_of(x), lanes_of(n))
    want = jax.vmap(many_primitives)(A, x, n)
    assert len(got) == len(want)
    assert np.any(x[:, 0] > 0) and np.any(x[:, 0] <= 0), "both branches of the cond must be taken"
    for g, w in zip(got, want):
        np.testing.assert_allclose(stacked(g, BL), w, rtol=1e-13, atol=1e-14)


def test_constants_fold_and_structural_zeros_cost_nothing():
    f64 = jnp.float64
    assert op_count(lambda x: jnp.eye(3) @ x + 0.0, S((3,), f64)) == 0
    assert op_count(lambda A, x: A @ x, S((3, 3), f64), S((3,), f64)) == 15  # 9 products, 6 sums
    # a block matrix with a zero block: only its nonzero products are emitted
    assert op_count(lambda a, x: jnp.block([[a, jnp.zeros((2, 2))], [jnp.zeros((2, 2)), a]]) @ x,
                    S((2, 2), f64), S((4,), f64)) == 12


def test_an_unsupported_primitive_is_named():
    with pytest.raises(NotImplementedError, match="custom_linear_solve|lu"):
        op_count(lambda A, b: jnp.linalg.solve(A, b), S((3, 3), jnp.float64), S((3,), jnp.float64))
    with pytest.raises(NotImplementedError, match="while"):
        op_count(lambda x: jax.lax.while_loop(lambda v: v[0] < 1.0, lambda v: v * 2.0, x), S((2,), jnp.float64))


@pytest.fixture(scope="module")
def tail_batch(borinot):
    """Three tail problems with different tail masses (the lanes carry different robots), a
    random feedback policy and random gaps."""
    problem, xs, us = tail_problem(borinot)
    masses = [0.8, 1.0, 1.3]
    probs = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *[
        problem.replace(params=problem.params.replace(body_mass=problem.params.body_mass.at[2].mul(m)))
        for m in masses])
    N, nu = us.shape
    ndx = xs.shape[1] - 1
    rng = np.random.default_rng(1)
    k = 0.05 * rng.normal(size=(3, N, nu))
    k[:, ::3, 0] = -8.0  # rotor 0 below zero thrust at every third node at full step: clamped
    k = jnp.asarray(k)
    K = jnp.asarray(0.005 * rng.normal(size=(3, N, nu, ndx)))
    fs = jnp.asarray(1e-3 * rng.normal(size=(3, N + 1, ndx)))
    Vxx = jnp.asarray(np.tile(np.eye(ndx), (3, N + 1, 1, 1)))
    return probs, jnp.asarray(xs), jnp.asarray(us), k, K, fs, Vxx


def rollouts(kernel, clamp, close_gaps, dtype):
    alphas = 0.5 ** jnp.arange(4, dtype=dtype)

    def one(p, xs, us, k, K, fs, Vxx):
        return jax.vmap(lambda a: forward_pass(p, xs, us, k, K, fs, Vxx, a, clamp, close_gaps, 1, kernel))(alphas)

    return jax.jit(jax.vmap(one, in_axes=(0, None, None, 0, 0, 0, 0)))


def cast(tree, dtype):
    return jax.tree_util.tree_map(lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree)


CASES = [("fused", True, True, "float64", 1e-12), ("fused", False, False, "float64", 1e-12),
         ("fused", True, True, "float32", 2e-5), ("lanes", True, True, "float64", 1e-12),
         ("lanes", False, False, "float32", 2e-5)]


@pytest.mark.parametrize("kernel,clamp,close_gaps,dtype,rtol", CASES,
                         ids=[f"{c[0]}-{'fddp-box' if c[1] else 'ddp-free'}-{c[3]}" for c in CASES])
def test_the_scalar_code_rollouts_equal_the_scan_form(tail_batch, kernel, clamp, close_gaps, dtype, rtol):
    """Three robots × four step lengths as twelve lanes (of one kernel, or of XLA's lane
    vectors): trial trajectories, costs and expected-improvement terms of the scan form."""
    args = cast(tail_batch, dtype)
    got = rollouts(kernel, clamp, close_gaps, dtype)(*args)
    want = rollouts("scan", clamp, close_gaps, dtype)(*args)
    assert got.xs.dtype == jnp.dtype(dtype) and got.xs.shape == want.xs.shape == (3, 4, 13, 17)
    for key in ("xs", "us", "cost", "dv"):
        g, w = np.asarray(getattr(got, key)), np.asarray(getattr(want, key))
        np.testing.assert_allclose(g, w, rtol=rtol, atol=rtol * np.max(np.abs(w)), err_msg=key)
    if clamp:
        us = np.asarray(want.us)
        lb, ub = np.asarray(tail_batch[0].u_lb)[:, None], np.asarray(tail_batch[0].u_ub)[:, None]
        assert np.any(np.isclose(us, lb) | np.isclose(us, ub)), "the test needs clamped controls"


def test_the_fused_rollout_lowers_for_a_gpu(tail_batch, monkeypatch):
    """The kernel lowers to Triton for the CUDA platform (every emitted op has a Triton
    lowering); three problems × ten step lengths are 30 lanes: two programs of 16 lanes."""
    import borinot_jax._cpu

    monkeypatch.setattr(borinot_jax._cpu, "tracing_for_cpu", lambda: False)
    monkeypatch.setattr(_rollout_fused, "DEFAULT_LANES_PER_PROGRAM", 16)
    probs, xs, us, k, K, fs, Vxx = tail_batch
    alphas = 0.5 ** jnp.arange(10.0)

    def one(p, k, K, fs, Vxx):
        return jax.vmap(lambda a: forward_pass(p, xs, us, k, K, fs, Vxx, a, True, True, 1, "fused"))(alphas)

    text = jax.jit(jax.vmap(one)).trace(probs, k, K, fs, Vxx).lower(lowering_platforms=("cuda",)).as_text()
    assert text.count("__gpu$xla.gpu.triton") == 1 and "grid_x = 2" in text


def test_a_solve_with_the_fused_rollout_equals_the_defaults(borinot):
    """GPU_LOOP_FORM with the fused rollout = the CPU's defaults with the same gain rule (Crocoddyl's, the
    fused backward kernel's): iterations, status, controls (the pendulum, with active bounds; and a Borinot
    problem)."""
    fused = solvers.BoxFDDP(max_iter=100, **dict(solvers.GPU_LOOP_FORM, rollout_kernel="fused"))
    default = solvers.BoxFDDP(max_iter=100, bound_feedback="keep")
    base = pendulum_problem()
    active = False
    for x0 in (PENDULUM_X0S[0], PENDULUM_X0S[4]):
        a, b = solvers.solve(base.replace(x0=x0), fused), solvers.solve(base.replace(x0=x0), default)
        assert int(a.iterations) == int(b.iterations) and int(a.status) == int(b.status)
        np.testing.assert_allclose(a.us, b.us, atol=1e-10)
        active |= float(jnp.max(jnp.abs(b.us))) >= 4.0 - 1e-9
    assert active, "the test needs active bounds"
    problem, xs, us = tail_problem(borinot)
    b = solvers.solve(problem, solvers.BoxFDDP(max_iter=100), xs, us)  # the same gain rule as the kernels' solves
    for kernel in ("fused", "lanes"):
        a = solvers.solve(problem, solvers.BoxFDDP(rollout_kernel=kernel), xs, us)
        assert int(a.status) == solvers.Status.CONVERGED and int(a.iterations) == int(b.iterations)
        np.testing.assert_allclose(a.us, b.us, atol=1e-9)


def test_the_fused_rollout_runs_the_contact_step_with_its_impact_map(borinot):
    """A contact schedule with a touch-down: the contact step (its KKT solve written out in
    scalars) and the impact map behind a lax.cond (both branches, selected per lane)."""
    from .crocoddyl_reference.contact_problems import ours, start_and_target

    x0, target = start_and_target(borinot)
    schedule = [0] * 3 + [0] + [1] * 3  # flight, the impulse node, contact
    problem, _, u_hover = ours(borinot, schedule, x0, target, impact_at=3)
    N, nu = len(schedule), len(u_hover)
    xs, us = jnp.tile(jnp.asarray(x0), (N + 1, 1)), jnp.tile(jnp.asarray(u_hover), (N, 1))
    rng = np.random.default_rng(2)
    k = jnp.asarray(0.1 * rng.normal(size=(N, nu)))
    K = jnp.zeros((N, nu, xs.shape[1] - 1))
    fs = jnp.zeros((N + 1, xs.shape[1] - 1))
    Vxx = jnp.zeros((N + 1, xs.shape[1] - 1, xs.shape[1] - 1))
    alphas = jnp.asarray([1.0, 0.5])
    got, want = (jax.jit(jax.vmap(lambda a, kern=kern: forward_pass(problem, xs, us, k, K, fs, Vxx, a, True, True, 1,
                                                                     kern)))(alphas) for kern in ("fused", "scan"))
    np.testing.assert_allclose(got.xs, want.xs, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got.cost, want.cost, rtol=1e-12)


def test_the_fused_rollout_refuses_differentiation():
    for kernel in ("fused", "lanes"):
        with pytest.raises(ValueError, match=f"rollout_kernel='{kernel}'"):
            solvers.BoxFDDP(rollout_kernel=kernel, unrolled=True, line_search="parallel")
    with pytest.raises(ValueError, match="scan"):
        solvers.BoxFDDP(rollout_kernel="pallas")
