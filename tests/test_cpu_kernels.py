"""On CPU every loop of the solver and of the MPC tick compiles into one kernel.

XLA:CPU dispatches each op of a loop body as its own thunk (≈ 0.5-1 µs) unless its
``SmallWhileLoopHoistingPass`` makes the loop one kernel, which it refuses for a loop that
holds a matrix product XLA gives to Eigen (any dimension ≥ 8) or a custom call
(``borinot_jax/_cpu.py``; why and how much: benchmarks/RESULTS.md, issue 14). A product
written with ``@`` in the dynamics, a residual or the sweeps silently costs ~2× on the
MPC tick; these tests name the loop instead. They also check that the per-node loop of the
linearization (``NodeLoop.SEQUENTIAL``, the CPU's) and the vectorized one (the GPU's)
compute the same derivatives. (The whole MPC tick, solver loop included:
tests/test_mpc.py::test_every_loop_of_the_tick_is_one_cpu_kernel.)
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from borinot_jax._cpu import loops_run_op_by_op
from borinot_jax.costs import Cost, CostData, CostStack
from borinot_jax.costs import residuals as rs
from borinot_jax.problem import ContactDynamics, Problem, RobotDynamics
from borinot_jax.solvers import NodeLoop
from borinot_jax.solvers._riccati import linearize

from .helpers import random_controls, random_states

pytestmark = pytest.mark.timeout(600)
N = 4


def every_kind_problem(model, integrator: str, seed: int = 0, contact: bool = False) -> Problem:
    """N nodes with one term of every residual kind (frame terms on the last frame, on a limb:
    its Jacobian depends on the joints), random weights and neutral references. ``contact``:
    the constrained dynamics with a point contact on that frame (free at node 0, an impact
    at the end of node 0's step, held after)."""
    frame = len(model.frame_names) - 1
    assert model.frame_bodies[frame] != 0
    from borinot_jax.dynamics.contact import ContactFrame, ContactModel, contact_modes

    contacts = ContactModel((ContactFrame("c", frame, "point", "world"),))  # priced by the contact kinds
    residuals = tuple(rs.make_residual(k, frame if rs.REGISTRY[k].takes_frame else -1, contacts) for k in rs.KINDS)
    running = CostStack(tuple(rs.KINDS), residuals)
    kept = [(k, r) for k, r in zip(rs.KINDS, residuals, strict=True) if not r.uses_control]
    terminal = CostStack(tuple(k for k, _ in kept), tuple(r for _, r in kept), terminal=True)
    rng = np.random.default_rng(seed)

    def data(stack, lead):
        n = stack.dim(model)
        refs = {name: jnp.broadcast_to(jnp.asarray(r.neutral_ref(model)), lead + (r.ref_size(model),))
                for name, r in zip(stack.names, stack.residuals, strict=True)}
        weights = jnp.asarray(rng.uniform(0.5, 2.0, lead + (n,)))
        return CostData(refs, weights, jnp.zeros(lead + (n,)), jnp.zeros(lead + (n,)))

    return Problem(x0=jnp.zeros(model.nq + model.nv), params=model, dt=jnp.full(N, 0.02),
                   cost=Cost(data(running, (N,)), data(terminal, ()), running, terminal),
                   u_lb=jnp.broadcast_to(model.u_lb, (N, model.nu)), u_ub=jnp.broadcast_to(model.u_ub, (N, model.nu)),
                   dynamics=ContactDynamics(contacts, integrator, impacts=True) if contact else RobotDynamics(integrator),
                   modes=contact_modes(contacts, np.r_[0.0, np.ones(N - 1)][:, None]) if contact else None)


def trajectory(desc, model, seed):
    xs = random_states(desc.pin_model, N + 1, seed, vel_scale=0.5)
    us = random_controls(model.nr, model.nv - 6, N, seed)
    return jnp.asarray(xs), jnp.asarray(us)


@pytest.mark.parametrize("robot, integrator, contact", [("borinot", "euler", False), ("borinot", "rk4", False),
                                                       ("tree", "euler", False), ("borinot", "euler", True)])
def test_the_linearization_is_one_kernel_and_equals_the_vectorized_one(robot, integrator, contact, request):
    """Borinot (nv = 8) and the 8-joint tree (nv = 14: its mass matrix is factored by
    ``linalg``'s loops), every residual kind, both integrators; Borinot with a contact and
    a touch-down impact (the contact step's and the impact map's Jacobians)."""
    desc, model = request.getfixturevalue(f"{robot}_desc"), request.getfixturevalue(robot)
    problem = every_kind_problem(model, integrator, contact=contact)
    xs, us = trajectory(desc, model, seed=4)
    problem = problem.replace(x0=xs[0] + 0.0)
    sequential = jax.jit(lambda p, x, u: linearize(p, x, u, node_loop=NodeLoop.SEQUENTIAL))
    sequential = sequential.lower(problem, xs, us).compile()
    assert loops_run_op_by_op(sequential.as_text()) == []
    vectorized = jax.jit(lambda p, x, u: linearize(p, x, u, node_loop=NodeLoop.VECTORIZED))(problem, xs, us)
    got = sequential(problem, xs, us)
    for name, a, b in zip(("x_next", "Fx", "Fu", "fs"), (got.x_next, got.Fx, got.Fu, got.fs),
                          (vectorized.x_next, vectorized.Fx, vectorized.Fu, vectorized.fs), strict=True):
        # Rounding of two differently fused programs: seen 2.8e-12 on a Fu entry of 0.56
        # (rk4, clean-clone CI of 65b4bb6), so the bound scales with the array and allows 1e-11.
        np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-11 * max(1.0, float(jnp.max(jnp.abs(b)))), err_msg=name)
    for name in ("l", "lx", "lu", "lxx", "lxu", "luu", "l_T", "lx_T", "lxx_T"):
        a, b = getattr(got.costs, name), getattr(vectorized.costs, name)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * max(1.0, float(jnp.max(jnp.abs(b)))), err_msg=name)
    assert np.all(np.isfinite(got.Fx)) and float(jnp.max(jnp.abs(got.Fx))) > 0.5  # not a vacuous comparison


