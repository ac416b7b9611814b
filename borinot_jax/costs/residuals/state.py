"""``state``: x (-) x_ref on the state manifold (ndx)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..._lazy import lazy
from .base import STATE_KEYS, Residual, TermData, TermInput, group, per_joint, read_state, register

jnp = lazy("jax.numpy")
st = lazy("borinot_jax.dynamics.state")

_WEIGHT_GROUPS = ("base_position", "base_orientation", "joints", "base_linear_velocity", "base_angular_velocity",
                  "joint_velocities")


@register
@dataclasses.dataclass(frozen=True)
class State(Residual):
    kind = "state"
    yaml_keys = ("ref",)
    slot_order = 0
    doc_residual = "x ⊖ x_ref, on the manifold (2 nv)"
    doc_keys = "`ref`: `initial` (default) or a state mapping"
    doc_weights = ("`base_position`, `base_orientation`, `joints`, `base_linear_velocity`, `base_angular_velocity`, "
                   "`joint_velocities` (number, list, or `{joint: w}` for the joint groups)")

    def dim(self, model) -> int:
        return model.ndx

    def ref_size(self, model) -> int:
        return model.nx

    def neutral_ref(self, model) -> np.ndarray:
        ref = np.zeros(model.nx)
        ref[6] = 1.0  # identity base quaternion (x, y, z, w)
        return ref

    def __call__(self, model, x, u, ref):
        return st.difference(ref, x)

    def jacobians(self, model, x, u, ref):
        return st.difference(ref, x), st.jdifference(ref, x)[1], jnp.zeros((model.ndx, u.shape[-1]), x.dtype)

    @classmethod
    def read(cls, term: TermInput) -> TermData:
        ref_node = term.keys.get("ref")
        if ref_node is None or ref_node.value == "initial":
            ref = term.x0.copy()
        elif isinstance(ref_node.value, str):
            raise ref_node.error(f"expected 'initial' or a state mapping ({', '.join(STATE_KEYS)}), got {ref_node.value!r}")
        else:
            ref = read_state(ref_node, term.robot)
        act = None
        if term.activation_weights is not None:
            nj = term.robot.nj
            groups = term.activation_weights.mapping(optional=_WEIGHT_GROUPS)
            sizes = dict(zip(_WEIGHT_GROUPS, (3, 3, nj, 3, 3, nj)))
            parts = []
            for g in _WEIGHT_GROUPS:
                if g not in groups:
                    parts.append(np.ones(sizes[g]))
                elif g in ("joints", "joint_velocities") and isinstance(groups[g].value, dict):
                    parts.append(per_joint(groups[g], term.robot, 1.0))
                else:
                    parts.append(group(groups[g], sizes[g]))
            act = np.concatenate(parts)
        return TermData(ref, act)
