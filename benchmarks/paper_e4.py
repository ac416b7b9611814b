"""The paper's experiment E4 (limb as a leg: jump-and-fly on a vertical rail), simulated open
loop with our rigid-contact dynamics, as the paper ran it.

The robot (``borinot_rail``: Borinot + its 0.7 kg carriage, leg torques to 2.7 N m) sits on
a vertical rail (a placement contact on the base with its z row free) with its folded leg's
foot on the ground (a point contact; its y row is free: the planar leg cannot load it). The
rotors hold a constant thrust of 50 / 70 / 90 % of the moving weight; the leg's two joints
get full torque (2.7 N m, extending) until the leg is stretched (knee above -0.25 rad) or the
ground stops pushing (normal force < 0): take-off. In flight the leg goes to a semi-folded
pose with a medium impedance (PD: Kp 10 N m/rad, Kd 0.3 N m s/rad); when the foot reaches
the ground, the impact map stops it and the stance holds it (the same PD) to the end: a held
(bilateral) foot; the smallest normal force of the landing is reported (negative: the ground
would have had to pull; a unilateral switch chattered at 1 kHz, so it is not simulated).

Simulation: semi-implicit Euler at 1 kHz through ``dynamics.contact.contact_step`` (the KKT
dynamics of the held rows), ``impulse_step`` at touch-down; the power from the platform
file's electrical model (``analysis.analyse``). Paper claims (docs/paper_experiments.md E4):
higher thrust, higher and longer jumps; vertical acceleration in flight 50 / 30 / 10 % of g
(below gravity by the thrust); jump-and-fly power far below the 927 W of hover (with the
carriage).

The bundled missions ``jump_50/70/90`` (the same jump planned by box-FDDP) start from this
policy rolled out through each mission's own contact dynamics and fixed schedule (the
push stage at full torque until the knee is stretched, then the PD; the mission's touch-down
node applies the impact wherever the foot is): ``--write-guesses`` writes those warm starts
(``borinot_jax/missions/library/jump_*_guess.npz``).

    python benchmarks/paper_e4.py [--out results/paper_e4.json] [--plot results/paper_e4.png]
    python benchmarks/paper_e4.py --write-guesses
    python benchmarks/paper_e4.py --planned [--out results/paper_e4_planned.json]

``--planned`` solves the three jump missions (``borinot solve``, its program store) and
tabulates the plans as the open-loop table: jump height, flight, the v_z slope in flight,
mean electrical power over the mission, the push's peak torque and the landing's smallest
normal force (the plan keeps it >= 0: its friction cone).
"""

from __future__ import annotations

import argparse

import _common

