"""Linearization of a problem at a trajectory, and the (box-)DDP backward pass.

Conventions: the control update is ``u = u_bar + alpha k + K (x (-) x_bar)``; the value
function at node k is ``V(x_bar (+) dx) ~ V + Vx.dx + 1/2 dx.Vxx.dx``. As in Crocoddyl's
FDDP, the stored ``Vx`` already includes the gap term ``Vxx fs``, and the regularization
``reg`` is added to both ``Quu`` and ``Vxx``.
"""

from __future__ import annotations

import enum

import jax
import jax.numpy as jnp

from .. import linalg
from .._choices import BoundFeedback, ValueHessian, parse
from .._cpu import tracing_for_cpu
from .._struct import struct
from ..costs.derivatives import CostDerivatives, Hessian, node_cost_derivatives, terminal_cost_derivatives
from ..problem import Problem
from ._box_qp import solve_box_qp


@struct
class Linearization:
    """Dynamics and cost derivatives along (xs, us) (running quantities have leading N).

    Attributes:
      x_next: (N, nx) f(xs_k, us_k). Fx: (N, ndx, ndx). Fu: (N, ndx, nu).
      fs: (N+1, ndx) defects, fs_0 = x0 (-) xs_0, fs_{k+1} = f(xs_k, us_k) (-) xs_{k+1}.
      costs: :class:`~borinot_jax.costs.CostDerivatives`. cost: total objective.
    """

    x_next: jax.Array
    Fx: jax.Array
    Fu: jax.Array
    fs: jax.Array
    costs: CostDerivatives
    cost: jax.Array

    @staticmethod
    def zeros(N: int, nx: int, ndx: int, nu: int, dtype) -> Linearization:
        """A placeholder of the right shapes (filled by the first linearization)."""
        z = lambda *shape: jnp.zeros(shape, dtype)  # noqa: E731
        costs = CostDerivatives(z(N), z(N, ndx), z(N, nu), z(N, ndx, ndx), z(N, ndx, nu), z(N, nu, nu), z(), z(ndx), z(ndx, ndx))
        return Linearization(z(N, nx), z(N, ndx, ndx), z(N, ndx, nu), z(N + 1, ndx), costs, z())

    def all_finite(self):
        leaves = jax.tree_util.tree_leaves(self)
        return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in leaves]))


class NodeLoop(enum.StrEnum):
    """How :func:`linearize` visits the N running nodes (a static solver setting).

    ``sequential``: a ``lax.map`` loop, one node at a time. On CPU the loop compiles into one
    kernel (``_cpu.py``'s ``xla_cpu_small_while_loop_byte_threshold``, with every matrix
    product of the dynamics and cost derivatives written as ``linalg.small_matmul``), where
    the vectorized form pays XLA:CPU's per-op dispatch on each of its ≈ 600 ops: 0.43 vs
    0.60 ms at 35 nodes, 2.4 vs 3.4 ms at 255 (RESULTS.md). ``vectorized``: ``vmap`` over the
    nodes, a few wide kernels (the GPU's form). ``auto``: sequential when tracing for the CPU,
    vectorized otherwise.
    """

    AUTO = "auto"
    SEQUENTIAL = "sequential"
    VECTORIZED = "vectorized"


class BackwardKernel(enum.StrEnum):
    """How the backward pass is compiled (a static solver setting).

    ``scan``: :func:`backward_pass`, a ``lax.scan`` over the nodes (every device; on a GPU
    each node costs tens of small kernel launches). ``fused``: the same recursion as one
    Pallas/Triton kernel for all nodes (``_riccati_fused``; a GPU form: on a CPU it runs in
    Pallas's interpreter, correct but slow). ``fused`` covers ``bound_feedback="keep"`` with
    the ``"shortcut"`` value Hessian and the box-QP's early exit, and is not differentiable.
    """

    SCAN = "scan"
    FUSED = "fused"


def resolve_node_loop(choice) -> NodeLoop:
    choice = parse(NodeLoop, choice)
    if choice is NodeLoop.AUTO:
        return NodeLoop.SEQUENTIAL if tracing_for_cpu() else NodeLoop.VECTORIZED
    return choice


