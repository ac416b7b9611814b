"""The solver's host-driven programs, exported once per structure and reloaded without tracing.

:func:`~borinot_jax.solvers.solve_with_progress` drives three compiled programs from the host:
``init`` (the loop state from a warm start), ``step`` (one iteration) and ``finish`` (the
:class:`~borinot_jax.solvers.Solution`). Tracing and lowering them costs seconds on every new
process even when XLA's persistent cache holds the compiled code (≈ 3 s tracing + 1.5 s
lowering for a 255-node Borinot mission on this project's CPU). A :class:`ProgramStore` keeps
each program as a serialized :mod:`jax.export` artifact, so a later process deserializes it and
goes straight to XLA (whose persistent cache then supplies the executable).

The key of an entry is everything the program depends on: the jax and jaxlib versions, the
backend, the float64 flag, a digest of borinot_jax's own source files, the pytree structure of
the arguments (with their static fields: cost stacks, dynamics, solver settings, robot
topology) and every leaf's shape and dtype. It does not cover the source of callables of your
own passed as static fields (a custom residual function): use a store only with the library's
residuals, or clear it when you change such code. Entries are written atomically; an entry
that cannot be read is rebuilt.

Programs take and return flat tuples of arrays; the argument and result structures are stored
beside them (pickled treedefs), so nothing is traced to call a loaded program.

**Executables.** Beside each exported program the store keeps its compiled executable for this
host (``jax.experimental.serialize_executable``; the file name adds a digest of the backend, the
device kind and count, ``XLA_FLAGS`` and, on CPU, the processor's model and feature flags). A
warm start then deserializes the executable directly, skipping the export's lowering, XLA's
cache key (a hash of the whole module) and its decompression: the 255-node step program loads
in ≈ 0.8 s instead of ≈ 1.0 s on this project's CPU. The portable export stays the source of
truth: another host, other flags or an unreadable executable file fall back to it. Two limits
of XLA:CPU (jaxlib 0.10.2) decide which executables are written: only one compiled in this
process (a copy of an executable read from XLA's cache loads but lacks its kernels), and only
for a program without custom calls (LAPACK's kernels, e.g. ``pinv`` in the hover controls, are
bound to their routines while lowering, which a loaded executable skips: running it faults).

**Families.** A store also remembers, per *family* (everything a program depends on except
the cost's residual slots: :func:`family_key`), the slot sets it has programs for. A mission
whose slots are a subset of a remembered set can be compiled with the missing slots at zero
weight (``compile_mission(..., extra_slots=...)``, exactly the same optimisation problem) and
load that program instead of compiling its own: :func:`borinot_jax.missions.compile_for_store`.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import pickle
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .._atomic import atomic_file
from . import fddp

_FORMAT = 1
_EXECUTABLE_FORMAT = 1


def _initial_state(problem, solver, xs, us):
    return fddp.initial_state(problem, solver, xs, us, False)


# The host-driven loop's programs: (problem, solver, xs, us) -> state; (problem, solver, state)
# -> state; (problem, solver, state) -> Solution.
_FUNCTIONS = {"init": _initial_state, "step": fddp.step, "finish": fddp.finish}


@functools.cache
def source_digest() -> str:
    """sha256 of borinot_jax's Python source (a code change invalidates every entry)."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _shape_dtype(a) -> jax.ShapeDtypeStruct:
    """Shape and dtype of a leaf: an array, a ShapeDtypeStruct or a Python number."""
    if hasattr(a, "shape") and hasattr(a, "dtype"):
        return jax.ShapeDtypeStruct(tuple(a.shape), a.dtype)
    return jax.ShapeDtypeStruct(np.shape(a), jnp.result_type(a))


def _key(name: str, args) -> str:
    import jaxlib

    leaves, treedef = jax.tree.flatten(args)
    h = hashlib.sha256()
    for part in (
        f"format={_FORMAT}", name, jax.__version__, jaxlib.__version__, jax.default_backend(),
        str(jax.config.jax_enable_x64), source_digest(), str(treedef),
        *(f"{s.shape}:{s.dtype}" for s in map(_shape_dtype, leaves)),
    ):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


@functools.cache
def host_fingerprint() -> str:
    """A digest of what a compiled executable depends on beyond its program: backend, device
    kind and count, ``XLA_FLAGS`` and, on CPU, the processor's model name and feature flags
    (an executable built for other CPU features could fault)."""
    parts = [jax.default_backend(), jax.devices()[0].device_kind, str(jax.device_count()),
             os.environ.get("XLA_FLAGS", "")]
    if jax.default_backend() == "cpu":
        try:
            info = Path("/proc/cpuinfo").read_text()
        except OSError:
            import platform

            info = platform.processor() + platform.machine()
        lines = info.splitlines()
        parts += [next((ln for ln in lines if ln.startswith(k)), "") for k in ("model name", "flags", "Features")]
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]


