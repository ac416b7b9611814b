"""Assemble a :class:`~borinot_jax.problem.Problem` from per-node term values (numpy side)."""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from ..dynamics.model import RobotModel
from ..problem import CostData, Problem, RobotDynamics
from .stack import CostStack, TermValues, node_arrays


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
    dtype = model.dtype
    cast = lambda a: jnp.asarray(a, dtype)  # noqa: E731
    lb = np.asarray(model.u_lb if u_lb is None else u_lb, float)
    ub = np.asarray(model.u_ub if u_ub is None else u_ub, float)
    return Problem(
        x0=cast(x0),
        params=model,
        dt=cast(np.asarray(dt, float)),
        running=CostData({k: cast(v) for k, v in refs.items()}, cast(arr(1)), cast(arr(2)), cast(arr(3))),
        terminal=CostData({k: cast(v) for k, v in t_refs.items()}, cast(t_w), cast(t_lb), cast(t_ub)),
        u_lb=cast(np.broadcast_to(lb, (N, model.nu))),
        u_ub=cast(np.broadcast_to(ub, (N, model.nu))),
        dynamics=RobotDynamics("euler") if dynamics is None else dynamics,
        residual=running,
        terminal_residual=terminal,
    )
