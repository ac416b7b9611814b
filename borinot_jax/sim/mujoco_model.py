"""A MuJoCo model (MJCF) generated from a :class:`RobotDescription`, and state conversion.

The MJCF is written from the same Pinocchio model and rotor list as the JAX model: one body
per Pinocchio joint (free base, hinge/slide limb joints with the URDF placements and
inertias, rotor bodies already merged into the base), torque motors on the limb joints, and
one thrust actuator per rotor: a ``<motor>`` on a site whose z axis is the thrust axis, with
``gear = (0, 0, 1, 0, 0, spin * c)`` so that a control f applies the force f along the axis
and the drag moment spin * c * f about it. Contacts are disabled (free flight) unless
:class:`Surface` s are given (a mission's contacts, :func:`scene_of`): then each is a
plane geom with the friction of the mission's cone, touched by a small sphere on the robot's
contact frame (the only colliding pair). A :class:`Rail` is a carriage welded to the base.

State conventions differ from ours (Pinocchio's):

===============  ===========================  =====================================
                 borinot_jax                  MuJoCo
===============  ===========================  =====================================
quaternion       (x, y, z, w)                 (w, x, y, z)
base linear v    base frame                   world frame
base angular w   base frame                   base frame
===============  ===========================  =====================================

:func:`to_mujoco` / :func:`from_mujoco` convert, with numpy by default or with any array
namespace ``xp`` that has numpy's ``stack`` / ``concatenate`` / ``linalg.norm`` (``xp=jax.numpy``
inside jitted MJX loops, :mod:`~borinot_jax.sim.batched`): one implementation for both.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..dynamics.description import RobotDescription, joint_kind_and_axis


def _fmt(v) -> str:
    return " ".join(f"{float(a):.17g}" for a in np.ravel(v))


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    q = pin.Quaternion(R)
    return np.array([q.w, q.x, q.y, q.z])


def _frame_for_axis(z: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector z."""
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


@dataclasses.dataclass(frozen=True)
class Surface:
    """A rigid flat surface (wall, ground) that a robot frame touches, in the MuJoCo scene.

    Attributes:
      name: its label (the mission's contact name). frame: the robot frame that touches it.
      point: (3,) world point [m] where the frame's origin rests on it. normal: (3,) unit world
        normal, pointing to the robot's side (the direction the surface pushes).
      friction: Coulomb coefficient of the pair. radius: of the sphere on the frame [m] (the
        plane lies ``radius`` behind ``point``, so the frame's origin touches at ``point``).
    """

    name: str
    frame: str
    point: np.ndarray
    normal: np.ndarray
    friction: float
    radius: float = 0.01


@dataclasses.dataclass(frozen=True)
class Rail:
    """A frictionless prismatic rail that the robot's base slides on (the E4 carriage): in
    MuJoCo a massless carriage on a slide joint along ``axis``, welded to the base (a
    MuJoCo equality constraint), so the base keeps its orientation and moves along the axis
    only. The carriage's slide joint comes after the robot's joints in qpos.

    Attributes:
      name: its label (the mission's contact name). axis: (3,) unit world direction.
      point: (3,) the base position at x0 [m]. orientation: (4,) xyzw, the base's (held).
    """

    name: str
    axis: np.ndarray
    point: np.ndarray
    orientation: np.ndarray


#: MuJoCo contact softness of the surfaces and the rails' welds (solref: time constant [s],
#: damping ratio): stiff for a 1 ms step (MuJoCo's advice: time constant >= 2 steps).
SURFACE_SOLREF = (0.004, 1.0)


#: The rails' weld impedance (MuJoCo solimp): near-hard (the default 0.9-0.95 let the base
#: wander 2 cm off a rail under the jump's 20 N reaction forces).
RAIL_SOLIMP = (0.999, 0.9999, 0.001)


