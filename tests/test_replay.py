"""The 3D replay page (borinot_jax/replay.py, `borinot view`, issue 20 item 1).

What the page carries is read back from the page itself (meshcat's msgpack commands), and a
real browser (Debian's headless Chromium, network namespace without any network) loads it
from a file:// URL at two times and shows the robot in two different poses.
"""

from __future__ import annotations

import base64
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from borinot_jax import replay

pytestmark = pytest.mark.timeout(300)

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def synthetic_run(n=61, dt=0.05):
    """A made-up flight of the Borinot: forward 2 m, pitching up to 40 deg and back, the tail
    swinging, thrusts varying per rotor (not a solution: only poses to draw)."""
    t = np.arange(n) * dt
    s = t / t[-1]
    pitch = np.deg2rad(40.0) * np.sin(np.pi * s)
    xs = np.zeros((n, 17))
    xs[:, 0], xs[:, 2] = 2.0 * s, 1.0 + 0.3 * np.sin(np.pi * s)
    xs[:, 4], xs[:, 6] = np.sin(pitch / 2), np.cos(pitch / 2)  # quaternion xyzw about y
    xs[:, 7], xs[:, 8] = 1.2 * np.sin(2 * np.pi * s), -0.8 * s
    thrusts = 6.0 + 4.0 * np.sin(2 * np.pi * s[:, None] + np.arange(6)[None, :])
    return t, xs, thrusts


def commands(html: str) -> list[dict]:
    """The meshcat commands a static page replays on load (msgpack in data: URLs)."""
    import umsgpack

    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)', html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    t, xs, thrusts = synthetic_run()
    markers = [replay.Marker("gate", (1.0, 0.0, 1.5))]
    contacts = [replay.ContactTrack("foot", "flying_arm_2__ee", t > t[-1] / 2)]
    path = tmp_path_factory.mktemp("replay") / "run.html"
    replay.write_replay(path, "borinot", t, xs, thrusts=thrusts, x_ref=xs + 0.05, markers=markers, contacts=contacts,
                        title="test run")
    return path, t, xs, thrusts


def test_frames_hold_the_last_node_at_or_before_their_time():
    t = np.array([0.0, 0.1, 0.1, 0.2, 0.5])  # a zero-duration node, then a longer step
    times, fps = replay.frame_times(t, max_fps=50.0)
    assert fps == pytest.approx(10.0)  # 1 / the median positive step (0.1 s)
    np.testing.assert_allclose(times, np.arange(6) / 10.0)
    np.testing.assert_array_equal(replay.sample_indices(t, times), [0, 2, 3, 3, 3, 4])
    assert replay.frame_times(np.arange(0, 1.0, 0.001))[1] == 50.0  # 1 kHz logs are drawn at 50 frames/s


