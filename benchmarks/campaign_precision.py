"""float32 against float64 on the random-problem campaign, batched (issue 19, item 3).

The campaign's missions (``campaign.py``: the same seeded generator, the same draws) are
compiled once on a CPU host (``bundle``: the GPU host has no Pinocchio, no example-robot-data
and no mission validator's robot files), saved as stacked float64 problems, one file per
structure; then every structure is solved as one batch (``solve_batch``, the pool schedule)
in float64 and in float32 on whatever device runs ``run``, and ``compare`` joins the two by
mission name: how often float32 converges where float64 does, and the cost gap where both
do. The missions the validator refuses are left out at ``bundle`` time (listed in its
index).

Both precisions use the same solver settings (``th_stop`` 5e-5: float32's looser 5e-4 lets
problems stop early, RESULTS.md "float32"; ``max_iter`` 200 as in the campaign) and, on a
GPU, a GPU loop form (``--variant parallel_ls_fused`` = ``solvers.GPU_LOOP_FORM``, the fastest
measured; the 2026-12-22 campaign in RESULTS.md ran ``sync_free``); float32 runs
with full-precision matrix products (``borinot_jax._precision``). ``compare`` also sets the
device's float64 against the CPU campaign's float64 rows (``--cpu``: status and cost of
the same missions solved one at a time with the CPU's default loop form), which tells
float32's effect apart from the loop form's and the device's.

    python benchmarks/campaign_precision.py bundle --set 100:600:euler --set 102:260:euler \\
        --set 101:150:rk4 --out-dir benchmarks/results/campaign_bundle            # CPU, once
    python benchmarks/campaign_precision.py run --bundle-dir benchmarks/results/campaign_bundle \\
        --structure euler:100 --dtype float32 --variant parallel_ls_fused --out f32_euler100.json
    python benchmarks/campaign_precision.py compare runs/*.json --cpu benchmarks/results/campaign_*.json

Timing (``run``): the first call (compile and solve) and, with ``--repeats 2``, the second
call alone. Several ``run`` processes sharing one GPU (to compile in parallel) time-slice it:
their solve times are then not throughput numbers (the JSON records ``concurrent``).
"""

from __future__ import annotations

import argparse
import json
import lzma
import math
import pickle
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import campaign  # noqa: E402  (the generator; numpy only at import)

MAX_ITER = 200
TH_STOP = campaign.TH_STOP


# ---------------------------------------------------------------------------------------
# bundle (CPU host): draw, validate, compile; stacked float64 problems per structure
# ---------------------------------------------------------------------------------------


def parse_set(text: str) -> tuple[int, int, tuple[tuple[str, int], ...]]:
    """``SEED:PROBLEMS:INTEGRATOR`` (the campaign's draw restricted to that integrator's structures)."""
    try:
        seed, problems, integ = text.split(":")
        structures = tuple(s for s in campaign.STRUCTURES if s[0] == integ)
        if not structures:
            raise ValueError
        return int(seed), int(problems), structures
    except ValueError:
        raise SystemExit(f"--set {text!r}: expected SEED:PROBLEMS:INTEGRATOR, e.g. 100:600:euler") from None


def structure_file(folder: Path, structure: str) -> Path:
    return folder / f"{structure.replace(':', '_')}.pkl.xz"


