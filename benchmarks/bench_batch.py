"""Benchmark: batched box-FDDP (issue 15) — loop variants, batch schedules, float32 vs float64.

Three parts, each a separate call so that one fits a device call's 10 minutes:

    python benchmarks/bench_batch.py loops      # time per iteration of the solver's loop variants
    python benchmarks/bench_batch.py schedules  # fused vmap vs the pool, problems/s
    python benchmarks/bench_batch.py dtypes     # float32 against float64 on the same batch
    python benchmarks/bench_batch.py scan       # parallel-in-time (associative) vs sequential scan
    python benchmarks/bench_batch.py phases     # where a batched iteration's time goes

``loops`` runs exactly ``--iterations`` iterations from the cold start (``terminate=False``)
for one problem (B = 1, ``solve``) and a fused batch (``solve_batch(schedule="fused")``), for
each variant: ``base`` (the CPU defaults: sequential line search, early-exit box-QP, a branch
per node), ``parallel_ls`` (every step length at once), ``sync_free`` (parallel line search,
fixed box-QP iterations, no branch in the sweeps: no host synchronisation inside the sweeps
on a GPU) and ``sync_free_uK`` (the same with the sweeps unrolled K nodes per loop
iteration). ``schedules`` solves until convergence. Compile time (the first call) is
reported apart from the median run time. Problems: ``tracking_35`` (the 35-node MPC-size
problem, x0 varied N(0, 5 cm)) and ``bench_sagittal`` (255 nodes, hold waypoint varied
N(0, 0.3 m)), as in ``bench_solver.py``.

On a host without Pinocchio (the GPU machine), ``--model-npz`` loads the robot saved by a CPU
run; ``--crocoddyl-reference`` (a CPU ``bench_solver.py`` JSON) gives Crocoddyl's one-core
solve time per problem, so throughput is also reported as a multiple of it (measured on that
CPU, not alongside). Output: a table per part, and JSON (written after every case, so a run
stopped at its time limit keeps what it measured).
"""

from __future__ import annotations

import argparse
import json
import time
import types

import _common
import problems as bench_problems

MAX_ITER = 200


def build(args, dtype):
    import jax.numpy as jnp
    import numpy as np

    from borinot_jax import dynamics as bd
    from tests.crocoddyl_reference import bench_sagittal

    if args.model_npz:
        model = bd.load_model_file(args.model_npz, dtype)
    else:
        model = bd.build_model(bd.load_description("borinot"), dtype)
    mission, xs0, us0 = bench_sagittal.ours(model)
    return model, mission, jnp.asarray(xs0, dtype), jnp.asarray(us0, dtype), np.asarray(us0[0])


def tracking_reference(args, model, mission, xs0, us0):
    """The bench_sagittal optimum the tracking problem follows (solved once, or read from a file)."""
    import numpy as np

    from borinot_jax import solvers

    sol = solvers.solve(mission, solvers.BoxFDDP(max_iter=MAX_ITER), xs0, us0)
    return np.asarray(sol.xs, float)


VARIANTS = {
    "base": {},
    "parallel_ls": dict(line_search="parallel"),
    "sync_free": dict(line_search="parallel", qp_fixed=True, branch_free=True),
    # sync_free but the box-QP's early exit (a host round trip per QP iteration on a GPU,
    # where the fixed 10 iterations cost 85 % of a 255-node backward pass: RESULTS.md)
    "parallel_ls_bf": dict(line_search="parallel", branch_free=True),
    # the whole backward pass as one Pallas/Triton kernel (solvers._riccati_fused)
    "parallel_ls_fused": dict(line_search="parallel", backward_kernel="fused", bound_feedback="keep"),
    # and the rollout as one kernel too, (problem, step length) pairs as its lanes (solvers._rollout_fused)
    "fused_sweeps": dict(line_search="parallel", backward_kernel="fused", rollout_kernel="fused", bound_feedback="keep"),
    # = solvers.GPU_LOOP_FORM: the rollout's scalar code as XLA ops on lane vectors instead (no custom call)
    "lanes_sweeps": dict(line_search="parallel", backward_kernel="fused", rollout_kernel="lanes", bound_feedback="keep"),
    # the solver's default gain rule (bound_feedback="drop", which the fused kernel does not
    # implement) in the fastest GPU form that has it: the scan backward pass, lane rollouts
    "lanes_drop": dict(line_search="parallel", rollout_kernel="lanes", bound_feedback="drop"),
}


