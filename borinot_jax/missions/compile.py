"""Validated mission -> :class:`~borinot_jax.problem.Problem` (the only JAX step of missions).

Stages flatten into per-node tables with one static cost structure. Two choices keep the
number of distinct compiled programs small, so that missions share compiled solvers:

- **Canonical slots.** The structure is the set of residual *slots* ``kind@frame#i``
  (the i-th term of that kind and frame at a node), not the user's term names; a term
  absent at a node has weight 0 there. ``extra_slots`` adds slots (with weight 0
  everywhere), so missions of related structure can be compiled into one program.
- **Horizon buckets.** The running horizon is padded to a multiple of ``bucket`` nodes with
  dt = 0 nodes: an exact identity step with zero cost (and Fx = I, Fu = 0), so the optimum
  is unchanged. The terminal node follows the padding; :meth:`CompiledMission.trim` drops it.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._choices import SolverKind, StageKind
from ..costs import CostStack, TermValues, make_residual
from ..costs.residuals import KINDS, REGISTRY
from ..dynamics import contact as _contact
from ..dynamics import hover_controls
from ..dynamics.allocation import hover_allocation
from ..dynamics.kinematics import frame_placement
from ..dynamics.model import RobotModel, build_model
from ..dynamics.spatial import quat_to_rot
from .._validate import ConfigError
from ..problem import ContactDynamics, Problem, RobotDynamics, assemble_problem, rollout
from .schema import MissionSpec, TermSpec

DEFAULT_BUCKET = 64


def slot_name(kind: str, frame: str | None, i: int) -> str:
    return f"{kind}{'@' + frame if frame else ''}#{i}"


def _node_slots(terms: tuple[TermSpec, ...]) -> dict[str, TermSpec]:
    """Assign a node's terms to slots (terms of one kind and frame ordered by name)."""
    by_group: dict[tuple, list[TermSpec]] = {}
    for t in sorted(terms, key=lambda t: t.name):
        by_group.setdefault((t.kind, t.frame), []).append(t)
    return {slot_name(k, f, i): t for (k, f), ts in by_group.items() for i, t in enumerate(ts)}


def mission_slots(spec: MissionSpec) -> tuple[set[str], set[str]]:
    """(running slots, terminal slots) used by a mission."""
    running = set()
    for stage in spec.stages:
        if stage.nodes:
            running |= set(_node_slots(stage.terms))
    return running, set(_node_slots(spec.terminal))


def _parse_slot(slot: str) -> tuple[str, str | None, int]:
    head, i = slot.rsplit("#", 1)
    kind, _, frame = head.partition("@")
    return kind, frame or None, int(i)


def _ordered(slots: set[str], model: RobotModel) -> list[str]:
    def key(s):
        kind, frame, i = _parse_slot(s)
        return KINDS.index(kind), model.frame_id(frame) if frame else -1, i

    return sorted(slots, key=key)


def _stack(slots: list[str], model: RobotModel, terminal: bool, contacts=None) -> CostStack:
    residuals = []
    for s in slots:
        kind, frame, _ = _parse_slot(s)
        residuals.append(make_residual(kind, model.frame_id(frame) if frame else -1, contacts))
    return CostStack(tuple(slots), tuple(residuals), terminal=terminal)


def _with_contact_states(stack: CostStack, values: list[dict[str, TermValues]], modes) -> None:
    """Append each node's packed contact state to the references of the terms that price a
    contact's force (in place; see :mod:`borinot_jax.costs.residuals.contact`). Every such
    slot carries it at every node, a switched-off one too (weight 0): the stack computes the
    forces once per node from the first such slot's state, whichever terms are on there."""
    priced = {n: r for n, r in zip(stack.names, stack.residuals, strict=True) if r.needs_contacts}
    if not priced:
        return
    states = jax.tree_util.tree_map(np.asarray, modes.state)
    for k, node in enumerate(values):
        state = jax.tree_util.tree_map(lambda a, k=k: a[k], states)
        for name, res in priced.items():
            tv = node.get(name) or TermValues(0.0, res.own_neutral())
            node[name] = dataclasses.replace(tv, ref=res.with_contact_state(tv.ref, state))


