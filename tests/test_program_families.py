"""Missions share compiled solvers through the program store's families
(``missions.compile_for_store``): a mission whose cost slots are a subset of a stored
program's is compiled with the missing slots at zero weight and loads that program, and it
takes exactly the iterates it takes with its own program."""

import json

import numpy as np
import pytest

from borinot_jax import solvers
from borinot_jax.missions import compile_for_store, compile_mission, load_mission_file, mission_slots, program_max_iter
from borinot_jax.missions.compile import make_solver
from borinot_jax.solvers.programs import ProgramStore, family_key

pytestmark = pytest.mark.timeout(600)

MISSION = """
name: {name}
robot: borinot
dt_s: 0.02
initial_state: {{}}
defaults:
  reg_state: {{kind: state, weight: 0.1, ref: initial}}
  reg_control: {{kind: control, weight: 0.01, ref: hover}}
stages:
  - {{name: go, duration_s: 0.6, kind: navigation}}
  - name: hold
    duration_s: 0.3
    kind: task
    costs:
      base_placement: {{kind: frame_placement, frame: borinot__base_link, weight: 500, position_m: [0.3, 0, 0.2]}}
{extra}solver: {{max_iter: {max_iter}}}
"""
TAIL = "      tail_down: {kind: joint_position, weight: 100}\n"


def spec(tmp_path, name, extra="", max_iter=100):
    path = tmp_path / f"{name}.yaml"
    path.write_text(MISSION.format(name=name, extra=extra, max_iter=max_iter))
    return load_mission_file(path)


def solve(mission, solver, store):
    return solvers.solve_with_progress(mission.problem, solver, mission.xs_init, mission.us_init,
                                       max_iter=mission.spec.max_iter, store=store).solution


def test_a_mission_with_fewer_terms_loads_the_larger_missions_program_and_takes_the_same_iterates(tmp_path):
    full, fewer = spec(tmp_path, "full", TAIL, max_iter=100), spec(tmp_path, "fewer", max_iter=80)
    assert mission_slots(fewer)[0] < mission_slots(full)[0]  # one joint_position slot less
    solver = make_solver(fewer, program_max_iter(fewer.max_iter))
    assert solver == make_solver(full, program_max_iter(full.max_iter))  # limits 80 and 100: one program

    store = ProgramStore(tmp_path / "store")
    solve(compile_for_store(full, solver, store), solver, store)
    assert store.exported == ["hover_controls", "init", "step", "finish"]

    again = ProgramStore(tmp_path / "store")  # a new process
    shared = compile_for_store(fewer, solver, again)
    assert shared.problem.cost.residual.names == compile_mission(full).problem.cost.residual.names
    sol = solve(shared, solver, again)
    assert again.loaded == ["hover_controls", "init", "step", "finish"] and again.exported == []

    own = compile_mission(fewer)  # its own, smaller program, compiled without a store
    assert own.problem.cost.residual.names != shared.problem.cost.residual.names
    ref = solve(own, solver, None)
    assert int(sol.status) == int(ref.status) == solvers.Status.CONVERGED
    assert int(sol.iterations) == int(ref.iterations)
    np.testing.assert_allclose(float(sol.cost), float(ref.cost), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(sol.us), np.asarray(ref.us), rtol=0, atol=1e-9)
    n = int(sol.iterations)
    np.testing.assert_allclose(np.asarray(sol.log.cost)[:n], np.asarray(ref.log.cost)[:n], rtol=1e-12)


def test_families_pick_the_smallest_superset_and_survive_a_damaged_index(tmp_path):
    full, fewer = spec(tmp_path, "full", TAIL), spec(tmp_path, "fewer")
    solver = make_solver(full, program_max_iter(full.max_iter))
    store = ProgramStore(tmp_path / "store")
    m = compile_for_store(fewer, solver, store)  # nothing stored: its own slots
    family = family_key(m.problem, solver, m.xs_init, m.us_init)
    assert store.family_members(family) == [tuple(frozenset(s) for s in mission_slots(fewer))]
    compile_for_store(full, solver, store)  # not a subset of 'fewer': its own slots, remembered too
    assert len(store.family_members(family)) == 2
    picked = store.smallest_superset(family, *mission_slots(fewer))
    assert picked == tuple(frozenset(s) for s in mission_slots(fewer))  # the exact match, not the larger one
    assert store.smallest_superset(family, {"frame_rotation@borinot__base_link#0"}, set()) is None

    other = solver.replace(box=False)
    assert family_key(m.problem, other, m.xs_init, m.us_init) != family  # solver settings are part of it

    path = store.directory / "families" / f"{family}.json"
    path.write_text("{not json")
    assert store.family_members(family) == []  # unreadable: only costs a compile
    compile_for_store(fewer, solver, store)
    assert json.loads(path.read_text())  # rewritten


def test_program_max_iter_buckets():
    limits = (1, 100, 101, 200, 300, 301, 10_000)
    assert [program_max_iter(n) for n in limits] == [100, 100, 300, 300, 300, 1000, 10_000]


def test_an_index_that_cannot_be_written_costs_nothing_but_a_compile(tmp_path):
    blocked = tmp_path / "store"
    blocked.mkdir()
    (blocked / "families").write_text("a file where the index folder should be")
    store = ProgramStore(blocked)
    store.add_family_member("f", {"state#0"}, set())  # no exception
    assert store.family_members("f") == [] and store.smallest_superset("f", {"state#0"}, set()) is None
