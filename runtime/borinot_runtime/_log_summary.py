"""What a flight log says: a summary dict and a figure (:meth:`FlightLog.summary` / ``.plot``).

Kept apart from :mod:`.log` because only post-flight tools need it; matplotlib is imported
here, lazily, on its Agg canvas (no display and no change of pyplot's backend).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from borinot_jax._atomic import atomic_file

if TYPE_CHECKING:
    from ._log_read import FlightLog


def _pct(values) -> dict | None:
    """p50/p99/max of the finite values (None if there are none)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)), "max": float(v.max())}


def _is_stats(v) -> bool:
    return isinstance(v, dict) and {"p50", "p99", "max"} <= v.keys()


def _merge_windows(windows: list[dict]) -> dict | None:
    """Per-window p50/p99/max -> over the run: median of the p50s, max of the p99s (an upper
    bound of the run's p99) and max of the maxima."""
    if not windows:
        return None
    col = {k: np.array([np.nan if w[k] is None else w[k] for w in windows], dtype=float) for k in ("p50", "p99", "max")}
    if not np.isfinite(col["max"]).any():
        return None
    return {"p50": float(np.nanmedian(col["p50"])), "p99": float(np.nanmax(col["p99"])),
            "max": float(np.nanmax(col["max"]))}


def _timing(log: FlightLog) -> dict | None:
    recs = [r for _, r in log.topic("/timing")]
    if not recs:
        return None
    out: dict = {"windows": len(recs), "ticks": int(sum(r.get("ticks", 0) for r in recs)),
                 "overruns": int(sum(r.get("overruns", 0) for r in recs))}
    names = sorted({k for r in recs for k, v in r.items() if _is_stats(v)})
    for k in names:
        out[k] = _merge_windows([r[k] for r in recs if _is_stats(r.get(k))])
    nested = sorted({(k, n) for r in recs for k, v in r.items() if isinstance(v, dict) and not _is_stats(v)
                     for n, s in v.items() if _is_stats(s)})
    for k, n in nested:
        out.setdefault(k, {})[n] = _merge_windows([r[k][n] for r in recs if _is_stats(r.get(k, {}).get(n))])
    return out


def planned_positions(log: FlightLog):
    """The base position the controller planned for each odometry sample.

    For each ``/odometry`` message, the newest ``/mpc/plan`` published at or before it is
    interpolated at the odometry time (nodes ``t + k dt_s``; position = state[:3]).

    Returns ``(t (n,), p_odometry (n, 3), p_plan (n, 3), p_reference (n, 3))`` [s, m], NaN
    where no plan covers the time or plans carry no ``reference_position_m``; None when the
    log has no odometry or no plan.
    """
    t_o, p_o = log.series("/odometry", "position_m")
    plans = log.topic("/mpc/plan")
    if not plans or t_o.size == 0 or p_o.dtype == object or p_o.ndim != 2:
        return None
    t_pub = np.array([t for t, _ in plans])
    idx = np.searchsorted(t_pub, t_o, side="right") - 1  # non-decreasing, as t_o is sorted
    p_plan = np.full((t_o.size, 3), np.nan)
    p_ref = np.full((t_o.size, 3), np.nan)
    starts = np.flatnonzero(np.diff(idx, prepend=-2))
    for a, b in zip(starts, np.append(starts[1:], idx.size), strict=True):
        j = idx[a]
        if j < 0:
            continue
        rec = plans[j][1]
        states = np.asarray(rec.get("states"), dtype=float)
        dt = float(rec.get("dt_s", 0.0))
        if states.ndim == 2 and states.shape[1] >= 3 and dt > 0:
            s = (t_o[a:b] - float(rec["t"])) / dt
            ok = (s >= 0) & (s <= states.shape[0] - 1)
            nodes = np.arange(states.shape[0])
            for axis in range(3):
                p_plan[a:b, axis] = np.where(ok, np.interp(s, nodes, states[:, axis]), np.nan)
        ref = rec.get("reference_position_m")
        if ref is not None and np.shape(ref) == (3,):
            p_ref[a:b] = ref
    return t_o, p_o[:, :3], p_plan, p_ref


