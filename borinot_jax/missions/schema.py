"""Mission files (YAML) -> validated, typed specs. No JAX here.

A mission is an initial state, a time step and a sequence of stages; every node of a stage
carries the mission's ``defaults`` cost terms overridden by the stage's own. The full key
reference, with units, is ``docs/mission_schema.md``; in short::

    name: sagittal_2.0
    robot: borinot                      # bundled robot or platform file (relative path)
    dt_s: 0.02
    integrator: euler                   # euler | rk4
    initial_state:
      base_position_m: [0, 0, 0]
      base_orientation_rpy_deg: [0, 0, 0]          # or base_orientation_quat_xyzw
      joints_rad: {flying_arm_2__j_bl_link1: 0.0}  # by joint name (missing: 0)
    defaults:                           # cost terms at every node
      reg_state: {kind: state, weight: 0.1, ref: initial}
      reg_control: {kind: control, weight: 0.01, ref: hover}
    stages:
      - name: to_waypoint
        duration_s: 2.0                 # a multiple of dt_s; 0 = one waypoint node
        kind: navigation                # navigation | task
      - name: hold
        duration_s: 0.6
        kind: task
        costs:
          base_pose: {kind: frame_placement, frame: borinot__base_link, weight: 2000,
                      position_m: [5, 0, 0]}
          reg_control: {weight: 0.1}    # partial override of a default term
          reg_state: null               # switched off in this stage
    terminal:                           # optional: the terminal node starts from the
      costs: {}                         # last stage's terms (control terms dropped)
    solver: {kind: box_fddp, max_iter: 200}         # optional; box_fddp | box_ddp | fddp | ddp
    initial_guess: {controls: hover, states: initial}   # optional warm start (or a .npz file; rollout)

Size limits (a typo must not fill the memory): at most :data:`MAX_RUNNING_NODES` running
nodes per mission and ``solver.max_iter`` <= :data:`MAX_ITERATIONS`.

Every problem is reported as :class:`~borinot_jax._validate.ConfigError` naming the file, the
key path and what was expected.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from .._choices import (
    Activation, BoundFeedback, ContactAxes, ContactType, Integrator, SolverKind, StageKind, ValueHessian,
)
from .._validate import MAX_ITERATIONS, MAX_RUNNING_NODES, ConfigError, Node, did_you_mean, load_yaml
from ..costs.residuals import KINDS, REGISTRY, RobotFacts, TermInput, read_state
from ..costs.residuals.base import orientation as orientation_of
from ..dynamics.description import RobotDescription, load_description

_COMMON_TERM_KEYS = ("kind", "weight", "activation", "activation_weights")

#: ``solver.max_iter`` when the file gives none. The size limits (a typo must not fill the
#: memory) are ``MAX_RUNNING_NODES`` (running nodes per mission) and ``MAX_ITERATIONS``
#: (``solver.max_iter``), from :mod:`borinot_jax._validate`.
DEFAULT_MAX_ITER = 200


@dataclasses.dataclass(frozen=True)
class RobotInfo(RobotFacts):
    """What validation needs to know of the robot (names and sizes; no JAX) and its description."""

    description: RobotDescription | None = None

    @property
    def nx(self) -> int:
        return 13 + 2 * self.nj

    @classmethod
    def of(cls, desc: RobotDescription) -> RobotInfo:
        m = desc.pin_model
        frames = tuple(dict.fromkeys(f.name for f in m.frames if f.parentJoint >= 1))
        return cls(joints=tuple(m.names[2:]), frames=frames, nr=len(desc.rotors), description=desc)


@dataclasses.dataclass(frozen=True)
class TermSpec:
    """One cost term at one node, in SI units and the library's internal layouts.

    ``ref`` is the residual reference (e.g. position + quaternion xyzw for placements);
    ``ref`` is None for a control term referenced to the hover controls (resolved when the
    mission is compiled). ``lb``/``ub`` are set for barrier activations.
    """

    name: str
    kind: str  # a residual kind name (costs.residuals.KINDS)
    frame: str | None
    weight: float
    ref: np.ndarray | None
    act_weights: np.ndarray | None = None
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class StageSpec:
    name: str
    duration_s: float
    kind: StageKind
    terms: tuple[TermSpec, ...]
    nodes: int  # running nodes this stage contributes (after the waypoint rule)
    contacts: tuple[str, ...] = ()  # the declared contacts that hold during the stage
    thrust_bounds: tuple[float, float] | None = None  # per-rotor thrust bounds [N] of the stage (None: the robot's)


@dataclasses.dataclass(frozen=True)
class ContactSpec:
    """A declared rigid contact (``contacts`` of a mission file), SI units.

    Attributes:
      name: its label (stages name it in their ``contacts`` list). frame: the robot's frame.
      type: point (3 rows) or placement (6). axes: of its rows and forces.
      gains: Baumgarte (Kp [1/s^2], Kd [1/s]).
      position: (3,) world reference [m], or None: the frame's position at the initial state.
      orientation: (4,) xyzw reference of a placement, or None: the frame's at the initial state.
      free_axes: world translation axes (0, 1, 2) whose rows are left free: a placement
        free along z is a vertical prismatic rail; a point contact free along y lets a planar
        leg's foot (whose y row is identically zero) be held by its x and z rows.
    """

    name: str
    frame: str
    type: ContactType
    axes: ContactAxes
    gains: tuple[float, float]
    position: np.ndarray | None
    orientation: np.ndarray | None
    free_axes: tuple[int, ...] = ()

    @property
    def dim(self) -> int:
        return 3 if self.type == ContactType.POINT else 6


@dataclasses.dataclass(frozen=True)
class InitialGuess:
    """The solver's warm start (``initial_guess`` of a mission file).

    Attributes:
      controls: ``"hover"`` (the hover controls at x0, within the bounds: :func:`check_hover`;
        every node), ``"zero"``,
        ``"reference"`` (each node's ``control`` term reference: a stage's commanded
        controls, e.g. a full-torque push; hover where a stage has none), a (nu,) array
        (every node) or an (N, nu) array (from a trajectory file).
      states: ``"initial"`` (x0 at every node), ``"rollout"`` (the mission's own dynamics,
        contact schedule and impacts integrated from x0 under the guess controls: a
        dynamically feasible start) or an (N+1, nx) array (from a trajectory file).
      sources: the trajectory files the arrays came from.
    """

    controls: str | np.ndarray = "hover"
    states: str | np.ndarray = "initial"
    sources: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class MissionSpec:
    """A validated mission (plain Python and numpy)."""

    name: str
    description: str
    source: str
    robot: RobotInfo
    dt: float
    integrator: Integrator
    x0: np.ndarray
    stages: tuple[StageSpec, ...]
    terminal: tuple[TermSpec, ...]
    max_iter: int
    th_stop: float | None
    default_terms: tuple[str, ...] = ()  # names of the ``defaults`` block (regularization)
    solver_kind: SolverKind = SolverKind.BOX_FDDP
    solver_options: tuple[tuple[str, float | bool | str], ...] = ()  # reg_init, reg_max, bound_feedback, value_hessian
    initial_guess: InitialGuess = InitialGuess()
    contacts: tuple[ContactSpec, ...] = ()
    restitution: float = 0.0  # of the impacts at touch-downs (a stage whose contacts start)

    @property
    def n_nodes(self) -> int:
        return sum(s.nodes for s in self.stages)

    @property
    def duration_s(self) -> float:
        return self.n_nodes * self.dt

    def stage_times(self) -> tuple[tuple[float, float], ...]:
        """(start, end) time [s] of every stage, in the order of ``stages``.

        A stage spans its running nodes (``StageSpec.nodes``), so a zero-duration waypoint
        stage spans the one node it takes from the stage after it (a zero-duration last
        stage has start == end).
        """
        t, out = 0.0, []
        for s in self.stages:
            out.append((t, t + s.nodes * self.dt))
            t += s.nodes * self.dt
        return tuple(out)


# ---------------------------------------------------------------------------------------
# Cost terms
# ---------------------------------------------------------------------------------------


def read_term(name: str, node: Node, robot: RobotInfo, x0: np.ndarray, contacts: tuple[ContactSpec, ...] = ()) -> TermSpec:
    """Validate one cost term (after merging a stage override onto its default).

    The keys every term has (kind, weight, activation, activation_weights, frame for the
    frame kinds, contact for the kinds of a contact's force) are read here; the kind's own
    keys by its class (``costs.residuals``). ``contacts``: the mission's declared contacts.
    """
    if not isinstance(node.value, dict):
        raise node.error(f"expected a cost term mapping (kind, weight, ...), got {node.value!r}")
    if "kind" not in node.value:
        raise node.error("missing required key 'kind'")
    kind = node.child("kind").string(KINDS)
    cls = REGISTRY[kind]
    where = ("contact",) if cls.needs_contacts else ("frame",) if cls.takes_frame else ()
    keys = node.mapping(required=("kind", "weight"), optional=_COMMON_TERM_KEYS + where + cls.yaml_keys)
    weight = keys["weight"].number(min=0.0)
    activation = keys["activation"].choice(Activation) if "activation" in keys else Activation.QUADRATIC
    if activation is Activation.BARRIER and not cls.allows_barrier:
        barrier_kinds = ", ".join(k for k in KINDS if REGISTRY[k].allows_barrier)
        raise keys["activation"].error(f"a barrier activation is available for {barrier_kinds}, not {kind}")
    frame, contact = None, None
    if cls.needs_contacts:
        declared = tuple(c.name for c in contacts)
        if "contact" not in keys:
            raise node.error(f"a {kind} term needs a 'contact' (declared: {', '.join(declared) or 'none'})")
        cname = keys["contact"].string()
        if cname not in declared:
            raise keys["contact"].error(f"unknown contact {cname!r}{did_you_mean(cname, declared)}; declared in "
                                        f"'contacts': {', '.join(declared) or 'none'}")
        contact = contacts[declared.index(cname)]
        frame = contact.frame
    elif cls.takes_frame:
        if "frame" not in keys:
            raise node.error(f"a {kind} term needs a 'frame'")
        frame = keys["frame"].string()
        if frame not in robot.frames:
            raise keys["frame"].error(f"unknown frame {frame!r}{did_you_mean(frame, robot.frames)}; "
                                      f"frames: {', '.join(robot.frames)}")
    aw = keys.get("activation_weights")
    own = {k: v for k, v in keys.items() if k in cls.yaml_keys}
    data = cls.read(TermInput(own, node, activation is Activation.BARRIER, aw, robot, x0))
    if contact is not None:
        data = cls.for_contact(data, contact.dim, node)
    if data.act_weights is not None and np.any(data.act_weights < 0):
        raise aw.error("expected non-negative activation weights")
    return TermSpec(name, kind, frame, weight, data.ref, data.act_weights, data.lb, data.ub)


def _merge_terms(base: dict[str, Node], overrides: Node | None) -> dict[str, Node]:
    """Stage terms: the defaults, with per-term shallow overrides; ``name: null`` removes."""
    out = dict(base)
    if overrides is None:
        return out
    for name, node in overrides.items():
        if node.value is None:
            if name not in out:
                raise node.error(f"'{name}: null' removes a default term, but there is no default {name!r}")
            del out[name]
        elif name in out and isinstance(node.value, dict) and isinstance(out[name].value, dict):
            merged = {**out[name].value, **node.value}
            if merged.get("kind") != out[name].value.get("kind"):
                raise node.error(f"an override cannot change the kind of {name!r} ({out[name].value.get('kind')})")
            out[name] = Node(merged, node.file, node.path)
        else:
            out[name] = node
    return out


# ---------------------------------------------------------------------------------------
# Missions
# ---------------------------------------------------------------------------------------

_TOP_KEYS = ("name", "description", "robot", "dt_s", "integrator", "initial_state", "defaults", "stages", "terminal", "solver",
             "initial_guess", "contacts", "impact_restitution")
_CONTACT_KEYS = ("frame", "type", "axes", "baumgarte_gains", "position_m", "orientation_rpy_deg", "orientation_quat_xyzw",
                 "free_axes")
_AXES = ("x", "y", "z")
DEFAULT_BAUMGARTE_GAINS = (0.0, 20.0)  # Kp [1/s^2], Kd [1/s]: damp the contact velocity


def read_contacts(node: Node, robot: RobotInfo) -> tuple[ContactSpec, ...]:
    """The ``contacts`` block: name -> {frame, type, axes, baumgarte_gains, position_m, ...}."""
    out = []
    for name, cn in node.items():
        ck = cn.mapping(required=("frame",), optional=_CONTACT_KEYS)
        frame = ck["frame"].string()
        if frame not in robot.frames:
            raise ck["frame"].error(f"unknown frame {frame!r}{did_you_mean(frame, robot.frames)}; frames: "
                                    f"{', '.join(robot.frames)}")
        same = [c.name for c in out if c.frame == frame]
        if same:
            raise ck["frame"].error(f"frame {frame!r} already carries contact {same[0]!r} (one contact per frame)")
        ctype = ck["type"].choice(ContactType) if "type" in ck else ContactType.POINT
        axes = ck["axes"].choice(ContactAxes) if "axes" in ck else ContactAxes.WORLD
        gains = DEFAULT_BAUMGARTE_GAINS
        if "baumgarte_gains" in ck:
            g = ck["baumgarte_gains"].vector(2)
            if min(g) < 0:
                raise ck["baumgarte_gains"].error(f"expected gains [Kp 1/s^2, Kd 1/s] >= 0, got {list(g)}")
            gains = (float(g[0]), float(g[1]))
        position = np.array(ck["position_m"].vector(3)) if "position_m" in ck else None
        orientation = None
        if "orientation_rpy_deg" in ck or "orientation_quat_xyzw" in ck:
            if ctype is not ContactType.PLACEMENT:
                key = "orientation_rpy_deg" if "orientation_rpy_deg" in ck else "orientation_quat_xyzw"
                raise ck[key].error("an orientation is only for a placement contact (type: placement)")
            orientation = orientation_of(ck, "orientation_rpy_deg", "orientation_quat_xyzw", cn)
        free = ()
        if "free_axes" in ck:
            if axes is not ContactAxes.WORLD:
                raise ck["free_axes"].error("free axes are world axes: they need 'axes: world'")
            free = tuple(_AXES.index(a.string(_AXES)) for a in ck["free_axes"].sequence(min_len=1))
            if len(set(free)) != len(free):
                raise ck["free_axes"].error("an axis is named twice")
            if ctype is ContactType.POINT and len(free) == 3:
                raise ck["free_axes"].error("a point contact free along x, y and z holds nothing")
        out.append(ContactSpec(name, frame, ctype, axes, gains, position, orientation, free))
    return tuple(out)

_SOLVER_KEYS = ("kind", "max_iter", "th_stop", "reg_init", "reg_max", "bound_feedback", "value_hessian")


def load_mission_file(file: str | Path) -> MissionSpec:
    """Read and validate a mission file (and the robot it names)."""
    file = Path(file)
    root = Node(load_yaml(file), file)
    keys = root.mapping(required=("robot", "dt_s", "stages"), optional=_TOP_KEYS)
    robot_node = keys["robot"]
    robot_name = robot_node.string()
    target: Any = robot_name
    if robot_name.endswith((".yaml", ".yml")):
        target = (file.parent / robot_name) if not Path(robot_name).is_absolute() else Path(robot_name)
    try:
        desc = load_description(target)
    except ConfigError as err:
        if err.file == "<input>":
            raise robot_node.error(err.message) from None
        raise
    robot = RobotInfo.of(desc)
    dt = keys["dt_s"].number(positive=True)
    integrator = keys["integrator"].choice(Integrator) if "integrator" in keys else Integrator.EULER
    x0 = read_state(keys["initial_state"], robot) if "initial_state" in keys else read_state(Node({}, file, "initial_state"), robot)
    check_hover(robot_node, desc, x0)
    desc_thrust = (max(r.thrust_min for r in desc.rotors), min(r.thrust_max for r in desc.rotors))

    defaults = dict(keys["defaults"].items()) if "defaults" in keys else {}
    contacts = read_contacts(keys["contacts"], robot) if "contacts" in keys else ()
    declared = tuple(c.name for c in contacts)
    restitution = keys["impact_restitution"].number(min=0.0, max=1.0) if "impact_restitution" in keys else 0.0
    stage_nodes = keys["stages"].sequence(min_len=1)
    names: set[str] = set()
    raw = []
    for node in stage_nodes:
        sk = node.mapping(required=("name", "duration_s"), optional=("kind", "costs", "contacts", "thrust_bounds_n"))
        sname = sk["name"].string()
        if sname in names:
            raise sk["name"].error(f"duplicate stage name {sname!r}")
        names.add(sname)
        duration = sk["duration_s"].number(min=0.0)
        steps = duration / dt
        total = sum(r[2] for r in raw) + steps
        if total > MAX_RUNNING_NODES:
            raise sk["duration_s"].error(
                f"expected at most {MAX_RUNNING_NODES:,} running nodes per mission, got {total:,.0f} nodes up to this "
                f"stage (duration_s {duration:g} s / dt_s {dt:g} s = {steps:,.0f} nodes); a typo?")
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise sk["duration_s"].error(f"expected a multiple of dt_s = {dt:g} s, got {duration:g}")
        skind = sk["kind"].choice(StageKind) if "kind" in sk else StageKind.NAVIGATION
        held = ()
        if "contacts" in sk:
            held = tuple(c.string() for c in sk["contacts"].sequence())
            for c, cnode in zip(held, sk["contacts"].sequence(), strict=True):
                if c not in declared:
                    raise cnode.error(f"unknown contact {c!r}{did_you_mean(c, declared)}; declared in 'contacts': "
                                      f"{', '.join(declared) or 'none'}")
            if len(set(held)) != len(held):
                raise sk["contacts"].error(f"a contact is named twice: {list(held)}")
        thrust = None
        if "thrust_bounds_n" in sk:
            thrust = sk["thrust_bounds_n"].vector(2)
            lo_r, hi_r = desc_thrust
            if not (lo_r - 1e-12 <= thrust[0] <= thrust[1] <= hi_r + 1e-12):
                raise sk["thrust_bounds_n"].error(f"expected [lo, hi] per rotor within the robot's [{lo_r:g}, {hi_r:g}] N, "
                                                  f"lo <= hi, got {list(thrust)}")
            thrust = (float(thrust[0]), float(thrust[1]))
        raw.append((sname, duration, int(round(steps)), skind, _merge_terms(defaults, sk.get("costs")), node, held, thrust))

    # Waypoint rule (eagle-mpc's): a zero-duration stage is one node; the next stage loses one.
    counts = [r[2] for r in raw]
    for i, r in enumerate(raw):
        if r[2] == 0 and i < len(raw) - 1:
            counts[i] = 1
            counts[i + 1] -= 1
            if counts[i + 1] < 0 or (raw[i + 1][2] == 0):
                raise r[5].error("two consecutive zero-duration stages (a waypoint needs a following stage with time)")
    if sum(counts) == 0:
        raise keys["stages"].error("the mission has no running node (all durations are 0)")

    stages = []
    for (sname, duration, _, skind, term_nodes, node, held, thrust), n in zip(raw, counts):
        terms = tuple(read_term(t, tn, robot, x0, contacts) for t, tn in term_nodes.items())
        stages.append(StageSpec(sname, duration, skind, terms, n, held, thrust))

    last_terms = raw[-1][4]
    if "terminal" in keys:
        tk = keys["terminal"].mapping(optional=("costs",))
        last_terms = _merge_terms(last_terms, tk.get("costs"))
    terminal = tuple(t for t in (read_term(n, tn, robot, x0, contacts) for n, tn in last_terms.items()) if not REGISTRY[t.kind].uses_control)

    max_iter, th_stop, kind, options = DEFAULT_MAX_ITER, None, SolverKind.BOX_FDDP, ()
    if "solver" in keys:
        sv = keys["solver"].mapping(optional=_SOLVER_KEYS)
        kind = sv["kind"].choice(SolverKind) if "kind" in sv else kind
        max_iter = sv["max_iter"].integer(min=1, max=MAX_ITERATIONS) if "max_iter" in sv else max_iter
        th_stop = sv["th_stop"].number(positive=True) if "th_stop" in sv else None
        options = tuple((k, sv[k].number(positive=True)) for k in ("reg_init", "reg_max") if k in sv)
        if "reg_init" in sv and "reg_max" in sv and dict(options)["reg_init"] > dict(options)["reg_max"]:
            raise sv["reg_init"].error(f"expected reg_init <= reg_max = {dict(options)['reg_max']:g}, "
                                       f"got {dict(options)['reg_init']:g}")
        if "bound_feedback" in sv:
            node = sv["bound_feedback"]
            options += (("bound_feedback", node.boolean() if isinstance(node.value, bool) else
                         str(node.choice(BoundFeedback))),)
        if "value_hessian" in sv:
            options += (("value_hessian", str(sv["value_hessian"].choice(ValueHessian))),)
    n_nodes = sum(st.nodes for st in stages)
    guess = read_initial_guess(keys["initial_guess"], robot, n_nodes, file) if "initial_guess" in keys else InitialGuess()
    name = keys["name"].string() if "name" in keys else file.stem
    description = keys["description"].string() if "description" in keys else ""
    return MissionSpec(name, description, str(file), robot, dt, integrator, x0, tuple(stages), terminal, max_iter, th_stop,
                       tuple(defaults), kind, options, guess, contacts, restitution)


# ---------------------------------------------------------------------------------------
# Hover and the initial guess
# ---------------------------------------------------------------------------------------


def check_hover(node: Node, desc: RobotDescription, x0: np.ndarray) -> None:
    """Refuse a robot that cannot hover at x0 within its actuator bounds.

    The hover controls are the minimum-norm allocation ``pinv(B) b(x0)`` (numpy; equal to
    :func:`borinot_jax.dynamics.hover_controls`) when it is within the bounds, else the
    minimum-norm allocation of the same generalized force within them
    (:mod:`borinot_jax.dynamics.allocation`): the solver's default warm start and the default
    control reference. When neither exists, box-FDDP would start infeasible: refused.
    """
    from ..dynamics.allocation import minimum_norm_within_bounds, outside_bounds

    u = desc.hover_controls(x0)
    lo, hi = desc.control_bounds()
    bad = outside_bounds(u, lo, hi)
    if not np.any(bad) or minimum_norm_within_bounds(desc.actuation_matrix(), u, lo, hi) is not None:
        return
    nr = len(desc.rotors)
    parts = []
    if np.any(bad[:nr]):
        k = int(np.argmax(np.where(bad[:nr], np.maximum(u[:nr] - hi[:nr], lo[:nr] - u[:nr]), -np.inf)))
        m = desc.pin_model
        g = float(np.linalg.norm(m.gravity.linear))
        weight = g * sum(m.inertias[i].mass for i in range(1, m.njoints))
        # upward direction in the base frame, and the most the rotors can push along it
        quat = x0[3:7] / np.linalg.norm(x0[3:7])
        up = _rotation_xyzw(quat).T @ (-np.asarray(m.gravity.linear) / max(g, 1e-300))
        lift = sum(r.thrust_max * max(0.0, float(np.dot(r.axis, up))) for r in desc.rotors)
        r = desc.rotors[k]
        parts.append(
            f"no allocation within the thrust bounds gives the hover force (the minimum-norm one needs rotor "
            f"thrusts of {_span(u[:nr])} N; rotor {r.name!r}: {u[k]:.4g} N, bounds [{r.thrust_min:g}, "
            f"{r.thrust_max:g}] N); the robot weighs {weight:.4g} N and its rotors at their upper bounds lift at "
            f"most {lift:.4g} N")
    for j in np.flatnonzero(bad[nr:]):
        parts.append(f"joint {desc.joint_names[j]!r} needs {u[nr + j]:.4g} N m to hold its initial position, outside "
                     f"its torque bounds [{lo[nr + j]:g}, {hi[nr + j]:g}] N m")
    where = f" (thrust_bounds_n, joint_torque_bounds_nm and masses of {desc.source})" if desc.source else ""
    raise node.error(f"robot {desc.name!r} cannot hover at the initial state: {'; '.join(parts)}{where}")


def _span(v: np.ndarray) -> str:
    lo, hi = float(np.min(v)), float(np.max(v))
    return f"{lo:.4g}" if np.isclose(lo, hi, rtol=1e-6, atol=1e-9) else f"{lo:.4g} to {hi:.4g}"


def _rotation_xyzw(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def read_initial_guess(node: Node, robot: RobotInfo, n_nodes: int, mission_file: Path) -> InitialGuess:
    """``initial_guess``: a trajectory file (states and controls), or
    ``{controls: hover | zero | reference | [nu numbers] | FILE, states: initial | rollout | FILE}``."""
    if isinstance(node.value, str):
        xs, us, path = _guess_file(node, robot, n_nodes, mission_file)
        return InitialGuess(us, xs, (path,))
    keys = node.mapping(optional=("controls", "states"))
    controls, states, sources = "hover", "initial", []
    if "controls" in keys:
        c = keys["controls"]
        if isinstance(c.value, list):
            controls = np.array(c.vector(robot.nr + robot.nj))
            lo, hi = robot.description.control_bounds() if robot.description is not None else (None, None)
            if lo is not None:
                out = np.flatnonzero((controls < lo) | (controls > hi))
                if out.size:
                    i = int(out[0])
                    raise c.child(i).error(f"expected a control within its bounds [{lo[i]:g}, {hi[i]:g}], got "
                                           f"{controls[i]:g}")
        elif isinstance(c.value, str) and c.value.endswith(".npz"):
            _, controls, path = _guess_file(c, robot, n_nodes, mission_file)
            sources.append(path)
        else:
            named = ("hover", "zero", "reference")
            if isinstance(c.value, str) and c.value not in named:
                raise c.error(f"expected 'hover', 'zero', 'reference', a list of nu = {robot.nr + robot.nj} numbers or a "
                              f"trajectory .npz file, got {c.value!r}{did_you_mean(c.value, named)}")
            controls = c.string(named)
    if "states" in keys:
        st = keys["states"]
        if isinstance(st.value, str) and st.value.endswith(".npz"):
            states, _, path = _guess_file(st, robot, n_nodes, mission_file)
            sources.append(path)
        else:
            named = ("initial", "rollout")
            if isinstance(st.value, str) and st.value not in named:
                raise st.error(f"expected 'initial', 'rollout' or a trajectory .npz file, got {st.value!r}"
                               f"{did_you_mean(st.value, named)}")
            states = st.string(named)
    return InitialGuess(controls, states, tuple(dict.fromkeys(sources)))


def _guess_file(node: Node, robot: RobotInfo, n_nodes: int, mission_file: Path):
    """(xs, us, path) of a trajectory file (relative to the mission file) that fits this mission."""
    from ..trajectory import load_trajectory

    path = Path(node.string())
    if not path.is_absolute():
        path = mission_file.parent / path
    try:
        traj = load_trajectory(path)
    except ConfigError as err:  # TrajectoryFileError: names the file and its key
        raise node.error(f"not a usable trajectory file: {err}") from None
    except OSError as err:
        raise node.error(f"cannot read the trajectory file {path} ({err.strerror or err})") from None
    nx, nu = robot.nx, robot.nr + robot.nj
    if traj.us.shape != (n_nodes, nu) or traj.xs.shape != (n_nodes + 1, nx):
        raise node.error(f"expected a trajectory of this mission's shape, xs ({n_nodes + 1}, {nx}) and us ({n_nodes}, "
                         f"{nu}), got xs {traj.xs.shape} and us {traj.us.shape} in {path}")
    if not (np.all(np.isfinite(traj.xs)) and np.all(np.isfinite(traj.us))):
        raise node.error(f"expected finite states and controls, got NaN or inf in {path}")
    norms = np.linalg.norm(traj.xs[:, 3:7], axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-6):
        k = int(np.argmax(np.abs(norms - 1.0)))
        raise node.error(f"expected unit base quaternions in xs[:, 3:7], got norm {norms[k]:.6g} at node {k} in {path}")
    return np.asarray(traj.xs, float), np.asarray(traj.us, float), str(path)
