"""The Rail-MPC through contact phases in MuJoCo (issue 18 item 5): `perch` (the tip onto a
wall, 5 N for 1 s, leave) and `jump_70` (E4: push, flight, landing on the rail).

Each mission is solved offline (``borinot solve``'s program store), then tracked by the
Rail-MPC (35 x 20 ms, 1 iteration a tick at 100 Hz, the 400 Hz Riccati tracking controller)
that follows the plan's contact schedule and keeps its predicted contact forces near the
plan's (:mod:`borinot_jax.mpc.rail`), in a MuJoCo plant at 1 kHz whose scene has the
mission's contacts as real geometry (:func:`borinot_jax.sim.mujoco_model.scene_of`: the wall
or the ground as a plane with the plan's friction, the rail as a carriage welded to the
base). Plants: nominal, and +5 % mass with a 5 ms rotor lag. The controller keeps the plan's
stage bounds (jump_70's thrust held at 70 %: the leg alone steers, as in the paper), and for a
mission with such bounds also runs with the actuator bounds only ("thrust free": the rotors
correct the flight too; same compiled tick). Reported: base position error
against the plan, the touch-down time error, the contact-force error and the share of the
planned contact phase with the plant touching, MPC solve-time percentiles.

    python benchmarks/bench_contact_loop.py [--missions perch,jump_70] [--out results/bench_contact_loop.json]
"""

from __future__ import annotations

import argparse
import time
import types

import _common


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--missions", default="perch,jump_70")
    ap.add_argument("--extra-time", type=float, default=0.5, help="closed loop beyond the mission's end [s]")
    ap.add_argument("--mpc-dt", type=float, nargs="+", default=[0.02],
                    help="the MPC's node durations [s] to run (one compiled tick each; 35 nodes)")
    ap.add_argument("--only", default=None, choices=["stage", "thrust free"],
                    help="run only the variants with these controller bounds")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    from borinot_jax import cli

    store = cli._setup_jax(types.SimpleNamespace(float32=False, no_cache=False, cache_dir=None))  # pins one core

    from borinot_jax.missions import load_mission
    from borinot_jax.sim.mujoco_model import scene_of
    from borinot_jax.sim.plant import PlantOptions

    plants = {"nominal": PlantOptions(), "+5 % mass, 5 ms lag": PlantOptions(mass_scale=1.05, rotor_time_constant_s=0.005)}
    rows = []
    for name in args.missions.split(","):
        spec = load_mission(name)
        scene = scene_of(spec)
        solved = cli.solve_offline(spec, store, lambda msg: print(f"  {msg}", flush=True))
        if isinstance(solved, int):
            raise SystemExit(f"{name}: the offline solve failed (exit {solved})")
        mission, xs, us = solved
        stage_bounds = mission.control_bounds()
        for mpc_dt in args.mpc_dt:
            rows += _closed_loops(args, spec, scene, mission, xs, us, stage_bounds, mpc_dt, plants)
    _common.print_table(rows, [("mission", "mission", "s"), ("mpc_dt_ms", "MPC dt ms", ".1f"), ("plant", "plant", "s"),
                               ("bounds", "bounds", "s"), ("contact", "contact", "s"),
                               ("base_rms_cm", "base RMS cm", ".2f"), ("base_max_cm", "base max cm", ".2f"),
                               ("touch_error_ms", "touch-down err ms", "+.0f"), ("force_rms_n", "force err RMS N", ".2f"),
                               ("force_max_n", "force err max N", ".1f"), ("normal_plan_n", "f_n plan N", ".2f"),
                               ("normal_plant_n", "f_n plant N", ".2f"), ("touching_pct", "touching %", ".0f"),
                               ("solve_p50_ms", "p50 ms", ".2f"), ("solve_p90_ms", "p90 ms", ".2f"),
                               ("solve_p99_ms", "p99 ms", ".2f"), ("solve_max_ms", "max ms", ".2f"),
                               ("overruns", "overruns", "d"), ("fallbacks", "fallbacks", "d")])
    _common.write_json("bench_contact_loop", {"machine": _common.machine_info(), "rows": rows}, args.out)


