"""The robot in Foxglove: the flight log's transforms and scene (runtime/borinot_runtime/foxglove.py).

Checked against what Foxglove reads: the schema names it recognises, the records' shape
(jsonschema), and the transforms' meaning (composed from world to each link they equal
Pinocchio's link placements, so quaternion order and parent/child direction are right).
"""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def scene():
    from borinot_runtime.foxglove import FoxgloveScene

    from borinot_jax.dynamics.description import load_description

    return FoxgloveScene(load_description("borinot"))


def _matrix(tr) -> np.ndarray:
    x, y, z, w = (tr["rotation"][k] for k in "xyzw")
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, [tr["translation"][k] for k in "xyz"]
    return M


def test_transforms_compose_to_pinocchio_link_placements(scene):
    import pinocchio as pin

    rng = np.random.default_rng(3)
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    p, qj = np.array([0.3, -1.2, 2.0]), np.array([0.7, -1.1])
    msg = scene.transforms(12.25, p, quat, qj)
    world = {scene.world: np.eye(4)}
    for tr in msg["transforms"]:  # parents come first
        assert tr["timestamp"] == {"sec": 12, "nsec": 250_000_000}
        world[tr["child_frame_id"]] = world[tr["parent_frame_id"]] @ _matrix(tr)
    m = scene.model
    d = m.createData()
    pin.framesForwardKinematics(m, d, np.concatenate([p, quat, qj]))
    for name in ("borinot__base_link", "flying_arm_2__link1", "flying_arm_2__link2"):
        np.testing.assert_allclose(world[f"borinot/{name}"], d.oMf[m.getFrameId(name)].homogeneous, atol=1e-12)


def test_records_match_their_schemas_and_embed_the_meshes(scene):
    import jsonschema
    from borinot_runtime.foxglove import FRAME_TRANSFORMS_SCHEMA, SCENE_UPDATE_SCHEMA

    from borinot_runtime.log import _encode

    def as_json(record):  # what the log writes (bytes as base64, numpy as lists)
        return json.loads(_encode(record))

    sc = as_json(scene.scene(0.5))
    jsonschema.validate(sc, SCENE_UPDATE_SCHEMA)
    models = [(e["frame_id"], m) for e in sc["entities"] for m in e["models"]]
    assert [f for f, _ in models] == ["borinot/borinot__base_link", "borinot/flying_arm_2__link1", "borinot/flying_arm_2__link2"]
    for (_, model), obj in zip(models, scene.geometry.geometryObjects, strict=True):
        assert model["media_type"] == "model/vnd.collada+xml"
        assert base64.b64decode(model["data"]) == open(obj.meshPath, "rb").read()
    arrows = as_json(scene.thrust_arrows(1.0, np.arange(6.0) + 1.0))
    jsonschema.validate(arrows, SCENE_UPDATE_SCHEMA)
    lengths = [a["shaft_length"] + a["head_length"] for a in arrows["entities"][0]["arrows"]]
    np.testing.assert_allclose(lengths, (np.arange(6.0) + 1.0) * 0.02)
    jsonschema.validate(as_json(scene.transforms(0.0, np.zeros(3), [0, 0, 0, 1.0], np.zeros(2))), FRAME_TRANSFORMS_SCHEMA)
    with pytest.raises(jsonschema.ValidationError):  # the schema can fail: a transform without its rotation
        jsonschema.validate({"transforms": [{"timestamp": {"sec": 0, "nsec": 0}, "parent_frame_id": "a",
                                             "child_frame_id": "b", "translation": {"x": 0, "y": 0, "z": 0}}]},
                            FRAME_TRANSFORMS_SCHEMA)


def test_a_log_carries_the_channels_under_foxglove_schema_names(scene, tmp_path):
    from mcap.reader import make_reader

    from borinot_runtime.log import FlightLogger, read_log

    path = tmp_path / "fox.mcap"
    with FlightLogger(path) as log:
        scene.register(log)
        log.log("/foxglove/scene", 0.0, scene.scene(0.0))
        for k in range(5):
            log.log("/foxglove/tf", 0.02 * k, scene.transforms(0.02 * k, [0, 0, 1.0 + 0.1 * k], [0, 0, 0, 1.0], [0.1 * k, 0]))
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    names = {summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id].name for c in summary.channels}
    assert names["/foxglove/tf"] == "foxglove.FrameTransforms" and names["/foxglove/scene"] == "foxglove.SceneUpdate"
    assert {summary.channels[c].message_encoding for c in summary.channels} == {"json"}
    back = read_log(path)
    tf = back.topic("/foxglove/tf")
    assert len(tf) == 5 and tf[-1][1]["transforms"][0]["translation"]["z"] == pytest.approx(1.4)
    assert back.count("/foxglove/scene") == 1


def test_the_rate_limit(scene):
    from borinot_runtime.foxglove import FoxgloveScene, TF_RATE_HZ

    s = FoxgloveScene.__new__(FoxgloveScene)
    s._next_t = -np.inf
    ticks = np.arange(0, 1.0, 1 / 400)  # the tracking loop's 400 Hz
    assert sum(s.due(t) for t in ticks) == pytest.approx(TF_RATE_HZ, abs=1)
