"""``centroidal_momentum``: the whole body's spatial momentum about its centre of mass minus a
reference (6): linear [kg m/s] then angular [kg m^2/s], world-aligned axes (Pinocchio's
``computeCentroidalMomentum``, :func:`~borinot_jax.dynamics.rigid_body.centroidal_momentum`).

What a contact phase prices when the body's motion matters more than its pose: a landing that
damps the robot's momentum, a push whose angular momentum stays zero (the body does not
spin), a perch that holds still. Momentum is linear in the velocity, h = A_G(q) v, so the
velocity Jacobian is the centroidal map A_G; the configuration Jacobian comes from
forward-mode autodiff along the configuration tangent dq.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..._lazy import lazy
from .base import Residual, TermData, TermInput, named_groups, register, vector3

jax = lazy("jax")
jnp = lazy("jax.numpy")
rigid_body = lazy("borinot_jax.dynamics.rigid_body")
st = lazy("borinot_jax.dynamics.state")


@register
@dataclasses.dataclass(frozen=True)
class CentroidalMomentum(Residual):
    kind = "centroidal_momentum"
    yaml_keys = ("linear_kgmps", "angular_kgm2ps")
    slot_order = 12
    doc_residual = "spatial momentum about the centre of mass − ref, world axes (6: linear, angular)"
    doc_keys = "`linear_kgmps`, `angular_kgm2ps` (default 0)"
    doc_weights = "`linear`, `angular`"

    def dim(self, model) -> int:
        return 6

    def ref_size(self, model) -> int:
        return 6

    def _momentum(self, model, q, v):
        lin, ang = rigid_body.centroidal_momentum(model, q, v)
        return jnp.concatenate([lin, ang])

    def __call__(self, model, x, u, ref):
        return self._momentum(model, x[: model.nq], x[model.nq :]) - ref

    def jacobians(self, model, x, u, ref):
        q, v = x[: model.nq], x[model.nq :]
        zero = jnp.zeros(model.nv, x.dtype)
        Rq = jax.jacfwd(lambda dq: self._momentum(model, st.integrate_configuration(q, dq), v))(zero)
        Rv = jax.jacfwd(lambda w: self._momentum(model, q, w))(v)  # A_G(q): h is linear in v
        return self(model, x, u, ref), jnp.concatenate([Rq, Rv], axis=1), jnp.zeros((6, u.shape[-1]), x.dtype)

    @classmethod
    def read(cls, term: TermInput) -> TermData:
        ref = np.concatenate([vector3(term.keys, "linear_kgmps"), vector3(term.keys, "angular_kgm2ps")])
        aw = term.activation_weights
        return TermData(ref, named_groups(aw, {"linear": 3, "angular": 3}) if aw is not None else None)
