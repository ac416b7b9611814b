"""Run a JAX function as straight-line scalar code over "lanes": the body of a GPU kernel.

Why: a GPU kernel written in Pallas on Triton needs power-of-two tile shapes, and our
dynamics step works on (3,), (6, 6), (nv,) ... arrays: none of them a legal tile. Writing the
whole step out in scalars instead — every array element a separate value — makes every
operation elementwise, and a *lane* vector of shape (BL,) (BL a power of two) can then carry
BL independent problems at once: lane t of every value belongs to problem t, one GPU thread
each, with no reduction or cross-thread traffic anywhere. (Batched small dynamics on a GPU
want exactly that layout.)

What: :func:`scalar_program` traces ``fn`` once to a jaxpr and returns a callable that
evaluates it over numpy *object arrays*: an array of the jaxpr's shape whose elements are
either numpy scalars (known constants) or :class:`Lane` values (one jax array of shape (BL,)
each). Structural primitives (slice, reshape, broadcast, concatenate, transpose, iota, ...)
only move elements, so they cost nothing in the emitted code; arithmetic is emitted one
element at a time through the primitive itself (``prim.bind``: the same semantics as the
original, float32 or float64). Constants fold: an operation on constants is computed in
numpy, and structural zeros and ones vanish (x * 0 = 0, x * 1 = x, x + 0 = x; so the one-hot
matrices and zero blocks the vector code builds cost nothing). A ``dot_general`` becomes
its multiply-adds, a ``cond`` on a lane value evaluates every branch and selects per lane.

Exactness: the result equals ``fn`` to rounding (sums are taken in another order; the kernel
compiler may contract a multiply and an add into one FMA). One deliberate difference:
``x * 0`` is 0 even when x is inf or NaN (a structural zero is exact).

Not supported (a clear ``NotImplementedError`` naming the primitive, at trace time): loops
(``while``, ``scan``), linear-algebra primitives (``lu``, ``cholesky``, ...), gathers and
dynamic indexing with traced indices.
"""

from __future__ import annotations

import math
from typing import Callable

import jax
import jax.extend as jex
import jax.numpy as jnp
import numpy as np

__all__ = ["Lane", "scalar_program", "op_count"]


class Lane:
    """One scalar per lane: a jax array of shape (BL,) (inside a kernel: a Triton tensor)."""

    __slots__ = ("v",)

    def __init__(self, v):
        self.v = v


def _is_lane(x) -> bool:
    return isinstance(x, Lane)


class _Emitter:
    """Emits lane operations for one evaluation; counts them (op_count)."""

    def __init__(self, lanes: int | None):
        self.lanes = lanes  # BL; None: count only (values are placeholders)
        self.ops = 0

    def bind(self, prim, args, params, dtypes_in) -> Lane:
        self.ops += 1
        if self.lanes is None:
            return Lane(None)
        vals = [a.v if _is_lane(a) else jnp.full((self.lanes,), a, dt) for a, dt in zip(args, dtypes_in)]
        return Lane(prim.bind(*vals, **params))


# numpy forms of elementwise primitives, for constant folding
_NUMPY = {
    "add": np.add, "sub": np.subtract, "mul": np.multiply, "div": np.divide, "neg": np.negative,
    "max": np.maximum, "min": np.minimum, "abs": np.abs, "sign": np.sign, "sqrt": np.sqrt,
    "rsqrt": lambda x: 1 / np.sqrt(x), "exp": np.exp, "log": np.log, "sin": np.sin, "cos": np.cos,
    "tan": np.tan, "atan2": np.arctan2, "atan": np.arctan, "asin": np.arcsin, "acos": np.arccos,
    "tanh": np.tanh, "floor": np.floor, "ceil": np.ceil, "log1p": np.log1p, "expm1": np.expm1,
    "lt": np.less, "le": np.less_equal, "gt": np.greater, "ge": np.greater_equal, "eq": np.equal,
    "ne": np.not_equal, "and": np.logical_and, "or": np.logical_or, "not": np.logical_not,
    "square": np.square, "copy": lambda x: x, "copy_p": lambda x: x, "stop_gradient": lambda x: x, "is_finite": np.isfinite,
    "logistic": lambda x: 1 / (1 + np.exp(-x)), "pow": np.power, "exp2": np.exp2,
}
_REDUCTIONS = {"reduce_sum": jax.lax.add_p, "reduce_max": jax.lax.max_p, "reduce_min": jax.lax.min_p,
               "reduce_prod": jax.lax.mul_p, "reduce_or": jax.lax.or_p, "reduce_and": jax.lax.and_p}
