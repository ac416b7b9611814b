"""Frame kinematics: placement and velocity of any named frame (URDF links, joints, the EE).

Frames are the Pinocchio frames of the model (``model.frame_names``), each fixed to a body.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import spatial as sp
from .model import RobotModel
from .rigid_body import _chain, base_placement, body_placement, body_velocity, joint_placement, joint_subspace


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


def frame_jacobian_local(model: RobotModel, q, frame: int):
    """LOCAL frame Jacobian J (6, nv): the frame's twist is J v (Pinocchio ``LOCAL``)."""
    b = model.frame_bodies[frame]
    chain = _chain(model, b)
    world = {chain[0]: base_placement(q)}
    for parent, i in zip(chain[:-1], chain[1:], strict=True):
        world[i] = sp.se3_compose(*world[parent], *joint_placement(model, i, q[6 + i]))
    return frame_jacobian_from_placements(model, world, frame)


def frame_jacobian_from_placements(model: RobotModel, world, frame: int):
    """LOCAL frame Jacobian from the world placements ``world[b]`` (R, p) of (at least) the
    bodies on the frame's chain.

    Column blocks: the base tangent maps through Ad(bMf)^-1 (bMf: frame in the base frame);
    an ancestor joint j contributes Ad(oMf^-1 oMj) S_j; other joints do not move the frame.
    """
    b = model.frame_bodies[frame]
    chain = _chain(model, b)
    Rf, pf = sp.se3_compose(*world[b], model.frame_rotation[frame], model.frame_translation[frame])
    dtype = Rf.dtype
    cols = [sp.adjoint(*sp.se3_inv_compose(Rf, pf, *world[0]))]
    for j in range(1, model.nb):
        if j in chain:
            S_l, S_a = joint_subspace(model, j)
            X = sp.adjoint(*sp.se3_inv_compose(Rf, pf, *world[j]))
            cols.append((X @ jnp.concatenate([S_l, S_a]))[:, None])
        else:
            cols.append(jnp.zeros((6, 1), dtype))
    return jnp.concatenate(cols, axis=1)
