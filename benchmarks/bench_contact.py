"""Benchmark: rigid contacts (issue 18) — a contact step with its Jacobians, and a contact
OCP solved by box-FDDP, against Crocoddyl in the same process.

Steps: ``vmap`` over N = 35 nodes of ``problem.ContactDynamics.step_jacobians`` (semi-
implicit Euler through the KKT contact dynamics, Jacobians by forward mode) for three contact
sets, next to the free dynamics' analytical ``step_jacobians`` and to Crocoddyl's
``IntegratedActionModelEuler(DifferentialActionModelContactFwdDynamics)`` ``calc`` +
``calcDiff`` per node (the same robot, states, controls and contacts).

Solve: the ``perch`` problem of ``tests/crocoddyl_reference/contact_problems.py`` (30 nodes,
the end effector held, the base moved) from the same cold start, ours (compile apart; the
median of repeated solves) and Crocoddyl's ``SolverBoxFDDP``; iterations and costs.

    python benchmarks/bench_contact.py [--repeats 200] [--out results/bench_contact.json]
"""

from __future__ import annotations

import argparse

import _common

DT = 0.02
EE, LINK1 = "flying_arm_2__ee", "flying_arm_2__link1"
SETS = {
    "EE point (3 rows)": [(EE, "point", "world")],
    "EE placement (6 rows)": [(EE, "placement", "local")],
    "EE + link1 points (6 rows)": [(EE, "point", "local"), (LINK1, "point", "world")],
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nodes", type=int, default=35)
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--solve-repeats", type=int, default=20)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    _common.setup()

    import crocoddyl
    import jax
    import jax.numpy as jnp
    import numpy as np
    import pinocchio as pin

    from borinot_jax import dynamics as bd
    from borinot_jax import solvers
    from borinot_jax.dynamics import contact as bc
    from borinot_jax.problem import ContactDynamics
    from tests.crocoddyl_reference import contact_problems as cp
    from tests.crocoddyl_reference import crocoddyl_models as cm

    desc = bd.load_description("borinot")
    model = bd.build_model(desc, jnp.float64)
    n = args.nodes
    rng = np.random.default_rng(0)
    X, U = _common.borinot_states_and_controls(rng, n)
    Xd, Ud = jnp.asarray(X), jnp.asarray(U)

    rows = []
    free = jax.jit(jax.vmap(lambda x, u: bd.step_jacobians(model, x, u, DT, "euler", "structured")))
    c_free, free_c = _common.compile_seconds(free, Xd, Ud)
    state, actuation = cm.state_and_actuation(desc)
    for label, spec in SETS.items():
        contacts = bc.ContactModel.of(model, *spec)
        dyn = ContactDynamics(contacts)
        refs = [(rng.normal(size=3), pin.Quaternion(rng.normal(size=4)).normalized().matrix()) for _ in spec]
        modes = bc.contact_modes(contacts, np.ones((n, len(spec))), position=np.stack([p for p, _ in refs]),
                                 rotation=np.stack([R for _, R in refs]), gains=(10.0, 2.0))
        f = jax.jit(jax.vmap(lambda x, u, mode, dyn=dyn: dyn.step_jacobians(model, x, u, DT, mode)))
        c, compiled = _common.compile_seconds(f, Xd, Ud, modes)
        cc = crocoddyl.ContactModelMultiple(state, actuation.nu)
        for k, ((frame, kind, axes), (p, R)) in enumerate(zip(spec, refs, strict=True)):
            fid = desc.pin_model.getFrameId(frame)
            ref_frame = pin.LOCAL if axes == "local" else pin.LOCAL_WORLD_ALIGNED
            if kind == "point":
                model_c = crocoddyl.ContactModel3D(state, fid, p, ref_frame, actuation.nu, np.array([10.0, 2.0]))
            else:
                model_c = crocoddyl.ContactModel6D(state, fid, pin.SE3(R, p), ref_frame, actuation.nu, np.array([10.0, 2.0]))
            cc.addContact(f"c{k}", model_c)
        dam = crocoddyl.DifferentialActionModelContactFwdDynamics(state, actuation, cc, crocoddyl.CostModelSum(state, actuation.nu))
        iam = crocoddyl.IntegratedActionModelEuler(dam, DT)
        datas = [iam.createData() for _ in range(n)]

        def croc(datas=datas, iam=iam):
            for x, u, d in zip(X, U, datas, strict=True):
                iam.calc(d, x, u)
                iam.calcDiff(d, x, u)

        fns = {"ours contact": lambda compiled=compiled, modes=modes: jax.block_until_ready(compiled(Xd, Ud, modes)),
               "ours free (analytical)": lambda: jax.block_until_ready(free_c(Xd, Ud)),
               "crocoddyl contact": croc}
        times = _common.round_robin(fns, args.repeats)
        ref = times["crocoddyl contact"]
        for key, ts in times.items():
            rows.append({"contacts": label, "variant": key,
                         "compile_s": c if key == "ours contact" else (c_free if key.startswith("ours free") else None),
                         "median_ms": 1e3 * _common.median(ts), "us_per_node": 1e6 * _common.median(ts) / n,
                         "ratio_vs_crocoddyl": _common.ratio_of_medians_per_round(ts, ref)})
    print(f"\ncontact step + Jacobians over N={n} nodes, Borinot, dt={DT} s, semi-implicit Euler, one core")
    _common.print_table(rows, [("contacts", "contacts", "s"), ("variant", "variant", "s"), ("compile_s", "compile [s]", ".2f"),
                               ("median_ms", "median [ms]", ".3f"), ("us_per_node", "us/node", ".2f"),
                               ("ratio_vs_crocoddyl", "x Crocoddyl", ".2f")])

    # the perch OCP
    x0, target = cp.start_and_target(model)
    N = 30
    problem, p_ee, u_h = cp.ours(model, [1] * N, x0, target)
    xs0 = jnp.tile(jnp.asarray(x0), (N + 1, 1))
    us0 = jnp.tile(jnp.asarray(u_h), (N, 1))
    solver = solvers.BoxFDDP(max_iter=200, bound_feedback="keep")  # Crocoddyl's algorithm, iterate for iterate
    t0 = _common.time_call(lambda: jax.block_until_ready(solvers.solve(problem, solver, xs0, us0).xs))
    sol = solvers.solve(problem, solver, xs0, us0)
    shooting = cp.crocoddyl_problem(desc, [1] * N, x0, target, p_ee, u_h)
    croc_solver = crocoddyl.SolverBoxFDDP(shooting)

    def croc_solve():
        croc_solver.solve([x0] * (N + 1), [u_h] * N, 200, False)

    times = _common.round_robin({"ours": lambda: jax.block_until_ready(solvers.solve(problem, solver, xs0, us0).xs),
                                 "crocoddyl": croc_solve}, args.solve_repeats, warmup=1)
    solve = {"nodes": N, "first_call_s": t0, "ours_median_ms": 1e3 * _common.median(times["ours"]),
             "crocoddyl_median_ms": 1e3 * _common.median(times["crocoddyl"]),
             "ratio_vs_crocoddyl": _common.ratio_of_medians_per_round(times["ours"], times["crocoddyl"]),
             "ours_iterations": int(sol.iterations), "crocoddyl_iterations": croc_solver.iter + 1,
             "ours_cost": float(sol.cost), "crocoddyl_cost": croc_solver.cost, "ours_status": solvers.Status(int(sol.status)).name}
    print(f"\nperch OCP ({N} nodes), box-FDDP cold start")
    for k, v in solve.items():
        print(f"  {k}: {v:.6g}" if isinstance(v, float) else f"  {k}: {v}")
    _common.write_json("bench_contact", {"machine": _common.machine_info(), "dt": DT, "rows": rows, "perch": solve}, args.out)


if __name__ == "__main__":
    main()