def _closed_loops(args, spec, scene, mission, xs, us, stage_bounds, mpc_dt, plants) -> list[dict]:
    """The closed-loop rows of one mission with one MPC node duration (one compiled tick)."""
    import jax.numpy as jnp
    import numpy as np

    from borinot_jax import mpc as bm
    from borinot_jax.sim.closed_loop import contact_tracking, run_closed_loop
    from borinot_jax.sim.plant import MujocoPlant

    name = spec.name
    rows = []
    ctrl = bm.rail_mpc(mission.model, xs, us, spec.dt, mission.u_hover, dt=mpc_dt, integrator=spec.integrator,
                       contact_plan=mission.contact_plan(xs, us), control_bounds=stage_bounds)
    t0 = time.perf_counter()
    ctrl.compile(xs[0])
    compile_s = time.perf_counter() - t0
    print(f"{name}: MPC ({mpc_dt * 1e3:.1f} ms nodes) compiled in {compile_s:.1f} s", flush=True)
    lo, hi = np.asarray(mission.model.u_lb), np.asarray(mission.model.u_ub)
    actuator = (np.broadcast_to(lo, stage_bounds[0].shape), np.broadcast_to(hi, stage_bounds[1].shape))
    has_stage_bounds = not (np.array_equal(stage_bounds[0], actuator[0]) and np.array_equal(stage_bounds[1], actuator[1]))
    variants = [(label, opts, "stage") for label, opts in plants.items()]
    if has_stage_bounds:
        variants.append(("nominal", plants["nominal"], "thrust free"))
    if args.only:
        variants = [v for v in variants if v[2] == args.only]
    base_params = ctrl.params
    for label, opts, bounds in variants:
        b = stage_bounds if bounds == "stage" else actuator
        ref = base_params.reference.replace(u_lb=jnp.asarray(b[0], base_params.u_lb.dtype),
                                            u_ub=jnp.asarray(b[1], base_params.u_lb.dtype))
        ctrl.params = base_params.replace(reference=ref)  # data only: the compiled tick is reused
        plant = MujocoPlant(spec.robot.description, xs[0], opts, scene=scene)
        res = run_closed_loop(ctrl, plant, spec.duration_s + args.extra_time)
        sm = res.summary()
        (contact, c), = contact_tracking(mission, xs, us, res).items()  # one surface per bundled mission
        rows.append({"mission": name, "mpc_dt_ms": 1e3 * mpc_dt, "plant": label, "bounds": bounds, "contact": contact,
                     "base_rms_cm": 100 * sm["pos_rms_m"],
                     "base_max_cm": 100 * sm["pos_max_m"], "touch_error_ms": 1e3 * c["touch_error_s"],
                     "touch_planned_s": c["touch_planned_s"], "touch_measured_s": c["touch_measured_s"],
                     "force_rms_n": c["force_error_rms_n"], "force_max_n": c["force_error_max_n"],
                     "normal_plan_n": c["normal_force_plan_mean_n"], "normal_plant_n": c["normal_force_plant_mean_n"],
                     "touching_pct": 100 * c["contact_fraction"], "solve_p50_ms": sm["solve_ms"]["median"],
                     "solve_p90_ms": sm["solve_ms"]["p90"], "solve_p99_ms": sm["solve_ms"]["p99"],
                     "solve_max_ms": sm["solve_ms"]["max"], "overruns": sm["overruns"], "ticks": sm["ticks"],
                     "fallbacks": sm["fallbacks"], "mpc_compile_s": compile_s,
                     "finite": bool(np.all(np.isfinite(res.xs)))})
        r = rows[-1]
        print(f"  {label}, {bounds} bounds: base {r['base_rms_cm']:.2f}/{r['base_max_cm']:.2f} cm, touch {r['touch_error_ms']:+.0f} ms, "
              f"force RMS {r['force_rms_n']:.2f} N, touching {r['touching_pct']:.0f} %, solve p99 "
              f"{r['solve_p99_ms']:.2f} ms", flush=True)
    return rows


if __name__ == "__main__":
    main()
