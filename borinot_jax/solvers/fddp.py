"""Box-FDDP and its relatives (FDDP, box-DDP, DDP/iLQR), one jitted while loop.

Semantics follow Crocoddyl 3's ``SolverFDDP`` / ``SolverBoxFDDP`` (Mastalli et al. 2020,
"Crocoddyl: an efficient and versatile framework for multi-contact optimal control";
Tassa et al. 2014, "Control-limited differential dynamic programming"):

1. linearize at (xs, us): Fx, Fu, Gauss-Newton cost derivatives, defects fs (zeroed once
   the trajectory is feasible); skipped when the previous line search failed;
2. backward pass with Levenberg regularization ``reg`` on Quu and Vxx; if Quu is not
   positive definite, reg is increased (x ``reg_factor``) and the pass repeated. With box
   bounds and a feasible trajectory the gains come from a projected-Newton box-QP on
   ``[u_lb - u, u_ub - u]`` (while infeasible: unconstrained gains, Crocoddyl's rule);
3. line search over alpha = 1, 1/2, ..., 2^-9 with the FDDP rollout (gap closing, clamped
   controls) and the expected improvement dVexp = alpha (d0 + alpha d1 / 2); a step with
   dVexp >= 0 is accepted if dV > th_acceptstep dVexp (or |d0| < th_grad), an ascent
   direction (dVexp < 0, possible while closing gaps) if dV > th_acceptnegstep dVexp;
4. reg /= reg_factor if alpha > th_stepdec, reg *= reg_factor if alpha <= th_stepinc
   (failure when it reaches reg_max);
5. stop when the trajectory was feasible and |d0 + d1/2| < th_stop. A heavily damped
   direction is short, so its expected improvement is small anywhere (seen: a stop at
   reg = 1e6 with 66x Crocoddyl's cost, ``tests/test_campaign_regressions.py``). So a stop
   claimed by an iteration that started above ``reg_recheck`` (1e3) certifies nothing by
   itself: the next iteration starts at ``reg_min`` (Crocoddyl stops on the damped value).
   ``CONVERGED`` is only ever a claim at or below ``reg_recheck``, as in Crocoddyl. When the
   re-check makes no progress (the cost fell by less than th_stop before the next damped
   claim: no step was accepted as the regularization climbed back), the solve ends
   ``STALLED``, not converged and not in a cycle to max_iter. Seen in
   ``campaign_s102_00058`` at J = 16764 (Crocoddyl reaches 15.8): from that point no step
   length 1 ... 2^-9 is accepted at any regularization with the box-QP's exact gains,
   Crocoddyl's or ours (equal gains and trial costs; at reg >= 1e3 no step down to 2^-22
   even lowers the cost), because 144 thrusts sit on their upper bound and the feedback
   pushes them outward, so the model's first-order term is one-sided. The default gain
   rule, ``bound_feedback="drop"``, removes that feedback (6. below); ``"keep"`` is
   Crocoddyl's rule, ``"on_stall"`` switches from it to ``drop`` at the first stall
   instead of ending there. The threshold
   is measured, not derived: false claims were seen at 1e6 (and at 1e8 from a damped start,
   ``tests/test_solver_status.py``), genuine ones up to 1e-2.
6. gains (the one departure from Crocoddyl, by default): a free control that sits exactly
   on its bound gets no feedback row (``bound_feedback="drop"``), so the quadratic model
   matches the clamped rollout to first order; at every node where no free control sits on
   a bound the pass is Crocoddyl's bit for bit. On the 1010-mission random campaign it
   converges 750 missions against 690 with Crocoddyl's rule, to the same costs where both
   do (benchmarks/RESULTS.md "The default gain rule"). ``bound_feedback="keep"`` gives
   Crocoddyl's algorithm exactly (its iterates, to rounding: the agreement tests use it).

Failures are :class:`~borinot_jax.solvers.Status` codes in the solution, never exceptions.
"""

from __future__ import annotations

import enum
import types

import jax
import jax.numpy as jnp

