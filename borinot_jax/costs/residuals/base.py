"""What every residual kind defines, and the registry that finds them.

A residual kind is one class in one module of this package, decorated with :func:`register`.
It owns everything about the kind:

- its name in mission files (``kind``), whether it takes a ``frame``, depends on the control
  (then it cannot be a terminal term), admits a barrier activation or prices a declared
  contact (``needs_contacts``: bound to the problem's contact model, see :mod:`.contact`);
- ``dim(model)`` and the reference layout ``ref_size(model)`` / ``neutral_ref(model)`` (the
  harmless reference of a switched-off slot);
- the value ``__call__(model, x, u, ref) -> (dim,)`` and the tangent-space Jacobians
  ``jacobians(model, x, u, ref) -> (r, Rx (dim, ndx), Ru (dim, nu))``;
- the mission-file reader ``read(term) -> TermData`` for its own keys (``yaml_keys``), with
  the usual ``file: key: expectation`` errors;
- its row of the reference table in ``docs/mission_schema.md`` (``doc_residual``,
  ``doc_keys``, ``doc_weights``), which a test keeps in sync.

Instances are frozen dataclasses: static, hashable structure (the frame index); the
reference is traced data. Modules here import JAX lazily (:mod:`borinot_jax._lazy`), so that
reading and validating a mission file does not need it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np

from ..._validate import Node, did_you_mean

REGISTRY: dict[str, type[Residual]] = {}


def register(cls: type[Residual]) -> type[Residual]:
    """Class decorator: make a residual kind known by its ``kind`` name."""
    if cls.kind in REGISTRY and REGISTRY[cls.kind] is not cls:
        raise ValueError(f"residual kind {cls.kind!r} registered twice")
    REGISTRY[cls.kind] = cls
    return cls


@dataclasses.dataclass(frozen=True)
class Residual:
    """Base of the residual kinds (see the module docstring). ``frame``: a frame index or -1."""

    frame: int = -1

    kind: ClassVar[str] = ""
    takes_frame: ClassVar[bool] = False
    uses_control: ClassVar[bool] = False
    allows_barrier: ClassVar[bool] = False
    needs_contacts: ClassVar[bool] = False  # bound to the problem's ContactModel (``contacts`` field)
    yaml_keys: ClassVar[tuple[str, ...]] = ()
    slot_order: ClassVar[int] = 100  # canonical order of slots in compiled missions
    doc_residual: ClassVar[str] = ""
    doc_keys: ClassVar[str] = ""
    doc_weights: ClassVar[str] = ""

    def __post_init__(self):
        if self.takes_frame != (self.frame >= 0):
            raise ValueError(f"residual {self.kind!r} {'needs a' if self.takes_frame else 'takes no'} frame")

    # -- sizes and reference layout ----------------------------------------------------------
    def dim(self, model) -> int:
        raise NotImplementedError

    def ref_size(self, model) -> int:
        raise NotImplementedError

    def neutral_ref(self, model) -> np.ndarray:
        """A harmless reference for a switched-off slot (identity quaternions where needed)."""
        return np.zeros(self.ref_size(model))

    # -- value and Jacobians -------------------------------------------------------------------
    def __call__(self, model, x, u, ref):
        raise NotImplementedError

    def jacobians(self, model, x, u, ref):
        """(r, Rx (dim, ndx), Ru (dim, nu)) in the tangent space at (x, u)."""
        raise NotImplementedError

    # -- mission files -----------------------------------------------------------------------
    @classmethod
    def read(cls, term: TermInput) -> TermData:
        raise NotImplementedError


# ---------------------------------------------------------------------------------------------
# Reading a term of a mission file (plain Python and numpy)
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RobotFacts:
    """What readers need to know of the robot: joint and frame names, rotor count."""

    joints: tuple[str, ...]
    frames: tuple[str, ...]
    nr: int

    @property
    def nj(self) -> int:
        return len(self.joints)


@dataclasses.dataclass(frozen=True)
class TermInput:
    """A term's kind-specific keys (already checked against ``yaml_keys``) and its context.

    Attributes:
      keys: the present keys among ``yaml_keys``. node: the whole term (for messages).
      barrier: ``activation: barrier`` was asked for (only for ``allows_barrier`` kinds).
      activation_weights: the ``activation_weights`` node, or None.
      robot: names and sizes. x0: (nx,) the mission's initial state.
    """

    keys: dict[str, Node]
    node: Node
    barrier: bool
    activation_weights: Node | None
    robot: RobotFacts
    x0: np.ndarray


@dataclasses.dataclass(frozen=True)
class TermData:
    """A term's numbers: reference (None: the hover controls, resolved at compile time),
    per-component activation weights (None: ones) and barrier bounds on the residual."""

    ref: np.ndarray | None
    act_weights: np.ndarray | None = None
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None


def per_joint(node: Node, robot: RobotFacts, default: float) -> np.ndarray:
    """A number (all joints), a list (nj) or a mapping joint name -> number."""
    out = np.full(robot.nj, default, float)
    if isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        out[:] = node.number()
    elif isinstance(node.value, list):
        out[:] = node.vector(robot.nj)
    else:
        for name, child in node.items():
            if name not in robot.joints:
                raise child.error(f"unknown joint {name!r}{did_you_mean(name, robot.joints)}; joints: {', '.join(robot.joints)}")
            out[robot.joints.index(name)] = child.number()
    return out


def group(node: Node, size: int) -> np.ndarray:
    """A number (broadcast, >= 0) or a list of ``size`` numbers."""
    if isinstance(node.value, list):
        return np.array(node.vector(size))
    return np.full(size, node.number(min=0.0))


def named_groups(node: Node, sizes: dict[str, int]) -> np.ndarray:
    """Activation weights given per named group (a missing group: ones), concatenated."""
    groups = node.mapping(optional=tuple(sizes))
    return np.concatenate([group(groups[g], n) if g in groups else np.ones(n) for g, n in sizes.items()])


def rpy_to_quat(rpy_rad) -> np.ndarray:
    """Quaternion (x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll) (ROS/Pinocchio rpy)."""
    r, p, y = (0.5 * a for a in rpy_rad)
    cr, sr, cp, sp_, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([sr * cp * cy - cr * sp_ * sy, cr * sp_ * cy + sr * cp * sy, cr * cp * sy - sr * sp_ * cy, cr * cp * cy + sr * sp_ * sy])


def orientation(keys: dict[str, Node], rpy_key: str, quat_key: str, where: Node) -> np.ndarray:
    """A unit quaternion xyzw from ``rpy_key`` (degrees) or ``quat_key``; identity if neither."""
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


def vector3(keys: dict[str, Node], key: str) -> np.ndarray:
    """An optional 3-vector key (default zeros)."""
    return np.array(keys[key].vector(3)) if key in keys else np.zeros(3)


STATE_KEYS = ("base_position_m", "base_orientation_rpy_deg", "base_orientation_quat_xyzw", "joints_rad",
              "base_linear_velocity_mps", "base_angular_velocity_radps", "joint_velocities_radps")


def read_state(node: Node, robot: RobotFacts) -> np.ndarray:
    """A state from named fields (missing fields: zero / identity); layout of ``dynamics.state``."""
    keys = node.mapping(optional=STATE_KEYS)
    quat = orientation(keys, "base_orientation_rpy_deg", "base_orientation_quat_xyzw", node)
    q = per_joint(keys["joints_rad"], robot, 0.0) if "joints_rad" in keys else np.zeros(robot.nj)
    dq = per_joint(keys["joint_velocities_radps"], robot, 0.0) if "joint_velocities_radps" in keys else np.zeros(robot.nj)
    return np.concatenate([vector3(keys, "base_position_m"), quat, q, vector3(keys, "base_linear_velocity_mps"),
                           vector3(keys, "base_angular_velocity_radps"), dq])

