"""CompiledMission.stage_tables(): per-stage timing, governing task stage and cost data."""

import numpy as np

from borinot_jax import missions


def test_stage_tables_of_sagittal(borinot):
    m = missions.compile_mission(missions.load_mission("sagittal_2.0"), borinot)
    t = m.stage_tables()
    assert t.names == ("to_waypoint", "hold_waypoint", "back", "hover")
    assert t.kinds == ("navigation", "task", "navigation", "task")
    np.testing.assert_allclose(t.start, [0.0, 2.0, 2.6, 4.6], atol=1e-12)
    np.testing.assert_allclose(t.end, [2.0, 2.6, 4.6, 5.1], atol=1e-12)
    np.testing.assert_array_equal(t.start[1:], t.end[:-1])
    np.testing.assert_array_equal(t.governing, [1, 1, 3, 3])  # navigation merged into the next task
    np.testing.assert_array_equal(t.first_node, [0, 100, 130, 230])
    # the running cost data at each stage's first node, in the problem's slot order
    run = m.problem.cost.running
    assert t.slots == m.problem.cost.residual.names
    np.testing.assert_array_equal(t.weights, np.asarray(run.weights)[t.first_node])
    for slot, ref in t.refs.items():
        np.testing.assert_array_equal(ref, np.asarray(run.refs[slot])[t.first_node])
    place = m.slots["hold_waypoint"]["base_placement"]
    np.testing.assert_allclose(t.refs[place][1, :3], [5.0, 0.0, 0.0])
    w_place = np.array([0.0, 2000.0, 0.0, 2000.0])[:, None] * np.ones(6)  # on in the task stages only
    np.testing.assert_array_equal(t.weights[:, t.slices[place]], w_place)
    # task terms vs the mission's defaults
    assert t.task_slots[0] == t.task_slots[2] == frozenset()
    task = {m.slots["hold_waypoint"][n] for n in ("base_placement", "base_velocity", "tail_down")}
    assert t.task_slots[1] == t.task_slots[3] == task
    limits = m.slots["hold_waypoint"]["limits_state"]
    assert limits not in task
    mask = t.task_mask
    assert mask.shape == t.weights.shape and not mask[0].any()
    assert mask[1, t.slices[place]].all() and not mask[1, t.slices[limits]].any()
    np.testing.assert_array_equal(t.lb[1, t.slices[limits]], [-1.5, -2.93])
