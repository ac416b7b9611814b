r"""Optimal-control problems with stacked per-node data.

A :class:`Problem` is

.. math::

    \min_{x_{0..N}, u_{0..N-1}} \sum_{k<N} \Delta t_k\, \ell(r(x_k, u_k; \rho_k))
        + \ell_N(r_N(x_N; \rho_N))
    \quad\text{s.t.}\quad x_0 = \bar x_0,\; x_{k+1} = f(x_k, u_k; \Delta t_k),\;
    u^{lb}_k \le u_k \le u^{ub}_k

with states on a manifold (``dynamics.integrate`` / ``dynamics.difference``) and one
separable activation for every residual component i,

.. math::  \ell(r) = \tfrac12 \sum_i w_i\, (r_i - \mathrm{clip}(r_i, lb_i, ub_i))^2 ,

which is a (weighted) quadratic when ``lb = ub = 0`` and a (weighted) quadratic barrier
when ``lb < ub`` (Crocoddyl's ``ActivationModel(Weighted)Quad(ratic)Barrier``). Running
costs are scaled by ``dt``, the terminal cost is not.

Everything that may change between solves without recompiling (``x0``, ``dt``, references
``refs``, weights, bounds, the robot ``params``) is a traced leaf with a leading node
dimension N for running data. The structure (the residual and dynamics callables, sizes) is
static. Zero weights switch terms off.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp

from ._struct import static_field, struct
from .dynamics import derivatives as _derivs
from .dynamics import integrators as _integrators
from .dynamics import state as _state

# ---------------------------------------------------------------------------------------
# Dynamics: static, hashable descriptions of x' = f(params, x, u, dt) and the manifold
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RobotDynamics:
    """Floating-base robot dynamics from :mod:`borinot_jax.dynamics` (params = RobotModel).

    Attributes:
      integrator: ``"euler"`` (semi-implicit, Crocoddyl's) or ``"rk4"``.
      derivatives: ``"structured"`` (analytical RNEA derivatives) or ``"autodiff"``.
    """

    integrator: str = "euler"
    derivatives: str = "structured"

    def step(self, params, x, u, dt):
        return _integrators.step(params, x, u, dt, self.integrator)

    def step_jacobians(self, params, x, u, dt):
        return _derivs.step_jacobians(params, x, u, dt, self.integrator, self.derivatives)

    def integrate(self, x, dx):
        return _state.integrate(x, dx)

    def difference(self, x0, x1):
        return _state.difference(x0, x1)


@dataclasses.dataclass(frozen=True)
class EuclideanDynamics:
    """x' = fn(params, x, u, dt) on R^n; Jacobians by forward-mode autodiff."""

    fn: Callable

    def step(self, params, x, u, dt):
        return self.fn(params, x, u, dt)

    def step_jacobians(self, params, x, u, dt):
        Fx, Fu = jax.jacfwd(self.fn, argnums=(1, 2))(params, x, u, dt)
        return self.fn(params, x, u, dt), Fx, Fu

    def integrate(self, x, dx):
        return x + dx

    def difference(self, x0, x1):
        return x1 - x0


# ---------------------------------------------------------------------------------------
# Costs
# ---------------------------------------------------------------------------------------


@struct
class CostData:
    """Per-node cost data. Leading dimension N for running nodes, none for the terminal.

    Attributes:
      refs: pytree of references passed to the residual function.
      weights, lb, ub: (nr,) activation weights and bounds of each residual component.
    """

    refs: Any
    weights: jax.Array
    lb: jax.Array
    ub: jax.Array


@struct
class Problem:
    """A box-constrained OCP on a state manifold (see the module docstring).

    Attributes:
      x0: (nx,) initial state.
      params: dynamics/cost parameters (e.g. a :class:`~borinot_jax.dynamics.RobotModel`).
      dt: (N,) time step of each running node [s].
      running: :class:`CostData` with leading dimension N.
      terminal: :class:`CostData` of the terminal node.
      u_lb, u_ub: (N, nu) control bounds (use +-inf for none).
      dynamics: static dynamics object (``step``, ``step_jacobians``, ``integrate``,
        ``difference``).
      residual: static ``r(params, x, u, refs) -> (nr,)``. If it also has a method
        ``jacobians(params, x, u, refs) -> (r, Rx, Ru)`` (tangent-space), that is used for the
        derivatives; otherwise forward-mode autodiff.
      terminal_residual: static ``r_N(params, x, refs) -> (nr_N,)``, optionally with
        ``jacobians(params, x, refs) -> (r, Rx)``.

    Static fields must compare equal by value for jit to reuse compiled code: use frozen
    dataclasses (like :class:`~borinot_jax.costs.CostStack`) or module-level functions,
    not lambdas or bound methods created per problem.
    """

    x0: jax.Array
    params: Any
    dt: jax.Array
    running: CostData
    terminal: CostData
    u_lb: jax.Array
    u_ub: jax.Array
    dynamics: Any = static_field()
    residual: Callable = static_field()
    terminal_residual: Callable = static_field()

    @property
    def horizon(self) -> int:
        """N, the number of running nodes."""
        return self.dt.shape[-1]

    @property
    def nx(self) -> int:
        return self.x0.shape[-1]

    @property
    def nu(self) -> int:
        return self.u_lb.shape[-1]


def activation(r, data: CostData):
    """(value, gradient, Hessian diagonal) of 1/2 sum w (r - clip(r, lb, ub))^2."""
    d = r - jnp.clip(r, data.lb, data.ub)
    value = 0.5 * jnp.sum(data.weights * d * d)
    # Closed test (<=, >=): with lb = ub the activation is a plain quadratic everywhere.
    outside = (r <= data.lb) | (r >= data.ub)
    return value, data.weights * d, data.weights * outside.astype(r.dtype)


def running_cost(problem: Problem, x, u, data: CostData, dt):
    """dt * l(r(x, u)) for one node."""
    r = problem.residual(problem.params, x, u, data.refs)
    return dt * activation(r, data)[0]


def terminal_cost(problem: Problem, x):
    r = problem.terminal_residual(problem.params, x, problem.terminal.refs)
    return activation(r, problem.terminal)[0]


def _node(tree, k):
    return jax.tree_util.tree_map(lambda a: a[k], tree)


def total_cost(problem: Problem, xs, us):
    """Objective value of a trajectory xs (N+1, nx), us (N, nu)."""
    per_node = jax.vmap(lambda x, u, data, dt: running_cost(problem, x, u, data, dt))(
        xs[:-1], us, problem.running, problem.dt
    )
    return jnp.sum(per_node) + terminal_cost(problem, xs[-1])


def rollout(problem: Problem, us):
    """States (N+1, nx) obtained by integrating the dynamics from x0 under controls us."""

    def body(x, inputs):
        u, dt = inputs
        x1 = problem.dynamics.step(problem.params, x, u, dt)
        return x1, x1

    _, xs = jax.lax.scan(body, problem.x0, (us, problem.dt))
    return jnp.concatenate([problem.x0[None], xs], axis=0)


def gaps(problem: Problem, xs, us):
    """Dynamic defects (N+1, ndx): fs_0 = x0 (-) xs_0, fs_{k+1} = f(xs_k, us_k) (-) xs_{k+1}."""
    nxt = jax.vmap(lambda x, u, dt: problem.dynamics.step(problem.params, x, u, dt))(xs[:-1], us, problem.dt)
    f0 = problem.dynamics.difference(xs[0], problem.x0)
    fk = jax.vmap(problem.dynamics.difference)(xs[1:], nxt)
    return jnp.concatenate([f0[None], fk], axis=0)


def residual_jacobians(problem: Problem, x, u, refs):
    """(r, Rx, Ru): residual and its tangent-space Jacobians at (x, u)."""
    analytic = getattr(problem.residual, "jacobians", None)
    if analytic is not None:
        return analytic(problem.params, x, u, refs)
    ndx = problem.dynamics.difference(x, x).shape[-1]

    def r_of(dx, du):
        return problem.residual(problem.params, problem.dynamics.integrate(x, dx), u + du, refs)

    zeros_dx, zeros_du = jnp.zeros(ndx, x.dtype), jnp.zeros_like(u)
    Rx, Ru = jax.jacfwd(r_of, argnums=(0, 1))(zeros_dx, zeros_du)
    return problem.residual(problem.params, x, u, refs), Rx, Ru


def terminal_residual_jacobians(problem: Problem, x):
    analytic = getattr(problem.terminal_residual, "jacobians", None)
    if analytic is not None:
        return analytic(problem.params, x, problem.terminal.refs)
    ndx = problem.dynamics.difference(x, x).shape[-1]

    def r_of(dx):
        return problem.terminal_residual(problem.params, problem.dynamics.integrate(x, dx), problem.terminal.refs)

    Rx = jax.jacfwd(r_of)(jnp.zeros(ndx, x.dtype))
    return problem.terminal_residual(problem.params, x, problem.terminal.refs), Rx


@struct
class CostDerivatives:
    """Quadratic model of the cost at a trajectory (running: leading N)."""

    l: jax.Array
    lx: jax.Array
    lu: jax.Array
    lxx: jax.Array
    lxu: jax.Array
    luu: jax.Array
    l_T: jax.Array
    lx_T: jax.Array
    lxx_T: jax.Array


def _gauss_newton_node(problem: Problem, x, u, data: CostData, dt):
    r, Rx, Ru = residual_jacobians(problem, x, u, data.refs)
    value, g, h = activation(r, data)
    ndx = Rx.shape[-1]
    R = jnp.concatenate([Rx, Ru], axis=1)  # one product for all Hessian blocks
    grad = dt * (R.T @ g)
    hess = dt * (R.T @ (h[:, None] * R))
    return dt * value, grad[:ndx], grad[ndx:], hess[:ndx, :ndx], hess[:ndx, ndx:], hess[ndx:, ndx:]


def _exact_node(problem: Problem, x, u, data: CostData, dt):
    ndx = problem.dynamics.difference(x, x).shape[-1]

    def cost(z):
        return running_cost(problem, problem.dynamics.integrate(x, z[:ndx]), u + z[ndx:], data, dt)

    z0 = jnp.zeros(ndx + u.shape[-1], x.dtype)
    g = jax.grad(cost)(z0)
    H = jax.hessian(cost)(z0)
    return cost(z0), g[:ndx], g[ndx:], H[:ndx, :ndx], H[:ndx, ndx:], H[ndx:, ndx:]


def cost_derivatives(problem: Problem, xs, us, hessian: str = "gauss_newton") -> CostDerivatives:
    """Gradients and (Gauss-Newton or exact) Hessians of every node's cost, in the tangent space."""
    if hessian == "gauss_newton":
        node = _gauss_newton_node
    elif hessian == "exact":
        node = _exact_node
    else:
        raise ValueError(f"unknown hessian {hessian!r}; expected 'gauss_newton' or 'exact'")
    l, lx, lu, lxx, lxu, luu = jax.vmap(lambda x, u, d, dt: node(problem, x, u, d, dt))(
        xs[:-1], us, problem.running, problem.dt
    )
    xN = xs[-1]
    if hessian == "gauss_newton":
        r, Rx = terminal_residual_jacobians(problem, xN)
        value, g, h = activation(r, problem.terminal)
        lT, lxT, lxxT = value, Rx.T @ g, Rx.T @ (h[:, None] * Rx)
    else:
        ndx = lx.shape[-1]

        def cT(dx):
            return terminal_cost(problem, problem.dynamics.integrate(xN, dx))

        z = jnp.zeros(ndx, xN.dtype)
        lT, lxT, lxxT = cT(z), jax.grad(cT)(z), jax.hessian(cT)(z)
    return CostDerivatives(l, lx, lu, lxx, lxu, luu, lT, lxT, lxxT)
