"""Physics sanity on the Borinot paper's E1/E2 claims (a report: nothing here is tuned to them).

Solves the bundled ``sagittal_2.0``, ``sagittal_1.8``, ``sagittal_1.6`` and ``coronal_2.0``
missions offline (one compiled program: same cost slots and 256-node bucket) and reports,
per mission, in the plane of motion (pitch for sagittal, roll for coronal):

- peak tilt angle and peak tilt rate;
- peak propeller torque on the platform about the tilt axis (thrusts and drag only);
- peak |joint-1 torque| and the fraction of the first 10 % of the mission where it is
  saturated (|tau_1| >= 99 % of its bound);
- peak electrical power and total energy (``borinot_jax.analysis`` with the power model that
  ``platforms/borinot.yaml`` declares).

The paper (``../shared/docs/paper_experiments.md``): sagittal tilts faster with *less*
propeller torque, the tail's joint 1 contributes > 2 N m and saturates at +-2.5 N m in the
first ~5 % of the 2.0 s run (longer when faster); tilt near 60 deg at 1.6 s; energy about
the same for the three durations.

    python benchmarks/paper_physics.py [--figures docs/figures]
    python benchmarks/paper_physics.py --set tail     # the tail-assistance missions -> docs/figures/tail
"""

from __future__ import annotations

import argparse
from pathlib import Path

import _common

MISSION_SETS = {
    "default": ("sagittal_2.0", "sagittal_1.8", "sagittal_1.6", "coronal_2.0"),
    # thrust priced 100x joint torque: the setting of paper_tail_sweep.py that meets the claims
    "tail": ("sagittal_tail_2.0", "sagittal_tail_1.8", "sagittal_tail_1.6", "coronal_tail_2.0"),
}


def tilt_axis(mission: str) -> int:
    """The tilt in the plane of motion: roll (about x) for coronal missions, else pitch (about y)."""
    return 0 if mission.startswith("coronal") else 1