def _values(spec_terms: dict[str, TermSpec], u_hover: np.ndarray) -> dict[str, TermValues]:
    out = {}
    for slot, t in spec_terms.items():
        ref = u_hover if t.ref is None else t.ref  # None: the hover controls (a control term's default)
        out[slot] = TermValues(t.weight, ref, t.act_weights, t.lb, t.ub)
    return out


@dataclasses.dataclass(frozen=True)
class StageTables:
    """Per-stage timing and running-cost data of a compiled mission (numpy; S stages).

    What receding-horizon controllers need to rebuild a stage's cost at any time (see
    :mod:`borinot_jax.mpc.weighted`, :mod:`borinot_jax.mpc.carrot`).

    Attributes:
      names: (S,) stage names. kinds: (S,) ``"navigation"`` | ``"task"``.
      start, end: (S,) stage start / end times [s] (end = start + nodes * dt).
      governing: (S,) int, the task stage governing each stage: itself for a task stage,
        the next task stage for a navigation stage (eagle-mpc's merge); a trailing
        navigation stage governs itself.
      first_node: (S,) int, the stage's first running node (a stage without nodes: the next
        node, at most the last one).
      slots: the running residual slots in cost order; slices: slot -> its components
        within the nr residual components.
      refs: slot -> (S, ref_size); weights, lb, ub: (S, nr): the running cost data at each
        stage's first node.
      task_slots: (S,) per stage, the slots holding the stage's own (task) terms; the other
        slots carry the mission's ``defaults`` (regularisation) or are off (weight 0).
    """

    names: tuple[str, ...]
    kinds: tuple[str, ...]
    start: np.ndarray
    end: np.ndarray
    governing: np.ndarray
    first_node: np.ndarray
    slots: tuple[str, ...]
    slices: dict[str, slice]
    refs: dict[str, np.ndarray]
    weights: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    task_slots: tuple[frozenset[str], ...]

    @property
    def task_mask(self) -> np.ndarray:
        """(S, nr) bool: the components of each stage's task terms."""
        mask = np.zeros(self.weights.shape, bool)
        for i, slots in enumerate(self.task_slots):
            for slot in slots:
                mask[i, self.slices[slot]] = True
        return mask


