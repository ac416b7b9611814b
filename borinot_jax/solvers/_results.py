"""Solver outcomes, reported as codes inside jit (never as exceptions from XLA)."""

from __future__ import annotations

import enum

import jax
import jax.numpy as jnp

from .._struct import struct


class Status(enum.IntEnum):
    """Why a solve stopped. ``Status(code).message`` explains it."""

    CONVERGED = 0
    MAX_ITERATIONS = 1
    NONFINITE = 2
    LINE_SEARCH_FAILED = 3
    BACKWARD_PASS_FAILED = 4
    INTERRUPTED = 5  # only from the host-driven loop (solve_with_progress): Ctrl-C
    INFEASIBLE = 6  # the stop criterion held, the final check of the trajectory did not
    STALLED = 7  # the stop held only under heavy damping, and an undamped re-check found no step

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    Status.CONVERGED: "converged: the trajectory is feasible and the expected improvement is below th_stop",
    Status.MAX_ITERATIONS: "stopped at max_iter before converging; increase max_iter or warm-start",
    Status.NONFINITE: "non-finite values (NaN/inf) in the problem data, cost or derivatives",
    Status.LINE_SEARCH_FAILED: "no step length was accepted and the regularization reached reg_max",
    Status.BACKWARD_PASS_FAILED: "the backward pass failed (Quu not positive definite) even at reg_max",
    Status.INTERRUPTED: "interrupted (Ctrl-C): the result is the last completed iterate",
    Status.INFEASIBLE: ("the stopping criterion held, but the final trajectory does not satisfy the dynamics "
                        "(max defect above th_gap) or the control bounds: not a solution"),
    Status.STALLED: ("stalled: the expected improvement fell below th_stop only under heavy regularization "
                     "(reg > reg_recheck), where every direction is short, and the re-check from reg_min "
                     "found no acceptable step at any regularization: not a proven optimum (typically "
                     "controls on their bounds whose feedback pushes them outward, so the quadratic model "
                     "predicts a descent no rollout realizes)"),
}


@struct
class IterationLog:
    """Per-iteration history, arrays of length max_iter; entries past ``iterations`` are NaN.

    Attributes:
      cost: objective after the iteration.
      stop: stopping criterion |d0 + d1/2| of the iteration's direction.
      step: accepted step length alpha (0 when none was accepted).
      reg: regularization used by the iteration's backward pass.
      gap: max-norm of the dynamic defects before the iteration.
    """

    cost: jax.Array
    stop: jax.Array
    step: jax.Array
    reg: jax.Array
    gap: jax.Array

    @staticmethod
    def empty(n: int, dtype) -> IterationLog:
        nan = jnp.full((n,), jnp.nan, dtype)
        return IterationLog(nan, nan, nan, nan, nan)


@struct
class Solution:
    """The result of a solve (a pytree: batch it, index it, save it).

    Attributes:
      xs: (N+1, nx) optimal states. us: (N, nu) optimal controls.
      K: (N, nu, ndx) feedback gains, u = us[k] + K[k] (x (-) xs[k]) near the optimum.
      k: (N, nu) last feed-forward step (for diagnostics).
      cost: objective value. stop: last stopping criterion.
      gap: max-norm of the dynamic defects of (xs, us), evaluated after the solve (the
        solver's own ``verify``; without it 0 when the solver's flag says feasible).
      bound_violation: how far us leaves [u_lb, u_ub] at most (0 inside; in control units).
      iterations: number of iterations run. status: a :class:`Status` code (int);
        ``CONVERGED`` only when the stop criterion held *and* the final check found the
        defects below the solver's ``th_gap`` and (box solvers) the controls in their bounds.
      feasible: the solver's flag: the last accepted step closed the gaps.
      reg: final regularization. log: :class:`IterationLog`.
    """

    xs: jax.Array
    us: jax.Array
    K: jax.Array
    k: jax.Array
    cost: jax.Array
    stop: jax.Array
    gap: jax.Array
    bound_violation: jax.Array
    iterations: jax.Array
    status: jax.Array
    feasible: jax.Array
    reg: jax.Array
    log: IterationLog

    @property
    def converged(self):
        return self.status == Status.CONVERGED

    def describe(self) -> str:
        """One line for humans (unbatched solutions only)."""
        s = Status(int(self.status))
        return (f"{s.name.lower()}: cost {float(self.cost):.6g}, {int(self.iterations)} iterations, "
                f"stop {float(self.stop):.2e}, max gap {float(self.gap):.2e} ({s.message})")
