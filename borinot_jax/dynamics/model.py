"""The robot model as a frozen JAX pytree.

Topology and names are static (changing them recompiles); every physical number is a traced
leaf, so ``jax.grad`` reaches masses, inertias, joint placements (link lengths), rotor
geometry and coefficients, and ``vmap`` over models is a batch of robot variants.

Bodies are indexed ``b = 0..nb-1``: body 0 is the floating base (Pinocchio joint 1), body
``b >= 1`` is moved by limb joint ``b - 1`` (Pinocchio joint ``b + 1``); parents come before
children. Joint ``j``'s position is ``q[7 + j]`` and its velocity ``v[6 + j]``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._struct import static_field, struct
from .description import RobotDescription, joint_kind_and_axis, load_description


@struct
class RobotModel:
    """Rigid-body tree on a free-flyer, with rotors on the base.

    Attributes (n = leading dimension):
      body_mass: (nb,) [kg].
      body_com: (nb, 3) centre of mass in the body frame [m].
      body_inertia: (nb, 3, 3) rotational inertia about the COM, body axes [kg m^2].
      joint_rotation, joint_translation: (nb, 3, 3), (nb, 3) placement of body b's joint
        frame in its parent body frame at q = 0 (row 0, the base, is unused).
      joint_axis: (nb, 3) unit joint axis in the joint frame (row 0 unused).
      frame_rotation, frame_translation: (nf, 3, 3), (nf, 3) placement of each named frame in
        its body frame.
      rotor_position, rotor_axis: (nr, 3) rotor origin [m] and unit thrust axis, base frame.
      rotor_spin: (nr,) +1 (clockwise seen from above: +axis drag moment) or -1.
      rotor_moment_ratio: (nr,) c = cm/cf [m]: drag moment = spin * c * thrust.
      thrust_bounds: (nr, 2) [N]; torque_bounds: (nj, 2) [N m] (prismatic: [N]).
      gravity: (3,) gravity acceleration in the world frame [m/s^2].
      name, joint_names, joint_kinds ('R' revolute / 'P' prismatic), parents (nb,),
      frame_names, frame_bodies (nf,), rotor_names: static.
    """

    body_mass: jax.Array
    body_com: jax.Array
    body_inertia: jax.Array
    joint_rotation: jax.Array
    joint_translation: jax.Array
    joint_axis: jax.Array
    frame_rotation: jax.Array
    frame_translation: jax.Array
    rotor_position: jax.Array
    rotor_axis: jax.Array
    rotor_spin: jax.Array
    rotor_moment_ratio: jax.Array
    thrust_bounds: jax.Array
    torque_bounds: jax.Array
    gravity: jax.Array
    name: str = static_field()
    joint_names: tuple[str, ...] = static_field()
    joint_kinds: tuple[str, ...] = static_field()
    parents: tuple[int, ...] = static_field()
    frame_names: tuple[str, ...] = static_field()
    frame_bodies: tuple[int, ...] = static_field()
    rotor_names: tuple[str, ...] = static_field()

    # -- sizes ---------------------------------------------------------------------------
    @property
    def nb(self) -> int:
        return len(self.parents)

    @property
    def nj(self) -> int:
        return len(self.joint_names)

    @property
    def nq(self) -> int:
        return 7 + self.nj

    @property
    def nv(self) -> int:
        return 6 + self.nj

    @property
    def nx(self) -> int:
        return self.nq + self.nv

    @property
    def ndx(self) -> int:
        return 2 * self.nv

    @property
    def nr(self) -> int:
        return len(self.rotor_names)

    @property
    def nu(self) -> int:
        return self.nr + self.nj

    @property
    def dtype(self):
        return self.body_mass.dtype

    # -- lookups (Python, static) -------------------------------------------------------
    def frame_id(self, name: str) -> int:
        try:
            return self.frame_names.index(name)
        except ValueError:
            raise KeyError(f"unknown frame {name!r}; frames: {', '.join(self.frame_names)}") from None

    def joint_id(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise KeyError(f"unknown joint {name!r}; joints: {', '.join(self.joint_names)}") from None

    def children(self, b: int) -> tuple[int, ...]:
        return tuple(i for i, p in enumerate(self.parents) if p == b)

    # -- bounds and casting ---------------------------------------------------------------
    @property
    def u_lb(self) -> jax.Array:
        """(nu,) lower control bounds: rotor thrusts [N], then joint torques."""
        return jnp.concatenate([self.thrust_bounds[:, 0], self.torque_bounds[:, 0]])

    @property
    def u_ub(self) -> jax.Array:
        return jnp.concatenate([self.thrust_bounds[:, 1], self.torque_bounds[:, 1]])

    def astype(self, dtype) -> RobotModel:
        """The same model with every floating-point leaf cast to ``dtype``."""
        return jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), self)

    def total_mass(self) -> jax.Array:
        return jnp.sum(self.body_mass)


def build_model(description: RobotDescription, dtype=None) -> RobotModel:
    """Convert a :class:`RobotDescription` to a :class:`RobotModel` (the numpy -> JAX boundary)."""
    m = description.pin_model
    nb = m.njoints - 1
    mass = np.array([m.inertias[i].mass for i in range(1, m.njoints)])
    com = np.array([m.inertias[i].lever for i in range(1, m.njoints)])
    inertia = np.array([m.inertias[i].inertia for i in range(1, m.njoints)])
    jrot = np.array([np.eye(3)] + [m.jointPlacements[i].rotation for i in range(2, m.njoints)])
    jtra = np.array([np.zeros(3)] + [m.jointPlacements[i].translation for i in range(2, m.njoints)])
    kinds, axes = ["F"], [np.zeros(3)]
    for j in range(2, m.njoints):
        kind, axis = joint_kind_and_axis(m, j)
        kinds.append(kind)
        axes.append(axis)
    parents = tuple(int(m.parents[i]) - 1 for i in range(1, m.njoints))  # base -> -1
    frames = [f for f in m.frames if f.parentJoint >= 1]
    # Pinocchio may name a joint and a body alike; keep the first frame of each name.
    seen, kept = set(), []
    for f in frames:
        if f.name not in seen:
            seen.add(f.name)
            kept.append(f)
    rotors = description.rotors
    nr = len(rotors)
    arr = lambda a, shape: np.asarray(a, float).reshape(shape)  # noqa: E731
    model = RobotModel(
        body_mass=mass,
        body_com=com,
        body_inertia=inertia,
        joint_rotation=jrot,
        joint_translation=jtra,
        joint_axis=np.array(axes),
        frame_rotation=np.array([f.placement.rotation for f in kept]),
        frame_translation=np.array([f.placement.translation for f in kept]),
        rotor_position=arr([r.position for r in rotors], (nr, 3)),
        rotor_axis=arr([r.axis for r in rotors], (nr, 3)),
        rotor_spin=arr([r.spin for r in rotors], (nr,)),
        rotor_moment_ratio=arr([r.moment_ratio for r in rotors], (nr,)),
        thrust_bounds=arr([[r.thrust_min, r.thrust_max] for r in rotors], (nr, 2)),
        torque_bounds=arr(description.torque_bounds, (nb - 1, 2)),
        gravity=np.array(m.gravity.linear),
        name=description.name,
        joint_names=tuple(m.names[2:]),
        joint_kinds=tuple(kinds[1:]),
        parents=parents,
        frame_names=tuple(f.name for f in kept),
        frame_bodies=tuple(int(f.parentJoint) - 1 for f in kept),
        rotor_names=tuple(r.name for r in rotors),
    )
    if dtype is None:
        dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    return model.astype(dtype)


def load_robot(robot: str = "borinot", dtype=None) -> RobotModel:
    """Load a bundled robot by name (``"borinot"``, ``"borinot_platform"``) or a platform file."""
    return build_model(load_description(robot), dtype=dtype)


_STATIC_FIELDS = ("name", "joint_names", "joint_kinds", "parents", "frame_names", "frame_bodies", "rotor_names")


def save_model(model: RobotModel, path) -> None:
    """Write a model to an ``.npz`` file (arrays + topology); no Pinocchio needed to read it."""
    import dataclasses
    import json

    arrays = {f.name: np.asarray(getattr(model, f.name)) for f in dataclasses.fields(model) if f.name not in _STATIC_FIELDS}
    meta = {k: getattr(model, k) for k in _STATIC_FIELDS}
    np.savez(path, __meta__=np.array(json.dumps(meta)), **arrays)


def load_model_file(path, dtype=None) -> RobotModel:
    """Read a model written by :func:`save_model`."""
    import json

    with np.load(path) as data:
        meta = json.loads(str(data["__meta__"]))
        arrays = {k: data[k] for k in data.files if k != "__meta__"}
    meta = {k: (v if isinstance(v, str) else tuple(v)) for k, v in meta.items()}
    model = RobotModel(**arrays, **meta)
    if dtype is None:
        dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    return model.astype(dtype)