def variant_options(name: str) -> dict:
    if name in VARIANTS:
        return VARIANTS[name]
    if name.startswith("sync_free_u"):
        return dict(VARIANTS["sync_free"], sweep_unroll=int(name[len("sync_free_u"):]))
    if name.startswith("lanes_sweeps_u"):  # the lane rollout's loop unrolled K nodes per iteration
        return dict(VARIANTS["lanes_sweeps"], sweep_unroll=int(name[len("lanes_sweeps_u"):]))
    if name.startswith("sync_free_q"):  # K fixed box-QP iterations instead of 10 (not exact: a diagnostic)
        return dict(VARIANTS["sync_free"], qp_iterations=int(name[len("sync_free_q"):]))
    raise SystemExit(f"unknown variant {name!r}: one of {sorted(VARIANTS)}, sync_free_uK, lanes_sweeps_uK or "
                     "sync_free_qK")


def timed_calls(fn, repeats: int):
    """(first call [s], median of the next ``repeats`` [s], last result)."""
    import jax

    t = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t)
    return first, _common.median(ts), out


def loop_body_ops(hlo_text: str, top: int = 4) -> dict:
    """{loop body computation: its top-level ops} of an optimized HLO module, the largest
    ``top``: on a GPU each top-level op of a while body (a fusion, a library call, a nested
    loop) is about one kernel launch per trip, the latency a sequential sweep pays per node."""
    import re

    skip = {"parameter", "constant", "get-tuple-element", "tuple", "bitcast"}
    counts, current = {}, None
    for line in hlo_text.splitlines():
        head = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$", line)
        if head:
            current = head.group(1)
            counts[current] = 0
            continue
        if line.startswith("}"):
            current = None
            continue
        op = re.match(r"^\s+(?:ROOT )?%?[\w.\-]+ = [^ ]+ ([\w\-]+)\(", line)
        if current is not None and op and op.group(1) not in skip:
            counts[current] += 1
    names = set(re.findall(r"body=%?([\w.\-]+)", hlo_text))
    bodies = {k: v for k, v in counts.items() if k in names}
    return dict(sorted(bodies.items(), key=lambda kv: -kv[1])[:top])