from .._choices import BoundFeedback, ValueHessian, parse
from .._precision import full_float32
from .._struct import static_field, struct
from ..costs.derivatives import Hessian
from ..problem import Problem, gaps
from ._forward import RolloutKernel, Trial, forward_pass
from ._results import IterationLog, Solution, Status
from ._riccati import BackwardKernel, BackwardPass, Linearization, NodeLoop, backward_pass, linearize
from ._riccati_fused import fused_backward_pass

RUNNING = -1


class LineSearch(enum.StrEnum):
    """How step lengths are tried (a static solver setting)."""

    SEQUENTIAL = "sequential"
    PARALLEL = "parallel"


@struct
class FDDP:
    """Solver settings. Tolerances are traced (change them freely); the rest is static.

    Use the constructors :func:`BoxFDDP` (default), :func:`BoxDDP`, :func:`UnconstrainedFDDP`
    and :func:`DDP` rather than this class directly.

    Attributes:
      th_stop: stopping tolerance on |d0 + d1/2| (Crocoddyl: 5e-5 with boxes, else 1e-9).
      th_acceptstep, th_acceptnegstep, th_grad: line-search acceptance thresholds.
      th_stepdec, th_stepinc: step lengths that decrease / increase the regularization.
      reg_init, reg_min, reg_max, reg_factor: Levenberg regularization schedule.
      reg_recheck: a stop claimed by an iteration that started with more regularization
        than this (and than reg_min) is re-checked by an iteration from reg_min, and ends
        ``STALLED`` if the re-check makes no progress (module docstring, 5); at or below it
        a claim is ``CONVERGED``, as in Crocoddyl (1e3: measured).
      max_iter: iteration limit (static).
      box: enforce the control bounds (box-QP gains, clamped rollouts) (static).
      multiple_shooting: FDDP gap-closing rollouts (True) or DDP single shooting (static).
      terminate: stop at convergence (True), or always run max_iter iterations for a
        constant latency (MPC) (static).
      line_search: :class:`LineSearch` ``"sequential"`` (stop at the first accepted alpha;
        best on CPU) or ``"parallel"`` (all alphas at once; GPUs, and reverse-mode
        differentiation) (static).
      hessian: :class:`~borinot_jax.costs.Hessian` ``"gauss_newton"`` or ``"exact"`` cost
        Hessians (static).
      qp_iterations: projected-Newton iterations per node (static).
      n_alphas: number of step lengths 1, 1/2, ... tried (static).
      qp_fixed: run exactly ``qp_iterations`` box-QP iterations (static): constant latency
        and reverse-mode differentiable; slower than the early exit on a GPU too
        (:data:`GPU_LOOP_FORM`).
      node_loop: :class:`~borinot_jax.solvers.NodeLoop` ``"auto"`` (sequential on CPU,
        vectorized elsewhere), ``"sequential"`` or ``"vectorized"``: how the linearization
        visits the nodes (static; same results to rounding).
      sweep_unroll: nodes per iteration of the compiled loops of the backward pass and the
        rollouts (``lax.scan``'s ``unroll``; a value >= N unrolls them completely) (static).
      branch_free: the backward pass computes both the unconstrained and the box-QP gains at
        every node and selects, instead of branching (a GPU reads a branch's predicate on the
        host, a synchronisation per node; under ``vmap`` a branch is a select anyway) (static).
      bound_feedback: :class:`~borinot_jax._choices.BoundFeedback` (or a bool: True keep,
        False drop): the feedback of free controls that sit on their bound. ``"drop"``
        (default: none, so the quadratic model matches the clamped rollout to first order;
        ``_riccati.backward_pass``), ``"keep"`` (Crocoddyl's gains), or ``"on_stall"`` (keep
        until the solve would end ``STALLED``, then drop from reg_min on) (static).
      value_hessian: :class:`~borinot_jax._choices.ValueHessian` ``"shortcut"`` (default,
        Crocoddyl's ``Vxx = Qxx + Qxu K``) or ``"closed_loop"`` (``Qxx + K'Quu K + K'Qxu' +
        Qxu K``: equal in exact arithmetic, rounded differently) where no feedback row is
        dropped; a dropped row always takes the closed-loop form, and ``drop`` with
        ``"shortcut"`` costs what ``keep`` costs where nothing is dropped (static;
        benchmarks/RESULTS.md).
      backward_kernel: :class:`~borinot_jax.solvers.BackwardKernel` ``"scan"`` (a ``lax.scan``
        over the nodes, every device) or ``"fused"`` (the whole backward pass as one GPU kernel:
        ``_riccati_fused``; ``bound_feedback="keep"``, the ``"shortcut"`` value Hessian and the
        box-QP's early exit only, as in :data:`GPU_LOOP_FORM`; not with ``unrolled``) (static;
        the scan form's iterates to rounding).
      rollout_kernel: :class:`~borinot_jax.solvers.RolloutKernel` ``"scan"`` (a ``lax.scan``
        over the nodes, every device), ``"fused"`` (the forward pass's rollout as one GPU
        kernel, all step lengths and problems of a batch as its lanes: ``_rollout_fused``) or
        ``"lanes"`` (the same scalar code as XLA ops on lane vectors); the last two need
        dynamics steps without loops or linear-algebra primitives, not with ``unrolled``
        (static; same iterates to rounding).
      th_gap: the final check's tolerance on the max dynamic defect and on a control's bound
        violation (traced); the check allows ``1000 eps (1 + max |x|)`` more for rounding
        (float32: 1.2e-4 (1 + max |x|)).
      verify: after the solve, evaluate the defects of the final trajectory (N dynamics
        steps) and its bound violation, and report ``INFEASIBLE`` instead of ``CONVERGED``
        when either fails (static; the MPC ticks turn it off: their latency).
      verbose: print one line per iteration (cost, stop, step, reg, gap) from inside the
        compiled loop, through ``jax.debug.callback`` (static).
      unrolled: fixed-count loops only (parallel line search, fixed box-QP iterations, no
        regularization retries, a fori loop with checkpointing), so reverse-mode autodiff
        can differentiate through the iterations (static). Used by ``UnrolledAdjoint``.
    """

    th_stop: float = 5e-5
    th_acceptstep: float = 0.1
    th_acceptnegstep: float = 2.0
    th_grad: float = 1e-12
    th_stepdec: float = 0.5
    th_stepinc: float = 0.01
    reg_init: float = 1e-9
    reg_min: float = 1e-9
    reg_max: float = 1e9
    reg_factor: float = 10.0
    reg_recheck: float = 1e3
    th_gap: float = 1e-9
    max_iter: int = static_field(default=100)
    box: bool = static_field(default=True)
    multiple_shooting: bool = static_field(default=True)
    terminate: bool = static_field(default=True)
    line_search: LineSearch = static_field(default=LineSearch.SEQUENTIAL)
    hessian: Hessian = static_field(default=Hessian.GAUSS_NEWTON)
    qp_iterations: int = static_field(default=10)
    n_alphas: int = static_field(default=10)
    qp_fixed: bool = static_field(default=False)
    node_loop: NodeLoop = static_field(default=NodeLoop.AUTO)
    sweep_unroll: int = static_field(default=1)
    branch_free: bool = static_field(default=False)
    bound_feedback: BoundFeedback = static_field(default=BoundFeedback.DROP)
    value_hessian: ValueHessian = static_field(default=ValueHessian.SHORTCUT)
    backward_kernel: BackwardKernel = static_field(default=BackwardKernel.SCAN)
    rollout_kernel: RolloutKernel = static_field(default=RolloutKernel.SCAN)
    unrolled: bool = static_field(default=False)
    verify: bool = static_field(default=True)
    verbose: bool = static_field(default=False)

    def __post_init__(self):
        object.__setattr__(self, "line_search", parse(LineSearch, self.line_search))
        object.__setattr__(self, "hessian", parse(Hessian, self.hessian))
        object.__setattr__(self, "node_loop", parse(NodeLoop, self.node_loop))
        object.__setattr__(self, "bound_feedback", BoundFeedback.of(self.bound_feedback))
        object.__setattr__(self, "value_hessian", parse(ValueHessian, self.value_hessian))
        object.__setattr__(self, "backward_kernel", parse(BackwardKernel, self.backward_kernel))
        if self.backward_kernel is BackwardKernel.FUSED:
            unsupported = [f"{name}={value!r}" for name, value, ok in (
                ("bound_feedback", self.bound_feedback.value, self.bound_feedback is BoundFeedback.KEEP),
                ("value_hessian", self.value_hessian.value, self.value_hessian is ValueHessian.SHORTCUT),
                ("qp_fixed", self.qp_fixed, not self.qp_fixed),
                ("unrolled", self.unrolled, not self.unrolled)) if not ok]
            if unsupported:
                raise ValueError("backward_kernel='fused' implements bound_feedback='keep', the shortcut value "
                                 f"Hessian and the box-QP's early exit, not differentiation; got {', '.join(unsupported)}")
        object.__setattr__(self, "rollout_kernel", parse(RolloutKernel, self.rollout_kernel))
        if self.rollout_kernel is not RolloutKernel.SCAN and self.unrolled:
            raise ValueError(f"rollout_kernel={self.rollout_kernel.value!r} is not differentiable: it cannot run with "
                             "unrolled=True (use the implicit adjoint, or rollout_kernel='scan')")
        if isinstance(self.sweep_unroll, bool) or not isinstance(self.sweep_unroll, int) or self.sweep_unroll < 1:
            raise ValueError(f"sweep_unroll must be an integer >= 1 (nodes per loop iteration), got {self.sweep_unroll!r}")


