"""3D replays in the browser: a trajectory or closed-loop run as one self-contained HTML page.

``borinot view TRAJ.npz --html out.html`` (and ``--view out.html`` on ``solve`` /
``simulate``) writes a page that opens offline in any browser, with no server: the robot
with its real meshes (the URDF's visual geometry from example-robot-data, placed by
Pinocchio's forward kinematics, plus a propeller per rotor), the base's path, the reference
(a closed-loop run's reference, in orange), optional markers (targets of the mission), and an
arrow per rotor whose length is the rotor's thrust (``ARROW_M_PER_N`` metres per newton;
16.1 N: 0.32 m). The page is
`meshcat <https://github.com/meshcat-dev/meshcat>`_'s viewer (three.js) exported as a
static page: the scene and an animation are embedded as msgpack commands, the viewer's
JavaScript inline. Its controls ("Open Controls" at the top right, folder "Animations") have
play / pause / reset and a time scrubber in seconds of the trajectory; ``#t=1.5`` at the end
of the page's URL opens it paused at t = 1.5 s (``#t=1.5&clean``: without the title and
the controls, for stills).

Frames: the scene's world frame is the trajectory's (z up, metres); states follow the
trajectory layout (``borinot_jax.trajectory``): the first ``nq`` entries of a state are
Pinocchio's configuration of the free-flyer model (position, quaternion xyzw, joints).

Timing: frames are drawn at ``fps`` = min(``max_fps``, 1 / median node step); a frame shows
the last node at or before its time (zero-order hold: node times need not be uniform, as in
contact missions with zero-duration impact nodes).

Nothing here imports JAX; it needs Pinocchio (the robot's description) and meshcat, whose
exporter runs its own scene server as a subprocess on localhost for the few seconds of the
export (meshcat builds the static page from the server's scene tree).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
from pathlib import Path

import numpy as np

from ._atomic import atomic_file

ARROW_M_PER_N = 0.02  # thrust arrow length [m] per newton of rotor thrust (16.1 N: 0.32 m)
ARROW_RADIUS_M = 0.006
MARKER_RADIUS_M = 0.06
PATH_COLOR = 0x1F77B4
REFERENCE_COLOR = 0xFF7F0E
ARROW_COLOR = 0xD62728
MARKER_COLOR = 0x2CA02C
CONTACT_RADIUS_M = 0.03
CONTACT_COLOR = 0xE6550D
PROPELLER_MESHES = {1: "propeller_ccw.dae", -1: "propeller_cw.dae"}  # by RotorDescription.spin
# example-robot-data's propeller meshes (not used by its URDF) span 1.001 (mesh units) from the hub
# to a blade tip, around their z axis; Borinot flies GemFan 7042 (7-inch) propellers
# (docs/borinot_model.md): a 0.089 m radius.
PROPELLER_SCALE = 0.0889 / 1.00118


@dataclasses.dataclass(frozen=True)
class Marker:
    """A point of the mission drawn as a sphere (world frame [m])."""

    name: str
    position: tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class ContactTrack:
    """A contact of the mission drawn as a sphere at its frame while it holds.

    Attributes: name, frame (a frame of the robot), active (K,) bool per sample."""

    name: str
    frame: str
    active: np.ndarray


@dataclasses.dataclass(frozen=True)
class ReplayInput:
    """What a replay shows, read from a file (:func:`replay_input`).

    Attributes:
      robot: the robot's ``RobotDescription`` (the file's metadata ``robot``, or the override).
      t: (K,) sample times [s]. xs: (K, nx) states. thrusts: (K, nr) rotor thrusts [N] or
      None. x_ref: (K, nx) reference states or None. title: one line shown on the page.
      mission: the mission file the metadata names when it still exists, else its mission
        name (a bundled mission), or None.
    """

    robot: "RobotDescription"  # noqa: F821
    t: np.ndarray
    xs: np.ndarray
    thrusts: np.ndarray | None
    x_ref: np.ndarray | None
    title: str
    mission: str | None = None
    contacts: tuple[ContactTrack, ...] = ()


def mission_markers(spec) -> list[Marker]:
    """The mission's frame-position targets (task stages, terminal node) whose three
    components are all targets, as markers named ``STAGE/TERM``."""
    from .missions.task_report import frame_targets

    return [Marker(f"{ft.stage}/{ft.term}", tuple(float(v) for v in ft.target))
            for ft in frame_targets(spec) if bool(np.all(ft.mask))]


def replay_input(path, robot=None) -> ReplayInput:
    """Read a trajectory (``borinot solve``) or closed-loop log (``borinot simulate``) file.

    ``robot`` (a name, a platform file or a ``RobotDescription``) overrides the file's
    metadata ``robot`` (needed when the robot came from a platform file the metadata does not
    name). Raises :class:`~borinot_jax.trajectory.TrajectoryFileError` for an unreadable file,
    a ``ConfigError`` for an unknown robot.
    """
    from . import trajectory as tr
    from .dynamics.description import RobotDescription, load_description

    path = Path(path) if Path(path).is_file() else tr.npz_path(path)
    fmt = _format_of(path)
    contacts = ()
    if fmt == "borinot_jax.closed_loop":
        log = tr.load_closed_loop(path)
        meta, us = log.metadata, log.us
        t, xs, x_ref = log.t, log.xs, log.x_ref
        kind = "closed loop"
    else:
        traj = tr.load_trajectory(path)
        meta = traj.metadata
        # a node's controls are held over [t_k, t_k+1): the last node repeats the last control
        us = np.concatenate([traj.us, traj.us[-1:]])
        t, xs, x_ref = traj.t, traj.xs, None
        kind = "plan"
        if traj.contact_active is not None and isinstance(meta.get("contacts"), list):
            active = np.concatenate([traj.contact_active, traj.contact_active[-1:]]) > 0.5
            contacts = tuple(ContactTrack(str(c[0]), str(c[1]), active[:, int(c[4]):int(c[4]) + int(c[5])].any(axis=1))
                             for c in meta["contacts"] if isinstance(c, list) and len(c) >= 6)
    robot = robot if isinstance(robot, RobotDescription) else load_description(robot or meta.get("robot") or "borinot")
    thrusts = us[:, : len(robot.rotors)]  # controls: rotor thrusts first, then joint torques
    name = meta.get("mission") or path.stem
    status = meta.get("status")
    title = f"{name} ({kind}{', ' + status if status else ''}, {t[-1] - t[0]:.2f} s)"
    source = meta.get("source")
    mission = source if isinstance(source, str) and source and Path(source).is_file() else meta.get("mission")
    return ReplayInput(robot, np.asarray(t, float), np.asarray(xs, float),
                       np.asarray(thrusts, float), None if x_ref is None else np.asarray(x_ref, float), title,
                       mission if isinstance(mission, str) and mission else None, contacts)


def _format_of(path: Path) -> str:
    from . import trajectory as tr

    try:
        with np.load(path, allow_pickle=False) as f:
            return str(f["format"]) if "format" in f.files else ""
    except OSError as err:
        raise tr.TrajectoryFileError(str(path), "<file>", f"cannot read it: {err.strerror or err}") from None
    except ValueError:  # numpy: not an archive (it would need pickles to read it)
        raise tr.TrajectoryFileError(str(path), "<file>", "expected a borinot trajectory or closed-loop .npz file, "
                                                          "not a numpy archive") from None


def frame_times(t: np.ndarray, max_fps: float = 50.0) -> tuple[np.ndarray, float]:
    """(frame times [s] from t[0], fps): fps = min(max_fps, 1 / median positive node step)."""
    t = np.asarray(t, float)
    steps = np.diff(t)
    steps = steps[steps > 0]
    fps = float(max_fps) if steps.size == 0 else min(float(max_fps), 1.0 / float(np.median(steps)))
    n = int(math.floor((t[-1] - t[0]) * fps + 1e-9)) + 1
    return np.arange(n) / fps, fps


def sample_indices(t: np.ndarray, times: np.ndarray) -> np.ndarray:
    """For each frame time (from t[0]), the last sample at or before it (zero-order hold)."""
    t = np.asarray(t, float) - float(t[0])
    return np.clip(np.searchsorted(t, np.asarray(times) + 1e-9, side="right") - 1, 0, len(t) - 1)


def replay_html(robot, t, xs, *, thrusts=None, x_ref=None, markers=(), contacts=(), title: str = "",
                max_fps: float = 50.0, camera_distance: float = 0.75) -> str:
    """The replay page (a string of HTML) of states ``xs`` (K, nx) at times ``t`` (K,) [s].

    Args:
      robot: a bundled robot name, a platform file, or a ``RobotDescription``.
      thrusts: (K, nr) rotor thrusts [N] at the same samples, or None (no arrows).
      x_ref: (K, nx) reference states (its base path is drawn in orange), or None.
      markers: :class:`Marker` s (targets) to draw as spheres.
      contacts: :class:`ContactTrack` s: a red sphere at the frame on the samples it holds.
      title: a line shown at the top left of the page.
      camera_distance: the camera's distance from the motion's centre, in units of the
        motion's extent (at least 1.2 m).
    """
    import meshcat
    import meshcat.geometry as g
    import meshcat.transformations as tf
    import pinocchio as pin

    from .dynamics.description import RobotDescription, load_description

    desc = robot if isinstance(robot, RobotDescription) else load_description(robot)
    model = desc.pin_model
    t, xs = np.asarray(t, float), np.asarray(xs, float)
    if xs.ndim != 2 or xs.shape[0] != t.shape[0] or xs.shape[1] < model.nq:
        raise ValueError(f"xs: expected ({t.shape[0]}, >= {model.nq}) states for {t.shape[0]} times, got {xs.shape}")
    if thrusts is not None:
        thrusts = np.asarray(thrusts, float)
        if thrusts.shape != (t.shape[0], len(desc.rotors)):
            raise ValueError(f"thrusts: expected ({t.shape[0]}, {len(desc.rotors)}), got {thrusts.shape}")
    times, fps = frame_times(t, max_fps)
    idx = sample_indices(t, times)
    contact_frames = []
    for c in contacts:
        if not model.existFrame(c.frame):
            raise ValueError(f"contact {c.name!r}: the robot has no frame {c.frame!r}")
        if np.shape(c.active) != t.shape:
            raise ValueError(f"contact {c.name!r}: expected {t.shape[0]} active flags, got {np.shape(c.active)}")
        contact_frames.append(model.getFrameId(c.frame))

    geom = pin.buildGeomFromUrdf(model, desc.urdf, pin.GeometryType.VISUAL, package_dirs=list(desc.package_dirs))
    data, gdata = model.createData(), geom.createData()

    def placements(q):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        pin.updateGeometryPlacements(model, data, geom, gdata)
        return [gdata.oMg[i].homogeneous for i in range(len(geom.geometryObjects))]

    rotor_frames = [_rotor_frame(r.position, r.axis) for r in desc.rotors]
    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its server's URL
        vis = meshcat.Visualizer()
    try:
        vis["/Grid"].set_property("visible", True)
        for obj in geom.geometryObjects:  # the animation moves robot/NAME; its mesh child holds the scale
            vis[f"world/robot/{obj.name}/mesh"].set_object(_mesh(g, obj.meshPath), g.MeshLambertMaterial(color=_rgb(obj.meshColor)))
            vis[f"world/robot/{obj.name}/mesh"].set_transform(np.diag([*np.asarray(obj.meshScale, float), 1.0]))
        mesh_dir = Path(geom.geometryObjects[0].meshPath).parent if len(geom.geometryObjects) else None
        for k, r in enumerate(desc.rotors):
            prop = mesh_dir / PROPELLER_MESHES.get(int(np.sign(r.spin)) or 1, "") if mesh_dir else None
            if prop is not None and prop.is_file():
                vis[f"world/rotors/{r.name}/propeller"].set_object(g.DaeMeshGeometry.from_file(str(prop)),
                                                             g.MeshLambertMaterial(color=0x333333))
                # the mesh's z (its spin axis) onto the rotor frame's y (the thrust axis)
                vis[f"world/rotors/{r.name}/propeller"].set_transform(
                    tf.rotation_matrix(-np.pi / 2, [1, 0, 0]) @ np.diag([PROPELLER_SCALE] * 3 + [1.0]))
            if thrusts is not None:
                shaft = g.Cylinder(1.0, ARROW_RADIUS_M)  # along its y axis, centred: lifted by half
                vis[f"world/rotors/{r.name}/thrust/shaft"].set_object(shaft, g.MeshLambertMaterial(color=ARROW_COLOR))
                vis[f"world/rotors/{r.name}/thrust/shaft"].set_transform(tf.translation_matrix([0, 0.5, 0]))
        base_path = xs[:, :3]
        vis["world/path/base"].set_object(g.Line(g.PointsGeometry(base_path.T.astype(np.float32)),
                                           g.LineBasicMaterial(color=PATH_COLOR, linewidth=2)))
        if x_ref is not None:
            ref = np.asarray(x_ref, float)[:, :3]
            vis["world/path/reference"].set_object(g.Line(g.PointsGeometry(ref.T.astype(np.float32)),
                                                    g.LineBasicMaterial(color=REFERENCE_COLOR, linewidth=2)))
        for c in contacts:
            vis[f"world/contacts/{c.name}"].set_object(g.Sphere(CONTACT_RADIUS_M), g.MeshLambertMaterial(color=CONTACT_COLOR))
        for m in markers:
            vis[f"world/markers/{m.name}"].set_object(g.Sphere(MARKER_RADIUS_M),
                                                g.MeshLambertMaterial(color=MARKER_COLOR, opacity=0.6, transparent=True))
            vis[f"world/markers/{m.name}"].set_transform(tf.translation_matrix(np.asarray(m.position, float)))
        _aim_camera(vis, np.concatenate([base_path] + ([] if x_ref is None else [np.asarray(x_ref)[:, :3]])
                                        + [np.array([m.position for m in markers], float).reshape(-1, 3)]),
                    camera_distance)

        anim = meshcat.animation.Animation(default_framerate=fps)
        for f, k in enumerate(idx):
            q = xs[k, : model.nq]
            oMb = pin.XYZQUATToSE3(q[:7] / [1, 1, 1, *[np.linalg.norm(q[3:7])] * 4]).homogeneous  # [p, quat xyzw]
            with anim.at_frame(vis, f) as frame:
                for obj, M in zip(geom.geometryObjects, placements(q), strict=True):
                    frame[f"world/robot/{obj.name}"].set_transform(M)
                for c, fid in zip(contacts, contact_frames, strict=True):  # hidden (shrunk) while released
                    frame[f"world/contacts/{c.name}"].set_transform(data.oMf[fid].homogeneous)
                    frame[f"world/contacts/{c.name}"].set_property("scale", "vector3", [1.0 if c.active[k] else 1e-4] * 3)
                for r, R in zip(desc.rotors, rotor_frames, strict=True):
                    frame[f"world/rotors/{r.name}"].set_transform(oMb @ R)
                    if thrusts is not None:
                        length = max(float(thrusts[k, desc.rotors.index(r)]), 0.0) * ARROW_M_PER_N
                        frame[f"world/rotors/{r.name}/thrust"].set_property("scale", "vector3", [1.0, max(length, 1e-4), 1.0])
        vis.set_animation(anim, play=False)
        html = vis.static_html()
    finally:
        with contextlib.suppress(Exception):
            vis.window.server_proc.kill()
            vis.window.server_proc.wait(timeout=5)
    return _with_overlay(html, title, float(times[-1]))


def write_replay(path, robot, t, xs, **kwargs) -> Path:
    """Write :func:`replay_html` to ``path`` atomically (complete or not at all); returns it."""
    path = Path(path)
    html = replay_html(robot, t, xs, **kwargs)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as f:
        f.write(html.encode("utf-8"))
    return path


def write_replay_of_file(source, out, *, robot=None, markers=(), max_fps: float = 50.0) -> Path:
    """The replay of a trajectory or closed-loop file (:func:`replay_input`) written to ``out``."""
    r = replay_input(source, robot)
    return write_replay(out, r.robot, r.t, r.xs, thrusts=r.thrusts, x_ref=r.x_ref, markers=markers,
                        contacts=r.contacts, title=r.title, max_fps=max_fps)


# -- helpers ---------------------------------------------------------------------------------


def _mesh(g, path: str):
    suffix = Path(path).suffix.lower()
    cls = {".dae": g.DaeMeshGeometry, ".stl": g.StlMeshGeometry, ".obj": g.ObjMeshGeometry}.get(suffix)
    if cls is None:
        raise ValueError(f"{path}: mesh format {suffix!r} not supported by the viewer (dae, stl, obj)")
    return cls.from_file(path)


def _rgb(color) -> int:
    c = np.clip(np.asarray(color, float)[:3], 0.0, 1.0)
    return int(round(c[0] * 255)) << 16 | int(round(c[1] * 255)) << 8 | int(round(c[2] * 255))


def _rotor_frame(position, axis) -> np.ndarray:
    """(4, 4) base-frame pose of a rotor whose y axis is its thrust axis (meshcat's cylinders
    and our arrows run along y)."""
    y = np.asarray(axis, float) / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = x, y, z, np.asarray(position, float)
    return M


def _aim_camera(vis, points: np.ndarray, distance: float) -> None:
    """Look at the middle of the motion from the side (-y, a little above), far enough to see
    all of it. The viewer's camera orbits its origin, so the scene (``world/``, the ground grid
    and the world axes) is shifted by minus the motion's centre; meshcat's camera sits at a
    position in the y-up frame of ``/Cameras/default/rotated``."""
    import meshcat.transformations as tf

    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = (lo + hi) / 2
    reach = max(float(np.max(hi - lo)), 1.2)
    for node in ("world", "/Grid", "/Axes"):
        vis[node].set_transform(tf.translation_matrix(-centre))
    # rotated frame: x = world x, y = world z, z = -world y: the camera at world (0.27, -1, 0.33) x distance x reach
    d = distance * reach
    vis["/Cameras/default/rotated/<object>"].set_property("position", [0.27 * d, 0.33 * d, d])


_OVERLAY = r"""
<div id="borinot-title" style="position:absolute;left:8px;top:8px;padding:4px 8px;font:13px sans-serif;
 color:#fff;background:rgba(0,0,0,.45);border-radius:4px;pointer-events:none">{title}<br>
 <span style="opacity:.8">Open Controls &rarr; Animations: play / pause / time (s). URL #t=SECONDS opens paused there.</span></div>
