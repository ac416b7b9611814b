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
import math
from pathlib import Path
from typing import Any

import numpy as np

from .._validate import ConfigError, Node, load_yaml
from ..costs.residuals import FRAME_KINDS, KINDS
from ..dynamics.description import RobotDescription, load_description

INTEGRATORS = ("euler", "rk4")
STAGE_KINDS = ("navigation", "task")
ACTIVATIONS = ("quadratic", "barrier")

_STATE_KEYS = ("base_position_m", "base_orientation_rpy_deg", "base_orientation_quat_xyzw", "joints_rad",
               "base_linear_velocity_mps", "base_angular_velocity_radps", "joint_velocities_radps")
_COMMON_TERM_KEYS = ("kind", "weight", "activation", "activation_weights")
_TERM_KEYS = {
    "state": ("ref",),
    "control": ("ref",),
    "joint_position": ("ref_rad", "lower_rad", "upper_rad"),
    "joint_velocity": ("ref_radps", "lower_radps", "upper_radps"),
    "frame_placement": ("frame", "position_m", "orientation_rpy_deg", "orientation_quat_xyzw"),
    "frame_translation": ("frame", "position_m"),
    "frame_rotation": ("frame", "orientation_rpy_deg", "orientation_quat_xyzw"),
    "frame_velocity": ("frame", "linear_mps", "angular_radps"),
    "com_position": ("position_m",),
}
_BARRIER_KINDS = ("joint_position", "joint_velocity")
_STATE_WEIGHT_GROUPS = ("base_position", "base_orientation", "joints", "base_linear_velocity",
                        "base_angular_velocity", "joint_velocities")


@dataclasses.dataclass(frozen=True)
class RobotInfo:
    """What validation needs to know of the robot (names and sizes; no JAX)."""

    description: RobotDescription
    joints: tuple[str, ...]
    frames: tuple[str, ...]
    nr: int

    @property
    def nj(self) -> int:
        return len(self.joints)

    @property
    def nx(self) -> int:
        return 13 + 2 * self.nj

    @classmethod
    def of(cls, desc: RobotDescription) -> RobotInfo:
        m = desc.pin_model
        frames = tuple(dict.fromkeys(f.name for f in m.frames if f.parentJoint >= 1))
        return cls(desc, tuple(m.names[2:]), frames, len(desc.rotors))


@dataclasses.dataclass(frozen=True)
class TermSpec:
    """One cost term at one node, in SI units and the library's internal layouts.

    ``ref`` is the residual reference (e.g. position + quaternion xyzw for placements);
    ``ref`` is None for a control term referenced to the hover controls (resolved when the
    mission is compiled). ``lb``/``ub`` are set for barrier activations.
    """

    name: str
    kind: str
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
    kind: str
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
    integrator: str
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

    def stage_of_nodes(self) -> list[int]:
        return [i for i, s in enumerate(self.stages) for _ in range(s.nodes)]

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
# Small readers
# ---------------------------------------------------------------------------------------


def rpy_to_quat(rpy_rad) -> np.ndarray:
    """Quaternion (x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll) (ROS/Pinocchio rpy)."""
    r, p, y = (0.5 * a for a in rpy_rad)
    cr, sr, cp, sp_, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([sr * cp * cy - cr * sp_ * sy, cr * sp_ * cy + sr * cp * sy, cr * cp * sy - sr * sp_ * cy, cr * cp * cy + sr * sp_ * sy])


def _orientation(keys: dict[str, Node], rpy_key: str, quat_key: str, where: Node) -> np.ndarray:
    if rpy_key in keys and quat_key in keys:
        raise where.error(f"give either '{rpy_key}' or '{quat_key}', not both")
    if quat_key in keys:
        q = np.array(keys[quat_key].vector(4))
        n = np.linalg.norm(q)
        if abs(n - 1.0) > 1e-6:
            raise keys[quat_key].error(f"expected a unit quaternion (x, y, z, w), got norm {n:.6g}")
        return q / n
    if rpy_key in keys:
        return rpy_to_quat(np.radians(keys[rpy_key].vector(3)))
    return np.array([0.0, 0.0, 0.0, 1.0])


def _per_joint(node: Node, robot: RobotInfo, default: float) -> np.ndarray:
    """A number (all joints), a list (nj) or a mapping joint name -> number."""
    out = np.full(robot.nj, default, float)
    if isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        out[:] = node.number()
    elif isinstance(node.value, list):
        out[:] = node.vector(robot.nj)
    else:
        for name, child in node.items():
            if name not in robot.joints:
                raise child.error(f"unknown joint {name!r}; joints: {', '.join(robot.joints)}")
            out[robot.joints.index(name)] = child.number()
    return out