_ELEMENTWISE = set(_NUMPY) | {"integer_pow", "convert_element_type", "select_n", "clamp", "erf", "cbrt", "round"}


def _const(value, dtype):
    return np.asarray(value, dtype=dtype)[()]


def _zero_like(dtype):
    return np.zeros((), dtype)[()]


def _fold(name, args, params, out_dtype):
    """The constant result of an elementwise op, or None when it needs emitting."""
    lanes = [_is_lane(a) for a in args]
    if not any(lanes):
        if name == "integer_pow":
            return _const(np.power(args[0], params["y"]), out_dtype)
        if name == "convert_element_type":
            return _const(args[0], out_dtype)
        if name == "select_n":
            return _const(args[1 + int(args[0])], out_dtype)
        if name == "clamp":
            return _const(np.minimum(np.maximum(args[1], args[0]), args[2]), out_dtype)
        if name in _NUMPY:
            with np.errstate(all="ignore"):
                return _const(_NUMPY[name](*args), out_dtype)
        return None
    # identities with a constant operand (structural zeros and ones)
    if name == "mul":
        a, b = args
        for c, other in ((a, b), (b, a)):
            if not _is_lane(c):
                if c == 0:
                    return _zero_like(out_dtype)
                if c == 1:
                    return other
    elif name == "add":
        a, b = args
        if not _is_lane(a) and a == 0:
            return b
        if not _is_lane(b) and b == 0:
            return a
    elif name == "sub":
        a, b = args
        if not _is_lane(b) and b == 0:
            return a
    elif name == "div":
        if not _is_lane(args[1]) and args[1] == 1:
            return args[0]
    elif name == "select_n":
        if not _is_lane(args[0]):
            return args[1 + int(args[0])]
        if all(a is args[1] for a in args[2:]):
            return args[1]
    elif name == "stop_gradient" or (name in ("copy", "copy_p") and len(args) == 1):
        return args[0]
    elif name == "convert_element_type" and args[0].v is not None:
        if args[0].v.dtype == out_dtype:
            return args[0]
    elif name == "integer_pow" and params["y"] == 1:
        return args[0]
    return None