#: The loop form measured fastest on a GPU (benchmarks/RESULTS.md "The backward pass as one
#: kernel" and "The rollout as scalar code"): every step length at once, the backward pass as
#: one Pallas/Triton kernel for all nodes (``_riccati_fused``: 9.6 vs 42 ms for the 255-node
#: mission on an H100), and the rollouts as the node's scalar code in XLA ops over (problem,
#: step length) lanes (``rollout_kernel="lanes"``, ``_rollout_fused``: 11.6 vs 22.8 ms for the
#: ten step lengths of that mission on an H200; one mission solved in 0.244 vs 0.451 s, the
#: same 14 iterations). ``BoxFDDP(**GPU_LOOP_FORM)``; the defaults are the CPU's form. The
#: same iterates as the scan form with ``bound_feedback="keep"`` to rounding (tests/test_solver_lqr.py,
#: tests/test_riccati_fused.py, tests/test_rollout_fused.py). On a CPU both run slower than
#: the defaults (the kernel in Pallas's interpreter; the lane ops 1.5-4x the scan). The lane
#: rollout needs a node program of elementwise arithmetic (``_scalar_program``: no loops,
#: gathers or linear-algebra primitives in the dynamics step); other problems take
#: ``dict(GPU_LOOP_FORM, rollout_kernel="scan")``. Lost: ``branch_free=True`` in place of the
#: kernel, a fixed box-QP count (``qp_fixed``: 110 vs 42 ms), the rollout as one Triton kernel
#: (``rollout_kernel="fused"``: its compile ran past 4.6 minutes), the lane loop unrolled 4
#: nodes per iteration (9.1 vs 11.6 ms for a 166 s compile). The kernel implements Crocoddyl's
#: gain rule only, so this form has ``bound_feedback="keep"``, not the CPU default's ``drop``
#: (the GPU campaign with both: benchmarks/RESULTS.md "The default gain rule").
GPU_LOOP_FORM = types.MappingProxyType(
    {"line_search": "parallel", "backward_kernel": "fused", "rollout_kernel": "lanes", "bound_feedback": "keep"})


