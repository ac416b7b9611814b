"""Residuals r(model, x, u, ref) of the cost library, with their tangent-space Jacobians.

Each residual kind is a static, hashable description (which frame, which joints); its
reference ``ref`` is traced data. Dimensions and meanings (Crocoddyl's residual models):

==================== ===== =========================================================
kind                 dim   residual
==================== ===== =========================================================
state                ndx   x (-) x_ref (manifold difference)
control              nu    u - u_ref
frame_placement      6     log6(M_ref^-1 M_frame), ref = [position (3), quat xyzw (4)]
frame_translation    3     p_frame - p_ref (world frame)
frame_rotation       3     log3(R_ref^T R_frame), ref = quat xyzw (4)
frame_velocity       6     LOCAL twist (linear, angular) of the frame - v_ref
com_position         3     centre of mass - c_ref (world)
joint_position       nj    q_joints - q_ref
joint_velocity       nj    dq_joints - dq_ref
==================== ===== =========================================================

Jacobians ``(r, Rx, Ru)`` are with respect to the tangent perturbation x (+) dx and u + du,
in closed form from the LOCAL frame Jacobian (``frame_placement``: Jlog6 J, ``frame_rotation``:
Jlog3 J_ang, ``frame_translation``: R J_lin, ``frame_velocity``: J on dv), except the
configuration derivative of a limb frame's velocity and the COM, which use forward-mode
autodiff along dq only.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from ..dynamics import kinematics, rigid_body
from ..dynamics import spatial as sp
from ..dynamics import state as st
from ..dynamics.model import RobotModel

KINDS = (
    "state", "control", "frame_placement", "frame_translation", "frame_rotation", "frame_velocity",
    "com_position", "joint_position", "joint_velocity",
)
FRAME_KINDS = ("frame_placement", "frame_translation", "frame_rotation", "frame_velocity")
REF_SIZES = {"frame_placement": 7, "frame_translation": 3, "frame_rotation": 4, "frame_velocity": 6, "com_position": 3}


@dataclasses.dataclass(frozen=True)
class Residual:
    """One residual term. ``frame`` is a frame index for the frame kinds (else -1)."""

    kind: str
    frame: int = -1

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown residual kind {self.kind!r}; expected one of {', '.join(KINDS)}")
        if (self.kind in FRAME_KINDS) != (self.frame >= 0):
            raise ValueError(f"residual {self.kind!r} {'needs' if self.kind in FRAME_KINDS else 'takes no'} frame")

    def dim(self, model: RobotModel) -> int:
        return {"state": model.ndx, "control": model.nu, "frame_placement": 6, "frame_translation": 3,
                "frame_rotation": 3, "frame_velocity": 6, "com_position": 3,
                "joint_position": model.nj, "joint_velocity": model.nj}[self.kind]

    def ref_size(self, model: RobotModel) -> int:
        return {"state": model.nx, "control": model.nu, "joint_position": model.nj,
                "joint_velocity": model.nj}.get(self.kind, REF_SIZES.get(self.kind, 0))

    # -- value -----------------------------------------------------------------------------
    def __call__(self, model: RobotModel, x, u, ref):
        q, v = x[: model.nq], x[model.nq :]
        kind = self.kind
        if kind == "state":
            return st.difference(ref, x)
        if kind == "control":
            return u - ref
        if kind == "joint_position":
            return q[7:] - ref
        if kind == "joint_velocity":
            return v[6:] - ref
        if kind == "com_position":
            return rigid_body.center_of_mass(model, q) - ref
        if kind == "frame_velocity":
            lin, ang = kinematics.frame_velocity_local(model, q, v, self.frame)
            return jnp.concatenate([lin, ang]) - ref
        R, p = kinematics.frame_placement(model, q, self.frame)
        if kind == "frame_translation":
            return p - ref
        if kind == "frame_rotation":
            return sp.log3(sp.mtm(sp.quat_to_rot(ref), R))
        # frame_placement
        R_ref = sp.quat_to_rot(ref[3:7])
        return sp.log6(*sp.se3_inv_compose(R_ref, ref[:3], R, p))

    # -- Jacobians ---------------------------------------------------------------------------
    def jacobians(self, model: RobotModel, x, u, ref):
        """(r, Rx (dim, ndx), Ru (dim, nu))."""
        nv, nu = model.nv, u.shape[-1]
        kind = self.kind
        r = self(model, x, u, ref)
        dt_ = x.dtype
        if kind == "state":
            return r, st.jdifference(ref, x)[1], jnp.zeros((model.ndx, nu), dt_)
        if kind == "control":
            return r, jnp.zeros((nu, model.ndx), dt_), jnp.eye(nu, dtype=dt_)
        if kind in ("joint_position", "joint_velocity"):
            nj = model.nj
            Rx = jnp.zeros((nj, model.ndx), dt_)
            col = 6 if kind == "joint_position" else nv + 6
            Rx = Rx.at[:, col : col + nj].set(jnp.eye(nj, dtype=dt_))
            return r, Rx, jnp.zeros((nj, nu), dt_)
        q, v = x[: model.nq], x[model.nq :]
        zeros_v = jnp.zeros((r.shape[0], nv), dt_)
        zeros_u = jnp.zeros((r.shape[0], nu), dt_)
        if kind == "com_position":
            Rq = jax.jacfwd(lambda dq: self(model, jnp.concatenate([st.integrate_configuration(q, dq), v]), u, ref))(
                jnp.zeros(nv, dt_)
            )
            return r, jnp.concatenate([Rq, zeros_v], axis=1), zeros_u
        J = kinematics.frame_jacobian_local(model, q, self.frame)
        if kind == "frame_velocity":
            if model.frame_bodies[self.frame] == 0:  # a base frame: J does not depend on q
                Rq = jnp.zeros((6, nv), dt_)
            else:
                Rq = jax.jacfwd(
                    lambda dq: kinematics.frame_jacobian_local(model, st.integrate_configuration(q, dq), self.frame) @ v
                )(jnp.zeros(nv, dt_))
            return r, jnp.concatenate([Rq, J], axis=1), zeros_u
        if kind == "frame_placement":
            Rq = sp.jlog6_of(r) @ J
        elif kind == "frame_translation":
            R, _ = kinematics.frame_placement(model, q, self.frame)
            Rq = R @ J[:3]
        else:  # frame_rotation
            Rq = sp.jlog3_of(r) @ J[3:]
        return r, jnp.concatenate([Rq, zeros_v], axis=1), zeros_u
