"""``com_position``: centre of mass - c_ref, world frame (3)."""

from __future__ import annotations

import dataclasses

from ..._lazy import lazy
from .base import Residual, TermData, TermInput, group, register, vector3

jax = lazy("jax")
jnp = lazy("jax.numpy")
rigid_body = lazy("borinot_jax.dynamics.rigid_body")
st = lazy("borinot_jax.dynamics.state")


@register
@dataclasses.dataclass(frozen=True)
class ComPosition(Residual):
    kind = "com_position"
    yaml_keys = ("position_m",)
    slot_order = 6
    doc_residual = "centre of mass − ref, world (3)"
    doc_keys = "`position_m`"
    doc_weights = "a number or list of 3"

    def dim(self, model) -> int:
        return 3

    def ref_size(self, model) -> int:
        return 3

    def __call__(self, model, x, u, ref):
        return rigid_body.center_of_mass(model, x[: model.nq]) - ref

    def jacobians(self, model, x, u, ref):
        """Configuration derivative by forward-mode autodiff along the tangent dq."""
        q = x[: model.nq]
        Rq = jax.jacfwd(lambda dq: rigid_body.center_of_mass(model, st.integrate_configuration(q, dq)))(
            jnp.zeros(model.nv, x.dtype)
        )
        zeros_v = jnp.zeros((3, model.nv), x.dtype)
        return self(model, x, u, ref), jnp.concatenate([Rq, zeros_v], axis=1), jnp.zeros((3, u.shape[-1]), x.dtype)

    @classmethod
    def read(cls, term: TermInput) -> TermData:
        aw = term.activation_weights
        return TermData(vector3(term.keys, "position_m"), group(aw, 3) if aw is not None else None)
