"""Benchmark: Rail-MPC ticks (35 nodes x 20 ms) in closed loop, ours vs a Crocoddyl Rail-MPC.

Both controllers track the offline sagittal_2.0 optimum in the same MuJoCo plant (1 kHz,
400 Hz tracking with the solver's feedback gains, MPC at 100 Hz), with 1, 2 and 3 solver
iterations per tick. A tick includes, on both sides, the reference update (interpolated
on the manifold), the warm-start shift and the solve.

- closed loop: per-tick solve time median / p90 / p99 / max and position RMS per side;
- interleaved replay: the ticks of the first closed loop are replayed on both controllers
  round-robin, so the time ratio is measured under the same machine state;
- ``--gpu``: a batch of closed-loop simulations of the whole mission (MJX plants + our MPC
  in one vmapped scan), time per simulated second.

    python benchmarks/bench_mpc.py
    python benchmarks/bench_mpc.py --gpu --bundle benchmarks/results/gpu_bundle.npz --batch 1 256
"""

from __future__ import annotations

import argparse
import time

import _common

ITERATIONS = (1, 2, 3)


class CrocoddylRail:
    """The same Rail-MPC in Crocoddyl: state residual (weighted quad) + control residual."""

    def __init__(self, desc, xs_ref, us_ref, dt_ref, u_hover, iterations, horizon=35, dt=0.02):
        import crocoddyl
        import numpy as np

        from borinot_jax.mpc.rail import RAIL_CONTROL_WEIGHT, rail_state_weights
        from tests.crocoddyl_reference.crocoddyl_models import integrated_model, state_and_actuation

        self.state, actuation = state_and_actuation(desc)
        self.xs_ref, self.us_ref, self.dt_ref, self.u_hover = np.asarray(xs_ref), np.asarray(us_ref), dt_ref, np.asarray(u_hover)
        self.N, self.dt, self.iterations = horizon, dt, iterations
        w = rail_state_weights(desc.pin_model.nv - 6)
        self.track = []
        models = []
        for k in range(horizon + 1):
            costs = crocoddyl.CostModelSum(self.state, actuation.nu)
            res = crocoddyl.ResidualModelState(self.state, self.state.zero(), actuation.nu)
            costs.addCost("track", crocoddyl.CostModelResidual(self.state, crocoddyl.ActivationModelWeightedQuad(w), res),
                          1.0 if k < horizon else 10.0)
            if k < horizon:
                ctrl = crocoddyl.ResidualModelControl(self.state, self.u_hover)
                costs.addCost("reg_control", crocoddyl.CostModelResidual(self.state, crocoddyl.ActivationModelQuad(actuation.nu), ctrl),
                              RAIL_CONTROL_WEIGHT)
            self.track.append(res)
            models.append(integrated_model(desc, dt if k < horizon else 0.0, "euler", costs, self.state, actuation))
        self.problem = crocoddyl.ShootingProblem(self.state.zero(), models[:-1], models[-1])
        self.solver = crocoddyl.SolverBoxFDDP(self.problem)
        self.solver.th_stop = 1e-300  # exactly `iterations` per tick, as ours (constant latency)
        self.xs = [self.state.zero()] * (horizon + 1)
        self.us = [self.u_hover.copy() for _ in range(horizon)]
        self.t_plan = None

    def _ref_state(self, t):
        import numpy as np

        M = self.us_ref.shape[0]
        s = t / self.dt_ref
        if s >= M:
            x = self.xs_ref[-1].copy()
            q = x[3:7]
            yaw = np.arctan2(2 * (q[3] * q[2] + q[0] * q[1]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))
            x[3:7] = [0, 0, np.sin(yaw / 2), np.cos(yaw / 2)]
            x[9:] = 0.0
            return x
        i = min(int(np.floor(s)), M - 1)
        a = min(max(s - i, 0.0), 1.0)
        return self.state.integrate(self.xs_ref[i], a * self.state.diff(self.xs_ref[i], self.xs_ref[i + 1]))

    def _plan_state(self, t):
        s = (t - self.t_plan) / self.dt
        i = min(max(int(s), 0), self.N - 1)
        a = min(max(s - i, 0.0), 1.0)
        return self.state.integrate(self.xs[i], a * self.state.diff(self.xs[i], self.xs[i + 1]))

    def tick(self, x, t):
        """Reference update, warm-start shift, solve; returns (u0, xs, us, K in our sign)."""
        import numpy as np

        for k in range(self.N + 1):
            self.track[k].reference = self._ref_state(t + k * self.dt)
        if self.t_plan is None:
            xs_ws = [self._ref_state(t + k * self.dt) for k in range(self.N + 1)]
            us_ws = [self.u_hover.copy() for _ in range(self.N)]
        else:
            xs_ws, us_ws = [], []
            for k in range(self.N + 1):
                tk = t + k * self.dt
                beyond = tk > self.t_plan + self.N * self.dt
                xs_ws.append(self._ref_state(tk) if beyond else self._plan_state(tk))
                if k < self.N:
                    j = min(int((tk - self.t_plan) / self.dt), self.N - 1)
                    us_ws.append(self.u_hover.copy() if beyond else self.us[j].copy())
        self.problem.x0 = np.asarray(x, float)
        self.solver.solve(xs_ws, us_ws, self.iterations, False)
        self.xs, self.us, self.t_plan = list(self.solver.xs), list(self.solver.us), t
        K = -np.array(self.solver.K)  # Crocoddyl: u = us - K dx
        return np.array(self.us[0]), np.array(self.xs), np.array(self.us), K


