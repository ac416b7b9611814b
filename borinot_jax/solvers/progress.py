"""A solve driven from the host one iteration at a time, with a per-iteration hook.

:func:`solve_with_progress` compiles three programs (initial state, one iteration, final
:class:`~borinot_jax.solvers.Solution`) from :mod:`~borinot_jax.solvers.fddp` and loops on
the host, calling ``on_iteration`` with an :class:`IterationRecord` after every iteration.
Every compiled piece can be stored in JAX's persistent compilation cache, which a host
callback inside the compiled loop (``FDDP(verbose=True)``) would prevent. The result equals
:func:`~borinot_jax.solvers.solve` with the same settings (same iterations, same
arithmetic); it is not differentiable and not batched: use it for interactive solves.

A ``KeyboardInterrupt`` (Ctrl-C, or raised by ``on_iteration``) stops the loop: the
solution is then the last completed iterate, with ``Status.INTERRUPTED``. While the loop runs,
a Ctrl-C (SIGINT, main thread, default handler) is deferred to the end of the current
iteration, so that iterate is always complete; a second Ctrl-C interrupts at once.

Example::

    from borinot_jax import solvers

    def show(r: solvers.IterationRecord):
        print(r.iteration, r.cost, r.stop)

    result = solvers.solve_with_progress(problem, solvers.BoxFDDP(), xs0, us0, on_iteration=show)
    sol, compile_s, solve_s = result          # or result.solution, result.compile_s, ...
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..problem import Problem
from . import fddp
from ._results import Solution, Status
from .memory import check_fits
from .programs import ProgramStore, host_programs


@dataclasses.dataclass(frozen=True)
class IterationRecord:
    """One solver iteration, as host numbers (the row ``iteration`` of the solution's log).

    Attributes:
      iteration: 0-based index of the iteration.
      cost: objective after the iteration (NaN if the iteration failed).
      stop: stopping criterion |d0 + d1/2| of the iteration's direction.
      step: accepted step length alpha (0 when none was accepted).
      reg: regularization of the iteration's backward pass.
      gap: max-norm of the dynamic defects before the iteration.
    """

    iteration: int
    cost: float
    stop: float
    step: float
    reg: float
    gap: float

    def line(self) -> str:
        """The progress line of ``FDDP(verbose=True)`` (columns of :data:`ITERATION_HEADER`)."""
        return fddp.format_iteration(self.iteration, self.cost, self.stop, self.step, self.reg, self.gap)


ITERATION_HEADER = fddp.ITERATION_HEADER
"""Column titles of :meth:`IterationRecord.line`."""


class ProgressSolution(NamedTuple):
    """What :func:`solve_with_progress` returns; unpacks as ``(solution, compile_s, solve_s)``.

    Attributes:
      solution: the :class:`~borinot_jax.solvers.Solution`.
      compile_s: wall-clock seconds spent compiling (or reading the compilation cache).
      solve_s: wall-clock seconds of the solve after compilation (callbacks included).
    """

    solution: Solution
    compile_s: float
    solve_s: float


def solve_with_progress(
    problem: Problem,
    solver: fddp.FDDP,
    xs_init,
    us_init,
    *,
    on_iteration: Callable[[IterationRecord], object] | None = None,
    on_compiled: Callable[[float], object] | None = None,
    max_iter: int | None = None,
    store: ProgramStore | None = None,
) -> ProgressSolution:
    """Solve from the warm start (xs_init (N+1, nx), us_init (N, nu)), one host step per iteration.

    Args:
      problem, solver: as for :func:`~borinot_jax.solvers.solve` (``solver.verbose`` should
        be off, else every line is printed twice).
      xs_init, us_init: warm start (arrays of the problem's dtype).
      on_iteration: called after every iteration with its :class:`IterationRecord`.
      on_compiled: called once with the compile time [s], before the first iteration.
      max_iter: stop the loop after this many iterations (at most ``solver.max_iter``;
        default ``solver.max_iter``) without another compilation: the compiled programs
        depend on ``solver.max_iter`` only. A solve stopped by it reports
        ``Status.MAX_ITERATIONS``.
      store: a :class:`~borinot_jax.solvers.programs.ProgramStore`: the three programs are
        read from it when this structure was exported before (no tracing), else exported
        into it. None: traced and compiled as usual.

    A ``KeyboardInterrupt`` during the iterations (Ctrl-C, or raised by ``on_iteration``)
    ends the loop: the solution is the last completed iterate with ``Status.INTERRUPTED``.

    Returns:
      :class:`ProgressSolution` ``(solution, compile_s, solve_s)``.
    """
    check_fits(problem, solver)  # before any compile
    t0 = time.perf_counter()
    init, step, finish = host_programs(problem, solver, xs_init, us_init, store)
    state = jax.block_until_ready(init(problem, solver, xs_init, us_init))  # compiles a loaded program
    compile_s = time.perf_counter() - t0
    if on_compiled is not None:
        on_compiled(compile_s)

    t0 = time.perf_counter()
    state = init(problem, solver, xs_init, us_init)
    limit = min(max_iter or solver.max_iter, solver.max_iter)
    interrupted = False
    with _deferred_sigint() as sigint:
        try:
            for i in range(limit):
                state = step(problem, solver, state)
                log, status, iteration = jax.device_get((state.log, state.status, state.iteration))
                if on_iteration is not None:
                    on_iteration(IterationRecord(i, float(log.cost[i]), float(log.stop[i]), float(log.step[i]),
                                                 float(log.reg[i]), float(log.gap[i])))
                if sigint.pending:
                    raise KeyboardInterrupt
                # fddp.is_running, on the host, with the loop's own limit
                running = (status == fddp.RUNNING or (status == 0 and not solver.terminate)) and iteration < limit
                if not running:
                    break
        except KeyboardInterrupt:
            if any(leaf.is_deleted() for leaf in jax.tree_util.tree_leaves(state) if hasattr(leaf, "is_deleted")):
                raise  # a second Ctrl-C inside a step: its input was donated, no complete iterate is left
            interrupted = True
    solution = jax.block_until_ready(finish(problem, solver, state))
    if interrupted:
        solution = solution.replace(status=jnp.asarray(Status.INTERRUPTED, solution.status.dtype))
    return ProgressSolution(solution, compile_s, time.perf_counter() - t0)


class _deferred_sigint:
    """Within ``with``: a first SIGINT sets ``pending`` (checked between iterations), a second
    raises KeyboardInterrupt at once. Only in the main thread with Python's default handler."""

    def __init__(self):
        self.pending = False
        self._previous = None

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread() and \
                signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.pending:
            raise KeyboardInterrupt
        self.pending = True

    def __exit__(self, *exc):
        if self._previous is not None:
            import signal

            signal.signal(signal.SIGINT, self._previous)
        return False
