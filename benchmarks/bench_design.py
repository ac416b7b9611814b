"""Benchmark: a gradient-based design study through the solver (tail mass of the sagittal manoeuvre).

The design question of the brief: *which tail mass makes the manoeuvre cheapest?* For the
255-node ``bench_sagittal`` mission (waypoint 5 m ahead and back, 5.1 s) the optimal cost
J*(m) is a function of the tail's end mass m. One batched program computes, for B candidate
masses at once, the optimum (box-FDDP, cold start from hover) and dJ*/dm through the solver
by the implicit adjoint (``jax.vmap(jax.value_and_grad(...))``). The table gives the sweep,
the mass with the smallest J*, and a central finite difference of J* at one mass as the
check of the gradient; timing is first call (compilation included) and a median of runs, next
to the same batch of solves without a gradient (the cost of a gradient relative to its solve)
and to ``borinot study``'s evaluation (five metrics of the optimum and their Jacobian).

    python benchmarks/bench_design.py                      # CPU, one core, B = 1 and 8
    python benchmarks/bench_design.py --gpu --model-npz benchmarks/results/borinot_model.npz --batch 1 64 256
"""

from __future__ import annotations

import argparse
import time

import _common

TAIL_BODY = 2  # body index of the tail's end link (its mass carries the 100 g tip mass)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gpu", action="store_true")
    ap.add_argument("--model-npz", default=None, help="robot model file (save_model) instead of the URDF")
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--mass-range", type=float, nargs=2, default=[0.05, 0.6], help="tail mass sweep [kg]")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-iter", type=int, default=150)
    ap.add_argument("--th-stop", type=float, default=1e-18,
                    help="stop criterion; the gradient is as exact as the optimum is stationary (1e-12 leaves ~4e-4 relative error)")
    ap.add_argument("--no-check", action="store_true", help="skip the finite-difference check (two more compilations)")
    ap.add_argument("--stage-hessian", default=None,
                    choices=["matrix_free", "forward_over_reverse", "forward_over_forward"],
                    help="the implicit adjoint's route (solvers._adjoint.STAGE_HESSIAN; default: the library's)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    _common.setup(gpu=args.gpu)

    import jax
    import jax.numpy as jnp
    import numpy as np

    from borinot_jax import dynamics as bd
    from borinot_jax import solvers
    from borinot_jax.solvers import _adjoint
    from tests.crocoddyl_reference import bench_sagittal

    if args.stage_hessian:
        _adjoint.STAGE_HESSIAN = args.stage_hessian
    args.stage_hessian = _adjoint.STAGE_HESSIAN

    model = bd.load_model_file(args.model_npz) if args.model_npz else bd.build_model(bd.load_description("borinot"))
    problem, xs0, us0 = bench_sagittal.ours(model)
    xs0, us0 = jnp.asarray(xs0), jnp.asarray(us0)
    solver = solvers.BoxFDDP(max_iter=args.max_iter, th_stop=args.th_stop,
                             line_search="parallel" if args.gpu else "sequential")
    nominal = float(model.body_mass[TAIL_BODY])

    def optimal_cost(mass):
        params = problem.params.replace(body_mass=problem.params.body_mass.at[TAIL_BODY].set(mass))
        sol = solvers.solve(problem.replace(params=params), solver, xs0, us0)
        return sol.cost, sol.status

    value_and_grad = jax.value_and_grad(optimal_cost, has_aux=True)
    sweep = jax.jit(jax.vmap(value_and_grad))
    cost_only = jax.jit(lambda m: optimal_cost(m)[0])
    solve_only = jax.jit(jax.vmap(lambda m: optimal_cost(m)[0]))  # the same solves, no gradient

    from borinot_jax.studies.design import ParameterSpec, apply_design
    from borinot_jax.studies.metrics import mission_metrics

    tip = (ParameterSpec("tip_mass", "end_mass", 0.0, 1.0, frame="flying_arm_2__ee"),)
    power = None if args.model_npz else bd.load_description("borinot").power_model

    def study_metrics(m):  # borinot study's evaluation: five metrics of the optimum, one solve
        pb = apply_design(problem, tip, m[None])
        sol = solvers.solve(pb, solver, xs0, us0)
        mets = mission_metrics(pb, sol, power)
        return jnp.stack([mets[k] for k in ("cost", "energy_j", "peak_power_w", "peak_torque_nm", "peak_tilt_deg")])

    metrics_jac = jax.jit(jax.vmap(jax.jacrev(study_metrics)))

    results = {"machine": _common.machine_info(), "problem": "bench_sagittal (255 nodes x 20 ms)",
               "nominal_tail_mass_kg": nominal, "stage_hessian": args.stage_hessian, "timing": [], "sweep": []}
    for B in args.batch:
        masses = jnp.linspace(*args.mass_range, B) if B > 1 else jnp.array([nominal])
        t0 = time.perf_counter()
        (cost, status), grad = jax.block_until_ready(sweep(masses))
        first = time.perf_counter() - t0
        runs = [_common.time_call(sweep, masses) for _ in range(args.repeats)]
        run_s = _common.median(runs)
        jax.block_until_ready(solve_only(masses))
        solve_s = _common.median([_common.time_call(solve_only, masses) for _ in range(args.repeats)])
        extra = jnp.zeros_like(masses)  # the tip mass added on top of the tail's
        jax.block_until_ready(metrics_jac(extra))
        metrics_s = _common.median([_common.time_call(metrics_jac, extra) for _ in range(args.repeats)])
        row = {"batch": B, "first_call_s": first, "run_s": run_s, "designs_per_s": B / run_s,
               "solve_only_s": solve_s, "gradient_over_solve": run_s / solve_s,
               "five_metric_jacobian_s": metrics_s, "jacobian_over_solve": metrics_s / solve_s,
               "converged": int(np.sum(np.asarray(status) == solvers.Status.CONVERGED))}
        results["timing"].append(row)
        print(f"  B={B}: first call {first:.1f} s, run {run_s:.3f} s ({B / run_s:.1f} designs/s)", flush=True)
        if B > 1:
            results["sweep"] = [{"tail_mass_kg": float(m), "optimal_cost": float(c), "dcost_dmass": float(g),
                                 "status": int(s)} for m, c, g, s in zip(masses, cost, grad, status)]

    if not args.no_check:  # implicit adjoint vs a central difference of J* at the nominal mass
        eps = 1e-5
        (c0, _), g0 = jax.jit(value_and_grad)(jnp.asarray(nominal))
        fd = (float(cost_only(nominal + eps)) - float(cost_only(nominal - eps))) / (2 * eps)
        results["gradient_check"] = {"mass_kg": nominal, "implicit": float(g0), "central_difference": fd,
                                     "relative_error": abs(float(g0) - fd) / max(abs(fd), 1e-12)}

    if results["sweep"]:
        print(f"\noptimal cost vs tail mass (bench_sagittal; nominal {nominal:.3f} kg)")
        _common.print_table(results["sweep"], [("tail_mass_kg", "tail mass [kg]", ".3f"), ("optimal_cost", "J*", ".5f"),
                                               ("dcost_dmass", "dJ*/dm [1/kg]", ".5f"), ("status", "status", "d")])
        best = min(results["sweep"], key=lambda r: r["optimal_cost"])
        results["cheapest_tail_mass_kg"] = best["tail_mass_kg"]
        print(f"cheapest on the grid: {best['tail_mass_kg']:.3f} kg")
    gc = results.get("gradient_check")
    if gc:
        print(f"\ngradient at {nominal:.3f} kg: implicit {gc['implicit']:.6e}, central difference {gc['central_difference']:.6e}"
              f" (relative error {gc['relative_error']:.1e})")
    print("\nbatched design sweep (vmap of value_and_grad through the solver)")
    _common.print_table(results["timing"], [("batch", "B", "d"), ("first_call_s", "first call [s]", ".1f"), ("run_s", "run [s]", ".3f"),
                                            ("designs_per_s", "designs/s", ".1f"), ("solve_only_s", "solve only [s]", ".3f"),
                                            ("gradient_over_solve", "J*+grad / solve", ".2f"),
                                            ("jacobian_over_solve", "5 metrics+jac / solve", ".2f"), ("converged", "converged", "d")])
    _common.write_json("bench_design" + ("_gpu" if args.gpu else ""), results, args.out)
    if args.gpu:
        _common.exit_watchdog()


if __name__ == "__main__":
    main()
