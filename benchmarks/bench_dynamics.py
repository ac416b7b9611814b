"""Benchmark: one discrete step + its Jacobians (Fx, Fu) over N nodes, vs Crocoddyl.

JAX side: ``vmap`` over N nodes of ``step_jacobians`` (semi-implicit Euler, analytical
RNEA derivatives + one Cholesky solve), float64 and float32; optionally the plain
``jax.jacfwd`` reference. Crocoddyl side (same robot description, same states/controls):
``IntegratedActionModelEuler(DifferentialActionModelFreeFwdDynamics)`` with thruster
actuation, ``calc`` + ``calcDiff`` per node in a Python loop (and ``calcDiff`` alone).

    python benchmarks/bench_dynamics.py                  # CPU, pinned to one core
    python benchmarks/bench_dynamics.py --gpu --sizes 35 256 4096 --no-crocoddyl
"""

from __future__ import annotations

import argparse

import _common

DT = 0.02


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 35, 256])
    ap.add_argument("--repeats", type=int, default=300)
    ap.add_argument("--gpu", action="store_true", help="do not pin to one CPU core (GPU host)")
    ap.add_argument("--no-crocoddyl", action="store_true")
    ap.add_argument("--no-autodiff", action="store_true", help="skip the jax.jacfwd reference")
    ap.add_argument("--model-npz", default=None, help="robot model file (save_model) instead of the URDF")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    _common.setup(gpu=args.gpu)

    import jax
    import jax.numpy as jnp
    import numpy as np

    from borinot_jax import dynamics as bd

    if args.model_npz:
        desc, model64 = None, bd.load_model_file(args.model_npz, jnp.float64)
        args.no_crocoddyl = True
    else:
        desc = bd.load_description("borinot")
        model64 = bd.build_model(desc, jnp.float64)
    rng = np.random.default_rng(0)
    rows = []
    for n in args.sizes:
        X, U = _common.borinot_states_and_controls(rng, n)
        variants = [("structured", "float64"), ("structured", "float32")]
        if not args.no_autodiff and n == 35:
            variants.append(("autodiff", "float64"))
        fns, compile_s = {}, {}
        for method, dtype in variants:
            dt = jnp.dtype(dtype)
            model = model64.astype(dt)
            f = jax.jit(jax.vmap(lambda x, u, m=model, meth=method: bd.step_jacobians(m, x, u, DT, "euler", meth)))
            Xd, Ud = jnp.asarray(X, dt), jnp.asarray(U, dt)
            c, compiled = _common.compile_seconds(f, Xd, Ud)
            key = f"jax {method} {dtype}"
            compile_s[key] = c
            fns[key] = lambda compiled=compiled, Xd=Xd, Ud=Ud: jax.block_until_ready(compiled(Xd, Ud))
        if not args.no_crocoddyl:
            from tests.crocoddyl_reference import crocoddyl_models as cm

            iam = cm.integrated_model(desc, DT, "euler")
            datas = [iam.createData() for _ in range(n)]

            def croc_full(X=X, U=U, datas=datas):
                for x, u, d in zip(X, U, datas):
                    iam.calc(d, x, u)
                    iam.calcDiff(d, x, u)

            def croc_diff(X=X, U=U, datas=datas):
                for x, u, d in zip(X, U, datas):
                    iam.calcDiff(d, x, u)

            fns["crocoddyl calc+calcDiff"] = croc_full
            fns["crocoddyl calcDiff"] = croc_diff
        times = _common.round_robin(fns, args.repeats if n <= 256 else max(20, args.repeats // 10))
        ref = times.get("crocoddyl calc+calcDiff")
        for key, ts in times.items():
            rows.append({
                "nodes": n, "variant": key, "compile_s": compile_s.get(key),
                "median_ms": 1e3 * _common.median(ts), "p90_ms": 1e3 * _common.percentile(ts, 90),
                "us_per_node": 1e6 * _common.median(ts) / n,
                "ratio_vs_crocoddyl": _common.ratio_of_medians_per_round(ts, ref) if ref else None,
            })
    print(f"\nstep + Jacobians (Fx, Fu), Borinot (nx=17, ndx=16, nu=8), dt={DT} s, semi-implicit Euler")
    _common.print_table(rows, [("nodes", "N", "d"), ("variant", "variant", "s"), ("compile_s", "compile [s]", ".2f"),
                               ("median_ms", "median [ms]", ".3f"), ("p90_ms", "p90 [ms]", ".3f"),
                               ("us_per_node", "us/node", ".2f"), ("ratio_vs_crocoddyl", "x Crocoddyl calc+calcDiff", ".2f")])
    _common.write_json("bench_dynamics", {"machine": _common.machine_info(), "dt": DT, "rows": rows}, args.out)


if __name__ == "__main__":
    main()
