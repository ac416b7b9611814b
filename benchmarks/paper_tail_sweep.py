"""E1/E2 (issue 17): a sweep of how the cost prices rotor thrust against joint torque, and
which setting reproduces the paper's tail claims (a reported sweep, not a hand tune).

The bundled E1/E2 missions regularise the controls with one weight for every control,
``reg_control: {kind: control, weight: 0.01, ref: hover}``: a newton of thrust deviation
costs what a newton-metre of joint torque costs. Here the control term's activation weights
are swept, ``activation_weights: {thrusts: a, torques: b}`` (a x 0.01 per N², b x 0.01 per
(N m)²), on ``sagittal_2.0 / 1.8 / 1.6`` and ``coronal_2.0`` (one compiled program: the weights
are data). For every (a, b) the paper's qualitative claims (``../shared/docs/paper_experiments.md``)
are checked on the offline optima:

  C1  peak |tau_1| > 2 N m in sagittal_2.0
  C2  tau_1 saturated (>= 99 % of 2.5 N m) within the first 5 % of the 2.0 s run
  C3  saturated longer when faster: saturated nodes in the first 10 %, 1.6 >= 1.8 >= 2.0 > 0
  C4  sagittal tilts faster than coronal (peak tilt rate, 2.0 s)
  C5  ... with less propeller torque (peak, about the tilt axis)
  C6  static tail in coronal: peak joint-1 rate < 20 % of the sagittal one
  C7  ≈ 60 deg tilt at 1.6 s (50-70 deg)
  C8  equal energy for the three sagittal durations (spread < 5 % of the mean)

    python benchmarks/paper_tail_sweep.py [--thrust 1 10 100] [--torque 1 0.1 0.01]

Prints the table, writes JSON (``results/paper_tail_sweep.json``) and names the setting that
meets the most claims (ties: the one closest to the bundled weights).
"""

from __future__ import annotations

import argparse
import math
import re
import tempfile
from pathlib import Path

import _common
from paper_physics import e1e2_measures

MISSIONS = ("sagittal_2.0", "sagittal_1.8", "sagittal_1.6", "coronal_2.0")
CLAIMS = ("C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8")
REG_CONTROL = re.compile(r"^(\s*)reg_control: \{kind: control, weight: 0\.01, ref: hover\}\s*$", re.M)


def variant_text(text: str, a: float, b: float) -> str:
    """The mission file with its control regularisation's activation weights set to (a, b)."""
    new, n = REG_CONTROL.subn(rf"\1reg_control: {{kind: control, weight: 0.01, ref: hover, "
                              rf"activation_weights: {{thrusts: {a:g}, torques: {b:g}}}}}", text)
    if n != 1:
        raise SystemExit("the bundled mission's reg_control line changed; update paper_tail_sweep.py")
    return new


def claims(m: dict) -> dict:
    s20, s18, s16, c20 = (m[n] for n in MISSIONS)
    energies = [s20["energy_j"], s18["energy_j"], s16["energy_j"]]
    return {
        "C1": s20["peak_joint1_torque_nm"] > 2.0,
        "C2": s20["saturated_first5pct"] > 0,
        "C3": s16["saturated_first10pct"] >= s18["saturated_first10pct"] >= s20["saturated_first10pct"] > 0,
        "C4": s20["peak_tilt_rate_degps"] > c20["peak_tilt_rate_degps"],
        "C5": s20["peak_propeller_torque_nm"] < c20["peak_propeller_torque_nm"],
        "C6": c20["peak_joint1_rate_radps"] < 0.2 * s20["peak_joint1_rate_radps"],
        "C7": 50.0 <= s16["peak_tilt_deg"] <= 70.0,
        "C8": (max(energies) - min(energies)) / (sum(energies) / 3) < 0.05,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--thrust", type=float, nargs="+", default=[1.0, 10.0, 100.0], help="activation weights a of the thrusts")
    ap.add_argument("--torque", type=float, nargs="+", default=[1.0, 0.1, 0.01], help="activation weights b of the torques")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    _common.setup()

    import numpy as np

    from borinot_jax import analysis, missions, solvers
    from borinot_jax import dynamics as bd

    model = bd.load_robot("borinot")
    power = bd.load_description("borinot").power_model
    tau_max = float(np.asarray(model.u_ub)[model.nr])
    texts = {n: missions.bundled_missions()[n].read_text() for n in MISSIONS}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for a in args.thrust:
            for b in args.torque:
                specs = {}
                for n in MISSIONS:
                    f = Path(tmp) / f"{n}.yaml"
                    f.write_text(variant_text(texts[n], a, b))
                    specs[n] = missions.load_mission_file(f)
                slots = missions.union_slots(list(specs.values()))
                m, status, iters = {}, {}, {}
                for n, spec in specs.items():
                    cm = missions.compile_mission(spec, model, bucket=256, extra_slots=slots)
                    sol = solvers.solve(cm.problem, solvers.BoxFDDP(max_iter=spec.max_iter), cm.xs_init, cm.us_init)
                    xs, us = cm.trim(sol.xs, sol.us)
                    m[n] = e1e2_measures(n, analysis.analyse(model, xs, us, spec.dt, power), tau_max)
                    status[n], iters[n] = solvers.Status(int(sol.status)).name, int(sol.iterations)
                c = claims(m)
                row = {"thrust_weight": a, "torque_weight": b, "claims_met": sum(c.values()), **c,
                       "status": status, "iterations": iters, "metrics": m}
                rows.append(row)
                print(f"  a={a:g} b={b:g}: {sum(c.values())}/8 claims ({', '.join(k for k in CLAIMS if c[k])}); "
                      f"status {set(status.values())}", flush=True)
    flat = [{"a": r["thrust_weight"], "b": r["torque_weight"], "met": r["claims_met"],
             **{k: ("yes" if r[k] else "no") for k in CLAIMS},
             "tau1": r["metrics"]["sagittal_2.0"]["peak_joint1_torque_nm"],
             "sat5": r["metrics"]["sagittal_2.0"]["saturated_first5pct"],
             "rate_s": r["metrics"]["sagittal_2.0"]["peak_tilt_rate_degps"],
             "rate_c": r["metrics"]["coronal_2.0"]["peak_tilt_rate_degps"],
             "tilt16": r["metrics"]["sagittal_1.6"]["peak_tilt_deg"]} for r in rows]
    print("\nE1/E2 claims against the control pricing (a: thrust, b: torque activation weights; x 0.01)")
    _common.print_table(flat, [("a", "a", "g"), ("b", "b", "g"), ("met", "met", "d")] + [(k, k, "s") for k in CLAIMS]
                        + [("tau1", "peak tau1 2.0 [N m]", ".2f"), ("sat5", "sat. nodes first 5 %", "d"),
                           ("rate_s", "tilt rate sag [deg/s]", ".0f"), ("rate_c", "tilt rate cor [deg/s]", ".0f"),
                           ("tilt16", "tilt 1.6 [deg]", ".1f")])
    best = max(rows, key=lambda r: (r["claims_met"], -abs(math.log10(r["thrust_weight"])) - abs(math.log10(r["torque_weight"]))))
    print(f"\nmost claims met: a = {best['thrust_weight']:g}, b = {best['torque_weight']:g} ({best['claims_met']}/8)")
    _common.write_json("paper_tail_sweep", {"machine": _common.machine_info(), "rows": rows,
                                            "best": {"thrust_weight": best["thrust_weight"], "torque_weight": best["torque_weight"]}},
                       args.out)


if __name__ == "__main__":
    main()
