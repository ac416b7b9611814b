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
1e-2, below today's ``reg_recheck`` (1e3): the cycle rule (a second damped claim ends the
solve ``STALLED``) is exercised by solving it again with the threshold at 1e-6, where it was
found."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import crocoddyl
import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import campaign  # noqa: E402

from borinot_jax import solvers  # noqa: E402
from borinot_jax.missions import compile_mission, load_mission  # noqa: E402
from borinot_jax.missions.compile import make_solver  # noqa: E402

from .crocoddyl_reference.from_mission import crocoddyl_problem  # noqa: E402

MISSIONS = sorted((Path(__file__).resolve().parent / "regression_missions").glob("*.yaml"))

#: The gain rules every regression mission is solved with: the solver's default (``drop``: no
#: feedback on free controls that sit on their bound, Crocoddyl's shortcut value Hessian
#: wherever no row is dropped), Crocoddyl's own (``keep``), and ``drop`` with the closed-loop
#: value Hessian at every node (the form that solves the three known exceptions).
RULES = {
    "default": {},
    "keep": dict(bound_feedback="keep"),
    "drop_closed_loop": dict(bound_feedback="drop", value_hessian="closed_loop"),
}

#: Campaign exceptions not solved yet by a rule (benchmarks/RESULTS.md, the campaign): the target
#: fails on them today and the test says so (strict: it fails the day they are solved, to be moved
#: out). ``drop_closed_loop`` has none.
KNOWN_EXCEPTIONS = {
    ("campaign_s100_00382", "keep"): "ours STALLED at J = 904 ('converged' before the STALLED status) where "
                                     "Crocoddyl reaches 7.1 from an initial cost of 8.4e4: the two iterate paths "
                                     "part in the first iterations (line searches cut to 1/32); the closed-loop "
                                     "drop converges to 7.1138",
    ("campaign_s102_00058", "keep"): "ours STALLED at J = 16764 (the re-check's second damped claim, reg 1e8; "
                                     "'converged' before the STALLED status) where Crocoddyl converges at 15.77: "
                                     "from that point no step length 1..2^-9 is accepted at any regularization with "
                                     "the exact box-QP gains, ours or Crocoddyl's (equal gains and trial costs): 144 "
                                     "thrusts on their upper bound, the feedback pushes them outward and the clamped "
                                     "rollout falls short of the model (dV / dVexp = -0.4 at reg >= 1e3, 1.0 without "
                                     "clamping). Crocoddyl escapes from it only through an inexact box-QP "
                                     "(warm-started at -x of the previous solve)",
    ("campaign_s100_00353", "keep"): "ours ends LINE_SEARCH_FAILED at J = 2.4e5 (reg 1e5) where Crocoddyl converges "
                                     "at J = 34: initial cost 5.7e5, backward passes fail at the first "
                                     "regularizations",
    ("campaign_s100_00353", "default"): "no free control sits on a bound along the path, so the default's iterates "
                                        "are Crocoddyl's rule's bit for bit: LINE_SEARCH_FAILED at J = 2.4e5 (the "
                                        "keep case's reason)",
    ("campaign_s100_00382", "default"): "the default's path leaves Crocoddyl's after the first bound contact and "
                                        "converges to another stationary point (J = 739 against 7.114); the "
                                        "closed-loop drop reaches 7.1138 (benchmarks/RESULTS.md: on single missions "
                                        "the value Hessian's form is a lottery, on the campaign the two tie)",
    ("campaign_s102_00058", "default"): "converges to another stationary point (J = 7616 against Crocoddyl's 15.77) "
                                        "on the default's path; the closed-loop drop reaches 15.7735",
}


def _case(path, rule):
    reason = KNOWN_EXCEPTIONS.get((path.stem, rule))
    marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
    return pytest.param(path, rule, id=f"{path.stem}-{rule}", marks=marks)

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def test_the_regression_set_is_not_empty():
    assert MISSIONS, "tests/regression_missions/ holds the campaign's hard cases"


def test_known_exceptions_are_in_the_set():
    assert {stem for stem, _ in KNOWN_EXCEPTIONS} <= {p.stem for p in MISSIONS}
    assert {rule for _, rule in KNOWN_EXCEPTIONS} <= set(RULES)


@pytest.mark.parametrize("path, rule", [_case(p, rule) for rule in RULES for p in MISSIONS])
def test_a_campaign_mission_solves_what_crocoddyl_solves(path, rule):
    """Every gain rule of :data:`RULES`: where Crocoddyl converges, ours converges to its cost or
    lower; a converged claim of ours is feasible and inside the bounds."""
    spec = load_mission(path)
    mission = compile_mission(spec, bucket=campaign.BUCKET)  # the campaign's padded structure
    solver = make_solver(spec).replace(**RULES[rule])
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


