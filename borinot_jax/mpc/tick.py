"""The receding-horizon tick shared by every controller, and the :class:`MPC` that runs it.

A controller solves, every control period, a fixed-shape problem of ``horizon`` running
nodes of ``dt`` seconds starting at the measured state x (nx,) at time t [s]:

1. node times t_k = t + k dt, k = 0..N (N = horizon), and the reference resampled there
   (once per tick: the same samples feed the cost data and the warm start);
2. the controller's per-node cost data at those times (:meth:`MPCParams.node_data`; the
   only part that differs between Rail-, Weighted- and Carrot-MPC, see :mod:`.rail`,
   :mod:`.weighted`, :mod:`.carrot`), after :meth:`MPCParams.observe` has updated the
   controller's own memory from the measurement (nothing but the task-in-the-loop MPC's
   integral action, :mod:`.task`, uses it);
3. warm start: the previous plan shifted by the elapsed time on the manifold (the
   reference beyond its end, :func:`~borinot_jax.mpc.reference.shift_plan`);
4. a fixed number of box-FDDP iterations (``terminate=False``: constant latency);
5. safety: on a solver failure (non-finite data or derivatives, failed backward pass) or a
   non-finite plan the shifted previous plan is kept and its first control is output (the
   reference's hover controls on the first tick, when there is no previous plan);
   ``stats.fallback`` says so. The output control is clipped to the actuator bounds.

Everything that changes between ticks or between missions of one structure (x, t, the
reference, weights, bounds, stage tables) is traced data in the controller's params, a
frozen pytree (:class:`MPCParams` subclass): replacing it never recompiles the tick. Only
:class:`MPCConfig` (kind, horizon, iterations, dt, integrator) and the template problem's
cost structure are static.

Shapes: x (nx,), u (nu,), plans xs (N+1, nx), us (N, nu), gains K (N, nu, ndx).
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .._choices import parse
from .._struct import static_field, struct
from ..costs import Cost, CostData, CostStack
from ..problem import ContactDynamics, Problem, RobotDynamics
from ..solvers import BoxFDDP, Status
from ..solvers import fddp as _fddp
from .reference import Reference, bounds_at, modes_at, resample, shift_plan


class ControllerKind(enum.StrEnum):
    """Which receding-horizon formulation (a static choice; spelled as its string)."""

    RAIL = "rail"  # track an offline trajectory (the paper's)
    WEIGHTED = "weighted"  # the mission's own stage costs, time-weighted (eagle-mpc's WeightedMpc)
    CARROT = "carrot"  # track the reference in task stages and at the horizon end (eagle-mpc's CarrotMpc)
    TASK = "task"  # Rail's reference plus the mission's task terms as they enter the horizon (ours)


KINDS = tuple(k.value for k in ControllerKind)


@struct
class MPCParams:
    """Traced data every controller has; each controller subclasses it with its own fields.

    Attributes:
      reference: the offline trajectory (:class:`~borinot_jax.mpc.reference.Reference`);
        its ``u_hover`` (nu,) are the hover controls, output on a first-tick failure.
      u_lb, u_ub: (nu,) actuator bounds (thrusts [N], joint torques [N m]).

    Subclasses set the class attribute ``kind`` and implement :meth:`node_data`.
    """

    reference: Reference
    u_lb: jax.Array
    u_ub: jax.Array

    kind: ClassVar[ControllerKind]

    def node_data(self, cfg: MPCConfig, times, ref_samples) -> tuple[CostData, CostData]:
        """(running (leading dim N), terminal) cost data at the node times (N+1,) [s].

        ``ref_samples`` = (xs (N+1, nx), us (N+1, nu)): the reference at those times.
        """
        raise NotImplementedError

    def init_memory(self, template: Problem) -> Any:
        """The controller's own memory before the first tick (a pytree; default none)."""
        return ()

    def observe(self, template: Problem, memory, x_meas, t, elapsed) -> tuple[MPCParams, Any]:
        """(this tick's params, the new memory) from the measured state x_meas (nx,) at t [s],
        ``elapsed`` [s] after the previous tick (0 at the first). Default: unchanged."""
        return self, memory