@dataclasses.dataclass(frozen=True)
class CompiledMission:
    """A mission as a solvable problem, with what is needed to read its solution back.

    Attributes:
      spec: the validated :class:`MissionSpec`. problem: the padded :class:`Problem`.
      model: the robot model. n_nodes: running nodes before padding.
      xs_init, us_init: warm start of the padded problem (the mission's ``initial_guess``;
        default x0 everywhere and the hover controls), controls within their bounds.
      u_hover: (nu,) hover controls at x0: the minimum-norm ones, or where those leave the
        actuator bounds the minimum-norm ones within them (:mod:`~borinot_jax.dynamics.allocation`).
      slots: term name -> slot, per stage and for the terminal node.
    """

    spec: MissionSpec
    problem: Problem
    model: RobotModel
    n_nodes: int
    xs_init: jnp.ndarray
    us_init: jnp.ndarray
    u_hover: np.ndarray
    slots: dict[str, dict[str, str]]

    @property
    def times(self) -> np.ndarray:
        """(n_nodes + 1,) node times [s]."""
        return np.arange(self.n_nodes + 1) * self.spec.dt

    def trim(self, xs, us):
        """The unpadded trajectory: xs (n_nodes + 1, nx), us (n_nodes, nu)."""
        return np.asarray(xs)[: self.n_nodes + 1], np.asarray(us)[: self.n_nodes]

    def contact_table(self) -> list[list]:
        """Per declared contact: [name, frame, type, axes, first row, rows] (empty without)."""
        if self.problem.modes is None:
            return []
        out, start = [], 0
        for c, cs in zip(self.problem.dynamics.contacts.contacts, self.spec.contacts, strict=True):
            out.append([c.name, cs.frame, str(c.type), str(c.axes), start, c.dim])
            start += c.dim
        return out

    def control_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(u_lb, u_ub) (n_nodes, nu): the plan's per-node control bounds (the actuators',
        with the stages' ``thrust_bounds_n``), for a controller that keeps them."""
        return np.asarray(self.problem.u_lb)[: self.n_nodes], np.asarray(self.problem.u_ub)[: self.n_nodes]

    def contact_plan(self, xs, us):
        """(ContactDynamics, modes (n_nodes,), forces (n_nodes, nc)) of a mission with contacts
        and its trimmed solution: the plan's contact schedule and forces, for a controller
        through contact phases (``rail_mpc(..., contact_plan=...)``); None without contacts."""
        if self.problem.modes is None:
            return None
        forces, _ = self.contact_forces(xs, us)
        return self.problem.dynamics, jax.tree.map(lambda a: a[: self.n_nodes], self.problem.modes), forces

    def contact_forces(self, xs, us):
        """(forces (n_nodes, nc), active (n_nodes, nc)) of an unpadded trajectory (from
        :meth:`trim`): each node's contact forces under its contact state; None without
        contacts."""
        if self.problem.modes is None:
            return None
        n = self.n_nodes
        states = jax.tree_util.tree_map(lambda a: a[:n], self.problem.modes.state)
        f = _node_forces_program(self.problem.dynamics.contacts)(
            self.model, jnp.asarray(xs[:n], self.model.dtype), jnp.asarray(us, self.model.dtype), states)
        return np.asarray(f, float), np.asarray(states.active, float)

    def stage_tables(self) -> StageTables:
        """Per-stage start/end times, governing task stage, first node and running cost data."""
        spec = self.spec
        times = spec.stage_times()
        starts, ends = [t0 for t0, _ in times], [t1 for _, t1 in times]
        first = np.cumsum([0] + [st.nodes for st in spec.stages[:-1]])
        governing = np.arange(len(spec.stages))
        for i in range(len(spec.stages) - 2, -1, -1):
            if spec.stages[i].kind is not StageKind.TASK:
                governing[i] = governing[i + 1]
        first = np.minimum(first, self.n_nodes - 1)
        stack, data = self.problem.cost.residual, self.problem.cost.running
        take = lambda a: np.asarray(a)[first]  # noqa: E731
        task = tuple(frozenset(slot for name, slot in self.slots[s.name].items() if name not in spec.default_terms)
                     for s in spec.stages)
        return StageTables(tuple(s.name for s in spec.stages), tuple(s.kind for s in spec.stages), np.array(starts),
                           np.array(ends), governing, first, tuple(stack.names), stack.slices(self.model),
                           {n: take(v) for n, v in data.refs.items()}, take(data.weights), take(data.lb), take(data.ub),
                           task)


