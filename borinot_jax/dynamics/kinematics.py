"""Frame kinematics: placement and velocity of any named frame (URDF links, joints, the EE).

Frames are the Pinocchio frames of the model (``model.frame_names``), each fixed to a body.
"""

from __future__ import annotations

from . import spatial as sp
from .model import RobotModel
from .rigid_body import body_placement, body_velocity


def frame_placement(model: RobotModel, q, frame: int):
    """World placement (R (3,3), p (3,)) of frame index ``frame``."""
    b = model.frame_bodies[frame]
    R, p = body_placement(model, q, b)
    return sp.se3_compose(R, p, model.frame_rotation[frame], model.frame_translation[frame])


def frame_velocity_local(model: RobotModel, q, v, frame: int):
    """Twist (linear [m/s], angular [rad/s]) of the frame, in the frame itself (LOCAL)."""
    b = model.frame_bodies[frame]
    lin, ang = body_velocity(model, q, v, b)
    return sp.motion_to_child(model.frame_rotation[frame], model.frame_translation[frame], lin, ang)


def frame_velocity_world_aligned(model: RobotModel, q, v, frame: int):
    """Twist of the frame origin with world-aligned axes (Pinocchio LOCAL_WORLD_ALIGNED)."""
    R, _ = frame_placement(model, q, frame)
    lin, ang = frame_velocity_local(model, q, v, frame)
    return sp.mv(R, lin), sp.mv(R, ang)