@struct
class MPCState:
    """The controller's memory: the last plan (xs (N+1, nx), us (N, nu), K) started at t [s],
    and the controller's own ``memory`` (:meth:`MPCParams.observe`; () for most)."""

    xs: jax.Array
    us: jax.Array
    K: jax.Array
    t: jax.Array
    ticks: jax.Array
    memory: Any = ()


@struct
class MPCStats:
    """Per tick: cost, iterations run, solver status / stop / gap, and whether it fell back."""

    cost: jax.Array
    iterations: jax.Array
    status: jax.Array
    stop: jax.Array
    gap: jax.Array
    fallback: jax.Array


@struct
class MPCOutput:
    """u0 (nu,), the plan xs (N+1, nx) / us (N, nu) / K (N, nu, ndx), the new state, stats."""

    u0: jax.Array
    xs: jax.Array
    us: jax.Array
    K: jax.Array
    state: MPCState
    stats: MPCStats


@struct
class MPCConfig:
    """Static settings of a controller (changing them recompiles).

    Attributes:
      kind: :class:`ControllerKind`. horizon: running nodes N. iterations: solver iterations
      per tick. dt: node duration [s]. integrator: ``"euler"`` | ``"rk4"``. qp_iterations:
      box-QP iterations per backward-pass node.
    """

    kind: ControllerKind = static_field(default=ControllerKind.RAIL)
    horizon: int = static_field(default=35)
    iterations: int = static_field(default=1)
    dt: float = static_field(default=0.02)
    integrator: str = static_field(default="euler")
    qp_iterations: int = static_field(default=5)

    def __post_init__(self):
        object.__setattr__(self, "kind", parse(ControllerKind, self.kind))


def node_times(cfg: MPCConfig, t):
    """(N+1,) node times [s] of a tick at time t."""
    return t + cfg.dt * jnp.arange(cfg.horizon + 1)


# ---------------------------------------------------------------------------------------
# The tick
# ---------------------------------------------------------------------------------------


def mpc_step(cfg: MPCConfig, template: Problem, params: MPCParams, state: MPCState, x_meas, t) -> MPCOutput:
    """One MPC tick: build the node data at time t, warm start, solve, output u0.

    On a solver failure (non-finite data or derivatives, failed backward pass) or a
    non-finite control, the previous plan shifted to t is kept and its first control is
    output (the hover controls if there is none yet); ``stats.fallback`` says so.
    """
    params, memory = params.observe(template, state.memory, x_meas, t, jnp.where(state.ticks > 0, t - state.t, 0.0))
    times = node_times(cfg, t)
    ref_samples = resample(params.reference, times)  # once per tick: node data and warm start
    running, terminal = params.node_data(cfg, times, ref_samples)
    u_lb, u_ub = bounds_at(params.reference, times[:-1], params.u_lb, params.u_ub)  # the plan's stage bounds too
    problem = template.replace(x0=x_meas, cost=template.cost.replace(running=running, terminal=terminal), u_lb=u_lb, u_ub=u_ub)
    if template.modes is not None:  # contact dynamics: the offline plan's schedule at the node times
        problem = problem.replace(modes=modes_at(params.reference, times))
    xs_ws, us_ws = shift_plan(state.xs, state.us, state.t, cfg.dt, t, params.reference, ref_samples)
    # verify=False: latency (no final N-step check of the tick's trajectory). The tick keeps
    # Crocoddyl's gains (bound_feedback="keep"): a fixed iteration count cannot stall, and every
    # closed-loop number in benchmarks/RESULTS.md was measured with them.
    solver = BoxFDDP(max_iter=cfg.iterations, terminate=False, qp_iterations=cfg.qp_iterations,
                     verify=False, bound_feedback="keep")
    sol = _fddp.run(problem, solver, xs_ws, us_ws, False)
    failed = (sol.status == Status.NONFINITE) | (sol.status == Status.BACKWARD_PASS_FAILED)
    ok = ~failed & jnp.all(jnp.isfinite(sol.us[0])) & jnp.all(jnp.isfinite(sol.xs))
    fallback_u = jnp.where(state.ticks > 0, us_ws[0], params.reference.u_hover)
    xs = jnp.where(ok, sol.xs, xs_ws)
    us = jnp.where(ok, sol.us, us_ws)
    K = jnp.where(ok, sol.K, state.K)
    u0 = jnp.clip(jnp.where(ok, sol.us[0], fallback_u), u_lb[0], u_ub[0])
    new_state = MPCState(xs, us, K, jnp.asarray(t, xs.dtype), state.ticks + 1, memory)
    stats = MPCStats(sol.cost, sol.iterations, sol.status, sol.stop, sol.gap, ~ok)
    return MPCOutput(u0, xs, us, K, new_state, stats)