ALPHAS = (0.5, 0.7, 0.9)
DT = 1e-3
T_END = 3.5  # [s] of simulation per jump
Q_FOLDED = (0.8, -1.6)  # [rad] the leg folded at the start (foot 0.25 m below the base)
Q_LANDING = (0.5, -1.0)  # [rad] the semi-folded landing pose
KP, KD = 10.0, 0.3  # [N m/rad], [N m s/rad]: the medium impedance
TAU_MAX = 2.7  # [N m]
KNEE_STRETCHED = -0.25  # [rad]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=None)
    ap.add_argument("--plot", default=None, help="figure path (default: next to the JSON)")
    ap.add_argument("--write-guesses", action="store_true", help="write the jump missions' warm starts and stop")
    ap.add_argument("--planned", action="store_true", help="solve the jump missions and tabulate the plans")
    args = ap.parse_args()
    _common.setup()
    if args.write_guesses:
        for alpha in ALPHAS:
            write_guess(f"jump_{int(round(alpha * 100))}")
        return
    if args.planned:
        planned(args.out)
        return

    import jax
    import jax.numpy as jnp
    import numpy as np

    from borinot_jax import dynamics as bd
    from borinot_jax.analysis import analyse
    from borinot_jax.dynamics import contact as bc

    desc = bd.load_description("borinot_rail")
    model = bd.build_model(desc)
    mass = float(sum(i.mass for i in desc.pin_model.inertias))
    g = 9.81
    ee = model.frame_id("flying_arm_2__ee")
    x0 = np.r_[np.zeros(6), 1.0, Q_FOLDED, np.zeros(8)]
    x0[2] = -float(bd.frame_placement(model, jnp.asarray(x0[:9]), ee)[1][2])  # foot on the ground, z = 0
    contacts = bc.ContactModel.of(model, ("borinot__base_link", "placement", "world"), ("flying_arm_2__ee", "point", "world"))
    held = bc.contact_state_at(model, contacts, jnp.asarray(x0[:9]), True, gains=(0.0, 20.0))
    rail_rows = np.r_[1, 1, 0, 1, 1, 1]  # the rail: z free
    stance = held.replace(active=jnp.asarray(np.r_[rail_rows, 1, 0, 1], float))  # foot: x and z held
    flight = held.replace(active=jnp.asarray(np.r_[rail_rows, 0, 0, 0], float))
    step = jax.jit(lambda s, x, u: bc.contact_step(model, contacts, s, x, u, DT))
    forces = jax.jit(lambda s, x, u: bc.contact_forces(model, contacts, s, x, u))
    impact = jax.jit(lambda s, x: bc.impulse_step(model, contacts, s, x))
    foot_z = jax.jit(lambda x: bd.frame_placement(model, x[:9], ee)[1][2])


    rows, series = [], {}
    hover = analyse(model, np.tile(x0, (2, 1)), np.tile(np.r_[np.full(6, mass * g / 6), 0, 0], (1, 1)), DT,
                    desc.power_model).power[0]
    for alpha in ALPHAS:
        thrust = alpha * mass * g / 6
        x, phase, t = jnp.asarray(x0), "push", 0.0
        xs, us, phases = [np.asarray(x)], [], []
        t_off = t_land = None
        min_normal = np.inf
        while t < T_END - 1e-9:
            if phase == "push":
                u = np.r_[np.full(6, thrust), policy_torques(x, True)]  # both joints extend the leg
                if float(forces(stance, x, jnp.asarray(u))[8]) < 0.0 or float(x[8]) > KNEE_STRETCHED:
                    phase, t_off = "flight", t
                    continue
            else:
                u = np.r_[np.full(6, thrust), policy_torques(x, False)]
                if phase == "land":
                    min_normal = min(min_normal, float(forces(stance, x, jnp.asarray(u))[8]))
            state = flight if phase == "flight" else stance
            x = step(state, x, jnp.asarray(u))
            t += DT
            if phase == "flight" and t - t_off > 0.02 and float(foot_z(x)) <= 0.0:
                x, phase = impact(stance, x), "land"
                t_land = t if t_land is None else t_land
            xs.append(np.asarray(x))
            us.append(u)
            phases.append(phase)
        if t_land is None:
            raise SystemExit(f"{alpha:.0%} thrust: no touch-down within {T_END} s (take-off at {t_off}, foot at "
                             f"{float(foot_z(x)):.3f} m)")
        xs, us = np.array(xs), np.array(us)
        a = analyse(model, xs, us, DT, desc.power_model)
        tt = a.t
        z, vz = xs[:, 2], xs[:, 9 + 2]
        airborne = np.array([p == "flight" for p in phases])
        k = np.nonzero(airborne)[0]
        k = k[k < int(round(t_land / DT))]  # the first flight
        k = k[(tt[k] > t_off + 0.02) & (tt[k] < t_land - 0.02)]
        accel = float(np.polyfit(tt[k], vz[k], 1)[0])  # the slope of v_z in flight
        step_end = t_land + 0.3  # one jump-and-fly step: push, flight and 0.3 s of landing
        in_step = a.tu < step_end
        mean_power = float(a.power[in_step].mean())
        rows.append({"thrust_pct": int(round(alpha * 100)), "push_s": t_off, "takeoff_mps": float(vz[int(round(t_off / DT))]),
                     "height_m": float(z.max() - x0[2]), "flight_s": t_land - t_off,
                     "accel_pct_g": 100 * accel / -g, "expected_pct_g": 100 * (1 - alpha),
                     "mean_power_w": mean_power, "energy_j": float(a.energy[int(round(step_end / DT))]),
                     "hover_power_w": float(hover), "power_vs_hover": mean_power / float(hover),
                     "landing_z_m": float(z[-1] - x0[2]), "landing_min_normal_force_n": min_normal})
        series[alpha] = (tt, z, vz, a.tu, a.power)
    _common.print_table(rows, [("thrust_pct", "thrust %", "d"), ("push_s", "push s", ".3f"), ("takeoff_mps", "v0 m/s", ".2f"),
                               ("height_m", "height m", ".3f"), ("flight_s", "flight s", ".3f"),
                               ("accel_pct_g", "flight accel % g", ".1f"), ("expected_pct_g", "expected % g", ".0f"),
                               ("mean_power_w", "mean power W", ".0f"), ("hover_power_w", "hover W", ".0f"),
                               ("power_vs_hover", "ratio", ".2f"), ("landing_min_normal_force_n", "min f_n land N", ".1f")])
    path = _common.write_json("paper_e4", {"rows": rows, "dt_s": DT, "moving_mass_kg": mass, "q_folded": Q_FOLDED,
                                           "q_landing": Q_LANDING, "impedance": [KP, KD], "tau_max_nm": TAU_MAX}, args.out)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for (alpha, (tt, z, vz, tu, p)), color in zip(series.items(), ("tab:red", "tab:blue", "tab:green"), strict=True):
        label = f"{int(alpha * 100)} % thrust"
        ax[0].plot(tt, z, color=color, label=label)
        ax[1].plot(tt, vz, color=color)
        ax[2].plot(tu, p, color=color)
    ax[2].axhline(float(hover), color="k", ls="--", label=f"hover {float(hover):.0f} W")
    ax[0].set_ylabel("base z [m]")
    ax[1].set_ylabel("base v_z [m/s]")
    ax[2].set_ylabel("power [W]")
    ax[2].set_xlabel("t [s]")
    ax[0].legend()
    ax[2].legend()
    fig.suptitle("E4 jump-and-fly on the rail (open loop, simulated)")
    fig.tight_layout()
    fig_path = args.plot or str(path.with_suffix(".png"))
    fig.savefig(fig_path, dpi=120)
    print(f"wrote {path} and {fig_path}")