def compile_mission(spec: MissionSpec, model: RobotModel | None = None, *, bucket: int = DEFAULT_BUCKET,
                    extra_slots: tuple[set[str], set[str]] | None = None,
                    u_hover: np.ndarray | None = None) -> CompiledMission:
    """Build the padded :class:`Problem` of a mission.

    Args:
      spec: from :func:`~borinot_jax.missions.load_mission`.
      model: the robot model (default: built from the spec's robot description).
      bucket: pad the running horizon to a multiple of this many nodes (1: no padding).
      extra_slots: (running, terminal) slots to include with zero weight (see module doc); slots
        of the contact-force kinds are left out of a mission without contacts.
      u_hover: the minimum-norm hover controls at the mission's x0 (nu,), when already
        computed (default: :func:`~borinot_jax.dynamics.hover_controls`); taken within the
        actuator bounds here (:func:`~borinot_jax.dynamics.allocation.hover_allocation`).
    """
    if model is None:
        model = build_model(spec.robot.description)
    x0 = np.asarray(spec.x0, float)
    if u_hover is None:
        u_hover = hover_controls(model, jnp.asarray(x0, model.dtype))
    # within the bounds (the same generalized force; the validator refused a start where
    # none exists, and a model passed here that cannot hover keeps the minimum-norm controls)
    bounded = hover_allocation(model, u_star=u_hover)
    u_hover = np.asarray(u_hover if bounded is None else bounded, float)
    running, terminal = mission_slots(spec)
    if extra_slots is not None:
        # a slot pricing a contact's force means nothing without contacts: left out
        usable = (lambda s: True) if spec.contacts else (lambda s: not REGISTRY[_parse_slot(s)[0]].needs_contacts)
        running |= {s for s in extra_slots[0] if usable(s)}
        terminal |= {s for s in extra_slots[1] if usable(s)}
    n_pad = int(np.ceil(spec.n_nodes / bucket) * bucket) if bucket > 1 else spec.n_nodes
    dynamics, modes = contact_schedule(spec, model, n_pad)
    contacts = getattr(dynamics, "contacts", None)
    run_stack = _stack(_ordered(running, model), model, terminal=False, contacts=contacts)
    term_stack = _stack(_ordered(terminal, model), model, terminal=True, contacts=contacts)
    values, slots = [], {}
    for stage in spec.stages:
        node_slots = _node_slots(stage.terms)
        slots[stage.name] = {t.name: s for s, t in node_slots.items()}
        values += [_values(node_slots, u_hover)] * stage.nodes
    term_slots = _node_slots(spec.terminal)
    slots["<terminal>"] = {t.name: s for s, t in term_slots.items()}
    n = len(values)
    dt = [spec.dt] * n + [0.0] * (n_pad - n)
    values += [{}] * (n_pad - n)
    if modes is not None:
        values = [dict(v) for v in values]  # stage nodes share one dict
        _with_contact_states(run_stack, values, modes)
    u_lb, u_ub = control_bounds(spec, model, n_pad)
    problem = assemble_problem(model, x0, dt, run_stack, values, term_stack, _values(term_slots, u_hover),
                               dynamics=dynamics, modes=modes, u_lb=u_lb, u_ub=u_ub)
    xs_init, us_init = warm_start(spec, model, u_hover, n_pad)
    if isinstance(spec.initial_guess.states, str) and spec.initial_guess.states == "rollout":
        xs_init = rollout_states(problem, us_init, spec.source)
    return CompiledMission(spec, problem, model, n, xs_init, us_init, u_hover, slots)


@jax.jit
def _rollout(problem: Problem, us):
    return rollout(problem, us)


def rollout_states(problem: Problem, us, source: str | None = None) -> jnp.ndarray:
    """(N + 1, nx): ``states: rollout`` of an ``initial_guess``, the problem's dynamics
    (its contact schedule and impact maps included) integrated from x0 under ``us``.

    A start with no gaps: FDDP then begins from a feasible trajectory instead of closing
    the defects of x0-at-every-node (which a jump, whose take-off and touch-down are fixed
    nodes, does not survive). One compile of the rollout per problem structure; raises
    :class:`ConfigError` (``source``: the mission file) naming the first node whose state is
    not finite (the guess controls drove the dynamics out of their domain).
    """
    xs = _rollout(problem, us)
    bad = np.flatnonzero(~np.all(np.isfinite(np.asarray(xs)), axis=1))
    if bad.size:
        raise ConfigError(source, "initial_guess.states", f"the rollout's state at node {int(bad[0])} is not finite "
                          "under the guess controls")
    return xs


def control_bounds(spec: MissionSpec, model: RobotModel, n_pad: int) -> tuple[np.ndarray, np.ndarray]:
    """(u_lb, u_ub) (n_pad, nu): the robot's actuator bounds, with a stage's
    ``thrust_bounds_n`` on its nodes' rotor thrusts (padding nodes: the robot's)."""
    lb = np.tile(np.asarray(model.u_lb, float), (n_pad, 1))
    ub = np.tile(np.asarray(model.u_ub, float), (n_pad, 1))
    k = 0
    for st in spec.stages:
        if st.thrust_bounds is not None:
            lb[k : k + st.nodes, : model.nr] = st.thrust_bounds[0]
            ub[k : k + st.nodes, : model.nr] = st.thrust_bounds[1]
        k += st.nodes
    return lb, ub


