"""E3 (issue 17, item 2): dynamic manipulation — the end effector held still for 0.5 s while
the platform is pitched 45 deg near the apex of a ballistic arc (the bundled ``ee_hold``).

Reports, during the hold stage (1.2–1.7 s), the end effector's position error against its
target and its speed (central differences of its position: the first samples of the hold
still see the approach's 4 m/s, hence the median beside RMS and max), and the base pitch, for

- the offline optimum (box-FDDP, the mission's own costs);
- the MuJoCo closed loop with the Rail-MPC tracking that optimum (the paper's setup: the task
  is not in the MPC, only the offline trajectory), nominal plant;
- the same closed loop with +5 % mass and a 5 ms rotor lag (issue 17's mismatch).

    python benchmarks/paper_e3.py [--figures docs/figures] [--iters 1]

Prints a table, writes ``results/paper_e3.json`` and the figures ``e3_ee_error.png``,
``e3_ee_speed.png`` and ``e3_pitch.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import _common

HOLD_STAGE = "hold_ee"


def ee_series(model, t, xs, frame: int, stride: int):
    """(t, EE positions (K, 3), EE speeds (K,)) at every ``stride``-th state (central differences)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from borinot_jax.dynamics import frame_placement

    t, xs = np.asarray(t)[::stride], np.asarray(xs)[::stride]
    pos = np.asarray(jax.jit(jax.vmap(lambda q: frame_placement(model, q, frame)[1]))(jnp.asarray(xs[:, :model.nq])))
    speed = np.linalg.norm(np.gradient(pos, t, axis=0), axis=1)
    return t, pos, speed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--figures", default=str(_common.ROOT / "docs" / "figures"))
    ap.add_argument("--iters", type=int, default=1, help="MPC iterations per tick")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    _common.setup()

    import numpy as np

    from borinot_jax import missions, mpc, plots, solvers
    from borinot_jax.analysis import quat_to_rpy
    from borinot_jax.sim.closed_loop import run_closed_loop
    from borinot_jax.sim.plant import MujocoPlant, PlantOptions

    spec = missions.load_mission("ee_hold")
    m = missions.compile_mission(spec)
    sol = solvers.solve(m.problem, missions.make_solver(spec), m.xs_init, m.us_init)
    xs, us = m.trim(sol.xs, sol.us)
    print(f"offline: {solvers.Status(int(sol.status)).name} in {int(sol.iterations)} iterations", flush=True)
    (t0, t1), = [tt for st, tt in zip(spec.stages, spec.stage_times(), strict=True) if st.name == HOLD_STAGE]
    term = next(t for st in spec.stages if st.name == HOLD_STAGE for t in st.terms if t.kind == "frame_translation")
    target = np.asarray(term.ref, float)
    frame = m.model.frame_id(term.frame)

    runs = {"offline optimum": (m.times, xs, 1)}
    for label, opts in (("closed loop, nominal plant", PlantOptions()),
                        ("closed loop, +5 % mass, 5 ms rotor lag", PlantOptions(mass_scale=1.05, rotor_time_constant_s=0.005))):
        ctrl = mpc.rail_mpc(m.model, xs, us, spec.dt, m.u_hover, iterations=args.iters)
        ctrl.compile(xs[0])
        res = run_closed_loop(ctrl, MujocoPlant(spec.robot.description, xs[0], opts), spec.duration_s + 0.5)
        runs[label] = (res.t, res.xs, 5)
        print(f"  {label}: {res.summary()['fallbacks']} fallbacks, solve p99 {res.summary()['solve_ms']['p99']:.2f} ms",
              flush=True)

    rows, curves = [], {"error": {}, "speed": {}, "pitch": {}}
    for label, (t, x, stride) in runs.items():
        tt, pos, speed = ee_series(m.model, t, x, frame, stride)
        err = np.linalg.norm(pos - target, axis=1)
        hold = (tt >= t0) & (tt < t1)
        pitch = np.degrees(quat_to_rpy(np.asarray(x)[::stride, 3:7])[:, 1])
        rows.append({"run": label, "ee_rms_cm": 100 * float(np.sqrt(np.mean(err[hold] ** 2))),
                     "ee_max_cm": 100 * float(err[hold].max()), "ee_speed_rms_cmps": 100 * float(np.sqrt(np.mean(speed[hold] ** 2))),
                     "ee_speed_median_cmps": 100 * float(np.median(speed[hold])),
                     "ee_speed_max_cmps": 100 * float(speed[hold].max()), "pitch_hold_mean_deg": float(pitch[hold].mean()),
                     "pitch_hold_min_deg": float(pitch[hold].min())})
        curves["error"][label] = (tt, 100 * err)
        curves["speed"][label] = (tt, 100 * speed)
        curves["pitch"][label] = (tt, pitch)

    print(f"\nE3 (ee_hold): end effector during the hold ({t0:.1f}-{t1:.1f} s), target {target.round(4).tolist()} m")
    _common.print_table(rows, [("run", "run", "s"), ("ee_rms_cm", "EE error RMS [cm]", ".2f"), ("ee_max_cm", "EE error max [cm]", ".2f"),
                               ("ee_speed_rms_cmps", "EE speed RMS [cm/s]", ".1f"),
                               ("ee_speed_median_cmps", "EE speed median [cm/s]", ".1f"), ("ee_speed_max_cmps", "EE speed max [cm/s]", ".1f"),
                               ("pitch_hold_mean_deg", "pitch mean [deg]", ".1f"), ("pitch_hold_min_deg", "pitch min [deg]", ".1f")])
    fig_dir = Path(args.figures)
    fig_dir.mkdir(parents=True, exist_ok=True)
    for key, label in (("error", "EE position error [cm]"), ("speed", "EE speed [cm/s]"), ("pitch", "base pitch [deg]")):
        path = plots.comparison_figure(curves[key], label, fig_dir / f"e3_ee_{key}.png" if key != "pitch" else fig_dir / "e3_pitch.png",
                                       f"E3 (ee_hold): {label.split(' [')[0]}; hold {t0:.1f}-{t1:.1f} s")
        print(f"wrote {path}")
    _common.write_json("paper_e3", {"machine": _common.machine_info(), "hold_s": [t0, t1], "target_m": target.tolist(),
                                    "mpc_iterations": args.iters, "rows": rows}, args.out)


if __name__ == "__main__":
    main()