def scene_of(spec) -> tuple[Surface | Rail, ...]:
    """The MuJoCo surroundings of a mission's contacts (a :class:`~borinot_jax.missions.schema.MissionSpec`).

    A point contact (world axes) is a :class:`Surface`: it needs a ``friction_cone`` term (the surface's
    normal and friction come from it: its effective coefficient, the one the plan respects);
    its point is the contact's ``position_m`` (default: the frame's position at x0). A
    placement contact on the base frame with one free translation axis is a :class:`Rail`
    along that world axis. Raises ``ValueError`` for any other contact (no MuJoCo model of it
    here). Pinocchio, no JAX: this runs while a command validates its input.
    """
    import pinocchio as pin

    pm = spec.robot.description.pin_model
    pd = pm.createData()
    pin.framesForwardKinematics(pm, pd, np.asarray(spec.x0[: pm.nq], float))
    out = []
    for c in spec.contacts:
        fid = pm.getFrameId(c.frame)
        M = pd.oMf[fid]
        if c.type != "point":
            f = pm.frames[fid]
            on_base = f.parentJoint == 1 and np.allclose(f.placement.homogeneous, np.eye(4))
            if not on_base or len(c.free_axes) != 1:
                raise ValueError(f"contact {c.name!r}: a {c.type} contact has no MuJoCo model here (a placement is "
                                 "modelled only as a rail: the base frame with one free axis)")
            axis = np.eye(3)[c.free_axes[0]]
            out.append(Rail(c.name, axis, np.array(M.translation), np.asarray(spec.x0[3:7], float)))
            continue
        if c.axes != "world":
            raise ValueError(f"contact {c.name!r}: a surface's point contact needs axes: world (its forces are compared "
                             "with the plant's world forces)")
        cones = [t for st in spec.stages for t in st.terms if t.kind == "friction_cone" and t.frame == c.frame]
        if not cones:
            raise ValueError(f"contact {c.name!r}: no friction_cone term gives its surface's normal and friction")
        ref = np.asarray(cones[0].ref, float)
        mu, normal = float(ref[0]), ref[1:].reshape(3, 3)[:, 2]
        point = np.array(M.translation) if c.position is None else np.asarray(c.position, float)
        out.append(Surface(c.name, c.frame, point, normal / np.linalg.norm(normal), mu))
    return tuple(out)


