"""Benchmark: time to first result from the command line, next to Crocoddyl's whole process.

Runs the CLI as a new process each time (what a user waits for, imports included), with a
fresh cache folder per route:

- ``missions`` (list the bundled missions), ``--help`` and ``validate`` of the bundled files;
- ``solve sagittal_2.0`` with an empty cache (cold), then again (warm);
- ``solve sagittal_1.8`` (a new mission of an already compiled structure: same cost terms,
  other numbers);
- ``solve bench_sagittal`` (other cost terms on the same horizon bucket: sagittal_2.0's without
  its ``tail_down`` joint term, and another iteration limit; with the program store it
  loads sagittal_2.0's program with that slot at zero weight, ``missions.compile_for_store``);

each through three routes: the XLA persistent cache alone (``BORINOT_PROGRAM_STORE=0``), with
the solver program store's exported programs (``BORINOT_PROGRAM_EXECUTABLES=0``), and with its
executables too (``borinot_jax/solvers/programs.py``, the CLI's default). The processes write
Python's bytecode cache as on a user's machine (``PYTHONDONTWRITEBYTECODE`` is removed from
their environment). Crocoddyl's
whole process builds and solves the equivalent ``bench_sagittal`` manoeuvre (import, model,
problem, SolverBoxFDDP). Warm cases are medians of ``--repeats`` runs; cold cases run once.

    python benchmarks/bench_startup.py [--repeats 3] [--no-crocoddyl]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _common

ROOT = Path(__file__).resolve().parents[1]

CROCODDYL_PROCESS = """
import time, numpy as np
t0 = time.perf_counter()
import crocoddyl, pinocchio as pin
from borinot_jax.dynamics.description import load_description
from tests.crocoddyl_reference.bench_sagittal import crocoddyl_problem
from tests.crocoddyl_reference.crocoddyl_models import state_and_actuation
desc = load_description("borinot")
state, actuation = state_and_actuation(desc)
x0 = state.zero()
data = actuation.createData()
actuation.calc(data, x0, np.zeros(actuation.nu))
b = pin.rnea(desc.pin_model, desc.pin_model.createData(), x0[: state.nq], np.zeros(state.nv), np.zeros(state.nv))
u_hover = np.linalg.pinv(data.dtau_du) @ b  # minimum-norm hover controls, without JAX
problem, xs, us = crocoddyl_problem(desc, u_hover)
solver = crocoddyl.SolverBoxFDDP(problem)
solver.solve(xs, us, 200)
print(solver.iter, solver.cost, time.perf_counter() - t0)
"""


def run(cmd: list[str], env: dict) -> tuple[float, str]:
    t = time.perf_counter()
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT, timeout=900)
    wall = time.perf_counter() - t
    if out.returncode not in (0, 3):
        raise RuntimeError(f"{' '.join(cmd)} failed ({out.returncode}):\n{out.stderr[-2000:]}")
    return wall, out.stdout


def user_env(**extra) -> dict:
    env = dict(os.environ, **extra)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def solve(mission: str, cache: Path, store: bool, repeats: int = 1, executables: bool = True) -> dict:
    env = user_env(BORINOT_PROGRAM_STORE="1" if store else "0", BORINOT_PROGRAM_EXECUTABLES="1" if executables else "0")
    walls, summaries = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            wall, stdout = run([sys.executable, "-m", "borinot_jax.cli", "solve", mission, "--json", "--quiet",
                                "--cache-dir", str(cache), "--out", str(Path(tmp) / "t.npz")], env)
        walls.append(wall)
        summaries.append(json.loads(stdout.strip().splitlines()[-1]))
    return {"wall_s": statistics.median(walls), "compile_s": statistics.median(s["compile_s"] for s in summaries),
            "solve_s": statistics.median(s["solve_s"] for s in summaries), "iterations": summaries[0]["iterations"],
            "status": summaries[0]["status"], "runs": len(walls)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="runs of each warm case (median)")
    ap.add_argument("--no-crocoddyl", action="store_true")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    _common.setup()
    rows = []

    def row(case, route, result):
        rows.append({"case": case, "route": route, **result})
        print(f"  {case:40s} {route:22s} wall {result['wall_s']:6.2f} s"
              + (f"  compile/load {result['compile_s']:6.2f} s  solve {result['solve_s']:.3f} s" if "compile_s" in result else ""),
              flush=True)

    library = sorted(str(f) for f in (ROOT / "borinot_jax" / "missions" / "library").glob("*.yaml"))
    for argv, case in ((["missions"], "borinot missions"), (["--help"], "borinot --help"),
                       (["validate", *library], f"borinot validate ({len(library)} files)")):
        walls = [run([sys.executable, "-m", "borinot_jax.cli", *argv], user_env())[0] for _ in range(args.repeats)]
        row(case, "-", {"wall_s": statistics.median(walls), "runs": len(walls)})

    with tempfile.TemporaryDirectory() as tmp:
        for store, exe, route in ((False, False, "XLA cache only"), (True, False, "+ exported programs"),
                                  (True, True, "+ executables")):
            cache = Path(tmp) / route.replace(" ", "_").replace("+", "")
            row("solve sagittal_2.0, empty cache", route, solve("sagittal_2.0", cache, store, 1, exe))
            row("solve sagittal_2.0, warm", route, solve("sagittal_2.0", cache, store, args.repeats, exe))
            row("solve sagittal_1.8 (same structure)", route, solve("sagittal_1.8", cache, store, args.repeats, exe))
            row("solve bench_sagittal (a subset of the terms)", route, solve("bench_sagittal", cache, store, 1, exe))

    if not args.no_crocoddyl:
        walls, inner = [], []
        for _ in range(args.repeats):
            wall, stdout = run([sys.executable, "-c", CROCODDYL_PROCESS], user_env(PYTHONPATH=str(ROOT)))
            walls.append(wall)
            inner.append(float(stdout.split()[-1]))
        row("Crocoddyl whole process (bench_sagittal)", "crocoddyl 3.2.1",
            {"wall_s": statistics.median(walls), "in_process_s": statistics.median(inner), "runs": len(walls)})

    _common.write_json("bench_startup", {"machine": _common.machine_info(), "rows": rows}, args.out)


if __name__ == "__main__":
    main()
