"""Will a solve fit in memory? An estimate from the shapes alone, checked before compiling.

A horizon or a batch too large for the device must be refused with its numbers before
anything is traced or compiled (issue 19), not end in an allocator crash minutes into a
compile. The estimate counts the arrays one solver iteration holds for each node of each
problem, in the problem's dtype:

- the linearization: Fx (ndx^2), Fu (ndx nu), lx, lu, lxx (ndx^2), luu (nu^2), lxu (ndx nu),
  the defects fs (ndx);
- the backward pass: K (nu ndx), k (nu), Vxx (ndx^2), Vx (ndx), the box-QP's Quu factor (nu^2);
- the trajectories: the iterate and the trial (nx + nu each), one trial per step length with
  the parallel line search;

times :data:`WORKSPACE_FACTOR` for XLA's temporaries (the compiled loops keep a few node-sized
buffers alive beside these). It is an estimate, within a small factor: its job is to catch a
typo (a 10^7-node horizon, a batch of 10^6) before the work starts.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from .._validate import InsufficientMemoryError

#: Multiplier of the counted arrays for XLA's temporaries (see the module docstring).
WORKSPACE_FACTOR = 3.0


@dataclasses.dataclass(frozen=True)
class MemoryEstimate:
    """Bytes a solve needs (``needed``) against what the device has free (``available``;
    None when unknown), with the numbers it came from."""

    needed: int
    available: int | None
    nodes: int
    batch: int
    per_node: int
    device: str

    @property
    def fits(self) -> bool:
        return self.available is None or self.needed <= self.available

    def message(self) -> str:
        return (f"the solve needs about {_gb(self.needed)} ({self.batch:,} problem(s) x {self.nodes:,} nodes x "
                f"{_kb(self.per_node)} a node), more than the {_gb(self.available)} available on {self.device}; "
                "shorten the horizon (a larger dt_s or a shorter mission), or solve the batch in parts")


def _gb(n) -> str:
    return "? GB" if n is None else f"{n / 1e9:.3g} GB"


def _kb(n) -> str:
    return f"{n / 1e3:.3g} kB"


def bytes_per_node(nx: int, ndx: int, nu: int, itemsize: int, trials: int = 1) -> int:
    """Bytes one node of one problem holds during an iteration (the module docstring's count)."""
    floats = (2 * ndx * ndx + 2 * ndx * nu + ndx + nu + nu * nu + 1  # linearization (+ cost)
              + ndx  # defects
              + nu * ndx + nu + ndx * ndx + ndx + nu * nu  # backward pass
              + (1 + trials) * (nx + nu))  # iterate + trials
    return int(WORKSPACE_FACTOR * floats * itemsize)


def available_bytes(device=None) -> tuple[int | None, str]:
    """(free bytes, a name) of a JAX device (default the first): an accelerator's allocator
    limit minus its use, or the host's ``MemAvailable`` for a CPU (None if unknown)."""
    import jax

    device = jax.devices()[0] if device is None else device
    name = f"{device.platform}:{device.id}"
    if device.platform != "cpu":
        try:
            stats = device.memory_stats() or {}
        except Exception:  # noqa: BLE001  (a backend without statistics)
            stats = {}
        if "bytes_limit" in stats:
            return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0)), name
        return None, name
    return _host_available(), "this machine (CPU)"


def _host_available() -> int | None:
    override = os.environ.get("BORINOT_MEMORY_LIMIT_BYTES")  # tests, and users who share a machine
    if override:
        return int(float(override))
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def estimate(nodes: int, nx: int, ndx: int, nu: int, dtype, batch: int = 1, trials: int = 1,
             device=None) -> MemoryEstimate:
    """The :class:`MemoryEstimate` of a solve of ``batch`` problems of ``nodes`` running nodes."""
    per_node = bytes_per_node(nx, ndx, nu, np.dtype(dtype).itemsize, trials)
    available, name = available_bytes(device)
    return MemoryEstimate(per_node * (nodes + 1) * batch, available, nodes, batch, per_node, name)


__all__ = ["InsufficientMemoryError", "MemoryEstimate", "check_fits", "estimate"]


def check_fits(problem, solver, batch: int = 1, device=None) -> MemoryEstimate:
    """Raise :class:`InsufficientMemoryError` (with the numbers) if a solve of ``problem``
    (batched: its leaves' leading axis is the batch) would not fit; else the estimate."""
    import jax

    from .fddp import LineSearch

    nodes, nu = problem.u_lb.shape[-2:]
    nx = problem.x0.shape[-1]
    x = jax.ShapeDtypeStruct((nx,), problem.x0.dtype)
    ndx = jax.eval_shape(lambda x: problem.dynamics.difference(x, x), x).shape[-1]  # no computation
    trials = solver.n_alphas if solver.line_search is LineSearch.PARALLEL else 1
    est = estimate(int(nodes), int(nx), int(ndx), int(nu), problem.x0.dtype, batch, trials, device)
    if not est.fits:
        raise InsufficientMemoryError(est.message())
    return est
