"""Videos through MuJoCo's offscreen renderer (borinot_jax/sim/video.py, issue 20 item 2).

Rendering runs in a child process: MuJoCo picks its OpenGL backend (MUJOCO_GL=osmesa here:
Debian's libosmesa6, which CI installs) when first imported, and this process may have
imported it already for another backend.
"""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from borinot_jax.dynamics.description import load_description
from borinot_jax.sim import video
from borinot_jax.sim.mujoco_model import build_mujoco

pytestmark = pytest.mark.timeout(300)

HAVE_OSMESA = ctypes.util.find_library("OSMesa") is not None


def test_the_visual_meshes_leave_the_dynamics_unchanged():
    import mujoco

    desc = load_description("borinot")
    plain, drawn = build_mujoco(desc), build_mujoco(desc, visual=True)
    assert drawn.nmesh == 3 and plain.nmesh == 0  # the URDF's base and two link meshes
    np.testing.assert_array_equal(plain.body_mass, drawn.body_mass)
    np.testing.assert_array_equal(plain.body_inertia, drawn.body_inertia)
    assert plain.nq == drawn.nq and plain.nu == drawn.nu
    rng = np.random.default_rng(0)
    states = []
    for model in (plain, drawn):
        data = mujoco.MjData(model)
        data.qpos[:] = np.concatenate([[0.1, -0.2, 1.0], [0.96, 0.1, -0.2, 0.15], [0.4, -0.7]])
        mujoco.mj_normalizeQuat(model, data.qpos)
        data.qvel[:] = np.random.default_rng(1).normal(size=model.nv)
        data.ctrl[:] = rng.uniform(2.0, 10.0, model.nu) if not states else states[0][2]
        for _ in range(20):
            mujoco.mj_step(model, data)
        states.append((data.qpos.copy(), data.qvel.copy(), data.ctrl.copy()))
    np.testing.assert_array_equal(states[0][0], states[1][0])
    np.testing.assert_array_equal(states[0][1], states[1][1])


def test_output_formats_are_checked_before_any_work(monkeypatch):
    assert video.check_output_format("a/b.gif") == "gif"
    with pytest.raises(ValueError, match=r"\.mp4 or \.gif"):
        video.check_output_format("run.avi")
    monkeypatch.setattr(video, "ffmpeg_executable", lambda: None)
    with pytest.raises(video.VideoUnavailable, match="imageio-ffmpeg"):
        video.check_output_format("run.mp4")


@pytest.mark.skipif(not HAVE_OSMESA and not os.environ.get("BORINOT_REQUIRE_GL"),
                    reason="no libOSMesa here (apt-get install libosmesa6); CI installs it and sets BORINOT_REQUIRE_GL")
def test_a_video_shows_the_plan_and_a_second_run_side_by_side(tmp_path):
    """Two runs of 1 s rendered at 5 fps: the GIF has 6 frames of two panels; the robot moves
    in each panel (frames differ) and the panels differ where the runs do."""
    from PIL import Image

    script = textwrap.dedent(f"""
        import numpy as np
        from borinot_jax.dynamics.description import load_description
        from borinot_jax.sim import video
        t = np.linspace(0.0, 1.0, 21)
        xs = np.zeros((21, 17)); xs[:, 6] = 1.0; xs[:, 2] = 1.0
        pitch = np.deg2rad(50.0) * t
        xs[:, 4], xs[:, 6] = np.sin(pitch / 2), np.cos(pitch / 2)
        other = xs.copy(); other[:, 7] = 1.5 * t  # the tail swings in the second run only
        frames = video.render_runs(load_description("borinot"), [(t, xs), (t, other)], fps=5, size=(160, 120))
        video.write_video({str(tmp_path / "run.gif")!r}, frames, 5)
        video.write_video({str(tmp_path / "run.mp4")!r}, frames, 5)
        np.save({str(tmp_path / "frames.npy")!r}, frames)
        print(frames.shape)
    """)
    env = dict(os.environ, MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="osmesa")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().splitlines()[-1] == "(6, 120, 320, 3)"
    gif = Image.open(tmp_path / "run.gif")
    frames = []
    for i in range(gif.n_frames):
        gif.seek(i)
        frames.append(np.asarray(gif.convert("RGB"), float))
    assert len(frames) == 6
    first, last = frames[0], frames[-1]
    assert np.abs(first - last).max(axis=2).__gt__(30).sum() > 100  # the robot pitched
    left, right = last[:, :160], last[:, 160:]
    assert np.abs(frames[0][:, :160] - frames[0][:, 160:]).max() < 30  # same pose at t = 0 in both panels
    assert (np.abs(left - right).max(axis=2) > 30).sum() > 20  # the second run's tail has swung
    # the MP4 (H.264 through imageio-ffmpeg's ffmpeg, the test extra): decoded by ffmpeg, the
    # same six frames to the codec's loss
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(tmp_path / "run.mp4"))
    meta = next(reader)
    assert tuple(meta["size"]) == (320, 120) and meta["fps"] == 5, meta
    decoded = np.stack([np.frombuffer(f, np.uint8).reshape(120, 320, 3) for f in reader]).astype(float)
    rendered = np.load(tmp_path / "frames.npy").astype(float)
    assert decoded.shape == rendered.shape == (6, 120, 320, 3)
    assert np.abs(decoded - rendered).mean() < 4.0, np.abs(decoded - rendered).mean()
