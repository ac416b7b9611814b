"""The random campaign's hard cases (benchmarks/campaign.py, issue 19), kept as mission files in
``tests/regression_missions/`` and solved again by both solvers on every CI run.

Each file is a campaign mission exactly as the generator wrote it (its first line names the seed
and index; ``python benchmarks/campaign.py --seed S ...`` redraws it). The promise checked is the
campaign's target, not a stored number: where Crocoddyl's ``SolverBoxFDDP`` converges from the
mission's warm start, ours converges too, to Crocoddyl's cost or lower (relative 1e-6), with a
feasible trajectory; where Crocoddyl does not, ours says so or converges honestly (the final
check: defects and bounds). ``campaign_s1_00002`` is the false convergence the campaign found
(ours "converged" at J = 642.6 under a regularization of 1e6 where Crocoddyl reaches 9.756);
``campaign_s100_00042`` the re-check's cycle that fix first had (at the optimum the undamped
line search accepts nothing, the damped stop holds again: re-checked until max_iter, where
Crocoddyl converges in 57 iterations to the same cost). Its damped stops sit at reg 1e-4 to
1e-2, below today's ``reg_recheck`` (1e3): the cycle rule is exercised by solving it again
with the threshold at 1e-6, where it was found."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import crocoddyl
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import campaign  # noqa: E402

from borinot_jax import solvers  # noqa: E402
from borinot_jax.missions import compile_mission, load_mission  # noqa: E402
from borinot_jax.missions.compile import make_solver  # noqa: E402

from .crocoddyl_reference.from_mission import crocoddyl_problem  # noqa: E402

MISSIONS = sorted((Path(__file__).resolve().parent / "regression_missions").glob("*.yaml"))

#: Campaign exceptions not solved yet (benchmarks/RESULTS.md, the campaign): the target fails on
#: them today and the test says so (strict: it fails the day they are solved, to be moved out).
KNOWN_EXCEPTIONS = {
    "campaign_s100_00382": "both converge, ours at J = 904 where Crocoddyl reaches 7.1 from an initial cost "
                           "of 8.4e4: the two iterate paths part in the first iterations (line searches cut "
                           "to 1/32); the same with or without the damped-stop re-check",
    "campaign_s102_00058": "both converge, ours at J = 16764 (reg 1e8, the re-check's second damped claim) where "
                           "Crocoddyl reaches 15.77: not a stationary point (Crocoddyl started from ours descends "
                           "to 15383 in 81 iterations); from it every rollout at alpha >= 2^-9 diverges (feedback "
                           "gains ~700, 144 of 776 thrusts at their upper bound), Crocoddyl's too at alpha >= 1/32",
    "campaign_s100_00353": "ours ends LINE_SEARCH_FAILED at J = 2.4e5 (reg 1e5) where Crocoddyl converges at "
                           "J = 34: initial cost 5.7e5, backward passes fail at the first regularizations",
}


def _case(path):
    reason = KNOWN_EXCEPTIONS.get(path.stem)
    marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
    return pytest.param(path, id=path.stem, marks=marks)

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def test_the_regression_set_is_not_empty():
    assert MISSIONS, "tests/regression_missions/ holds the campaign's hard cases"


def test_known_exceptions_are_in_the_set():
    assert set(KNOWN_EXCEPTIONS) <= {p.stem for p in MISSIONS}


@pytest.mark.parametrize("path", [_case(p) for p in MISSIONS])
def test_a_campaign_mission_solves_what_crocoddyl_solves(path):
    spec = load_mission(path)
    mission = compile_mission(spec, bucket=campaign.BUCKET)  # the campaign's padded structure
    solver = make_solver(spec)
    assert solver.th_stop == campaign.TH_STOP
    sol = solvers.solve(mission.problem, solver, mission.xs_init, mission.us_init)

    problem, xs0, us0 = crocoddyl_problem(spec, mission=mission)
    croc = crocoddyl.SolverBoxFDDP(problem)
    croc.th_stop = campaign.TH_STOP
    try:
        croc_converged = bool(croc.solve(xs0, us0, spec.max_iter, False, 1e-9)) and math.isfinite(croc.cost)
    except Exception:  # noqa: BLE001 (Crocoddyl raises on a diverging forward pass)
        croc_converged = False

    status = solvers.Status(int(sol.status))
    xs, us = mission.trim(sol.xs, sol.us)
    ours_in_croc = problem.calc([np.asarray(x, float) for x in xs], [np.asarray(u, float) for u in us])
    assert ours_in_croc == pytest.approx(float(sol.cost), rel=1e-9)  # the same problem on both sides
    if croc_converged:
        assert status == solvers.Status.CONVERGED, (status.name, float(sol.cost), croc.cost)
        assert float(sol.cost) <= croc.cost * (1 + 1e-6), (float(sol.cost), croc.cost)
    if status == solvers.Status.CONVERGED:  # an honest claim: feasible, inside the bounds
        assert float(sol.gap) <= 1e-8 and float(sol.bound_violation) <= 1e-8


def test_a_damped_stop_that_the_recheck_cannot_improve_stands():
    """The second rule of the re-check (fddp module docstring, 5): with reg_recheck = 1e-6 the
    claims of ``campaign_s100_00042`` at reg 1e-2 are re-checked, the undamped line search
    accepts nothing, and the next damped claim must stand (before the rule: MAX_ITERATIONS
    at 200, the cost unchanged since the first claim)."""
    path = next(p for p in MISSIONS if p.stem == "campaign_s100_00042")
    spec = load_mission(path)
    mission = compile_mission(spec, bucket=campaign.BUCKET)
    default = solvers.solve(mission.problem, make_solver(spec), mission.xs_init, mission.us_init)
    strict = solvers.solve(mission.problem, make_solver(spec).replace(reg_recheck=1e-6), mission.xs_init, mission.us_init)
    assert int(default.status) == int(strict.status) == solvers.Status.CONVERGED, solvers.Status(int(strict.status))
    assert int(strict.iterations) < spec.max_iter
    assert float(strict.cost) <= float(default.cost) * (1 + 1e-6)