class _Evaluator:
    def __init__(self, emitter: _Emitter):
        self.em = emitter

    # -- elementwise ---------------------------------------------------------------------------
    def scalar(self, prim, args, params, dtypes_in, out_dtype):
        folded = _fold(prim.name, args, params, out_dtype)
        if folded is not None:
            return folded
        return self.em.bind(prim, args, params, dtypes_in)

    def elementwise(self, eqn, ins):
        out = eqn.outvars[0].aval
        shape = out.shape
        ins = [np.broadcast_to(a, shape) if a.shape != shape else a for a in ins]
        dtypes = [v.aval.dtype for v in eqn.invars]
        res = np.empty(shape, object)
        for idx in np.ndindex(*shape):
            res[idx] = self.scalar(eqn.primitive, [a[idx] for a in ins], eqn.params, dtypes, out.dtype)
        return [res]

    def add(self, a, b, dtype):
        return self.scalar(jax.lax.add_p, [a, b], {}, [dtype, dtype], dtype)

    def mul(self, a, b, dtype):
        return self.scalar(jax.lax.mul_p, [a, b], {}, [dtype, dtype], dtype)

    def reduce(self, eqn, x, prim):
        axes = tuple(eqn.params["axes"])
        dtype = eqn.outvars[0].aval.dtype
        keep = [i for i in range(x.ndim) if i not in axes]
        xt = x.transpose(keep + list(axes)).reshape([x.shape[i] for i in keep] + [-1])
        res = np.empty(xt.shape[:-1], object)
        for idx in np.ndindex(*res.shape):
            terms = list(xt[idx])
            acc = terms[0] if terms else _zero_like(dtype)
            for t in terms[1:]:
                acc = self.scalar(prim, [acc, t], {}, [dtype, dtype], dtype)
            res[idx] = acc
        return [res]

    def dot_general(self, eqn, lhs, rhs):
        (lc, rc), (lb, rb) = eqn.params["dimension_numbers"]
        dtype = eqn.outvars[0].aval.dtype
        lf = [i for i in range(lhs.ndim) if i not in lc and i not in lb]
        rf = [i for i in range(rhs.ndim) if i not in rc and i not in rb]
        nb = math.prod(lhs.shape[i] for i in lb)
        nk = math.prod(lhs.shape[i] for i in lc)
        L = lhs.transpose(list(lb) + lf + list(lc)).reshape(nb, -1, nk)
        R = rhs.transpose(list(rb) + list(rc) + rf).reshape(nb, nk, -1)
        out = np.empty((nb, L.shape[1], R.shape[2]), object)
        for b, i, j in np.ndindex(*out.shape):
            acc = _zero_like(dtype)
            for k in range(nk):
                acc = self.add(acc, self.mul(L[b, i, k], R[b, k, j], dtype), dtype)
            out[b, i, j] = acc
        shape = eqn.outvars[0].aval.shape
        return [out.reshape(shape)]

    # -- structure -----------------------------------------------------------------------------
    def structural(self, eqn, ins):
        name, p = eqn.primitive.name, eqn.params
        out_aval = eqn.outvars[0].aval
        if name == "broadcast_in_dim":
            x = ins[0]
            dims = p["broadcast_dimensions"]
            shape = [1] * len(out_aval.shape)
            for src, d in enumerate(dims):
                shape[d] = x.shape[src]
            return [np.broadcast_to(x.reshape(shape), out_aval.shape)]
        if name == "reshape":
            return [ins[0].reshape(out_aval.shape)]
        if name == "squeeze":
            return [ins[0].reshape(out_aval.shape)]
        if name == "expand_dims":
            return [ins[0].reshape(out_aval.shape)]
        if name == "transpose":
            return [ins[0].transpose(p["permutation"])]
        if name == "slice":
            strides = p["strides"] or (1,) * len(p["start_indices"])
            sl = tuple(slice(s, e, st) for s, e, st in zip(p["start_indices"], p["limit_indices"], strides))
            return [ins[0][sl]]
        if name == "concatenate":
            return [np.concatenate(ins, axis=p["dimension"])]
        if name == "stack":
            return [np.stack(ins, axis=p["axis"])]
        if name == "unstack":
            return [np.moveaxis(ins[0], p["axis"], 0)[i] for i in range(len(eqn.outvars))]
        if name == "split":
            cuts = np.cumsum(p["sizes"])[:-1]
            return list(np.split(ins[0], cuts, axis=p["axis"]))
        if name == "rev":
            return [np.flip(ins[0], axis=tuple(p["dimensions"]))]
        if name == "iota":
            shape, d = tuple(p["shape"]), p["dimension"]
            ramp = np.arange(shape[d], dtype=p["dtype"]).reshape([-1 if i == d else 1 for i in range(len(shape))])
            return [self.constant(np.broadcast_to(ramp, shape))]
        if name == "pad":
            x, value = ins
            out = np.empty(out_aval.shape, object)
            out[...] = value[()]
            lo_hi_int = p["padding_config"]
            if any(i != 0 for _, _, i in lo_hi_int) or any(lo < 0 or hi < 0 for lo, hi, _ in lo_hi_int):
                raise NotImplementedError("pad with interior or negative padding")
            out[tuple(slice(lo, lo + n) for (lo, _, _), n in zip(lo_hi_int, x.shape))] = x
            return [out]
        if name in ("dynamic_slice", "dynamic_update_slice"):
            first = 1 if name == "dynamic_slice" else 2
            starts = [self.static_index(i, name) for i in ins[first:]]
            x = ins[0]
            starts = [min(max(s, 0), dim - size) for s, dim, size in
                      zip(starts, x.shape, (p["slice_sizes"] if name == "dynamic_slice" else ins[1].shape))]
            if name == "dynamic_slice":
                return [x[tuple(slice(s, s + n) for s, n in zip(starts, p["slice_sizes"]))]]
            out = x.copy()
            out[tuple(slice(s, s + n) for s, n in zip(starts, ins[1].shape))] = ins[1]
            return [out]
        return None

    def static_index(self, a, where):
        v = a[()] if a.shape == () else None
        if v is None or _is_lane(v):
            raise NotImplementedError(f"{where} with a traced index")
        return int(v)

    def constant(self, value):
        value = np.asarray(value)
        out = np.empty(value.shape, object)
        for idx in np.ndindex(*value.shape):
            out[idx] = value[idx][()]
        return out

    # -- calls and branches ----------------------------------------------------------------------
    def call(self, closed, ins):
        return self.run(closed.jaxpr, [self.constant(c) for c in closed.consts], ins)

    def cond(self, eqn, ins):
        index, *ops = ins
        branches = eqn.params["branches"]
        i = index[()]
        if not _is_lane(i):
            return self.call(branches[int(i)], ops)
        outs = [self.call(b, ops) for b in branches]
        itype = eqn.invars[0].aval.dtype
        res = []
        for k, var in enumerate(eqn.outvars):
            dtype = var.aval.dtype
            acc = outs[0][k]
            for b in range(1, len(branches)):
                sel = self.scalar(jax.lax.eq_p, [i, _const(b, itype)], {}, [itype, itype], np.dtype(bool))
                chosen = np.empty(var.aval.shape, object)
                for idx in np.ndindex(*var.aval.shape):
                    chosen[idx] = self.scalar(jax.lax.select_n_p, [sel, acc[idx], outs[b][k][idx]], {},
                                              [np.dtype(bool), dtype, dtype], dtype)
                acc = chosen
            res.append(acc)
        return res

    _CALL_PARAMS = ("jaxpr", "call_jaxpr", "fun_jaxpr")

    def run(self, jaxpr, consts, args):
        env = {}

        def read(v):
            if isinstance(v, jex.core.Literal):
                return self.constant(v.val)
            return env[v]

        for var, val in zip(jaxpr.constvars, consts):
            env[var] = val
        for var, val in zip(jaxpr.invars, args):
            env[var] = val
        for eqn in jaxpr.eqns:
            ins = [read(v) for v in eqn.invars]
            name = eqn.primitive.name
            if name in _ELEMENTWISE:
                outs = self.elementwise(eqn, ins)
            elif name == "dot_general":
                outs = self.dot_general(eqn, *ins)
            elif name in _REDUCTIONS:
                outs = self.reduce(eqn, ins[0], _REDUCTIONS[name])
            elif name == "cond":
                outs = self.cond(eqn, ins)
            elif any(k in eqn.params for k in self._CALL_PARAMS):
                closed = next(eqn.params[k] for k in self._CALL_PARAMS if k in eqn.params)
                if isinstance(closed, jex.core.Jaxpr):
                    closed = jex.core.ClosedJaxpr(closed, ())
                outs = self.call(closed, ins[: len(closed.jaxpr.invars)])
            else:
                outs = self.structural(eqn, ins)
                if outs is None:
                    raise NotImplementedError(
                        f"scalar_program: primitive {name!r} is not supported (loops, linear-algebra "
                        "primitives, gathers and traced indices are not)")
            for var, val in zip(eqn.outvars, outs):
                env[var] = val
        return [read(v) for v in jaxpr.outvars]