<script>
(function () {{
  var duration = {duration};
  function wanted() {{
    var m = /[#&]t=([0-9.eE+-]+)/.exec(window.location.hash);
    return m ? Math.max(0, Math.min(duration, parseFloat(m[1]))) : null;
  }}
  function apply(tries) {{
    var a = window.viewer && window.viewer.animator, t = wanted();
    if (t === null) return;
    if (!a || a.actions.length === 0) {{ if (tries > 0) setTimeout(function () {{ apply(tries - 1); }}, 50); return; }}
    a.play(); a.pause(); a.seek(t); a.display_progress(t);  // actions only act once played
    document.body.setAttribute("data-replay-time", String(t));
  }}
  if (/[#&]clean\b/.test(window.location.hash)) {{  // stills: no title, no controls
    var style = document.createElement("style");
    style.textContent = "#borinot-title, .dg {{ display: none !important; }}";
    document.head.appendChild(style);
  }}
  window.addEventListener("load", function () {{ apply(200); }});
  window.addEventListener("hashchange", function () {{ apply(200); }});
}})();
</script>
"""


def _with_overlay(html: str, title: str, duration: float) -> str:
    import html as html_lib

    overlay = _OVERLAY.format(title=html_lib.escape(title or "borinot replay"), duration=json.dumps(duration))
    marker = "</body>"
    at = html.rfind(marker)
    if at < 0:
        raise RuntimeError("meshcat's static page has no </body>: unexpected exporter output")
    return html[:at] + overlay + html[at:]