def status_counts(status_enum, status) -> dict:
    """{status name: how many elements} of a batch's status codes."""
    import numpy as np

    codes, counts = np.unique(np.asarray(status), return_counts=True)
    return {status_enum(int(c)).name: int(n) for c, n in zip(codes, counts, strict=True)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("part", choices=["loops", "schedules", "dtypes", "scan", "phases"])
    ap.add_argument("--gpu", action="store_true")
    ap.add_argument("--model-npz", default=None)
    ap.add_argument("--problems", nargs="+", default=["tracking_35", "bench_sagittal"])
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 1024], help="batch sizes (loops, schedules, dtypes)")
    ap.add_argument("--batch-mission", type=int, nargs="+", default=None, help="batch sizes for bench_sagittal")
    ap.add_argument("--variants", nargs="+", default=["base", "parallel_ls", "sync_free", "sync_free_u8"])
    ap.add_argument("--th-stop-float32", type=float, default=5e-5, help="dtypes: float32's th_stop (float64: 5e-5; "
                    "5e-4 let 3 of 1024 tracking problems stop at 12-67x the optimum, RESULTS.md)")
    ap.add_argument("--variant", default="base", help="solver variant of schedules / dtypes")
    ap.add_argument("--reference-variant", default=None,
                    help="schedules: also solve each batch (fused) with this variant and record how well the two agree")
    ap.add_argument("--schedules", nargs="+", default=["fused", "pool"],
                    help="fused | pool | pool:W (W slots; pool: the default width) | pool:W/S or pool/S (the pool "
                         "shrinks S-fold once the queue is empty and the busy slots fit) | serial (solve() one by one)")
    ap.add_argument("--fused-num-warps", type=int, nargs="*", default=(),
                    help="phases, fused variants: also time the fused backward pass with these Triton warps per program")
    ap.add_argument("--fused-default-warps", type=int, default=None,
                    help="the fused kernel's warps per program inside the solver (_riccati_fused.DEFAULT_NUM_WARPS)")
    ap.add_argument("--rollout-lanes", type=int, nargs="*", default=(),
                    help="phases, fused rollout: also time the line-search rollouts with these lanes per program")
    ap.add_argument("--rollout-default-lanes", type=int, default=None,
                    help="the fused rollout's lanes per program inside the solver (_rollout_fused.DEFAULT_LANES_PER_PROGRAM)")
    ap.add_argument("--only-phases", nargs="*", default=None, help="phases: time only these")
    ap.add_argument("--dump-hlo", nargs="*", default=(), metavar="PHASE",
                    help="phases: write these phases' optimized HLO (gzip) beside --out, to read the fusions offline")
    ap.add_argument("--iterations", type=int, default=5, help="loops: iterations per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dtype", default="float64", choices=["float64", "float32"])
    ap.add_argument("--budget-s", type=float, default=None, help="skip the remaining cases after this many seconds")
    ap.add_argument("--crocoddyl-reference", default=None, help="JSON of a CPU bench_solver.py run")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    _common.setup(gpu=args.gpu)
    t_start = time.perf_counter()

    import jax
    import jax.numpy as jnp
    import numpy as np

    from borinot_jax import solvers
    from borinot_jax.solvers import _riccati_fused, _rollout_fused

    if args.fused_default_warps:
        _riccati_fused.DEFAULT_NUM_WARPS = args.fused_default_warps
    if args.rollout_default_lanes:
        _rollout_fused.DEFAULT_LANES_PER_PROGRAM = args.rollout_default_lanes

    croc = {}
    if args.crocoddyl_reference:
        ref = json.loads(open(args.crocoddyl_reference).read())
        croc = {k: v["crocoddyl"]["solve_ms"] for k, v in ref["problems"].items() if v.get("crocoddyl")}
    results = {"machine": _common.machine_info(), "part": args.part, "args": vars(args), "rows": []}
    if croc:
        results["crocoddyl_reference"] = {"file": args.crocoddyl_reference, "machine": ref["machine"], "solve_ms": croc}
    name = f"bench_batch_{args.part}" + ("_gpu" if args.gpu else "")

    def over_budget():
        return args.budget_s is not None and time.perf_counter() - t_start > args.budget_s

    dtypes = ["float64", "float32"] if args.part == "dtypes" else [args.dtype]
    cases = {}
    for dt in dtypes if args.part != "scan" else []:
        dtype = jnp.dtype(dt)
        model, mission, xs0, us0, u_hover = build(args, dtype)
        cases[dt] = {"bench_sagittal": (mission, xs0, us0)}
        if "tracking_35" in args.problems:
            xs_ref = tracking_reference(args, model, mission, xs0, us0) if dt == dtypes[0] else xs_ref
            track, txs, tus = bench_problems.tracking_ours(model, xs_ref, u_hover)
            cases[dt]["tracking_35"] = (track, jnp.asarray(txs, dtype), jnp.asarray(tus, dtype))
    sizes = {p: (args.batch_mission if p == "bench_sagittal" and args.batch_mission else args.batch) for p in args.problems}
    rows = results["rows"]

    def batches():
        """(problem name, B, problems, xs, us) of every case of the part."""
        for prob in args.problems:
            base, xs_b, us_b = cases[args.dtype][prob]
            for B in sizes[prob]:
                yield (prob, B, *bench_problems.batch_of(prob, base, xs_b, us_b, B, jnp.dtype(args.dtype)))

    def record(row):
        rows.append(row)
        print("  " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)
        _common.write_json(name, results, args.out)

    if args.part == "scan":
        rng = np.random.default_rng(0)
        ndx = 16
        for N in (35, 255):
            for B in args.batch:
                A = jnp.asarray(np.eye(ndx) + 0.02 * rng.normal(size=(B, N, ndx, ndx)), args.dtype)
                c = jnp.asarray(rng.normal(size=(B, N, ndx)), args.dtype)
                x0 = jnp.asarray(rng.normal(size=(B, ndx)), args.dtype)

                def sequential(A, c, x0):
                    def one(A, c, x0):
                        return jax.lax.scan(lambda x, ac: (ac[0] @ x + ac[1],) * 2, x0, (A, c))[1]
                    return jax.vmap(one)(A, c, x0)

                def parallel(A, c, x0):
                    def combine(first, second):  # x -> A2 (A1 x + c1) + c2
                        A1, c1 = first
                        A2, c2 = second
                        return A2 @ A1, jnp.einsum("...ij,...j->...i", A2, c1) + c2
                    An, cn = jax.lax.associative_scan(combine, (A, c), axis=1)
                    return jnp.einsum("bnij,bj->bni", An, x0) + cn

                fns = {"sequential": jax.jit(sequential), "associative": jax.jit(parallel)}
                ref = None
                for form, fn in fns.items():
                    first, run_s, out = timed_calls(lambda: fn(A, c, x0), max(args.repeats, 20))
                    err = 0.0 if ref is None else float(jnp.max(jnp.abs(out - ref)) / jnp.max(jnp.abs(ref)))
                    ref = out if ref is None else ref
                    record({"nodes": N, "batch": B, "form": form, "compile_s": first - run_s, "run_ms": 1e3 * run_s,
                            "rel_diff": err})
        cols = [("nodes", "N", "d"), ("batch", "B", "d"), ("form", "form", "s"), ("compile_s", "compile [s]", ".2f"),
                ("run_ms", "run [ms]", ".3f"), ("rel_diff", "rel. diff", ".1e")]
    elif args.part == "loops":
        for prob, B, probs, xs, us in batches():
            for v in args.variants:
                if over_budget():
                    record({"problem": prob, "batch": B, "variant": v, "skipped": "time budget"})
                    continue
                solver = solvers.BoxFDDP(max_iter=args.iterations, terminate=False, **variant_options(v))
                if B == 1:
                    p1, x1, u1 = jax.tree_util.tree_map(lambda a: a[0], (probs, xs, us))
                    fn = lambda: solvers.solve(p1, solver, x1, u1)  # noqa: E731
                else:
                    fn = lambda: solvers.solve_batch(probs, solver, xs, us, schedule="fused")  # noqa: E731
                first, run_s, sol = timed_calls(fn, args.repeats)
                record({"problem": prob, "batch": B, "variant": v, "compile_s": first - run_s,
                        "iteration_ms": 1e3 * run_s / args.iterations,
                        "problem_iteration_us": 1e6 * run_s / args.iterations / B,
                        "cost_mean": float(np.mean(np.asarray(sol.cost)))})
        cols = [("problem", "problem", "s"), ("batch", "B", "d"), ("variant", "variant", "s"),
                ("compile_s", "compile [s]", ".1f"), ("iteration_ms", "iteration [ms]", ".3f"),
                ("problem_iteration_us", "per problem-iteration [us]", ".2f")]
    elif args.part == "phases":
        from borinot_jax.solvers import fddp
        from borinot_jax.solvers._forward import forward_pass
        from borinot_jax.solvers._riccati import backward_pass, linearize
        from borinot_jax.solvers._riccati_fused import fused_backward_pass

        opts = variant_options(args.variant)
        solver = solvers.BoxFDDP(max_iter=MAX_ITER, **opts)
        n_alphas = solver.n_alphas if solver.line_search is fddp.LineSearch.PARALLEL else 1
        alphas = 0.5 ** jnp.arange(n_alphas, dtype=jnp.dtype(args.dtype))
        for prob, B, probs, xs, us in batches():
            if over_budget():
                record({"problem": prob, "batch": B, "variant": args.variant, "skipped": "time budget"})
                continue
            state = jax.jit(jax.vmap(lambda p, x, u: fddp.initial_state(p, solver, x, u, False)))(probs, xs, us)
            lin_fn = jax.jit(jax.vmap(lambda p, x, u: linearize(p, x, u, solver.hessian, solver.node_loop)))
            lin = lin_fn(probs, xs, us)

            def scan_one(p, lin, u):  # the solver's scan form (bound_feedback keep for the fused variants)
                return backward_pass(lin, lin.fs, p.u_lb - u, p.u_ub - u, jnp.asarray(1e-9, u.dtype),
                                     solver.qp_iterations, solver.qp_fixed, p.dt > 0, unroll=solver.sweep_unroll,
                                     branch_free=solver.branch_free, bound_feedback=solver.bound_feedback,
                                     value_hessian=solver.value_hessian)

            def fused_one(p, lin, u, num_warps=None):
                return fused_backward_pass(lin, lin.fs, p.u_lb - u, p.u_ub - u, jnp.asarray(1e-9, u.dtype),
                                           solver.qp_iterations, p.dt > 0, num_warps=num_warps)

            fused = solver.backward_kernel == "fused"
            bw_fn = jax.jit(jax.vmap(fused_one if fused else scan_one))
            bw = bw_fn(probs, lin, us)
            agreement = {}
            if fused:  # the kernel against the scan form, on this device
                ref = jax.jit(jax.vmap(scan_one))(probs, lin, us)
                for key in ("k", "K", "Vx", "Vxx"):
                    a, b = np.asarray(getattr(bw, key)), np.asarray(getattr(ref, key))
                    agreement[f"fused_vs_scan_{key}_rel"] = float(np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))))
                agreement["fused_vs_scan_free_equal"] = bool(np.all(np.asarray(bw.free) == np.asarray(ref.free)))
                agreement["clamped_components"] = int(np.sum(~np.asarray(ref.free)))
                for nw in args.fused_num_warps:
                    fn = jax.jit(jax.vmap(lambda p, lin, u, nw=nw: fused_one(p, lin, u, nw)))
                    t = time.perf_counter()
                    compiled = fn.lower(probs, lin, us).compile()
                    agreement[f"backward_warps{nw}_compile_s"] = time.perf_counter() - t
                    agreement[f"backward_warps{nw}_ms"] = 1e3 * timed_calls(lambda c=compiled: c(probs, lin, us),
                                                                           args.repeats)[1]

            def fw_one(p, x, u, bw, fs, alpha, kernel=solver.rollout_kernel):
                return forward_pass(p, x, u, bw.k, bw.K, fs, bw.Vxx, alpha, True, True, solver.sweep_unroll, kernel)

            def rollouts(kernel=solver.rollout_kernel):
                return jax.jit(jax.vmap(lambda p, x, u, b, f: jax.vmap(
                    lambda a: fw_one(p, x, u, b, f, a, kernel))(alphas)))

            if solver.rollout_kernel != "scan":
                default_lanes = _rollout_fused.DEFAULT_LANES_PER_PROGRAM
                sweep = solver.rollout_kernel == "fused" and B == max(sizes[prob])
                for lanes in (args.rollout_lanes if sweep else ()):
                    _rollout_fused.DEFAULT_LANES_PER_PROGRAM = lanes
                    t = time.perf_counter()
                    compiled = rollouts().lower(probs, xs, us, bw, lin.fs).compile()
                    agreement[f"rollouts_lanes{lanes}_compile_s"] = time.perf_counter() - t
                    agreement[f"rollouts_lanes{lanes}_ms"] = 1e3 * timed_calls(
                        lambda c=compiled: c(probs, xs, us, bw, lin.fs), args.repeats)[1]
                _rollout_fused.DEFAULT_LANES_PER_PROGRAM = default_lanes

            fns = {
                "linearize": (lin_fn, (probs, xs, us)),
                "backward": (bw_fn, (probs, lin, us)),
                "forward_alpha1": (jax.jit(jax.vmap(lambda p, x, u, b, f: fw_one(p, x, u, b, f, 1.0))),
                                   (probs, xs, us, bw, lin.fs)),
                "line_search_rollouts": (rollouts(), (probs, xs, us, bw, lin.fs)),
                "iteration": (jax.jit(jax.vmap(lambda p, s: fddp.iterate(p, solver, s))), (probs, state)),
            }
            if args.only_phases is not None:
                fns = {k: v for k, v in fns.items() if k in args.only_phases}
            row = {"problem": prob, "batch": B, "variant": args.variant, "n_alphas": n_alphas}
            row.update(agreement)
            for key, (fn, fargs) in fns.items():
                t = time.perf_counter()
                compiled = fn.lower(*fargs).compile()
                row[key + "_compile_s"] = time.perf_counter() - t
                _, run_s, out = timed_calls(lambda c=compiled, fargs=fargs: c(*fargs), args.repeats)
                row[key + "_ms"] = 1e3 * run_s
                if key == "line_search_rollouts" and solver.rollout_kernel != "scan":
                    # the scalar-code rollout against the scan form, on this device, per step length (a
                    # cold start's long steps diverge in both forms, which then part by far more than
                    # rounding; the short ones must agree to rounding), where both are finite
                    ref = rollouts("scan")(*fargs)
                    for name in ("xs", "us", "cost"):
                        a, b = np.asarray(getattr(out, name)), np.asarray(getattr(ref, name))
                        rel = []
                        for j in range(n_alphas):
                            aj, bj = a[:, j], b[:, j]
                            both = np.isfinite(aj) & np.isfinite(bj)
                            rel.append(float(np.max(np.abs(aj - bj)[both], initial=0.0)
                                             / max(1.0, np.max(np.abs(bj[both]), initial=0.0))))
                        row[f"rollout_{solver.rollout_kernel}_vs_scan_{name}_rel_per_alpha"] = rel
                        row[f"rollout_{solver.rollout_kernel}_vs_scan_{name}_same_nonfinite"] = bool(
                            np.all(np.isfinite(a) == np.isfinite(b)))
                row[key + "_loop_bodies"] = loop_body_ops(compiled.as_text())
                if key in args.dump_hlo and B == sizes[prob][0]:
                    import gzip
                    import os

                    path = os.path.join(os.path.dirname(args.out or "."), f"hlo_{args.variant}_{key}_B{B}.txt.gz")
                    with gzip.open(path, "wt") as fh:
                        fh.write(compiled.as_text())
            if "iteration_ms" in row:
                row["iteration_per_problem_us"] = 1e3 * row["iteration_ms"] / B
            record(row)
        cols = [("problem", "problem", "s"), ("batch", "B", "d"), ("variant", "variant", "s"),
                ("linearize_ms", "linearize [ms]", ".3f"), ("backward_ms", "backward [ms]", ".3f"),
                ("forward_alpha1_ms", "forward a=1 [ms]", ".3f"),
                ("line_search_rollouts_ms", "LS rollouts [ms]", ".3f"),
                ("iteration_ms", "iteration [ms]", ".3f"), ("iteration_per_problem_us", "per problem [us]", ".1f")]
    elif args.part == "schedules":
        opts = variant_options(args.variant)
        solver = solvers.BoxFDDP(max_iter=MAX_ITER, **opts)
        for prob, B, probs, xs, us in batches():
            for sched in args.schedules:
                if over_budget():
                    record({"problem": prob, "batch": B, "schedule": sched, "skipped": "time budget"})
                    continue
                spec, _, shrink = sched.partition("/")  # pool:W/S: W slots, shrinking S-fold
                kind, _, width = spec.partition(":")
                if kind == "serial":  # the baseline: solve() on each problem in a Python loop
                    singles = [jax.tree_util.tree_map(lambda a, i=i: a[i], (probs, xs, us)) for i in range(B)]

                    def one_by_one():
                        return [solvers.solve(p, solver, x, u) for p, x, u in singles]

                    first, run_s, sols = timed_calls(one_by_one, args.repeats)
                    sol = types.SimpleNamespace(iterations=np.array([int(x.iterations) for x in sols]),
                                                status=np.array([int(x.status) for x in sols]))
                else:
                    kw = (dict(schedule=kind) | ({"pool_width": int(width)} if width else {})
                          | ({"pool_shrink": int(shrink)} if shrink else {}))
                    first, run_s, sol = timed_calls(lambda: solvers.solve_batch(probs, solver, xs, us, **kw),
                                                    args.repeats)
                it = np.asarray(sol.iterations)
                row = {"problem": prob, "batch": B, "schedule": sched, "variant": args.variant,
                       "compile_s": first - run_s, "solve_s": run_s, "problems_per_s": B / run_s,
                       "converged": int(np.sum(np.asarray(sol.status) == 0)), "iterations_median": float(np.median(it)),
                       "iterations_max": int(it.max()), "iterations_total": int(it.sum())}
                if prob in croc:
                    row["x_crocoddyl_1core"] = (B / run_s) / (1e3 / croc[prob])
                if args.reference_variant:
                    ref_solver = solvers.BoxFDDP(max_iter=MAX_ITER, **variant_options(args.reference_variant))
                    _, ref_run_s, ref = timed_calls(
                        lambda: solvers.solve_batch(probs, ref_solver, xs, us, schedule="fused"), 1)
                    cost, ref_cost = np.asarray(sol.cost), np.asarray(ref.cost)
                    row["vs_reference"] = {
                        "variant": args.reference_variant, "solve_s": ref_run_s, "speedup": ref_run_s / run_s,
                        "same_status": int(np.sum(np.asarray(sol.status) == np.asarray(ref.status))),
                        "same_iterations": int(np.sum(it == np.asarray(ref.iterations))),
                        "cost_rel_max": float(np.max(np.abs(cost - ref_cost) / np.abs(ref_cost))),
                        "us_max_abs_diff": float(np.max(np.abs(np.asarray(sol.us) - np.asarray(ref.us))))}
                record(row)
        cols = [("problem", "problem", "s"), ("batch", "B", "d"), ("schedule", "schedule", "s"),
                ("compile_s", "compile [s]", ".1f"), ("solve_s", "solve [s]", ".3f"), ("problems_per_s", "problems/s", ".1f"),
                ("converged", "converged", "d"), ("iterations_median", "iters median", ".0f"), ("iterations_max", "iters max", "d"),
                ("x_crocoddyl_1core", "x Crocoddyl (1 core)", ".2f")]
    else:
        opts = variant_options(args.variant)
        for prob in args.problems:
            for B in sizes[prob]:
                sols = {}
                for dt in dtypes:
                    dtype = jnp.dtype(dt)
                    base, xs_b, us_b = cases[dt][prob]
                    probs, xs, us = bench_problems.batch_of(prob, base, xs_b, us_b, B, dtype)
                    th = 5e-5 if dt == "float64" else args.th_stop_float32
                    solver = solvers.BoxFDDP(max_iter=MAX_ITER, th_stop=th, **opts)
                    first, run_s, sol = timed_calls(lambda: solvers.solve_batch(probs, solver, xs, us), args.repeats)
                    sols[dt] = jax.tree_util.tree_map(np.asarray, sol)
                    record({"problem": prob, "batch": B, "dtype": dt, "th_stop": th, "compile_s": first - run_s, "solve_s": run_s,
                            "problems_per_s": B / run_s, "converged": int(np.sum(sol.status == 0)),
                            "iterations_median": float(np.median(np.asarray(sol.iterations))),
                            "statuses": status_counts(solvers.Status, sol.status),
                            "gap_max": float(np.max(sol.gap)), "bound_violation_max": float(np.max(sol.bound_violation))})
                a, b = sols["float64"], sols["float32"]
                both = (a.status == 0) & (b.status == 0)
                rel = np.abs(b.cost.astype(float) - a.cost) / np.abs(a.cost)
                du = np.max(np.abs(b.us.astype(float) - a.us), axis=(1, 2)) / np.max(np.abs(a.us), axis=(1, 2))
                record({"problem": prob, "batch": B, "dtype": "float32 vs float64", "both_converged": int(both.sum()),
                        "only_float64": int(np.sum((a.status == 0) & (b.status != 0))),
                        "only_float32": int(np.sum((a.status != 0) & (b.status == 0))),
                        "cost_rel_median": float(np.median(rel[both])) if both.any() else None,
                        "cost_rel_max": float(np.max(rel[both])) if both.any() else None,
                        "us_rel_max": float(np.max(du[both])) if both.any() else None,
                        # the tail: how many land on the same optimum, and where two differ which is lower
                        "cost_rel_p99": float(np.quantile(rel[both], 0.99)) if both.any() else None,
                        "same_optimum_1e-3": int(np.sum(rel[both] <= 1e-3)),
                        "float32_lower_where_differ": int(np.sum((rel > 1e-3) & both & (b.cost < a.cost))),
                        "worst_index": int(np.argmax(np.where(both, rel, -1.0))) if both.any() else None})
        cols = [("problem", "problem", "s"), ("batch", "B", "d"), ("dtype", "dtype", "s"), ("solve_s", "solve [s]", ".3f"),
                ("problems_per_s", "problems/s", ".1f"), ("converged", "converged", "d"), ("both_converged", "both converged", "d"),
                ("only_float64", "only f64", "d"), ("only_float32", "only f32", "d"), ("cost_rel_median", "|dJ|/J median", ".2e"),
                ("cost_rel_max", "|dJ|/J max", ".2e"), ("us_rel_max", "max |du|/max|u|", ".2e")]
    print()
    _common.print_table([r for r in rows if "skipped" not in r], cols)
    _common.write_json(name, results, args.out)
    print(f"total {time.perf_counter() - t_start:.0f} s")
    if args.gpu:
        _common.exit_watchdog()


if __name__ == "__main__":
    main()