def mjcf(desc: RobotDescription, timestep: float = 1e-3, mass_scale: float = 1.0, integrator: str = "Euler",
         scene: tuple[Surface | Rail, ...] = (), visual: bool = False) -> str:
    """MJCF text of the robot.

    Args:
      timestep: simulation step [s].
      mass_scale: multiply every body's mass and inertia (a model mismatch for robustness
        tests; the COMs are unchanged).
      integrator: MuJoCo integrator (``"Euler"`` is semi-implicit; ``"RK4"``).
      scene: contact surfaces (geoms ``surface_<name>`` and the frame spheres
        ``touch_<name>``; none: contacts disabled) and rails (bodies and slide joints
        ``rail_<name>``, after the robot's; :func:`scene_of`).
      visual: also the URDF's visual meshes (Pinocchio's loaders: the same vertices the 3D
        replay draws), a disc per rotor, a floor, a light and a large offscreen buffer, for
        MuJoCo's renderer (``sim.video``). The meshes are ``contype=0 conaffinity=0`` and
        every body keeps its explicit inertial: the dynamics are unchanged.
    """
    m = desc.pin_model
    surfaces = [sf for sf in scene if isinstance(sf, Surface)]
    rails = [r for r in scene if isinstance(r, Rail)]
    touch = {j: [] for j in range(m.njoints)}  # the frame spheres, by the joint body that carries them
    for sf in surfaces:
        f = m.frames[m.getFrameId(sf.frame)]
        touch[f.parentJoint].append(f'<geom name="touch_{sf.name}" type="sphere" size="{sf.radius:.17g}" '
                                    f'pos="{_fmt(f.placement.translation)}" contype="1" conaffinity="0" '
                                    f'friction="{sf.friction:.17g} 0.005 0.0001" solref="{_fmt(SURFACE_SOLREF)}" '
                                    'condim="3" rgba="0.9 0.3 0.2 1"/>')
    children = {i: [] for i in range(m.njoints)}
    for j in range(2, m.njoints):
        children[m.parents[j]].append(j)
    assets, looks = (), {j: [] for j in range(m.njoints)}
    if visual:
        assets, looks = _visual_meshes(desc)

    def inertial(j: int) -> str:
        I = m.inertias[j]
        full = mass_scale * np.asarray(I.inertia)
        vals = [full[0, 0], full[1, 1], full[2, 2], full[0, 1], full[0, 2], full[1, 2]]
        return f'<inertial pos="{_fmt(I.lever)}" mass="{mass_scale * I.mass:.17g}" fullinertia="{_fmt(vals)}"/>'

    def body(j: int, indent: str) -> str:
        M = m.jointPlacements[j]
        kind, axis = joint_kind_and_axis(m, j)
        jtype = "hinge" if kind == "R" else "slide"
        lines = [f'{indent}<body name="{m.names[j]}_body" pos="{_fmt(M.translation)}" quat="{_fmt(_quat_wxyz(M.rotation))}">',
                 f'{indent}  {inertial(j)}',
                 f'{indent}  <joint name="{m.names[j]}" type="{jtype}" axis="{_fmt(axis)}" limited="false" damping="0"/>',
                 *[f"{indent}  {g}" for g in touch[j] + looks[j]]]
        for c in children[j]:
            lines.append(body(c, indent + "  "))
        lines.append(f"{indent}</body>")
        return "\n".join(lines)

    sites = []
    for r in desc.rotors:
        R = _frame_for_axis(np.asarray(r.axis))
        sites.append(f'      <site name="{r.name}" pos="{_fmt(r.position)}" quat="{_fmt(_quat_wxyz(R))}" size="0.02"/>')
    base = "\n".join([
        '    <body name="base" pos="0 0 0">',
        "      <freejoint name=\"root\"/>",
        f"      {inertial(1)}",
        *(() if visual else ('      <geom type="box" size="0.2 0.2 0.03" contype="0" conaffinity="0" rgba="0.56 0.63 0.75 1"/>',)),
        *[f"      {g}" for g in touch[1] + looks[1]],
        *sites,
        *[body(c, "      ") for c in children[1]],
        "    </body>",
    ])
    motors = [f'    <motor name="thrust_{r.name}" site="{r.name}" gear="0 0 1 0 0 {r.spin * r.moment_ratio:.17g}" '
              f'ctrllimited="true" ctrlrange="{r.thrust_min:.17g} {r.thrust_max:.17g}"/>' for r in desc.rotors]
    for k, j in enumerate(range(2, m.njoints)):
        lo, hi = desc.torque_bounds[k]
        limited = np.isfinite(lo) and np.isfinite(hi)
        rng = f'ctrllimited="true" ctrlrange="{lo:.17g} {hi:.17g}"' if limited else 'ctrllimited="false"'
        motors.append(f'    <motor name="torque_{m.names[j]}" joint="{m.names[j]}" gear="1" {rng}/>')
    g = m.gravity.linear
    planes = [f'    <geom name="surface_{sf.name}" type="plane" size="2 2 0.01" '
              f'pos="{_fmt(np.asarray(sf.point) - sf.radius * np.asarray(sf.normal))}" '
              f'quat="{_fmt(_quat_wxyz(_frame_for_axis(np.asarray(sf.normal, float))))}" contype="0" conaffinity="1" '
              f'friction="{sf.friction:.17g} 0.005 0.0001" solref="{_fmt(SURFACE_SOLREF)}" condim="3" '
              'rgba="0.7 0.7 0.7 0.5"/>' for sf in surfaces]
    carriages = [f'    <body name="rail_{r.name}" pos="{_fmt(r.point)}" quat="{_fmt(np.roll(r.orientation, 1))}">\n'
                 f'      <joint name="rail_{r.name}" type="slide" axis="{_fmt(_rotate_xyzw(r.orientation, r.axis, inverse=True))}" '
                 'limited="false" damping="0"/>\n'
                 '      <inertial pos="0 0 0" mass="1e-4" diaginertia="1e-8 1e-8 1e-8"/>\n    </body>' for r in rails]
    welds = [f'    <weld body1="base" body2="rail_{r.name}" relpose="0 0 0 1 0 0 0" solref="{_fmt(SURFACE_SOLREF)}" '
             f'solimp="{_fmt(RAIL_SOLIMP)}"/>' for r in rails]
    render = () if not visual else (
        "  <visual>", '    <global offwidth="1920" offheight="1080"/>', '    <quality shadowsize="4096"/>',
        '    <headlight ambient="0.45 0.45 0.45" diffuse="0.55 0.55 0.55" specular="0.1 0.1 0.1"/>', "  </visual>",
        "  <asset>", '    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.53 0.81 0.98" rgb2="0.1 0.1 0.44" '
        'width="256" height="256"/>',
        '    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86" rgb2="0.72 0.75 0.78" '
        'width="512" height="512"/>', '    <material name="grid" texture="grid" texrepeat="40 40"/>', *assets, "  </asset>")
    floor = () if not visual else (
        '    <light directional="true" pos="0 0 10" dir="0.2 0.3 -1" diffuse="0.8 0.8 0.8"/>',
        '    <geom name="floor" type="plane" size="20 20 0.1" material="grid" contype="0" conaffinity="0"/>')
    return "\n".join([
        f'<mujoco model="{desc.name}">',
        *render,
        f'  <option timestep="{timestep:.17g}" gravity="{_fmt(g)}" integrator="{integrator}" cone="elliptic">',
        *(() if surfaces else ('    <flag contact="disable"/>',)),
        "  </option>",
        "  <worldbody>",
        *floor,
        *planes,
        base,
        *carriages,
        "  </worldbody>",
        *(("  <equality>", *welds, "  </equality>") if welds else ()),
        "  <actuator>",
        *motors,
        "  </actuator>",
        "</mujoco>",
    ])