@dataclasses.dataclass
class MPC:
    """A compiled controller and its data (see the module docstring).

    Build with :func:`~borinot_jax.mpc.rail_mpc`, :func:`~borinot_jax.mpc.weighted_mpc` or
    :func:`~borinot_jax.mpc.carrot_mpc`; call :meth:`init` once, then :meth:`step` every
    control period. :meth:`compile` compiles ahead of time (call it at start-up so the first
    tick pays no compilation). ``params`` may be replaced by data of the same structure
    (new reference, weights) without recompiling.

    Attributes:
      config: static settings. template: the fixed-shape problem (:func:`template_problem`).
      params: the controller's traced data. u_hover: (nu,) hover controls (numpy), the
        control a loop applies before the first tick.
    """

    config: MPCConfig
    template: Problem
    params: MPCParams
    u_hover: np.ndarray

    def __post_init__(self):
        if type(self.params).kind != self.config.kind:
            raise ValueError(f"{type(self.params).__name__} is data of a {type(self.params).kind!r} controller, "
                             f"not of {self.config.kind!r}")
        self._step = jax.jit(lambda p, s, x, t: mpc_step(self.config, self.template, p, s, x, t))
        # one program, not ~100 eager ops (65 ms a call, measured; the runtime's worker calls it
        # at its first tick, beside a 400 Hz loop)
        self._initial_plan = jax.jit(lambda p, t: resample(p.reference, node_times(self.config, t)))
        self._compiled = None

    def init(self, x, t: float = 0.0) -> MPCState:
        """Initial state: the plan is the reference over the first horizon."""
        cfg = self.config
        dtype = self.params.reference.xs.dtype
        xs, us = self._initial_plan(self.params, jnp.asarray(t, dtype))
        nu, ndx = us.shape[-1], xs.shape[-1] - 1
        return MPCState(xs, us[:-1], jnp.zeros((cfg.horizon, nu, ndx), dtype), jnp.asarray(t, dtype), jnp.asarray(0),
                        self.params.init_memory(self.template))

    def compile(self, x, t: float = 0.0):
        """Compile the tick ahead of time for this params structure; returns self."""
        state = self.init(x, t)
        dtype = state.xs.dtype
        self._compiled = self._step.lower(self.params, state, jnp.asarray(x, dtype), jnp.asarray(t, dtype)).compile()
        return self

    def step(self, state: MPCState, x_meas, t) -> MPCOutput:
        """One tick from the measured state x_meas (nx,) at time t [s]."""
        dtype = state.xs.dtype
        fn = self._compiled or self._step
        return fn(self.params, state, _tick_input(x_meas, dtype), _tick_input(t, dtype))


def _tick_input(value, dtype):
    """A tick's input as the compiled program takes it, with no eager JAX op before the call: a
    JAX array of the right dtype as it is, anything else as a NumPy array (``jnp.asarray`` of
    the measured state and time dispatched two conversions: +0.25 ms on a 0.7 ms tick, measured
    by calling the compiled tick with and without them; RESULTS.md, MPC section)."""
    if isinstance(value, jax.Array) and value.dtype == dtype:
        return value
    return np.asarray(value, dtype)


# ---------------------------------------------------------------------------------------
# Building blocks of the controllers' constructors
# ---------------------------------------------------------------------------------------


