"""Plans: what the tracking loop follows, and the controller that follows them.

A :class:`Plan` is the MPC's latest solution (or a constant hover-hold plan): node states
xs (N+1, nx), controls us (N, nu) and Riccati gains K (N, nu, ndx) from mission time
``t0`` [s] at nodes of ``dt`` [s]. It is usable until ``valid_until`` (its last node's time:
past it the plan holds its last node, which is no longer a prediction).

:class:`Tracker` is the 400 Hz controller of :func:`borinot_jax.mpc.tracking_control`
(u = clip(u_ff + K (x (-) x_plan(t))) or the limb PD variant), compiled once at start-up
for the plan's shapes, so a hold plan and an MPC plan run the same program. Its hover-hold
plans come from :func:`borinot_jax.mpc.hover.hold_plan` with the LQR gain of
:func:`~borinot_jax.mpc.hover.hover_lqr_gain`.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from borinot_jax.mpc.reference import hover_hold


class PlanSource(enum.StrEnum):
    MPC = "mpc"
    HOLD = "hold"  # the hover-hold LQR about a fixed point


@dataclasses.dataclass(frozen=True)
class Plan:
    """A plan to track (arrays are JAX or numpy arrays; see the module docstring).

    Attributes:
      xs (N+1, nx), us (N, nu), K (N, nu, ndx); t0: mission time of node 0 [s]; dt [s].
      source: MPC or HOLD. t_received: runtime clock time it was published [s].
      solve_ms, status, iterations, cost: the MPC tick's (NaN / -1 for a hold plan); tick:
        the worker's tick number.
    """

    xs: object
    us: object
    K: object
    t0: float
    dt: float
    source: PlanSource
    t_received: float
    solve_ms: float = float("nan")
    status: int = -1
    iterations: int = 0
    cost: float = float("nan")
    tick: int = -1  # the MPC worker's tick number (-1: not an MPC plan)

    @property
    def horizon(self) -> int:
        return int(np.shape(self.us)[0])

    @property
    def valid_until(self) -> float:
        """Mission time [s] past which the plan only holds its last node."""
        return float("inf") if self.source is PlanSource.HOLD else self.t0 + self.dt * self.horizon


class Tracker:
    """The tracking controller, compiled once for (N, nx, nu) plans.

    Args:
      u_lb, u_ub: (nu,) control bounds (the platform's); every output is clipped to them.
      dt: the plans' node duration [s]. mode: ``"riccati"`` | ``"pd"``.
      u_hover, K_hover: the hover-hold LQR (:func:`~borinot_jax.mpc.hover.hover_lqr_gain`):
        hover controls (nu,) and gain (nu, ndx), for :meth:`hold`.
      dtype: of the compiled program (the MPC's).
    """

    def __init__(self, u_lb, u_ub, dt: float, mode: str, u_hover, K_hover, dtype=np.float64):
        import jax
        import jax.numpy as jnp

        from borinot_jax.dynamics import state as st
        from borinot_jax.mpc import tracking_control

        self.dtype = np.dtype(dtype)
        self.u_lb, self.u_ub = np.asarray(u_lb, float), np.asarray(u_ub, float)
        lb, ub = jnp.asarray(u_lb, dtype), jnp.asarray(u_ub, dtype)
        self._fn = jax.jit(lambda xs, us, K, t0, x, t: tracking_control(xs, us, K, t0, dt, x, t, lb, ub, mode))
        self._hold = jax.jit(lambda u_h, K, x_h, x: jnp.clip(u_h + K @ st.difference(x_h, x), lb, ub))
        self._hold_gain = (jnp.asarray(u_hover, dtype), jnp.asarray(K_hover, dtype))  # on the device once

    def warm_up(self, plan: Plan, x) -> None:
        """Compile (or load) both programs before the loop starts."""
        self(plan, x, plan.t0)
        self.hold(x, x)

    def hold(self, x_hold, x) -> np.ndarray:
        """The hover-hold LQR's control (nu,): clip(u_h + K (x (-) x_hold)); x_hold must be a
        hover state (:func:`hover_state`)."""
        c = self._cast
        return np.asarray(self._hold(*self._hold_gain, c(x_hold), c(x)), float)

    def __call__(self, plan: Plan, x, t: float) -> np.ndarray:
        """Control (nu,) at mission time t [s] from state x (nx,); numpy float64.

        Arrays go to the compiled program as they are (an MPC plan's are already on the
        device; ``jnp.asarray`` per argument cost ~0.1 ms each, the tick's largest cost)."""
        c = self._cast
        return np.asarray(self._fn(c(plan.xs), c(plan.us), c(plan.K), self._scalar(plan.t0), c(x),
                                   self._scalar(t)), float)

    def _cast(self, a):
        """numpy arrays to the program's dtype (cheap); device arrays untouched."""
        if isinstance(a, np.ndarray):
            return a if a.dtype == self.dtype else a.astype(self.dtype)
        return a

    def _scalar(self, t):
        return np.asarray(t, self.dtype)


def hover_state(x, nj: int) -> np.ndarray:
    """x with roll and pitch removed (yaw kept) and zero velocities: a hover to hold
    (:func:`borinot_jax.mpc.hover_hold` in numpy, cheap enough for every tick)."""
    return hover_hold(np.asarray(x, float), nj, np)
