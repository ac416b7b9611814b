"""The FDDP rollout's three compiled forms (``solvers.RolloutKernel``): compile and run time
against the size of the node's scalar program, and against the batch (issue 15).

``scan`` is the ``lax.scan`` over the nodes; ``fused`` the node's step as scalar code in one
Pallas/Triton kernel (one GPU thread per (problem, step length) lane); ``lanes`` the same
scalar code as XLA ops on lane vectors. Three node programs of growing size isolate what the
kernel compiler's time grows with (the first call on an H200 did not finish compiling the
Borinot step in 4.6 minutes):

- ``euclidean``: a gap shift and a feedback on R^17 (≈ 340 lane operations);
- ``feedback``: the same on the Borinot state manifold (quaternion exp/log: ≈ 720);
- ``borinot``: the whole node of the 255-node ``bench_sagittal`` mission with its dynamics
  step (≈ 4 060).

A compile cannot be interrupted from Python: ``gpu_run.sh rollout`` runs each program in its
own process under ``timeout``, ``fused`` last. Lanes = batch × 10 step lengths; ``x rel.
diff``: the trial states against the first kernel of the row's group.

    python benchmarks/bench_rollout.py --gpu --model-npz benchmarks/results/borinot_model.npz
"""

from __future__ import annotations

import argparse
import time

import _common


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gpu", action="store_true")
    ap.add_argument("--model-npz", default=None)
    ap.add_argument("--programs", nargs="+", default=["euclidean", "feedback", "borinot"])
    ap.add_argument("--kernels", nargs="+", default=["lanes", "scan", "fused"],
                    help="lanes | scan | fused; lanes_uK / scan_uK: the node loop unrolled K nodes per iteration")
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 1024])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--budget-s", type=float, default=None, help="skip the remaining cases after this many seconds")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    _common.setup(gpu=args.gpu)
    t_start = time.perf_counter()

    import jax
    import jax.numpy as jnp
    import numpy as np

    from borinot_jax import dynamics as bd
    from borinot_jax._scalar_program import op_count
    from borinot_jax.solvers._rollout_fused import batched_rollout
    from tests.crocoddyl_reference import bench_sagittal

    model = (bd.load_model_file(args.model_npz, jnp.float64) if args.model_npz
             else bd.build_model(bd.load_description("borinot")))
    problem, xs0, us0 = bench_sagittal.ours(model)
    dyn = problem.dynamics
    xs, us = jnp.asarray(xs0), jnp.asarray(us0)
    N, nu = us.shape
    nx = xs.shape[1]
    ndx = nx - 1
    rng = np.random.default_rng(0)
    k = jnp.asarray(0.05 * rng.normal(size=(N, nu)))
    K = jnp.asarray(0.002 * rng.normal(size=(N, nu, ndx)))
    fs = jnp.asarray(1e-4 * rng.normal(size=(N, ndx)))
    params, param_tree = jax.tree_util.tree_flatten(problem.params)

    def euclidean(x, x_bar, u_bar, kk, KK, f, lb, ub, dt, alpha, *p):
        x_try = x + (alpha - 1.0) * jnp.concatenate([f, f[:1]])
        u_try = jnp.clip(u_bar + alpha * kk + KK @ (x_try - x_bar)[:ndx], lb, ub)
        return x_try * (1.0 - 1e-3 * dt), x_try, u_try

    def feedback(x, x_bar, u_bar, kk, KK, f, lb, ub, dt, alpha, *p):
        x_try = dyn.integrate(x, (alpha - 1.0) * f)
        u_try = jnp.clip(u_bar + alpha * kk + KK @ dyn.difference(x_bar, x_try), lb, ub)
        return dyn.integrate(x_try, dt * jnp.concatenate([x_try[nx - ndx:], x_try[:1]])[:ndx] * 1e-3), x_try, u_try

    def borinot(x, x_bar, u_bar, kk, KK, f, lb, ub, dt, alpha, *p):
        x_try = dyn.integrate(x, (alpha - 1.0) * f)
        u_try = jnp.clip(u_bar + alpha * kk + KK @ dyn.difference(x_bar, x_try), lb, ub)
        return dyn.step(jax.tree_util.tree_unflatten(param_tree, p), x_try, u_try, dt, None), x_try, u_try

    programs = {"euclidean": euclidean, "feedback": feedback, "borinot": borinot}
    node_inputs = (xs[:-1], us, k, K, fs, problem.u_lb, problem.u_ub, problem.dt)

    def rollout_of(fn, kernel):
        kind, _, unroll = kernel.partition("_u")  # "lanes_u4": the loop unrolled 4 nodes per iteration
        unroll = int(unroll or 1)

        def one(alpha):
            if kind == "scan":
                def body(x, inp):
                    x_next, x_try, u_try = fn(x, *inp, alpha, *params)
                    return x_next, (x_try, u_try)
                x_last, (x_try, u_try) = jax.lax.scan(body, problem.x0, node_inputs, unroll=unroll)
                return x_try, u_try, x_last
            backend = "triton" if kind == "fused" else "xla"
            return batched_rollout(lambda x, *leaves: fn(x, *leaves), backend=backend, unroll=unroll)(
                problem.x0, node_inputs, (alpha,) + tuple(params))
        return jax.jit(jax.vmap(one))

    S = jax.ShapeDtypeStruct
    example = [S((nx,), xs.dtype)] + [S(a.shape[1:], a.dtype) for a in node_inputs] + [S((), xs.dtype)] + [
        S(p.shape, p.dtype) for p in params]
    results = {"machine": _common.machine_info(), "args": vars(args), "rows": []}
    rows = results["rows"]
    for prog in args.programs:
        ops = op_count(programs[prog], *example)
        for B in args.batch:
            alphas = jnp.tile(0.5 ** jnp.arange(10.0), B)
            ref = None
            for kernel in args.kernels:
                row = {"program": prog, "lane_ops": ops, "batch": B, "lanes": 10 * B, "kernel": kernel}
                if args.budget_s is not None and time.perf_counter() - t_start > args.budget_s:
                    row["skipped"] = "time budget"
                    rows.append(row)
                    continue
                fn = rollout_of(programs[prog], kernel)
                t = time.perf_counter()
                compiled = fn.lower(alphas).compile()
                row["compile_s"] = time.perf_counter() - t
                out = jax.block_until_ready(compiled(alphas))
                ts = []
                for _ in range(args.repeats):
                    t = time.perf_counter()
                    jax.block_until_ready(compiled(alphas))
                    ts.append(time.perf_counter() - t)
                row["run_ms"] = 1e3 * float(np.median(ts))
                if ref is None:
                    ref = out
                else:
                    row["x_rel_diff"] = float(jnp.max(jnp.abs(out[0] - ref[0])) / jnp.max(jnp.abs(ref[0])))
                rows.append(row)
                print("  " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()),
                      flush=True)
                _common.write_json("bench_rollout" + ("_gpu" if args.gpu else ""), results, args.out)
    cols = [("program", "program", "s"), ("lane_ops", "lane ops", "d"), ("batch", "B", "d"), ("kernel", "kernel", "s"),
            ("compile_s", "compile [s]", ".1f"), ("run_ms", "run [ms]", ".3f"), ("x_rel_diff", "x rel. diff", ".1e")]
    print()
    _common.print_table([r for r in rows if "skipped" not in r], cols)
    _common.write_json("bench_rollout" + ("_gpu" if args.gpu else ""), results, args.out)
    print(f"total {time.perf_counter() - t_start:.0f} s")
    if args.gpu:
        _common.exit_watchdog()


if __name__ == "__main__":
    main()
