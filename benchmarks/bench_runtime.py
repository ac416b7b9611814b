"""Benchmark: the onboard runtime's loop on this machine, flying the simulated vehicle.

Flights of ``sagittal_2.0`` through the real UDP link (``borinot_runtime.fly.fly_sim``), in
configurations:

- ``mpc``: the flight as ``borinot fly`` flies it (400 Hz loop, 100 Hz MPC worker thread);
- ``hold_only``: the same loop with no MPC worker (the hover-hold LQR for the mission's
  duration): the loop's timing without a solve beside it;
- ``mpc_normal_scheduler``: as ``mpc`` with the loop thread on the normal scheduler (no
  SCHED_FIFO: what a user without CAP_SYS_NICE gets).

Per flight: loop period, wake-up lateness and compute time (p50 / p99 / max), overruns,
input ages at use (odometry, joint state, MPC plan), the MPC's solve times and deadline
misses, the end-to-end latency (the odometry sample a rotor command was computed from ->
the simulated plant's step that applies it, measured in the vehicle process on the same
monotonic clock), and the CPU time of each thread (loop, MPC worker, UDP receive, log
writer) and of the vehicle process during the mission, as a share of one core.

Configuration (as ``borinot fly --sim``; on the NUC the loop would have an isolated core):
this process (loop, MPC worker, receive and log-writer threads, JAX) pinned to the last
allowed CPU, the simulated vehicle (SCHED_FIFO 70) free on every CPU. Results: a table on stdout and
``benchmarks/results/bench_runtime.json``; timing never decides a pass or fail.

    python benchmarks/bench_runtime.py [--repeats 3] [--mission sagittal_2.0]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path

import _common
import numpy as np

CLK = os.sysconf("SC_CLK_TCK")


def _cpu_s(path: str) -> float | None:
    try:
        fields = Path(path).read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK  # utime + stime
    except (OSError, IndexError, ValueError):
        return None


class CpuProbe:
    """CPU seconds of the flight's threads and of the vehicle between mission start and end."""

    def __init__(self):
        self.start, self.end, self.t = {}, {}, [None, None]

    def __call__(self, flight, vehicle):
        from borinot_runtime.supervisor import State

        main = threading.main_thread().native_id
        phase = State.MISSION if flight.config.mpc_enabled else State.TAKEOFF  # hold_only hovers in take-off
        while flight.supervisor.state is not phase:
            if flight.supervisor.state in (State.SAFE, State.DISARMED):
                return
            time.sleep(0.002)
        tids = {"loop": main, "mpc_worker": flight.worker._thread.native_id if flight.worker._thread else None,
                "receive": getattr(flight.vehicle.flight_controller.link, "thread_id", None),
                "log_writer": flight.logger.thread_id if flight.logger is not None else None}
        paths = {k: f"/proc/self/task/{v}/stat" for k, v in tids.items() if v is not None}
        paths["vehicle_process"] = f"/proc/{vehicle.pid}/stat"
        self.t[0] = time.monotonic()
        self.start = {k: _cpu_s(p) for k, p in paths.items()}
        while flight.supervisor.state is phase:
            time.sleep(0.01)
        self.t[1] = time.monotonic()
        self.end = {k: _cpu_s(p) for k, p in paths.items()}

    def shares(self) -> dict:
        if self.t[1] is None:
            return {}
        wall = self.t[1] - self.t[0]
        return {k: (self.end[k] - self.start[k]) / wall for k in self.start
                if self.start[k] is not None and self.end.get(k) is not None}