def test_the_page_embeds_what_it_draws_and_references_nothing_outside(page):
    path, t, xs, thrusts = page
    html = path.read_text()
    # nothing fetched from elsewhere: no script/link/img sources, no http(s) URL in an attribute or CSS
    assert not re.search(r"<script[^>]+src=", html) and not re.search(r"<link\b", html)
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)
    assert not re.search(r"url\(\s*['\"]?https?:", html)
    cmds = commands(html)
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    for link in ("borinot__base_link_0", "flying_arm_2__link1_0", "flying_arm_2__link2_0"):
        assert f"/meshcat/world/robot/{link}/mesh" in objects  # the URDF's meshes, embedded
    assert sum("/propeller" in p for p in objects) == 6 and sum("/thrust/shaft" in p for p in objects) == 6
    assert {"/meshcat/world/path/base", "/meshcat/world/path/reference", "/meshcat/world/markers/gate"} <= objects
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    # the base link's track is the trajectory's base position at the frame times (20 fps here)
    base = clips["/meshcat/world/robot/borinot__base_link_0"]
    pos = next(tr for tr in base["tracks"] if tr["name"] == ".position")
    assert base["fps"] == pytest.approx(20.0)
    assert [k["time"] for k in pos["keys"]] == list(range(len(t)))  # frame numbers
    np.testing.assert_allclose([k["value"] for k in pos["keys"]], xs[:, :3], atol=1e-6)
    # each rotor's arrow is as long as its thrust (ARROW_M_PER_N per newton)
    scale = next(tr for tr in clips["/meshcat/world/rotors/rotor3/thrust"]["tracks"] if tr["name"] == ".scale")
    np.testing.assert_allclose([k["value"][1] for k in scale["keys"]], thrusts[:, 3] * replay.ARROW_M_PER_N, rtol=1e-6)
    # the contact's sphere is at the frame (Pinocchio's placement) and shown only while it holds
    import pinocchio as pin

    from borinot_jax.dynamics.description import load_description

    model = load_description("borinot").pin_model
    data = model.createData()
    foot = {tr["name"]: tr["keys"] for tr in clips["/meshcat/world/contacts/foot"]["tracks"]}
    for k in (0, len(t) - 1):
        pin.framesForwardKinematics(model, data, xs[k, : model.nq])
        np.testing.assert_allclose(foot[".position"][k]["value"], data.oMf[model.getFrameId("flying_arm_2__ee")].translation,
                                   atol=1e-6)
    np.testing.assert_array_equal([k["value"][0] == 1.0 for k in foot[".scale"]], t > t[-1] / 2)
    # each rotor's frame sits at its position on the base (the platform file's, in the base frame)
    rotor3 = load_description("borinot").rotors[3]
    pos3 = next(tr for tr in clips["/meshcat/world/rotors/rotor3"]["tracks"] if tr["name"] == ".position")["keys"]
    for k in (0, len(t) // 2):
        pin.framesForwardKinematics(model, data, xs[k, : model.nq])
        np.testing.assert_allclose(pos3[k]["value"], data.oMf[model.getFrameId("borinot__base_link")].act(rotor3.position),
                                   atol=1e-6)


def test_the_page_refuses_states_that_do_not_fit_the_robot():
    t, xs, thrusts = synthetic_run(5)
    with pytest.raises(ValueError, match="xs: expected"):
        replay.replay_html("borinot", t, xs[:, :5])
    with pytest.raises(ValueError, match="thrusts: expected"):
        replay.replay_html("borinot", t, xs, thrusts=thrusts[:, :4])


def _browser(url: str, *args: str) -> subprocess.CompletedProcess:
    """Headless Chromium on ``url``; in a network namespace of its own (no network at all)
    when this process may create one (root)."""
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
           "--window-size=900,600", "--virtual-time-budget=8000", *args, url]
    if os.geteuid() == 0 and shutil.which("unshare"):
        cmd = ["unshare", "-n", *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


@pytest.mark.skipif(CHROMIUM is None and not os.environ.get("BORINOT_REQUIRE_BROWSER"),
                    reason="no chromium here (apt-get install chromium); CI installs it and sets BORINOT_REQUIRE_BROWSER")
def test_a_browser_shows_the_robot_in_two_poses_offline(page, tmp_path):
    import matplotlib.image

    assert CHROMIUM is not None, "BORINOT_REQUIRE_BROWSER is set but no chromium was found"
    path = page[0]
    shots = []
    for when in (0.5, 2.5):
        url = f"{path.resolve().as_uri()}#t={when}"
        dom = _browser(url, "--dump-dom")
        assert f'data-replay-time="{when:g}"' in dom.stdout, dom.stderr[-2000:]  # the animation loaded and was seeked
        shot = tmp_path / f"t{when}.png"
        _browser(url, f"--screenshot={shot}")
        shots.append(matplotlib.image.imread(shot)[..., :3])
    a, b = shots
    differ = np.abs(a - b).max(axis=2) > 0.1
    ys, xs = np.nonzero(differ)
    # the robot moved: many pixels changed, and only in part of the view (the robot, its arrows)
    assert differ.sum() > 300, differ.sum()
    assert differ.mean() < 0.25, differ.mean()
    assert (xs.max() - xs.min()) > 20 and (ys.max() - ys.min()) > 10


def test_borinot_view_writes_a_page_and_refuses_bad_input_with_one_line(tmp_path, capsys):
    from borinot_jax import cli, trajectory

    t, xs, thrusts = synthetic_run(21)
    us = np.concatenate([thrusts[:-1], np.zeros((20, 2))], axis=1)
    traj = trajectory.save_trajectory(tmp_path / "run.npz", xs, us, 0.05, t=t,
                                      metadata={"robot": "borinot", "mission": "sagittal_2.0", "status": "CONVERGED"})
    assert cli.main(["view", str(traj), "--html", str(tmp_path / "views") + "/"]) == cli.EXIT_OK
    out = capsys.readouterr().out
    page = tmp_path / "views" / "run.html"
    assert page.is_file() and f"3D replay: {page}" in out
    assert "3 targets" in out  # sagittal_2.0's waypoints and final placement, from the bundled mission
    assert "sagittal_2.0 (plan, CONVERGED, 1.00 s)" in page.read_text()
    for argv, expected in [
        (["view", str(tmp_path / "nope.npz")], "FILE: no such file"),
        (["view", str(traj), "--robot", "borinto"], "did you mean 'borinot'"),
        (["view", str(traj), "--mission", "sagittal_2.7"], "did you mean 'sagittal_2.0'"),
    ]:
        assert cli.main(argv) == cli.EXIT_BAD_INPUT
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and expected in err[0], err


def test_a_flight_log_replays_its_odometry_joints_thrusts_and_plan(tmp_path, capsys):
    """A flight log written by the runtime's own logger: the replay's states hold the last
    joint state before each odometry sample, the thrusts the last rotor command, and the
    reference the offline plan's node at the last MPC tick's mission time plus the time since."""
    from borinot_runtime.log import FlightLogger
    from borinot_runtime.log_view import replay_input_of_log

    from borinot_jax import cli

    t, xs, thrusts = synthetic_run(41, dt=0.01)
    plan = xs[::2] + np.array([0.1] + [0.0] * 16)  # a plan at 20 ms, offset in x
    path = tmp_path / "flight.mcap"
    with FlightLogger(path) as log:
        log.log_meta("sagittal_2.0", "borinot")
        log.log("/offline_plan", 0.0, {"dt_s": 0.02, "states": plan, "controls": np.zeros((len(plan) - 1, 8))})
        for k, tk in enumerate(t):
            x = xs[k]
            log.log("/odometry", tk + 0.001, {"position_m": x[:3], "quaternion_xyzw": x[3:7], "velocity_mps": x[9:12],
                                              "angular_velocity_radps": x[12:15], "t_sample": tk, "t_received": tk})
            log.log("/joint_state", tk, {"position_rad": x[7:9], "velocity_radps": x[15:17], "torque_nm": np.zeros(2),
                                         "error": 0, "t_sample": tk, "t_received": tk})
            log.log("/commands/rotors", tk, {"thrust_n": thrusts[k]})
            if k % 10 == 5:  # an MPC tick every 100 ms, the mission 0.2 s ahead of the log's clock
                log.log("/mpc/input", tk, {"tick": k // 10, "x": x, "tau_s": tk + 0.2})
    r = replay_input_of_log(path)
    assert r.robot.name == "borinot" and r.mission == "sagittal_2.0"
    np.testing.assert_allclose(r.t, t + 0.001)
    np.testing.assert_allclose(r.xs, xs, atol=1e-12)  # each joint state came 1 ms before its odometry sample
    np.testing.assert_allclose(r.thrusts, thrusts, atol=1e-12)
    k = 17  # last tick at sample 15 (tau = t15 + 0.2), 2 samples and 1 ms later: tau = t17 + 0.201
    np.testing.assert_allclose(r.x_ref[k], plan[int(np.floor((t[17] + 0.201) / 0.02 + 1e-9))])
    np.testing.assert_allclose(r.x_ref[:5], np.repeat(plan[:1], 5, axis=0))  # before the first tick: the plan's start
    assert cli.main(["view", str(path)]) == cli.EXIT_OK
    assert (tmp_path / "flight.html").is_file() and "3 targets" in capsys.readouterr().out


def test_a_plan_with_contacts_replays_each_contact_while_it_holds(tmp_path):
    from borinot_jax import trajectory

    t, xs, thrusts = synthetic_run(11)
    us = np.concatenate([thrusts[:-1], np.zeros((10, 2))], axis=1)
    active = np.zeros((10, 4))
    active[:, :3] = 1.0  # "rail" (row 0): every node; "foot" (rows 1-3): the first four nodes
    active[4:, 1:] = 0.0
    path = trajectory.save_trajectory(
        tmp_path / "jump.npz", xs, us, 0.05, t=t, contact_forces=np.zeros((10, 4)), contact_active=active,
        metadata={"robot": "borinot", "contacts": [["rail", "borinot__base_link", "point", "world", 0, 1],
                                                   ["foot", "flying_arm_2__ee", "point", "world", 1, 3]]})
    r = replay.replay_input(path)
    assert [c.name for c in r.contacts] == ["rail", "foot"]
    assert r.contacts[0].active.all()
    np.testing.assert_array_equal(r.contacts[1].active, np.arange(11) < 4)  # the last state holds the last node
    html = replay.replay_html(r.robot, r.t, r.xs, contacts=r.contacts)
    assert {"/meshcat/world/contacts/rail", "/meshcat/world/contacts/foot"} <= {c["path"] for c in commands(html)}
