"""The FDDP rollout as one GPU kernel (Pallas on Triton): every node, every step length, every
problem of a batch in one launch, one GPU thread per (problem, step length).

Why: on a GPU the ``lax.scan`` form of :func:`~borinot_jax.solvers._forward.forward_pass`
launches ≈ 34 small kernels per node (concatenations, 6×6 GEMMs, reductions: XLA makes each
the root of its own kernel), 3 µs each: 26 ms for the 255-node mission on an H100, three
quarters of an iteration once the backward pass is one kernel (benchmarks/RESULTS.md, "The
backward pass as one kernel"), while the arithmetic of a node is a few thousand flops.

How: the node's step (gap shift, feedback, clamp, dynamics step) is traced once and written
out as straight-line scalar code (:mod:`borinot_jax._scalar_program`: ≈ 4 000 lane operations
for the Borinot step, constants folded). Each value is a *lane* vector of ``lanes_per_program``
problems, so every operation is elementwise and lane t of every value is one problem: no
tile shapes, no reductions, no cross-thread traffic. A program walks the N nodes in a loop
with the state in registers. The step lengths of a parallel line search and the problems of a
``vmap`` become lanes too (``jax.custom_batching.custom_vmap``: a vmap over the rollout widens
the lanes instead of adding a grid of one-problem programs).

``backend="xla"`` runs the same scalar code as XLA ops on (L,) lane vectors inside a
``lax.scan`` instead (``RolloutKernel.LANES``): no custom call, every op elementwise on one
shape for XLA's fusion passes.

Measured (benchmarks/RESULTS.md, "The rollout as scalar code"): the Triton kernel of the
Borinot step did not finish compiling in 4.6 minutes on an H200 (``bench_rollout.py`` times
the compile against the program's size); on a CPU both forms are slower than the scan.

Equal to the scan form to rounding (tests/test_rollout_fused.py). On a host without a GPU it
runs in Pallas's interpreter (correct, slow: for tests). Not differentiable (a custom call):
the solver refuses it with ``unrolled``; gradients through a solve use the implicit adjoint.
Needs a dynamics step without loops or linear-algebra primitives (the rigid-body step, the
contact step with its impact map: its KKT solve is written out; Euclidean dynamics): otherwise
a ``NotImplementedError`` at trace time names the primitive.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from .._scalar_program import Lane, scalar_program
from ._riccati_fused import _pow2

#: lanes (problems × step lengths) per program when the caller names none; a program is
#: ``max(1, lanes // 32)`` warps (one thread per lane)
DEFAULT_LANES_PER_PROGRAM = 32
#: how the scalar code runs: ``"triton"`` the Pallas kernel; ``"xla"`` the same code as XLA ops
#: on (L,) lane arrays in a ``lax.scan`` over the nodes (no custom call: XLA fuses it)
BACKENDS = ("triton", "xla")


def _pack(leaves, lead: int, dtype):
    """(L, *lead_dims, *shape) leaves -> one (*lead_dims, F, L) array of dtype (F: the sizes summed)."""
    parts = [jnp.reshape(leaf, leaf.shape[: 1 + lead] + (-1,)).astype(dtype) for leaf in leaves]
    packed = jnp.concatenate(parts, axis=-1) if len(parts) > 1 else parts[0]
    return jnp.moveaxis(packed, 0, -1)


def _unpack(values, layout):
    """Lane values (a list of F) -> one object array per (shape, dtype) of layout."""
    out, i = [], 0
    for shape, dtype in layout:
        n = math.prod(shape)
        arr = np.empty(n, object)
        for j in range(n):
            v = values[i + j]
            if np.dtype(dtype) == np.bool_:
                v = v != 0
            elif v.dtype != dtype:
                v = v.astype(dtype)
            arr[j] = Lane(v)
        out.append(arr.reshape(shape))
        i += n
    return out


def _lane_value(x, lanes, dtype):
    return x.v.astype(dtype) if isinstance(x, Lane) else jnp.full((lanes,), x, dtype)


def _node_step(run, lanes, dtype, x, node_values, node_layout, lane_values, lane_layout):
    """One node of the scalar code: x (a sequence of nx lane arrays) and the node's and the
    lane's input values -> (x_next, x_try, u_try), each a tuple of lane arrays of dtype."""
    x_obj = np.empty(len(x), object)
    for i, v in enumerate(x):
        x_obj[i] = Lane(v)
    outs = run(lanes, x_obj, *_unpack(node_values, node_layout), *_unpack(lane_values, lane_layout))
    return tuple(tuple(_lane_value(v, lanes, dtype) for v in out) for out in outs)


