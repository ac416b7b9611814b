"""Residual costs: residuals x activations x weights, stacked per node."""

from .assemble import assemble_problem
from .residuals import KINDS, Residual
from .stack import CostStack, TermValues, node_arrays

__all__ = ["KINDS", "assemble_problem", "CostStack", "Residual", "TermValues", "node_arrays"]