def BoxFDDP(**options) -> FDDP:
    """Control-limited FDDP (Crocoddyl's SolverBoxFDDP: box-QP gains, gap closing; its exact
    algorithm with ``bound_feedback="keep"``, see the module docstring, 6)."""
    return FDDP(**{"box": True, "multiple_shooting": True, "th_stop": 5e-5, **options})


def BoxDDP(**options) -> FDDP:
    """Control-limited DDP (single shooting)."""
    return FDDP(**{"box": True, "multiple_shooting": False, "th_stop": 5e-5, **options})


def UnconstrainedFDDP(**options) -> FDDP:
    """FDDP without control bounds (Crocoddyl's SolverFDDP)."""
    return FDDP(**{"box": False, "multiple_shooting": True, "th_stop": 1e-9, **options})


def DDP(**options) -> FDDP:
    """Unconstrained DDP / iLQR with Gauss-Newton costs (Crocoddyl's SolverDDP)."""
    return FDDP(**{"box": False, "multiple_shooting": False, "th_stop": 1e-9, **options})


@struct
class SolverState:
    """Loop carry of :func:`run`."""

    # the iterate
    xs: jax.Array
    us: jax.Array
    k: jax.Array
    K: jax.Array
    lin: Linearization
    recalc: jax.Array
    is_feasible: jax.Array
    was_feasible: jax.Array
    # schedule and termination
    reg: jax.Array
    cost: jax.Array
    stop: jax.Array
    unproven: jax.Array  # the last iteration's stop was computed under damping and not yet re-checked
    claim_cost: jax.Array  # the cost at the last stop claimed under damping (inf: none yet)
    dropped: jax.Array  # bound_feedback "on_stall": the feedback on bounds was dropped after a stall
    iteration: jax.Array
    status: jax.Array
    # logging
    log: IterationLog


