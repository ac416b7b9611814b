"""Batched solves that do not wait for their slowest member: a pool of solver slots.

A ``vmap`` of the solver's while loop runs every element for as many iterations as the
slowest one needs (a tracking batch: a median of ≈ 10 iterations, a slowest of 118), and
costs the whole batch's width at every one of them. Here a fixed number ``width`` of slots
iterates until one of them stops (or ``chunk`` iterations have run); then, inside the same
compiled program, every slot whose element stopped writes that element's :class:`Solution`
into the output and takes the next element of the queue. The host only reads how many slots
are still busy, once per such round. Once the queue is empty the finished slots would idle
while the last elements iterate at the pool's full width; with ``shrink`` = s the busy slots
then move into a pool s times narrower whenever they fit in one (1024 slots -> 256 -> 64 ...
-> 1), so the tail of slow elements costs a narrow batch's iteration, not the widest one's. An element runs exactly the iterations of its own solve (``fddp.initial_state``,
``fddp.step`` while ``fddp.is_running``, ``fddp.finish``, as :func:`fddp.run`), so its
status, iteration count and result are those of solving it alone
(tests/test_solver_lqr.py::test_batched_equals_unbatched: to 1e-12 in float64).

One program is compiled per (structure, batch size, width, chunk), so each narrower width
of a shrinking pool is one more compile; the batch is not
differentiable through this path (use ``solve_batch(..., schedule="fused")`` under
``jax.grad``; ``"auto"`` picks it whenever the inputs are traced).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from .._struct import struct
from ._results import Solution
from .fddp import FDDP, SolverState, finish, initial_state, is_running, step


@struct
class _Pool:
    """The slots' solver states (leading ``width``), which element each slot holds (-1: none),
    the next element of the queue, and the results so far (leading B)."""

    state: SolverState
    element: jax.Array
    next: jax.Array
    out: Solution


def _over_slots(width: int):
    """How a per-slot function maps over ``width`` slots: ``vmap``, or for a single slot the
    function itself on the squeezed arguments (a vmapped ``lax.cond`` computes both branches:
    measured 30 % slower per iteration on one slot)."""
    if width > 1:
        return jax.vmap

    def single(f):
        def run(*args):
            return jax.tree_util.tree_map(lambda a: a[None], f(*jax.tree_util.tree_map(lambda a: a[0], args)))

        return run

    return single


def _take(tree, idx):
    return jax.tree_util.tree_map(lambda a: a[idx], tree)


def _select(mask, a_tree, b_tree):
    def sel(a, b):
        return jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - 1)), a, b)

    return jax.tree_util.tree_map(sel, a_tree, b_tree)


@functools.partial(jax.jit, static_argnames=("width", "is_feasible"))
def _empty_pool(problems, solver: FDDP, xs, us, width: int, is_feasible: bool) -> _Pool:
    B = xs.shape[0]
    idx = jnp.zeros(width, jnp.int32)
    state = jax.vmap(lambda p, x, u: initial_state(p, solver, x, u, is_feasible))(_take(problems, idx), xs[idx], us[idx])
    sol = jax.eval_shape(lambda p, s: jax.vmap(lambda p, s: finish(p, solver, s))(p, s), _take(problems, idx[:1]),
                         _take(state, idx[:1]))
    out = jax.tree_util.tree_map(lambda a: jnp.zeros((B,) + a.shape[1:], a.dtype), sol)
    return _Pool(state, jnp.full(width, -1, jnp.int32), jnp.asarray(0, jnp.int32), out)


@functools.partial(jax.jit, static_argnames=("chunk", "is_feasible"), donate_argnames=("pool",))
def _advance(problems, solver: FDDP, xs, us, pool: _Pool, chunk: int, is_feasible: bool):
    """Collect the stopped slots' results, refill the free slots from the queue, then iterate
    every busy slot until one of them stops or ``chunk`` iterations have run (a vmapped
    iteration computes every slot, so a stopped slot waiting for the others would be
    wasted work). Returns (pool, busy slots, next queue index)."""
    B = xs.shape[0]
    element, state = pool.element, pool.state
    slots = _over_slots(element.shape[0])
    held = element >= 0
    stopped = held & ~slots(lambda s: is_running(solver, s))(state)
    slot_problems = _take(problems, jnp.maximum(element, 0))

    def collect(out):
        done = slots(lambda p, s: finish(p, solver, s))(slot_problems, state)
        target = jnp.where(stopped, element, B)  # out of range: dropped
        return jax.tree_util.tree_map(lambda o, d: o.at[target].set(d, mode="drop"), out, done)

    out = jax.lax.cond(jnp.any(stopped), collect, lambda out: out, pool.out)

    free = stopped | ~held
    q = pool.next + jnp.cumsum(free) - 1
    takes = free & (q < B)
    element = jnp.where(takes, q, jnp.where(stopped, -1, element))
    nxt = pool.next + jnp.sum(takes)
    slot_problems = _take(problems, jnp.maximum(element, 0))

    def refill(state):
        qc = jnp.clip(q, 0, B - 1)
        fresh = slots(lambda p, x, u: initial_state(p, solver, x, u, is_feasible))(slot_problems, xs[qc], us[qc])
        return _select(takes, fresh, state)

    state = jax.lax.cond(jnp.any(takes), refill, lambda s: s, state)
    busy = element >= 0

    def one(p, s, b):
        return jax.lax.cond(b & is_running(solver, s), lambda s: step(p, solver, s), lambda s: s, s)

    def iterating(carry):  # until a busy slot stops (it is refilled at once) or chunk iterations
        i, s = carry
        running = slots(lambda s: is_running(solver, s))(s) & busy
        return (i < chunk) & jnp.any(busy) & jnp.all(running == busy)

    def iteration(carry):
        i, s = carry
        return i + 1, slots(one)(slot_problems, s, busy)

    _, state = jax.lax.while_loop(iterating, iteration, (jnp.asarray(0), state))
    return _Pool(state, element, nxt, out), jnp.sum(busy), nxt


@functools.partial(jax.jit, static_argnames=("width",), donate_argnames=("pool",))
def _compact(pool: _Pool, width: int) -> _Pool:
    """The same pool in ``width`` slots: the slots that hold an element first (in their order),
    then idle ones; the caller guarantees every held slot fits."""
    order = jnp.argsort(pool.element < 0, stable=True)[:width]
    return _Pool(_take(pool.state, order), pool.element[order], pool.next, pool.out)


def narrower_width(width: int, busy: int, shrink: int) -> int:
    """The narrowest of width, width // shrink, width // shrink**2, ... (at least 1) that the
    ``busy`` slots fit in with room to spare by the factor ``shrink`` at each step (a pool
    moves only when its busy slots fill at most 1/shrink of the next width up)."""
    while width > 1 and busy <= width // shrink:
        width = max(1, width // shrink)
    return width


def solve_pool(problems, solver: FDDP, xs, us, *, width: int, chunk: int | None = None,
               is_feasible: bool = False, shrink: int | None = None) -> Solution:
    """Solve a batch (leading B on every leaf of ``problems``, ``xs`` (B, N+1, nx), ``us``
    (B, N, nu)) in a pool of ``width`` slots, at most ``chunk`` iterations (default
    ``solver.max_iter``) between two looks of the host. ``shrink`` (an integer >= 2, default
    None: never): once the queue is empty, move the busy slots into a pool ``shrink`` times
    narrower whenever they fit (see the module's docstring)."""
    B = xs.shape[0]
    chunk = max(1, solver.max_iter if chunk is None else int(chunk))  # a round always makes progress
    width = max(1, min(int(width), B))
    if shrink is not None and (isinstance(shrink, bool) or not isinstance(shrink, int) or shrink < 2):
        raise ValueError(f"shrink: expected an integer >= 2 (or None: the pool keeps its width), got {shrink!r}")
    pool = _empty_pool(problems, solver, xs, us, width, is_feasible)
    while True:
        pool, busy, nxt = _advance(problems, solver, xs, us, pool, chunk, is_feasible)
        busy, nxt = int(busy), int(nxt)
        if busy == 0 and nxt >= B:
            return pool.out
        if shrink and nxt >= B:
            narrower = narrower_width(width, busy, shrink)
            if narrower < width:
                pool, width = _compact(pool, narrower), narrower