def linearize(problem: Problem, xs, us, hessian: Hessian = Hessian.GAUSS_NEWTON,
              node_loop: NodeLoop = NodeLoop.AUTO) -> Linearization:
    """Dynamics and cost derivatives at (xs (N+1, nx), us (N, nu)); ``node_loop``: :class:`NodeLoop`."""
    dyn, cost, params = problem.dynamics, problem.cost, problem.params

    def node(x, u, dt, data, x_following, mode):
        x_next, Fx, Fu = dyn.step_jacobians(params, x, u, dt, mode)
        return (x_next, Fx, Fu, dyn.difference(x_following, x_next),
                node_cost_derivatives(cost, params, dyn, x, u, data, dt, hessian))

    nodes = (xs[:-1], us, problem.dt, cost.running, xs[1:], problem.modes)
    if resolve_node_loop(node_loop) is NodeLoop.SEQUENTIAL:
        x_next, Fx, Fu, f, running = jax.lax.map(lambda a: node(*a), nodes)
    else:
        x_next, Fx, Fu, f, running = jax.vmap(node)(*nodes)
    fs = jnp.concatenate([dyn.difference(xs[0], problem.x0)[None], f], axis=0)
    costs = CostDerivatives(*running, *terminal_cost_derivatives(cost, params, dyn, xs[-1], hessian))
    return Linearization(x_next, Fx, Fu, fs, costs, jnp.sum(costs.l) + costs.l_T)


@struct
class BackwardPass:
    """Gains and value-function derivatives of one backward pass.

    Attributes:
      k: (N, nu) feed-forward steps. K: (N, nu, ndx) feedback gains.
      Vx: (N+1, ndx), Vxx: (N+1, ndx, ndx) value derivatives (gap term included in Vx).
      Qu: (N, nu) control gradients with clamped components zeroed (Crocoddyl's).
      free: (N, nu) bool, components not clamped by the box-QP.
      dg_u, dq_u: control terms of the expected improvement, sum Qu.k' and -sum k'.Quu.k'
        with k' = -k (Crocoddyl's sign convention for d = (d0, d1)).
      dg_gap, dq_gap: FDDP's gap terms, -sum Vx.fs and sum fs.Vxx.fs.
      ok: all finite (Quu was positive definite at every node).
    """

    k: jax.Array
    K: jax.Array
    Vx: jax.Array
    Vxx: jax.Array
    Qu: jax.Array
    free: jax.Array
    dg_u: jax.Array
    dq_u: jax.Array
    dg_gap: jax.Array
    dq_gap: jax.Array
    ok: jax.Array

    @staticmethod
    def zeros(N: int, ndx: int, nu: int, dtype) -> BackwardPass:
        z = lambda *shape: jnp.zeros(shape, dtype)  # noqa: E731
        return BackwardPass(z(N, nu), z(N, nu, ndx), z(N + 1, ndx), z(N + 1, ndx, ndx), z(N, nu),
                            jnp.zeros((N, nu), bool), z(), z(), z(), z(), jnp.asarray(False))