def closed_loop_crocoddyl(ctrl: CrocoddylRail, plant, duration, lb, ub):
    """The closed loop of sim.closed_loop with a Crocoddyl controller (same schedule)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from borinot_jax.mpc import tracking_control

    track = jax.jit(lambda xs, us, K, tp, x, t: tracking_control(xs, us, K, tp, ctrl.dt, x, t, lb, ub))
    n = int(round(duration / plant.options.timestep_s))
    pos_err, solve_ms = [], []
    next_mpc = next_track = 0.0
    u = ctrl.u_hover
    plan = None
    for k in range(n):
        t = k * plant.options.timestep_s
        if t >= next_mpc - 1e-12:
            x = plant.measure()
            start = time.perf_counter()
            _, xs, us, K = ctrl.tick(x, t)
            solve_ms.append(1e3 * (time.perf_counter() - start))
            plan = (jnp.asarray(xs), jnp.asarray(us), jnp.asarray(K), jnp.asarray(t))
            next_mpc += 0.01
        if t >= next_track - 1e-12:
            u = np.asarray(track(*plan, jnp.asarray(plant.measure()), jnp.asarray(t)))
            next_track += 0.0025
        pos_err.append(np.linalg.norm(plant.state()[:3] - ctrl._ref_state(t)[:3]))
        plant.step(u)
    e = np.array(pos_err)
    return np.array(solve_ms), float(np.sqrt(np.mean(e**2)))


def stats(ms):
    import numpy as np

    return {"median": float(np.median(ms)), "p90": float(np.percentile(ms, 90)), "p99": float(np.percentile(ms, 99)), "max": float(np.max(ms))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gpu", action="store_true")
    ap.add_argument("--bundle", default=None, help="GPU: npz with the model, MJCF and offline solution")
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 16])
    ap.add_argument("--no-crocoddyl", action="store_true")
    ap.add_argument("--replay", type=int, default=200, help="ticks replayed for the interleaved timing")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    _common.setup(gpu=args.gpu)

    import jax
    import jax.numpy as jnp
    import numpy as np

    from borinot_jax import dynamics as bd
    from borinot_jax import mpc as bm

    results = {"machine": _common.machine_info(), "closed_loop": [], "replay": [], "batched": []}
    if args.bundle:
        b = np.load(args.bundle)
        import tempfile

        with tempfile.NamedTemporaryFile(suffix=".npz") as f:
            f.write(b["model_npz"].tobytes())
            f.flush()
            model = bd.load_model_file(f.name)
        xs, us, u_hover, dt_ref, mjcf = b["xs"], b["us"], b["u_hover"], float(b["dt"]), str(b["mjcf"])
        desc, duration = None, float(b["duration"])
    else:
        from borinot_jax import missions, solvers
        from borinot_jax.sim.mujoco_model import mjcf as make_mjcf

        spec = missions.load_mission("sagittal_2.0")
        m = missions.compile_mission(spec)
        sol = solvers.solve(m.problem, solvers.BoxFDDP(max_iter=spec.max_iter), m.xs_init, m.us_init)
        xs, us = m.trim(sol.xs, sol.us)
        model, u_hover, dt_ref, desc, duration = m.model, m.u_hover, spec.dt, spec.robot.description, spec.duration_s + 1.0
        mjcf = make_mjcf(desc)
        buf = _common.RESULTS_DIR / "_model_tmp.npz"
        bd.save_model(model, buf)
        np.savez(_common.RESULTS_DIR / "gpu_bundle.npz", xs=xs, us=us, u_hover=u_hover, dt=dt_ref, mjcf=np.array(mjcf),
                 duration=duration, model_npz=np.frombuffer(buf.read_bytes(), np.uint8))
        buf.unlink()

    if not args.gpu:
        from borinot_jax.sim.closed_loop import run_closed_loop
        from borinot_jax.sim.plant import MujocoPlant

        use_croc = not args.no_crocoddyl
        rows = []
        for iters in ITERATIONS:
            ctrl = bm.rail_mpc(model, xs, us, dt_ref, u_hover, iterations=iters)
            t0 = time.perf_counter()
            ctrl.compile(xs[0])
            compile_s = time.perf_counter() - t0
            res = run_closed_loop(ctrl, MujocoPlant(desc, xs[0]), duration)
            s = res.summary()
            row = {"iterations": iters, "side": "borinot_jax", "compile_s": compile_s, "pos_rms_m": s["pos_rms_m"], **s["solve_ms"],
                   "overruns": s["overruns"]}
            rows.append(row)
            results["closed_loop"].append(row)
            croc = None
            if use_croc:
                croc = CrocoddylRail(desc, xs, us, dt_ref, u_hover, iters)
                ms, rms = closed_loop_crocoddyl(croc, MujocoPlant(desc, xs[0]), duration, ctrl.params.u_lb, ctrl.params.u_ub)
                crow = {"iterations": iters, "side": "Crocoddyl", "pos_rms_m": rms, **stats(ms), "overruns": int(np.sum(ms > 10))}
                rows.append(crow)
                results["closed_loop"].append(crow)
            # interleaved replay of recorded ticks (same inputs on both sides)
            idx = np.linspace(0, len(res.mpc_t) - 1, min(args.replay, len(res.mpc_t))).astype(int)
            ticks = [(res.mpc_t[i], res.xs[int(round(res.mpc_t[i] / 1e-3))]) for i in idx]
            state = ctrl.init(xs[0])
            croc2 = CrocoddylRail(desc, xs, us, dt_ref, u_hover, iters) if use_croc else None
            t_ours, t_croc = [], []
            for t, x in ticks:
                a = time.perf_counter()
                out = ctrl.step(state, jnp.asarray(x), t)
                jax.block_until_ready(out.u0)
                t_ours.append(time.perf_counter() - a)
                state = out.state
                if croc2 is not None:
                    a = time.perf_counter()
                    croc2.tick(x, t)
                    t_croc.append(time.perf_counter() - a)
            rep = {"iterations": iters, "ticks": len(ticks), "ours_median_ms": 1e3 * float(np.median(t_ours)),
                   "ours_p99_ms": 1e3 * float(np.percentile(t_ours, 99))}
            if t_croc:
                rep.update(crocoddyl_median_ms=1e3 * float(np.median(t_croc)), crocoddyl_p99_ms=1e3 * float(np.percentile(t_croc, 99)),
                           ratio_median=float(np.median(np.array(t_ours) / np.array(t_croc))))
            results["replay"].append(rep)
            print(f"  iterations {iters}: ours median {rep['ours_median_ms']:.2f} ms" +
                  (f", Crocoddyl {rep['crocoddyl_median_ms']:.2f} ms, ratio {rep['ratio_median']:.2f}" if t_croc else ""), flush=True)
        print("\nRail-MPC closed loop on sagittal_2.0 (MuJoCo plant, 35 x 20 ms, 100 Hz; tick = reference update + shift + solve)")
        _common.print_table(rows, [("iterations", "iters", "d"), ("side", "controller", "s"), ("pos_rms_m", "pos RMS [m]", ".4f"),
                                   ("median", "median [ms]", ".3f"), ("p90", "p90 [ms]", ".3f"), ("p99", "p99 [ms]", ".3f"),
                                   ("max", "max [ms]", ".2f"), ("overruns", "overruns", "d")])
        print("\ninterleaved replay of the same ticks")
        _common.print_table(results["replay"], [("iterations", "iters", "d"), ("ticks", "ticks", "d"), ("ours_median_ms", "ours median [ms]", ".3f"),
                                                ("ours_p99_ms", "ours p99 [ms]", ".3f"), ("crocoddyl_median_ms", "Crocoddyl median [ms]", ".3f"),
                                                ("crocoddyl_p99_ms", "Crocoddyl p99 [ms]", ".3f"), ("ratio_median", "x Crocoddyl", ".2f")])
    from borinot_jax.sim.batched import make_batched_runner

    ctrl = bm.rail_mpc(model, xs, us, dt_ref, u_hover, iterations=1)
    runner = make_batched_runner(ctrl, mjcf, duration)
    rng = np.random.default_rng(0)
    for B in args.batch:
        ms, dx = 1 + 0.05 * rng.uniform(-1, 1, B), 0.02 * rng.normal(size=(B, 3))
        force = np.zeros((B, 3))
        t0 = time.perf_counter()
        r = runner(ms, dx, force)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        r = runner(ms, dx, force)
        run_s = time.perf_counter() - t0
        row = {"batch": B, "simulated_s": duration, "first_call_s": first, "run_s": run_s, "s_per_simulated_s": run_s / duration,
               "sim_s_per_s": B * duration / run_s, "rms_median_m": float(np.median(r.position_rms)),
               "rms_max_m": float(np.max(r.position_rms)), "fallbacks": int(r.fallback.sum())}
        results["batched"].append(row)
        print(f"  batch {B}: {run_s:.2f} s for {duration:.1f} s simulated each", flush=True)
    print("\nbatched closed loops (MJX plants + Rail-MPC in one vmapped scan; masses +-5 %, offsets 2 cm)")
    _common.print_table(results["batched"], [("batch", "B", "d"), ("first_call_s", "first call [s]", ".1f"), ("run_s", "run [s]", ".2f"),
                                             ("s_per_simulated_s", "wall s / simulated s", ".3f"), ("sim_s_per_s", "simulated s per s", ".1f"),
                                             ("rms_median_m", "RMS median [m]", ".4f"), ("rms_max_m", "RMS max [m]", ".4f"),
                                             ("fallbacks", "fallbacks", "d")])
    _common.write_json("bench_mpc" + ("_gpu" if args.gpu else ""), results, args.out)


if __name__ == "__main__":
    main()
