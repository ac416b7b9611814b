"""The random-problem campaign's generator (benchmarks/campaign.py): cheap checks, no solver compile."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import campaign  # noqa: E402

from borinot_jax.missions import load_mission  # noqa: E402

N_PROBLEMS = 24


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    folder = tmp_path_factory.mktemp("campaign")
    problems = [campaign.generate(7, i) for i in range(N_PROBLEMS)]
    paths = [campaign.write_mission(p, folder) for p in problems]
    return problems, paths


def test_deterministic_for_a_seed(tmp_path):
    a = [campaign.generate(3, i) for i in range(5)]
    b = [campaign.generate(3, i) for i in range(5)]
    assert a == b
    pa = campaign.write_mission(a[2], tmp_path / "a")
    pb = campaign.write_mission(b[2], tmp_path / "b")
    assert pa.read_text() == pb.read_text()
    assert campaign.generate(4, 2) != a[2]  # another seed, another problem


def test_every_mission_validates_with_fixed_terms(generated):
    problems, paths = generated
    names = None
    for p, path in zip(problems, paths, strict=True):
        spec = load_mission(path)  # a ConfigError here is a bad generator
        m = p["meta"]
        assert spec.n_nodes == m["N"] and math.isclose(spec.dt, m["dt"]) and str(spec.integrator) == m["integrator"]
        terms = (frozenset((t.name, t.kind) for t in spec.terminal),
                 frozenset((st.kind, t.name, t.kind) for st in spec.stages for t in st.terms))
        assert names is None or terms == names, "the cost terms must be the same in every mission"
        names = terms
        assert not spec.contacts


def test_horizons_fall_into_the_declared_structures(generated):
    problems, _ = generated
    seen = set()
    for p in problems:
        m = p["meta"]
        assert (m["integrator"], m["horizon"]) in campaign.STRUCTURES
        assert m["horizon"] - campaign.BUCKET < m["N"] <= m["horizon"]
        assert math.ceil(m["N"] / campaign.BUCKET) * campaign.BUCKET == m["horizon"]  # compile_mission's padding
        seen.add(m["structure"])
    assert len(seen) <= len(campaign.STRUCTURES)
    restricted = campaign.parse_structures("euler:100,rk4:100")
    assert {campaign.generate(0, i, restricted)["meta"]["structure"] for i in range(12)} <= {"euler:100", "rk4:100"}


def test_ranges(generated):
    problems, _ = generated
    for p in problems:
        m, mission = p["meta"], p["mission"]
        assert m["dt"] in campaign.DTS
        assert campaign.DURATION_S[0] - 1e-9 <= m["N"] * m["dt"] <= campaign.DURATION_S[1] + 1e-9
        assert campaign.TARGET_M[0] <= m["target_distance_m"] <= campaign.TARGET_M[1]
        p0 = np.array(mission["initial_state"]["base_position_m"])
        target = np.array(mission["stages"][-1]["costs"]["base_placement"]["position_m"])
        assert np.linalg.norm(target - p0) <= campaign.TARGET_M[1] + 1e-5
        if m["waypoint_distance_m"] is not None:
            assert m["waypoint_distance_m"] <= campaign.TARGET_M[1] + 1e-9
        joints = list(mission["initial_state"]["joints_rad"].values())
        for q, (lo, hi) in zip(joints, campaign.JOINT_RANGE_RAD, strict=True):
            assert lo <= q <= hi
        for name in ("reg_state", "limits_state", "reg_control"):
            w = mission["defaults"][name]["weight"]
            assert campaign.WEIGHTS[name] / 10.0001 <= w <= campaign.WEIGHTS[name] * 10.0001
    assert {p["meta"]["kind"] for p in problems} == {"goal", "waypoint"}
    assert {p["meta"]["integrator"] for p in problems} == {"euler", "rk4"}


def test_parts_cover_the_problems_once():
    parts = [campaign.part_indices(10, f"{i}/3") for i in (1, 2, 3)]
    assert sorted(i for r in parts for i in r) == list(range(10))


@pytest.mark.parametrize("robot", ["platform", "tree"])
def test_other_robots_missions_validate(robot, tmp_path):
    """The bare platform (no joints: no joint terms) and the random trees (their URDF and
    platform file written beside the missions, found by the mission's relative ``robot``)."""
    structures = campaign.parse_structures("euler:200")
    seen = set()
    for i in range(10):
        p = campaign.generate(104, i, structures, robot=robot)
        assert p == campaign.generate(104, i, structures, robot=robot)
        spec = load_mission(campaign.write_mission(p, tmp_path))
        m = p["meta"]
        assert spec.n_nodes == m["N"] and m["structure"].endswith("/euler:200")
        joints = spec.robot.description.joint_names
        terms = {t.name for st in spec.stages for t in st.terms}
        if robot == "platform":
            assert len(joints) == 0 and not {"limits_state", "tail_down"} & terms
        else:
            assert 1 <= len(joints) <= campaign.TREE_JOINTS[1] and {"limits_state", "tail_down"} <= terms
            assert m["robot"].startswith("robots/tree_s104_") and len(m["robot_files"]) == 2
        seen.add(m["structure"])
    assert robot == "platform" or len(seen) > 1, "the tree missions should spread over several trees"


def test_precision_comparison_joins_by_name_and_counts_each_outcome():
    """campaign_precision.py's summary on hand-made rows (no solve): the counts and the gap."""
    import campaign_precision as cp

    conv = lambda r: r["status"] == "CONVERGED"  # noqa: E731
    ref = {"a": {"status": "CONVERGED", "cost": 2.0, "iterations": 10}, "b": {"status": "CONVERGED", "cost": 1.0,
           "iterations": 10}, "c": {"status": "MAX_ITERATIONS", "cost": 5.0, "iterations": 200},
           "d": {"status": "CONVERGED", "cost": 4.0, "iterations": 20}}
    test = {"a": {"status": "CONVERGED", "cost": 2.0 + 2e-7, "iterations": 12}, "b": {"status": "CONVERGED",
            "cost": 0.5, "iterations": 10}, "c": {"status": "CONVERGED", "cost": 4.0, "iterations": 50},
            "d": {"status": "LINE_SEARCH_FAILED", "cost": 9.0, "iterations": 3}, "e": {"status": "CONVERGED",
            "cost": 1.0, "iterations": 1}}
    s = cp.pair_summary("x", test, ref, conv, conv)
    assert (s["problems"], s["conv_ref"], s["conv_test"], s["both"], s["only_ref"], s["only_test"]) == (4, 3, 3, 2, 1, 1)
    assert s["within_1e3"] == 1 and s["within_1e6"] == 1 and s["test_lower"] == 1 and s["worst"] == "b"
    assert s["rel_max"] == pytest.approx(0.5) and s["iter_ratio_med"] == pytest.approx(1.1)
