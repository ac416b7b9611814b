"""Running a study: batched evaluation of designs (metrics and their gradients through the
solver), sweeps, gradient-based optimisation, gradient checks, and the results file.

One compiled program per mission evaluates a batch of designs: ``vmap`` over designs of
``jacrev`` of the metric vector, whose solve (``solvers.solve``, implicit adjoint) is shared by
every metric's gradient. With several devices visible the batch is split over all of them
(``jax.sharding``; the batch rounded up to a multiple of the device count). Every evaluated design is appended to ``results.jsonl`` (one JSON
object per line, flushed and fsynced) as soon as its batch returns; a study run again with
the same output folder reads it back and evaluates only the designs it lacks, so an
interrupted study resumes without recomputing (an optimisation replays its path from the
file: scipy's steps are deterministic).

Several processes (``jax.distributed``, one per host or per GPU: ``borinot study
--distributed``) run this same code in lockstep: the devices are every process's, a batch's
designs are split over all of them, and its results gathered onto every process (so each takes
the same next step); process 0 alone reads and writes the results file (what it read back is
broadcast to the others) and prints progress. An optimisation step, one design, is solved on
every process's first device and process 0's result broadcast (so all agree to the bit).

The optimisation is scipy's (``scipy.optimize.minimize``): L-BFGS-B under bounds, SLSQP when
the study has constraints, on the parameters scaled to [0, 1]; each outer iteration's solves
are warm-started from the previous design's optima.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from .._distributed import broadcast_bytes, broadcast_from_first, gather, is_first_process, process_count, put_global
from .design import DIFFERENTIABLE, apply_design, nominal_values
from .metrics import exact_peaks, mission_metrics
from .schema import StudySpec

RESULTS_FILE = "results.jsonl"


def _key(theta) -> str:
    return json.dumps([float(f"{v:.12g}") for v in np.asarray(theta, float)])


@dataclasses.dataclass
class Evaluation:
    """One design's results: metrics[mission][metric], gradients[mission][metric][parameter],
    status/iterations per mission, and the phase that asked for it (sweep, optimise, check)."""

    theta: np.ndarray
    metrics: dict
    gradients: dict
    status: dict
    iterations: dict
    phase: str

    def to_json(self, names, study: str | None = None) -> dict:
        """Plain JSON (a metric or gradient that does not exist, e.g. a limit's gradient or the
        energy of a robot without a power model, is null, not NaN); ``study``: the fingerprint
        of the study that computed it (results files only)."""
        return {**({"study": study} if study else {}),
                "design": dict(zip(names, map(float, self.theta), strict=True)), "phase": self.phase,
                "metrics": _finite_or_none(self.metrics), "gradients": _finite_or_none(self.gradients),
                "status": self.status, "iterations": self.iterations}


def _finite_or_none(tree):
    if isinstance(tree, dict):
        return {k: _finite_or_none(v) for k, v in tree.items()}
    return tree if tree is None or math.isfinite(tree) else None


def _none_to_nan(tree):
    if isinstance(tree, dict):
        return {k: _none_to_nan(v) for k, v in tree.items()}
    return math.nan if tree is None else tree


def study_fingerprint(spec: StudySpec) -> str:
    """A hash of everything a design's results depend on: the missions (their files' text and
    weights), the parameters, the metrics and the solver settings. A results file's lines with
    another fingerprint are not reused."""
    import hashlib

    payload = json.dumps({
        "missions": [[m.name, Path(m.spec.source).read_text(), m.weight] for m in spec.missions],
        "parameters": [dataclasses.astuple(p) for p in spec.parameters],
        "metrics": list(spec.metrics), "max_iter": spec.max_iter, "th_stop": spec.th_stop,
    }, sort_keys=True, default=str)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


class StudyRunner:
    """Compiles the study's missions once and evaluates designs in batches."""

    def __init__(self, spec: StudySpec, out_dir: Path | None, log=print):
        from ..dynamics import build_model
        from ..missions import compile_mission
        from ..solvers import BoxFDDP

        self.spec = spec
        self.first = is_first_process()
        self.log = log if self.first else (lambda *a: None)  # process 0 speaks for the run
        desc = spec.missions[0].spec.robot.description
        self.model = build_model(desc)
        self.power = desc.power_model
        self.compiled = [compile_mission(m.spec, self.model) for m in spec.missions]
        # Crocoddyl's gain rule: the studies' gradient checks and docs/studies.md were measured
        # with it; with the default (drop) the tiny study's worst gradient error is 2.3e-5
        # against < 1e-5 (tests/test_studies.py), not yet understood
        self.solver = BoxFDDP(max_iter=spec.max_iter, th_stop=spec.th_stop, bound_feedback="keep")
        self.nominal = nominal_values(self.model, spec.parameters)
        self.names = spec.parameter_names
        self.grad_ok = np.array([p.kind in DIFFERENTIABLE for p in spec.parameters])
        self.metric_names = spec.metrics
        self._programs = [self._program(c) for c in self.compiled]
        self.cache: dict[str, Evaluation] = {}
        self.warm = [(c.xs_init, c.us_init) for c in self.compiled]
        self.fingerprint = study_fingerprint(spec)
        self.path = None if out_dir is None else Path(out_dir) / RESULTS_FILE
        self._shard = self._design_sharding()
        # process 0's file, on every process (the others' disks may not hold it)
        text = self.path.read_bytes() if self.first and self.path is not None and self.path.exists() else None
        if process_count() > 1:
            text = broadcast_bytes(text)
        if text:
            self._read_back(text.decode(errors="replace"))

    def _design_sharding(self):
        """Designs split over every visible device (one device: None, plain placement)."""
        import jax

        devices = jax.devices()
        if len(devices) == 1:
            return None
        mesh = jax.sharding.Mesh(np.array(devices), ("designs",))
        return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("designs"))

    def _batch_size(self, single: bool) -> int:
        """Designs per program call: 1 for an optimisation step, else ``spec.batch`` rounded up
        to a multiple of the device count (each device solves an equal share)."""
        import jax

        if single:
            return 1
        n = len(jax.devices()) if self._shard is not None else 1
        return -(-self.spec.batch // n) * n

    # -- programs ----------------------------------------------------------------------
    def _program(self, mission):
        import jax
        import jax.numpy as jnp

        from ..solvers import solve

        problem, params, solver, power = mission.problem, self.spec.parameters, self.solver, self.power
        names = [m for m in self.metric_names if m != "converged"]

        def values(theta, xs0, us0):
            pb = apply_design(problem, params, theta)
            sol = solve(pb, solver, xs0, us0)
            m = mission_metrics(pb, sol, power)
            vec = jnp.stack([m[k] for k in names])
            return vec, (vec, sol.status, sol.iterations, sol.xs, sol.us, exact_peaks(pb, sol))

        def one(theta, xs0, us0):
            jac, aux = jax.jacrev(values, has_aux=True)(theta, xs0, us0)
            return (jac, *aux)

        return names, jax.jit(jax.vmap(one, in_axes=(0, None, None))), jax.jit(jax.vmap(one, in_axes=(0, 0, 0)))

    # -- the results file --------------------------------------------------------------
    def _read_back(self, text: str) -> None:
        n = other = 0
        for line in text.splitlines():
            try:
                row = json.loads(line)
                theta = np.array([row["design"][k] for k in self.names])
            except (ValueError, KeyError, TypeError):
                continue  # a line cut by an interruption, or another study's
            if row.get("study") != self.fingerprint:
                other += 1  # computed by another study, or with other missions or settings
                continue
            self.cache[_key(theta)] = Evaluation(theta, _none_to_nan(row["metrics"]), _none_to_nan(row["gradients"]),
                                                 row["status"], row["iterations"], row.get("phase", "?"))
            n += 1
        if n:
            self.log(f"resuming: {n} designs read back from {self.path}")
        if other:
            self.log(f"ignored {other} designs of {self.path} computed by another study or with other missions, "
                     f"parameters, metrics or solver settings (they are kept in the file)")

    def _append(self, evals: list[Evaluation]) -> None:
        if self.path is None or not self.first:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        lines = "".join(json.dumps(e.to_json(self.names, self.fingerprint)) + "\n" for e in evals)
        with open(self.path, "a+b") as f:  # appends go to the end; reads see the last byte
            end = f.seek(0, os.SEEK_END)
            if end:
                f.seek(end - 1)
                if f.read(1) != b"\n":  # the last line was cut by an interruption: start a new one
                    lines = "\n" + lines
            f.write(lines.encode())
            f.flush()
            os.fsync(f.fileno())

    # -- evaluation ---------------------------------------------------------------------
    def evaluate(self, thetas, phase: str, warm: bool = False) -> list[Evaluation]:
        """Evaluations of the designs ``thetas`` (D, P), from the cache where present; the rest in
        batches of ``spec.batch`` (the last one padded by repetition: one program per batch size).
        ``warm``: one design at a time, every mission warm-started from the last
        evaluated design's optima (the optimisation's outer iterations)."""
        thetas = np.atleast_2d(np.asarray(thetas, float))
        todo = [t for t in dict.fromkeys(_key(t) for t in thetas) if t not in self.cache]
        todo_thetas = np.array([json.loads(k) for k in todo]).reshape(-1, thetas.shape[1])
        import jax.numpy as jnp

        # an optimisation asks for one design at a time: a one-design program (no padding work)
        B = self._batch_size(warm)
        t0 = time.perf_counter()
        for start in range(0, len(todo_thetas), B):
            chunk = todo_thetas[start:start + B]
            padded = np.concatenate([chunk, np.repeat(chunk[-1:], B - len(chunk), axis=0)]) if len(chunk) < B else chunk
            per_mission = []
            # a batch is split over every device (of every process); one design runs where it is
            th = put_global(padded, self._shard) if self._shard is not None and B > 1 else jnp.asarray(padded)
            for i, (names, cold, warm_program) in enumerate(self._programs):
                if warm:
                    xs0, us0 = self.warm[i]
                    out = warm_program(th, jnp.broadcast_to(xs0, (B,) + xs0.shape), jnp.broadcast_to(us0, (B,) + us0.shape))
                else:
                    xs0, us0 = self.compiled[i].xs_init, self.compiled[i].us_init
                    out = cold(th, xs0, us0)
                out = gather(out)  # whole, as numpy, on every process
                if process_count() > 1 and B == 1:  # solved on each process alone: process 0's result counts
                    out = broadcast_from_first(out)
                per_mission.append((names, list(out)))
                if warm or len(chunk) == 1:
                    self.warm[i] = (out[4][len(chunk) - 1], out[5][len(chunk) - 1])
            evals = []
            for j, theta in enumerate(chunk):
                metrics, grads, status, iters = {}, {}, {}, {}
                for (names, (jac, vec, st, it, _xs, _us, peaks)), entry in zip(per_mission, self.spec.missions, strict=True):
                    m = {k: float(vec[j, n]) for n, k in enumerate(names)}
                    m["converged"] = float(st[j] == 0)
                    m.update({k: float(v[j]) for k, v in peaks.items()})
                    metrics[entry.name] = m
                    grads[entry.name] = {k: {p: (float(jac[j, n, q]) if self.grad_ok[q] else math.nan)
                                             for q, p in enumerate(self.names)} for n, k in enumerate(names)}
                    status[entry.name], iters[entry.name] = int(st[j]), int(it[j])
                evals.append(Evaluation(theta, metrics, grads, status, iters, phase))
            for e in evals:
                self.cache[_key(e.theta)] = e
            self._append(evals)
            done = min(start + B, len(todo_thetas))
            self.log(f"  {phase}: {done}/{len(todo_thetas)} new designs ({time.perf_counter() - t0:.1f} s)")
        return [self.cache[_key(t)] for t in thetas]

    # -- objective ---------------------------------------------------------------------
    def objective(self, e: Evaluation) -> tuple[float, np.ndarray]:
        """(sum_m w_m sum_k c_k metric, its gradient (P,)) of the optimise block."""
        value, grad = 0.0, np.zeros(len(self.names))
        for entry in self.spec.missions:
            for k, c in self.spec.optimise.objective:
                value += entry.weight * c * e.metrics[entry.name][k]
                grad += entry.weight * c * np.array([e.gradients[entry.name][k][p] for p in self.names])
        return value, grad

    def constraint_values(self, e: Evaluation) -> tuple[np.ndarray, np.ndarray]:
        """(g (C,), dg/dtheta (C, P)) with g >= 0 feasible, per mission and bound."""
        g, J = [], []
        for entry in self.spec.missions:
            for k, lo, hi in self.spec.optimise.constraints:
                v = e.metrics[entry.name][k]
                d = np.array([e.gradients[entry.name][k][p] for p in self.names])
                if hi is not None:
                    g.append(hi - v)
                    J.append(-d)
                if lo is not None:
                    g.append(v - lo)
                    J.append(d)
        return np.array(g), np.array(J).reshape(len(g), len(self.names))

    def feasible(self, e: Evaluation) -> bool:
        ok = all(s == 0 for s in e.status.values())
        if self.spec.optimise is not None and self.spec.optimise.constraints:
            ok &= bool(np.all(self.constraint_values(e)[0] >= -1e-9))
        return ok


def design_of(runner: StudyRunner, value, best: Evaluation | None) -> np.ndarray:
    """A design named in the study file: ``nominal`` (clipped into the bounds), ``best`` (of the
    sweep; the nominal one when the sweep found no feasible design), or explicit values."""
    if isinstance(value, str):
        if value == "best" and best is not None:
            return best.theta
        if value == "best":
            runner.log("the sweep found no feasible design: starting from the nominal one instead of 'best'")
        return np.clip(runner.nominal, runner.spec.lower, runner.spec.upper)
    return np.asarray(value, float)


def optimise(runner: StudyRunner, start: np.ndarray) -> dict:
    """scipy L-BFGS-B (bounds) or SLSQP (bounds + constraints) on the scaled parameters."""
    from scipy.optimize import minimize

    spec = runner.spec
    lo, hi = spec.lower, spec.upper
    span = np.where(hi > lo, hi - lo, 1.0)
    path: list[Evaluation] = []

    def at(z):
        theta = lo + span * np.clip(z, 0.0, 1.0)
        e = runner.evaluate(theta[None], "optimise", warm=True)[0]
        if not path or _key(path[-1].theta) != _key(e.theta):
            path.append(e)
        return e

    def fun(z):
        v, g = runner.objective(at(z))
        return v, g * span

    z0 = (start - lo) / span
    cons = []
    if spec.optimise.constraints:
        cons = [{"type": "ineq", "fun": lambda z: runner.constraint_values(at(z))[0],
                 "jac": lambda z: runner.constraint_values(at(z))[1] * span}]
        method = "SLSQP"
    else:
        method = "L-BFGS-B"
    res = minimize(fun, z0, jac=True, method=method, bounds=[(0.0, 1.0)] * len(z0), constraints=cons,
                   options={"maxiter": spec.optimise.max_iter}, tol=spec.optimise.tolerance)
    final = at(res.x)
    return {"method": method, "success": bool(res.success), "message": str(res.message), "iterations": int(res.nit),
            "evaluations": len(path), "objective": runner.objective(final)[0], "design": final,
            "path": [e.theta.tolist() for e in path], "path_objective": [runner.objective(e)[0] for e in path]}


def gradient_check(runner: StudyRunner, theta: np.ndarray) -> list[dict]:
    """Central differences of every metric along each differentiable parameter at ``theta``,
    step ``check_step`` x the parameter's range (one-sided inside a bound), against the
    implicit-adjoint gradient."""
    spec = runner.spec
    span = np.where(spec.upper > spec.lower, spec.upper - spec.lower, np.maximum(np.abs(theta), 1.0))
    base = runner.evaluate(theta[None], "check")[0]
    rows = []
    for q, p in enumerate(spec.parameters):
        if p.kind not in DIFFERENTIABLE:
            continue
        h = spec.check_step * span[q]
        plus, minus = theta.copy(), theta.copy()
        plus[q] += h
        minus[q] -= h
        ep, em = runner.evaluate(np.stack([plus, minus]), "check")
        for entry in spec.missions:
            for k in base.gradients[entry.name]:
                fd = (ep.metrics[entry.name][k] - em.metrics[entry.name][k]) / (2 * h)
                g = base.gradients[entry.name][k][p.name]
                rows.append({"mission": entry.name, "metric": k, "parameter": p.name, "implicit": g, "central_difference": fd,
                             "relative_error": abs(g - fd) / max(abs(fd), abs(g), 1e-12)})
    return rows


def run_study(spec: StudySpec, out_dir: Path | None, log=print) -> dict:
    """Sweep, optimise and check as the study asks; returns the summary (see ``borinot study``)."""
    t0 = time.perf_counter()
    runner = StudyRunner(spec, out_dir, log)
    log = runner.log  # silent on every process but the first
    import jax

    n_dev, n_proc = len(jax.devices()), process_count()
    log(f"study {spec.name}: {len(spec.parameters)} parameters ({', '.join(runner.names)}), "
        f"{len(spec.missions)} mission(s), batch {runner._batch_size(False)}"
        + (f" over {n_dev} devices ({jax.devices()[0].platform})" if n_dev > 1 else "")
        + (f" of {n_proc} processes" if n_proc > 1 else ""))
    summary: dict = {"study": spec.name, "parameters": list(runner.names),
                     "nominal": dict(zip(runner.names, map(float, runner.nominal), strict=True))}
    evaluated: list[Evaluation] = []
    best = None
    if spec.sweep is not None:
        designs = spec.sweep_designs()
        log(f"sweep ({spec.sweep.kind}): {len(designs)} designs")
        evaluated = runner.evaluate(designs, "sweep")
        scored = [e for e in evaluated if runner.feasible(e)]
        if scored:
            key = (lambda e: runner.objective(e)[0]) if spec.optimise else (lambda e: sum(
                m["cost"] * w.weight for m, w in zip(e.metrics.values(), spec.missions, strict=True)))
            best = min(scored, key=key)
    if spec.optimise is not None:
        start = design_of(runner, spec.optimise.start, best)
        log(f"optimise from {dict(zip(runner.names, np.round(start, 6).tolist(), strict=True))}")
        result = optimise(runner, start)
        summary["optimise"] = {k: v for k, v in result.items() if k != "design"}
        summary["optimise"]["design"] = dict(zip(runner.names, map(float, result["design"].theta), strict=True))
        evaluated += [runner.cache[_key(t)] for t in result["path"]]
        if runner.feasible(result["design"]):
            best = result["design"]
    checks = []
    for at in spec.check_at:
        checks += gradient_check(runner, design_of(runner, at, best))
    if checks:
        summary["gradient_check"] = {"rows": checks, "worst_relative_error": max(r["relative_error"] for r in checks)}
    designs = list({_key(e.theta): e for e in evaluated}.values())
    summary["designs"] = [e.to_json(runner.names) for e in designs]
    summary["best"] = None if best is None else best.to_json(runner.names)
    failed = sum(1 for e in designs if any(s != 0 for s in e.status.values()))
    summary["status"] = "ok" if best is not None and failed == 0 else ("some designs did not converge" if best else "no feasible design")
    summary["wall_s"] = time.perf_counter() - t0
    summary["_runner"] = runner
    return summary