def _direction(problem: Problem, solver: FDDP, s: SolverState, lin: Linearization) -> tuple[jax.Array, BackwardPass]:
    """Backward pass, increasing the regularization until Quu is positive definite."""
    fs = jnp.where(s.is_feasible, 0.0, lin.fs)
    inf = jnp.inf
    use_box = jnp.asarray(solver.box) & s.is_feasible
    du_lb = jnp.where(use_box, problem.u_lb - s.us, -inf)
    du_ub = jnp.where(use_box, problem.u_ub - s.us, inf)

    def attempt(reg):
        if solver.backward_kernel is BackwardKernel.FUSED:
            return fused_backward_pass(lin, fs, du_lb, du_ub, reg, solver.qp_iterations, problem.dt > 0)
        return backward_pass(lin, fs, du_lb, du_ub, reg, solver.qp_iterations, solver.qp_fixed or solver.unrolled,
                             problem.dt > 0, unroll=solver.sweep_unroll, branch_free=solver.branch_free,
                             bound_feedback=solver.bound_feedback, dropped=s.dropped,
                             value_hessian=solver.value_hessian)

    if solver.unrolled:
        return s.reg, attempt(s.reg)

    # One backward pass in the compiled program: the loop starts "failed" at reg / factor.
    def cond(carry):
        reg, bw = carry
        return ~bw.ok & (reg < solver.reg_max)

    def body(carry):
        reg, _ = carry
        reg = jnp.minimum(reg * solver.reg_factor, solver.reg_max)
        return reg, attempt(reg)

    N, nu = s.us.shape
    placeholder = BackwardPass.zeros(N, lin.Fx.shape[-1], nu, s.cost.dtype)
    return jax.lax.while_loop(cond, body, (s.reg / solver.reg_factor, placeholder))


def _improvement(solver: FDDP, bw: BackwardPass, trial: Trial, alpha):
    """(d0, d1, dVexp) for a trial at step length alpha."""
    if solver.multiple_shooting:
        d0 = bw.dg_u + bw.dg_gap + trial.dv
        d1 = bw.dq_u + bw.dq_gap - 2.0 * trial.dv
    else:
        d0, d1 = bw.dg_u, bw.dq_u
    return d0, d1, alpha * (d0 + 0.5 * alpha * d1)