def policy_torques(x, push: bool):
    """The paper's leg policy (2,) [N m] at state x: full extending torque while pushing, else
    the medium-impedance PD to the semi-folded pose (the robot's 2.7 N m bound)."""
    import numpy as np

    if push:
        return np.array([-TAU_MAX, TAU_MAX])
    q, dq = np.asarray(x[7:9]), np.asarray(x[15:17])
    return np.clip(KP * (np.asarray(Q_LANDING) - q) - KD * dq, -TAU_MAX, TAU_MAX)


def write_guess(name: str) -> None:
    """Roll the policy out through the bundled mission ``name``'s own dynamics (its contact
    schedule and impact, its dt) and save it as the mission's warm start."""
    import dataclasses
    import tempfile
    from pathlib import Path

    import jax
    import jax.numpy as jnp
    import numpy as np

    from borinot_jax import missions
    from borinot_jax.missions.schema import InitialGuess
    from borinot_jax.trajectory import save_trajectory

    source = Path(missions.bundled_missions()[name])
    text = "\n".join(line for line in source.read_text().splitlines() if not line.startswith("initial_guess:"))
    with tempfile.TemporaryDirectory() as d:  # the mission without its (not yet written) guess
        f = Path(d) / source.name
        f.write_text(text + "\n")
        spec = dataclasses.replace(missions.load_mission(f), initial_guess=InitialGuess())
    m = missions.compile_mission(spec, bucket=1)
    p = m.problem
    step = jax.jit(lambda x, u, dt, mode: p.dynamics.step(p.params, x, u, dt, mode))
    thrust = np.asarray(m.us_init)[0, : m.model.nr]  # the stages' pinned thrust
    push_nodes = spec.stages[0].nodes
    x, xs, us, pushing = p.x0, [np.asarray(p.x0)], [], True
    for k in range(m.n_nodes):
        pushing = pushing and k < push_nodes and float(x[8]) < KNEE_STRETCHED
        u = np.r_[thrust, policy_torques(x, pushing)]
        x = step(x, jnp.asarray(u, p.x0.dtype), p.dt[k], jax.tree.map(lambda a, k=k: a[k], p.modes))
        xs.append(np.asarray(x))
        us.append(u)
    path = save_trajectory(source.with_name(f"{name}_guess.npz"), np.array(xs), np.array(us), spec.dt,
                           metadata={"mission": name, "source": "benchmarks/paper_e4.py --write-guesses",
                                     "policy": {"tau_max_nm": TAU_MAX, "knee_stretched_rad": KNEE_STRETCHED,
                                                "q_landing_rad": Q_LANDING, "impedance": [KP, KD]}})
    print(f"wrote {path} ({m.n_nodes} nodes, apex base z {np.max(np.array(xs)[:, 2]):.3f} m)")


