"""Box-FDDP and friends, in JAX: jitted, batched (vmap / sharding) and differentiable."""

from ._results import IterationLog, Solution, Status
from ..costs.derivatives import Hessian
from ._riccati import BackwardKernel, NodeLoop
from ._forward import RolloutKernel
from .fddp import DDP, FDDP, GPU_LOOP_FORM, BoxDDP, BoxFDDP, LineSearch, UnconstrainedFDDP
from .progress import ITERATION_HEADER, IterationRecord, ProgressSolution, solve_with_progress
from .solve import BatchSchedule, ImplicitAdjoint, UnrolledAdjoint, default_guess, solve, solve_batch, stack_problems

__all__ = [
    "BackwardKernel", "BatchSchedule", "DDP", "FDDP", "GPU_LOOP_FORM", "ITERATION_HEADER", "BoxDDP", "BoxFDDP", "Hessian",
    "ImplicitAdjoint", "IterationLog", "IterationRecord",
    "LineSearch", "NodeLoop", "ProgressSolution", "RolloutKernel", "Solution", "Status", "UnconstrainedFDDP",
    "UnrolledAdjoint", "default_guess", "solve", "solve_batch", "solve_with_progress", "stack_problems",
]