def _error_stats(e: np.ndarray) -> dict | None:
    ok = np.all(np.isfinite(e), axis=1)
    if not ok.any():
        return None
    e = e[ok]
    norm = np.linalg.norm(e, axis=1)
    return {"rms": float(np.sqrt(np.mean(norm**2))), "max": float(norm.max()),
            "rms_xyz": [float(x) for x in np.sqrt(np.mean(e**2, axis=0))], "samples": int(ok.sum()),
            "coverage": float(ok.mean())}


def summarize(log: FlightLog) -> dict:
    """A JSON-ready summary of a flight log:

    - ``truncated``, ``error``: as in :class:`FlightLog`;
    - ``t_start_s``, ``t_end_s``, ``duration_s``: span of all message times [s];
    - ``messages``: topic -> count; ``mission``, ``platform``: from ``/meta``, if any;
    - ``dropped``, ``log_errors``: the logger's counters from its last ``/log/stats`` (None
      without one; a crashed file gives the counts at its last flush);
    - ``supervisor``: ``events`` [[t, event]], ``states`` [[t, state]] (each change),
      ``final_state`` — if ``/supervisor`` exists;
    - ``timing``: per quantity of ``/timing`` (e.g. ``compute_ms``), the median of the
      windows' p50, the max of their p99 and max; ``ticks``/``overruns`` summed;
    - ``solve_ms``: p50/p99/max over the plans; ``iterations``: p50/p99/max; ``status``:
      status -> count — if ``/mpc/plan`` exists;
    - ``tracking_error_m``: odometry position vs the plan's position at that time (see
      :func:`planned_positions`): ``rms``, ``max``, ``rms_xyz``, ``samples``, ``coverage``;
      ``reference_error_m`` likewise against ``reference_position_m`` when plans carry it.
    """
    firsts = [log.times(t)[[0, -1]] for t in log.topics]
    t0 = float(min(f[0] for f in firsts)) if firsts else None
    t1 = float(max(f[1] for f in firsts)) if firsts else None
    out: dict = {"path": str(log.path), "truncated": log.truncated, "error": log.error,
                 "t_start_s": t0, "t_end_s": t1, "duration_s": None if t0 is None else t1 - t0,
                 "messages": {t: log.count(t) for t in log.topics}, "dropped": None, "log_errors": None}
    meta = log.topic("/meta")
    if meta:
        out["mission"], out["platform"] = meta[-1][1].get("mission"), meta[-1][1].get("platform")
    stats = log.topic("/log/stats")
    if stats:
        out["dropped"] = stats[-1][1].get("dropped")
        out["log_errors"] = stats[-1][1].get("errors")
    sup = log.topic("/supervisor")
    if sup:
        states, last = [], None
        for t, r in sup:
            if r.get("state") != last:
                states.append([t, r.get("state")])
                last = r.get("state")
        out["supervisor"] = {"events": [[t, e] for t, r in sup for e in r.get("events", [])], "states": states,
                             "final_state": last}
    timing = _timing(log)
    if timing is not None:
        out["timing"] = timing
    plans = log.topic("/mpc/plan")
    if plans:
        out["solve_ms"] = _pct([np.nan if r.get("solve_ms") is None else r["solve_ms"] for _, r in plans])
        out["iterations"] = _pct([r.get("iterations", np.nan) for _, r in plans])
        status: dict[str, int] = {}
        for _, r in plans:
            status[str(r.get("status"))] = status.get(str(r.get("status")), 0) + 1
        out["status"] = status
    track = planned_positions(log)
    if track is not None:
        _, p_o, p_plan, p_ref = track
        out["tracking_error_m"] = _error_stats(p_o - p_plan)
        if np.isfinite(p_ref).any():
            out["reference_error_m"] = _error_stats(p_o - p_ref)
    return out