def planned(out: str | None) -> None:
    """Solve jump_50/70/90 with ``borinot solve`` and tabulate the plans (see the module doc)."""
    import tempfile
    import time
    from pathlib import Path

    import numpy as np

    from borinot_jax import cli, missions
    from borinot_jax.analysis import analyse
    from borinot_jax.dynamics import build_model
    from borinot_jax.trajectory import load_trajectory

    rows = []
    with tempfile.TemporaryDirectory() as d:
        for alpha in ALPHAS:
            name = f"jump_{int(round(alpha * 100))}"
            path = Path(d) / f"{name}.npz"
            t0 = time.perf_counter()
            code = cli.main(["solve", name, "--out", str(path), "--quiet"])
            wall = time.perf_counter() - t0
            traj = load_trajectory(path)
            spec = missions.load_mission(name)
            model = build_model(spec.robot.description)
            xs, us, dt = traj.xs, traj.us, spec.dt
            t = np.arange(len(xs)) * dt
            (push0, push1), (_, fly1) = spec.stage_times()[0], spec.stage_times()[1]
            k = np.nonzero((t > push1 + 2 * dt) & (t < fly1 - 2 * dt))[0]
            accel = float(np.polyfit(t[k], xs[k, 11], 1)[0])
            a = analyse(model, xs, us, dt, spec.robot.description.power_model)
            foot = traj.contact_forces[:, 8]  # the foot's z row (rail 0-5, foot 6-8)
            land = np.nonzero(t[:-1] >= fly1)[0]
            rows.append({"thrust_pct": int(round(alpha * 100)), "status": traj.metadata.get("status"), "exit": code,
                         "iterations": traj.metadata.get("iterations"), "wall_s": wall,
                         "push_s": push1 - push0, "takeoff_mps": float(xs[spec.stages[0].nodes, 11]),
                         "height_m": float(xs[:, 2].max() - xs[0, 2]), "flight_s": fly1 - push1,
                         "accel_pct_g": 100 * accel / -9.81, "expected_pct_g": 100 * (1 - alpha),
                         "mean_power_w": float(a.power.mean()), "energy_j": float(a.energy[-1]),
                         "peak_torque_nm": float(np.abs(us[:, 6:]).max()),
                         "landing_min_normal_force_n": float(foot[land].min())})
    _common.print_table(rows, [("thrust_pct", "thrust %", "d"), ("status", "status", "s"), ("iterations", "iters", "d"),
                               ("wall_s", "solve process s", ".1f"), ("push_s", "push s", ".3f"),
                               ("takeoff_mps", "v0 m/s", ".2f"), ("height_m", "height m", ".3f"), ("flight_s", "flight s", ".3f"),
                               ("accel_pct_g", "flight accel % g", ".1f"), ("expected_pct_g", "expected % g", ".0f"),
                               ("mean_power_w", "mean power W", ".0f"), ("peak_torque_nm", "peak tau N m", ".2f"),
                               ("landing_min_normal_force_n", "min f_n land N", ".2f")])
    _common.write_json("paper_e4_planned", {"machine": _common.machine_info(), "rows": rows}, out)


if __name__ == "__main__":
    main()
