"""Full float32 precision for the matrix products of our traced programs.

On NVIDIA GPUs since Ampere (A100, H100), JAX computes a float32 ``dot`` with TensorFloat-32
by default (``jax.lax.Precision.DEFAULT``: inputs rounded to a 10-bit mantissa, ≈ 5e-4
relative error), which suits neural networks and breaks a trajectory optimizer: the dynamics'
rollouts keep defects of that size, so a float32 solve never meets its feasibility check
(measured: 0 of 1024 tracking problems converged on an H100, all of them on the CPU). The
functions that trace the solver and the dynamics run under :func:`full_float32`, which asks
for true float32 products (``"highest"``) in the code it traces, and only there: the user's
own global setting is left alone. float64 products and the CPU are unaffected (both already
compute in full precision).
"""

from __future__ import annotations

import functools

import jax

PRECISION = "highest"  # jax.lax.Precision.HIGHEST: float32 inputs, float32 products and sums


def full_float32(fn):
    """``fn`` traced under ``jax.default_matmul_precision("highest")`` (a trace-time setting)."""

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with jax.default_matmul_precision(PRECISION):
            return fn(*args, **kwargs)

    return wrapped
