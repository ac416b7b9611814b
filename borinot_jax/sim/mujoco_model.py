"""A MuJoCo model (MJCF) generated from a :class:`RobotDescription`, and state conversion.

The MJCF is written from the same Pinocchio model and rotor list as the JAX model: one body
per Pinocchio joint (free base, hinge/slide limb joints with the URDF placements and
inertias, rotor bodies already merged into the base), torque motors on the limb joints, and
one thrust actuator per rotor: a ``<motor>`` on a site whose z axis is the thrust axis, with
``gear = (0, 0, 1, 0, 0, spin * c)`` so that a control f applies the force f along the axis
and the drag moment spin * c * f about it. Contacts are disabled (free flight).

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


def mjcf(desc: RobotDescription, timestep: float = 1e-3, mass_scale: float = 1.0, integrator: str = "Euler") -> str:
    """MJCF text of the robot.

    Args:
      timestep: simulation step [s].
      mass_scale: multiply every body's mass and inertia (a model mismatch for robustness
        tests; the COMs are unchanged).
      integrator: MuJoCo integrator (``"Euler"`` is semi-implicit; ``"RK4"``).
    """
    m = desc.pin_model
    children = {i: [] for i in range(m.njoints)}
    for j in range(2, m.njoints):
        children[m.parents[j]].append(j)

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
                 f'{indent}  <joint name="{m.names[j]}" type="{jtype}" axis="{_fmt(axis)}" limited="false" damping="0"/>']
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
        '      <geom type="box" size="0.2 0.2 0.03" contype="0" conaffinity="0" rgba="0.56 0.63 0.75 1"/>',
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
    return "\n".join([
        f'<mujoco model="{desc.name}">',
        f'  <option timestep="{timestep:.17g}" gravity="{_fmt(g)}" integrator="{integrator}">',
        '    <flag contact="disable"/>',
        "  </option>",
        "  <worldbody>",
        base,
        "  </worldbody>",
        "  <actuator>",
        *motors,
        "  </actuator>",
        "</mujoco>",
    ])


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