def bundle(args) -> None:
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from borinot_jax._validate import ConfigError
    from borinot_jax.missions import compile_mission, load_mission

    out = Path(args.out_dir)
    missions_dir = out / "missions"
    groups: dict[str, dict] = {}
    refused = []
    t0 = time.perf_counter()
    drawn = [(seed, i, structures) for seed, n, structures in map(parse_set, args.set) for i in range(n)]
    for done, (seed, i, structures) in enumerate(drawn, 1):
        p = campaign.generate(seed, i, structures, MAX_ITER)
        meta = p["meta"]
        path = campaign.write_mission(p, missions_dir)
        try:
            compiled = compile_mission(load_mission(path), bucket=campaign.BUCKET)
        except ConfigError as err:
            refused.append({**meta, "error": str(err)[:400]})
            continue
        g = groups.setdefault(meta["structure"], {"metas": [], "problems": [], "xs": [], "us": []})
        g["metas"].append(meta)
        g["problems"].append(jax.tree_util.tree_map(np.asarray, compiled.problem))
        g["xs"].append(np.asarray(compiled.xs_init))
        g["us"].append(np.asarray(compiled.us_init))
        if done % 50 == 0 or done == len(drawn):
            print(f"  {done}/{len(drawn)} missions compiled ({len(refused)} refused) "
                  f"[{time.perf_counter() - t0:.0f} s]", flush=True)
    out.mkdir(parents=True, exist_ok=True)
    index = {"sets": args.set, "bucket": campaign.BUCKET, "max_iter": MAX_ITER, "refused": refused, "structures": {}}
    for structure, g in sorted(groups.items()):
        stacked = jax.tree_util.tree_map(lambda *a: np.stack(a), *g["problems"])
        payload = {"metas": g["metas"], "problems": stacked, "xs": np.stack(g["xs"]), "us": np.stack(g["us"])}
        path = structure_file(out, structure)
        tmp = path.with_suffix(".tmp")
        tmp.write_bytes(lzma.compress(pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL), preset=6))
        tmp.replace(path)
        index["structures"][structure] = {"file": path.name, "problems": len(g["metas"]),
                                          "bytes": path.stat().st_size}
        print(f"{structure}: {len(g['metas'])} problems -> {path} ({path.stat().st_size / 1e6:.1f} MB)", flush=True)
    (out / "index.json").write_text(json.dumps(index, indent=1))
    print(f"{sum(len(g['metas']) for g in groups.values())} problems in {len(groups)} structures, "
          f"{len(refused)} refused by the validator; {time.perf_counter() - t0:.0f} s")


# ---------------------------------------------------------------------------------------
# run (any device): one structure, one precision, one batch
# ---------------------------------------------------------------------------------------