def scalar_program(fn: Callable, *example_args) -> Callable:
    """Trace ``fn`` at the shapes of ``example_args`` (arrays or ShapeDtypeStructs, a flat
    list: no pytrees) and return ``run(lanes, *object_arrays) -> list of object arrays``.

    ``run``'s inputs: one numpy object array per argument, of that argument's shape, whose
    elements are :class:`Lane` values (a jax array of shape (lanes,)) or numpy scalars
    (constants); outputs: the same for each output of ``fn`` (elements may be constants).
    ``lanes=None`` counts the emitted operations without building any (see :func:`op_count`).
    ``run.out_avals``: the shapes and dtypes of ``fn``'s outputs.
    """
    closed = jax.make_jaxpr(fn)(*example_args)

    def run(lanes, *args):
        ev = _Evaluator(_Emitter(lanes))
        outs = ev.run(closed.jaxpr, [ev.constant(c) for c in closed.consts], list(args))
        run.ops = ev.em.ops
        return outs

    run.out_avals = closed.out_avals
    return run


def op_count(fn: Callable, *example_args) -> int:
    """Lane operations ``fn`` emits once its constants are folded (every input a lane value)."""
    run = scalar_program(fn, *example_args)
    ins = []
    for a in example_args:
        x = np.empty(np.shape(a), object)
        for idx in np.ndindex(*x.shape):
            x[idx] = Lane(None)
        ins.append(x)
    run(None, *ins)
    return run.ops
