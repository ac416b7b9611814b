"""``control``: u - u_ref (nu = rotors + joints)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..._lazy import lazy
from .base import Residual, TermData, TermInput, group, per_joint, register

jnp = lazy("jax.numpy")


@register
@dataclasses.dataclass(frozen=True)
class Control(Residual):
    kind = "control"
    uses_control = True
    yaml_keys = ("ref",)
    slot_order = 1
    doc_residual = "u − u_ref (nr + nj)"
    doc_keys = ("`ref`: `hover` (default: the hover controls at x0, within the bounds), `zero`, or "
                "`{thrusts_n: number or list (nr), torques_nm: number, list or {joint: τ}}`")
    doc_weights = "`thrusts`, `torques`"

    def dim(self, model) -> int:
        return model.nu

    def ref_size(self, model) -> int:
        return model.nu

    def __call__(self, model, x, u, ref):
        return u - ref

    def jacobians(self, model, x, u, ref):
        nu = u.shape[-1]
        return u - ref, jnp.zeros((nu, model.ndx), x.dtype), jnp.eye(nu, dtype=x.dtype)

    @classmethod
    def read(cls, term: TermInput) -> TermData:
        robot = term.robot
        nr, nj = robot.nr, robot.nj
        ref_node = term.keys.get("ref")
        if ref_node is None or ref_node.value == "hover":
            ref = None  # the hover controls, known once the model is built
        elif ref_node.value == "zero":
            ref = np.zeros(nr + nj)
        elif isinstance(ref_node.value, str):
            raise ref_node.error(f"expected 'hover', 'zero' or a mapping (thrusts_n, torques_nm), got {ref_node.value!r}")
        else:
            rk = ref_node.mapping(optional=("thrusts_n", "torques_nm"))
            thrusts = group(rk["thrusts_n"], nr) if "thrusts_n" in rk else np.zeros(nr)
            torques = per_joint(rk["torques_nm"], robot, 0.0) if "torques_nm" in rk else np.zeros(nj)
            ref = np.concatenate([thrusts, torques])
        act = None
        aw = term.activation_weights
        if aw is not None:
            groups = aw.mapping(optional=("thrusts", "torques"))
            thr = group(groups["thrusts"], nr) if "thrusts" in groups else np.ones(nr)
            if "torques" not in groups:
                tor = np.ones(nj)
            elif isinstance(groups["torques"].value, dict):
                tor = per_joint(groups["torques"], robot, 1.0)
            else:
                tor = group(groups["torques"], nj)
            act = np.concatenate([thr, tor])
        return TermData(ref, act)
