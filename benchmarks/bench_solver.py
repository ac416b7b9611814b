"""Benchmark: box-FDDP on Borinot, side by side with Crocoddyl's SolverBoxFDDP.

(a) the 35-node, 20 ms tracking problem (the MPC size) and (b) the 255-node
``bench_sagittal`` mission, both from the same cold start on both sides: time to
convergence, iterations, time per iteration, final cost (JAX and Crocoddyl timed
round-robin in one process). (c) Batched throughput (problems/s) with ``solve_batch``.

    python benchmarks/bench_solver.py                      # CPU, one pinned core
    python benchmarks/bench_solver.py --gpu --no-crocoddyl --model-npz M.npz \\
        --batch 1 64 1024 --crocoddyl-reference benchmarks/results/bench_solver.json

On a GPU host without Pinocchio/Crocoddyl, ``--model-npz`` loads the robot saved by a CPU
run, and ``--crocoddyl-reference`` takes Crocoddyl's one-core solve times from that run's
JSON to express throughput as a multiple of Crocoddyl's per-mission throughput.
"""

from __future__ import annotations

import argparse
import json
import time

import _common
import problems as bench_problems

# Crocoddyl's gain rule (the solver's default drops the feedback of free controls on their
# bound): the per-iteration comparison is of the same algorithm, iterate for iterate
SOLVER_OPTIONS = dict(max_iter=200, bound_feedback="keep")


