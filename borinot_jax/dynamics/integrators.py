"""Continuous dynamics and their discretisations on the state manifold.

``acceleration(model, x, u)`` is the forward dynamics a = M(q)^-1 (B u - b(q, v)).
Discrete steps, with an explicit time step ``dt`` [s], follow Crocoddyl exactly:

- ``euler``: semi-implicit Euler (Crocoddyl ``IntegratedActionModelEuler``):
  v' = v + a dt,  q' = q (+) v' dt.
- ``rk4``: Crocoddyl ``IntegratedActionModelRK(four)`` on the manifold: stage tangents
  k_i = (v(y_i), a(y_i, u)) at y_i = x (+) c_i dt k_{i-1}, c = (0, 1/2, 1/2, 1),
  x' = x (+) dt/6 (k_0 + 2 k_1 + 2 k_2 + k_3). The control is held over the step.
"""

from __future__ import annotations

import jax.numpy as jnp

from .. import linalg
from .._choices import Integrator, parse
from .actuation import actuation_matrix
from .model import RobotModel
from .rigid_body import aba, crba, nonlinear_effects
from .state import integrate


INTEGRATORS = tuple(i.value for i in Integrator)
RK4_C = (0.0, 0.5, 0.5, 1.0)


def forward_dynamics(model: RobotModel, q, v, tau, method: str = "aba"):
    """a with M(q) a + b(q, v) = tau.

    method: ``"aba"`` (articulated-body algorithm, default: half the XLA kernels of CRBA +
    Cholesky, 5.7 vs 7.8 us per step in a sequential rollout, equal under vmap) or
    ``"crba"``.
    """
    if method == "aba":
        return aba(model, q, v, tau)
    if method != "crba":
        raise ValueError(f"unknown forward-dynamics method {method!r}; expected 'crba' or 'aba'")
    L = linalg.cholesky(crba(model, q))
    return linalg.cho_solve(L, tau - nonlinear_effects(model, q, v))


def acceleration(model: RobotModel, x, u, method: str = "aba"):
    """Generalized acceleration (nv,) at state x (nx,) under controls u (nu,)."""
    q, v = x[: model.nq], x[model.nq :]
    return forward_dynamics(model, q, v, actuation_matrix(model) @ u, method)


def state_derivative(model: RobotModel, x, u):
    """The tangent-space time derivative (v, a) (ndx,) of the state."""
    return jnp.concatenate([x[model.nq :], acceleration(model, x, u)])


def explicit_step(acceleration_of, x, dt, nq: int, integrator: Integrator = Integrator.EULER):
    """One step of the given :class:`Integrator` for an acceleration function ``x -> a (nv,)``
    (the control, and any contact state, held over the step)."""

    def rate(y):
        return jnp.concatenate([y[nq:], acceleration_of(y)])

    if parse(Integrator, integrator) is Integrator.EULER:
        v = x[nq:]
        a = acceleration_of(x)
        return integrate(x, jnp.concatenate([(v + a * dt) * dt, a * dt]))
    k = [rate(x)]
    for c in RK4_C[1:]:
        k.append(rate(integrate(x, c * dt * k[-1])))
    return integrate(x, dt / 6.0 * (k[0] + 2.0 * k[1] + 2.0 * k[2] + k[3]))


def euler_step(model: RobotModel, x, u, dt):
    """Semi-implicit Euler step (Crocoddyl's): v' = v + a dt, q' = q (+) v' dt."""
    return explicit_step(lambda y: acceleration(model, y, u), x, dt, model.nq, Integrator.EULER)


def rk4_step(model: RobotModel, x, u, dt):
    """Fourth-order Runge-Kutta step on the manifold (Crocoddyl's RK4 scheme)."""
    return explicit_step(lambda y: acceleration(model, y, u), x, dt, model.nq, Integrator.RK4)


def step(model: RobotModel, x, u, dt, integrator: Integrator = Integrator.EULER):
    """One discrete step x' = f(x, u) with the given :class:`Integrator`."""
    if parse(Integrator, integrator) is Integrator.EULER:
        return euler_step(model, x, u, dt)
    return rk4_step(model, x, u, dt)