def _accept(solver: FDDP, s: SolverState, trial: Trial, d0, dVexp):
    dV = s.cost - trial.cost
    if solver.multiple_shooting:
        ok = jnp.where(
            dVexp >= 0,
            (jnp.abs(d0) < solver.th_grad) | (dV > solver.th_acceptstep * dVexp),
            dV > solver.th_acceptnegstep * dVexp,
        )
    else:
        ok = (dVexp >= 0) & ((jnp.abs(d0) < solver.th_grad) | ~s.is_feasible | (dV > solver.th_acceptstep * dVexp))
    return ok & jnp.isfinite(trial.cost)


def _line_search(problem: Problem, solver: FDDP, s: SolverState, fs, bw: BackwardPass):
    """Returns (accepted, alpha, trial, d0, d1) for the first accepted alpha (or the last tried)."""

    def try_alpha(alpha):
        trial = forward_pass(problem, s.xs, s.us, bw.k, bw.K, fs, bw.Vxx, alpha, solver.box, solver.multiple_shooting,
                             solver.sweep_unroll, solver.rollout_kernel)
        d0, d1, dVexp = _improvement(solver, bw, trial, alpha)
        return _accept(solver, s, trial, d0, dVexp), trial, d0, d1

    alphas = 0.5 ** jnp.arange(solver.n_alphas, dtype=s.cost.dtype)
    if solver.line_search is LineSearch.PARALLEL or solver.unrolled:
        ok, trials, d0s, d1s = jax.vmap(try_alpha)(alphas)
        i = jnp.where(jnp.any(ok), jnp.argmax(ok), solver.n_alphas - 1)
        pick = lambda a: a[i]  # noqa: E731
        return ok[i], alphas[i], jax.tree_util.tree_map(pick, trials), d0s[i], d1s[i]

    # One forward pass in the compiled program: the loop starts before alpha_0.
    zero = jnp.zeros((), s.cost.dtype)
    empty = (jnp.asarray(False), Trial.zeros(*s.us.shape[:1], s.xs.shape[-1], s.us.shape[-1], s.cost.dtype), zero, zero)

    def cond(c):
        i, (ok, *_rest) = c
        return ~ok & (i < solver.n_alphas - 1)

    def body(c):
        i, _ = c
        return i + 1, try_alpha(alphas[i + 1])

    i, (ok, trial, d0, d1) = jax.lax.while_loop(cond, body, (jnp.asarray(-1), empty))
    return ok, alphas[i], trial, d0, d1


ITERATION_HEADER = f"{'iter':>5} {'cost':>14} {'stop':>10} {'step':>8} {'reg':>9} {'max gap':>9}"


def format_iteration(i, cost, stop, step, reg, gap) -> str:
    """One progress line (columns of ITERATION_HEADER)."""
    return f"{int(i):5d} {float(cost):14.7g} {float(stop):10.3e} {float(step):8.4f} {float(reg):9.1e} {float(gap):9.2e}"


def print_iteration(i, cost, stop, step, reg, gap):
    """The progress line of ``FDDP(verbose=True)`` (see ITERATION_HEADER)."""
    print(format_iteration(i, cost, stop, step, reg, gap), flush=True)


