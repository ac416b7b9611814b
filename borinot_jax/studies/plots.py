"""Figures of a study (PNG, written atomically): each metric against each parameter with its
gradient drawn as a short tangent at every design, the optimisation path, and the best
design's trajectory next to the nominal one."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..plots import _pyplot, _save


def _metric_vs_parameter(summary: dict, out_dir: Path) -> Path:
    plt = _pyplot()
    names = summary["parameters"]
    rows = summary["designs"]
    missions = list(rows[0]["metrics"])
    metrics = [k for k in rows[0]["gradients"][missions[0]]]
    fig, axes = plt.subplots(len(metrics), len(names), figsize=(max(6.0, 3.6 * len(names)), 2.4 * len(metrics)), squeeze=False)
    for i, k in enumerate(metrics):
        for j, p in enumerate(names):
            ax = axes[i, j]
            for m in missions:
                x = np.array([r["design"][p] for r in rows])
                y = np.array([r["metrics"][m][k] for r in rows])
                g = np.array([r["gradients"][m][k][p] for r in rows])
                ax.plot(x, y, "o", ms=3, label=m if len(missions) > 1 else None)
                span = (x.max() - x.min()) or 1.0
                h = 0.04 * span
                for xi, yi, gi in zip(x, y, g, strict=True):
                    if np.isfinite(gi):  # the gradient as a tangent tick
                        ax.plot([xi - h, xi + h], [yi - gi * h, yi + gi * h], "-", color="C3", lw=1)
            if i == len(metrics) - 1:
                ax.set_xlabel(p)
            if j == 0:
                ax.set_ylabel(k, fontsize=8)
    fig.suptitle(f"{summary['study']}: metrics of the optimum vs design (red: gradient through the solver)", fontsize=9)
    return _save(fig, out_dir / "metrics_vs_parameters.png")


def _optimisation_path(summary: dict, out_dir: Path) -> Path:
    plt = _pyplot()
    opt = summary["optimise"]
    path = np.array(opt["path"])
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    axes[0].plot(opt["path_objective"], "o-")
    axes[0].set_xlabel("evaluation")
    axes[0].set_ylabel("objective")
    for q, p in enumerate(summary["parameters"]):
        axes[1].plot(path[:, q], "o-", label=p)
    axes[1].set_xlabel("evaluation")
    axes[1].set_ylabel("parameter [SI]")
    axes[1].legend(fontsize=7)
    fig.suptitle(f"{summary['study']}: optimisation ({opt['method']})", fontsize=9)
    return _save(fig, out_dir / "optimisation.png")


def _best_vs_nominal(summary: dict, runner, out_dir: Path) -> Path | None:
    """Tilt and joint torques of the best design's optimum next to the nominal design's (first mission)."""
    import jax.numpy as jnp

    from ..solvers import solve
    from .design import apply_design
    from .metrics import tilt_deg

    if summary["best"] is None:
        return None
    plt = _pyplot()
    mission = runner.compiled[0]
    best = np.array([summary["best"]["design"][p] for p in summary["parameters"]])
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for label, theta in (("nominal", runner.nominal), ("best", best)):
        pb = apply_design(mission.problem, runner.spec.parameters, jnp.asarray(theta))
        sol = solve(pb, runner.solver, mission.xs_init, mission.us_init)
        xs, us = mission.trim(sol.xs, sol.us)
        t = mission.times
        axes[0].plot(t, np.asarray(tilt_deg(jnp.asarray(xs[:, 3:7]))), label=label)
        for j, name in enumerate(runner.model.joint_names):
            axes[1].plot(t[:-1], us[:, runner.model.nr + j], label=f"{label} {name.split('__')[-1]}")
    axes[0].set_ylabel("tilt [deg]")
    axes[1].set_ylabel("joint torque [N m]")
    for ax in axes:
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=7)
    fig.suptitle(f"{summary['study']}: best design vs nominal on {mission.spec.name}", fontsize=9)
    return _save(fig, out_dir / "best_vs_nominal.png")


def study_figures(summary: dict, runner, out_dir: Path) -> list[Path]:
    """Write the study's figures into ``out_dir``; returns their paths."""
    out = []
    if summary["designs"]:
        out.append(_metric_vs_parameter(summary, out_dir))
    if summary.get("optimise"):
        out.append(_optimisation_path(summary, out_dir))
    f = _best_vs_nominal(summary, runner, out_dir)
    if f is not None:
        out.append(f)
    return out