def _group(node: Node, size: int) -> np.ndarray:
    """A number (broadcast) or a list of ``size`` numbers."""
    if isinstance(node.value, list):
        return np.array(node.vector(size))
    return np.full(size, node.number(min=0.0))


def read_state(node: Node, robot: RobotInfo) -> np.ndarray:
    """A state from named fields (missing fields: zero / identity)."""
    keys = node.mapping(optional=_STATE_KEYS)
    p = np.array(keys["base_position_m"].vector(3)) if "base_position_m" in keys else np.zeros(3)
    quat = _orientation(keys, "base_orientation_rpy_deg", "base_orientation_quat_xyzw", node)
    q = _per_joint(keys["joints_rad"], robot, 0.0) if "joints_rad" in keys else np.zeros(robot.nj)
    v = np.array(keys["base_linear_velocity_mps"].vector(3)) if "base_linear_velocity_mps" in keys else np.zeros(3)
    w = np.array(keys["base_angular_velocity_radps"].vector(3)) if "base_angular_velocity_radps" in keys else np.zeros(3)
    dq = _per_joint(keys["joint_velocities_radps"], robot, 0.0) if "joint_velocities_radps" in keys else np.zeros(robot.nj)
    return np.concatenate([p, quat, q, v, w, dq])


# ---------------------------------------------------------------------------------------
# Cost terms
# ---------------------------------------------------------------------------------------