def family_key(problem, solver, xs_init, us_init) -> str:
    """The key of everything the solver programs depend on except the cost's residual slots
    (robot topology, integrator, horizon, dtype, solver settings, versions, source)."""
    return _key("family", (problem.replace(cost=None), solver, xs_init, us_init))


class ProgramStore:
    """A folder of exported solver programs (see the module docstring)."""

    def __init__(self, directory: str | Path, executables: bool = True):
        """``executables=False``: exported programs only (no executable files read or written)."""
        self.directory = Path(directory)
        self.executables = executables
        self.loaded: list[str] = []  # names of the programs read from the store (for reports)
        self.exported: list[str] = []  # names of the programs traced and written
        #: names of the loaded programs that came from this host's executable files (a subset of loaded)
        self.from_executables: list[str] = []

    def program(self, name: str, fn: Callable, args: tuple) -> Program:
        """``fn`` compiled for ``args``' structure: read from the store, or traced, exported and stored."""
        key = _key(name, args)
        executable_path = self.directory / f"{name}-{key}-{host_fingerprint()}.xlaexe"
        program = self._read_executable(executable_path) if self.executables else None
        if program is not None:
            self.loaded.append(name)
            self.from_executables.append(name)
            return program
        path = self.directory / f"{name}-{key}.jaxprog"
        entry = self._read(path)
        if entry is None:
            leaves, in_tree = jax.tree.flatten(args)
            out_trees = []

            def flat(*flat_args):
                out = fn(*jax.tree.unflatten(in_tree, flat_args))
                leaves_out, tree = jax.tree.flatten(out)
                out_trees.append(tree)  # recorded while export traces: no second trace
                return tuple(leaves_out)

            exported = jax.export.export(jax.jit(flat))(*map(_shape_dtype, leaves))
            out_tree = out_trees[0]
            self._write(path, exported.serialize(), out_tree)
            self.exported.append(name)
        else:
            exported, out_tree = entry
            self.loaded.append(name)
        program = Program.from_exported(exported, out_tree)
        if self.executables and program.serializable and "stablehlo.custom_call" not in exported.mlir_module():
            self._write_executable(executable_path, program)
        return program

    # -- families: the slot sets stored per family key ---------------------------------------

    def _family_path(self, family: str) -> Path:
        return self.directory / "families" / f"{family}.json"

    def family_members(self, family: str) -> list[tuple[frozenset[str], frozenset[str]]]:
        """The (running, terminal) slot sets this store has programs for, in this family
        (an unreadable index reads as empty: it only costs a compile)."""
        try:
            entries = json.loads(self._family_path(family).read_text())
            return [(frozenset(e["running"]), frozenset(e["terminal"])) for e in entries]
        except Exception:
            return []

    def smallest_superset(self, family: str, running, terminal) -> tuple[frozenset[str], frozenset[str]] | None:
        """The remembered slot sets of ``family`` with the fewest slots that contain
        ``running`` and ``terminal``; None when there is none."""
        running, terminal = frozenset(running), frozenset(terminal)
        cands = [m for m in self.family_members(family) if running <= m[0] and terminal <= m[1]]
        return min(cands, key=lambda m: (len(m[0]) + len(m[1]), sorted(m[0]), sorted(m[1])), default=None)

    def add_family_member(self, family: str, running, terminal) -> None:
        """Remember that this store holds programs for these slot sets (an atomic rewrite;
        best effort: an index that cannot be written only costs later missions a compile)."""
        member = (frozenset(running), frozenset(terminal))
        members = self.family_members(family)
        if member in members:
            return
        members.append(member)
        text = json.dumps([{"running": sorted(r), "terminal": sorted(t)} for r, t in members], indent=1)
        try:
            self._atomic_write(self._family_path(family), text.encode())
        except OSError:
            pass

    # -- files ---------------------------------------------------------------------------------

    def _read(self, path: Path):
        try:
            blob = path.read_bytes()
            data = pickle.loads(blob)
            if data.get("format") != _FORMAT:
                return None
            return jax.export.deserialize(data["program"]), data["out_tree"]
        except Exception:  # absent, truncated or from another version: rebuild it
            return None

    def _read_executable(self, path: Path) -> Program | None:
        try:
            data = pickle.loads(path.read_bytes())
            if data.get("format") != _EXECUTABLE_FORMAT:
                return None
            from jax.experimental import serialize_executable

            compiled = serialize_executable.deserialize_and_load(data["executable"], data["in_tree"],
                                                                 data["compiled_out_tree"])
            return Program(compiled, _structs_of_pairs(data["in_avals"]), data["out_tree"],
                           _structs_of_pairs(data["out_avals"]))
        except Exception:  # absent, truncated, from another jaxlib: the export is the fallback
            return None

    def _write_executable(self, path: Path, program: Program) -> None:
        """Best effort: a backend that cannot serialize, or a full disk, only costs later loads time."""
        try:
            from jax.experimental import serialize_executable

            blob, in_tree, compiled_out_tree = serialize_executable.serialize(program._compiled)
            self._atomic_write(path, pickle.dumps({
                "format": _EXECUTABLE_FORMAT, "executable": blob, "in_tree": in_tree,
                "compiled_out_tree": compiled_out_tree, "out_tree": program.out_tree,
                "in_avals": [(s.shape, s.dtype.str) for s in program._in],
                "out_avals": [(s.shape, s.dtype.str) for s in jax.tree.leaves(program.out_shapes)],
            }))
        except Exception:
            pass


    def _write(self, path: Path, program: bytearray, out_tree) -> None:
        self._atomic_write(path, pickle.dumps({"format": _FORMAT, "program": bytes(program), "out_tree": out_tree}))

    @staticmethod
    def _atomic_write(path: Path, blob: bytes) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_file(path) as f:
            f.write(blob)