def backward_pass(
    lin: Linearization, fs, du_lb, du_ub, reg, qp_iterations: int, qp_fixed: bool = False, timed=None,
    unroll: int = 1, branch_free: bool = False, bound_feedback=BoundFeedback.DROP, dropped=None,
    value_hessian=ValueHessian.SHORTCUT,
) -> BackwardPass:
    """Riccati recursion with projected-Newton box-QP gains.

    Args:
      lin: linearization at the current trajectory.
      fs: (N+1, ndx) defects to use (zeros when the trajectory is feasible).
      du_lb, du_ub: (N, nu) bounds on the control step (u_lb - u, u_ub - u; +-inf: none).
      reg: Levenberg regularization added to Quu and Vxx.
      timed: (N,) bool, nodes of positive duration (default: all). A zero-duration node (a
        mission's horizon padding) is the identity with no cost, so (Vx, Vxx) pass through it
        unchanged: it gets no Vxx regularization, and a padded problem takes exactly the
        iterates of the unpadded one (tests/test_solver_lqr.py, test_padding_is_neutral).
      unroll: nodes per iteration of the compiled loop (``lax.scan``'s ``unroll``).
      branch_free: compute both the unconstrained and the box-QP gains and select, instead
        of a ``lax.cond`` (on a GPU a conditional reads its predicate on the host: a
        synchronisation per node).
      bound_feedback: :class:`~borinot_jax._choices.BoundFeedback`. ``keep``: Crocoddyl's
        gains: a control the box-QP leaves free keeps its feedback row even where it sits on
        its bound, so the rollout's ``K dx`` can push it outward, into the clamp the model does
        not see (its first-order term is then wrong: ``campaign_s102_00058``,
        benchmarks/RESULTS.md). ``drop``: such controls get no feedback (the feedback is
        re-solved on the other free controls). ``Vx = Qx + K'Qu`` is the closed-loop costate
        of any K (first-order exact for the rollout, which now clamps nothing to first
        order), and ``Vxx = Qxx + K'Quu K + K'Qxu' + Qxu K`` the closed-loop Hessian of any K
        (the optimal-K shortcut ``Qxx + Qxu K`` no longer applies). ``on_stall``: the traced
        bool ``dropped`` chooses between the two per node: a ``lax.cond`` (``keep``'s values
        bit for bit while False: tests/test_solver_lqr.py), or with ``branch_free`` both and
        a select (equal to rounding: XLA fuses the select's operands differently).
      value_hessian: :class:`~borinot_jax._choices.ValueHessian`: ``shortcut`` (Crocoddyl's
        ``Qxx + Qxu K``) or ``closed_loop`` (``Qxx + K'Quu K + K'Qxu' + Qxu K``) where no
        feedback row is dropped. ``drop`` with ``shortcut`` (the solver's default) branches per
        node (a ``lax.cond``, or a select with ``branch_free``): the nodes where no free control
        sits on a bound take ``keep``'s values bit for bit and only the others pay for the
        re-solve and its closed-loop Hessian; ``drop`` with ``closed_loop`` forms every node's
        value Hessian the closed-loop way. (``on_stall``: the form applies before its switch;
        after it, ``drop``'s closed-loop form at every node.)
    """
    bound_feedback = BoundFeedback.of(bound_feedback)
    value_hessian = parse(ValueHessian, value_hessian)
    if bound_feedback is BoundFeedback.ON_STALL and dropped is None:
        raise ValueError("bound_feedback='on_stall' needs the traced flag dropped")
    c = lin.costs
    ndx = lin.Fx.shape[-1]
    eye_x = jnp.eye(ndx, dtype=lin.Fx.dtype)
    nu = lin.Fu.shape[-1]
    eye_u = jnp.eye(nu, dtype=lin.Fx.dtype)

    VxN, VxxN = terminal_value(lin, fs, reg)

    def node(carry, inp):
        Vx, Vxx = carry
        Fx, Fu, lx, lu, lxx, lxu, luu, f, lb, ub, has_time = inp
        F = jnp.concatenate([Fx, Fu], axis=1)  # (ndx, ndx + nu)
        Q = linalg.small_matmul(F.T, linalg.small_matmul(Vxx, F))
        g = F.T @ Vx
        Qx, Qu = lx + g[:ndx], lu + g[ndx:]
        Qxx = lxx + Q[:ndx, :ndx]
        Qxu = lxu + Q[:ndx, ndx:]
        Quu = luu + Q[ndx:, ndx:] + reg * eye_u
        Quu = 0.5 * (Quu + Quu.T)
        # The unconstrained gains from one factorisation; when their step lies strictly
        # inside the bounds it is the box-QP's solution (all components free), and the
        # projected-Newton QP (warm-started there) runs only otherwise. Measured on the
        # 35-node tracking problem: 0.28 vs 0.44 ms per backward pass. Under vmap the
        # cond becomes a select and both branches run.
        L = linalg.cholesky(Quu)
        gains = -linalg.cho_solve(L, jnp.concatenate([Qu[:, None], Qxu.T], axis=1))
        k_free, K_free = gains[:, 0], gains[:, 1:]
        inside = jnp.all((k_free > lb) & (k_free < ub))

        def unconstrained():
            return k_free, K_free, jnp.ones(k_free.shape, bool)

        def constrained():
            qp = solve_box_qp(Quu, Qu, lb, ub, k_free, qp_iterations, fixed=qp_fixed)
            return qp.x, -linalg.cho_solve(qp.chol, Qxu.T * qp.free[:, None]), qp.free

        if branch_free:
            k, K, free = jax.tree_util.tree_map(lambda a, b: jnp.where(inside, a, b), unconstrained(), constrained())
        else:
            k, K, free = jax.lax.cond(inside, unconstrained, constrained)
        Qu_c = Qu * free

        def closed_loop_hessian(K):  # of u = k + K dx, for any K
            return (Qxx + linalg.small_matmul(K.T, linalg.small_matmul(Quu, K))
                    + linalg.small_matmul(K.T, Qxu.T) + linalg.small_matmul(Qxu, K))

        def kept():
            if value_hessian is ValueHessian.CLOSED_LOOP:
                return K, closed_loop_hessian(K)
            return K, Qxx + linalg.small_matmul(Qxu, K)

        on_bound = free & ((lb == 0.0) | (ub == 0.0))

        def fed():  # no feedback on the free controls on their bound; the closed-loop Hessian of that K
            w = (free & ~on_bound).astype(Quu.dtype)
            L_fed = linalg.cholesky(Quu * (w[:, None] * w[None, :]) + jnp.diag(1.0 - w))
            K_fed = -linalg.cho_solve(L_fed, Qxu.T * w[:, None])
            return K_fed, closed_loop_hessian(K_fed)

        if bound_feedback is BoundFeedback.KEEP:
            K, Vxx_new = kept()
        elif bound_feedback is BoundFeedback.DROP and value_hessian is ValueHessian.CLOSED_LOOP:
            K, Vxx_new = fed()  # where nothing is dropped: keep's K, the closed-loop Hessian
        elif bound_feedback is BoundFeedback.DROP:  # keep's shortcut pass where nothing is dropped
            touching = jnp.any(on_bound)
            if branch_free:
                K, Vxx_new = jax.tree_util.tree_map(lambda a, b: jnp.where(touching, a, b), fed(), kept())
            else:
                K, Vxx_new = jax.lax.cond(touching, fed, kept)
        elif branch_free:
            K, Vxx_new = jax.tree_util.tree_map(lambda a, b: jnp.where(dropped, a, b), fed(), kept())
        else:  # on_stall: Crocoddyl's pass alone until the stall
            K, Vxx_new = jax.lax.cond(dropped, fed, kept)
        Vx_new = Qx + K.T @ Qu_c
        Vxx_new = 0.5 * (Vxx_new + Vxx_new.T) + jnp.where(has_time, reg, 0.0) * eye_x
        Vx_new = Vx_new + Vxx_new @ f
        dg_k = -(Qu_c @ k)
        dq_k = -(k @ (Quu @ k))
        return (Vx_new, Vxx_new), (k, K, Vx_new, Vxx_new, Qu_c, free, dg_k, dq_k)

    if timed is None:
        timed = jnp.ones(lin.Fx.shape[0], bool)
    inputs = (lin.Fx, lin.Fu, c.lx, c.lu, c.lxx, c.lxu, c.luu, fs[:-1], du_lb, du_ub, timed)
    _, (k, K, Vx, Vxx, Qu, free, dg_k, dq_k) = jax.lax.scan(node, (VxN, VxxN), inputs, reverse=True,
                                                                 unroll=unroll)
    return assemble_backward_pass(k, K, Vx, Vxx, Qu, free, jnp.sum(dg_k), jnp.sum(dq_k), VxN, VxxN, fs)