def template_problem(model, cfg: MPCConfig, running: CostStack, terminal: CostStack, x0,
                     contacts: ContactDynamics | None = None, modes=None) -> Problem:
    """The fixed-shape problem of a controller: N nodes of cfg.dt, the given cost structure,
    zero cost data (each tick replaces x0, the cost data and the bounds).

    ``contacts``: the offline mission's :class:`~borinot_jax.problem.ContactDynamics` (its
    integrator replaced by the controller's) for a controller through contact phases;
    ``modes``: the reference's schedule (each tick replaces the N modes, :func:`modes_at`)."""
    N = cfg.horizon
    dtype = model.dtype
    nr = running.dim(model)
    nt = terminal.dim(model)

    def zero_refs(stack, lead):
        pairs = zip(stack.names, stack.residuals, strict=True)
        return {n: jnp.zeros(lead + (r.ref_size(model),), dtype) for n, r in pairs}

    z = lambda *s: jnp.zeros(s, dtype)  # noqa: E731
    return Problem(
        x0=jnp.asarray(x0, dtype), params=model, dt=jnp.full(N, cfg.dt, dtype),
        cost=Cost(CostData(zero_refs(running, (N,)), z(N, nr), z(N, nr), z(N, nr)),
                  CostData(zero_refs(terminal, ()), z(nt), z(nt), z(nt)), running, terminal),
        u_lb=jnp.broadcast_to(model.u_lb, (N, model.nu)), u_ub=jnp.broadcast_to(model.u_ub, (N, model.nu)),
        dynamics=RobotDynamics(cfg.integrator) if contacts is None else dataclasses.replace(contacts, integrator=cfg.integrator),
        modes=None if contacts is None else jax.tree.map(lambda a: jnp.broadcast_to(a[:1], (N,) + a.shape[1:]), modes),
    )


def free_flight_only(mission, kind: str) -> None:
    """Raise ``ValueError`` for a mission with contact phases: only the Rail-MPC follows a
    plan's contact schedule (``rail_mpc(..., contact_plan=...)``); the mission-cost
    controllers would silently drop the contacts."""
    if mission.problem.modes is not None:
        raise ValueError(f"{kind}: mission {mission.spec.name!r} has contact phases; only the Rail-MPC follows them "
                         "(rail_mpc(..., contact_plan=mission.contact_plan(xs, us)))")


def make_reference(model, xs, us, dt: float, u_hover, t0: float = 0.0, modes=None, forces=None,
                   control_bounds=None) -> Reference:
    """A :class:`Reference` in the model's dtype: xs (M+1, nx), us (M, nu) at t0 + k dt [s];
    ``modes``, ``forces``: the plan's M contact modes and (M, nc) contact forces, or None;
    ``control_bounds``: the plan's (u_lb, u_ub) (M, nu) per node, or None."""
    dtype = model.dtype
    if modes is not None:
        modes = jax.tree.map(lambda a: jnp.asarray(a, dtype), modes)
        forces = jnp.asarray(forces, dtype)
    lb, ub = (None, None) if control_bounds is None else (jnp.asarray(b, dtype) for b in control_bounds)
    return Reference(jnp.asarray(xs, dtype), jnp.asarray(us, dtype), jnp.asarray(dt, dtype), jnp.asarray(t0, dtype),
                     jnp.asarray(u_hover, dtype), modes, forces, lb, ub)


def actuator_bounds(model) -> dict:
    """``u_lb``, ``u_ub`` (nu,) of the model, as params fields."""
    return dict(u_lb=jnp.asarray(model.u_lb, model.dtype), u_ub=jnp.asarray(model.u_ub, model.dtype))


@struct
class StageSchedule:
    """Mission stage timing for the mission-based controllers (traced), S stages.

    Attributes:
      start, end: (S,) stage start / end times [s]. governing: (S,) int, the task stage that
      governs each stage (a navigation stage: the next task stage, eagle-mpc's merge).
    """

    start: jax.Array
    end: jax.Array
    governing: jax.Array

    @classmethod
    def of(cls, tables, dtype) -> StageSchedule:
        """From :meth:`~borinot_jax.missions.compile.CompiledMission.stage_tables`."""
        return cls(jnp.asarray(tables.start, dtype), jnp.asarray(tables.end, dtype),
                   jnp.asarray(tables.governing, jnp.int32))

    def index(self, times):
        """The stage containing each time (the first before the mission, the last after it)."""
        s = jnp.searchsorted(self.start, times, side="right") - 1
        return jnp.clip(s, 0, self.start.shape[0] - 1)