def e1e2_measures(mission: str, a, tau_max: float) -> dict:
    """The E1/E2 measures of one optimum's analysis ``a`` (``borinot_jax.analysis.analyse``):
    peaks of tilt, tilt rate, propeller torque, joint-1 torque and rate in the plane of motion,
    the joint-1 saturation (>= 99 % of ``tau_max``) in the first 5 % / 10 % of the mission (as
    a fraction of those nodes and as a node count), peak power and energy."""
    import numpy as np

    axis = tilt_axis(mission)
    tau1 = a.torques[:, 0]
    sat = np.abs(tau1) >= 0.99 * tau_max
    first5, first10 = a.tu < 0.05 * a.tu[-1], a.tu < 0.1 * a.tu[-1]
    return {
        "tilt": "roll" if axis == 0 else "pitch",
        "peak_tilt_deg": float(np.degrees(np.max(np.abs(a.rpy[:, axis])))),
        "peak_tilt_rate_degps": float(np.degrees(np.max(np.abs(a.angular_velocity[:, axis])))),
        "peak_propeller_torque_nm": float(np.max(np.abs(a.propeller_torque[:, axis]))),
        "peak_joint1_torque_nm": float(np.max(np.abs(tau1))),
        "joint1_saturated_first10pct": float(np.mean(sat[first10])),
        "joint1_saturated_first5pct": float(np.mean(sat[first5])),
        "saturated_first5pct": int(np.sum(sat[first5])),
        "saturated_first10pct": int(np.sum(sat[first10])),
        "peak_joint1_rate_radps": float(np.max(np.abs(a.joint_rates[:, 0]))),
        "peak_power_w": float(np.max(a.power)) if a.power is not None else None,
        "energy_j": float(a.energy[-1]) if a.energy is not None else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--set", choices=sorted(MISSION_SETS), default="default",
                    help="the bundled E1/E2 missions (default) or their tail-assistance variants (tail)")
    ap.add_argument("--figures", default=None, help="figure folder (default docs/figures, docs/figures/tail for --set tail)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    _common.setup()

    import numpy as np

    from borinot_jax import analysis, missions, plots, solvers
    from borinot_jax import dynamics as bd

    model = bd.load_robot("borinot")
    power = bd.load_description("borinot").power_model  # declared in platforms/borinot.yaml
    MISSIONS = MISSION_SETS[args.set]
    if args.figures is None:
        args.figures = str(_common.ROOT / "docs" / "figures" / ("tail" if args.set == "tail" else ""))
    specs = {n: missions.load_mission(n) for n in MISSIONS}
    slots = missions.union_slots(list(specs.values()))
    tau_max = float(np.asarray(model.u_ub)[model.nr])
    rows, series = [], {}
    for name, spec in specs.items():
        m = missions.compile_mission(spec, model, bucket=256, extra_slots=slots)
        sol = solvers.solve(m.problem, solvers.BoxFDDP(max_iter=spec.max_iter), m.xs_init, m.us_init)
        xs, us = m.trim(sol.xs, sol.us)
        a = analysis.analyse(model, xs, us, spec.dt, power)
        axis = tilt_axis(name)
        rows.append({"mission": name, "status": solvers.Status(int(sol.status)).name, "iterations": int(sol.iterations),
                     "cost": float(sol.cost), **e1e2_measures(name, a, tau_max)})
        series[name] = (a, axis)
        print(f"  {name}: {rows[-1]['status']} in {rows[-1]['iterations']} iterations", flush=True)

    print("\nE1/E2 physics (offline optima; tilt in the plane of motion)")
    _common.print_table(rows, [("mission", "mission", "s"), ("tilt", "axis", "s"), ("peak_tilt_deg", "peak tilt [deg]", ".1f"),
                               ("peak_tilt_rate_degps", "peak rate [deg/s]", ".0f"),
                               ("peak_propeller_torque_nm", "peak prop. torque [N m]", ".2f"),
                               ("peak_joint1_torque_nm", "peak |tau1| [N m]", ".2f"),
                               ("joint1_saturated_first5pct", "tau1 sat. (first 5 %)", ".2f"),
                               ("joint1_saturated_first10pct", "tau1 sat. (first 10 %)", ".2f"),
                               ("peak_joint1_rate_radps", "peak joint-1 rate [rad/s]", ".2f"),
                               ("peak_power_w", "peak power [W]", ".0f"), ("energy_j", "energy [J]", ".0f")])

    fig_dir = Path(args.figures)
    fig_dir.mkdir(parents=True, exist_ok=True)
    deg = np.degrees
    e1 = {MISSIONS[0]: series[MISSIONS[0]], MISSIONS[3]: series[MISSIONS[3]]}
    plots.comparison_figure({n: (a.t, deg(a.angular_velocity[:, ax])) for n, (a, ax) in e1.items()},
                            "tilt rate [deg/s]", fig_dir / "e1_tilt_rate.png", "E1: platform angular speed in the plane of motion")
    plots.comparison_figure({n: (a.tu, a.propeller_torque[:, ax]) for n, (a, ax) in e1.items()},
                            "propeller torque [N m]", fig_dir / "e1_propeller_torque.png", "E1: torque on the platform from the propellers")
    plots.comparison_figure({n: (a.tu, a.torques[:, 0]) for n, (a, ax) in e1.items()},
                            "joint-1 torque [N m]", fig_dir / "e1_joint1_torque.png", "E1: tail joint-1 torque")
    e2 = {n: series[n] for n in MISSIONS[:3]}
    for key, label, fn in (("tilt_rate", "pitch rate [deg/s]", lambda a, ax: (a.t, deg(a.angular_velocity[:, ax]))),
                           ("propeller_torque", "propeller torque [N m]", lambda a, ax: (a.tu, a.propeller_torque[:, ax])),
                           ("joint1_torque", "joint-1 torque [N m]", lambda a, ax: (a.tu, a.torques[:, 0])),
                           ("power", "electrical power [W]", lambda a, ax: (a.tu, a.power)),
                           ("energy", "energy [J]", lambda a, ax: (a.t, a.energy))):
        plots.comparison_figure({n: fn(a, ax) for n, (a, ax) in e2.items()}, label, fig_dir / f"e2_{key}.png",
                                f"E2: {label.split(' [')[0]} (time normalised by the mission)", normalise=True)
    print(f"figures in {fig_dir}")
    _common.write_json("paper_physics" + ("_tail" if args.set == "tail" else ""),
                       {"machine": _common.machine_info(), "set": args.set, "rows": rows}, args.out)


if __name__ == "__main__":
    main()