def phases(problem, xs, us, croc_builder, repeats: int) -> dict:
    """Median ms of linearize / backward pass (box-QP gains) / forward pass (alpha = 1), ours
    and Crocoddyl's, timed round-robin at a feasible trajectory (the converged solution: the
    cold start's full step diverges on the mission, which Crocoddyl reports by raising)."""
    import jax
    import numpy as np

    from borinot_jax.solvers._forward import forward_pass
    from borinot_jax.solvers._riccati import backward_pass, linearize

    lin_fn = jax.jit(lambda p, x, u: linearize(p, x, u))
    bw_fn = jax.jit(lambda lin, lb, ub: backward_pass(lin, lin.fs, lb, ub, 1e-9, 10, bound_feedback="keep"))
    fw_fn = jax.jit(lambda p, x, u, bw, fs: forward_pass(p, x, u, bw.k, bw.K, fs, bw.Vxx, 1.0, True, True))
    lb, ub = problem.u_lb - us, problem.u_ub - us
    lin = jax.block_until_ready(lin_fn(problem, xs, us))
    bw = jax.block_until_ready(bw_fn(lin, lb, ub))
    jax.block_until_ready(fw_fn(problem, xs, us, bw, lin.fs))
    fns = {"linearize": lambda: jax.block_until_ready(lin_fn(problem, xs, us)),
           "backward": lambda: jax.block_until_ready(bw_fn(lin, lb, ub)),
           "forward": lambda: jax.block_until_ready(fw_fn(problem, xs, us, bw, lin.fs))}
    if croc_builder is not None:
        import crocoddyl

        cp, cxs, cus = croc_builder()
        croc = crocoddyl.SolverBoxFDDP(cp)
        croc.setCandidate([np.asarray(x, float) for x in xs], [np.asarray(u, float) for u in us], True)
        croc.calcDiff()
        croc.backwardPass()
        fns.update({"c_linearize": croc.calcDiff, "c_backward": croc.backwardPass, "c_forward": lambda: croc.forwardPass(1.0)})
    t = _common.round_robin(fns, repeats, warmup=3)
    out = {"ours": {k: 1e3 * _common.median(t[k]) for k in ("linearize", "backward", "forward")}}
    if croc_builder is not None:
        out["crocoddyl"] = {k: 1e3 * _common.median(t["c_" + k]) for k in ("linearize", "backward", "forward")}
        out["ratio"] = {k: _common.ratio_of_medians_per_round(t[k], t["c_" + k]) for k in ("linearize", "backward", "forward")}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gpu", action="store_true")
    ap.add_argument("--no-crocoddyl", action="store_true")
    ap.add_argument("--model-npz", default=None, help="robot model file (save_model) instead of the URDF")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 64, 1024], help="batch sizes (35-node problem)")
    ap.add_argument("--batch-mission", type=int, nargs="+", default=[1, 64], help="batch sizes (255-node mission)")
    ap.add_argument("--line-search", default=None, choices=["sequential", "parallel"])
    ap.add_argument("--crocoddyl-reference", default=None, help="JSON of a CPU run with Crocoddyl timings")
    ap.add_argument("--dtype", default="float64", choices=["float64", "float32"])
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    _common.setup(gpu=args.gpu)

    import jax
    import jax.numpy as jnp
    import numpy as np

    from borinot_jax import dynamics as bd
    from borinot_jax import solvers
    from tests.crocoddyl_reference import bench_sagittal

    dtype = jnp.dtype(args.dtype)
    if args.model_npz:
        model = bd.load_model_file(args.model_npz, dtype)
        desc = None
    else:
        desc = bd.load_description("borinot")
        model = bd.build_model(desc, dtype)
        bd.save_model(bd.build_model(desc), _common.RESULTS_DIR / "borinot_model.npz")
    line_search = args.line_search or ("parallel" if args.gpu else "sequential")
    solver = solvers.BoxFDDP(line_search=line_search, **SOLVER_OPTIONS)
    use_croc = not args.no_crocoddyl and desc is not None
    results = {"machine": _common.machine_info(), "solver": {"line_search": line_search, **SOLVER_OPTIONS},
               "dtype": args.dtype, "problems": {}, "batched": []}
    rows = []

    def run_case(name, problem, xs0, us0, croc_builder):
        xs0, us0 = jnp.asarray(xs0, dtype), jnp.asarray(us0, dtype)
        solve = jax.jit(lambda p, x, u: solvers.solve(p, solver, x, u))
        compile_s, compiled = _common.compile_seconds(solve, problem, xs0, us0)
        sol = compiled(problem, xs0, us0)
        fns = {"jax": lambda: jax.block_until_ready(compiled(problem, xs0, us0))}
        croc = None
        if use_croc:
            import crocoddyl

            cp, cxs, cus = croc_builder()
            croc = crocoddyl.SolverBoxFDDP(cp)

            def croc_solve():
                croc.solve(cxs, cus, SOLVER_OPTIONS["max_iter"], False)

            fns["crocoddyl"] = croc_solve
        times = _common.round_robin(fns, args.repeats, warmup=2)
        iters = int(sol.iterations)
        entry = {"nodes": problem.horizon, "compile_s": compile_s, "iterations": iters, "status": solvers.Status(int(sol.status)).name,
                 "cost": float(sol.cost), "solve_ms": 1e3 * _common.median(times["jax"]),
                 "per_iteration_ms": 1e3 * _common.median(times["jax"]) / iters}
        rows.append({"problem": name, "solver": f"borinot_jax ({args.dtype})", **entry})
        if croc is not None:
            it_c = croc.iter + 1
            c = {"iterations": it_c, "cost": croc.cost, "solve_ms": 1e3 * _common.median(times["crocoddyl"]),
                 "per_iteration_ms": 1e3 * _common.median(times["crocoddyl"]) / it_c,
                 "ratio_solve": _common.ratio_of_medians_per_round(times["jax"], times["crocoddyl"]),
                 "ratio_per_iteration": _common.ratio_of_medians_per_round(times["jax"], times["crocoddyl"]) * it_c / iters,
                 "cost_rel_diff": abs(float(sol.cost) - croc.cost) / croc.cost}
            entry["crocoddyl"] = c
            rows.append({"problem": name, "solver": "Crocoddyl BoxFDDP", "nodes": problem.horizon, **{k: c[k] for k in ("iterations", "cost", "solve_ms", "per_iteration_ms")},
                         "ratio": c["ratio_per_iteration"]})
            rows[-2]["ratio"] = c["ratio_per_iteration"]
        results["problems"][name] = entry
        return sol

    print("solving bench_sagittal (255 nodes) ...", flush=True)
    mission, xs0, us0 = bench_sagittal.ours(model)
    u_hover = np.asarray(us0[0])
    sol_mission = run_case("bench_sagittal", mission, xs0, us0, lambda: bench_sagittal.crocoddyl_problem(desc, u_hover))
    print("solving the 35-node tracking problem ...", flush=True)
    xs_ref = np.asarray(sol_mission.xs, float)
    track, txs0, tus0 = bench_problems.tracking_ours(model, xs_ref, u_hover)
    sol_track = run_case("tracking_35", track, txs0, tus0, lambda: bench_problems.tracking_crocoddyl(desc, xs_ref, u_hover))

    print("timing the phases of one iteration ...", flush=True)
    phase_rows = []
    sols = {"bench_sagittal": sol_mission, "tracking_35": sol_track}
    for name, problem, croc_builder in (
            ("tracking_35", track, lambda: bench_problems.tracking_crocoddyl(desc, xs_ref, u_hover)),
            ("bench_sagittal", mission, lambda: bench_sagittal.crocoddyl_problem(desc, u_hover))):
        ph = phases(problem, sols[name].xs, sols[name].us, croc_builder if use_croc else None, args.repeats * 20)
        results["problems"][name]["phases_ms"] = ph
        for phase in ("linearize", "backward", "forward"):
            row = {"problem": name, "phase": phase, "ours_ms": ph["ours"][phase]}
            if "crocoddyl" in ph:
                row.update(crocoddyl_ms=ph["crocoddyl"][phase], ratio=ph["ratio"][phase])
            phase_rows.append(row)

    print("\nbox-FDDP, cold start, until converged (th_stop 5e-5); per-iteration ratio vs Crocoddyl in the same run")
    _common.print_table(rows, [("problem", "problem", "s"), ("solver", "solver", "s"), ("nodes", "N", "d"), ("compile_s", "compile [s]", ".1f"),
                               ("iterations", "iters", "d"), ("cost", "cost", ".6g"), ("solve_ms", "solve [ms]", ".2f"),
                               ("per_iteration_ms", "per iter [ms]", ".3f"), ("ratio", "x Crocoddyl / iter", ".2f")])

    print("\nphases of one iteration at the converged solution (box-QP gains, alpha = 1; Crocoddyl: calcDiff incl. calc, backwardPass, forwardPass)")
    _common.print_table(phase_rows, [("problem", "problem", "s"), ("phase", "phase", "s"), ("ours_ms", "ours [ms]", ".3f"),
                                     ("crocoddyl_ms", "Crocoddyl [ms]", ".3f"), ("ratio", "x Crocoddyl", ".2f")])

    croc_ref = {k: v.get("crocoddyl") for k, v in results["problems"].items()}
    if args.crocoddyl_reference:
        ref = json.loads(open(args.crocoddyl_reference).read())
        croc_ref = {k: v.get("crocoddyl") for k, v in ref["problems"].items()}
        results["crocoddyl_reference"] = {"file": args.crocoddyl_reference, "machine": ref["machine"]}
    batch_rows = []
    for name, base, xs_b, us_b, sizes in (("tracking_35", track, txs0, tus0, args.batch), ("bench_sagittal", mission, xs0, us0, args.batch_mission)):
        for B in sizes:
            probs, xs_init, us_init = bench_problems.batch_of(name, base, xs_b, us_b, B, dtype)
            t = time.perf_counter()
            sol = solvers.solve_batch(probs, solver, xs_init, us_init)
            jax.block_until_ready(sol)
            first = time.perf_counter() - t
            reps = 3 if B * base.horizon <= 20000 else 1
            ts = []
            for _ in range(reps):
                t = time.perf_counter()
                jax.block_until_ready(solvers.solve_batch(probs, solver, xs_init, us_init))
                ts.append(time.perf_counter() - t)
            run_s = _common.median(ts)
            st = np.asarray(sol.status)
            row = {"problem": name, "batch": B, "first_call_s": first, "solve_s": run_s, "problems_per_s": B / run_s,
                   "converged": int(np.sum(st == 0)), "max_iterations": int(np.max(np.asarray(sol.iterations)))}
            c = croc_ref.get(name)
            if c:
                row["x_crocoddyl_throughput"] = (B / run_s) / (1e3 / c["solve_ms"])
            batch_rows.append(row)
            print(f"  batch {name} B={B}: {run_s:.3f} s, {B / run_s:.1f} problems/s", flush=True)
    results["batched"] = batch_rows
    print("\nbatched solves (solve_batch, vmap; first call includes compilation)")
    _common.print_table(batch_rows, [("problem", "problem", "s"), ("batch", "B", "d"), ("first_call_s", "first call [s]", ".1f"),
                                     ("solve_s", "solve [s]", ".3f"), ("problems_per_s", "problems/s", ".1f"),
                                     ("converged", "converged", "d"), ("max_iterations", "max iters", "d"),
                                     ("x_crocoddyl_throughput", "x Crocoddyl (1 core)", ".1f")])
    _common.write_json("bench_solver" + ("_gpu" if args.gpu else ""), results, args.out)


if __name__ == "__main__":
    main()
