"""The cost of a problem: residuals x activations x weights, per-node data, derivatives.

- :mod:`.residuals`: the residual kinds (value and tangent-space Jacobians).
- :mod:`.stack`: named terms stacked into one residual vector; numpy-side per-node values.
- :mod:`.activation`: the (weighted) quadratic / quadratic-barrier activation.
- :mod:`.cost`: :class:`Cost` (per-node :class:`CostData` + static stacks) and its value.
- :mod:`.derivatives`: gradients and Gauss-Newton / exact Hessians of a :class:`Cost`.
"""

from .activation import activation
from .cost import Cost, CostData, Manifold, node_cost, terminal_cost, total_cost
from .derivatives import CostDerivatives, Hessian, cost_derivatives
from .residuals import KINDS, Residual
from .stack import CostStack, TermValues, node_arrays

__all__ = [
    "KINDS",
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
    "node_arrays",
    "node_cost",
    "terminal_cost",
    "total_cost",
]
