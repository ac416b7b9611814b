"""Public entry points: :func:`solve` (one problem) and :func:`solve_batch` (many, sharded).

Differentiation through a solve is an explicit choice (``adjoint=``):

- :class:`ImplicitAdjoint` (default): implicit function theorem at the converged solution,
  one extra LQR sweep (see ``_adjoint.py``; none for a loss of the optimal cost alone, whose
  trajectory cotangents are symbolic zeros: the envelope theorem); exact for a converged, feasible solution,
  and as accurate as the solution is stationary: the default stop (``th_stop`` 5e-5 on the
  expected improvement) is loose for gradients. On ``bench_sagittal``, d(optimal cost)/d(tail
  mass) is 4e-4 off a finite difference at ``th_stop=1e-12`` (control-gradient residual
  1.5e-6), 3e-7 off at ``th_stop=1e-18`` and 6e-11 after 80 iterations; use a tight
  ``th_stop`` for design studies (``benchmarks/bench_design.py``).
- :class:`UnrolledAdjoint`: reverse-mode through every iteration (fixed-count loops,
  checkpointed); the reference, and usable when a solve is stopped early.
"""

from __future__ import annotations

import dataclasses
import enum
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import CustomVJPPrimal, SymbolicZero

from .._choices import parse
from .._distributed import gather, put_global, spans_processes
from ..problem import Problem
from ._adjoint import implicit_gradient
from ._results import Solution
from .fddp import FDDP, BoxFDDP, run
from .memory import check_fits
from .pool import solve_pool


@dataclasses.dataclass(frozen=True)
class ImplicitAdjoint:
    """Gradients by the implicit function theorem at the solution (one LQR sweep)."""


@dataclasses.dataclass(frozen=True)
class UnrolledAdjoint:
    """Gradients by reverse-mode differentiation of the unrolled iterations."""


def default_guess(problem: Problem):
    """xs = x0 at every node, us = 0 clipped into the bounds."""
    N = problem.horizon
    xs = jnp.broadcast_to(problem.x0, (N + 1, problem.nx))
    us = jnp.clip(jnp.zeros((N, problem.nu), problem.x0.dtype), problem.u_lb, problem.u_ub)
    return xs, us


@functools.partial(jax.custom_vjp, nondiff_argnums=(4,))
def _solve_implicit(problem, solver, xs, us, is_feasible):
    return run(problem, solver, xs, us, is_feasible)


def _solve_implicit_fwd(problem, solver, xs, us, is_feasible):
    # symbolic_zeros: each leaf arrives as a CustomVJPPrimal
    problem, solver, xs, us = jax.tree_util.tree_map(lambda a: a.value, (problem, solver, xs, us),
                                                     is_leaf=lambda a: isinstance(a, CustomVJPPrimal))
    sol = run(problem, solver, xs, us, is_feasible)
    return sol, (problem, solver, xs, us, sol.xs, sol.us)


def _solve_implicit_bwd(is_feasible, res, sol_bar: Solution):
    problem, solver, xs0, us0, xs, us = res

    def given(ct):  # None for a symbolic zero: a loss of the optimal cost alone needs no stage Hessians
        return None if isinstance(ct, SymbolicZero) else ct

    problem_bar = implicit_gradient(problem, xs, us, given(sol_bar.xs), given(sol_bar.us), given(sol_bar.cost),
                                    solver.box)
    zeros = lambda t: jax.tree_util.tree_map(jnp.zeros_like, t)  # noqa: E731
    return problem_bar, zeros(solver), zeros(xs0), zeros(us0)


_solve_implicit.defvjp(_solve_implicit_fwd, _solve_implicit_bwd, symbolic_zeros=True)


def _run(problem, solver, xs, us, is_feasible, adjoint):
    if isinstance(adjoint, UnrolledAdjoint):
        return run(problem, solver.replace(unrolled=True), xs, us, is_feasible)
    if isinstance(adjoint, ImplicitAdjoint):
        return _solve_implicit(problem, solver, xs, us, is_feasible)
    raise TypeError(f"unknown adjoint {adjoint!r}; expected ImplicitAdjoint() or UnrolledAdjoint()")


