"""The cost of a problem: residuals x activations x weights, per-node data, derivatives.

- :mod:`.residuals`: the residual kinds, one class per kind (value, Jacobians, sizes, file
  reader, docs), found by a registry.
- :mod:`.stack`: named terms stacked into one residual vector; numpy-side per-node values.
- :mod:`.activation`: the (weighted) quadratic / quadratic-barrier activation.
- :mod:`.cost`: :class:`Cost` (per-node :class:`CostData` + static stacks) and its value.
- :mod:`.derivatives`: gradients and Gauss-Newton / exact Hessians of a :class:`Cost`.
"""

from .._lazy import lazy_exports

# Public names and their submodules, imported on first use: the residual kinds' readers
# (mission validation) need no JAX.
_EXPORTS = {
    "Cost": "cost",
    "CostData": "cost",
    "CostDerivatives": "derivatives",
    "CostStack": "stack",
    "Hessian": "derivatives",
    "KINDS": "residuals",
    "Manifold": "cost",
    "REGISTRY": "residuals",
    "Residual": "residuals",
    "TermValues": "stack",
    "activation": "activation",
    "cost_derivatives": "derivatives",
    "make_residual": "residuals",
    "node_arrays": "stack",
    "node_cost": "cost",
    "residual_class": "residuals",
    "terminal_cost": "cost",
    "total_cost": "cost",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = sorted(_EXPORTS)