def load_structure(folder: Path, structure: str, dtype, limit: int | None = None, names=None):
    """(metas, problems, xs, us) of one structure, floating leaves cast to ``dtype``: its first
    ``limit`` problems, or those named in ``names``."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    payload = pickle.loads(lzma.decompress(structure_file(folder, structure).read_bytes()))
    keep = np.arange(len(payload["metas"]))
    if names is not None:
        keep = np.array([k for k, m in enumerate(payload["metas"]) if m["name"] in names], int)
    if limit is not None:
        keep = keep[:limit]

    def cast(a):
        a = np.asarray(a)[keep]
        return jnp.asarray(a, dtype) if np.issubdtype(a.dtype, np.floating) else jnp.asarray(a)

    problems = jax.tree_util.tree_map(cast, payload["problems"])
    return [payload["metas"][k] for k in keep], problems, cast(payload["xs"]), cast(payload["us"])


def run(args) -> None:
    import _common

    _common.setup(gpu=args.gpu)
    import jax
    import jax.numpy as jnp
    import numpy as np
    from bench_batch import variant_options

    from borinot_jax import solvers

    dtype = jnp.dtype(args.dtype)
    names = None if args.names is None else set(Path(args.names).read_text().split())
    metas, problems, xs, us = load_structure(Path(args.bundle_dir), args.structure, dtype, args.limit, names)
    if not metas:
        print(f"{args.structure}: no problem selected", flush=True)
        return
    solver = solvers.BoxFDDP(max_iter=MAX_ITER, th_stop=args.th_stop, **variant_options(args.variant))
    print(f"{args.structure} {args.dtype}: {len(metas)} problems, variant {args.variant}, th_stop {args.th_stop:g}, "
          f"device {jax.devices()[0]}", flush=True)
    def batch():
        if args.schedule == "pool":
            return solvers.solve_batch(problems, solver, xs, us)
        # one solve() at a time (the CPU's way: a pool of one slot costs a longer compile)
        singles = [solvers.solve(jax.tree_util.tree_map(lambda a, k=k: a[k], problems), solver, xs[k], us[k])
                   for k in range(len(metas))]
        return jax.tree_util.tree_map(lambda *a: np.stack([np.asarray(v) for v in a]), *singles)

    times = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        sol = jax.block_until_ready(batch())
        times.append(time.perf_counter() - t)
    sol = jax.tree_util.tree_map(np.asarray, sol)
    rows = []
    for k, meta in enumerate(metas):
        rows.append({"name": meta["name"], "structure": meta["structure"],
                     "status": solvers.Status(int(sol.status[k])).name,
                     "cost": float(sol.cost[k]), "iterations": int(sol.iterations[k]), "stop": float(sol.stop[k]),
                     "gap": float(sol.gap[k]), "bound_violation": float(sol.bound_violation[k]),
                     "reg": float(sol.reg[k])})
    result = {"benchmark": "campaign_precision", "args": vars(args), "machine": _common.machine_info(),
              "structure": args.structure, "dtype": args.dtype, "th_stop": args.th_stop, "variant": args.variant,
              "schedule": args.schedule,
              "problems": len(metas), "first_call_s": times[0], "solve_s": times[-1] if len(times) > 1 else None,
              "concurrent": args.concurrent, "rows": rows}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=1))
    tmp.replace(out)
    conv = sum(r["status"] == "CONVERGED" for r in rows)
    print(f"{args.structure} {args.dtype}: converged {conv}/{len(rows)}, first call {times[0]:.1f} s"
          + (f", solve {times[-1]:.2f} s" if len(times) > 1 else "")
          + f", iterations median {statistics.median(r['iterations'] for r in rows):.0f} -> {out}", flush=True)


# ---------------------------------------------------------------------------------------
# compare: float32 against float64 (and the device's float64 against the CPU campaign)
# ---------------------------------------------------------------------------------------


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


def pair_summary(name: str, lo: dict, hi: dict, lo_conv, hi_conv) -> dict:
    """Outcomes of ``lo`` (float32, or the device's float64) against ``hi`` (the reference),
    joined by mission name. ``*_conv(row)`` says whether a row converged."""
    import numpy as np

    names = sorted(set(lo) & set(hi))
    both = [n for n in names if lo_conv(lo[n]) and hi_conv(hi[n])]
    rel = np.array([_rel(lo[n]["cost"], hi[n]["cost"]) for n in both])
    s = {"set": name, "problems": len(names), "conv_ref": sum(hi_conv(hi[n]) for n in names),
         "conv_test": sum(lo_conv(lo[n]) for n in names), "both": len(both),
         "only_ref": sum(hi_conv(hi[n]) and not lo_conv(lo[n]) for n in names),
         "only_test": sum(lo_conv(lo[n]) and not hi_conv(hi[n]) for n in names)}
    if both:
        s.update(rel_med=float(np.median(rel)), rel_p99=float(np.quantile(rel, 0.99)), rel_max=float(rel.max()),
                 within_1e3=int(np.sum(rel <= 1e-3)), within_1e6=int(np.sum(rel <= 1e-6)),
                 test_lower=int(sum(r > 1e-3 and lo[n]["cost"] < hi[n]["cost"]
                                    for r, n in zip(rel, both, strict=True))),
                 worst=both[int(np.argmax(rel))])
        its = [lo[n]["iterations"] / max(1, hi[n]["iterations"]) for n in both]
        s["iter_ratio_med"] = statistics.median(its)
    return s


COLUMNS = [("set", "set", "s"), ("problems", "n", "d"), ("conv_ref", "ref conv", "d"), ("conv_test", "test conv", "d"),
           ("both", "both", "d"), ("only_ref", "only ref", "d"), ("only_test", "only test", "d"),
           ("within_1e3", "|dJ|/J<=1e-3", "d"), ("within_1e6", "<=1e-6", "d"), ("rel_med", "|dJ|/J med", ".2e"),
           ("rel_p99", "p99", ".2e"), ("rel_max", "max", ".3g"), ("test_lower", "test lower", "d"),
           ("iter_ratio_med", "it ratio med", ".2f"), ("worst", "worst", "s")]


def compare(args) -> None:
    import _common

    runs: dict[str, dict[str, dict]] = {}  # dtype -> name -> row
    meta = {}
    for f in args.runs:
        d = json.loads(Path(f).read_text())
        runs.setdefault(d["dtype"], {}).update({r["name"]: r for r in d["rows"]})
        meta[f"{d['structure']} {d['dtype']}"] = {k: d[k] for k in ("first_call_s", "solve_s", "variant", "th_stop",
                                                                   "problems")} | {
            "concurrent": "yes" if d["concurrent"] else "no", "device": d["machine"]["devices"][0]}
    conv = lambda r: r["status"] == "CONVERGED"  # noqa: E731
    tables = {}
    if {"float32", "float64"} <= set(runs):
        f32, f64 = runs["float32"], runs["float64"]
        structures = sorted({r["structure"] for r in f64.values()})
        table = [pair_summary("all", f32, f64, conv, conv)]
        for s in structures:
            table.append(pair_summary(s, {k: v for k, v in f32.items() if v["structure"] == s}, f64, conv, conv))
        print("float32 (test) against float64 (ref), same device and settings, joined by mission:")
        _common.print_table(table, COLUMNS)
        tables["float32_vs_float64"] = table
        bad = [r for r in f32.values() if conv(r) and not math.isfinite(r["cost"])]
        if bad:
            print(f"!! {len(bad)} float32 rows converged with a non-finite cost")
    if args.cpu and "float64" in runs:
        cpu = {}
        for f in args.cpu:
            for r in json.loads(Path(f).read_text())["rows"]:
                cpu[r["name"]] = {"cost": r["cost_ours"], "iterations": r["iterations_ours"],
                                  "status": r["status_ours"], "structure": r["structure"]}
        cpu_conv = lambda r: r["status"] == "converged"  # noqa: E731
        table = [pair_summary("all", runs["float64"], cpu, conv, cpu_conv)]
        for s in sorted({r["structure"] for r in runs["float64"].values()}):
            table.append(pair_summary(s, {k: v for k, v in runs["float64"].items() if v["structure"] == s}, cpu,
                                      conv, cpu_conv))
        print("\nthe device's float64 (test) against the CPU campaign's float64 (ref: solve() one at a time, "
              "CPU loop form):")
        _common.print_table(table, COLUMNS)
        tables["device_float64_vs_cpu"] = table
    print("\nruns:")
    _common.print_table([{"run": k, **v} for k, v in sorted(meta.items())],
                        [("run", "run", "s"), ("problems", "n", "d"), ("variant", "variant", "s"),
                         ("th_stop", "th_stop", ".0e"), ("first_call_s", "first call [s]", ".1f"),
                         ("solve_s", "solve [s]", ".2f"), ("concurrent", "concurrent", "s"), ("device", "device", "s")])
    if args.out:
        Path(args.out).write_text(json.dumps({"benchmark": "campaign_precision_compare", "runs": meta,
                                              "tables": tables}, indent=1))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("bundle", help="draw and compile the campaign's missions (CPU host with the robot files)")
    b.add_argument("--set", action="append", required=True, help="SEED:PROBLEMS:INTEGRATOR (repeatable)")
    b.add_argument("--out-dir", required=True)
    r = sub.add_parser("run", help="solve one structure's batch in one precision")
    r.add_argument("--bundle-dir", required=True)
    r.add_argument("--structure", required=True, help="e.g. euler:100")
    r.add_argument("--dtype", default="float64", choices=["float64", "float32"])
    r.add_argument("--th-stop", type=float, default=TH_STOP)
    r.add_argument("--variant", default="base", help="solver loop form (bench_batch.py's variants; GPU: parallel_ls_fused)")
    r.add_argument("--repeats", type=int, default=1, help="2: also time the second (compiled) call")
    r.add_argument("--limit", type=int, default=None, help="the first N problems of the structure only")
    r.add_argument("--names", default=None, help="a file of mission names (whitespace-separated): only those")
    r.add_argument("--schedule", default="pool", choices=["pool", "serial"],
                   help="pool: solve_batch (one batch); serial: solve() one problem at a time (CPU)")
    r.add_argument("--gpu", action="store_true", help="do not pin the process to one CPU core")
    r.add_argument("--concurrent", action="store_true", help="recorded: other runs shared the device")
    r.add_argument("--out", required=True)
    c = sub.add_parser("compare", help="float32 against float64 (and the device against the CPU campaign)")
    c.add_argument("runs", nargs="+")
    c.add_argument("--cpu", nargs="*", default=None, help="the CPU campaign's JSON files (campaign.py)")
    c.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    {"bundle": bundle, "run": run, "compare": compare}[args.cmd](args)


if __name__ == "__main__":
    main()