@full_float32
def iterate(problem: Problem, solver: FDDP, s: SolverState) -> SolverState:
    """One FDDP iteration (see the module docstring)."""
    lin = jax.lax.cond(s.recalc, lambda: linearize(problem, s.xs, s.us, solver.hessian, solver.node_loop), lambda: s.lin)
    finite = lin.all_finite()
    gap = jnp.where(s.is_feasible, 0.0, jnp.max(jnp.abs(lin.fs)))
    fs = jnp.where(s.is_feasible, 0.0, lin.fs)
    cost = jnp.where(s.recalc, lin.cost, s.cost)
    s = s.replace(cost=cost)
    reg, bw = _direction(problem, solver, s, lin)
    ok, alpha, trial, d0, d1 = _line_search(problem, solver, s, fs, bw)

    was_feasible = jnp.where(ok, s.is_feasible, s.was_feasible)
    if solver.multiple_shooting:
        is_feasible = jnp.where(ok, was_feasible | (alpha == 1.0), s.is_feasible)
    else:
        is_feasible = jnp.where(ok, True, s.is_feasible)
    xs = jnp.where(ok, trial.xs, s.xs)
    us = jnp.where(ok, trial.us, s.us)
    new_cost = jnp.where(ok, trial.cost, s.cost)
    step = jnp.where(ok, alpha, 0.0)

    reg_after = jnp.where(alpha > solver.th_stepdec, jnp.maximum(reg / solver.reg_factor, solver.reg_min), reg)
    increase = alpha <= solver.th_stepinc
    reg_after = jnp.where(increase, jnp.minimum(reg * solver.reg_factor, solver.reg_max), reg_after)
    stop = jnp.abs(d0 + 0.5 * d1)
    # A stop under damping is re-checked by an iteration from reg_min (module docstring, 5);
    # when the re-check gained less than th_stop since the previous damped claim, it stalled.
    claim = was_feasible & (stop < solver.th_stop)
    damped = s.reg > jnp.maximum(solver.reg_recheck, solver.reg_min)
    rechecked = s.claim_cost - s.cost < solver.th_stop
    unproven = damped & ~rechecked
    reg_after = jnp.where(claim & unproven, jnp.asarray(solver.reg_min, reg_after.dtype), reg_after)
    claim_cost = jnp.where(claim & damped, s.cost, s.claim_cost)

    stalled = claim & damped & rechecked
    dropped = s.dropped
    if solver.bound_feedback is BoundFeedback.ON_STALL:  # the first stall: on from reg_min without feedback on bounds
        escape = stalled & ~s.dropped
        stalled = stalled & s.dropped
        reg_after = jnp.where(escape, jnp.asarray(solver.reg_min, reg_after.dtype), reg_after)
        claim_cost = jnp.where(escape, jnp.inf, claim_cost)
        dropped = s.dropped | escape
        unproven = unproven | escape  # finish() of a fixed-count loop must not call it converged

    status = jnp.asarray(RUNNING)
    status = jnp.where(increase & (reg_after >= solver.reg_max), Status.LINE_SEARCH_FAILED, status)
    status = jnp.where(claim & ~damped, Status.CONVERGED, status)
    status = jnp.where(stalled, Status.STALLED, status)
    status = jnp.where(~bw.ok, Status.BACKWARD_PASS_FAILED, status)
    status = jnp.where(~finite, Status.NONFINITE, status)
    failed = ~finite | ~bw.ok

    i = s.iteration
    log = IterationLog(
        cost=s.log.cost.at[i].set(jnp.where(failed, jnp.nan, new_cost)),
        stop=s.log.stop.at[i].set(stop),
        step=s.log.step.at[i].set(step),
        reg=s.log.reg.at[i].set(reg),
        gap=s.log.gap.at[i].set(gap),
    )
    if solver.verbose:
        jax.debug.callback(print_iteration, i, new_cost, stop, step, reg, gap, ordered=True)
    keep = lambda new, old: jnp.where(failed, old, new)  # noqa: E731
    return SolverState(
        xs=keep(xs, s.xs), us=keep(us, s.us), k=keep(bw.k, s.k), K=keep(bw.K, s.K), lin=lin,
        recalc=ok & ~failed, is_feasible=keep(is_feasible, s.is_feasible), was_feasible=keep(was_feasible, s.was_feasible),
        reg=keep(reg_after, s.reg), cost=keep(new_cost, s.cost), stop=stop, unproven=unproven, claim_cost=claim_cost,
        dropped=dropped,
        iteration=i + 1, status=status, log=log,
    )


@full_float32
def initial_state(problem: Problem, solver: FDDP, xs, us, is_feasible) -> SolverState:
    # A placeholder: iteration 0 linearizes (recalc=True), so linearize is traced once.
    N, nu = us.shape
    ndx = problem.dynamics.difference(problem.x0, problem.x0).shape[-1]
    dtype = xs.dtype
    lin = Linearization.zeros(N, xs.shape[-1], ndx, nu, dtype)
    return SolverState(
        xs=xs, us=us, k=jnp.zeros((N, nu), dtype), K=jnp.zeros((N, nu, ndx), dtype), lin=lin,
        recalc=jnp.asarray(True), is_feasible=jnp.asarray(is_feasible), was_feasible=jnp.asarray(False),
        reg=jnp.asarray(solver.reg_init, dtype), cost=lin.cost, stop=jnp.asarray(jnp.inf, dtype),
        unproven=jnp.asarray(False), claim_cost=jnp.asarray(jnp.inf, dtype), dropped=jnp.asarray(False), iteration=jnp.asarray(0), status=jnp.asarray(RUNNING), log=IterationLog.empty(solver.max_iter, dtype),
    )