def terminal_value(lin: Linearization, fs, reg):
    """(Vx_N, Vxx_N): the terminal cost's derivatives, regularized, with the gap term in Vx."""
    c = lin.costs
    VxxN = c.lxx_T + reg * jnp.eye(lin.Fx.shape[-1], dtype=lin.Fx.dtype)
    return c.lx_T + VxxN @ fs[-1], VxxN


def assemble_backward_pass(k, K, Vx, Vxx, Qu, free, dg_u, dq_u, VxN, VxxN, fs) -> BackwardPass:
    """A :class:`BackwardPass` from the running nodes' sweep outputs (Vx (N, ndx), Vxx (N, ndx,
    ndx)) and the terminal value: FDDP's gap terms and the finiteness check added."""
    Vx = jnp.concatenate([Vx, VxN[None]], axis=0)
    Vxx = jnp.concatenate([Vxx, VxxN[None]], axis=0)
    gap_g = -jnp.sum(Vx * fs)
    gap_q = jnp.sum(fs * jnp.einsum("nij,nj->ni", Vxx, fs))
    ok = jnp.all(jnp.isfinite(Vx)) & jnp.all(jnp.isfinite(Vxx)) & jnp.all(jnp.isfinite(K)) & jnp.all(jnp.isfinite(k))
    return BackwardPass(k, K, Vx, Vxx, Qu, free, dg_u, dq_u, gap_g, gap_q, ok)
