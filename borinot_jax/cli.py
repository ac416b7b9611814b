"""The ``borinot`` command line.

Examples::

    borinot missions                                   # list the bundled missions
    borinot solve sagittal_2.0 --plot out/             # solve, save out/.. figures
    borinot solve my_mission.yaml --out traj.npz --max-iter 100 --json

``solve`` validates the mission file (errors name the file, key and expectation; exit 2),
compiles the problem (cached on disk under ``~/.cache/borinot_jax``; ``--cache-dir`` or
``BORINOT_CACHE_DIR`` to move it, ``--no-cache`` to disable), solves it with box-FDDP
showing one line per iteration, and saves the trajectory. The exit status is 0 when the
solver converged and 3 when it did not (the trajectory is still saved).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

EXIT_OK, EXIT_BAD_INPUT, EXIT_NOT_CONVERGED = 0, 2, 3


def _setup_jax(args) -> None:
    from ._cpu import configure_cpu_process

    configure_cpu_process()
    import jax

    jax.config.update("jax_enable_x64", not getattr(args, "float32", False))
    if not getattr(args, "no_cache", False):
        cache = args.cache_dir or os.environ.get("BORINOT_CACHE_DIR") or str(Path.home() / ".cache" / "borinot_jax" / "xla")
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def _stages_table(spec):
    t, out = 0.0, []
    for s in spec.stages:
        out.append((s.name, t, t + s.nodes * spec.dt, s.kind))
        t += s.nodes * spec.dt
    return out


def cmd_missions(args) -> int:
    from .missions import bundled_missions, load_mission

    print(f"{'mission':16s} {'nodes':>5s} {'time [s]':>8s}  description")
    for name in bundled_missions():
        spec = load_mission(name)
        print(f"{name:16s} {spec.n_nodes:5d} {spec.duration_s:8.2f}  {spec.description}")
    return EXIT_OK


def save_trajectory(path, mission, sol, xs, us, extra: dict) -> Path:
    import numpy as np

    from .solvers import Status

    model = mission.model
    meta = {
        "mission": mission.spec.name, "source": mission.spec.source, "robot": model.name,
        "status": Status(int(sol.status)).name, "cost": float(sol.cost), "iterations": int(sol.iterations),
        "integrator": mission.spec.integrator, "dt_s": mission.spec.dt,
        "state_layout": "x = [p (3), quat xyzw (4), q_joints (nj), v_base (3, base frame), w_base (3, base frame), dq (nj)]",
        "control_layout": "u = [rotor thrusts (nr) [N], joint torques (nj) [N m]]",
        "joint_names": list(model.joint_names), "rotor_names": list(model.rotor_names),
        "stages": [[n, t0, t1, k] for n, t0, t1, k in _stages_table(mission.spec)], **extra,
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, xs=xs, us=us, t=mission.times, dt=mission.spec.dt, K=np.asarray(sol.K)[: mission.n_nodes],
             metadata=np.array(json.dumps(meta)))
    return path


def load_trajectory(path) -> dict:
    """Read a file written by ``borinot solve --out`` (arrays + parsed metadata)."""
    import numpy as np

    with np.load(path) as f:
        out = {k: f[k] for k in f.files if k != "metadata"}
        out["metadata"] = json.loads(str(f["metadata"]))
    return out


def solve_with_progress(mission, solver, log=None, max_iter=None):
    """Solve a compiled mission, printing one line per iteration through ``log``.

    ``max_iter`` (default ``solver.max_iter``) may stop the loop before the solver's own
    limit, without another compilation.

    The loop runs on the host around a jitted iteration (so every compiled piece can be
    stored in the persistent cache, which a host callback inside the loop would prevent).

    Returns:
      (Solution, compile seconds, solve seconds after compilation).
    """
    import jax

    from .solvers import fddp

    p, xs0, us0 = mission.problem, mission.xs_init, mission.us_init
    t0 = time.perf_counter()
    init = jax.jit(lambda p, s, x, u: fddp.initial_state(p, s, x, u, False)).lower(p, solver, xs0, us0).compile()
    state = init(p, solver, xs0, us0)
    step = jax.jit(fddp.step, donate_argnums=(2,)).lower(p, solver, state).compile()
    finish = jax.jit(fddp.finish).lower(p, solver, state).compile()
    compile_s = time.perf_counter() - t0
    if log:
        log(f"compiled in {compile_s:.1f} s")
        log(fddp.ITERATION_HEADER)
    t0 = time.perf_counter()
    state = init(p, solver, xs0, us0)
    limit = min(max_iter or solver.max_iter, solver.max_iter)
    for i in range(limit):
        state = step(p, solver, state)
        lg, status, iteration = jax.device_get((state.log, state.status, state.iteration))
        if log:
            fddp.print_iteration(i, lg.cost[i], lg.stop[i], lg.step[i], lg.reg[i], lg.gap[i])
        running = (status == fddp.RUNNING or (status == 0 and not solver.terminate)) and iteration < limit
        if not running:
            break
    sol = jax.block_until_ready(finish(p, solver, state))
    return sol, compile_s, time.perf_counter() - t0


def cmd_solve(args) -> int:
    from ._validate import ConfigError

    try:
        from .missions import load_mission

        spec = load_mission(args.mission)  # validated before any JAX runs
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    _setup_jax(args)
    import jax
    import jax.numpy as jnp

    from . import solvers
    from .analysis import analyse
    from .missions import compile_mission

    log = (lambda *a: print(*a, file=sys.stderr, flush=True)) if args.json else (lambda *a: print(*a, flush=True))
    log(f"mission {spec.name}: {spec.n_nodes} nodes x {spec.dt * 1e3:g} ms ({spec.duration_s:.2f} s), robot {spec.robot.description.name}, {spec.integrator}")
    mission = compile_mission(spec)
    if args.float32:
        mission = compile_mission(spec, mission.model.astype(jnp.float32))
    # The compiled program depends on the mission only; --max-iter stops the host loop.
    max_iter = args.max_iter or spec.max_iter
    solver = solvers.BoxFDDP(max_iter=max(spec.max_iter, max_iter), **({"th_stop": spec.th_stop} if spec.th_stop else {}))
    sol, compile_s, solve_s = solve_with_progress(mission, solver, None if args.quiet else log, max_iter)
    status = solvers.Status(int(sol.status))
    xs, us = mission.trim(sol.xs, sol.us)
    if args.quiet:
        log(f"compiled in {compile_s:.1f} s")
    log(f"{status.name.lower()} after {int(sol.iterations)} iterations in {solve_s:.3f} s: cost {float(sol.cost):.6g}, "
        f"stop {float(sol.stop):.2e}, max gap {float(sol.gap):.2e}")
    if status != solvers.Status.CONVERGED:
        log(f"warning: {status.message}")

    out = Path(args.out) if args.out else Path(f"{spec.name}.npz")
    power = spec.robot.description.power_model  # declared by the platform file (bundled Borinot ones)
    a = analyse(mission.model, xs, us, spec.dt, power and dataclasses.replace(power, battery_voltage_v=args.battery_voltage))
    summary = {"peak_pitch_deg": float(abs(a.rpy[:, 1]).max() * 57.29577951308232),
               "peak_roll_deg": float(abs(a.rpy[:, 0]).max() * 57.29577951308232),
               "energy_kj": float(a.energy[-1] / 1e3), "peak_power_w": float(a.power.max())}
    save_trajectory(out, mission, sol, xs, us, {"compile_s": compile_s, "solve_s": solve_s, **summary})
    log(f"saved {out}  (energy {summary['energy_kj']:.2f} kJ, peak power {summary['peak_power_w']:.0f} W, "
        f"peak pitch {summary['peak_pitch_deg']:.1f} deg)")
    plots = []
    if args.plot:
        from .plots import mission_figures

        m = mission.model
        plots = [str(p) for p in mission_figures(a, _stages_table(spec), args.plot, spec.name, jnp.asarray(m.thrust_bounds),
                                                 jnp.asarray(m.torque_bounds), m.joint_names)]
        log(f"figures: {', '.join(plots)}")
    if args.json:
        print(json.dumps({"status": status.name.lower(), "cost": float(sol.cost), "iterations": int(sol.iterations),
                          "nodes": spec.n_nodes, "compile_s": compile_s, "solve_s": solve_s, "out": str(out),
                          "plots": plots, "mission": spec.name, "stop": float(sol.stop), "gap": float(sol.gap), **summary}))
    return EXIT_OK if status == solvers.Status.CONVERGED else EXIT_NOT_CONVERGED


def _disturbances(specs):
    """--disturbance START,DURATION,FX,FY,FZ[,TX,TY,TZ] (s, s, N, N m, world frame)."""
    from .sim.plant import Disturbance

    out = []
    for s in specs or []:
        v = [float(a) for a in s.split(",")]
        if len(v) not in (5, 8):
            raise ValueError(f"--disturbance {s!r}: expected START,DURATION,FX,FY,FZ[,TX,TY,TZ]")
        out.append(Disturbance(v[0], v[1], tuple(v[2:5]), tuple(v[5:8]) if len(v) == 8 else (0.0, 0.0, 0.0)))
    return tuple(out)


def _noise(spec):
    """--noise KEY=STD,... with keys from borinot_jax.sim.plant.NOISE_GROUPS."""
    from .sim.plant import NOISE_GROUPS

    out = {}
    for item in (spec or "").split(","):
        if not item:
            continue
        k, _, v = item.partition("=")
        if k not in NOISE_GROUPS:
            raise ValueError(f"--noise: unknown group {k!r}; expected one of {', '.join(NOISE_GROUPS)}")
        out[k] = float(v)
    return out


def cmd_simulate(args) -> int:
    from ._validate import ConfigError

    try:
        from .missions import load_mission

        spec = load_mission(args.mission)
        disturbances, noise = _disturbances(args.disturbance), _noise(args.noise)
    except (ConfigError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    _setup_jax(args)
    import numpy as np

    from . import mpc as bm
    from . import solvers
    from .missions import compile_mission
    from .sim.closed_loop import run_closed_loop
    from .sim.plant import MujocoPlant, PlantOptions

    log = (lambda *a: print(*a, file=sys.stderr, flush=True)) if args.json else (lambda *a: print(*a, flush=True))
    mission = compile_mission(spec)
    solver = solvers.BoxFDDP(max_iter=spec.max_iter)
    log(f"offline: solving {spec.name} ({spec.n_nodes} nodes) ...")
    sol, compile_s, solve_s = solve_with_progress(mission, solver, None)
    off_status = solvers.Status(int(sol.status))
    log(f"offline: {off_status.name.lower()}, cost {float(sol.cost):.6g}, {int(sol.iterations)} iterations "
        f"(compile {compile_s:.1f} s, solve {solve_s:.3f} s)")
    if off_status != solvers.Status.CONVERGED:
        log(f"error: the offline problem did not converge ({off_status.message})")
        return EXIT_NOT_CONVERGED
    xs, us = mission.trim(sol.xs, sol.us)
    kw = dict(iterations=args.iters, horizon=args.horizon)
    if args.controller == "rail":
        ctrl = bm.rail_mpc(mission.model, xs, us, spec.dt, mission.u_hover, **kw)
    elif args.controller == "weighted":
        ctrl = bm.weighted_mpc(mission, xs, us, **kw)
    else:
        ctrl = bm.carrot_mpc(mission, xs, us, **kw)
    opts = PlantOptions(mass_scale=args.mass_scale, rotor_time_constant_s=args.rotor_lag, noise_std=noise,
                        delay_s=args.delay, disturbances=disturbances, seed=args.seed)
    plant = MujocoPlant(spec.robot.description, xs[0], opts)
    t0 = time.perf_counter()
    ctrl.compile(xs[0])
    log(f"MPC ({args.controller}, {args.horizon} x {ctrl.config.dt * 1e3:g} ms, {args.iters} iteration(s)) compiled in "
        f"{time.perf_counter() - t0:.1f} s; running the closed loop for {spec.duration_s + args.extra_time:.2f} s ...")
    res = run_closed_loop(ctrl, plant, spec.duration_s + args.extra_time, tracking_mode=args.tracking)
    summary = res.summary()
    ee = _ee_errors(mission, res)
    if ee is not None:
        summary["ee_rms_m"], summary["ee_max_m"] = ee
    summary["status"] = "ok" if summary["fallbacks"] == 0 and np.all(np.isfinite(res.xs)) else "fallbacks"
    sm = summary["solve_ms"]
    log(f"base position error vs reference: RMS {summary['pos_rms_m'] * 100:.2f} cm, max {summary['pos_max_m'] * 100:.2f} cm")
    if ee is not None:
        log(f"end-effector error in EE tasks: RMS {ee[0] * 100:.2f} cm, max {ee[1] * 100:.2f} cm")
    log(f"MPC solve [ms]: median {sm['median']:.2f}, p90 {sm['p90']:.2f}, p99 {sm['p99']:.2f}, max {sm['max']:.2f}; "
        f"overruns of {1e3 / 100:.0f} ms: {summary['overruns']}/{summary['ticks']}; fallbacks {summary['fallbacks']}; "
        f"saturated {100 * summary['saturation_fraction']:.1f} % of control updates")
    out = Path(args.out) if args.out else Path(f"{spec.name}_closed_loop.npz")
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(out, t=res.t, xs=res.xs, us=res.us, x_ref=res.x_ref, mpc_t=res.mpc_t, solve_ms=res.solve_ms,
             status=res.status, fallback=res.fallback, summary=np.array(json.dumps(summary)))
    summary["out"] = str(out)
    plots = []
    if args.plot:
        from .plots import closed_loop_figures

        plots = [str(p) for p in closed_loop_figures(res, args.plot, f"{spec.name} ({args.controller} MPC)", mission.model)]
        log(f"figures: {', '.join(plots)}")
    summary["plots"] = plots
    if args.json:
        print(json.dumps(summary))
    return EXIT_OK if summary["status"] == "ok" else EXIT_NOT_CONVERGED


def _ee_errors(mission, res):
    """(RMS, max) EE position error during stages with an end-effector translation task."""
    import jax.numpy as jnp
    import numpy as np

    from .dynamics import frame_placement

    model, spec = mission.model, mission.spec
    t, errs = 0.0, []
    for stage in spec.stages:
        t1 = t + stage.nodes * spec.dt
        for term in stage.terms:
            if term.kind == "frame_translation" and term.weight > 0:
                f = model.frame_id(term.frame)
                mask = (res.t >= t) & (res.t < t1)
                for x in res.xs[mask][::5]:
                    p = np.asarray(frame_placement(model, jnp.asarray(x[: model.nq]), f)[1])
                    errs.append(np.linalg.norm(p - term.ref))
        t = t1
    if not errs:
        return None
    e = np.array(errs)
    return float(np.sqrt(np.mean(e**2))), float(e.max())


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="borinot", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    m = sub.add_parser("missions", help="list the bundled missions")
    m.set_defaults(func=cmd_missions)
    s = sub.add_parser("solve", help="solve a mission (bundled name or YAML path)")
    s.add_argument("mission")
    s.add_argument("--out", help="trajectory file (.npz; default <mission>.npz)")
    s.add_argument("--plot", metavar="DIR", help="write PNG figures into DIR")
    s.add_argument("--max-iter", type=int, default=None, help="iteration limit (default: the mission's, else 200)")
    s.add_argument("--json", action="store_true", help="last stdout line: a JSON summary (progress goes to stderr)")
    s.add_argument("--quiet", action="store_true", help="no per-iteration progress")
    s.add_argument("--float32", action="store_true", help="solve in float32 (default float64)")
    s.add_argument("--battery-voltage", type=float, default=22.2, help="for the power model [V] (default %(default)s)")
    s.add_argument("--cache-dir", default=None, help="XLA compilation cache directory")
    s.add_argument("--no-cache", action="store_true", help="do not use the compilation cache")
    s.set_defaults(func=cmd_solve)
    m = sub.add_parser("simulate", help="solve a mission offline, then track it in closed loop in MuJoCo")
    m.add_argument("mission")
    m.add_argument("--controller", choices=["rail", "weighted", "carrot"], default="rail")
    m.add_argument("--iters", type=int, default=1, help="solver iterations per MPC tick (default %(default)s)")
    m.add_argument("--horizon", type=int, default=35, help="MPC nodes of 20 ms (default %(default)s)")
    m.add_argument("--tracking", choices=["riccati", "pd"], default="riccati", help="400 Hz tracking feedback")
    m.add_argument("--mass-scale", type=float, default=1.0, help="plant mass and inertia / model's (1.05: +5 %%)")
    m.add_argument("--rotor-lag", type=float, default=0.0, help="rotor first-order time constant [s] (Borinot: 0.005)")
    m.add_argument("--disturbance", action="append", metavar="T,D,FX,FY,FZ[,TX,TY,TZ]",
                   help="force pulse on the base from T for D seconds [N, N m, world frame]; repeatable")
    m.add_argument("--noise", default=None, metavar="GROUP=STD,...", help="state-estimate noise, e.g. position_m=0.002")
    m.add_argument("--delay", type=float, default=0.0, help="state-estimate delay [s]")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--extra-time", type=float, default=1.0, help="simulate this long past the mission [s]")
    m.add_argument("--out", help="log file (.npz; default <mission>_closed_loop.npz)")
    m.add_argument("--plot", metavar="DIR")
    m.add_argument("--json", action="store_true", help="last stdout line: a JSON summary")
    m.add_argument("--cache-dir", default=None)
    m.add_argument("--no-cache", action="store_true")
    m.set_defaults(func=cmd_simulate, float32=False)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
