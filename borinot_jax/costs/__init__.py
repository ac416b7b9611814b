"""The cost of a problem: residuals x activations x weights, per-node data, derivatives.

- :mod:`.residuals`: the residual kinds, one class per kind (value, Jacobians, sizes, file
  reader, docs), found by a registry.
- :mod:`.stack`: named terms stacked into one residual vector; numpy-side per-node values.
- :mod:`.activation`: the (weighted) quadratic / quadratic-barrier activation.
- :mod:`.cost`: :class:`Cost` (per-node :class:`CostData` + static stacks) and its value.
- :mod:`.derivatives`: gradients and Gauss-Newton / exact Hessians of a :class:`Cost`.
"""

from .activation import activation
from .cost import Cost, CostData, Manifold, node_cost, terminal_cost, total_cost
from .derivatives import CostDerivatives, Hessian, cost_derivatives
from .residuals import KINDS, REGISTRY, Residual, make_residual, residual_class
from .stack import CostStack, TermValues, node_arrays

__all__ = [
    "KINDS",
    "REGISTRY",
    "Cost",
    "CostData",
    "CostDerivatives",
    "CostStack",
    "Hessian",
    "Manifold",
    "Residual",
    "TermValues",
    "activation",
    "cost_derivatives",
    "make_residual",
    "node_arrays",
    "node_cost",
    "residual_class",
    "terminal_cost",
    "total_cost",
]