@functools.partial(jax.jit, static_argnames=("is_feasible", "adjoint"))
def _solve_jit(problem, solver, xs, us, is_feasible, adjoint):
    return _run(problem, solver, xs, us, is_feasible, adjoint)


def _guess(problem, xs_init, us_init):
    xs0, us0 = default_guess(problem)
    xs = xs0 if xs_init is None else jnp.asarray(xs_init, problem.x0.dtype)
    us = us0 if us_init is None else jnp.asarray(us_init, problem.x0.dtype)
    return xs, us


def solve(
    problem: Problem,
    solver: FDDP | None = None,
    xs_init=None,
    us_init=None,
    *,
    is_feasible: bool = False,
    adjoint=ImplicitAdjoint(),
) -> Solution:
    """Solve ``problem`` (jit-compiled once per problem structure; new data never retraces).

    Args:
      problem: the :class:`~borinot_jax.problem.Problem`.
      solver: settings; default :func:`BoxFDDP`.
      xs_init, us_init: warm start (N+1, nx), (N, nu); default :func:`default_guess`.
      is_feasible: the warm start satisfies the dynamics (e.g. it is a rollout).
      adjoint: how ``jax.grad`` differentiates the solution w.r.t. the problem's data and
        parameters: :class:`ImplicitAdjoint` (default) or :class:`UnrolledAdjoint`.

    Returns:
      :class:`~borinot_jax.solvers.Solution`; failures are status codes, never exceptions.

    Raises:
      :class:`~borinot_jax.solvers.memory.InsufficientMemoryError` before any compile when
      the solve's estimated memory exceeds what the device has free (with the numbers).
    """
    solver = BoxFDDP() if solver is None else solver
    check_fits(problem, solver)
    xs, us = _guess(problem, xs_init, us_init)
    return _solve_jit(problem, solver, xs, us, is_feasible, adjoint)


@functools.partial(jax.jit, static_argnames=("is_feasible", "adjoint"))
def _solve_batch_jit(problems, solver, xs, us, is_feasible, adjoint):
    return jax.vmap(lambda p, x, u: _run(p, solver, x, u, is_feasible, adjoint))(problems, xs, us)


class BatchSchedule(enum.StrEnum):
    """How :func:`solve_batch` runs its elements (see its ``schedule`` argument)."""

    AUTO = "auto"
    POOL = "pool"
    FUSED = "fused"


