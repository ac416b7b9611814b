"""The MPC through contact phases and MuJoCo's contact surfaces (issue 18, item 5): the
reference's contact schedule sampled at a controller's node times, the surfaces a mission's
contacts give the MuJoCo scene, and the forces read back from it."""

import jax.numpy as jnp
import numpy as np
import pytest

from borinot_jax import missions
from borinot_jax.dynamics import contact as bc
from borinot_jax.dynamics.kinematics import frame_placement
from borinot_jax.mpc.reference import Reference, modes_at
from borinot_jax.sim.mujoco_model import scene_of

EE = "flying_arm_2__ee"


def _schedule(borinot, active_per_node, dt=0.02):
    contacts = bc.ContactModel.of(borinot, (EE, "point", "world"))
    modes = bc.contact_modes(contacts, np.asarray(active_per_node, float)[:, None], gains=(0.0, 20.0), restitution=0.3)
    M = len(active_per_node)
    return Reference(jnp.zeros((M + 1, 17)), jnp.zeros((M, 8)), jnp.asarray(dt), jnp.asarray(0.0), jnp.zeros(8), modes)


def test_modes_at_holds_the_plans_contacts_and_impacts_at_the_step_into_them(borinot):
    """Free for nodes 0-4, held 5-9, free 10-11 (dt 20 ms): a controller's steps of 20 ms
    started off the grid (t = 0.013 s) hold the plan's contact state at their start, and
    the step whose end enters the contact phase ends with the impact on its rows."""
    ref = _schedule(borinot, [0] * 5 + [1] * 5 + [0] * 2)
    times = 0.013 + 0.02 * np.arange(9)  # 8 steps; step k starts in plan node k
    m = modes_at(ref, jnp.asarray(times))
    held = np.asarray(m.state.active)[:, 0]
    np.testing.assert_array_equal(held, [0, 0, 0, 0, 0, 1, 1, 1])
    impact = np.asarray(m.impact)
    assert np.flatnonzero(impact[:, 0]).tolist() == [4]  # the step from 0.093 s (free) to 0.113 s (held)
    np.testing.assert_array_equal(impact[4], [1, 1, 1])
    np.testing.assert_allclose(np.asarray(m.restitution), 0.3)
    np.testing.assert_allclose(np.asarray(m.state.gains)[:, 0], [[0.0, 20.0]] * 8)
    # a node time on the grid is its own node (no floor-of-0.99999 off-by-one); after the
    # plan's end its last mode holds, with no impact
    on_grid = modes_at(ref, jnp.asarray(0.02 * np.arange(13)))
    np.testing.assert_array_equal(np.asarray(on_grid.state.active)[:, 0], [0] * 5 + [1] * 5 + [0] * 2)
    assert np.flatnonzero(np.asarray(on_grid.impact)[:, 0]).tolist() == [4]
    late = modes_at(ref, jnp.asarray(0.5 + 0.02 * np.arange(4)))
    assert not np.any(np.asarray(late.state.active)) and not np.any(np.asarray(late.impact))


def test_perch_surface_is_the_wall_under_the_tip(borinot):
    """perch's wall: a plane through its contact point with the cone's normal (-x: the wall
    pushes the tip back) and the cone's effective friction; the frame's sphere in the MuJoCo
    model is where Pinocchio puts the frame; a tip pressed into the wall is pushed back,
    inside the friction cone."""
    import mujoco

    from borinot_jax.sim.plant import MujocoPlant

    spec = missions.load_mission("perch")
    (wall,) = scene_of(spec)
    assert wall.name == "tip" and wall.frame == EE
    np.testing.assert_allclose(wall.point, [0.40, -0.0593, -0.30])
    np.testing.assert_allclose(wall.normal, [-1.0, 0.0, 0.0], atol=1e-12)
    assert wall.friction == pytest.approx(0.5 * np.cos(np.pi / 4))
    plant = MujocoPlant(spec.robot.description, spec.x0, scene=(wall,))
    sphere = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_GEOM, "touch_tip")
    p_ee = np.asarray(frame_placement(borinot, jnp.asarray(spec.x0[:9]), borinot.frame_id(EE))[1])
    np.testing.assert_allclose(plant.data.geom_xpos[sphere], p_ee, atol=1e-9)
    np.testing.assert_array_equal(plant.surface_forces(), np.zeros((1, 3)))  # 30 cm from the wall
    x = spec.x0.copy()
    x[0] += wall.point[0] - p_ee[0] + 0.002  # the tip 2 mm into the wall
    plant.reset(x)
    f = plant.surface_forces()[0]
    # pushed back along the normal; the tangential part (friction against the robot's fall
    # under gravity: no thrust here) inside the cone of the pair's coefficient
    assert f[0] < -1.0 and np.hypot(f[1], f[2]) <= wall.friction * abs(f[0]) * (1 + 1e-6)