def read_term(name: str, node: Node, robot: RobotInfo, x0: np.ndarray) -> TermSpec:
    """Validate one cost term (after merging a stage override onto its default)."""
    if not isinstance(node.value, dict):
        raise node.error(f"expected a cost term mapping (kind, weight, ...), got {node.value!r}")
    if "kind" not in node.value:
        raise node.error("missing required key 'kind'")
    kind = node.child("kind").string(KINDS)
    keys = node.mapping(required=("kind", "weight"), optional=_COMMON_TERM_KEYS + _TERM_KEYS[kind])
    weight = keys["weight"].number(min=0.0)
    activation = keys["activation"].string(ACTIVATIONS) if "activation" in keys else "quadratic"
    if activation == "barrier" and kind not in _BARRIER_KINDS:
        raise keys["activation"].error(f"a barrier activation is available for {', '.join(_BARRIER_KINDS)}, not {kind}")
    frame = None
    if kind in FRAME_KINDS:
        if "frame" not in keys:
            raise node.error(f"a {kind} term needs a 'frame'")
        frame = keys["frame"].string()
        if frame not in robot.frames:
            raise keys["frame"].error(f"unknown frame {frame!r}; frames: {', '.join(robot.frames)}")
    aw = keys.get("activation_weights")
    lb = ub = act = None
    nj, nr = robot.nj, robot.nr
    if kind == "state":
        ref_node = keys.get("ref")
        if ref_node is None or ref_node.value == "initial":
            ref = x0.copy()
        elif isinstance(ref_node.value, str):
            raise ref_node.error(f"expected 'initial' or a state mapping ({', '.join(_STATE_KEYS)}), got {ref_node.value!r}")
        else:
            ref = read_state(ref_node, robot)
        if aw is not None:
            groups = aw.mapping(optional=_STATE_WEIGHT_GROUPS)
            sizes = dict(zip(_STATE_WEIGHT_GROUPS, (3, 3, nj, 3, 3, nj)))
            parts = []
            for g in _STATE_WEIGHT_GROUPS:
                if g not in groups:
                    parts.append(np.ones(sizes[g]))
                elif g in ("joints", "joint_velocities") and isinstance(groups[g].value, dict):
                    parts.append(_per_joint(groups[g], robot, 1.0))
                else:
                    parts.append(_group(groups[g], sizes[g]))
            act = np.concatenate(parts)
    elif kind == "control":
        ref_node = keys.get("ref")
        if ref_node is None or ref_node.value == "hover":
            ref = None
        elif ref_node.value == "zero":
            ref = np.zeros(nr + nj)
        elif isinstance(ref_node.value, str):
            raise ref_node.error(f"expected 'hover', 'zero' or a mapping (thrusts_n, torques_nm), got {ref_node.value!r}")
        else:
            rk = ref_node.mapping(optional=("thrusts_n", "torques_nm"))
            thrusts = _group(rk["thrusts_n"], nr) if "thrusts_n" in rk else np.zeros(nr)
            torques = _per_joint(rk["torques_nm"], robot, 0.0) if "torques_nm" in rk else np.zeros(nj)
            ref = np.concatenate([thrusts, torques])
        if aw is not None:
            groups = aw.mapping(optional=("thrusts", "torques"))
            thr = _group(groups["thrusts"], nr) if "thrusts" in groups else np.ones(nr)
            tor = (_per_joint(groups["torques"], robot, 1.0) if isinstance(groups["torques"].value, dict) else _group(groups["torques"], nj)) \
                if "torques" in groups else np.ones(nj)
            act = np.concatenate([thr, tor])
    elif kind in ("joint_position", "joint_velocity"):
        unit = "rad" if kind == "joint_position" else "radps"
        ref = _per_joint(keys[f"ref_{unit}"], robot, 0.0) if f"ref_{unit}" in keys else np.zeros(nj)
        has_bounds = f"lower_{unit}" in keys or f"upper_{unit}" in keys
        if activation == "barrier":
            if not has_bounds:
                raise node.error(f"a barrier needs 'lower_{unit}' and/or 'upper_{unit}'")
            lb = _per_joint(keys[f"lower_{unit}"], robot, -np.inf) if f"lower_{unit}" in keys else np.full(nj, -np.inf)
            ub = _per_joint(keys[f"upper_{unit}"], robot, np.inf) if f"upper_{unit}" in keys else np.full(nj, np.inf)
            bad = np.nonzero(lb > ub)[0]
            if bad.size:
                raise node.error(f"lower bound above upper bound for joint {robot.joints[bad[0]]!r}")
            # bounds are on the residual q - ref
            lb, ub = lb - ref, ub - ref
        elif has_bounds:
            raise node.error(f"'lower_{unit}'/'upper_{unit}' need 'activation: barrier'")
        if aw is not None:
            act = _per_joint(aw, robot, 1.0) if isinstance(aw.value, dict) else _group(aw, nj)
    elif kind in ("frame_placement", "frame_translation", "com_position"):
        p = np.array(keys["position_m"].vector(3)) if "position_m" in keys else np.zeros(3)
        if kind == "frame_placement":
            ref = np.concatenate([p, _orientation(keys, "orientation_rpy_deg", "orientation_quat_xyzw", node)])
            if aw is not None:
                groups = aw.mapping(optional=("position", "orientation"))
                act = np.concatenate([_group(groups[g], 3) if g in groups else np.ones(3) for g in ("position", "orientation")])
        else:
            ref = p
            if aw is not None:
                act = _group(aw, 3)
    elif kind == "frame_rotation":
        ref = _orientation(keys, "orientation_rpy_deg", "orientation_quat_xyzw", node)
        if aw is not None:
            act = _group(aw, 3)
    else:  # frame_velocity
        lin = np.array(keys["linear_mps"].vector(3)) if "linear_mps" in keys else np.zeros(3)
        ang = np.array(keys["angular_radps"].vector(3)) if "angular_radps" in keys else np.zeros(3)
        ref = np.concatenate([lin, ang])
        if aw is not None:
            groups = aw.mapping(optional=("linear", "angular"))
            act = np.concatenate([_group(groups[g], 3) if g in groups else np.ones(3) for g in ("linear", "angular")])
    if act is not None and np.any(act < 0):
        raise aw.error("expected non-negative activation weights")
    return TermSpec(name, kind, frame, weight, ref, act, lb, ub)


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
    integrator = keys["integrator"].string(INTEGRATORS) if "integrator" in keys else "euler"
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
        skind = sk["kind"].string(STAGE_KINDS) if "kind" in sk else "navigation"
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
    terminal = tuple(t for t in (read_term(n, tn, robot, x0) for n, tn in last_terms.items()) if t.kind != "control")

    max_iter, th_stop = 200, None
    if "solver" in keys:
        sv = keys["solver"].mapping(optional=("max_iter", "th_stop"))
        max_iter = sv["max_iter"].integer(min=1) if "max_iter" in sv else max_iter
        th_stop = sv["th_stop"].number(positive=True) if "th_stop" in sv else None
    name = keys["name"].string() if "name" in keys else file.stem
    description = keys["description"].string() if "description" in keys else ""
    return MissionSpec(name, description, str(file), robot, dt, integrator, x0, tuple(stages), terminal, max_iter, th_stop,
                       tuple(defaults))