def contact_schedule(spec: MissionSpec, model: RobotModel, n_pad: int):
    """(dynamics, modes) of a mission: free :class:`RobotDynamics` and no modes without
    ``contacts``; else :class:`ContactDynamics` of the declared contacts and one
    :class:`~borinot_jax.dynamics.contact.ContactMode` per running node (the stage's held
    contacts; padding nodes keep the last node's; the step into a stage whose contacts start
    ends with the impact map on the rows held there, with the mission's restitution).

    What is structure (a change compiles): the declared contacts (frames, types, axes) and
    whether the mission has a touch-down; what is data: the schedule, references, gains,
    restitution.
    """
    if not spec.contacts:
        return RobotDynamics(spec.integrator), None
    contacts = _contact.ContactModel(tuple(_contact.ContactFrame(c.name, model.frame_id(c.frame), c.type, c.axes)
                                           for c in spec.contacts))
    q0 = jnp.asarray(spec.x0[: model.nq], model.dtype)
    positions, rotations = [], []
    for c in spec.contacts:
        R, p = frame_placement(model, q0, model.frame_id(c.frame))
        positions.append(np.asarray(p) if c.position is None else c.position)
        rotations.append(np.asarray(R) if c.orientation is None else np.asarray(quat_to_rot(jnp.asarray(c.orientation))))
    names = [c.name for c in spec.contacts]
    active = np.zeros((n_pad, contacts.nc))
    k = 0
    for st in spec.stages:
        for name in st.contacts:
            c = spec.contacts[names.index(name)]
            rows = np.arange(contacts.rows(name).start, contacts.rows(name).stop)
            rows = np.delete(rows, list(c.free_axes))  # e.g. a rail: the translation row along it is free
            active[k : k + st.nodes, rows] = 1.0
        k += st.nodes
    active[k:] = active[k - 1]
    modes = _contact.contact_modes(contacts, active, position=np.stack(positions), rotation=np.stack(rotations),
                                   gains=np.array([c.gains for c in spec.contacts]), restitution=spec.restitution,
                                   dtype=model.dtype)
    impacts = bool(np.any(np.asarray(modes.impact) > 0))
    return ContactDynamics(contacts, spec.integrator, impacts=impacts), modes


def compile_for_store(spec: MissionSpec, solver, store, model: RobotModel | None = None, *,
                      bucket: int = DEFAULT_BUCKET) -> CompiledMission:
    """:func:`compile_mission` that shares the compiled solver of a related mission.

    When ``store`` (a :class:`~borinot_jax.solvers.programs.ProgramStore`) holds programs of
    this mission's family (same robot topology, integrator, horizon bucket, dtype and
    ``solver`` settings) for a superset of its cost slots, the mission is compiled with the
    missing slots at zero weight: the same optimisation problem (a zero-weight term adds
    exact zeros to the cost and its derivatives), and the stored program is loaded instead
    of compiling a new one. The slot set used is remembered in the store. Without a store
    this is ``compile_mission``.
    """
    if store is None:
        return compile_mission(spec, model, bucket=bucket)
    from ..solvers.programs import family_key

    if model is None:
        model = build_model(spec.robot.description)
    # the hover controls through the store too: no tracing or lowering on a warm start
    x0 = jnp.asarray(spec.x0, model.dtype)
    u_hover = store.program("hover_controls", hover_controls, (model, x0))(model, x0)
    mission = compile_mission(spec, model, bucket=bucket, u_hover=u_hover)

    family = family_key(mission.problem, solver, mission.xs_init, mission.us_init)
    own = tuple(frozenset(s) for s in mission_slots(spec))
    chosen = store.smallest_superset(family, *own) or own
    if chosen != own:
        mission = compile_mission(spec, model, bucket=bucket, extra_slots=chosen, u_hover=u_hover)
    store.add_family_member(family, *chosen)
    return mission