def test_jump_scene_is_a_rail_and_the_ground():
    """jump_70: the base's placement contact free along z is a vertical rail (MuJoCo: a
    carriage welded to the base), the foot's contact the ground under it (normal +z, the
    cone's mu = 1 as its inner pyramid's 0.707); falling for 0.1 s the base keeps its x, y and
    orientation while z drops (the foot, lifted 5 cm first, not yet touching)."""
    import dataclasses

    from borinot_jax.sim.mujoco_model import Rail, Surface
    from borinot_jax.sim.plant import MujocoPlant

    spec = missions.load_mission("jump_70")
    rail, ground = scene_of(spec)
    assert isinstance(rail, Rail) and isinstance(ground, Surface)
    np.testing.assert_array_equal(rail.axis, [0, 0, 1])
    np.testing.assert_allclose(rail.point, spec.x0[:3])
    assert ground.frame == EE and ground.point[2] == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(ground.normal, [0, 0, 1], atol=1e-12)
    assert ground.friction == pytest.approx(np.cos(np.pi / 4))
    x = spec.x0.copy()
    x[2] += 0.05
    plant = MujocoPlant(spec.robot.description, x, scene=(rail, ground))
    for _ in range(100):
        plant.step(np.zeros(8))
    y = plant.state()
    np.testing.assert_allclose(y[:2], x[:2], atol=1e-4)
    np.testing.assert_allclose(y[3:7], x[3:7], atol=1e-4)
    assert x[2] - y[2] > 0.03  # ~ g t^2 / 2 = 4.9 cm, less what the weld's softness takes
    assert not np.any(plant.surface_forces())
    free = dataclasses.replace(spec.contacts[0], free_axes=())
    with pytest.raises(ValueError, match="contact 'rail': a placement contact has no MuJoCo model here"):
        scene_of(dataclasses.replace(spec, contacts=(free, spec.contacts[1])))


def test_mission_cost_controllers_refuse_contact_phases(borinot):
    """Only the Rail-MPC follows a plan's contacts; the others would drop them silently."""
    from borinot_jax import mpc as bm

    m = missions.compile_mission(missions.load_mission("perch"), borinot)
    xs, us = m.trim(m.xs_init, m.us_init)
    for make in (bm.weighted_mpc, bm.carrot_mpc, bm.task_mpc):
        with pytest.raises(ValueError, match="has contact phases; only the Rail-MPC follows them"):
            make(m, xs, us)


@pytest.mark.timeout(1500)
def test_perch_closed_loop_in_mujoco_keeps_the_wall_contact(borinot, tmp_path):
    """perch tracked by the Rail-MPC through its contact phase in MuJoCo (the wall a plane,
    the tip a sphere): the tip touches down within 80 ms of the plan (measured: 37 ms late),
    stays on the wall for most of the planned second (96 %), pushes about the plan's normal
    force (3.5 N against 4.35 N), the base stays within 4 cm of the plan (1.9 cm), no tick
    falls back. A new plan of the same structure (forces, schedule) reuses the compiled tick.
    The closed-loop figures gain the contact forces, plant against plan."""
    from borinot_jax import mpc as bm
    from borinot_jax.plots import closed_loop_figures
    from borinot_jax.sim.closed_loop import contact_tracking, plan_contacts, run_closed_loop
    from borinot_jax.sim.plant import MujocoPlant

    from .helpers import solve_bundled

    m, sol, xs, us = solve_bundled("perch", borinot)
    ctrl = bm.rail_mpc(m.model, xs, us, m.spec.dt, m.u_hover, contact_plan=m.contact_plan(xs, us),
                       control_bounds=m.control_bounds())
    assert ctrl.template.modes is not None and "force_tip" in ctrl.template.cost.residual.names
    plant = MujocoPlant(m.spec.robot.description, xs[0], scene=scene_of(m.spec))
    res = run_closed_loop(ctrl, plant, m.spec.duration_s + 0.3)
    summary = res.summary()
    tip = contact_tracking(m, xs, us, res)["tip"]
    print(summary, tip)
    assert summary["fallbacks"] == 0 and np.all(np.isfinite(res.xs))
    assert 0.0 <= tip["touch_error_s"] < 0.08
    assert tip["contact_fraction"] > 0.85
    assert abs(tip["normal_force_plant_mean_n"] - tip["normal_force_plan_mean_n"]) < 1.5
    assert summary["pos_max_m"] < 0.04
    paths = closed_loop_figures(res, tmp_path, "perch", m.model, plan_contacts(m, xs, us, plant.surfaces))
    assert tmp_path / "contact_forces.png" in paths and (tmp_path / "contact_forces.png").stat().st_size > 10_000
    ref = ctrl.params.reference
    ctrl.params = ctrl.params.replace(reference=ref.replace(forces=0.5 * ref.forces, t0=ref.t0 + 0.1))
    out = ctrl.step(ctrl.init(xs[0]), xs[0], 0.0)  # the AOT-compiled tick: a structure change would raise
    assert np.all(np.isfinite(np.asarray(out.u0)))
