"""Beyond the paper (issue 17, item 3): the task in the MPC loop.

The paper's Rail-MPC tracks the offline plan only; under a model mismatch the end effector of
E3 (the bundled ``ee_hold``) is off by the tracking error. This script runs the MuJoCo closed
loop under issue 17's mismatch (+5 % mass and inertia, 5 ms rotor lag) for the Rail-,
Weighted-, Carrot- and task-in-the-loop MPC (:mod:`borinot_jax.mpc.task`) and reports, during
the hold stage, the end effector's error against its target (RMS, max), the base's position
error against the offline plan over the whole run (RMS, max), and the tick's solve time
(median, p99, max), for

- ``--plan euler`` and ``rk4``: the offline plan and the horizon with the mission's explicit
  Euler steps (the paper's) or RK4 (the same 20 ms nodes; the 1 kHz plant is the truth);
- 1, 2 and 3 solver iterations per tick (task-in-the-loop);
- the task-weight ramp ``ramp_s`` and a task-weight scale (one compiled tick, new data);
- ``integral``: the integral action on the measured EE error (``integral_gain`` [1/s] x
  ``integral_limit`` [m], :func:`~borinot_jax.mpc.task.task_integral`; one compiled tick, new
  data), under the mismatch and with the nominal plant, with the time of the largest error;
- ``passthrough``: the base's closest approach to the gate point, the time of it against the
  plan's gate time, and the roll there, Rail vs task-in-the-loop.

    python benchmarks/paper_e3_task.py [--parts ee_hold sweep integral passthrough] [--figures docs/figures]
    python benchmarks/paper_e3_task.py --parts integral --out results/paper_e3_task_integral.json
    python benchmarks/paper_e3_task.py --parts ee_hold --plans rk4 --controllers rail task --iterations \
        --out results/paper_e3_task_ticks.json      # tick times alone (nothing else running)

Prints tables, writes ``results/paper_e3_task.json`` (after every row) and
``e3_task_ee_error.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import _common
from paper_e3 import HOLD_STAGE, ee_series

MISMATCH = dict(mass_scale=1.05, rotor_time_constant_s=0.005)


def offline(name: str, integrator: str | None):
    """(mission, xs, us) of a bundled mission solved offline (its integrator replaced if given)."""
    from borinot_jax import missions, solvers

    spec = missions.load_mission(name)
    if integrator is not None:
        spec = dataclasses.replace(spec, integrator=integrator)
    m = missions.compile_mission(spec)
    sol = solvers.solve(m.problem, missions.make_solver(spec), m.xs_init, m.us_init)
    if int(sol.status) != 0:
        raise SystemExit(f"{name} ({spec.integrator}): the offline solve ended {solvers.Status(int(sol.status)).name}")
    xs, us = m.trim(sol.xs, sol.us)
    return m, xs, us


def controller(kind: str, m, xs, us, iterations: int, integrator: str, **task_options):
    """A controller of ``kind`` on the plan; ``task_options``: further keywords of
    :func:`~borinot_jax.mpc.task_mpc` (the task-in-the-loop MPC only)."""
    from borinot_jax import mpc

    if kind == "rail":
        return mpc.rail_mpc(m.model, xs, us, m.spec.dt, m.u_hover, iterations=iterations, integrator=integrator)
    if kind == "weighted":
        return mpc.weighted_mpc(m, xs, us, iterations=iterations)
    if kind == "carrot":
        return mpc.carrot_mpc(m, xs, us, iterations=iterations)
    return mpc.task_mpc(m, xs, us, iterations=iterations, integrator=integrator, **task_options)


def closed_loop(ctrl, m, plant_options):
    from borinot_jax.sim.closed_loop import run_closed_loop
    from borinot_jax.sim.plant import MujocoPlant

    plant = MujocoPlant(m.spec.robot.description, m.xs_init[0], plant_options)
    return run_closed_loop(ctrl, plant, m.spec.duration_s + 0.5)


def hold_measures(m, res):
    """EE error RMS / max [cm] during the hold, the error curve, and the base / tick summary."""
    import numpy as np

    spec = m.spec
    (t0, t1), = [tt for st, tt in zip(spec.stages, spec.stage_times(), strict=True) if st.name == HOLD_STAGE]
    term = next(t for st in spec.stages if st.name == HOLD_STAGE for t in st.terms if t.kind == "frame_translation")
    tt, pos, _ = ee_series(m.model, res.t, res.xs, m.model.frame_id(term.frame), 5)
    err = np.linalg.norm(pos - np.asarray(term.ref), axis=1)
    hold = (tt >= t0) & (tt < t1)
    s = res.summary()
    return {"ee_rms_cm": 100 * float(np.sqrt(np.mean(err[hold] ** 2))), "ee_max_cm": 100 * float(err[hold].max()),
            **_base_and_ticks(s)}, (tt, 100 * err)


def hold_mask(m, tt):
    """The times tt (K,) [s] inside the hold stage."""
    (t0, t1), = [t for st, t in zip(m.spec.stages, m.spec.stage_times(), strict=True) if st.name == HOLD_STAGE]
    return (tt >= t0) & (tt < t1)


def _base_and_ticks(s):
    return {"base_rms_cm": 100 * s["pos_rms_m"], "base_max_cm": 100 * s["pos_max_m"],
            "solve_median_ms": s["solve_ms"]["median"], "solve_p99_ms": s["solve_ms"]["p99"],
            "solve_max_ms": s["solve_ms"]["max"], "fallbacks": s["fallbacks"],
            "saturated_pct": 100 * s["saturation_fraction"]}


def gate_measures(m, xs_plan, res):
    """Closest approach of the base to the gate point [cm], its time offset [ms] and the roll there [deg]."""
    import numpy as np

    from borinot_jax.analysis import quat_to_rpy

    spec = m.spec
    (tg, _), = [tt for st, tt in zip(spec.stages, spec.stage_times(), strict=True) if st.name == "gate"]
    term = next(t for st in spec.stages if st.name == "gate" for t in st.terms if t.kind == "frame_placement")
    gate = np.asarray(term.ref)[:3]  # a placement's reference: position (3), then quaternion
    d = np.linalg.norm(res.xs[:, :3] - gate, axis=1)
    k = int(np.argmin(d))
    d_plan = np.linalg.norm(np.asarray(xs_plan)[:, :3] - gate, axis=1)
    roll = float(np.degrees(quat_to_rpy(res.xs[k:k + 1, 3:7])[0, 0]))
    return {"gate_miss_cm": 100 * float(d[k]), "gate_plan_miss_cm": 100 * float(d_plan.min()),
            "gate_time_offset_ms": 1e3 * (float(res.t[k]) - tg), "gate_roll_deg": roll,
            **_base_and_ticks(res.summary())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parts = ["ee_hold", "sweep", "integral", "passthrough"]
    ap.add_argument("--parts", nargs="+", default=parts, choices=parts)
    ap.add_argument("--plans", nargs="+", default=["euler", "rk4"], choices=["euler", "rk4"],
                    help="ee_hold part: the plans/horizons to run")
    ap.add_argument("--controllers", nargs="+", default=["rail", "weighted", "carrot", "task"],
                    choices=["rail", "weighted", "carrot", "task"], help="ee_hold part: the controllers to run")
    ap.add_argument("--iterations", nargs="*", type=int, default=[2, 3],
                    help="ee_hold part: the task-in-the-loop's further iterations per tick (RK4 plan)")
    ap.add_argument("--integral-gains", nargs="+", type=float, default=[0, 10, 20, 40, 80, 160],
                    help="integral part: integral_gain values [1/s]")
    ap.add_argument("--integral-limits", nargs="+", type=float, default=[0.005, 0.01, 0.02],
                    help="integral part: integral_limit values [m]")
    ap.add_argument("--figures", default=str(_common.ROOT / "docs" / "figures"))
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    _common.setup()

    import jax.numpy as jnp

    from borinot_jax import plots
    from borinot_jax.sim.plant import PlantOptions

    opts = PlantOptions(**MISMATCH)
    payload = {"machine": _common.machine_info(), "mismatch": MISMATCH, "ee_hold": [], "sweep": [], "integral": [],
               "passthrough": []}

    def save():
        _common.write_json("paper_e3_task", payload, args.out)

    def report(key, row):
        payload[key].append(row)
        save()
        cells = (f"{k} {v:.2f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items())
        print("  " + ", ".join(cells), flush=True)

    curves = {}
    if {"ee_hold", "sweep", "integral"} & set(args.parts):
        plans = {p: offline("ee_hold", p) for p in {*args.plans, "rk4"}}
    if "ee_hold" in args.parts:
        print("ee_hold under +5 % mass, 5 ms rotor lag: EE during the hold, base vs the plan, tick", flush=True)
        runs = [(p, k, 1) for p in args.plans for k in args.controllers]
        runs += [("rk4", "task", i) for i in args.iterations if "rk4" in args.plans and "task" in args.controllers]
        for plan, kind, iters in runs:
            m, xs, us = plans[plan]
            ctrl = controller(kind, m, xs, us, iters, plan)
            c0 = time.perf_counter()
            ctrl.compile(xs[0])
            compile_s = time.perf_counter() - c0
            row, curve = hold_measures(m, closed_loop(ctrl, m, opts))
            report("ee_hold", {"plan": plan, "controller": kind, "iterations": iters, **row, "compile_s": compile_s})
            if iters == 1 and plan == "rk4":
                curves[kind] = curve
    if "sweep" in args.parts:
        print("task-in-the-loop, rk4, 1 iteration: task-weight ramp and scale (one compiled tick)", flush=True)
        m, xs, us = plans["rk4"]
        ctrl = controller("task", m, xs, us, 1, "rk4").compile(xs[0])
        base = ctrl.params
        for ramp_s, scale in ((0.02, 1.0), (0.15, 1.0), (0.3, 1.0), (0.6, 1.0), (0.3, 0.3), (0.3, 0.5), (0.3, 3.0)):
            ctrl.params = base.replace(ramp_s=jnp.asarray(ramp_s, base.ramp_s.dtype), task_w=base.task_w * scale)
            row, _ = hold_measures(m, closed_loop(ctrl, m, opts))
            report("sweep", {"ramp_s": ramp_s, "task_scale": scale, **row})
    if "integral" in args.parts:
        print("task-in-the-loop, rk4, 1 iteration: integral action on the EE error (one compiled tick)", flush=True)
        m, xs, us = plans["rk4"]
        ctrl = controller("task", m, xs, us, 1, "rk4").compile(xs[0])
        base = ctrl.params
        a = lambda v: jnp.asarray(v, base.integral_gain.dtype)  # noqa: E731
        for plant, popts in (("mismatch", opts), ("nominal", PlantOptions())):
            for gain in args.integral_gains:
                for limit in args.integral_limits if gain > 0 else args.integral_limits[:1]:
                    ctrl.params = base.replace(integral_gain=a(gain), integral_limit=a(limit))
                    row, (tt, err) = hold_measures(m, closed_loop(ctrl, m, popts))
                    report("integral", {"plant": plant, "integral_gain": gain, "integral_limit_cm": 100 * limit, **row,
                                        "ee_max_at_s": float(tt[hold_mask(m, tt)][err[hold_mask(m, tt)].argmax()])})
        ctrl.params = base
    if "passthrough" in args.parts:
        print("passthrough under the same mismatch: the gate", flush=True)
        for plan in ("euler", "rk4"):
            m, xs, us = offline("passthrough", plan)
            for kind in ("rail", "task"):
                ctrl = controller(kind, m, xs, us, 1, plan).compile(xs[0])
                gate = gate_measures(m, xs, closed_loop(ctrl, m, opts))
                report("passthrough", {"plan": plan, "controller": kind, **gate})
    if curves and set(args.controllers) == {"rail", "weighted", "carrot", "task"}:
        fig_dir = Path(args.figures)
        fig_dir.mkdir(parents=True, exist_ok=True)
        path = plots.comparison_figure(curves, "EE position error [cm]", fig_dir / "e3_task_ee_error.png",
                                       "E3 (ee_hold), +5 % mass, 5 ms lag, RK4 plan: EE error by controller")
        print(f"wrote {path}")
    save()


if __name__ == "__main__":
    main()