@functools.cache
def _node_forces_program(contacts: _contact.ContactModel):
    """The jitted per-node contact forces of a contact model (one program per model, reused:
    a new closure per call traced and compiled again, 4.4 s each for perch)."""
    return jax.jit(jax.vmap(lambda model, x, u, s: _contact.contact_forces(model, contacts, s, x, u),
                            in_axes=(None, 0, 0, 0)))


def union_slots(specs) -> tuple[set[str], set[str]]:
    """The union of the slots of several missions (for :func:`compile_mission`'s extra_slots)."""
    run, term = set(), set()
    for s in specs:
        r, t = mission_slots(s)
        run |= r
        term |= t
    return run, term


def warm_start(spec: MissionSpec, model: RobotModel, u_hover: np.ndarray, n_pad: int) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(xs (n_pad + 1, nx), us (n_pad, nu)) of the mission's ``initial_guess`` on the padded horizon.

    Padding nodes (dt = 0) repeat the last state and carry the hover controls. The controls
    are clipped to their bounds (a stage's ``thrust_bounds_n`` included) (a box solver that fails at once returns its warm start).
    """
    n, guess = spec.n_nodes, spec.initial_guess
    x0 = np.asarray(spec.x0, float)
    xs = np.tile(x0, (n_pad + 1, 1))
    if not isinstance(guess.states, str):  # a trajectory file's (n + 1, nx) states
        xs[: n + 1] = guess.states
        xs[n + 1 :] = guess.states[-1]
    us = np.tile(np.asarray(u_hover, float), (n_pad, 1))
    if isinstance(guess.controls, str):
        if guess.controls == "zero":
            us[:n] = 0.0
        elif guess.controls == "reference":
            us[:n] = reference_controls(spec, u_hover)
    else:  # (nu,) for every node or (n, nu) from a file
        us[:n] = guess.controls
    lb, ub = control_bounds(spec, model, n_pad)  # a stage's thrust bounds included
    us = np.clip(us, lb, ub)
    return jnp.asarray(xs, model.dtype), jnp.asarray(us, model.dtype)


def reference_controls(spec: MissionSpec, u_hover: np.ndarray) -> np.ndarray:
    """(N, nu): ``controls: reference`` of an ``initial_guess``, each running node's
    ``control`` term reference (the heaviest such term of its stage; hover where the stage
    has none or references hover)."""
    out, k = np.tile(np.asarray(u_hover, float), (spec.n_nodes, 1)), 0
    for st in spec.stages:
        terms = [t for t in st.terms if t.kind == "control" and t.ref is not None]
        if terms:
            out[k : k + st.nodes] = max(terms, key=lambda t: t.weight).ref
        k += st.nodes
    return out


#: The iteration limits a compiled solver program is built for (:func:`program_max_iter`).
MAX_ITER_BUCKETS = (100, 300, 1000, 3000, 10_000)


def program_max_iter(max_iter: int) -> int:
    """The static ``max_iter`` to compile a host-driven solve for: the smallest bucket
    >= ``max_iter``, so that missions with limits of 200 and 300 share one program (the
    host loop stops at the mission's own limit; the log arrays are sized to the bucket)."""
    return next((b for b in MAX_ITER_BUCKETS if b >= max_iter), max_iter)


def make_solver(spec: MissionSpec, max_iter: int | None = None):
    """The solver of the mission's ``solver`` block (kind, max_iter, th_stop, reg_init, reg_max).

    ``max_iter`` (e.g. ``borinot solve --max-iter``) replaces the file's ``solver.max_iter``.
    """
    from .. import solvers

    make = {SolverKind.BOX_FDDP: solvers.BoxFDDP, SolverKind.BOX_DDP: solvers.BoxDDP,
            SolverKind.FDDP: solvers.UnconstrainedFDDP, SolverKind.DDP: solvers.DDP}[spec.solver_kind]
    options = dict(spec.solver_options)
    if spec.th_stop is not None:
        options["th_stop"] = spec.th_stop
    if "reg_init" in options:
        options["reg_min"] = min(options["reg_init"], solvers.FDDP.reg_min)
    return make(max_iter=spec.max_iter if max_iter is None else max_iter, **options)
