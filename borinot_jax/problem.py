r"""Optimal-control problems: dynamics + cost + control bounds, and how one is assembled.

A :class:`Problem` is

.. math::

    \min_{x_{0..N}, u_{0..N-1}} J(x, u)
    \quad\text{s.t.}\quad x_0 = \bar x_0,\; x_{k+1} = f(x_k, u_k; \Delta t_k),\;
    u^{lb}_k \le u_k \le u^{ub}_k

with states on a manifold (``dynamics.integrate`` / ``dynamics.difference``) and the cost J
of :mod:`borinot_jax.costs` (residuals, activations, per-node data and their derivatives all
live there).

Everything that may change between solves without recompiling (``x0``, ``dt``, references,
weights, bounds, the robot ``params``) is a traced leaf with a leading node dimension N for
running data. The structure (the residual and dynamics objects, sizes) is static. Zero
weights switch terms off.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp

from collections.abc import Sequence

import numpy as np

from ._choices import parse
from ._precision import full_float32
from ._struct import static_field, struct
from .costs.cost import Cost, CostData
from .costs.cost import total_cost as _total_cost
from .costs.stack import CostStack, TermValues, node_arrays
from .dynamics import contact as _contact
from .dynamics import derivatives as _derivs
from .dynamics import integrators as _integrators
from .dynamics import state as _state
from .dynamics.derivatives import JacobianMethod
from .dynamics.integrators import Integrator
from .dynamics.model import RobotModel
from .linalg import small_matmul

# ---------------------------------------------------------------------------------------
# Dynamics: static, hashable descriptions of x' = f(params, x, u, dt) and the manifold
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RobotDynamics:
    """Floating-base robot dynamics from :mod:`borinot_jax.dynamics` (params = RobotModel).

    Attributes:
      integrator: :class:`~borinot_jax.dynamics.Integrator` (``"euler"``: semi-implicit,
        Crocoddyl's; ``"rk4"``).
      derivatives: :class:`~borinot_jax.dynamics.JacobianMethod` (``"structured"``: analytical
        RNEA derivatives; ``"autodiff"``).
    """

    integrator: Integrator = Integrator.EULER
    derivatives: JacobianMethod = JacobianMethod.STRUCTURED

    def __post_init__(self):
        object.__setattr__(self, "integrator", parse(Integrator, self.integrator))
        object.__setattr__(self, "derivatives", parse(JacobianMethod, self.derivatives))

    def step(self, params, x, u, dt, mode=None):
        return _integrators.step(params, x, u, dt, self.integrator)

    def step_jacobians(self, params, x, u, dt, mode=None):
        return _derivs.step_jacobians(params, x, u, dt, self.integrator, self.derivatives)

    def integrate(self, x, dx):
        return _state.integrate(x, dx)

    def difference(self, x0, x1):
        return _state.difference(x0, x1)


@dataclasses.dataclass(frozen=True)
class ContactDynamics:
    """Floating-base robot dynamics with rigid contacts (:mod:`borinot_jax.dynamics.contact`).

    Every node carries a :class:`~borinot_jax.dynamics.contact.ContactMode` in the problem's
    ``modes`` (traced: which rows hold, their references and Baumgarte gains, and the rows
    an impact hits at the end of the node's step), so a change of contact schedule does not
    recompile; the declared contacts, the integrator and whether impacts exist are static.

    Attributes:
      contacts: the declared :class:`~borinot_jax.dynamics.contact.ContactModel`.
      integrator: :class:`~borinot_jax.dynamics.Integrator` of the constrained dynamics.
      impacts: whether a node's step ends with the impact map of its mode's ``impact`` rows
        (x' = impact(step(x, u)); a node without impact rows is unchanged by it, exactly).
        False leaves the map out of the program.
      derivatives: :class:`~borinot_jax.dynamics.JacobianMethod` of the contact step and the
        impact map (``structured``: implicit KKT derivatives with the analytical RNEA ones;
        ``autodiff``).
    """

    contacts: _contact.ContactModel
    integrator: Integrator = Integrator.EULER
    impacts: bool = False
    derivatives: JacobianMethod = JacobianMethod.STRUCTURED

    def __post_init__(self):
        object.__setattr__(self, "integrator", parse(Integrator, self.integrator))
        object.__setattr__(self, "derivatives", parse(JacobianMethod, self.derivatives))

    def step(self, params, x, u, dt, mode):
        x1 = _contact.contact_step(params, self.contacts, mode.state, x, u, dt, self.integrator)
        if not self.impacts:
            return x1

        def impact(y):
            return _contact.impulse_step(params, self.contacts, mode.state.replace(active=mode.impact), y, mode.restitution)

        return jax.lax.cond(jnp.any(mode.impact > 0), impact, lambda y: y, x1)

    def step_jacobians(self, params, x, u, dt, mode):
        """x', Fx, Fu: the contact step's, then the impact map's Jacobian by the chain rule
        (``derivatives``: structured or autodiff, for both). The impact map is a
        ``lax.cond`` on the node having impact rows: a sequential (CPU) node loop runs it
        only at touch-downs (it costs ~4x the contact step); a vectorized one runs both."""
        x1, Fx, Fu = _contact.contact_step_jacobians(params, self.contacts, mode.state, x, u, dt, self.integrator,
                                                     self.derivatives)
        if not self.impacts:
            return x1, Fx, Fu

        def impact(y, Fx, Fu):
            x2, G, _, _ = _contact.impulse_step_jacobians(params, self.contacts, mode.state.replace(active=mode.impact),
                                                          y, mode.restitution, self.derivatives)
            return x2, small_matmul(G, Fx), small_matmul(G, Fu)  # no Eigen call in the node loop (linalg)

        return jax.lax.cond(jnp.any(mode.impact > 0), impact, lambda *a: a, x1, Fx, Fu)

    def integrate(self, x, dx):
        return _state.integrate(x, dx)

    def difference(self, x0, x1):
        return _state.difference(x0, x1)


@dataclasses.dataclass(frozen=True)
class EuclideanDynamics:
    """x' = fn(params, x, u, dt) on R^n; Jacobians by forward-mode autodiff."""

    fn: Callable

    def step(self, params, x, u, dt, mode=None):
        return self.fn(params, x, u, dt)

    def step_jacobians(self, params, x, u, dt, mode=None):
        Fx, Fu = jax.jacfwd(self.fn, argnums=(1, 2))(params, x, u, dt)
        return self.fn(params, x, u, dt), Fx, Fu

    def integrate(self, x, dx):
        return x + dx

    def difference(self, x0, x1):
        return x1 - x0


# ---------------------------------------------------------------------------------------
# The problem
# ---------------------------------------------------------------------------------------


@struct
class Problem:
    """A box-constrained OCP on a state manifold (see the module docstring).

    Attributes:
      x0: (nx,) initial state.
      params: dynamics/cost parameters (e.g. a :class:`~borinot_jax.dynamics.RobotModel`).
      dt: (N,) time step of each running node [s].
      cost: the :class:`~borinot_jax.costs.Cost` (per-node data + static residual stacks).
      u_lb, u_ub: (N, nu) control bounds (use +-inf for none).
      dynamics: static dynamics object (``step(params, x, u, dt, mode)``,
        ``step_jacobians``, ``integrate``, ``difference``): :class:`RobotDynamics`,
        :class:`ContactDynamics` or :class:`EuclideanDynamics`.
      modes: per-node dynamics data with leading dimension N, passed to the step as
        ``mode`` (:class:`ContactDynamics`: a ContactMode); None for the others.
    """

    x0: jax.Array
    params: Any
    dt: jax.Array
    cost: Cost
    u_lb: jax.Array
    u_ub: jax.Array
    dynamics: Any = static_field()
    modes: Any = None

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


@full_float32
def total_cost(problem: Problem, xs, us):
    """Objective value of a trajectory xs (N+1, nx), us (N, nu)."""
    return _total_cost(problem.cost, problem.params, xs, us, problem.dt)


@full_float32
def rollout(problem: Problem, us):
    """States (N+1, nx) obtained by integrating the dynamics from x0 under controls us."""

    def body(x, inputs):
        u, dt, mode = inputs
        x1 = problem.dynamics.step(problem.params, x, u, dt, mode)
        return x1, x1

    _, xs = jax.lax.scan(body, problem.x0, (us, problem.dt, problem.modes))
    return jnp.concatenate([problem.x0[None], xs], axis=0)


@full_float32
def gaps(problem: Problem, xs, us):
    """Dynamic defects (N+1, ndx): fs_0 = x0 (-) xs_0, fs_{k+1} = f(xs_k, us_k) (-) xs_{k+1}."""
    nxt = jax.vmap(lambda x, u, dt, mode: problem.dynamics.step(problem.params, x, u, dt, mode))(
        xs[:-1], us, problem.dt, problem.modes)
    f0 = problem.dynamics.difference(xs[0], problem.x0)
    fk = jax.vmap(problem.dynamics.difference)(xs[1:], nxt)
    return jnp.concatenate([f0[None], fk], axis=0)


# ---------------------------------------------------------------------------------------
# Assembly from per-node term values (numpy side)
# ---------------------------------------------------------------------------------------


def assemble_problem(
    model: RobotModel,
    x0,
    dt: Sequence[float],
    running: CostStack,
    running_values: Sequence[dict[str, TermValues]],
    terminal: CostStack,
    terminal_values: dict[str, TermValues],
    dynamics=None,
    u_lb=None,
    u_ub=None,
    modes=None,
) -> Problem:
    """Stack per-node term values into a Problem with the cost stacks' analytic Jacobians.

    Args:
      model: the robot (its bounds are the default control bounds).
      x0: (nx,) initial state. dt: (N,) node time steps [s].
      running, terminal: the static cost structures (``terminal.terminal`` must be True).
      running_values: N dicts ``term name -> TermValues`` (missing terms are off).
      terminal_values: the terminal node's term values.
      dynamics: default ``RobotDynamics("euler")``.
      u_lb, u_ub: (nu,) or (N, nu) control bounds; default the robot's.
      modes: per-node dynamics data (leading dimension N) for ``dynamics`` (e.g. the
        ContactModes of :class:`ContactDynamics`, :func:`~borinot_jax.dynamics.contact.contact_modes`).
    """
    if not terminal.terminal:
        raise ValueError("the terminal cost stack must be built with terminal=True")
    N = len(running_values)
    if len(dt) != N:
        raise ValueError(f"{len(dt)} time steps for {N} running nodes")
    nodes = [node_arrays(model, running, v) for v in running_values]
    refs = {name: np.stack([n[0][name] for n in nodes]) for name in running.names}
    arr = lambda i: np.stack([n[i] for n in nodes]) if nodes else np.zeros((0, running.dim(model)))  # noqa: E731
    t_refs, t_w, t_lb, t_ub = node_arrays(model, terminal, terminal_values)
    cast = lambda a: jnp.asarray(a, model.dtype)  # noqa: E731
    lb = np.asarray(model.u_lb if u_lb is None else u_lb, float)
    ub = np.asarray(model.u_ub if u_ub is None else u_ub, float)
    cost = Cost(
        running=CostData({k: cast(v) for k, v in refs.items()}, cast(arr(1)), cast(arr(2)), cast(arr(3))),
        terminal=CostData({k: cast(v) for k, v in t_refs.items()}, cast(t_w), cast(t_lb), cast(t_ub)),
        residual=running,
        terminal_residual=terminal,
    )
    return Problem(
        x0=cast(x0),
        params=model,
        dt=cast(np.asarray(dt, float)),
        cost=cost,
        u_lb=cast(np.broadcast_to(lb, (N, model.nu))),
        u_ub=cast(np.broadcast_to(ub, (N, model.nu))),
        dynamics=RobotDynamics() if dynamics is None else dynamics,
        modes=modes,
    )