def _kernel(run, node_layout, lane_layout, nx, nu, BL, node_ref, lane_ref, x0_ref, xtry_ref, utry_ref, xlast_ref):
    from jax.experimental import pallas as pl

    N, F, _ = node_ref.shape
    P = lane_ref.shape[0]
    dtype = x0_ref.dtype
    lanes = pl.ds(pl.program_id(0) * BL, BL)

    def node(n, x):
        x_next, x_try, u_try = _node_step(run, BL, dtype, x, [node_ref[n, f, lanes] for f in range(F)], node_layout,
                                          [lane_ref[p, lanes] for p in range(P)], lane_layout)
        for i in range(nx):
            xtry_ref[n, i, lanes] = x_try[i]
        for i in range(nu):
            utry_ref[n, i, lanes] = u_try[i]
        return x_next

    x_last = jax.lax.fori_loop(0, N, node, tuple(x0_ref[i, lanes] for i in range(nx)))
    for i in range(nx):
        xlast_ref[i, lanes] = x_last[i]


def _xla_rollout(run, node_layout, lane_layout, nx, node_packed, lane_packed, x0_packed, unroll=1):
    """The same scalar code as plain XLA ops on (L,) arrays inside a ``lax.scan`` over the
    nodes (``unroll`` nodes per compiled loop iteration): every op elementwise on one shape, so
    XLA may fuse a node into few kernels."""
    F, L = node_packed.shape[1:]

    def body(x, feats):
        # the per-lane inputs are sliced inside the body: one loop operand (P, L), not P of them
        x_next, x_try, u_try = _node_step(run, L, x0_packed.dtype, x, [feats[f] for f in range(F)], node_layout,
                                          [lane_packed[p] for p in range(len(lane_packed))], lane_layout)
        # one (nx + nu, L) row per node: the scan writes it with one dynamic-update-slice, where
        # a tuple of nx + nu rows was one kernel each (25 of the 31 kernels of the Borinot node)
        return x_next, jnp.stack(x_try + u_try)

    x_last, rows = jax.lax.scan(body, tuple(x0_packed[i] for i in range(nx)), node_packed, unroll=unroll)
    return rows[:, :nx], rows[:, nx:], jnp.stack(x_last)