def test_the_diagnostic_names_a_loop_that_runs_op_by_op():
    """A loop holding an 8 x 8 x 8 matrix product (Eigen's) is not one kernel; written as a
    sum of outer products (``linalg.small_matmul``) it is."""
    from borinot_jax import linalg

    def loop(A, product):
        return jax.lax.fori_loop(0, 5, lambda i, B: product(A, B) * 0.5, A)

    A = jnp.eye(8) + 0.1
    eigen = jax.jit(lambda A: loop(A, jnp.matmul)).lower(A).compile().as_text()
    small = jax.jit(lambda A: loop(A, linalg.small_matmul)).lower(A).compile().as_text()
    assert len(loops_run_op_by_op(eigen)) == 1
    assert loops_run_op_by_op(small) == []


@pytest.mark.parametrize("n", [13, 20])
def test_large_systems_are_solved_by_loops_that_stay_one_kernel(n):
    """Above linalg.UNROLL_MAX the CPU path factors and solves by column loops (a LAPACK
    custom call would keep the enclosing solver loop op by op)."""
    from borinot_jax import linalg

    rng = np.random.default_rng(n)
    A = rng.normal(size=(3, n, n))
    A = A @ A.transpose(0, 2, 1) + n * np.eye(n)
    B = rng.normal(size=(3, n, 5))
    L = jax.jit(linalg.cholesky)(A)
    np.testing.assert_allclose(L, np.linalg.cholesky(A), atol=1e-12)
    np.testing.assert_allclose(jax.jit(linalg.cho_solve)(L, B), np.linalg.solve(A, B), atol=1e-12)
    x = jax.jit(linalg.cho_solve)(L, B[..., 0])
    np.testing.assert_allclose(x, np.linalg.solve(A, B[..., :1])[..., 0], atol=1e-12)

    def update(i, M):
        return M + 1e-3 * linalg.cho_solve(linalg.cholesky(M), M)

    step = jax.jit(lambda A: jax.lax.fori_loop(0, 3, update, A))
    assert loops_run_op_by_op(step.lower(A).compile().as_text()) == []


def test_the_xla_flags_are_those_the_installed_jaxlib_knows():
    """XLA ends a process on an unknown flag in XLA_FLAGS (jaxlib 0.11 removed the fusion
    emitters' switch that 0.10 needs): the flags follow the installed jaxlib's version, and
    the installed jaxlib starts with all of them."""
    import os
    import subprocess
    import sys

    from borinot_jax._cpu import _installed_jaxlib, xla_flags_for

    assert any("fusion_emitters" in f for f in xla_flags_for((0, 10)))
    assert not any("fusion_emitters" in f for f in xla_flags_for((0, 11)))
    assert xla_flags_for(None) == xla_flags_for((0, 10))
    flags = " ".join(xla_flags_for(_installed_jaxlib()))
    env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu", BORINOT_NO_XLA_FLAGS="1")
    run = subprocess.run([sys.executable, "-c", "import jax.numpy as jnp; print(float(jnp.ones(3).sum()))"],
                         env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and run.stdout.strip() == "3.0", run.stderr[-2000:]
