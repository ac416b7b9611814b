"""Figures of a solved mission (matplotlib, written as PNG; no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._atomic import atomic_file
from .analysis import TrajectoryAnalysis


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _stages(ax, stages):
    """Shade task stages and mark stage boundaries; stages: [(name, t0, t1, kind)]."""
    for name, t0, t1, kind in stages:
        if kind == "task":
            ax.axvspan(t0, max(t1, t0 + 1e-3), color="0.9", zorder=0)
        ax.axvline(t0, color="0.7", lw=0.6, zorder=0)


def _save(fig, path) -> Path:
    """Lay out, write as PNG (atomically: a temporary file, then a rename) and close a figure."""
    try:
        fig.tight_layout()
        with atomic_file(path) as f:
            fig.savefig(f, dpi=110, format="png")
    finally:
        _pyplot().close(fig)
    return Path(path)


def _finish(fig, axes, stages, path):
    for ax in np.atleast_1d(axes):
        _stages(ax, stages)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[-1].set_xlabel("time [s]")
    return _save(fig, path)


def mission_figures(a: TrajectoryAnalysis, stages, out_dir, title: str, thrust_bounds, torque_bounds, joint_names) -> list[Path]:
    """Write the mission figures into ``out_dir``; returns their paths.

    ``base_pose``, ``angular_velocity_and_torque``, ``joints`` (robots with joints),
    ``thrusts`` and ``power_energy`` (when ``a`` has power series: a declared power model).

    Args:
      a: the trajectory analysis. stages: [(name, t_start, t_end, kind)] for shading.
      thrust_bounds: (nr, 2) [N]; torque_bounds: (nj, 2) [N m].
    """
    plt = _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []

    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for i, c in enumerate("xyz"):
        ax[0].plot(a.t, a.position[:, i], label=c)
    ax[0].set_ylabel("base position [m]")
    ax[0].legend(loc="best")
    for i, c in enumerate(("roll", "pitch", "yaw")):
        ax[1].plot(a.t, np.degrees(a.rpy[:, i]), label=c)
    ax[1].set_ylabel("attitude [deg]")
    ax[1].legend(loc="best")
    ax[0].set_title(f"{title}: base pose")
    paths.append(_finish(fig, ax, stages, out / "base_pose.png"))

    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for i, c in enumerate("xyz"):
        ax[0].plot(a.t, a.angular_velocity[:, i], label=f"w{c}")
        ax[1].step(a.tu, a.propeller_torque[:, i], where="post", label=f"m{c}")
    ax[0].set_ylabel("angular velocity [rad/s]\n(base frame)")
    ax[1].set_ylabel("propeller torque on\nthe platform [N m]")
    ax[0].legend(loc="best")
    ax[1].legend(loc="best")
    ax[0].set_title(f"{title}: platform rotation")
    paths.append(_finish(fig, ax, stages, out / "angular_velocity_and_torque.png"))

    nj = a.joints.shape[1]
    if nj:
        fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for j in range(nj):
            ax[0].plot(a.t, a.joints[:, j], label=joint_names[j])
            line = ax[1].step(a.tu, a.torques[:, j], where="post", label=joint_names[j])[0]
            for b in torque_bounds[j]:
                ax[1].axhline(b, color=line.get_color(), ls="--", lw=0.8)
        ax[0].set_ylabel("joint angle [rad]")
        ax[1].set_ylabel("joint torque [N m]")
        ax[0].legend(loc="best", fontsize=8)
        ax[0].set_title(f"{title}: limb")
        paths.append(_finish(fig, ax, stages, out / "joints.png"))

    fig, ax = plt.subplots(1, 1, figsize=(9, 4))
    for k in range(a.thrusts.shape[1]):
        ax.step(a.tu, a.thrusts[:, k], where="post", label=f"rotor {k}", lw=1)
    ax.axhline(float(np.max(thrust_bounds[:, 1])), color="k", ls="--", lw=0.8, label="bounds")
    ax.axhline(float(np.min(thrust_bounds[:, 0])), color="k", ls="--", lw=0.8)
    ax.set_ylabel("rotor thrust [N]")
    ax.legend(loc="best", ncol=4, fontsize=8)
    ax.set_title(f"{title}: rotor thrusts")
    paths.append(_finish(fig, ax, stages, out / "thrusts.png"))

    if a.power is None:  # the robot declares no power model
        return paths
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax[0].step(a.tu, a.power, where="post", label="total")
    ax[0].step(a.tu, a.limb_power, where="post", label="limb")
    ax[0].set_ylabel("electrical power [W]")
    ax[0].legend(loc="best")
    ax[1].plot(a.t, a.energy / 1e3)
    ax[1].set_ylabel("energy [kJ]")
    ax[0].set_title(f"{title}: power (model: borinot_jax.analysis)")
    paths.append(_finish(fig, ax, stages, out / "power_energy.png"))
    return paths


def contact_figure(t, forces, active, contacts, stages, path, title: str) -> Path:
    """Contact forces of a solved mission, one panel per declared contact, its contact phases
    shaded.

    Args:
      t: (N,) node times [s]. forces, active: (N, nc) (``trajectory`` ``contact_forces``,
        ``contact_active``). contacts: [(name, frame, type, axes, first row, rows)].
      stages: [(name, t_start, t_end, kind)].
    """
    plt = _pyplot()
    fig, axes = plt.subplots(len(contacts), 1, figsize=(8, 2.6 * len(contacts)), sharex=True, squeeze=False)
    axes = axes[:, 0]
    for ax, (name, frame, ctype, axes_kind, start, rows) in zip(axes, contacts, strict=True):
        held = active[:, start] > 0
        for k in np.nonzero(held)[0]:
            ax.axvspan(t[k], t[k] + (t[1] - t[0] if len(t) > 1 else 0.0), color="tab:green", alpha=0.15, lw=0, zorder=1)
        labels = ("f_x", "f_y", "f_z", "n_x", "n_y", "n_z")[:rows]
        for j in range(rows):
            unit = "N" if j < 3 else "N m"
            ax.step(t, forces[:, start + j], where="post", lw=1, label=f"{labels[j]} [{unit}]")
        ax.set_ylabel(f"{name} ({ctype}, {axes_kind})")
        ax.set_title(f"{frame}: contact force (held: green)", fontsize=9)
        ax.legend(loc="upper right", fontsize=7, ncol=min(rows, 6))
    fig.suptitle(f"{title}: contact forces")
    return _finish(fig, axes, stages, path)


def comparison_figure(curves: dict[str, tuple[np.ndarray, np.ndarray]], ylabel: str, path, title: str, normalise: bool = False):
    """Several labelled (t, y) curves on one axis; optional time normalised to [0, 1]."""
    plt = _pyplot()
    fig, ax = plt.subplots(1, 1, figsize=(8, 4))
    for label, (t, y) in curves.items():
        tt = t / t[-1] if normalise else t
        ax.plot(tt, y, label=label)
    ax.set_xlabel("normalised time" if normalise else "time [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    return _save(fig, path)


def closed_loop_figures(res, out_dir, title: str, model, plan_contacts=()) -> list[Path]:
    """Reference vs actual, controls, and the MPC solve-time histogram of a closed-loop run;
    with ``plan_contacts`` (a plant with contact surfaces) also ``contact_forces.png``: per
    surface the plant's normal and tangential force against the plan's, the planned contact
    phase shaded.

    ``plan_contacts``: one (name, t (N,) node times [s], f (N, 3) planned world force on the
    robot [N], held (N,) bool, normal (3,)) per surface, in the plant's surface order.
    """
    plt = _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for i, c in enumerate("xyz"):
        line = ax[0].plot(res.t, res.xs[:, i], label=f"{c}")[0]
        ax[0].plot(res.t, res.x_ref[:, i], "--", color=line.get_color(), lw=0.9)
    ax[0].set_ylabel("base position [m]\n(solid: actual, dashed: reference)")
    ax[0].legend(loc="best")
    ax[1].plot(res.t, 100 * res.position_error)
    ax[1].set_ylabel("position error [cm]")
    ax[1].set_xlabel("time [s]")
    ax[0].set_title(f"{title}: tracking" + (" (planned contact: green)" if plan_contacts else ""))
    for a in ax:
        a.grid(alpha=0.3)
        for _, tp, _, held, _ in plan_contacts:  # the plan's contact phases
            dtp = tp[1] - tp[0] if len(tp) > 1 else 0.0
            for k in np.nonzero(held)[0]:
                a.axvspan(tp[k], tp[k] + dtp, color="tab:green", alpha=0.08, lw=0, zorder=0)
    paths.append(_save(fig, out / "tracking.png"))
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    nr = model.nr
    for k in range(nr):
        ax[0].plot(res.t, res.us[:, k], lw=0.8)
    ax[0].set_ylabel("rotor thrust [N]")
    for j in range(model.nj):
        ax[1].plot(res.t, res.us[:, nr + j], label=model.joint_names[j])
    ax[1].set_ylabel("joint torque [N m]")
    ax[1].legend(loc="best", fontsize=8)
    ax[1].set_xlabel("time [s]")
    ax[0].set_title(f"{title}: applied controls")
    for a in ax:
        a.grid(alpha=0.3)
    paths.append(_save(fig, out / "controls.png"))
    fig, ax = plt.subplots(1, 1, figsize=(7, 4))
    ax.hist(res.solve_ms, bins=50)
    ax.axvline(1e3 * res.mpc_period_s, color="r", ls="--", label="budget")
    ax.set_xlabel("MPC solve time [ms]")
    ax.set_ylabel("ticks")
    ax.legend()
    ax.set_title(f"{title}: solve times (median {np.median(res.solve_ms):.2f} ms)")
    paths.append(_save(fig, out / "solve_times.png"))
    if plan_contacts and res.surface_forces is not None:
        fig, axes = plt.subplots(len(plan_contacts), 1, figsize=(9, 3 * len(plan_contacts)), sharex=True, squeeze=False)
        for s, (ax, (name, tp, fp, held, n)) in enumerate(zip(axes[:, 0], plan_contacts, strict=True)):
            n = np.asarray(n, float)
            dtp = tp[1] - tp[0] if len(tp) > 1 else 0.0
            for k in np.nonzero(held)[0]:
                ax.axvspan(tp[k], tp[k] + dtp, color="tab:green", alpha=0.12, lw=0, zorder=0)
            f = res.surface_forces[:, s]
            fn = f @ n
            ax.plot(res.t, fn, lw=1, label="plant normal")
            ax.plot(res.t, np.linalg.norm(f - fn[:, None] * n, axis=1), lw=1, label="plant tangential")
            pn = fp @ n
            ax.step(tp, pn, where="post", color="k", ls="--", lw=1, label="plan normal")
            ax.step(tp, np.linalg.norm(fp - pn[:, None] * n, axis=1), where="post", color="0.5", ls="--", lw=1,
                    label="plan tangential")
            ax.set_ylabel(f"{name} [N]")
            ax.grid(alpha=0.3)
            ax.legend(loc="upper right", fontsize=7, ncol=2)
        axes[-1, 0].set_xlabel("time [s]")
        axes[0, 0].set_title(f"{title}: contact forces (planned contact: green)")
        paths.append(_save(fig, out / "contact_forces.png"))
    return paths
