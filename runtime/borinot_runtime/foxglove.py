"""The robot in Foxglove's 3D panel: transforms and a scene in the flight log (issue 20 item 3).

Foxglove recognises channels by their schema *name*; these are JSON channels (the log's
encoding) with Foxglove's own message names and fields:

- ``/foxglove/tf`` (``foxglove.FrameTransforms``): ``world`` -> the base link (the
  odometry), and each joint's parent link -> its child link (Pinocchio's joint-to-joint
  placements ``liMi`` at the logged joint positions), at ``TF_RATE_HZ``;
- ``/foxglove/scene`` (``foxglove.SceneUpdate``), once when the flight starts: one entity per
  link, locked to the link's frame, carrying the URDF's visual meshes as embedded COLLADA
  models (``model/vnd.collada+xml``, base64 in JSON), and a disc per rotor;
- ``/foxglove/thrust`` (``foxglove.SceneUpdate``) at ``TF_RATE_HZ``: an arrow per rotor in
  the base frame, as long as its commanded thrust (``ARROW_M_PER_N``, as the HTML replay).

In Foxglove: open the ``.mcap``, add a 3D panel, set its display frame to ``world``; the
topics above appear under "Topics" and the robot moves with the log's playback (the layout
is described in the README's "Flying it" section). Frame names are ``<robot>/<link>``.

The JSON schemas here describe the fields these records use, named and shaped as in
Foxglove's published schemas (``https://docs.foxglove.dev/docs/sdk/schemas``): timestamps
``{sec, nsec}``, vectors ``{x, y, z}``, quaternions ``{x, y, z, w}``, colours ``{r, g, b, a}``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

TF_RATE_HZ = 50.0
ARROW_M_PER_N = 0.02  # = borinot_jax.replay.ARROW_M_PER_N

_NUM = {"type": "number"}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
         "required": ["sec", "nsec"]}
_VEC = {"type": "object", "properties": {k: _NUM for k in "xyz"}, "required": list("xyz")}
_QUAT = {"type": "object", "properties": {k: _NUM for k in "xyzw"}, "required": list("xyzw")}
_COLOR = {"type": "object", "properties": {k: _NUM for k in "rgba"}, "required": list("rgba")}
_POSE = {"type": "object", "properties": {"position": _VEC, "orientation": _QUAT}, "required": ["position", "orientation"]}

FRAME_TRANSFORMS_SCHEMA = {
    "title": "foxglove.FrameTransforms",
    "description": "An array of FrameTransform messages",
    "type": "object",
    "properties": {"transforms": {"type": "array", "items": {
        "title": "foxglove.FrameTransform", "type": "object",
        "properties": {"timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
                       "translation": _VEC, "rotation": _QUAT},
        "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]}}},
    "required": ["transforms"],
}

_MODEL = {"title": "foxglove.ModelPrimitive", "type": "object",
          "properties": {"pose": _POSE, "scale": _VEC, "color": _COLOR, "override_color": {"type": "boolean"},
                         "url": {"type": "string"}, "media_type": {"type": "string"},
                         "data": {"type": "string", "contentEncoding": "base64"}},
          "required": ["pose", "scale", "color", "override_color", "url", "media_type", "data"]}
_ARROW = {"title": "foxglove.ArrowPrimitive", "type": "object",
          "properties": {"pose": _POSE, "shaft_length": _NUM, "shaft_diameter": _NUM, "head_length": _NUM,
                         "head_diameter": _NUM, "color": _COLOR},
          "required": ["pose", "shaft_length", "shaft_diameter", "head_length", "head_diameter", "color"]}
_CYLINDER = {"title": "foxglove.CylinderPrimitive", "type": "object",
             "properties": {"pose": _POSE, "size": _VEC, "bottom_scale": _NUM, "top_scale": _NUM, "color": _COLOR},
             "required": ["pose", "size", "bottom_scale", "top_scale", "color"]}
_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
_ENTITY = {"title": "foxglove.SceneEntity", "type": "object",
           "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"}, "lifetime": _TIME,
                          "frame_locked": {"type": "boolean"}, "metadata": {"type": "array"},
                          **{p: {"type": "array"} for p in _PRIMITIVES}},
           "required": ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", *_PRIMITIVES]}
_ENTITY["properties"].update(models={"type": "array", "items": _MODEL}, arrows={"type": "array", "items": _ARROW},
                             cylinders={"type": "array", "items": _CYLINDER})
SCENE_UPDATE_SCHEMA = {
    "title": "foxglove.SceneUpdate",
    "description": "An update to the entities displayed in a 3D scene",
    "type": "object",
    "properties": {"deletions": {"type": "array"}, "entities": {"type": "array", "items": _ENTITY}},
    "required": ["deletions", "entities"],
}

CHANNELS = {"/foxglove/tf": FRAME_TRANSFORMS_SCHEMA, "/foxglove/scene": SCENE_UPDATE_SCHEMA,
            "/foxglove/thrust": SCENE_UPDATE_SCHEMA}


def _stamp(t: float) -> dict:
    t = max(float(t), 0.0)
    sec = int(math.floor(t))
    return {"sec": sec, "nsec": min(int(round((t - sec) * 1e9)), 999_999_999)}


def _vec(v) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _quat_of(R) -> dict:
    import pinocchio as pin

    q = pin.Quaternion(np.asarray(R, float)).coeffs()  # x, y, z, w
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def _pose(M) -> dict:
    return {"position": _vec(M.translation), "orientation": _quat_of(M.rotation)}


def _entity(t: float, frame: str, name: str, **primitives) -> dict:
    return {"timestamp": _stamp(t), "frame_id": frame, "id": name, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": True, "metadata": [], **{p: primitives.get(p, []) for p in _PRIMITIVES}}


class FoxgloveScene:
    """Foxglove records of one robot (a ``RobotDescription``): :meth:`scene`, :meth:`transforms`,
    :meth:`thrust_arrows`; :meth:`register` adds the channels to a ``FlightLogger``."""

    def __init__(self, desc, world: str = "world"):
        import pinocchio as pin

        self.desc, self.world = desc, world
        self.model = desc.pin_model
        self.data = self.model.createData()
        m = self.model
        # each joint's link: the BODY frame the joint carries (Pinocchio names it after the URDF link)
        self.links = {}
        for f in m.frames:
            if f.type == pin.FrameType.BODY and f.parentJoint not in self.links:
                self.links[f.parentJoint] = f"{desc.name}/{f.name}"
        self.base_link = self.links[1]
        self.geometry = pin.buildGeomFromUrdf(m, desc.urdf, pin.GeometryType.VISUAL, package_dirs=list(desc.package_dirs))
        self._next_t = -math.inf

    def register(self, logger) -> None:
        for topic, schema in CHANNELS.items():
            logger.register_channel(topic, schema)

    def scene(self, t: float) -> dict:
        """The robot's meshes (one entity per visual geometry, locked to its link's frame)
        and a disc per rotor (``foxglove.SceneUpdate``)."""
        entities = []
        for obj in self.geometry.geometryObjects:
            path = Path(obj.meshPath)
            if path.suffix.lower() not in _MEDIA_TYPES or not path.is_file():
                continue
            c = np.clip(np.asarray(obj.meshColor, float), 0, 1)
            model = {"pose": _pose(obj.placement), "scale": _vec(obj.meshScale),
                     "color": {"r": float(c[0]), "g": float(c[1]), "b": float(c[2]), "a": float(c[3])},
                     "override_color": False, "url": "", "media_type": _MEDIA_TYPES[path.suffix.lower()],
                     "data": path.read_bytes()}
            entities.append(_entity(t, self.links[obj.parentJoint], obj.name, models=[model]))
        discs = []
        for r in self.desc.rotors:
            R = _rotation_taking_z_to(r.axis)
            discs.append({"pose": {"position": _vec(r.position), "orientation": _quat_of(R)},
                          "size": {"x": 0.178, "y": 0.178, "z": 0.004}, "bottom_scale": 1.0, "top_scale": 1.0,
                          "color": {"r": 0.15, "g": 0.15, "b": 0.15, "a": 0.6}})
        entities.append(_entity(t, self.base_link, "rotors", cylinders=discs))
        return {"deletions": [], "entities": entities}

    def transforms(self, t: float, position, quaternion_xyzw, joint_positions) -> dict:
        """``world`` -> base link (the base pose) and parent link -> child link for each joint
        (``foxglove.FrameTransforms``)."""
        m, d = self.model, self.data
        q = np.concatenate([np.asarray(position, float), np.asarray(quaternion_xyzw, float),
                            np.asarray(joint_positions, float).reshape(-1)])
        import pinocchio as pin

        pin.forwardKinematics(m, d, q)
        stamp = _stamp(t)
        out = [{"timestamp": stamp, "parent_frame_id": self.world, "child_frame_id": self.base_link,
                "translation": _vec(d.oMi[1].translation), "rotation": _quat_of(d.oMi[1].rotation)}]
        for j in range(2, m.njoints):
            M = d.liMi[j]
            out.append({"timestamp": stamp, "parent_frame_id": self.links[m.parents[j]], "child_frame_id": self.links[j],
                        "translation": _vec(M.translation), "rotation": _quat_of(M.rotation)})
        return {"transforms": out}

    def thrust_arrows(self, t: float, thrust_n) -> dict:
        """An arrow per rotor along its axis, ``ARROW_M_PER_N`` per newton (``foxglove.SceneUpdate``)."""
        arrows = []
        for r, f in zip(self.desc.rotors, np.asarray(thrust_n, float), strict=True):
            R = _rotation_taking_x_to(r.axis)  # Foxglove's arrows point along their +x
            length = max(float(f), 0.0) * ARROW_M_PER_N
            arrows.append({"pose": {"position": _vec(r.position), "orientation": _quat_of(R)},
                           "shaft_length": 0.8 * length, "shaft_diameter": 0.012, "head_length": 0.2 * length,
                           "head_diameter": 0.025, "color": {"r": 0.84, "g": 0.15, "b": 0.16, "a": 1.0}})
        return {"deletions": [], "entities": [_entity(t, self.base_link, "thrust", arrows=arrows)]}

    def due(self, t: float) -> bool:
        """True at most ``TF_RATE_HZ`` times a second (the tracking loop asks every tick)."""
        if t < self._next_t:
            return False
        self._next_t = t + 1.0 / TF_RATE_HZ
        return True


_MEDIA_TYPES = {".dae": "model/vnd.collada+xml", ".stl": "model/stl", ".obj": "model/obj", ".glb": "model/gltf-binary"}


def _rotation_taking(axis_from, to) -> np.ndarray:
    a = np.asarray(axis_from, float)
    b = np.asarray(to, float) / np.linalg.norm(to)
    v, c = np.cross(a, b), float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0]) if a[0] == 0 else np.diag([-1.0, -1.0, 1.0])
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def _rotation_taking_z_to(axis) -> np.ndarray:
    return _rotation_taking([0.0, 0.0, 1.0], axis)


def _rotation_taking_x_to(axis) -> np.ndarray:
    return _rotation_taking([1.0, 0.0, 0.0], axis)
