r"""The cost of an optimal-control problem: per-node data and the static residual stacks.

.. math::

    J(x_{0..N}, u_{0..N-1}) = \sum_{k<N} \Delta t_k\, a(r(x_k, u_k; \rho_k); w_k, lb_k, ub_k)
        + a(r_N(x_N; \rho_N); w_N, lb_N, ub_N)

with :func:`~borinot_jax.costs.activation.activation` ``a``. Running costs are scaled by the
node's ``dt`` (a zero-duration padding node costs nothing), the terminal cost is not.

A :class:`Cost` is a frozen pytree: the data (:class:`CostData`: references ``refs``, weights,
bounds) are traced leaves that change between solves without recompiling; the residual stacks
(which terms, which frames) are static. Nothing here knows about problems or solvers.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol

import jax
import jax.numpy as jnp

from .._struct import static_field, struct
from .activation import activation


class Manifold(Protocol):
    """What costs need of the state space: ``integrate(x, dx)`` and ``difference(x0, x1)``."""

    def integrate(self, x, dx): ...

    def difference(self, x0, x1): ...


@struct
class CostData:
    """Per-node cost data. Leading dimension N for running nodes, none for the terminal.

    Attributes:
      refs: pytree of references passed to the residual function (a dict ``term -> ref``).
      weights, lb, ub: (nr,) activation weights and bounds of each residual component.
    """

    refs: Any
    weights: jax.Array
    lb: jax.Array
    ub: jax.Array


@struct
class Cost:
    """Running and terminal cost of a problem (see the module docstring).

    Attributes:
      running: :class:`CostData` with leading dimension N.
      terminal: :class:`CostData` of the terminal node.
      residual: static ``r(params, x, u, refs) -> (nr,)``. If it has a method
        ``jacobians(params, x, u, refs) -> (r, Rx, Ru)`` (tangent space), the derivatives use
        it; otherwise forward-mode autodiff (:mod:`.derivatives`).
      terminal_residual: static ``r_N(params, x, refs) -> (nr_N,)``, optionally with
        ``jacobians(params, x, refs) -> (r, Rx)``.

    Static fields must compare equal by value for jit to reuse compiled code: use frozen
    dataclasses (like :class:`~borinot_jax.costs.CostStack`) or module-level functions, not
    lambdas or bound methods created per problem.
    """

    running: CostData
    terminal: CostData
    residual: Callable = static_field()
    terminal_residual: Callable = static_field()


def node_cost(cost: Cost, params, x, u, data: CostData, dt):
    """dt * a(r(x, u)) of one running node with its data."""
    r = cost.residual(params, x, u, data.refs)
    return dt * activation(r, data.weights, data.lb, data.ub)[0]


def terminal_cost(cost: Cost, params, x):
    """a(r_N(x)) of the terminal node."""
    d = cost.terminal
    return activation(cost.terminal_residual(params, x, d.refs), d.weights, d.lb, d.ub)[0]


def total_cost(cost: Cost, params, xs, us, dt):
    """J of a trajectory xs (N+1, nx), us (N, nu) with node time steps dt (N,)."""
    per_node = jax.vmap(lambda x, u, data, h: node_cost(cost, params, x, u, data, h))(xs[:-1], us, cost.running, dt)
    return jnp.sum(per_node) + terminal_cost(cost, params, xs[-1])
