"""Robustness of the closed loop (issue 17, item 4): seeded random plants, four controllers.

Every run draws one plant (numpy seed = ``--seed`` + run index; the same draws for every
controller, so the controllers are compared on identical plants):

=====================  ==================================================================
mass                   x U(0.9, 1.1) (every body; inertias follow)
inertia                x U(0.8, 1.2) more (rotational inertias only)
rotor lag              first-order, time constant U(0, 20) ms
weak rotor             in half the runs one rotor (uniform) at 80 % of its thrust
odometry noise         std 5 mm, 0.5 deg, 0.1 deg joints, 2 cm/s, 2 deg/s, 1 deg/s joints
odometry delay         U(0, 10) ms
lateral gust           0.5 s of U(0, 5) N, horizontal, uniform direction, starting U(0.5, T - 1) s
=====================  ==================================================================

and runs the MuJoCo closed loop (C MuJoCo at 1 kHz, MPC at 100 Hz, 400 Hz tracking; the
offline plan and every horizon with RK4 steps of the mission's dt) of ``sagittal_2.0`` and
``ee_hold`` under the Rail-, Weighted-, Carrot- and task-in-the-loop MPC, 1 iteration per
tick. A run **succeeds** when it does not diverge (every state finite, the base never more
than 3 m from the plan), has no fallback storm (at most 3 consecutive fallback ticks and at most
2 % of the ticks), and tracks: base position RMS against the plan <= 10 cm; on ``ee_hold``
also **holds the task**: end-effector RMS during the hold <= 2 cm (reported apart, with and
without the tracking condition: the Weighted-MPC holds the EE but not the plan's timing).

C MuJoCo, not the batched MJX loop: on this CPU one vmapped MJX step of 50 plants costs more
than 50 C MuJoCo steps (``docs/jax_cpu_performance.md``), and the plant's faults (weak rotor,
noise, delay) are options of the C plant. Each run is a line of the JSON (the draws and every
measure), written after every run; ``--resume`` skips the runs already there.

    python benchmarks/robustness.py --missions ee_hold --runs 50 [--controllers rail task] [--resume]
    python benchmarks/robustness.py --summarize results/robustness_*.json   # the table only
    python benchmarks/robustness.py --missions ee_hold --controllers task --seeds 1008 1010 \
        --integral-gain 40 --out results/robustness_ee_hold_integral.json   # chosen plants, a task option
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import _common
from paper_e3_task import offline

NOISE = {"position_m": 0.005, "attitude_rad": 0.0087, "joints_rad": 0.0017, "linear_velocity_mps": 0.02,
         "angular_velocity_radps": 0.035, "joint_velocities_radps": 0.017}
BASE_RMS_OK_M, EE_RMS_OK_M, DIVERGED_M = 0.10, 0.02, 3.0
MAX_CONSECUTIVE_FALLBACKS, MAX_FALLBACK_FRACTION = 3, 0.02


def draw(seed: int, nr: int, duration_s: float) -> dict:
    """One random plant (module docstring), as plain numbers."""
    import numpy as np

    rng = np.random.default_rng(seed)
    weak = int(rng.integers(nr)) if rng.random() < 0.5 else None
    angle, force = rng.uniform(0, 2 * np.pi), rng.uniform(0.0, 5.0)
    return {"mass_scale": float(rng.uniform(0.9, 1.1)), "inertia_scale": float(rng.uniform(0.8, 1.2)),
            "rotor_time_constant_s": float(rng.uniform(0.0, 0.02)), "weak_rotor": weak,
            "delay_s": float(rng.uniform(0.0, 0.01)), "gust_n": [float(force * np.cos(angle)), float(force * np.sin(angle)), 0.0],
            "gust_start_s": float(rng.uniform(0.5, max(duration_s - 1.0, 0.6))), "noise_seed": int(rng.integers(2**31))}


def plant_options(d: dict, nr: int):
    from borinot_jax.sim.plant import Disturbance, PlantOptions

    eff = None if d["weak_rotor"] is None else tuple(0.8 if i == d["weak_rotor"] else 1.0 for i in range(nr))
    delay = round(d["delay_s"], 3)  # the plant delays by whole 1 ms steps
    return PlantOptions(mass_scale=d["mass_scale"], inertia_scale=d["inertia_scale"],
                        rotor_time_constant_s=d["rotor_time_constant_s"], rotor_efficiency=eff, noise_std=NOISE,
                        delay_s=delay, disturbances=(Disturbance(d["gust_start_s"], 0.5, tuple(d["gust_n"])),),
                        seed=d["noise_seed"])


def diverged(base_max_m) -> bool:
    """Non-finite states (None) or the base more than DIVERGED_M from the plan."""
    return base_max_m is None or not base_max_m <= DIVERGED_M


def judge(m, res) -> dict:
    import numpy as np

    from borinot_jax.analysis import frame_translation_errors

    s = res.summary()
    fb = np.asarray(res.fallback, bool)
    run, longest = 0, 0
    for f in fb:
        run = run + 1 if f else 0
        longest = max(longest, run)
    finite = bool(np.all(np.isfinite(res.xs)))
    storm = longest > MAX_CONSECUTIVE_FALLBACKS or s["fallbacks"] > MAX_FALLBACK_FRACTION * max(s["ticks"], 1)
    ee = frame_translation_errors(m, res.t, res.xs) if finite else None
    out = {"base_rms_cm": 100 * s["pos_rms_m"] if finite else None, "base_max_cm": 100 * s["pos_max_m"] if finite else None,
           "fallbacks": s["fallbacks"], "longest_fallback_run": longest, "storm": storm,
           "solve_p99_ms": s["solve_ms"]["p99"], "ee_rms_cm": None if ee is None else 100 * ee[0]}
    return classify(out)


def classify(r: dict) -> dict:
    """Set a run's ``crash``, ``tracked`` and ``task_held`` from its measures and the bounds
    above (also applied again to stored runs by :func:`summarize`); returns r."""
    r["crash"] = diverged(None if r["base_max_cm"] is None else r["base_max_cm"] / 100)
    r["tracked"] = (not r["crash"]) and (not r["storm"]) and r["base_rms_cm"] is not None \
        and r["base_rms_cm"] <= 100 * BASE_RMS_OK_M
    r["task_held"] = None if r["ee_rms_cm"] is None else bool(r["tracked"] and r["ee_rms_cm"] <= 100 * EE_RMS_OK_M)
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--missions", nargs="+", default=["sagittal_2.0", "ee_hold"])
    ap.add_argument("--controllers", nargs="+", default=["rail", "weighted", "carrot", "task"],
                    choices=["rail", "weighted", "carrot", "task"])
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--seeds", nargs="+", type=int, default=None, help="these seeds instead of --seed + 0..runs-1")
    ap.add_argument("--integral-gain", type=float, default=None,
                    help="task controller: integral_gain [1/s] (default task_mpc's)")
    ap.add_argument("--integral-limit", type=float, default=None,
                    help="task controller: integral_limit [m] (default task_mpc's)")
    ap.add_argument("--resume", action="store_true", help="skip the runs already in the output file")
    ap.add_argument("--out", default=None)
    ap.add_argument("--summarize", nargs="+", metavar="JSON", help="only print the table of these results files")
    args = ap.parse_args()
    if args.summarize:
        summarize([r for f in args.summarize for r in json.loads(Path(f).read_text())["runs"]])
        return
    _common.setup()

    from paper_e3_task import controller

    from borinot_jax._atomic import atomic_file
    from borinot_jax.sim.closed_loop import run_closed_loop
    from borinot_jax.sim.plant import MujocoPlant

    def write_text_atomic(path, text):
        with atomic_file(path) as f:
            f.write(text.encode())

    name = "robustness_" + "_".join(args.missions)
    path = _common.RESULTS_DIR / f"{name}.json" if args.out is None else Path(args.out)
    payload = {"machine": _common.machine_info(), "noise_std": NOISE, "bounds": {
        "base_rms_m": BASE_RMS_OK_M, "ee_rms_m": EE_RMS_OK_M, "diverged_m": DIVERGED_M,
        "max_consecutive_fallbacks": MAX_CONSECUTIVE_FALLBACKS, "max_fallback_fraction": MAX_FALLBACK_FRACTION}, "runs": []}
    if args.resume:
        try:
            payload["runs"] = json.loads(open(path).read())["runs"]
        except (OSError, ValueError, KeyError):
            pass
    done = {(r["mission"], r["controller"], r["seed"]) for r in payload["runs"]}
    task_options = {k: v for k, v in (("integral_gain", args.integral_gain), ("integral_limit", args.integral_limit))
                    if v is not None}
    payload["task_options"] = task_options
    for mission in args.missions:
        m, xs, us = offline(mission, "rk4")
        nr = m.model.nr
        for kind in args.controllers:
            seeds = args.seeds if args.seeds is not None else [args.seed + i for i in range(args.runs)]
            todo = [s for s in seeds if (mission, kind, s) not in done]
            if not todo:
                continue
            ctrl = controller(kind, m, xs, us, 1, "rk4", **(task_options if kind == "task" else {})).compile(xs[0])
            t0 = time.perf_counter()
            for i, seed in enumerate(todo):
                d = draw(seed, nr, m.spec.duration_s)
                plant = MujocoPlant(m.spec.robot.description, xs[0], plant_options(d, nr))
                res = run_closed_loop(ctrl, plant, m.spec.duration_s + 0.5)
                row = {"mission": mission, "controller": kind, "seed": seed, **d, **judge(m, res)}
                payload["runs"].append(row)
                write_text_atomic(path, json.dumps(payload, indent=1, default=float))  # a cut run keeps every finished one
                print(f"{mission} {kind} {i + 1}/{len(todo)} seed {seed}: tracked {row['tracked']} task {row['task_held']} "
                      f"base {row['base_rms_cm']} cm ee {row['ee_rms_cm']} fb {row['fallbacks']} "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)
    payload["summary"] = summarize(payload["runs"])
    write_text_atomic(path, json.dumps(payload, indent=1, default=float))
    print(f"wrote {path}")


def summarize(runs) -> list[dict]:
    """Per (mission, controller): success rates and medians; printed as a table."""
    import numpy as np

    rows = []
    for r in runs:  # the current bounds, whatever those of the run were
        classify(r)
    for key in sorted({(r["mission"], r["controller"]) for r in runs}):
        rs = [r for r in runs if (r["mission"], r["controller"]) == key]
        val = lambda k, rs=rs: np.array([r[k] for r in rs if r[k] is not None], float)  # noqa: E731
        held = [r["task_held"] for r in rs if r["task_held"] is not None]
        ee_ok = [(not r["crash"]) and (not r["storm"]) and r["ee_rms_cm"] <= 100 * EE_RMS_OK_M
                 for r in rs if r["ee_rms_cm"] is not None]
        rows.append({"mission": key[0], "controller": key[1], "runs": len(rs),
                     "tracked_pct": 100 * np.mean([r["tracked"] for r in rs]),
                     "task_held_pct": 100 * np.mean(held) if held else float("nan"),
                     "ee_ok_pct": 100 * np.mean(ee_ok) if ee_ok else float("nan"),
                     "crash": sum(r["crash"] for r in rs), "storm": sum(r["storm"] for r in rs),
                     "base_rms_median_cm": float(np.median(val("base_rms_cm"))) if val("base_rms_cm").size else float("nan"),
                     "base_rms_p90_cm": float(np.percentile(val("base_rms_cm"), 90)) if val("base_rms_cm").size else float("nan"),
                     "ee_rms_median_cm": float(np.median(val("ee_rms_cm"))) if val("ee_rms_cm").size else float("nan"),
                     "weak_rotor_tracked_pct": 100 * np.mean([r["tracked"] for r in rs if r["weak_rotor"] is not None] or [np.nan])})
    _common.print_table(rows, [("mission", "mission", "s"), ("controller", "controller", "s"), ("runs", "runs", "d"),
                               ("tracked_pct", "tracked [%]", ".0f"), ("ee_ok_pct", "EE <= 2 cm [%]", ".0f"),
                               ("task_held_pct", "tracked and EE held [%]", ".0f"),
                               ("crash", "diverged", "d"), ("storm", "fallback storms", "d"),
                               ("base_rms_median_cm", "base RMS median [cm]", ".2f"), ("base_rms_p90_cm", "base RMS p90 [cm]", ".2f"),
                               ("ee_rms_median_cm", "EE RMS median [cm]", ".2f"),
                               ("weak_rotor_tracked_pct", "tracked, weak rotor [%]", ".0f")])
    return rows


if __name__ == "__main__":
    main()