def is_running(solver: FDDP, s: SolverState):
    """Whether :func:`iterate` should be called again."""
    done = (s.status != RUNNING) & ((s.status != Status.CONVERGED) | jnp.asarray(solver.terminate))
    return ~done & (s.iteration < solver.max_iter)


@full_float32
def finish(problem: Problem, solver: FDDP, s: SolverState) -> Solution:
    """The :class:`Solution` of a final loop state."""
    if not solver.terminate or solver.unrolled:
        converged = (s.status == RUNNING) & s.was_feasible & (s.stop < solver.th_stop) & ~s.unproven
        s = s.replace(status=jnp.where(converged, Status.CONVERGED, s.status))
    status = jnp.where(s.status == RUNNING, Status.MAX_ITERATIONS, s.status)
    violation = bound_violation(problem, s.us)
    if solver.verify:  # the final check: the trajectory itself, not the solver's flags
        gap = jnp.max(jnp.abs(gaps(problem, s.xs, s.us)))
        eps = jnp.finfo(s.xs.dtype).eps
        tol = solver.th_gap + 1e3 * eps * (1.0 + jnp.max(jnp.abs(s.xs)))
        bad = ~(gap <= tol) | (jnp.asarray(solver.box) & ~(violation <= tol))
        status = jnp.where((status == Status.CONVERGED) & bad, Status.INFEASIBLE, status)
    else:  # a feasible trajectory has no gaps: skip the N dynamics evaluations then
        gap = jax.lax.cond(s.is_feasible, lambda: jnp.zeros((), s.cost.dtype),
                           lambda: jnp.max(jnp.abs(gaps(problem, s.xs, s.us))))
    return Solution(
        xs=s.xs, us=s.us, K=s.K, k=s.k, cost=s.cost, stop=s.stop, gap=gap, bound_violation=violation,
        iterations=s.iteration, status=status, feasible=s.is_feasible, reg=s.reg, log=s.log,
    )


def bound_violation(problem: Problem, us):
    """max(0, u_lb - u, u - u_ub) over every node and control (0 inside the bounds)."""
    excess = jnp.maximum(problem.u_lb - us, us - problem.u_ub)
    return jnp.maximum(jnp.max(excess), 0.0).astype(us.dtype)


def step(problem: Problem, solver: FDDP, s: SolverState) -> SolverState:
    """One iteration, as the loop of :func:`run` applies it (for host-driven loops)."""
    s = iterate(problem, solver, s)
    if not solver.terminate:  # keep iterating after convergence (constant latency)
        s = s.replace(status=jnp.where(s.status == Status.CONVERGED, RUNNING, s.status))
    return s


@full_float32
def run(problem: Problem, solver: FDDP, xs, us, is_feasible=False) -> Solution:
    """Solve from the warm start (xs (N+1, nx), us (N, nu)); a pure, jittable function.

    Equivalent to ``initial_state``, then ``step`` while ``is_running``, then ``finish``.
    """
    s0 = initial_state(problem, solver, xs, us, is_feasible)

    def body(s: SolverState):
        return step(problem, solver, s)

    def running(s: SolverState):
        return is_running(solver, s)

    if solver.terminate and not solver.unrolled:
        s = jax.lax.while_loop(running, body, s0)
    else:
        stepper = jax.checkpoint(body) if solver.unrolled else body
        s = jax.lax.fori_loop(0, solver.max_iter, lambda i, s: jax.lax.cond(running(s), stepper, lambda s: s, s), s0)
    return finish(problem, solver, s)