def _structs(avals) -> list[jax.ShapeDtypeStruct]:
    """ShapeDtypeStructs of abstract values (anything with a shape and a dtype)."""
    return [jax.ShapeDtypeStruct(tuple(a.shape), a.dtype) for a in avals]


def _structs_of_pairs(pairs) -> list[jax.ShapeDtypeStruct]:
    """ShapeDtypeStructs from stored (shape, dtype string) pairs."""
    return [jax.ShapeDtypeStruct(tuple(shape), np.dtype(dtype)) for shape, dtype in pairs]


class Program:
    """A compiled program of flat arrays: call it with the original (pytree) arguments."""

    def __init__(self, compiled, in_structs, out_tree, out_structs):
        self._compiled = compiled
        self._in = list(in_structs)
        #: compiled here, not read from XLA's cache or from an executable file (see from_exported)
        self.serializable = False
        self.out_tree = out_tree
        #: the result's structure with ShapeDtypeStruct leaves (no tracing needed)
        self.out_shapes = jax.tree.unflatten(out_tree, list(out_structs))

    @classmethod
    def from_exported(cls, exported, out_tree) -> Program:
        """Compile an exported program now (XLA's persistent cache supplies it when warm), not at
        the first call."""
        in_structs = _structs(exported.in_avals)
        hits = []

        def on_event(event, **_):
            if event == "/jax/compilation_cache/cache_hits":
                hits.append(event)

        jax.monitoring.register_event_listener(on_event)
        try:
            compiled = jax.jit(exported.call).trace(*in_structs).lower().compile()
        finally:
            jax.monitoring.unregister_event_listener(on_event)
        program = cls(compiled, in_structs, out_tree, _structs(exported.out_avals))
        # XLA:CPU (jaxlib 0.10.2) cannot re-serialize an executable it read from its persistent
        # cache: the copy loads but lacks its kernels ("Function ..._kernel not found" when run).
        program.serializable = not hits
        return program

    def __call__(self, *args):
        leaves = [jnp.asarray(x, s.dtype) for x, s in zip(jax.tree.leaves(args), self._in, strict=True)]
        return jax.tree.unflatten(self.out_tree, self._compiled(*leaves))


def host_programs(problem, solver, xs_init, us_init, store: ProgramStore | None):
    """(init, step, finish) compiled for this problem structure; from ``store`` when given.

    Without a store the programs are traced and compiled as usual (``jax.jit(...).lower().compile()``).
    """
    fns = _FUNCTIONS
    if store is None:
        init = jax.jit(fns["init"]).lower(problem, solver, xs_init, us_init).compile()
        state = jax.eval_shape(fns["init"], problem, solver, xs_init, us_init)
        step = jax.jit(fns["step"], donate_argnums=(2,)).lower(problem, solver, state).compile()
        finish = jax.jit(fns["finish"]).lower(problem, solver, state).compile()
        return init, step, finish
    init = store.program("init", fns["init"], (problem, solver, xs_init, us_init))
    state = init.out_shapes
    step = store.program("step", fns["step"], (problem, solver, state))
    finish = store.program("finish", fns["finish"], (problem, solver, state))
    return init, step, finish
