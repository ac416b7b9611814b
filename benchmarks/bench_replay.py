"""Benchmark: what a 3D replay page and a video cost (issue 20; README "3D replays", "Videos").

    python benchmarks/bench_replay.py                         # solves sagittal_2.0 first (cached)
    python benchmarks/bench_replay.py --trajectory out/sagittal_2.0.npz --closed-loop out/sagittal_2.0_closed_loop.npz

Rows: the replay page's export (``replay.write_replay``: Pinocchio kinematics, meshcat's
scene server, the page; median of ``--repeats``) and its size; the headless-Chromium load
and screenshot of the page (when ``chromium`` is installed); MuJoCo's offscreen rendering
(``sim.video.render_runs``, ``MUJOCO_GL`` default ``osmesa`` here) per panel frame at
640 x 480, and the GIF encoding. One core (the process is pinned). Prints a table, writes
``results/bench_replay.json``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "osmesa")  # before MuJoCo's first import

import _common  # noqa: E402
import numpy as np  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trajectory", default=None, help="a solved trajectory .npz (default: solve sagittal_2.0)")
    ap.add_argument("--closed-loop", default=None, help="a closed-loop .npz to render next to the plan (optional)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--video-seconds", type=float, default=2.0, help="seconds of trajectory to render")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    from borinot_jax._cpu import configure_cpu_process

    configure_cpu_process()
    from borinot_jax import replay
    from borinot_jax.sim import video

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        traj = Path(args.trajectory) if args.trajectory else tmp / "sagittal_2.0.npz"
        if not traj.is_file():
            subprocess.run([sys.executable, "-m", "borinot_jax.cli", "solve", "sagittal_2.0", "--out", str(traj),
                            "--quiet"], check=True)
        r = replay.replay_input(traj)
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            page = replay.write_replay(tmp / "page.html", r.robot, r.t, r.xs, thrusts=r.thrusts, contacts=r.contacts,
                                       title=r.title)
            times.append(time.perf_counter() - start)
        frames = len(replay.frame_times(r.t)[0])
        rows.append({"what": "replay page export", "n": len(r.t), "frames": frames, "seconds": float(np.median(times)),
                     "size_mb": page.stat().st_size / 1e6})
        chromium = shutil.which("chromium")
        if chromium:
            times = []
            for k in range(args.repeats):
                start = time.perf_counter()
                subprocess.run([chromium, "--headless", "--no-sandbox", "--enable-unsafe-swiftshader",
                                "--use-angle=swiftshader", "--window-size=900,600", "--virtual-time-budget=8000",
                                f"--screenshot={tmp / f's{k}.png'}", f"{page.resolve().as_uri()}#t=1.0"],
                               capture_output=True, timeout=180, check=True)
                times.append(time.perf_counter() - start)
            rows.append({"what": "chromium: load + screenshot (SwiftShader)", "seconds": float(np.median(times))})
        runs = [(r.t, r.xs)]
        if args.closed_loop:
            from borinot_jax.trajectory import load_closed_loop

            cl = load_closed_loop(args.closed_loop)
            runs.append((cl.t, cl.xs))
        keep = [(t[t <= t[0] + args.video_seconds], xs[t <= t[0] + args.video_seconds]) for t, xs in runs]
        try:
            video.check_gl()
            start = time.perf_counter()
            images = video.render_runs(r.robot, keep, fps=30.0)
            render_s = time.perf_counter() - start
            start = time.perf_counter()
            gif = video.write_video(tmp / "run.gif", images, 30.0)
            gif_s = time.perf_counter() - start
            n = images.shape[0] * len(keep)
            rows.append({"what": f"MuJoCo render ({os.environ['MUJOCO_GL']}), 640x480 panel", "frames": n,
                         "seconds": render_s, "ms_per_frame": 1e3 * render_s / n})
            rows.append({"what": "GIF encoding (Pillow)", "frames": images.shape[0], "seconds": gif_s,
                         "size_mb": gif.stat().st_size / 1e6})
        except video.VideoUnavailable as err:
            rows.append({"what": "MuJoCo render", "skipped": str(err)})
    results = {"machine": _common.machine_info(), "rows": rows, "trajectory": str(args.trajectory or "sagittal_2.0")}
    _common.print_table(rows, [("what", "what", "s"), ("frames", "frames", "d"), ("seconds", "seconds", ".3f"),
                               ("ms_per_frame", "ms / frame", ".1f"), ("size_mb", "size [MB]", ".2f")])
    _common.write_json("bench_replay", results, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
