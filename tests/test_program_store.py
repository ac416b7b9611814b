"""The solver program store (solvers/programs.py): exported programs reload without tracing
and give the traced programs' results exactly; this host's executables load first, are
written only when safe, and fall back to the export."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from borinot_jax import solvers
from borinot_jax.solvers.programs import ProgramStore

from .test_solver_lqr import pendulum_problem, tracking_residual, with_cost

TRACES = [0]


def counting_residual(p, x, u, refs):
    """tracking_residual, counting how often it is traced (Python runs only while tracing)."""
    TRACES[0] += 1
    return tracking_residual(p, x, u, refs)


def problem():
    return with_cost(pendulum_problem(), residual=counting_residual)


def run(pb, solver, store):
    xs, us = solvers.default_guess(pb)
    return solvers.solve_with_progress(pb, solver, xs, us, store=store).solution


def test_stored_programs_reload_without_tracing_and_match_the_traced_ones(tmp_path):
    pb, solver = problem(), solvers.BoxFDDP(max_iter=60)
    plain = run(pb, solver, None)

    first = ProgramStore(tmp_path)
    exported = run(pb, solver, first)
    assert first.exported == ["init", "step", "finish"] and not first.loaded

    jax.clear_caches()  # as in a new process
    before = TRACES[0]
    second = ProgramStore(tmp_path)
    loaded = run(pb.replace(x0=jnp.array([0.2, -0.1])), solver, second)  # new data, same structure
    assert second.loaded == ["init", "step", "finish"] and not second.exported
    assert TRACES[0] == before, "a stored program was traced again"

    for sol in (exported, run(pb, solver, second)):
        assert int(sol.iterations) == int(plain.iterations) and int(sol.status) == int(plain.status)
        np.testing.assert_array_equal(sol.xs, plain.xs)
        np.testing.assert_array_equal(sol.us, plain.us)
        assert float(sol.cost) == float(plain.cost)
    assert not np.allclose(loaded.xs[0], plain.xs[0])  # the new x0 was used


def test_another_structure_is_another_entry_and_a_damaged_entry_is_rebuilt(tmp_path):
    pb = problem()
    store = ProgramStore(tmp_path)
    run(pb, solvers.BoxFDDP(max_iter=60), store)
    run(pb, solvers.BoxFDDP(max_iter=61), store)  # max_iter is static: other programs
    assert store.exported == ["init", "step", "finish"] * 2
    assert len(list(tmp_path.glob("*.jaxprog"))) == 6

    for step in [*tmp_path.glob("step-*.jaxprog"), *tmp_path.glob("step-*.xlaexe")]:
        step.write_bytes(step.read_bytes()[:100])  # truncated, as by a crash of another writer
    again = ProgramStore(tmp_path)
    sol = run(pb, solvers.BoxFDDP(max_iter=60), again)
    assert again.loaded == ["init", "finish"] and again.exported == ["step"]
    plain = run(pb, solvers.BoxFDDP(max_iter=60), None)
    assert int(sol.iterations) == int(plain.iterations) and float(sol.cost) == float(plain.cost)


def test_no_executable_is_written_for_a_program_with_custom_calls(tmp_path):
    """LAPACK's kernels (here the LU of jnp.linalg.solve) are bound while lowering, which a
    loaded executable skips: such programs always go through the export."""
    store = ProgramStore(tmp_path)
    A, b = jnp.array([[2.0, 1.0], [1.0, 3.0]]), jnp.array([1.0, 2.0])
    lu = store.program("lu", lambda A, b: jnp.linalg.solve(A, b), (A, b))
    plain = store.program("plain", lambda A, b: A @ b, (A, b))
    np.testing.assert_allclose(lu(A, b), np.linalg.solve(np.asarray(A), np.asarray(b)), rtol=1e-14)
    np.testing.assert_array_equal(plain(A, b), np.asarray(A) @ np.asarray(b))
    assert [f.name.split("-")[0] for f in tmp_path.glob("*.xlaexe")] == ["plain"]


_PROCESS = textwrap.dedent("""
    import json, sys
    from borinot_jax._cpu import configure_cpu_process
    configure_cpu_process()
    import jax, jax.numpy as jnp
    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_compilation_cache_dir", sys.argv[1])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    from borinot_jax.solvers.programs import ProgramStore
    store = ProgramStore(sys.argv[2])
    fn = lambda x: jnp.cumsum(jnp.sin(x))[:, None] * jnp.ones((7, 3))
    x = jnp.linspace(0.0, 1.0, 7)
    f = store.program("f", fn, (x,))
    print(json.dumps({"value": f(x).tolist(), "plain": jax.jit(fn)(x).tolist(),
                      "loaded": store.loaded, "from_executables": store.from_executables}))
""")


def test_executables_load_first_fall_back_to_the_export_and_are_never_copied_from_xlas_cache(tmp_path):
    """New processes, as the CLI's: (1) compiles, writes the export, XLA's cache entry and the
    executable; (2) loads the executable; (3) with the executable damaged, loads the export and
    compiles from XLA's cache, and must not serialize that (jaxlib 0.10.2's XLA:CPU: a copy of
    an executable read from its persistent cache loads but lacks its kernels); (4) likewise.
    Every process gets the plain jit's numbers."""
    xla, store = tmp_path / "xla", tmp_path / "store"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))

    def process():
        out = subprocess.run([sys.executable, "-c", _PROCESS, str(xla), str(store)], env=env,
                             capture_output=True, text=True, timeout=240)
        assert out.returncode == 0, out.stderr[-3000:]
        result = json.loads(out.stdout.strip().splitlines()[-1])
        assert result["value"] == result["plain"]
        return result

    first = process()
    assert first["loaded"] == [] and len(list(store.glob("*.xlaexe"))) == 1
    second = process()
    assert second["from_executables"] == ["f"]
    for exe in store.glob("*.xlaexe"):
        exe.write_bytes(b"damaged")
    third = process()
    assert third["loaded"] == ["f"] and third["from_executables"] == []
    exes = [f.read_bytes() for f in store.glob("*.xlaexe")]
    assert exes == [b"damaged"], "an executable read from XLA's cache was serialized"
    for exe in store.glob("*.xlaexe"):
        exe.unlink()
    fourth = process()
    assert fourth["from_executables"] == [] and not list(store.glob("*.xlaexe"))
    assert first["value"] == second["value"] == third["value"] == fourth["value"]
