"""Named cost terms stacked into one residual vector, and their per-node data.

A :class:`CostStack` is the static structure of a node's cost: an ordered tuple of named
:class:`~borinot_jax.costs.residuals.Residual` terms. It is callable as the ``residual`` of a
:class:`~borinot_jax.problem.Problem`: ``stack(model, x, u, refs)`` concatenates the terms'
residuals, with ``refs`` a dict ``name -> reference``. Weights and activation bounds are per
residual component in the problem's :class:`~borinot_jax.problem.CostData`; a term's
component weights are ``weight * activation_weights`` (zero switches it off).

Activations (Crocoddyl's), per term:

- quadratic: ``lb = ub = 0``, activation weights 1;
- weighted quadratic: ``lb = ub = 0``, activation weights w;
- quadratic barrier [lb, ub]: zero inside, quadratic outside;
- weighted quadratic barrier: the same with activation weights.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..dynamics.model import RobotModel
from .residuals import Residual


@dataclasses.dataclass(frozen=True)
class CostStack:
    """Ordered named residual terms (static). ``terminal=True``: no control argument."""

    names: tuple[str, ...]
    residuals: tuple[Residual, ...]
    terminal: bool = False

    def __post_init__(self):
        if len(self.names) != len(self.residuals) or len(set(self.names)) != len(self.names):
            raise ValueError("cost terms need unique names, one per residual")
        if self.terminal and any(r.uses_control for r in self.residuals):
            raise ValueError("a terminal cost cannot have a residual of the control")

    def dims(self, model: RobotModel) -> list[int]:
        return [r.dim(model) for r in self.residuals]

    def dim(self, model: RobotModel) -> int:
        return sum(self.dims(model))

    def slices(self, model: RobotModel) -> dict[str, slice]:
        out, start = {}, 0
        for name, d in zip(self.names, self.dims(model)):
            out[name] = slice(start, start + d)
            start += d
        return out

    def _u(self, model, x, u):
        return jnp.zeros(model.nu, x.dtype) if u is None else u

    def _shared(self, refs, compute):
        """Per contact model of the stack's contact-force terms: ``compute(first term, its
        ref)``, evaluated once (the forces or their Jacobians; see costs.residuals.contact)."""
        out = {}
        for n, r in zip(self.names, self.residuals):
            if r.needs_contacts and r.contacts not in out:
                out[r.contacts] = compute(r, refs[n])
        return out

    def __call__(self, model: RobotModel, x, u, refs=None):
        if self.terminal:  # called as terminal_residual(model, x, refs)
            u, refs = None, u
        uu = self._u(model, x, u)
        if not self.residuals:
            return jnp.zeros(0, x.dtype)
        forces = self._shared(refs, lambda r, ref: r.forces(model, x, uu, ref))
        return jnp.concatenate([r.from_forces(refs[n], forces[r.contacts]) if r.needs_contacts else r(model, x, uu, refs[n])
                                for n, r in zip(self.names, self.residuals)])

    def jacobians(self, model: RobotModel, x, u, refs=None):
        """(r, Rx, Ru) of the stacked residual; terminal stacks return (r, Rx)."""
        if self.terminal:
            u, refs = None, u
        uu = self._u(model, x, u)
        shared = self._shared(refs, lambda r, ref: r.force_jacobians(model, x, uu, ref))
        parts = [r.from_force_jacobians(refs[n], *shared[r.contacts]) if r.needs_contacts
                 else r.jacobians(model, x, uu, refs[n]) for n, r in zip(self.names, self.residuals)]
        if parts:
            r = jnp.concatenate([p[0] for p in parts])
            Rx = jnp.concatenate([p[1] for p in parts], axis=0)
            Ru = jnp.concatenate([p[2] for p in parts], axis=0)
        else:
            r, Rx, Ru = jnp.zeros(0, x.dtype), jnp.zeros((0, model.ndx), x.dtype), jnp.zeros((0, model.nu), x.dtype)
        return (r, Rx) if self.terminal else (r, Rx, Ru)


@dataclasses.dataclass
class TermValues:
    """Numeric data of one term at one node (numpy): weight, activation, reference."""

    weight: float
    ref: np.ndarray
    act_weights: np.ndarray | None = None  # default ones
    lb: np.ndarray | None = None  # default 0 (quadratic)
    ub: np.ndarray | None = None


def node_arrays(model: RobotModel, stack: CostStack, values: dict[str, TermValues]):
    """(refs dict, weights, lb, ub) numpy arrays of one node; missing terms are off (w = 0)."""
    refs, w, lb, ub = {}, [], [], []
    for name, res in zip(stack.names, stack.residuals):
        d, n_ref = res.dim(model), res.ref_size(model)
        tv = values.get(name)
        if tv is None:
            refs[name] = res.neutral_ref(model)
            w.append(np.zeros(d))
            lb.append(np.zeros(d))
            ub.append(np.zeros(d))
            continue
        ref = np.asarray(tv.ref, float).reshape(n_ref)
        refs[name] = ref
        act = np.ones(d) if tv.act_weights is None else np.asarray(tv.act_weights, float).reshape(d)
        w.append(tv.weight * act)
        lb.append(np.zeros(d) if tv.lb is None else np.asarray(tv.lb, float).reshape(d))
        ub.append(np.zeros(d) if tv.ub is None else np.asarray(tv.ub, float).reshape(d))
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)  # noqa: E731
    return refs, cat(w), cat(lb), cat(ub)