def solve_batch(
    problems: Problem,
    solver: FDDP | None = None,
    xs_init=None,
    us_init=None,
    *,
    is_feasible: bool = False,
    adjoint=ImplicitAdjoint(),
    devices=None,
    schedule: BatchSchedule = BatchSchedule.AUTO,
    pool_width: int | None = None,
    pool_shrink: int | None = None,
    chunk: int | None = None,
) -> Solution:
    """Solve a batch of problems of one structure (every traced leaf has a leading batch axis).

    Each element converges independently (its own iterations and status, as if solved alone).

    Args:
      problems: a Problem whose leaves carry a leading batch dimension B (see
        :func:`stack_problems`).
      xs_init, us_init: (B, N+1, nx), (B, N, nu) warm starts; default per-problem guesses.
      schedule: ``"pool"``: ``pool_width`` solver slots iterate, each taking the next element
        of the batch as soon as its own stops, so the batch does
        not run every element for the slowest one's iterations (:mod:`.pool`); not
        differentiable. ``"fused"``: one ``vmap`` of the whole solve (differentiable with
        ``adjoint``; with several ``devices``, default all visible ones, the batch axis is
        sharded over them, padded by repeating its last element; under ``jax.distributed`` the
        visible devices are every process's: every process calls this with the same batch, each
        solves its devices' share, and every process gets the whole solution back, as numpy-backed
        arrays on its own device). ``"auto"``: the pool for
        concrete inputs on one CPU device, fused otherwise (on a GPU a fused batch was
        measured faster than the pool: 1024 missions 3.93 s fused vs 4.31 s in a shrinking
        pool, 10.07 vs 10.73 s in a full-width one; RESULTS.md "Batches that do not wait").
      pool_width: slots of the pool; default: 1 on CPU (one core gains nothing from a vmap:
        64 tracking problems took 0.46 s with one slot, 0.94 / 1.16 s with 4 / 16 (earlier
        probes), 3.3 s fused, 0.48 s one by one in the same process; RESULTS.md), B on other
        devices.
      pool_shrink: once every element has entered the pool, move the busy slots into a pool
        this many times narrower whenever they fit (the slow tail then iterates at a narrow
        batch's cost; each narrower width is one more compile); default None: the pool keeps
        its width.
      chunk: the most iterations between two looks of the host at the pool (it looks, and
        refills, as soon as a slot's element stops); default ``solver.max_iter``.

    Raises:
      :class:`~borinot_jax.solvers.memory.InsufficientMemoryError` before any compile when
      a device's share of the batch would not fit in its free memory.
    """
    solver = BoxFDDP() if solver is None else solver
    B = jax.tree_util.tree_leaves(problems)[0].shape[0]
    devices = jax.devices() if devices is None else list(devices)
    schedule = parse(BatchSchedule, schedule)
    if pool_shrink is not None and (isinstance(pool_shrink, bool) or not isinstance(pool_shrink, int) or pool_shrink < 2):
        raise ValueError(f"pool_shrink: expected an integer >= 2 (or None: the pool keeps its width), got {pool_shrink!r}")
    traced = any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves((problems, xs_init, us_init)))
    if schedule is BatchSchedule.AUTO:
        pool_pays = not traced and len(devices) == 1 and devices[0].platform == "cpu"
        schedule = BatchSchedule.POOL if pool_pays else BatchSchedule.FUSED
    # before any work: a device's share of a fused batch, or the pool's slots, must fit
    width = pool_width or (1 if devices[0].platform == "cpu" else B)
    per_device = min(B, width) if schedule is BatchSchedule.POOL else -(-B // len(devices))
    own = [d for d in devices if d.process_index == jax.process_index()] or devices  # this process's devices
    check_fits(problems, solver, batch=per_device, device=own[0])
    if xs_init is None or us_init is None:
        xs0, us0 = jax.vmap(default_guess)(problems)
        xs_init = xs0 if xs_init is None else xs_init
        us_init = us0 if us_init is None else us_init
    args = (problems, jnp.asarray(xs_init), jnp.asarray(us_init))
    traced = traced or any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves(args))
    if schedule is BatchSchedule.POOL:
        if traced:
            raise ValueError("schedule='pool' drives its loop from the host: it cannot run under jax.jit, "
                             "jax.grad or jax.vmap; use schedule='fused'")
        return solve_pool(*args[:1], solver, *args[1:], width=width, chunk=chunk, is_feasible=is_feasible,
                          shrink=pool_shrink)
    if len(devices) > 1:
        pad = (-B) % len(devices)
        if pad:
            args = jax.tree_util.tree_map(lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)]), args)
        mesh = jax.sharding.Mesh(np.array(devices), ("batch",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
        args = put_global(args, sharding)  # several processes: each places its own devices' share
    sol = _solve_batch_jit(args[0], solver, args[1], args[2], is_feasible, adjoint)
    if len(devices) > 1 and spans_processes(devices):  # gathered whole onto every process
        return jax.tree_util.tree_map(lambda a: jnp.asarray(a[:B]), gather(sol))
    return jax.tree_util.tree_map(lambda a: a[:B], sol) if len(devices) > 1 else sol


def stack_problems(problems: list[Problem]) -> Problem:
    """Stack problems of one structure along a new leading batch axis."""
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *problems)
