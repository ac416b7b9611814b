"""The ``borinot`` command line: argument parsing and printing around the library.

The work is done by :func:`borinot_jax.missions.load_mission` / ``compile_mission``,
:func:`borinot_jax.solvers.solve_with_progress`, :mod:`borinot_jax.analysis`,
:mod:`borinot_jax.trajectory` (the ``.npz`` files) and :mod:`borinot_jax.plots`;
``DESCRIPTION`` below is the ``--help`` text. Exit status: 0 converged (``simulate``: no
fallback), 2 bad input, 3 not converged (the output file is still written).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

EXIT_OK, EXIT_BAD_INPUT, EXIT_NOT_CONVERGED = 0, 2, 3

DESCRIPTION = """\
Trajectory optimisation and MPC for the Borinot aerial manipulator.

examples:
  borinot missions                                   # list the bundled missions
  borinot solve sagittal_2.0 --plot out/             # solve, save sagittal_2.0.npz and figures
  borinot solve my_mission.yaml --out traj.npz --max-iter 100 --json
  borinot simulate sagittal_2.0 --controller rail --plot out/

'solve' validates the mission file (an error names the file, the key and what was expected;
exit 2), compiles the problem (cached on disk under ~/.cache/borinot_jax; --cache-dir or
BORINOT_CACHE_DIR to move it, --no-cache to disable), solves it with box-FDDP showing one
line per iteration, and saves the trajectory (a versioned .npz, see borinot_jax.trajectory).
Exit status: 0 converged, 2 bad input, 3 not converged (the trajectory is still saved).
"""


def _setup_jax(args):
    """Pin the process, configure JAX; returns the solver program store (None with --no-cache).

    The XLA compilation cache keeps compiled executables; the program store beside it
    (``<cache>/borinot-programs``) keeps the solver's exported programs, so a warm start
    skips tracing and lowering (``borinot_jax.solvers.programs``).
    """
    from ._cpu import configure_cpu_process

    configure_cpu_process()
    import jax

    jax.config.update("jax_enable_x64", not getattr(args, "float32", False))
    if getattr(args, "no_cache", False):
        return None
    from .solvers.programs import ProgramStore

    cache = args.cache_dir or os.environ.get("BORINOT_CACHE_DIR") or str(Path.home() / ".cache" / "borinot_jax" / "xla")
    jax.config.update("jax_compilation_cache_dir", cache)
    # every program, the small ones too: each costs a compile on every start otherwise
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    if os.environ.get("BORINOT_PROGRAM_STORE", "1") == "0":  # benchmarks/bench_startup.py compares the routes
        return None
    return ProgramStore(Path(cache) / "borinot-programs")


def _log(args):
    """Progress printer: stdout, or stderr with --json (stdout's last line is then the summary)."""
    stream = sys.stderr if getattr(args, "json", False) else sys.stdout
    return lambda *a: print(*a, file=stream, flush=True)


def _fail(message: str, code: int) -> int:
    print(f"error: {message}", file=sys.stderr)
    return code


def cmd_missions(args) -> int:
    from .missions import bundled_missions, load_mission

    print(f"{'mission':16s} {'nodes':>5s} {'time [s]':>8s}  description")
    for name in bundled_missions():
        spec = load_mission(name)
        print(f"{name:16s} {spec.n_nodes:5d} {spec.duration_s:8.2f}  {spec.description}")
    return EXIT_OK


def cmd_solve(args) -> int:
    from ._validate import ConfigError

    try:
        from .missions import load_mission

        spec = load_mission(args.mission)  # validated before any JAX runs
    except ConfigError as err:
        return _fail(str(err), EXIT_BAD_INPUT)
    store = _setup_jax(args)
    import dataclasses

    import jax.numpy as jnp
    import numpy as np

    from . import solvers, trajectory
    from .analysis import analyse
    from .missions import compile_mission

    log = _log(args)
    desc = spec.robot.description
    log(f"mission {spec.name}: {spec.n_nodes} nodes x {spec.dt * 1e3:g} ms ({spec.duration_s:.2f} s), "
        f"robot {desc.name}, {spec.integrator}")
    mission = compile_mission(spec)
    if args.float32:
        mission = compile_mission(spec, mission.model.astype(jnp.float32))
    # The compiled program depends on the mission only; --max-iter stops the host loop.
    max_iter = args.max_iter or spec.max_iter
    tolerance = {"th_stop": spec.th_stop} if spec.th_stop else {}
    solver = solvers.BoxFDDP(max_iter=max(spec.max_iter, max_iter), **tolerance)

    def compiled(seconds):
        log(f"compiled in {seconds:.1f} s")
        if not args.quiet:
            log(solvers.ITERATION_HEADER)

    sol, compile_s, solve_s = solvers.solve_with_progress(
        mission.problem, solver, mission.xs_init, mission.us_init, on_compiled=compiled,
        on_iteration=None if args.quiet else (lambda record: log(record.line())), max_iter=max_iter, store=store)
    status = solvers.Status(int(sol.status))
    xs, us = mission.trim(sol.xs, sol.us)
    log(f"{status.name.lower()} after {int(sol.iterations)} iterations in {solve_s:.3f} s: cost {float(sol.cost):.6g}, "
        f"stop {float(sol.stop):.2e}, max gap {float(sol.gap):.2e}")
    if status != solvers.Status.CONVERGED:
        log(f"warning: {status.message}")

    power = desc.power_model
    if power is None:
        log(f"no power model declared for robot {desc.name} (key power_model of {desc.source or 'its platform file'}): "
            "no energy, peak power or power_energy.png")
    elif args.battery_voltage is not None:
        power = dataclasses.replace(power, battery_voltage_v=args.battery_voltage)
    a = analyse(mission.model, xs, us, spec.dt, power)
    summary = a.summary()
    metadata = {**trajectory.solution_metadata(mission, sol), "compile_s": compile_s, "solve_s": solve_s, **summary}
    out = trajectory.save_trajectory(args.out or f"{spec.name}.npz", xs, us, spec.dt, t=mission.times,
                                     K=np.asarray(sol.K)[: mission.n_nodes], metadata=metadata)
    energy = "" if power is None else (f"energy {summary['energy_kj']:.2f} kJ, "
                                       f"peak power {summary['peak_power_w']:.0f} W, ")
    log(f"saved {out}  ({energy}peak pitch {summary['peak_pitch_deg']:.1f} deg)")
    plots = []
    if args.plot:
        from .plots import mission_figures

        m = mission.model
        stages = [(s.name, t0, t1, s.kind) for s, (t0, t1) in zip(spec.stages, spec.stage_times(), strict=True)]
        plots = [str(p) for p in mission_figures(a, stages, args.plot, spec.name, np.asarray(m.thrust_bounds),
                                                 np.asarray(m.torque_bounds), m.joint_names)]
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
        return _fail(str(err), EXIT_BAD_INPUT)
    store = _setup_jax(args)
    import numpy as np

    from . import mpc as bm
    from . import solvers, trajectory
    from .analysis import frame_translation_errors
    from .missions import compile_mission
    from .sim.closed_loop import run_closed_loop
    from .sim.plant import MujocoPlant, PlantOptions

    log = _log(args)
    mission = compile_mission(spec)
    solver = solvers.BoxFDDP(max_iter=spec.max_iter)
    log(f"offline: solving {spec.name} ({spec.n_nodes} nodes) ...")
    sol, compile_s, solve_s = solvers.solve_with_progress(mission.problem, solver, mission.xs_init, mission.us_init,
                                                          store=store)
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
    ee = frame_translation_errors(mission, res.t, res.xs)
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
    metadata = {"mission": spec.name, "source": spec.source, "robot": spec.robot.description.name,
                "controller": args.controller, "mpc_period_s": res.mpc_period_s, **summary}
    out = trajectory.save_closed_loop(args.out or f"{spec.name}_closed_loop.npz", res, metadata)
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


def _add_cache_arguments(p) -> None:
    p.add_argument("--cache-dir", default=None, metavar="DIR",
                   help="XLA compilation cache directory (default: $BORINOT_CACHE_DIR, else ~/.cache/borinot_jax/xla)")
    p.add_argument("--no-cache", action="store_true", help="do not use the compilation cache")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="borinot", description=DESCRIPTION,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    m = sub.add_parser("missions", help="list the bundled missions", description="List the bundled missions.")
    m.set_defaults(func=cmd_missions)

    s = sub.add_parser("solve", help="solve a mission (bundled name or YAML path)",
                       description="Solve a mission with box-FDDP and save the trajectory (exit 0 converged, 2 bad "
                                   "input, 3 not converged).")
    s.add_argument("mission", help="a bundled mission name ('borinot missions' lists them) or a mission .yaml file")
    s.add_argument("--out", metavar="FILE", help="trajectory file (.npz; default <mission>.npz)")
    s.add_argument("--plot", metavar="DIR", help="write PNG figures into DIR")
    s.add_argument("--max-iter", type=int, default=None, metavar="N",
                   help="iteration limit (default: the mission's, else 200)")
    s.add_argument("--json", action="store_true", help="last stdout line: a JSON summary (progress goes to stderr)")
    s.add_argument("--quiet", action="store_true", help="no per-iteration progress")
    s.add_argument("--float32", action="store_true", help="solve in float32 (default float64)")
    s.add_argument("--battery-voltage", type=float, default=None, metavar="V",
                   help="battery voltage of the power model [V] (default: the platform file's battery_voltage_v; "
                        "used only when the robot declares a power_model)")
    _add_cache_arguments(s)
    s.set_defaults(func=cmd_solve)

    m = sub.add_parser("simulate", help="solve a mission offline, then track it in closed loop in MuJoCo",
                       description="Solve a mission offline, then track it with an MPC in a MuJoCo closed loop "
                                   "and save the log (exit 0 without fallbacks, 2 bad input, 3 offline solve not "
                                   "converged or MPC fallbacks).")
    m.add_argument("mission", help="a bundled mission name or a mission .yaml file")
    m.add_argument("--controller", choices=["rail", "weighted", "carrot"], default="rail",
                   help="MPC: rail (track the offline trajectory), weighted (the mission's own costs, task "
                        "stages weighted in time) or carrot (track the reference in task stages and at the horizon "
                        "end) (default %(default)s)")
    m.add_argument("--iters", type=int, default=1, metavar="N",
                   help="solver iterations per MPC tick (default %(default)s)")
    m.add_argument("--horizon", type=int, default=35, metavar="N", help="MPC nodes of 20 ms (default %(default)s)")
    m.add_argument("--tracking", choices=["riccati", "pd"], default="riccati",
                   help="400 Hz tracking feedback (default %(default)s)")
    m.add_argument("--mass-scale", type=float, default=1.0, metavar="S",
                   help="plant mass and inertia / model's (1.05: +5 %%; default %(default)s)")
    m.add_argument("--rotor-lag", type=float, default=0.0, metavar="TAU",
                   help="rotor first-order time constant [s] (Borinot: 0.005; default %(default)s)")
    m.add_argument("--disturbance", action="append", metavar="T,D,FX,FY,FZ[,TX,TY,TZ]",
                   help="force pulse on the base from T for D seconds [N, N m, world frame]; repeatable")
    m.add_argument("--noise", default=None, metavar="GROUP=STD,...",
                   help="state-estimate noise standard deviations, e.g. position_m=0.002,attitude_rad=0.01 "
                        "(groups: borinot_jax.sim.plant.NOISE_GROUPS)")
    m.add_argument("--delay", type=float, default=0.0, metavar="S",
                   help="state-estimate delay [s] (default %(default)s)")
    m.add_argument("--seed", type=int, default=0, help="seed of the state-estimate noise (default %(default)s)")
    m.add_argument("--extra-time", type=float, default=1.0, metavar="S",
                   help="simulate this long past the mission [s] (default %(default)s)")
    m.add_argument("--out", metavar="FILE", help="closed-loop log file (.npz; default <mission>_closed_loop.npz)")
    m.add_argument("--plot", metavar="DIR", help="write PNG figures (tracking, controls, solve times) into DIR")
    m.add_argument("--json", action="store_true", help="last stdout line: a JSON summary (progress goes to stderr)")
    _add_cache_arguments(m)
    m.set_defaults(func=cmd_simulate, float32=False)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
