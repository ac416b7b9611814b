"""Frame conventions between PX4 and ours, in one place (numpy, no JAX).

PX4 (``VehicleOdometry``, MAVLink ODOMETRY): a local world frame **NED** (x north, y east,
z down) and a body frame **FRD** (x forward, y right, z down); quaternions Hamilton
``(w, x, y, z)``, rotating FRD body vectors into the world.

Ours (the optimizer's state, ``borinot_jax.dynamics.state``): a world frame with **z up** and
a body frame **FLU** (x forward, y left, z up); quaternions ``(x, y, z, w)``; base linear and
angular velocities in the body frame (Pinocchio LOCAL). Which z-up world:

- ``WorldFrame.ENU`` (default): x east, y north, z up (ROS REP 103), p = (e, n, -d);
- ``WorldFrame.NWU``: x north, y west, z up, p = (n, -e, -d), the convention of Borinot's
  original code (``q_nwu_flu = q_x(pi) q_ned_frd q_x(pi)``; runtime_interfaces.md §1.2).

Every conversion is one of two constant rotations: ``R_WORLD[frame]`` (NED vectors -> our world)
and ``R_FLU_FRD`` = diag(1, -1, -1) (FRD vectors -> FLU), so the attitude converts as
``R_ours = R_WORLD R_ned_frd R_FLU_FRD^T``: a body point maps to the same physical point in
both conventions (the property ``tests/runtime/test_frames.py`` checks on random poses).
"""

from __future__ import annotations

import enum

import numpy as np


class WorldFrame(enum.StrEnum):
    """Our z-up world frame's horizontal axes (see the module docstring)."""

    ENU = "enu"
    NWU = "nwu"


R_FLU_FRD = np.diag([1.0, -1.0, -1.0])  # body: FRD vector -> FLU vector (a rotation by pi about x)
R_WORLD = {
    WorldFrame.ENU: np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),  # pi about (1, 1, 0)/sqrt(2)
    WorldFrame.NWU: np.diag([1.0, -1.0, -1.0]),  # pi about x
}


def _frame(frame) -> WorldFrame:
    return WorldFrame(frame)


def quat_wxyz_to_rot(q) -> np.ndarray:
    """Rotation matrix of a Hamilton quaternion (w, x, y, z) (normalised first)."""
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return quat_xyzw_to_rot((x, y, z, w))


def quat_xyzw_to_rot(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w) (ours; not normalised here)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rot_to_quat_wxyz(R) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, float)
    tr = np.trace(R)
    cands = np.array([1 + tr, 1 + R[0, 0] - R[1, 1] - R[2, 2], 1 - R[0, 0] + R[1, 1] - R[2, 2],
                      1 - R[0, 0] - R[1, 1] + R[2, 2]])
    k = int(np.argmax(cands))
    d = 2.0 * np.sqrt(max(cands[k], 1e-300))
    if k == 0:
        q = [d / 4, (R[2, 1] - R[1, 2]) / d, (R[0, 2] - R[2, 0]) / d, (R[1, 0] - R[0, 1]) / d]
    elif k == 1:
        q = [(R[2, 1] - R[1, 2]) / d, d / 4, (R[0, 1] + R[1, 0]) / d, (R[0, 2] + R[2, 0]) / d]
    elif k == 2:
        q = [(R[0, 2] - R[2, 0]) / d, (R[0, 1] + R[1, 0]) / d, d / 4, (R[1, 2] + R[2, 1]) / d]
    else:
        q = [(R[1, 0] - R[0, 1]) / d, (R[0, 2] + R[2, 0]) / d, (R[1, 2] + R[2, 1]) / d, d / 4]
    q = np.asarray(q)
    q = q / np.linalg.norm(q)
    return -q if q[0] < 0 else q


# -- PX4 -> ours ---------------------------------------------------------------------------------


def position_from_ned(p_ned, frame: WorldFrame | str = WorldFrame.ENU) -> np.ndarray:
    """A world position [m] (or any world vector) from NED to our world."""
    return R_WORLD[_frame(frame)] @ np.asarray(p_ned, float)


def attitude_from_ned_frd(q_wxyz, frame: WorldFrame | str = WorldFrame.ENU) -> np.ndarray:
    """PX4's attitude quaternion (w, x, y, z; FRD body -> NED) as ours (x, y, z, w; FLU -> our world)."""
    R = R_WORLD[_frame(frame)] @ quat_wxyz_to_rot(q_wxyz) @ R_FLU_FRD.T
    w, x, y, z = rot_to_quat_wxyz(R)
    return np.array([x, y, z, w])


def body_vector_from_frd(v_frd) -> np.ndarray:
    """A body-frame vector (velocity, angular velocity, force) from FRD to FLU."""
    return R_FLU_FRD @ np.asarray(v_frd, float)


def body_velocity_from_ned(v_ned, q_wxyz) -> np.ndarray:
    """Our base linear velocity (body FLU) from a world NED velocity and PX4's attitude."""
    return R_FLU_FRD @ quat_wxyz_to_rot(q_wxyz).T @ np.asarray(v_ned, float)


# -- ours -> PX4 (e.g. motion capture into /fmu/in/vehicle_visual_odometry) --------------------------


def position_to_ned(p, frame: WorldFrame | str = WorldFrame.ENU) -> np.ndarray:
    """A world position [m] from our world to NED."""
    return R_WORLD[_frame(frame)].T @ np.asarray(p, float)


def attitude_to_ned_frd(q_xyzw, frame: WorldFrame | str = WorldFrame.ENU) -> np.ndarray:
    """Our attitude quaternion (x, y, z, w) as PX4's (w, x, y, z; FRD body -> NED)."""
    x, y, z, w = np.asarray(q_xyzw, float)
    R = R_WORLD[_frame(frame)].T @ quat_wxyz_to_rot([w, x, y, z]) @ R_FLU_FRD
    return rot_to_quat_wxyz(R)


def body_vector_to_frd(v_flu) -> np.ndarray:
    """A body-frame vector from FLU to FRD (R_FLU_FRD is its own inverse)."""
    return R_FLU_FRD @ np.asarray(v_flu, float)