# -- the figure -----------------------------------------------------------------------------


def _no_data(ax, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what}", ha="center", va="center", transform=ax.transAxes, color="0.5")


def _position_panel(ax, log: FlightLog, t0: float) -> None:
    track = planned_positions(log)
    t, p = log.series("/odometry", "position_m")
    if t.size == 0 or p.dtype == object or p.ndim != 2:
        _no_data(ax, "odometry")
        return
    for axis, (name, color) in enumerate(zip("xyz", ("C0", "C1", "C2"), strict=True)):
        ax.plot(t - t0, p[:, axis], color=color, lw=1.0, label=f"{name}")
        if track is not None:
            ax.plot(t - t0, track[2][:, axis], color=color, lw=0.8, ls="--")
            if np.isfinite(track[3][:, axis]).any():
                ax.plot(t - t0, track[3][:, axis], color=color, lw=0.8, ls=":")
    ax.set_ylabel("position [m]")
    ax.set_title("base position (solid), planned (dashed), reference (dotted)", fontsize=9)
    ax.legend(loc="upper right", fontsize=8, ncol=3)


def _rotor_panel(ax, log: FlightLog, t0: float) -> None:
    t, u = log.series("/commands/rotors", "thrust_n")
    if t.size == 0 or u.dtype == object:
        _no_data(ax, "rotor commands")
        return
    ax.plot(t - t0, u.reshape(t.size, -1), lw=0.8)
    ax.set_ylabel("thrust [N]")
    ax.set_title("rotor commands", fontsize=9)


def _solve_panel(ax, log: FlightLog, t0: float) -> None:
    t, ms = log.series("/mpc/plan", "solve_ms")
    if t.size == 0 or ms.dtype == object:
        _no_data(ax, "MPC plans")
        return
    ax.plot(t - t0, ms, ".", ms=2, color="C3")
    ax.set_ylabel("solve [ms]")
    stats = _pct(ms)
    if stats is not None:
        ax.set_title(f"MPC solve time (p50 {stats['p50']:.2f} ms, p99 {stats['p99']:.2f} ms)", fontsize=9)


def _supervisor_panel(ax, log: FlightLog, t0: float) -> None:
    sup = log.topic("/supervisor")
    if not sup:
        _no_data(ax, "supervisor records")
        return
    names: list[str] = []
    for _, r in sup:
        if r.get("state") not in names:
            names.append(r.get("state"))
    t = np.array([s[0] for s in sup]) - t0
    ax.step(t, [names.index(r.get("state")) for _, r in sup], where="post", color="k", lw=1.0)
    ax.set_yticks(range(len(names)), [str(n) for n in names], fontsize=8)
    ax.set_ylim(-0.5, len(names) - 0.5)
    events = [(ti, e) for ti, (_, r) in zip(t, sup, strict=True) for e in r.get("events", [])]
    for ti, e in events[:12]:
        ax.axvline(ti, color="C3", lw=0.6, alpha=0.6)
        ax.text(ti, len(names) - 0.6, e, rotation=90, fontsize=6, va="top", ha="right", color="C3")
    ax.set_title(f"supervisor state ({len(events)} events)", fontsize=9)


def plot(log: FlightLog, path: Path) -> Path:
    """Draw the four panels and write ``path`` atomically (a temporary file, then a rename)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    t0 = min((log.times(t)[0] for t in log.topics), default=0.0)
    fig = Figure(figsize=(10, 10))
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, 1, sharex=True)
    for panel, ax in zip((_position_panel, _rotor_panel, _solve_panel, _supervisor_panel), axes, strict=True):
        panel(ax, log, t0)
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel("time since log start [s]")
    fig.suptitle(f"{log.path.name}{' (truncated)' if log.truncated else ''}", fontsize=10)
    fig.tight_layout()
    with atomic_file(path) as f:
        fig.savefig(f, format="png", dpi=100)
    return path
