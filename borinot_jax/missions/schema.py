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

Every problem is reported as :class:`~borinot_jax._validate.ConfigError` naming the file, the
key path and what was expected.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from .._choices import Activation, Integrator, StageKind
from .._validate import ConfigError, Node, load_yaml
from ..costs.residuals import KINDS, REGISTRY, RobotFacts, TermInput, read_state
from ..dynamics.description import RobotDescription, load_description


_COMMON_TERM_KEYS = ("kind", "weight", "activation", "activation_weights")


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


def read_term(name: str, node: Node, robot: RobotInfo, x0: np.ndarray) -> TermSpec:
    """Validate one cost term (after merging a stage override onto its default).

    The keys every term has (kind, weight, activation, activation_weights, and frame for the
    frame kinds) are read here; the kind's own keys by its class (``costs.residuals``).
    """
    if not isinstance(node.value, dict):
        raise node.error(f"expected a cost term mapping (kind, weight, ...), got {node.value!r}")
    if "kind" not in node.value:
        raise node.error("missing required key 'kind'")
    kind = node.child("kind").string(KINDS)
    cls = REGISTRY[kind]
    keys = node.mapping(
        required=("kind", "weight"), optional=_COMMON_TERM_KEYS + (("frame",) if cls.takes_frame else ()) + cls.yaml_keys
    )
    weight = keys["weight"].number(min=0.0)
    activation = keys["activation"].choice(Activation) if "activation" in keys else Activation.QUADRATIC
    if activation is Activation.BARRIER and not cls.allows_barrier:
        barrier_kinds = ", ".join(k for k in KINDS if REGISTRY[k].allows_barrier)
        raise keys["activation"].error(f"a barrier activation is available for {barrier_kinds}, not {kind}")
    frame = None
    if cls.takes_frame:
        if "frame" not in keys:
            raise node.error(f"a {kind} term needs a 'frame'")
        frame = keys["frame"].string()
        if frame not in robot.frames:
            raise keys["frame"].error(f"unknown frame {frame!r}; frames: {', '.join(robot.frames)}")
    aw = keys.get("activation_weights")
    own = {k: v for k, v in keys.items() if k in cls.yaml_keys}
    data = cls.read(TermInput(own, node, activation is Activation.BARRIER, aw, robot, x0))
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

_TOP_KEYS = ("name", "description", "robot", "dt_s", "integrator", "initial_state", "defaults", "stages", "terminal", "solver")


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

    defaults = dict(keys["defaults"].items()) if "defaults" in keys else {}
    stage_nodes = keys["stages"].sequence(min_len=1)
    names: set[str] = set()
    raw = []
    for node in stage_nodes:
        sk = node.mapping(required=("name", "duration_s"), optional=("kind", "costs"))
        sname = sk["name"].string()
        if sname in names:
            raise sk["name"].error(f"duplicate stage name {sname!r}")
        names.add(sname)
        duration = sk["duration_s"].number(min=0.0)
        steps = duration / dt
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise sk["duration_s"].error(f"expected a multiple of dt_s = {dt:g} s, got {duration:g}")
        skind = sk["kind"].choice(StageKind) if "kind" in sk else StageKind.NAVIGATION
        raw.append((sname, duration, int(round(steps)), skind, _merge_terms(defaults, sk.get("costs")), node))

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
    for (sname, duration, _, skind, term_nodes, node), n in zip(raw, counts):
        terms = tuple(read_term(t, tn, robot, x0) for t, tn in term_nodes.items())
        stages.append(StageSpec(sname, duration, skind, terms, n))

    last_terms = raw[-1][4]
    if "terminal" in keys:
        tk = keys["terminal"].mapping(optional=("costs",))
        last_terms = _merge_terms(last_terms, tk.get("costs"))
    terminal = tuple(t for t in (read_term(n, tn, robot, x0) for n, tn in last_terms.items()) if not REGISTRY[t.kind].uses_control)

    max_iter, th_stop = 200, None
    if "solver" in keys:
        sv = keys["solver"].mapping(optional=("max_iter", "th_stop"))
        max_iter = sv["max_iter"].integer(min=1) if "max_iter" in sv else max_iter
        th_stop = sv["th_stop"].number(positive=True) if "th_stop" in sv else None
    name = keys["name"].string() if "name" in keys else file.stem
    description = keys["description"].string() if "description" in keys else ""
    return MissionSpec(name, description, str(file), robot, dt, integrator, x0, tuple(stages), terminal, max_iter, th_stop,
                       tuple(defaults))