def fly_once(plan, ctrl, config_name: str, log_dir: Path) -> dict:
    from borinot_runtime.fly import fly_sim, sim_flight_config
    from borinot_runtime.log import read_log

    config = dataclasses.replace(
        sim_flight_config(realtime_priority=None if config_name == "mpc_normal_scheduler" else 80),
        mpc_enabled=config_name != "hold_only")
    probe = CpuProbe()
    log_path = log_dir / f"{config_name}.mcap"
    s = fly_sim(plan, log_path=log_path, mpc=ctrl, flight_config=config, fault=probe, progress=lambda m: None)
    log = read_log(log_path)
    ages = {}
    for quantity in ("odometry", "joint", "plan"):
        pairs = [r["input_age_ms"][quantity] for _, r in log.topic("/timing") if r.get("input_age_ms")]
        p50 = [p["p50"] for p in pairs if p.get("p50") is not None]
        p99 = [p["p99"] for p in pairs if p.get("p99") is not None]
        mx = [p["max"] for p in pairs if p.get("max") is not None]
        ages[quantity] = {"p50": statistics.median(p50) if p50 else None, "p99": max(p99) if p99 else None,
                          "max": max(mx) if mx else None}
    return {
        "status": s["status"], "final_state": s["final_state"], "pos_rms_m": s["pos_rms_m"],
        "loop_period_ms": s["loop_period_ms"], "loop_lateness_ms": s["loop_lateness_ms"],
        "compute_ms": s["compute_ms"], "overruns": s["overruns"], "ticks": int(log.count("/loop")),
        "input_age_ms": ages, "mpc_solve_ms": s["mpc_solve_ms"], "mpc_ticks": s["mpc_ticks"],
        "mpc_deadline_misses": s["mpc_deadline_misses"], "fallbacks": s["fallbacks"],
        "end_to_end_latency_ms": (s.get("vehicle") or {}).get("command_latency_ms"),
        "vehicle_step_lateness_us": (s.get("vehicle") or {}).get("lateness_us"),
        "cpu_share_during_mission": probe.shares(), "realtime": s.get("realtime"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--mission", default="sagittal_2.0")
    ap.add_argument("--configs", default="mpc,hold_only,mpc_normal_scheduler")
    args = ap.parse_args()
    from borinot_runtime.fly import runtime_cpu

    cpu = runtime_cpu()
    _common.configure_cpu_process(cpu)
    import jax

    jax.config.update("jax_enable_x64", True)
    from borinot_runtime.fly import plan_from_mission

    from borinot_jax import mpc as bm
    from borinot_jax.dynamics import hover_controls
    from borinot_jax.missions import load_mission

    spec = load_mission(args.mission)
    plan = plan_from_mission(spec, None, lambda m: None)
    ctrl = bm.rail_mpc(plan.model, plan.xs, plan.us, plan.dt, np.asarray(hover_controls(plan.model, plan.xs[0])))
    ctrl.compile(plan.xs[0])
    results = {name: [] for name in args.configs.split(",")}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            for name in results:  # round robin: drifts of the machine hit every configuration alike
                r = fly_once(plan, ctrl, name, Path(tmp))
                results[name].append(r)
                print(f"[{k + 1}/{args.repeats}] {name}: {r['final_state']}, loop p99 "
                      f"{r['loop_period_ms']['p99']:.2f} ms, overruns {r['overruns']}", flush=True)

    def med(rows, *keys):
        vals = []
        for r in rows:
            v = r
            for key in keys:
                v = None if v is None else v.get(key)
            if v is not None:
                vals.append(v)
        return statistics.median(vals) if vals else float("nan")

    print(f"\n{args.mission}, {args.repeats} flights per configuration (medians over flights)")
    head = ("config", "period p50/p99/max [ms]", "lateness p99", "compute p50/p99", "overruns", "odom age p99",
            "plan age p99", "e2e latency p50/p99 [ms]", "solve p50/p99", "misses", "pos RMS")
    print(" | ".join(head))
    for name, rows in results.items():
        print(" | ".join([
            name,
            f"{med(rows, 'loop_period_ms', 'p50'):.3f}/{med(rows, 'loop_period_ms', 'p99'):.2f}/"
            f"{med(rows, 'loop_period_ms', 'max'):.2f}",
            f"{med(rows, 'loop_lateness_ms', 'p99'):.2f}",
            f"{med(rows, 'compute_ms', 'p50'):.3f}/{med(rows, 'compute_ms', 'p99'):.2f}",
            f"{med(rows, 'overruns'):.0f}",
            f"{med(rows, 'input_age_ms', 'odometry', 'p99'):.2f}",
            f"{med(rows, 'input_age_ms', 'plan', 'p99'):.2f}",
            f"{med(rows, 'end_to_end_latency_ms', 'p50'):.2f}/{med(rows, 'end_to_end_latency_ms', 'p99'):.2f}",
            f"{med(rows, 'mpc_solve_ms', 'median'):.2f}/{med(rows, 'mpc_solve_ms', 'p99'):.2f}",
            f"{med(rows, 'mpc_deadline_misses'):.0f}",
            f"{100 * med(rows, 'pos_rms_m'):.2f} cm",
        ]))
    print("\nCPU share of one core during the mission (median over flights):")
    for name, rows in results.items():
        shares = [r["cpu_share_during_mission"] for r in rows]
        keys = sorted({k for sh in shares for k in sh})
        print(f"  {name}: " + ", ".join(
            f"{k} {100 * statistics.median([sh[k] for sh in shares if k in sh]):.0f} %" for k in keys))
    out = _common.RESULTS_DIR / "bench_runtime.json"
    out.write_text(json.dumps({"machine": _common.machine_info(), "mission": args.mission, "repeats": args.repeats,
                               "configuration": {"runtime_cpu": cpu, "vehicle_cpus": "all"},
                               "results": results}, indent=1, default=str))
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