def test_a_damped_stop_that_the_recheck_cannot_improve_ends_stalled():
    """The re-check's second damped claim (fddp module docstring, 5): with reg_recheck = 1e-6 the
    claims of ``campaign_s100_00042`` at reg 1e-2 are re-checked, the undamped line search
    accepts nothing, and the next damped claim ends the solve ``STALLED``: not ``CONVERGED``
    (a damped claim certifies nothing, even at this optimum: the default threshold converges
    to the same cost) and not a cycle of re-checks to max_iter (before the rule: MAX_ITERATIONS
    at 200, the cost unchanged since the first claim)."""
    path = next(p for p in MISSIONS if p.stem == "campaign_s100_00042")
    spec = load_mission(path)
    mission = compile_mission(spec, bucket=campaign.BUCKET)
    crocoddyls = make_solver(spec).replace(bound_feedback="keep")  # the rule under which the cycle was found
    default = solvers.solve(mission.problem, crocoddyls, mission.xs_init, mission.us_init)
    strict = solvers.solve(mission.problem, crocoddyls.replace(reg_recheck=1e-6), mission.xs_init, mission.us_init)
    assert int(default.status) == solvers.Status.CONVERGED
    assert int(strict.status) == solvers.Status.STALLED, solvers.Status(int(strict.status))
    assert int(strict.iterations) < spec.max_iter
    last = int(strict.iterations) - 1
    assert float(strict.log.reg[last]) > 1e-6 and float(strict.log.stop[last]) < make_solver(spec).th_stop
    assert float(strict.cost) == pytest.approx(float(default.cost), rel=1e-6)
    assert not bool(strict.converged) and "stalled" in strict.describe()


def _stall_point():
    """``campaign_s102_00058``'s mission, its padded problem, and the point where ours stalled."""
    path = next(p for p in MISSIONS if p.stem == "campaign_s102_00058")
    spec = load_mission(path)
    mission = compile_mission(spec, bucket=campaign.BUCKET)
    data = json.loads(path.with_name(path.stem + "_stall.json").read_text())
    return spec, mission, jnp.asarray(data["xs"]), jnp.asarray(data["us"])


@pytest.mark.parametrize("reg", [1e3, 1e8])
def test_at_the_stall_point_crocoddyls_gains_predict_a_descent_the_clamped_rollout_does_not_give(reg):
    """Why ``campaign_s102_00058`` stalls (fddp module docstring, 5). At the saved point
    (J = 16764, 144 thrusts on their upper bound) our gains with ``bound_feedback="keep"`` are
    Crocoddyl's (its own backward pass, up to its sign convention) and so are the trial costs
    (its ``tryStep``): the model promises a decrease, and the clamped rollout *raises* the cost
    at a step of 2^-9, because the feedback pushes free controls that sit on their bound
    outward. Without that feedback (``drop``, the default, with either value Hessian where
    nothing is dropped) the model and the rollout agree to a few per cent, and the line search
    accepts the step."""
    from borinot_jax.solvers._forward import forward_pass
    from borinot_jax.solvers._riccati import backward_pass, linearize
    from borinot_jax.solvers.fddp import _improvement

    spec, mission, xs, us = _stall_point()
    P = mission.problem
    lin = linearize(P, xs, us)
    assert float(lin.cost) == pytest.approx(16764.481, rel=1e-6)
    fs = jnp.zeros_like(lin.fs)
    timed = np.asarray(P.dt > 0)
    alpha = 2.0 ** -9
    ratios = {}
    for bound_feedback in (True, False, "drop_shortcut"):
        options = {True: dict(bound_feedback="keep"), False: dict(bound_feedback="drop", value_hessian="closed_loop"),
                   "drop_shortcut": dict(bound_feedback="drop", value_hessian="shortcut")}[bound_feedback]
        bw = backward_pass(lin, fs, P.u_lb - us, P.u_ub - us, reg, 10, timed=P.dt > 0, **options)
        trial = forward_pass(P, xs, us, bw.k, bw.K, fs, bw.Vxx, alpha, True, True)
        expected = float(_improvement(make_solver(spec), bw, trial, alpha)[2])  # the line search's dVexp
        ratios[bound_feedback] = (float(lin.cost) - float(trial.cost)) / expected
        if bound_feedback is True:  # against Crocoddyl's SolverBoxFDDP at the same point and regularization
            problem, _, _ = crocoddyl_problem(spec, mission=mission)
            croc = crocoddyl.SolverBoxFDDP(problem)
            xt, ut = mission.trim(xs, us)
            croc.setCandidate([np.asarray(x, float) for x in xt], [np.asarray(u, float) for u in ut], True)
            croc.calcDiff()
            croc.preg = croc.dreg = reg
            croc.backwardPass()
            np.testing.assert_allclose(np.asarray(bw.k)[timed], -np.array(croc.k), atol=1e-8)
            np.testing.assert_allclose(np.asarray(bw.K)[timed], -np.array(croc.K), atol=1e-7)
            dV_croc = croc.tryStep(alpha)
            # the same cost change, to its rounding: a difference of two costs of 1.7e4 is known
            # to a few ulps of the cost (3.6e-12 each), however small it is (1.5e-8 at reg 1e8:
            # 2 ulps apart on an AMD EPYC, equal on a Xeon)
            assert dV_croc == pytest.approx(float(lin.cost) - float(trial.cost), rel=1e-6,
                                            abs=64 * np.spacing(float(lin.cost)))
    assert ratios[True] < 0.0, ratios  # an ascent where the model promised a descent
    assert ratios[False] == pytest.approx(1.0, abs=0.05), ratios
    assert ratios[False] > make_solver(spec).th_acceptstep
    # the default (drop with the shortcut Hessian where nothing is dropped): the same agreement
    assert ratios["drop_shortcut"] == pytest.approx(1.0, abs=0.05), ratios
