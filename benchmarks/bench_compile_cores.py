"""Benchmark: XLA:CPU compile time of the solver against the number of CPU cores it may use.

Each case is a new process whose CPU affinity is set *before JAX starts* (XLA sizes its
compile thread pool then; widening the affinity later gains nothing, measured), with no
persistent cache. It compiles the ``bench_sagittal`` box-FDDP solve (one ``jit`` of the whole
while loop, 255 nodes) and then times 10 solves. The CLI pins itself to one core (the jaxlib
hang on the project's 2-core VMs, ``borinot_jax/_cpu.py``), so this is what pinning costs
on a larger machine.

    python benchmarks/bench_compile_cores.py [--cores 1 2 4 8 16] [--model-npz M.npz]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import _common

ROOT = Path(__file__).resolve().parents[1]

CASE = """
import os, sys, time, json
os.sched_setaffinity(0, set(json.loads(sys.argv[1])))
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false --xla_cpu_use_fusion_emitters=false")
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
from borinot_jax import dynamics as bd, solvers
from tests.crocoddyl_reference import bench_sagittal
npz = sys.argv[2]
model = bd.load_model_file(npz) if npz else bd.build_model(bd.load_description("borinot"))
problem, xs0, us0 = bench_sagittal.ours(model)
solver = solvers.BoxFDDP(max_iter=200)
run = jax.jit(lambda p, xs, us: solvers.fddp.run(p, solver, xs, us))
t0 = time.perf_counter()
compiled = run.lower(problem, xs0, us0).compile()
compile_s = time.perf_counter() - t0
sol = jax.block_until_ready(compiled(problem, xs0, us0))
times = []
for _ in range(10):
    t = time.perf_counter()
    jax.block_until_ready(compiled(problem, xs0, us0))
    times.append(time.perf_counter() - t)
print(json.dumps({"compile_s": compile_s, "solve_ms": 1e3 * float(np.median(times)),
                  "iterations": int(sol.iterations), "cost": float(sol.cost)}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cores", type=int, nargs="+", default=None, help="core counts (default: 1, 2, 4, ... up to all)")
    ap.add_argument("--model-npz", default="", help="robot model file (save_model) instead of the URDF")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    allowed = sorted(os.sched_getaffinity(0))
    counts = args.cores or sorted({min(2**k, len(allowed)) for k in range(8) if 2**k <= 2 * len(allowed)})
    rows = []
    for n in counts:
        if n > len(allowed):
            print(f"skip {n} cores: only {len(allowed)} allowed", flush=True)
            continue
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
                   JAX_PLATFORMS="cpu", JAX_ENABLE_COMPILATION_CACHE="false")
        with tempfile.TemporaryDirectory() as tmp:
            out = subprocess.run([sys.executable, "-c", CASE, json.dumps(allowed[:n]), args.model_npz], env=env,
                                 capture_output=True, text=True, cwd=tmp, timeout=900)
        if out.returncode != 0:
            print(out.stderr[-2000:], file=sys.stderr)
            raise SystemExit(f"the {n}-core case failed")
        r = json.loads(out.stdout.strip().splitlines()[-1]) | {"cores": n}
        rows.append(r)
        print(f"{n:3d} cores: compile {r['compile_s']:6.2f} s, solve {r['solve_ms']:7.1f} ms "
              f"({r['iterations']} iterations, cost {r['cost']:.8g})", flush=True)
    for r in rows:
        r["compile_speedup"] = rows[0]["compile_s"] / r["compile_s"]
    print()
    _common.print_table(rows, [("cores", "cores", "d"), ("compile_s", "compile [s]", ".2f"),
                               ("compile_speedup", "speed-up", ".2f"), ("solve_ms", "solve [ms]", ".1f")])
    _common.write_json("bench_compile_cores", {"machine": _common.machine_info(), "rows": rows}, args.out)


if __name__ == "__main__":
    main()
