"""The solver program store (solvers/programs.py): exported programs reload without tracing
and give the traced programs' results exactly."""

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

    for step in tmp_path.glob("step-*.jaxprog"):
        step.write_bytes(step.read_bytes()[:100])  # truncated, as by a crash of another writer
    again = ProgramStore(tmp_path)
    sol = run(pb, solvers.BoxFDDP(max_iter=60), again)
    assert again.loaded == ["init", "finish"] and again.exported == ["step"]
    plain = run(pb, solvers.BoxFDDP(max_iter=60), None)
    assert int(sol.iterations) == int(plain.iterations) and float(sol.cost) == float(plain.cost)
