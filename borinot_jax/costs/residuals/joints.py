"""``joint_position`` (q_joints - q_ref) and ``joint_velocity`` (dq_joints - dq_ref), nj each.

Both admit ``activation: barrier`` with per-joint bounds (joint limits as a soft constraint).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from ..._lazy import lazy
from .base import Residual, TermData, TermInput, group, per_joint, register

jnp = lazy("jax.numpy")


class _JointResidual(Residual):
    allows_barrier = True
    unit: ClassVar[str] = ""  # suffix of the file keys
    column: ClassVar[int] = 0  # 0: configuration block of the tangent, 1: velocity block
    doc_weights = "a number, list (nj) or `{joint: w}`"

    def dim(self, model) -> int:
        return model.nj

    def ref_size(self, model) -> int:
        return model.nj

    def jacobians(self, model, x, u, ref):
        nj = model.nj
        col = 6 if self.column == 0 else model.nv + 6
        Rx = jnp.zeros((nj, model.ndx), x.dtype).at[:, col : col + nj].set(jnp.eye(nj, dtype=x.dtype))
        return self(model, x, u, ref), Rx, jnp.zeros((nj, u.shape[-1]), x.dtype)

    @classmethod
    def read(cls, term: TermInput) -> TermData:
        robot, keys, unit = term.robot, term.keys, cls.unit
        nj = robot.nj
        ref = per_joint(keys[f"ref_{unit}"], robot, 0.0) if f"ref_{unit}" in keys else np.zeros(nj)
        has_bounds = f"lower_{unit}" in keys or f"upper_{unit}" in keys
        lb = ub = None
        if term.barrier:
            if not has_bounds:
                raise term.node.error(f"a barrier needs 'lower_{unit}' and/or 'upper_{unit}'")
            lb = per_joint(keys[f"lower_{unit}"], robot, -np.inf) if f"lower_{unit}" in keys else np.full(nj, -np.inf)
            ub = per_joint(keys[f"upper_{unit}"], robot, np.inf) if f"upper_{unit}" in keys else np.full(nj, np.inf)
            bad = np.nonzero(lb > ub)[0]
            if bad.size:
                raise term.node.error(f"lower bound above upper bound for joint {robot.joints[bad[0]]!r}")
            lb, ub = lb - ref, ub - ref  # the bounds are on the residual q - ref
        elif has_bounds:
            raise term.node.error(f"'lower_{unit}'/'upper_{unit}' need 'activation: barrier'")
        act = None
        aw = term.activation_weights
        if aw is not None:
            act = per_joint(aw, robot, 1.0) if isinstance(aw.value, dict) else group(aw, nj)
        return TermData(ref, act, lb, ub)


@register
@dataclasses.dataclass(frozen=True)
class JointPosition(_JointResidual):
    kind = "joint_position"
    unit = "rad"
    column = 0
    yaml_keys = ("ref_rad", "lower_rad", "upper_rad")
    slot_order = 7
    doc_residual = "q − q_ref (nj)"
    doc_keys = "`ref_rad`; with `activation: barrier`: `lower_rad`, `upper_rad`"

    def __call__(self, model, x, u, ref):
        return x[7 : model.nq] - ref


@register
@dataclasses.dataclass(frozen=True)
class JointVelocity(_JointResidual):
    kind = "joint_velocity"
    unit = "radps"
    column = 1
    yaml_keys = ("ref_radps", "lower_radps", "upper_radps")
    slot_order = 8
    doc_residual = "dq − dq_ref (nj)"
    doc_keys = "`ref_radps`; with a barrier: `lower_radps`, `upper_radps`"
    doc_weights = "likewise"

    def __call__(self, model, x, u, ref):
        return x[model.nq + 6 :] - ref
