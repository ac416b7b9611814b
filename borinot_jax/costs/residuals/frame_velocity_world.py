"""``frame_velocity_world``: a frame's twist with world-aligned axes minus a reference (6).

The velocity of the frame's origin and its angular velocity, both expressed along the world
axes (Pinocchio's ``LOCAL_WORLD_ALIGNED``): what a task such as "move the end effector at
0.5 m/s along world x" or "keep the gripper's vertical speed zero" prices. With
``activation_weights: {linear: [0, 0, 1], angular: 0}`` only the world-z speed counts.

Jacobians: with respect to the velocity, ``blockdiag(R, R) J`` (J the LOCAL frame Jacobian,
R the frame's world rotation), in closed form; with respect to the configuration, by
forward-mode autodiff along the configuration tangent dq (the frame's rotation and J both
depend on q). This kind is the worked example of docs/architecture.md: it is this file alone.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..._lazy import lazy
from .base import Residual, TermData, TermInput, named_groups, register, vector3

jax = lazy("jax")
jnp = lazy("jax.numpy")
linalg = lazy("borinot_jax.linalg")
kinematics = lazy("borinot_jax.dynamics.kinematics")
st = lazy("borinot_jax.dynamics.state")


@register
@dataclasses.dataclass(frozen=True)
class FrameVelocityWorld(Residual):
    kind = "frame_velocity_world"
    takes_frame = True
    yaml_keys = ("linear_mps", "angular_radps")
    slot_order = 9
    doc_residual = "twist of the frame with world-aligned axes − ref (6)"
    doc_keys = "`frame`, `linear_mps`, `angular_radps` (default 0)"
    doc_weights = "`linear`, `angular` (e.g. `{linear: [0, 0, 1], angular: 0}`: world-z speed only)"

    def dim(self, model) -> int:
        return 6

    def ref_size(self, model) -> int:
        return 6

    def _twist(self, model, q, v):
        lin, ang = kinematics.frame_velocity_world_aligned(model, q, v, self.frame)
        return jnp.concatenate([lin, ang])

    def __call__(self, model, x, u, ref):
        return self._twist(model, x[: model.nq], x[model.nq :]) - ref

    def jacobians(self, model, x, u, ref):
        q, v = x[: model.nq], x[model.nq :]
        R, _ = kinematics.frame_placement(model, q, self.frame)
        J = kinematics.frame_jacobian_local(model, q, self.frame)
        Rv = jnp.concatenate([linalg.small_matmul(R, J[:3]), linalg.small_matmul(R, J[3:])], axis=0)
        Rq = jax.jacfwd(lambda dq: self._twist(model, st.integrate_configuration(q, dq), v))(jnp.zeros(model.nv, x.dtype))
        return self(model, x, u, ref), jnp.concatenate([Rq, Rv], axis=1), jnp.zeros((6, u.shape[-1]), x.dtype)

    @classmethod
    def read(cls, term: TermInput) -> TermData:
        ref = np.concatenate([vector3(term.keys, "linear_mps"), vector3(term.keys, "angular_radps")])
        aw = term.activation_weights
        return TermData(ref, named_groups(aw, {"linear": 3, "angular": 3}) if aw is not None else None)
