"""The README's gallery: animated GIFs and stills of bundled missions, from their 3D replays.

    python docs/make_gallery.py                      # solve, replay, capture -> docs/figures/gallery/
    python docs/make_gallery.py --trajectories out/  # reuse out/<mission>.npz where it exists
    MUJOCO_GL=osmesa python docs/make_gallery.py --missions   # only the MuJoCo closed-loop showcase

Each mission is solved with ``borinot solve`` (or its saved trajectory reused), turned into a
replay page (borinot_jax/replay.py, as ``borinot view`` makes it), and the page is captured in
headless Chromium (Debian's ``chromium`` package) at evenly spaced times through its
``#t=SECONDS&clean`` address (no title, no controls): one PNG per frame, assembled into a GIF with Pillow that plays in
real time, plus a still at a chosen time. Nothing is drawn here: every image is the replay
page a user opens.

The showcase run (``SHOWCASE``) is a closed loop: ``borinot simulate`` tracks the plan with the
Rail-MPC in MuJoCo on a mismatched plant, and MuJoCo's offscreen renderer
(``borinot_jax.sim.video.render_runs``, as ``borinot simulate --video`` uses it; EGL on a GPU
machine, OSMesa elsewhere) draws the plan and the closed loop side by side, labelled here.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

GALLERY = [  # mission, caption, still at [s]
    ("sagittal_2.0", "E1: the sagittal manoeuvre of the paper (2.0 s), planned with box-FDDP", 2.6),
    ("ee_hold", "E3: the end effector held still for 0.5 s while the platform pitches through 45 deg", 1.6),
    ("jump_70", "E4: jump-and-fly on the vertical rail, thrust held at 70 % of the weight (a contact plan)", 0.5),
]
# the closed-loop showcase: mission, `borinot simulate` options, label of the right-hand panel
SHOWCASE = ("sagittal_2.0", ["--mass-scale", "1.05", "--rotor-lag", "0.005"], "closed loop: +5 % mass, 5 ms rotor lag")
SHOWCASE_FPS, SHOWCASE_SIZE = 12.0, (320, 240)


def closed_loop_gif(out: Path, tmp: Path, borinot: list[str]) -> Path:
    """Simulate ``SHOWCASE``, render plan | closed loop with MuJoCo, label the panels, write a GIF."""
    from PIL import Image, ImageDraw

    from borinot_jax.missions import load_mission
    from borinot_jax.sim import video
    from borinot_jax.trajectory import load_closed_loop

    mission, options, label = SHOWCASE
    video.check_gl()  # before the closed loop's minute of work
    run = tmp / f"{mission}_closed_loop.npz"
    print(f"{mission}: closed loop in MuJoCo ({' '.join(options)}) ...", flush=True)
    subprocess.run([*borinot, "simulate", mission, *options, "--out", str(run)], check=True)
    log = load_closed_loop(run)
    frames = video.render_runs(load_mission(mission).robot.description, [(log.t, log.x_ref), (log.t, log.xs)],
                               fps=SHOWCASE_FPS, size=SHOWCASE_SIZE)
    for f in range(len(frames)):  # the panels' names, drawn onto the frames
        image = Image.fromarray(frames[f])
        draw = ImageDraw.Draw(image)
        for panel, text in enumerate(["plan (box-FDDP, offline)", label]):
            draw.text((panel * SHOWCASE_SIZE[0] + 6, 4), text, fill=(255, 255, 255))
        frames[f] = np.asarray(image)
    return video.write_video(out / f"{mission}_closed_loop.gif", frames, SHOWCASE_FPS)



def capture(chromium: str, page: Path, when: float, png: Path, size: tuple[int, int]) -> None:
    cmd = [chromium, "--headless", "--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
           f"--window-size={size[0]},{size[1]}", "--virtual-time-budget=8000", f"--screenshot={png}",
           f"{page.resolve().as_uri()}#t={when:.3f}&clean"]
    subprocess.run(cmd, capture_output=True, timeout=180, check=True)
    if not png.is_file():
        raise RuntimeError(f"chromium wrote no screenshot of {page} at t = {when}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(Path(__file__).parent / "figures" / "gallery"), help="output folder")
    ap.add_argument("--trajectories", default=None, help="a folder of saved <mission>.npz to reuse")
    ap.add_argument("--missions", nargs="*", default=[m for m, _, _ in GALLERY],
                    help="the replays to capture (none: only the closed-loop showcase)")
    ap.add_argument("--no-closed-loop", action="store_true", help="skip the MuJoCo closed-loop showcase")
    ap.add_argument("--frames", type=int, default=20, help="frames per GIF")
    ap.add_argument("--size", default="640x400", help="WIDTHxHEIGHT of the captures")
    ap.add_argument("--camera-distance", type=float, default=0.75,
                    help="the replay's camera distance, in units of the motion's extent (the page's default)")
    args = ap.parse_args(argv)
    from PIL import Image

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None and args.missions:
        print("error: no chromium found (apt-get install chromium)", file=sys.stderr)
        return 2
    size = tuple(int(v) for v in args.size.split("x"))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    borinot = [sys.executable, "-m", "borinot_jax.cli"]
    captions = {m: (c, s) for m, c, s in GALLERY}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for mission in args.missions:
            start = time.perf_counter()
            npz = Path(args.trajectories) / f"{mission}.npz" if args.trajectories else None
            if npz is None or not npz.is_file():
                npz = tmp / f"{mission}.npz"
                print(f"{mission}: solving ...", flush=True)
                subprocess.run([*borinot, "solve", mission, "--out", str(npz), "--quiet"], check=False)
                if not npz.is_file():
                    print(f"error: {mission}: no trajectory written", file=sys.stderr)
                    return 1
            page = tmp / f"{mission}.html"
            from borinot_jax.missions import load_mission
            from borinot_jax.replay import mission_markers, replay_input, write_replay

            r = replay_input(npz)
            write_replay(page, r.robot, r.t, r.xs, thrusts=r.thrusts, markers=mission_markers(load_mission(mission)),
                         contacts=r.contacts, camera_distance=args.camera_distance)
            with np.load(npz, allow_pickle=False) as f:
                duration = float(f["t"][-1] - f["t"][0])
            times = np.linspace(0.0, duration, args.frames)
            frames = []
            for i, when in enumerate(times):
                png = tmp / f"{mission}_{i:03d}.png"
                capture(chromium, page, float(when), png, size)
                frames.append(Image.open(png).convert("RGB"))
            palette = frames[len(frames) // 2].quantize(colors=128)  # one palette: no flicker between frames
            gif = out / f"{mission}.gif"
            frames_p = [f.quantize(palette=palette) for f in frames]
            frames_p[0].save(gif, save_all=True, append_images=frames_p[1:], loop=0,
                             duration=int(round(1000 * duration / max(len(frames) - 1, 1))), optimize=True)
            still = out / f"{mission}.png"
            capture(chromium, page, captions.get(mission, ("", duration / 2))[1], still, size)
            print(f"{mission}: {gif} ({gif.stat().st_size / 1e3:.0f} kB, {len(frames)} frames over {duration:.2f} s), "
                  f"{still} in {time.perf_counter() - start:.0f} s", flush=True)
        if not args.no_closed_loop:
            from borinot_jax.sim.video import VideoUnavailable

            start = time.perf_counter()
            try:
                gif = closed_loop_gif(out, tmp, borinot)
            except VideoUnavailable as err:
                print(f"error: the closed-loop showcase: {err}", file=sys.stderr)
                return 2
            print(f"{SHOWCASE[0]}: {gif} ({gif.stat().st_size / 1e3:.0f} kB) in {time.perf_counter() - start:.0f} s",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