def _visual_meshes(desc: RobotDescription):
    """(asset lines, joint -> geom lines) of the URDF's visual meshes and a disc per rotor."""
    import pinocchio as pin

    m = desc.pin_model
    geom = pin.buildGeomFromUrdf(m, desc.urdf, pin.GeometryType.VISUAL, package_dirs=list(desc.package_dirs))
    assets, looks = [], {j: [] for j in range(m.njoints)}
    for k, obj in enumerate(geom.geometryObjects):
        bvh = obj.geometry
        if not hasattr(bvh, "vertices"):  # a primitive shape: not drawn here
            continue
        v = np.asarray(bvh.vertices(), float) * np.asarray(obj.meshScale, float)
        f = np.array([[bvh.tri_indices(i)[c] for c in range(3)] for i in range(bvh.num_tris)], int)
        assets.append(f'    <mesh name="visual_{k}" vertex="{" ".join(f"{x:.6g}" for x in v.ravel())}" '
                      f'face="{" ".join(str(i) for i in f.ravel())}"/>')
        rgba = np.clip(np.asarray(obj.meshColor, float), 0, 1)
        M = obj.placement
        looks[obj.parentJoint].append(f'<geom type="mesh" mesh="visual_{k}" pos="{_fmt(M.translation)}" '
                                      f'quat="{_fmt(_quat_wxyz(M.rotation))}" contype="0" conaffinity="0" group="2" '
                                      f'rgba="{_fmt(rgba)}"/>')
    for r in desc.rotors:
        R = _frame_for_axis(np.asarray(r.axis))
        looks[1].append(f'<geom type="cylinder" size="0.089 0.002" pos="{_fmt(r.position)}" quat="{_fmt(_quat_wxyz(R))}" '
                        'contype="0" conaffinity="0" group="2" rgba="0.15 0.15 0.15 0.55"/>')
    return assets, looks


def _rotate_xyzw(q, v, inverse: bool = False):
    """R(q) v (or R(q)^T v) for a unit quaternion q (x, y, z, w)."""
    R = _quat_to_rot_xyzw(np.asarray(q, float))
    return (R.T if inverse else R) @ np.asarray(v, float)


def build_mujoco(desc: RobotDescription, **options):
    """A ``mujoco.MjModel`` of the robot (see :func:`mjcf` for the options)."""
    import mujoco

    return mujoco.MjModel.from_xml_string(mjcf(desc, **options))


def _quat_to_rot_xyzw(q, xp=np):
    """Rotation matrix (3, 3) of a unit quaternion (x, y, z, w), with array namespace xp."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    return xp.stack([
        xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
        xp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
        xp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
    ])


def to_mujoco(x, nj: int, xp=np):
    """Our state x (nx,) -> MuJoCo (qpos (nq,), qvel (nv,)); numpy float64 unless xp is given."""
    if xp is np:
        x = np.asarray(x, float)
    p, q, qj, v, w, dq = x[:3], x[3:7], x[7 : 7 + nj], x[7 + nj : 10 + nj], x[10 + nj : 13 + nj], x[13 + nj :]
    R = _quat_to_rot_xyzw(q, xp)
    qpos = xp.concatenate([p, xp.stack([q[3], q[0], q[1], q[2]]), qj])
    qvel = xp.concatenate([R @ v, w, dq])
    return qpos, qvel


def from_mujoco(qpos, qvel, nj: int, xp=np):
    """MuJoCo (qpos, qvel) -> our state x (quaternion normalised, w >= 0 not enforced)."""
    if xp is np:
        qpos, qvel = np.asarray(qpos, float), np.asarray(qvel, float)
    q = xp.stack([qpos[4], qpos[5], qpos[6], qpos[3]])
    q = q / xp.linalg.norm(q)
    R = _quat_to_rot_xyzw(q, xp)
    return xp.concatenate([qpos[:3], q, qpos[7 : 7 + nj], R.T @ qvel[:3], qvel[3:6], qvel[6 : 6 + nj]])


def acceleration_from_mujoco(x: np.ndarray, qacc: np.ndarray, nj: int) -> np.ndarray:
    """MuJoCo qacc at state x -> our generalized acceleration (d/dt of the body twist).

    MuJoCo's linear qacc is the derivative of the world-frame velocity: R (a_lin + w x v).
    """
    q = x[3:7]
    R = _quat_to_rot_xyzw(q)
    v, w = x[7 + nj : 10 + nj], x[10 + nj : 13 + nj]
    a_lin = R.T @ qacc[:3] - np.cross(w, v)
    return np.concatenate([a_lin, qacc[3:6], qacc[6 : 6 + nj]])
