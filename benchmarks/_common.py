"""Shared benchmark helpers: process setup, machine description, timing, tables, JSON.

Timing rules (README "Benchmarks"): compile time is reported apart from run time; run
times are medians over repeats, each call followed by ``block_until_ready``; when JAX and
Crocoddyl are compared they are timed round-robin in the same process, and the ratio is the
median of per-round ratios (the shared CPU's speed drifts by up to 2x between runs).
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from borinot_jax._cpu import configure_cpu_process  # noqa: E402

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def setup(gpu: bool = False) -> None:
    """Pin to one core (CPU runs) before JAX starts; enable float64."""
    if not gpu:
        configure_cpu_process()
    import jax

    jax.config.update("jax_enable_x64", True)


def exit_watchdog(seconds: float = 60.0) -> None:
    """Call when a benchmark's results are written: should the process still be alive
    ``seconds`` later (bench_design's GPU run once hung after its table until the call's
    timeout, RESULTS.md), print every thread's Python stack to stderr and exit with code 1,
    so the hang is diagnosed and the next run of the call still starts."""
    import faulthandler
    import sys

    sys.stdout.flush()
    faulthandler.dump_traceback_later(seconds, exit=True, file=sys.stderr)


def machine_info() -> dict:
    import jax

    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info = {
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "cpu": cpu,
        "cpus_visible": os.cpu_count(),
        "affinity": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "python": platform.python_version(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }
    try:
        import crocoddyl
        import pinocchio

        info["crocoddyl"], info["pinocchio"] = crocoddyl.__version__, pinocchio.__version__
    except ImportError:
        pass
    return info


def borinot_states_and_controls(rng, n: int):
    """n random Borinot states (nx 17: base anywhere, joints within +-1 rad, random
    velocities) and controls (thrusts 2-8 N, torques ~N(0, 1) N m), numpy."""
    import numpy as np

    X = np.zeros((n, 17))
    X[:, :3] = rng.normal(size=(n, 3))
    quat = rng.normal(size=(n, 4))
    X[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    X[:, 7:9] = rng.uniform(-1, 1, (n, 2))
    X[:, 9:] = rng.normal(size=(n, 8))
    U = np.concatenate([rng.uniform(2, 8, (n, 6)), rng.normal(size=(n, 2))], axis=1)
    return X, U


def compile_seconds(jitted, *args) -> tuple[float, object]:
    """(trace + compile seconds, compiled executable)."""
    t = time.perf_counter()
    compiled = jitted.lower(*args).compile()
    return time.perf_counter() - t, compiled


def time_call(fn, *args) -> float:
    """Seconds for one call, results blocked on."""
    import jax

    t = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - t


def round_robin(fns: dict, repeats: int, warmup: int = 3, min_seconds: float = 0.0) -> dict[str, list[float]]:
    """Time several zero-argument callables in turn; returns per-name lists of seconds."""
    for _ in range(warmup):
        for f in fns.values():
            f()
    out = {k: [] for k in fns}
    start = time.perf_counter()
    r = 0
    while r < repeats or time.perf_counter() - start < min_seconds:
        for k, f in fns.items():
            t = time.perf_counter()
            f()
            out[k].append(time.perf_counter() - t)
        r += 1
    return out


def median(xs) -> float:
    return statistics.median(xs)


def percentile(xs, p: float) -> float:
    xs = sorted(xs)
    k = min(len(xs) - 1, max(0, int(round(p / 100 * (len(xs) - 1)))))
    return xs[k]


def ratio_of_medians_per_round(a: list[float], b: list[float]) -> float:
    """Median over rounds of a[i] / b[i]."""
    return statistics.median(x / y for x, y in zip(a, b))


def print_table(rows: list[dict], columns: list[tuple[str, str, str]]) -> None:
    """columns: (key, header, format)."""
    headers = [h for _, h, _ in columns]
    cells = [[("" if r.get(k) is None else format(r[k], f)) for k, _, f in columns] for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) if cells else len(h) for i, h in enumerate(headers)]
    print("  ".join(h.rjust(w) for h, w in zip(headers, widths)))
    print("  ".join("-" * w for w in widths))
    for c in cells:
        print("  ".join(x.rjust(w) for x, w in zip(c, widths)))


def write_json(name: str, payload: dict, out: str | None = None) -> Path:
    path = Path(out) if out else RESULTS_DIR / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2))
    print(f"\nwrote {path}")
    return path
