"""MPC and closed-loop simulation: Rail-MPC tracks in MuJoCo, survives disturbances, model
mismatch and solver failures; the plant is the same robot as our model."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from borinot_jax import dynamics as bd
from borinot_jax import mpc as bm
from borinot_jax.sim.closed_loop import run_closed_loop
from borinot_jax.sim.mujoco_model import acceleration_from_mujoco, build_mujoco, from_mujoco, to_mujoco
from borinot_jax.sim.plant import Disturbance, MujocoPlant, PlantOptions

from .helpers import random_controls, random_states, solve_bundled


@pytest.fixture(scope="module")
def sagittal(borinot):
    m, sol, xs, us = solve_bundled("sagittal_2.0", borinot)
    return m, xs, us


@pytest.fixture(scope="module")
def rail(sagittal, borinot):
    m, xs, us = sagittal
    return bm.rail_mpc(borinot, xs, us, 0.02, m.u_hover).compile(xs[0])


def hover_reference(model, m, like):
    """A constant hover at the origin, as long as ``like`` (so the Rail program is shared)."""
    x0 = np.asarray(bd.zero_state(model.nj))
    return np.tile(x0, (like.shape[0], 1)), np.tile(m.u_hover, (like.shape[0] - 1, 1))


def test_mujoco_plant_matches_our_dynamics(borinot_desc, borinot):
    mj = build_mujoco(borinot_desc)
    d = mujoco.MjData(mj)
    acc = jax.jit(lambda x, u: bd.acceleration(borinot, x, u))
    X = random_states(borinot_desc.pin_model, 20, seed=80, vel_scale=2.0)
    U = random_controls(6, 2, 20, seed=81)
    U = np.clip(U, mj.actuator_ctrlrange[:, 0], mj.actuator_ctrlrange[:, 1])
    assert abs(float(np.sum(mj.body_mass)) - float(borinot.total_mass())) < 1e-12
    for x, u in zip(X, U):
        d.qpos[:], d.qvel[:] = to_mujoco(x, 2)
        d.ctrl[:] = u
        mujoco.mj_forward(mj, d)
        np.testing.assert_allclose(acceleration_from_mujoco(x, d.qacc, 2), acc(x, u), rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(from_mujoco(d.qpos, d.qvel, 2), x, atol=1e-14)


def test_sagittal_tracked_within_3cm(rail, sagittal, borinot_desc):
    _, xs, _ = sagittal
    res = run_closed_loop(rail, MujocoPlant(borinot_desc, xs[0]), 6.1)
    s = res.summary()
    assert s["pos_rms_m"] <= 0.03, s
    assert s["fallbacks"] == 0
    lb, ub = np.asarray(rail.params.u_lb), np.asarray(rail.params.u_ub)
    assert np.all(res.us >= lb - 1e-12) and np.all(res.us <= ub + 1e-12)  # every applied control


def test_mass_mismatch_and_rotor_lag_still_track(rail, sagittal, borinot_desc):
    _, xs, _ = sagittal
    plant = MujocoPlant(borinot_desc, xs[0], PlantOptions(mass_scale=1.05, rotor_time_constant_s=0.005))
    s = run_closed_loop(rail, plant, 6.1).summary()
    assert s["pos_rms_m"] <= 0.04, s


def test_hover_holds_under_a_force_pulse(rail, sagittal, borinot_desc, borinot):
    m, xs, _ = sagittal
    xs_h, us_h = hover_reference(borinot, m, xs)
    ctrl = bm.rail_mpc(borinot, xs_h, us_h, 0.02, m.u_hover)
    ctrl._compiled = rail._compiled  # same structure and shapes: reuse the compiled tick
    push = Disturbance(start_s=1.0, duration_s=0.5, force_n=(10.0, 0.0, 0.0))
    res = run_closed_loop(ctrl, MujocoPlant(borinot_desc, xs_h[0], PlantOptions(disturbances=(push,))), 4.0)
    err = res.position_error
    during = (res.t >= 1.0) & (res.t < 2.0)
    assert err[during].max() > 0.005, "the push should move the robot"
    assert err.max() < 0.25
    assert err[res.t > 3.5].max() < 0.02  # back at the hover point


def test_solver_failure_falls_back_without_raising(rail, sagittal, borinot_desc):
    _, xs, _ = sagittal

    def corrupt(tick, x):
        return np.full_like(x, np.nan) if tick in (30, 31) else x

    res = run_closed_loop(rail, MujocoPlant(borinot_desc, xs[0]), 1.5, measurement_hook=corrupt)
    assert res.fallback[30] and res.fallback[31] and res.fallback.sum() == 2
    assert np.all(np.isfinite(res.xs)) and np.all(np.isfinite(res.us))
    assert res.summary()["pos_rms_m"] < 0.05


def test_mpc_tick_does_not_retrace(sagittal, borinot):
    m, xs, us = sagittal
    ctrl = bm.rail_mpc(borinot, xs, us, 0.02, m.u_hover)  # jit path, not AOT
    state = ctrl.init(xs[0])
    for k, t in enumerate((0.0, 0.01, 0.02, 0.5)):
        out = ctrl.step(state, xs[int(t / 0.02)] + 1e-3 * k, t)
        state = out.state
    other = ctrl.params.replace(state_w=2 * ctrl.params.state_w, reference=ctrl.params.reference.replace(xs=ctrl.params.reference.xs + 0.01))
    ctrl.params = other  # new weights and reference: data only
    ctrl.step(state, xs[30], 0.6)
    assert ctrl._step._cache_size() == 1


def test_every_loop_of_the_tick_is_one_cpu_kernel(rail):
    """The compiled tick's loops (the FDDP iteration, the node loop of the linearization, the
    backward scan, box-QP, line search, rollouts) are one XLA:CPU kernel each, not op by op
    (tests/test_cpu_kernels.py says why)."""
    from borinot_jax._cpu import loops_run_op_by_op

    text = rail._compiled.as_text()
    assert text.count("xla_cpu_small_call") >= 1
    assert loops_run_op_by_op(text) == []


def test_tracking_controller(rail, sagittal, borinot):
    _, xs, _ = sagittal
    out = rail.step(rail.init(xs[0]), xs[0], 0.0)
    plan = (out.xs, out.us, out.K, jnp.asarray(0.0))
    lb, ub = rail.params.u_lb, rail.params.u_ub
    u = bm.tracking_control(*plan, 0.02, out.xs[0], 0.0, lb, ub)
    np.testing.assert_allclose(u, jnp.clip(out.us[0], lb, ub), atol=1e-12)  # on the plan: feed-forward
    x_pert = out.xs[0].at[9:11].add(jnp.array([0.2, -0.1]))  # joints moved: riccati feedback reacts
    assert float(jnp.abs(bm.tracking_control(*plan, 0.02, x_pert, 0.0, lb, ub) - u).max()) > 1e-3
    pd = bm.tracking_control(*plan, 0.02, out.xs[0].at[7].add(0.1), 0.0, lb, ub, mode="pd", kp=2.0)
    np.testing.assert_allclose(pd[6] - u[6], -0.2, atol=1e-9)  # tau += Kp (q_plan - q)


def test_reference_interpolates_on_the_manifold(sagittal, borinot):
    m, xs, us = sagittal
    ref = bm.Reference(jnp.asarray(xs), jnp.asarray(us), jnp.asarray(0.02), jnp.asarray(0.0), jnp.asarray(m.u_hover))
    np.testing.assert_allclose(bm.state_at(ref, 0.4), xs[20], atol=1e-12)
    mid = bm.state_at(ref, 0.41)
    expect = bd.integrate(xs[20], 0.5 * bd.difference(xs[20], xs[21]))
    np.testing.assert_allclose(mid, expect, atol=1e-12)
    past = np.asarray(bm.state_at(ref, 100.0))
    np.testing.assert_allclose(past[:3], xs[-1, :3], atol=1e-12)
    np.testing.assert_allclose(past[9:], 0.0)  # hover hold: at rest


def test_carrot_mpc_tracks_sagittal(sagittal, borinot_desc):
    m, xs, us = sagittal
    ctrl = bm.carrot_mpc(m, xs, us).compile(xs[0])
    s = run_closed_loop(ctrl, MujocoPlant(borinot_desc, xs[0]), 6.1).summary()
    assert s["pos_rms_m"] <= 0.05 and s["fallbacks"] == 0, s


def test_weighted_mpc_reaches_the_hover_waypoint(borinot, borinot_desc):
    m, _, xs, us = solve_bundled("hover", borinot)
    ctrl = bm.weighted_mpc(m, xs, us).compile(xs[0])
    res = run_closed_loop(ctrl, MujocoPlant(borinot_desc, xs[0]), m.spec.duration_s + 0.5)
    end = res.t > m.spec.duration_s - 0.2
    np.testing.assert_allclose(res.xs[end, :3], np.tile([0.0, 0.0, 1.0], (end.sum(), 1)), atol=0.05)
    assert res.summary()["fallbacks"] == 0


def test_mjx_plant_matches_mujoco_open_loop(borinot_desc, sagittal):
    """The batched plant (MJX) and the single one (C MuJoCo) integrate identically."""
    from mujoco import mjx

    from borinot_jax.sim.batched import from_mujoco_jnp, to_mujoco_jnp

    m, xs, us = sagittal
    mj = build_mujoco(borinot_desc)
    d = mujoco.MjData(mj)
    d.qpos[:], d.qvel[:] = to_mujoco(xs[0], 2)
    controls = np.repeat(us[:30], 10, axis=0)  # 300 steps of the offline controls
    ref = []
    for u in controls:
        d.ctrl[:] = u
        mujoco.mj_step(mj, d)
        ref.append(from_mujoco(d.qpos, d.qvel, 2))
    model = mjx.put_model(mj)
    qpos, qvel = to_mujoco_jnp(jnp.asarray(xs[0]), 2)
    data = mjx.make_data(model).replace(qpos=qpos, qvel=qvel)

    def step(data, u):
        data = mjx.step(model, data.replace(ctrl=u))
        return data, from_mujoco_jnp(data.qpos, data.qvel, 2)

    _, traj = jax.jit(lambda d, u: jax.lax.scan(step, d, u))(data, jnp.asarray(controls))
    np.testing.assert_allclose(traj, np.array(ref), atol=1e-9)


def test_batched_closed_loop_agrees_with_the_mujoco_loop(rail, sagittal, borinot_desc):
    """MJX plants + MPC in one vmapped scan: same tracking as the C MuJoCo loop (to 1 mm;
    discrete line-search decisions may differ between the two compilations of the tick)."""
    from borinot_jax.sim.batched import make_batched_runner

    _, xs, _ = sagittal
    runner = make_batched_runner(rail, borinot_desc, 0.5)
    batch = runner(np.array([1.0, 1.05]), np.zeros((2, 3)), np.zeros((2, 3)))
    single = run_closed_loop(rail, MujocoPlant(borinot_desc, xs[0]), 0.5)
    np.testing.assert_allclose(batch.position[0], single.xs[::10, :3], atol=1e-3)
    assert np.all(batch.position_rms < 0.03) and not batch.fallback.any()
    assert np.abs(batch.position[1] - batch.position[0]).max() > 1e-5  # the heavier plant differs


def test_zero_control_ref_falls_back_to_hover_on_the_first_tick(rail, sagittal, borinot):
    """control_ref="zero" changes the cost's control reference, not the fallback: a failed
    first tick (no previous plan) outputs the hover controls, not zero thrust."""
    m, xs, us = sagittal
    ctrl = bm.rail_mpc(borinot, xs, us, 0.02, m.u_hover, control_ref="zero")
    ctrl._compiled = rail._compiled  # same structure and shapes: reuse the compiled tick
    np.testing.assert_array_equal(ctrl.params.control_ref, 0.0)
    np.testing.assert_array_equal(ctrl.params.reference.u_hover, m.u_hover)
    out = ctrl.step(ctrl.init(xs[0]), np.full_like(xs[0], np.nan), 0.0)  # injected failure, tick 0
    assert bool(out.stats.fallback)
    lb, ub = np.asarray(ctrl.params.u_lb), np.asarray(ctrl.params.u_ub)
    np.testing.assert_array_equal(out.u0, np.clip(m.u_hover, lb, ub))
    assert np.all(np.asarray(out.u0[:6]) > 1.0)  # hover thrusts [N]


def test_controller_kinds_and_default_weights():
    assert bm.KINDS == ("rail", "weighted", "carrot", "task") and tuple(bm.ControllerKind) == bm.KINDS
    assert bm.MPCConfig("carrot").kind is bm.ControllerKind.CARROT
    with pytest.raises(ValueError, match="controller kind"):
        bm.MPCConfig("rails")
    borinot_w = (1000.0,) * 3 + (500.0,) * 3 + (50.0,) * 2 + (50.0,) * 3 + (20.0,) * 3 + (2.0,) * 2  # former constant
    np.testing.assert_array_equal(bm.rail_state_weights(2), borinot_w)
    assert bm.rail_state_weights(0).shape == (12,) and bm.rail_state_weights(5).shape == (22,)
    np.testing.assert_array_equal(bm.rail_state_weights(1, joints=7.0)[6], 7.0)


def limbed_platform(n_joints: int = 4):
    """The bare Borinot platform with a hanging n-joint limb (RY, RX, PZ, RY, ...): a robot
    with another number and mix of joints that can hover."""
    import pinocchio as pin

    base = bd.load_description("borinot_platform")
    model = pin.Model(base.pin_model)
    makers = (pin.JointModelRY, pin.JointModelRX, pin.JointModelPZ, pin.JointModelRY)
    parent = 1
    for k in range(n_joints):
        offset = pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.05 if k == 0 else -0.2]))
        jid = model.addJoint(parent, makers[k % len(makers)](), offset, f"limb_j{k}")
        link = pin.Inertia(0.08, np.array([0.0, 0.0, -0.1]), 1e-4 * np.eye(3))
        model.appendBodyToJoint(jid, link, pin.SE3.Identity())
        model.addBodyFrame(f"limb_l{k}", jid, pin.SE3.Identity(), model.addJointFrame(jid, -1))
        parent = jid
    bounds = np.tile([-5.0, 5.0], (n_joints, 1))
    return bd.description_from_pinocchio(model, base.rotors, torque_bounds=bounds, name="limbed")


@pytest.mark.parametrize("robot", ["borinot_platform", "limbed"])
def test_rail_mpc_on_other_robots(robot):
    """Rail-MPC with default weights on a robot without joints and on one with 4 joints:
    from 3 cm below a hover reference, 30 ticks (our dynamics as the plant) stay finite,
    within the bounds, and close most of the gap."""
    model = bd.load_robot("borinot_platform") if robot == "borinot_platform" else bd.build_model(limbed_platform())
    x0 = bd.zero_state(model.nj)
    u_hover = np.asarray(bd.hover_controls(model, x0))
    M = 60
    ctrl = bm.rail_mpc(model, np.tile(x0, (M + 1, 1)), np.tile(u_hover, (M, 1)), 0.02, u_hover, horizon=10)
    np.testing.assert_array_equal(ctrl.params.state_w, bm.rail_state_weights(model.nj))
    plant = jax.jit(lambda x, u: jax.lax.fori_loop(0, 10, lambda i, x: bd.euler_step(model, x, u, 1e-3), x))  # 10 ms
    lb, ub = np.asarray(model.u_lb), np.asarray(model.u_ub)
    x = x0.at[2].add(-0.03)
    state = ctrl.init(x)
    for k in range(30):
        out = ctrl.step(state, x, 0.01 * k)
        state = out.state
        u = np.asarray(out.u0)
        assert np.all(np.isfinite(u)) and np.all(np.isfinite(np.asarray(out.xs))) and not bool(out.stats.fallback)
        assert np.all(u >= lb) and np.all(u <= ub)
        x = plant(x, out.u0)
    err = np.asarray(x - x0)
    nq = model.nq
    assert np.linalg.norm(err[:3]) < 0.01, err  # from 3 cm
    assert np.abs(err[3:nq]).max() < 0.02, err  # level, limb at its reference
    assert np.abs(err[nq:]).max() < 0.05, err  # nearly at rest


# ---------------------------------------------------------------------------------------
# Task-in-the-loop MPC (borinot_jax/mpc/task.py)
# ---------------------------------------------------------------------------------------


def test_task_coverage_slides_a_one_node_task_between_nodes_and_the_ramp_grows_smoothly():
    from borinot_jax.mpc.task import task_coverage, task_ramp

    dt = 0.02
    start, end = jnp.array([2.0, 3.0]), jnp.array([2.02, 3.5])  # a one-node gate, a 0.5 s hold
    on_node = task_coverage(1.9 + dt * jnp.arange(36), dt, start, end)
    np.testing.assert_allclose(on_node[:, 0], (np.arange(36) == 5).astype(float), atol=1e-12)
    between = task_coverage(1.91 + dt * jnp.arange(36), dt, start, end)  # the gate halfway between two nodes
    np.testing.assert_allclose(between[4:6, 0], [0.5, 0.5], atol=1e-9)
    assert float(between[:, 0].sum()) == pytest.approx(1.0)
    assert float(task_coverage(2.99 + dt * jnp.arange(60), dt, start, end)[:, 1].sum()) == pytest.approx(25.0)
    r = np.array([task_ramp(t, 0.7, start, 0.3)[1] for t in np.linspace(2.0, 3.0, 101)])
    assert r[0] == 0.0 and r[-1] == 1.0 and np.all(np.diff(r) >= -1e-15)
    assert float(task_ramp(2.45, 0.7, start, 0.3)[1]) == pytest.approx(0.5)  # halfway through the ramp


@pytest.fixture(scope="module")
def ee_hold(borinot):
    m, sol, xs, us = solve_bundled("ee_hold", borinot)
    assert int(sol.status) == 0
    return m, xs, us


def test_task_mpc_puts_the_missions_task_terms_where_the_task_is_and_is_rail_elsewhere(ee_hold, borinot):
    m, xs, us = ee_hold
    task = bm.task_mpc(m, xs, us)
    rail = bm.rail_mpc(borinot, xs, us, 0.02, m.u_hover)
    cfg, p = task.config, task.params
    names = task.template.cost.residual.names
    assert names[:2] == ("track", "reg_control") and "frame_translation@flying_arm_2__ee#0" in names
    assert not any(n.startswith(("state#", "control#", "joint_position#0")) for n in names[2:])  # defaults are not tasks
    sl = task.template.cost.residual.slices(borinot)

    def data(t):
        times = bm.tick.node_times(cfg, t)
        return p.node_data(cfg, times, bm.resample(p.reference, times)), times

    # before the hold enters the horizon: exactly Rail's cost, every task weight 0
    (run, term), _ = data(0.3)
    (rail_run, rail_term) = rail.params.node_data(rail.config, bm.tick.node_times(cfg, 0.3),
                                                  bm.resample(rail.params.reference, bm.tick.node_times(cfg, 0.3)))
    nr = rail_run.weights.shape[1]
    np.testing.assert_allclose(run.weights[:, :nr], rail_run.weights, atol=1e-12)
    np.testing.assert_allclose(run.weights[:, nr:], 0.0)
    np.testing.assert_allclose(run.refs["track"], rail_run.refs["track"], atol=1e-12)
    # the hold (1.2-1.7 s) fully ramped in at t = 1.0: the mission's weights on hold nodes only
    (run, term), times = data(1.0)
    in_hold = (np.asarray(times[:-1]) >= 1.2 - 1e-9) & (np.asarray(times[:-1]) < 1.7 - 1e-9)
    ee = np.asarray(run.weights[:, sl["frame_translation@flying_arm_2__ee#0"]])
    np.testing.assert_allclose(ee[in_hold], 5000.0, rtol=1e-12)
    np.testing.assert_allclose(ee[~in_hold], 0.0)
    np.testing.assert_allclose(run.refs["frame_translation@flying_arm_2__ee#0"][in_hold], np.tile([0.8, -0.0593, 0.4], (in_hold.sum(), 1)))
    joints = np.asarray(run.weights[:, sl["track"]][:, 6:8])  # tangent: position 3, orientation 3, joints 2
    np.testing.assert_allclose(joints[in_hold], 0.0, atol=1e-9)
    np.testing.assert_allclose(joints[~in_hold], np.asarray(rail_run.weights[:, 6:8])[~in_hold])
    # halfway through the ramp, half the weight
    (run, _), times = data(1.2 - 0.7 + 0.15)
    ee = np.asarray(run.weights[:, sl["frame_translation@flying_arm_2__ee#0"]])
    assert ee.max() == pytest.approx(2500.0)


def test_task_mpc_data_changes_do_not_retrace_and_bad_options_are_refused(ee_hold):
    m, xs, us = ee_hold
    ctrl = bm.task_mpc(m, xs, us, horizon=10)
    state = ctrl.init(xs[0])
    out = ctrl.step(state, xs[0], 0.0)
    ctrl.params = ctrl.params.replace(ramp_s=ctrl.params.ramp_s * 2, task_w=3 * ctrl.params.task_w)
    ctrl.step(out.state, xs[50], 1.0)
    assert ctrl._step._cache_size() == 1
    with pytest.raises(ValueError, match="ramp_s"):
        bm.task_mpc(m, xs, us, ramp_s=0.0)
    with pytest.raises(ValueError, match="tangent groups"):
        bm.task_mpc(m, xs, us, track_in_task={"elbow": 0.0})


def test_task_integral_shifts_the_held_frames_reference_by_the_integrated_error_and_resets(ee_hold, borinot):
    """Integral action (mpc/task.task_integral): inside the hold, z += gain * elapsed * e with e
    the measured EE error, clipped at the limit; the hold's reference is shifted by -z (the
    hover stage's is not); outside a task z is 0; a non-finite measurement integrates nothing."""
    from borinot_jax.dynamics import frame_placement

    m, xs, us = ee_hold
    slot = "frame_translation@flying_arm_2__ee#0"
    ctrl = bm.task_mpc(m, xs, us, horizon=5, integral_gain=40.0, integral_limit=0.01)
    p, tpl = ctrl.params, ctrl.template
    target = np.array([0.8, -0.0593, 0.4])
    x = np.asarray(xs[65]).copy()
    x[2] += 0.002  # the base (and the EE) 2 mm high
    ee = frame_placement(borinot, jnp.asarray(x[:borinot.nq]), borinot.frame_id("flying_arm_2__ee"))[1]
    e = np.asarray(ee) - target
    step = jax.jit(lambda mem, x, t, elapsed: p.observe(tpl, mem, x, t, elapsed))
    obs = lambda mem, x, t, elapsed: step(mem, jnp.asarray(x), jnp.asarray(t), jnp.asarray(elapsed))  # noqa: E731
    mem = p.init_memory(tpl)
    np.testing.assert_array_equal(mem[0][slot], 0.0)
    _, mem = obs(mem, x, 1.30, 0.0)  # entering the hold: the stage is noted, nothing integrated yet
    assert int(mem[1]) == 0
    q, mem = obs(mem, x, 1.31, 0.01)
    np.testing.assert_allclose(mem[0][slot], 40.0 * 0.01 * e, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(q.task_refs[slot][0], target - 0.4 * e, rtol=1e-9)
    np.testing.assert_array_equal(q.task_refs[slot][1], p.task_refs[slot][1])  # the hover stage's reference
    q, same = obs(mem, np.full_like(x, np.nan), 1.32, 0.01)  # a non-finite measurement
    np.testing.assert_array_equal(same[0][slot], mem[0][slot])
    for k in range(20):  # anti-windup: |z| <= limit per component
        q, mem = obs(mem, x, 1.32 + 0.01 * k, 0.01)
    np.testing.assert_allclose(np.abs(mem[0][slot]), np.minimum(40.0 * 0.21 * np.abs(e), 0.01), rtol=1e-9)
    q, mem = obs(mem, x, 1.8, 0.01)  # after the hold: reset, reference as the mission's
    assert int(mem[1]) == -1
    np.testing.assert_array_equal(mem[0][slot], 0.0)
    np.testing.assert_array_equal(q.task_refs[slot], p.task_refs[slot])
    with pytest.raises(ValueError, match="integral_limit"):
        bm.task_mpc(m, xs, us, integral_limit=0.0)


def test_task_mpc_holds_the_end_effector_under_mismatch_where_rail_cannot(borinot, borinot_desc):
    """ee_hold, RK4 plan and horizon, +5 % mass and 5 ms rotor lag, 1 iteration per tick: the
    task in the loop holds the end effector to well under a centimetre RMS while the base stays
    on the plan (benchmarks/paper_e3_task.py measures Rail at several centimetres in the same
    setup), and its integral action on the EE error (the default) beats none by > 10 %."""
    import dataclasses

    from borinot_jax import missions, solvers
    from borinot_jax.analysis import frame_translation_errors

    spec = dataclasses.replace(missions.load_mission("ee_hold"), integrator="rk4")
    m = missions.compile_mission(spec, borinot)
    sol = solvers.solve(m.problem, missions.make_solver(spec), m.xs_init, m.us_init)
    assert int(sol.status) == 0
    xs, us = m.trim(sol.xs, sol.us)
    ctrl = bm.task_mpc(m, xs, us).compile(xs[0])
    assert ctrl.config.integrator == "rk4" and float(ctrl.params.integral_gain) > 0  # integral action on by default

    def run():
        plant = MujocoPlant(borinot_desc, xs[0], PlantOptions(mass_scale=1.05, rotor_time_constant_s=0.005))
        res = run_closed_loop(ctrl, plant, spec.duration_s + 0.5)
        return res.summary(), frame_translation_errors(m, res.t, res.xs)

    s, (ee_rms, ee_max) = run()
    assert ee_rms < 0.0072 and ee_max < 0.02, (ee_rms, ee_max)  # measured 0.64 / 1.57 cm (0.78 / 1.58 without)
    assert s["pos_rms_m"] < 0.03 and s["fallbacks"] == 0, s
    ctrl.params = ctrl.params.replace(integral_gain=0.0 * ctrl.params.integral_gain)  # data: no recompile
    _, (ee_rms_p, _) = run()
    assert ee_rms < 0.9 * ee_rms_p, (ee_rms, ee_rms_p)  # the integral action removes part of the offset


def test_a_weak_rotor_and_scaled_inertia_change_the_plant_as_declared(borinot_desc):
    """rotor_efficiency scales what a rotor makes of its command (thrust and drag moment):
    the plant with rotor 3 at 80 % responds to its command like the nominal plant to 0.8 of
    it; inertia_scale scales the rotational inertias only."""
    x0 = np.asarray(bd.zero_state(2))
    u = np.array([4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 0.3, -0.2])
    weak = MujocoPlant(borinot_desc, x0, PlantOptions(rotor_efficiency=(1, 1, 0.8, 1, 1, 1)))
    nominal = MujocoPlant(borinot_desc, x0)
    applied = weak.step(u)
    np.testing.assert_allclose(applied, u)  # the log keeps the command
    nominal.step(u * np.array([1, 1, 0.8, 1, 1, 1, 1, 1]))
    np.testing.assert_allclose(weak.state(), nominal.state(), atol=1e-15)
    assert np.abs(weak.state() - _after_one_step(borinot_desc, x0, u)).max() > 1e-9  # and differs from the full command's
    heavy = MujocoPlant(borinot_desc, x0, PlantOptions(inertia_scale=1.2))
    np.testing.assert_allclose(heavy.model.body_mass, nominal.model.body_mass)
    np.testing.assert_allclose(heavy.model.body_inertia, 1.2 * nominal.model.body_inertia, rtol=1e-12)
    with pytest.raises(ValueError, match="one per rotor"):
        MujocoPlant(borinot_desc, x0, PlantOptions(rotor_efficiency=(1.0, 0.8)))


def _after_one_step(desc, x0, u):
    plant = MujocoPlant(desc, x0)
    plant.step(u)
    return plant.state()


def test_task_mpc_of_a_mission_without_tasks_is_a_rail_mpc(borinot, tmp_path):
    from borinot_jax import missions

    path = tmp_path / "glide.yaml"
    path.write_text("name: glide\nrobot: borinot\ndt_s: 0.02\ninitial_state: {}\n"
                    "defaults:\n  reg_state: {kind: state, weight: 0.1, ref: initial}\n"
                    "  reg_control: {kind: control, weight: 0.1, ref: hover}\n"
                    "stages:\n  - {name: glide, duration_s: 0.4, kind: navigation}\n")
    m = missions.compile_mission(missions.load_mission(path), borinot)
    xs, us = m.trim(m.xs_init, m.us_init)
    task = bm.task_mpc(m, xs, us, horizon=10)
    rail = bm.rail_mpc(borinot, xs, us, 0.02, m.u_hover, horizon=10)
    assert task.template.cost.residual.names == ("track", "reg_control")
    times = bm.tick.node_times(task.config, 0.1)
    (run, term) = task.params.node_data(task.config, times, bm.resample(task.params.reference, times))
    (rrun, rterm) = rail.params.node_data(rail.config, times, bm.resample(rail.params.reference, times))
    np.testing.assert_allclose(run.weights, rrun.weights, atol=1e-12)
    np.testing.assert_allclose(term.weights, rterm.weights, atol=1e-12)
