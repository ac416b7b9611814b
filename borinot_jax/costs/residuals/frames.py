"""Residuals of a frame of the robot (``frame``: a URDF frame name in files, an index here).

``frame_placement`` (6)  log6(M_ref^-1 M_frame), ref = [position (3), quat xyzw (4)]
``frame_translation`` (3) p_frame - p_ref (world)
``frame_rotation`` (3)    log3(R_ref^T R_frame), ref = quat xyzw (4)
``frame_velocity`` (6)    LOCAL twist (linear, angular) of the frame - v_ref

Jacobians in closed form from the LOCAL frame Jacobian J: placement Jlog6 J, rotation
Jlog3 J_ang, translation R J_lin, velocity J on dv; the configuration derivative of a limb
frame's velocity uses forward-mode autodiff along dq only.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..._lazy import lazy
from .base import Residual, TermData, TermInput, group, named_groups, orientation, register, vector3

jax = lazy("jax")
jnp = lazy("jax.numpy")
linalg = lazy("borinot_jax.linalg")
kinematics = lazy("borinot_jax.dynamics.kinematics")
sp = lazy("borinot_jax.dynamics.spatial")
st = lazy("borinot_jax.dynamics.state")

_RPY, _QUAT = "orientation_rpy_deg", "orientation_quat_xyzw"


class _FrameResidual(Residual):
    takes_frame = True

    def _configuration_jacobian(self, model, x, r):
        """(dim, nv) derivative with respect to the configuration tangent."""
        raise NotImplementedError

    def jacobians(self, model, x, u, ref):
        r = self(model, x, u, ref)
        Rq = self._configuration_jacobian(model, x, r)
        zeros_v = jnp.zeros((r.shape[0], model.nv), x.dtype)
        return r, jnp.concatenate([Rq, zeros_v], axis=1), jnp.zeros((r.shape[0], u.shape[-1]), x.dtype)

    def _J(self, model, x):
        return kinematics.frame_jacobian_local(model, x[: model.nq], self.frame)


@register
@dataclasses.dataclass(frozen=True)
class FramePlacement(_FrameResidual):
    kind = "frame_placement"
    yaml_keys = ("position_m", _RPY, _QUAT)
    slot_order = 2
    doc_residual = "log6(M_ref⁻¹ M_frame) (6)"
    doc_keys = "`frame`, `position_m`, `orientation_rpy_deg` or `orientation_quat_xyzw`"
    doc_weights = "`position`, `orientation`"

    def dim(self, model) -> int:
        return 6

    def ref_size(self, model) -> int:
        return 7

    def neutral_ref(self, model) -> np.ndarray:
        return np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])

    def __call__(self, model, x, u, ref):
        R, p = kinematics.frame_placement(model, x[: model.nq], self.frame)
        return sp.log6(*sp.se3_inv_compose(sp.quat_to_rot(ref[3:7]), ref[:3], R, p))

    def _configuration_jacobian(self, model, x, r):
        return linalg.small_matmul(sp.jlog6_of(r), self._J(model, x))

    @classmethod
    def read(cls, term: TermInput) -> TermData:
        ref = np.concatenate([vector3(term.keys, "position_m"), orientation(term.keys, _RPY, _QUAT, term.node)])
        aw = term.activation_weights
        act = named_groups(aw, {"position": 3, "orientation": 3}) if aw is not None else None
        return TermData(ref, act)


@register
@dataclasses.dataclass(frozen=True)
class FrameTranslation(_FrameResidual):
    kind = "frame_translation"
    yaml_keys = ("position_m",)
    slot_order = 3
    doc_residual = "p_frame − p_ref, world (3)"
    doc_keys = "`frame`, `position_m`"
    doc_weights = "a number or list of 3"

    def dim(self, model) -> int:
        return 3

    def ref_size(self, model) -> int:
        return 3

    def __call__(self, model, x, u, ref):
        return kinematics.frame_placement(model, x[: model.nq], self.frame)[1] - ref

    def _configuration_jacobian(self, model, x, r):
        R, _ = kinematics.frame_placement(model, x[: model.nq], self.frame)
        return linalg.small_matmul(R, self._J(model, x)[:3])

    @classmethod
    def read(cls, term: TermInput) -> TermData:
        aw = term.activation_weights
        return TermData(vector3(term.keys, "position_m"), group(aw, 3) if aw is not None else None)


@register
@dataclasses.dataclass(frozen=True)
class FrameRotation(_FrameResidual):
    kind = "frame_rotation"
    yaml_keys = (_RPY, _QUAT)
    slot_order = 4
    doc_residual = "log3(R_refᵀ R_frame) (3)"
    doc_keys = "`frame`, `orientation_rpy_deg` or `orientation_quat_xyzw`"
    doc_weights = "a number or list of 3"

    def dim(self, model) -> int:
        return 3

    def ref_size(self, model) -> int:
        return 4

    def neutral_ref(self, model) -> np.ndarray:
        return np.array([0.0, 0.0, 0.0, 1.0])

    def __call__(self, model, x, u, ref):
        R, _ = kinematics.frame_placement(model, x[: model.nq], self.frame)
        return sp.log3(sp.mtm(sp.quat_to_rot(ref), R))

    def _configuration_jacobian(self, model, x, r):
        return linalg.small_matmul(sp.jlog3_of(r), self._J(model, x)[3:])

    @classmethod
    def read(cls, term: TermInput) -> TermData:
        aw = term.activation_weights
        return TermData(orientation(term.keys, _RPY, _QUAT, term.node), group(aw, 3) if aw is not None else None)


@register
@dataclasses.dataclass(frozen=True)
class FrameVelocity(_FrameResidual):
    kind = "frame_velocity"
    yaml_keys = ("linear_mps", "angular_radps")
    slot_order = 5
    doc_residual = "LOCAL twist of the frame − ref (6)"
    doc_keys = "`frame`, `linear_mps`, `angular_radps` (default 0)"
    doc_weights = "`linear`, `angular`"

    def dim(self, model) -> int:
        return 6

    def ref_size(self, model) -> int:
        return 6

    def __call__(self, model, x, u, ref):
        lin, ang = kinematics.frame_velocity_local(model, x[: model.nq], x[model.nq :], self.frame)
        return jnp.concatenate([lin, ang]) - ref

    def jacobians(self, model, x, u, ref):
        q, v = x[: model.nq], x[model.nq :]
        r = self(model, x, u, ref)
        J = kinematics.frame_jacobian_local(model, q, self.frame)
        if model.frame_bodies[self.frame] == 0:  # a base frame: J does not depend on q
            Rq = jnp.zeros((6, model.nv), x.dtype)
        else:
            Rq = jax.jacfwd(
                lambda dq: kinematics.frame_jacobian_local(model, st.integrate_configuration(q, dq), self.frame) @ v
            )(jnp.zeros(model.nv, x.dtype))
        return r, jnp.concatenate([Rq, J], axis=1), jnp.zeros((6, u.shape[-1]), x.dtype)

    @classmethod
    def read(cls, term: TermInput) -> TermData:
        ref = np.concatenate([vector3(term.keys, "linear_mps"), vector3(term.keys, "angular_radps")])
        aw = term.activation_weights
        return TermData(ref, named_groups(aw, {"linear": 3, "angular": 3}) if aw is not None else None)