def rollout_lanes(node_fn, x0, node_inputs, lane_inputs, *, backend: str = "triton", interpret: bool | None = None,
                  lanes_per_program: int | None = None, unroll: int = 1):
    """Roll ``x_{n+1}, x_try_n, u_try_n = node_fn(x_n, *node_inputs[n], *lane_inputs)`` out
    over n = 0..N-1 for L independent lanes, as one kernel.

    Args:
      node_fn: a pure function of (x (nx,), *node leaves, *lane leaves) -> (x_next (nx,),
        x_try (nx,), u_try (nu,)); traced once to scalar code (static).
      x0: (L, nx) the initial state of each lane.
      node_inputs: per-node leaves, each (L, N, *shape).
      lane_inputs: per-lane leaves, each (L, *shape) (robot parameters, step lengths).
      backend: one of :data:`BACKENDS` (static).
      interpret: Pallas's interpreter (default: when tracing for the CPU).
      lanes_per_program: lanes per Triton program (a power of two; default
        :data:`DEFAULT_LANES_PER_PROGRAM`, fewer when L is smaller).
      unroll: nodes per iteration of the ``"xla"`` backend's compiled loop (static; the
        Triton kernel's node loop is its own).

    Returns:
      x_try (L, N, nx), u_try (L, N, nu), x_last (L, nx).
    """
    from jax.experimental import pallas as pl

    from .._cpu import tracing_for_cpu

    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if interpret is None:
        interpret = tracing_for_cpu()
    L, nx = x0.shape
    dtype = x0.dtype
    N = node_inputs[0].shape[1]
    node_layout = [(leaf.shape[2:], leaf.dtype) for leaf in node_inputs]
    lane_layout = [(leaf.shape[1:], leaf.dtype) for leaf in lane_inputs]
    S = jax.ShapeDtypeStruct
    run = scalar_program(node_fn, S((nx,), dtype), *[S(s, d) for s, d in node_layout],
                         *[S(s, d) for s, d in lane_layout])
    nu = run.out_avals[2].shape[0]
    BL = min(_pow2(lanes_per_program or DEFAULT_LANES_PER_PROGRAM), _pow2(L))
    if backend == "xla":  # no programs: the lanes are the arrays' length
        BL = 1
    L_pad = -(-L // BL) * BL

    def pad_lanes(a):  # copies of lane 0: the padded lanes compute something finite, then are dropped
        return jnp.concatenate([a, jnp.broadcast_to(a[:1], (L_pad - L,) + a.shape[1:])], axis=0) if L_pad > L else a

    node_packed = _pack([pad_lanes(a) for a in node_inputs], 1, dtype)  # (N, F, L_pad)
    lane_packed = (_pack([pad_lanes(a) for a in lane_inputs], 0, dtype) if lane_inputs
                   else jnp.zeros((1, L_pad), dtype))  # (P, L_pad)
    x0_packed = jnp.moveaxis(pad_lanes(x0), 0, -1)  # (nx, L_pad)
    out_shape = (S((N, nx, L_pad), dtype), S((N, nu, L_pad), dtype), S((nx, L_pad), dtype))
    kw = {}
    if not interpret:
        from jax.experimental.pallas import triton as pl_triton

        kw["compiler_params"] = pl_triton.CompilerParams(num_warps=max(1, BL // 32))
    if backend == "xla":
        x_try, u_try, x_last = _xla_rollout(run, node_layout, lane_layout, nx, node_packed, lane_packed, x0_packed,
                                            unroll)
        return (jnp.moveaxis(x_try, -1, 0), jnp.moveaxis(u_try, -1, 0), jnp.moveaxis(x_last, -1, 0))
    x_try, u_try, x_last = pl.pallas_call(
        lambda *refs: _kernel(run, node_layout, lane_layout, nx, nu, BL, *refs), out_shape=out_shape,
        grid=(L_pad // BL,), interpret=interpret, name="fddp_rollout", **kw)(node_packed, lane_packed, x0_packed)
    return (jnp.moveaxis(x_try, -1, 0)[:L], jnp.moveaxis(u_try, -1, 0)[:L], jnp.moveaxis(x_last, -1, 0)[:L])


def batched_rollout(node_fn, *, backend: str = "triton", interpret: bool | None = None,
                    lanes_per_program: int | None = None, unroll: int = 1):
    """``rollout(x0, node_inputs, lane_inputs)`` for one lane (x0 (nx,), node leaves (N, ...),
    lane leaves (...)) whose ``vmap`` widens the kernel's lanes (any nesting of vmaps: the
    batch and the step lengths) instead of launching a program per element."""

    def call(x0, node_inputs, lane_inputs):
        return rollout_lanes(node_fn, x0, node_inputs, lane_inputs, backend=backend, interpret=interpret,
                             lanes_per_program=lanes_per_program, unroll=unroll)

    @jax.custom_batching.custom_vmap
    def lanes(x0, node_inputs, lane_inputs):  # every leaf with a leading lane dimension
        return call(x0, node_inputs, lane_inputs)

    @lanes.def_vmap
    def _(axis_size, in_batched, x0, node_inputs, lane_inputs):
        args = (x0, node_inputs, lane_inputs)
        flat, tree = jax.tree_util.tree_flatten(args)
        flags = jax.tree_util.tree_leaves(in_batched)

        def merge(a, batched):  # (axis, L, ...) -> (axis * L, ...)
            a = a if batched else jnp.broadcast_to(a, (axis_size,) + a.shape)
            return jnp.reshape(a, (axis_size * a.shape[1],) + a.shape[2:])

        merged = jax.tree_util.tree_unflatten(tree, [merge(a, b) for a, b in zip(flat, flags)])
        outs = lanes(*merged)
        split = [jnp.reshape(o, (axis_size, o.shape[0] // axis_size) + o.shape[1:]) for o in outs]
        return tuple(split), (True,) * len(split)

    def rollout(x0, node_inputs, lane_inputs):
        outs = lanes(x0[None], tuple(a[None] for a in node_inputs), tuple(a[None] for a in lane_inputs))
        return tuple(o[0] for o in outs)

    return rollout
