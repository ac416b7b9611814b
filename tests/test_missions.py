"""Missions: every bundled mission solves; bench_sagittal equals Crocoddyl's independently
built problem; bad files give clear errors; residual Jacobians; trajectory files."""

import json
import textwrap

import crocoddyl
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from borinot_jax import dynamics as bd
from borinot_jax import missions
from borinot_jax._validate import ConfigError
from borinot_jax.costs import KINDS, make_residual

from .crocoddyl_reference import bench_sagittal
from .helpers import CONTACT_MISSIONS, SolvedMissions, check_bundled_solution, random_states


@pytest.fixture(scope="module")
def specs():
    return {name: missions.load_mission(name) for name in missions.bundled_missions()}


@pytest.fixture(scope="module")
def solved(borinot):
    return SolvedMissions(borinot)


@pytest.mark.parametrize("name", sorted(set(missions.bundled_missions()) - CONTACT_MISSIONS))
def test_bundled_mission_solves(solved, name):
    """Every bundled mission without contacts (those: test_contact_missions.py, test_e4_jump_missions.py)."""
    check_bundled_solution(*solved[name])


def test_waypoints_are_reached(solved):
    for name, target in (("sagittal_2.0", (5, 0, 0)), ("coronal_2.0", (0, 5, 0)), ("hover", (0, 0, 1))):
        m, sol = solved[name]
        xs, _ = m.trim(sol.xs, sol.us)
        stage = [s.name for s in m.spec.stages].index("hold_waypoint" if name != "hover" else "hover")
        k = sum(s.nodes for s in m.spec.stages[:stage]) + m.spec.stages[stage].nodes // 2
        np.testing.assert_allclose(xs[k, :3], target, atol=0.05)
    m, sol = solved["ee_hold"]
    xs, _ = m.trim(sol.xs, sol.us)
    ee = m.model.frame_id("flying_arm_2__ee")
    k0 = m.spec.stages[0].nodes
    p_ee = np.stack([np.asarray(bd.frame_placement(m.model, jnp.asarray(x[:9]), ee)[1]) for x in xs[k0 : k0 + 25]])
    np.testing.assert_allclose(p_ee, np.tile([0.8, -0.0593, 0.4], (25, 1)), atol=0.03)


def test_bench_sagittal_yaml_equals_crocoddyl(solved, borinot_desc):
    """The YAML mission against Crocoddyl's problem built independently (reference module)."""
    m, sol = solved["bench_sagittal"]
    cp, cxs, cus = bench_sagittal.crocoddyl_problem(borinot_desc, m.u_hover)
    croc = crocoddyl.SolverBoxFDDP(cp)
    assert croc.solve(cxs, cus, 200, False)
    assert abs(float(sol.cost) - croc.cost) <= 1e-5 * croc.cost
    xs, us = m.trim(sol.xs, sol.us)
    # the same problem: our solution priced by Crocoddyl's model is our cost
    assert cp.calc([np.asarray(x, float) for x in xs], [np.asarray(u, float) for u in us]) == pytest.approx(
        float(sol.cost), rel=1e-9)
    # two points within th_stop of one optimum: the default gain rule parts from Crocoddyl's
    # path where thrusts touch their bounds (measured 1.35e-3 apart; within 1e-5 with bound_feedback="keep",
    # tests/test_solver_borinot.py)
    assert np.max(np.abs(np.array(croc.us) - us)) < 1e-2


def test_padding_and_extra_slots_do_not_change_the_optimum(solved, specs, borinot):
    m, sol = solved["sagittal_1.6"]
    plain = missions.compile_mission(specs["sagittal_1.6"], borinot, bucket=1)
    assert plain.problem.horizon == 215 and m.problem.horizon == 256
    from borinot_jax.problem import total_cost

    xs, us = m.trim(sol.xs, sol.us)
    np.testing.assert_allclose(float(total_cost(plain.problem, xs, us)), float(sol.cost), rtol=1e-12)


# -- bad mission files -----------------------------------------------------------------------

GOOD = """
name: test
robot: borinot
dt_s: 0.02
initial_state:
  base_position_m: [0, 0, 1]
  base_orientation_rpy_deg: [0, 0, 90]
  joints_rad: {flying_arm_2__j_bl_link1: 0.2}
defaults:
  reg_state: {kind: state, weight: 0.1, ref: initial}
  reg_control: {kind: control, weight: 0.01, ref: hover}
stages:
  - {name: go, duration_s: 1.0}
  - name: hold
    duration_s: 0.5
    kind: task
    costs:
      base: {kind: frame_placement, frame: borinot__base_link, weight: 100, position_m: [1, 0, 1]}
"""


def write(tmp_path, text):
    f = tmp_path / "mission.yaml"
    f.write_text(textwrap.dedent(text))
    return f


def test_good_mission_file(tmp_path):
    spec = missions.load_mission(write(tmp_path, GOOD))
    assert spec.n_nodes == 75 and spec.stages[1].kind == "task"
    np.testing.assert_allclose(spec.x0[:3], [0, 0, 1])
    np.testing.assert_allclose(spec.x0[3:7], [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)], atol=1e-12)
    assert spec.x0[7] == 0.2
    assert [t.name for t in spec.terminal] == ["reg_state", "base"]  # control terms dropped


BAD = [
    ("unknown top-level key", GOOD + "horizon: 3\n", "horizon", "unknown key"),
    ("duration not a multiple of dt", GOOD.replace("duration_s: 1.0", "duration_s: 1.01"), "stages[0].duration_s", "multiple of dt_s"),
    ("unknown frame", GOOD.replace("frame: borinot__base_link", "frame: gripper"), "stages[1].costs.base.frame", "unknown frame"),
    ("unknown joint", GOOD.replace("flying_arm_2__j_bl_link1: 0.2", "elbow: 0.2"), "initial_state.joints_rad.elbow", "unknown joint"),
    ("wrong vector length", GOOD.replace("base_position_m: [0, 0, 1]", "base_position_m: [0, 1]"), "initial_state.base_position_m", "expected 3 numbers"),
    ("unknown cost kind", GOOD.replace("kind: state", "kind: stat"), "defaults.reg_state.kind", "expected one of"),
    ("negative weight", GOOD.replace("weight: 0.1", "weight: -0.1"), "defaults.reg_state.weight", ">= 0"),
    ("unknown term key", GOOD.replace("position_m: [1, 0, 1]", "positon_m: [1, 0, 1]"), "stages[1].costs.base.positon_m", "unknown key"),
    ("rpy and quaternion", GOOD.replace("base_orientation_rpy_deg: [0, 0, 90]", "base_orientation_rpy_deg: [0, 0, 90]\n  base_orientation_quat_xyzw: [0, 0, 0, 1]"),
     "initial_state", "either"),
    ("non-unit quaternion", GOOD.replace("base_orientation_rpy_deg: [0, 0, 90]", "base_orientation_quat_xyzw: [0, 0, 0, 2]"),
     "initial_state.base_orientation_quat_xyzw", "unit quaternion"),
    ("unknown robot", GOOD.replace("robot: borinot", "robot: borinotx"), "robot", "unknown robot"),
    ("duplicate stage", GOOD.replace("name: hold", "name: go"), "stages[1].name", "duplicate"),
    ("barrier on a frame term", GOOD.replace("weight: 100,", "weight: 100, activation: barrier,"), "stages[1].costs.base.activation", "barrier"),
    ("removing an unknown default", GOOD + "  - {name: end, duration_s: 0.2, costs: {nothing: null}}\n", "stages[2].costs.nothing", "no default"),
    ("bad integrator", GOOD.replace("dt_s: 0.02", "dt_s: 0.02\nintegrator: rk5"), "integrator", "expected one of"),
    ("zero dt", GOOD.replace("dt_s: 0.02", "dt_s: 0"), "dt_s", "positive"),
    ("stages not a list", GOOD.split("stages:")[0] + "stages: {go: 1}\n", "stages", "expected a list"),
    ("override changes the kind", GOOD + "  - {name: end, duration_s: 0.2, costs: {reg_state: {kind: control}}}\n",
     "stages[2].costs.reg_state", "cannot change the kind"),
    ("unknown contact in a stage", GOOD.replace("kind: task", "kind: task\n    contacts: [tip]"), "stages[1].contacts[0]",
     "unknown contact 'tip'"),
    ("contact on an unknown frame", GOOD + "contacts:\n  tip: {frame: flying_arm_2__ef}\n", "contacts.tip.frame",
     "did you mean"),
    ("unknown contact type", GOOD + "contacts:\n  tip: {frame: flying_arm_2__ee, type: line}\n", "contacts.tip.type",
     "expected one of"),
    ("orientation of a point contact", GOOD + "contacts:\n  tip: {frame: flying_arm_2__ee, orientation_rpy_deg: [0, 0, 0]}\n",
     "contacts.tip.orientation_rpy_deg", "placement contact"),
    ("negative Baumgarte gain", GOOD + "contacts:\n  tip: {frame: flying_arm_2__ee, baumgarte_gains: [-1, 20]}\n",
     "contacts.tip.baumgarte_gains", ">= 0"),
    ("restitution above 1", GOOD + "impact_restitution: 1.5\n", "impact_restitution", "1"),
    ("free axes of local axes", GOOD + "contacts:\n  rail: {frame: borinot__base_link, axes: local, free_axes: [z]}\n",
     "contacts.rail.free_axes", "need 'axes: world'"),
    ("an unknown free axis", GOOD + "contacts:\n  rail: {frame: borinot__base_link, type: placement, free_axes: [w]}\n",
     "contacts.rail.free_axes[0]", "expected one of"),
    ("a point contact free everywhere", GOOD + "contacts:\n  tip: {frame: flying_arm_2__ee, free_axes: [x, y, z]}\n",
     "contacts.tip.free_axes", "holds nothing"),
    ("two contacts on one frame", GOOD + "contacts:\n  a: {frame: flying_arm_2__ee}\n  b: {frame: flying_arm_2__ee}\n",
     "contacts.b.frame", "one contact per frame"),
    ("stage thrust above the robot's", GOOD.replace("kind: task", "kind: task\n    thrust_bounds_n: [0, 17]"),
     "stages[1].thrust_bounds_n", "within the robot's"),
    ("stage thrust reversed", GOOD.replace("kind: task", "kind: task\n    thrust_bounds_n: [8, 4]"),
     "stages[1].thrust_bounds_n", "lo <= hi"),
    ("contact force without a contact", GOOD.replace("base: {kind: frame_placement", "push: {kind: contact_force, weight: 1}\n      base: {kind: frame_placement"),
     "stages[1].costs.push", "needs a 'contact'"),
    ("contact force on an unknown contact", GOOD.replace("base: {kind: frame_placement", "push: {kind: contact_force, contact: tap, weight: 1}\n      base: {kind: frame_placement")
     + "contacts:\n  tip: {frame: flying_arm_2__ee}\n", "stages[1].costs.push.contact", "did you mean"),
    ("a moment on a point contact", GOOD.replace("base: {kind: frame_placement", "push: {kind: contact_force, contact: tip, weight: 1, moment_nm: [0, 0, 1]}\n      base: {kind: frame_placement")
     + "contacts:\n  tip: {frame: flying_arm_2__ee}\n", "stages[1].costs.push", "only for a placement"),
    ("a friction cone without mu", GOOD.replace("base: {kind: frame_placement", "cone: {kind: friction_cone, contact: tip, weight: 1}\n      base: {kind: frame_placement")
     + "contacts:\n  tip: {frame: flying_arm_2__ee}\n", "stages[1].costs.cone", "friction_coefficient"),
]


@pytest.mark.parametrize("case,text,path,message", BAD, ids=[c[0] for c in BAD])
def test_bad_mission_files(tmp_path, case, text, path, message):
    f = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        missions.load_mission(f)
    assert err.value.path == path, str(err.value)
    assert message in err.value.message, str(err.value)
    assert str(f) in str(err.value)


def test_stage_thrust_bounds_and_a_rail_are_data_of_the_compiled_problem(tmp_path):
    """A stage's thrust bounds become its nodes' control bounds (and clip the warm start); a
    rail is a placement contact whose translation row along the rail is released."""
    text = GOOD.replace("kind: task", "kind: task\n    thrust_bounds_n: [5, 5]\n    contacts: [rail]")
    text += "contacts:\n  rail: {frame: borinot__base_link, type: placement, axes: world, free_axes: [z]}\n"
    m = missions.compile_mission(missions.load_mission(write(tmp_path, text)), bucket=1)
    k0, k1 = m.spec.stages[0].nodes, m.spec.stages[0].nodes + m.spec.stages[1].nodes
    lb, ub = np.asarray(m.problem.u_lb), np.asarray(m.problem.u_ub)
    assert np.all(lb[k0:k1, :6] == 5.0) and np.all(ub[k0:k1, :6] == 5.0)
    assert np.all(lb[:k0, :6] == 0.0) and np.all(ub[:k0, :6] == 16.1) and np.all(ub[:, 6:] == 2.5)
    assert np.all(np.asarray(m.us_init)[k0:k1, :6] == 5.0)
    active = np.asarray(m.problem.modes.state.active)
    np.testing.assert_array_equal(active[k0], [1, 1, 0, 1, 1, 1])  # z free: the rail
    assert not active[:k0].any()


def test_every_contact_term_of_a_node_sees_the_node_contact_state(tmp_path, borinot):
    """A friction cone on a stage where the (earlier-slotted) contact-force term is off still
    prices the node's forces: every contact slot carries the node's state (the stack computes
    the forces once, from the first such slot's)."""
    from borinot_jax.dynamics import contact as bc

    text = GOOD.replace("kind: task", "kind: task\n    contacts: [tip]").replace(
        "  - {name: go, duration_s: 1.0}",
        "  - name: go\n    duration_s: 1.0\n    contacts: [tip]\n    costs:\n"
        "      cone: {kind: friction_cone, contact: tip, weight: 10, friction_coefficient: 0.5}")
    text = text.replace("      base: {kind: frame_placement", "      push: {kind: contact_force, contact: tip, weight: 1, force_n: [0, 0, 2]}\n"
                        "      cone: {kind: friction_cone, contact: tip, weight: 10, friction_coefficient: 0.5}\n"
                        "      base: {kind: frame_placement")
    text += "contacts:\n  tip: {frame: flying_arm_2__ee, baumgarte_gains: [10, 5]}\n"
    m = missions.compile_mission(missions.load_mission(write(tmp_path, text)), borinot, bucket=1)
    p, k = m.problem, 3  # a node of 'go': the cone on, the force term off
    refs = jax.tree_util.tree_map(lambda a: a[k], p.cost.running.refs)
    x, u = m.xs_init[k], m.us_init[k] + 0.3
    r = np.asarray(p.cost.residual(borinot, x, u, refs))
    state = jax.tree_util.tree_map(lambda a: a[k], p.modes.state)
    f = np.asarray(bc.contact_forces(borinot, p.dynamics.contacts, state, x, u))
    assert np.abs(f).max() > 0.1
    sl = p.cost.residual.slices(borinot)
    cone = next(n for n in sl if n.startswith("friction_cone"))
    force = next(n for n in sl if n.startswith("contact_force"))
    assert float(p.cost.running.weights[k][sl[force]].max()) == 0.0 and float(p.cost.running.weights[k][sl[cone]].max()) > 0
    np.testing.assert_allclose(r[sl[cone]][-1], f[2], atol=1e-12)  # the normal row: f_z


def test_unknown_mission_name():
    with pytest.raises(ConfigError, match="no bundled mission or file named 'nope'"):
        missions.load_mission("nope")


# -- residual Jacobians against finite differences ------------------------------------------

def _residual_cases(model):
    base, ee, l1 = (model.frame_id(n) for n in ("borinot__base_link", "flying_arm_2__ee", "flying_arm_2__link1"))
    quat = np.array([0.1, -0.2, 0.3, 0.9])
    quat /= np.linalg.norm(quat)
    x_ref = np.asarray(bd.zero_state(model.nj)).copy()
    x_ref[:3] = [0.3, -0.1, 0.2]
    x_ref[3:7] = quat
    cases = [(make_residual("state"), x_ref), (make_residual("control"), np.linspace(1, 2, model.nu)),
             (make_residual("com_position"), np.array([0.1, 0.2, 0.3])), (make_residual("joint_position"), np.array([0.1, -0.2])),
             (make_residual("joint_velocity"), np.array([0.3, 0.1])),
             (make_residual("centroidal_momentum"), np.array([0.2, -0.1, 0.3, 0.05, -0.02, 0.01]))]
    for f in (base, ee, l1):
        cases += [(make_residual("frame_placement", f), np.concatenate([[0.2, 0.1, -0.3], quat])),
                  (make_residual("frame_translation", f), np.array([0.2, 0.1, -0.3])),
                  (make_residual("frame_rotation", f), quat), (make_residual("frame_velocity", f), np.arange(6.0) / 6),
                  (make_residual("frame_velocity_world", f), np.arange(6.0) / 3)]
    # the contact kinds: a held point contact (world axes, Baumgarte gains) and a placement
    from borinot_jax.costs.residuals.contact import surface_rotation
    from borinot_jax.dynamics import contact as bc

    for ctype, axes, own in (("point", "world", np.array([-3.0, 0.5, 1.0])), ("placement", "local", np.arange(6.0) - 2)):
        contacts = bc.ContactModel.of(model, ("flying_arm_2__ee", ctype, axes))
        state = jax.tree_util.tree_map(np.asarray, bc.contact_state(contacts, True, position=[0.3, -0.05, -0.3],
                                                                   gains=(15.0, 4.0)))
        force, cone = (make_residual(k, ee, contacts) for k in ("contact_force", "friction_cone"))
        cases += [(force, force.with_contact_state(own, state)),
                  (cone, cone.with_contact_state(np.r_[0.6, surface_rotation([-1.0, 0.1, 0.2]).ravel()], state))]
    return cases


def test_residual_jacobians_match_finite_differences(borinot_desc, borinot):
    X = random_states(borinot_desc.pin_model, 3, seed=70)
    u = jnp.asarray(np.linspace(3, 6, 8))
    eps = 1e-6
    cases = _residual_cases(borinot)
    assert {r.kind for r, _ in cases} == set(KINDS), "every registered residual kind needs a case here"
    for res, ref in cases:
        ref = jnp.asarray(ref)
        jac = jax.jit(lambda x, u, res=res, ref=ref: res.jacobians(borinot, x, u, ref))
        val = jax.jit(lambda x, u, res=res, ref=ref: res(borinot, x, u, ref))
        for x in X:
            x = jnp.asarray(x)
            r, Rx, Ru = jac(x, u)
            np.testing.assert_allclose(r, val(x, u), atol=1e-12)
            Rx_fd = np.stack([(val(bd.integrate(x, e), u) - val(bd.integrate(x, -e), u)) / (2 * eps) for e in np.eye(16) * eps], 1)
            Ru_fd = np.stack([(val(x, u + e) - val(x, u - e)) / (2 * eps) for e in np.eye(8) * eps], 1)
            np.testing.assert_allclose(Rx, Rx_fd, atol=1e-6, err_msg=f"{res}")
            np.testing.assert_allclose(Ru, Ru_fd, atol=1e-6, err_msg=f"{res}")


# -- trajectory files -------------------------------------------------------------------------

def test_trajectory_file_round_trips(solved, tmp_path):
    from borinot_jax.trajectory import load_trajectory, save_trajectory, solution_metadata

    m, sol = solved["hover"]
    xs, us = m.trim(sol.xs, sol.us)
    path = save_trajectory(tmp_path / "traj.npz", xs, us, m.spec.dt, t=m.times, K=np.asarray(sol.K)[: m.n_nodes],
                           metadata={**solution_metadata(m, sol), "note": "test"})
    back = load_trajectory(path)
    np.testing.assert_array_equal(back.xs, xs)
    np.testing.assert_array_equal(back.us, us)
    np.testing.assert_allclose(back.t, np.arange(m.n_nodes + 1) * 0.02)
    assert back.dt == 0.02 and back.K.shape == (m.n_nodes, 8, 16)
    meta = back.metadata
    assert meta["mission"] == "hover" and meta["status"] == "CONVERGED" and meta["note"] == "test"
    assert meta["joint_names"] == list(m.model.joint_names)
    assert [(name, kind) for name, _, _, kind in meta["stages"]] == [("climb", "navigation"), ("hover", "task")]
    np.testing.assert_allclose([[t0, t1] for _, t0, t1, _ in meta["stages"]], [[0.0, 1.5], [1.5, 2.5]], atol=1e-12)
    json.dumps(meta)


def test_tail_missions_reproduce_the_papers_tail_claims(solved):
    """E1/E2 with thrust priced 100x joint torque (benchmarks/paper_tail_sweep.py): the tail's
    joint 1 saturates at 2.5 N m within the first 5 % of the 2.0 s run, longer when faster;
    the sagittal manoeuvre tilts faster than the coronal one with less propeller torque, and
    the coronal tail stays (nearly) still. The bundled default weights do none of the first
    three (the control check: the same measures on sagittal_2.0 fail)."""
    from borinot_jax import analysis

    def measures(name):
        m, sol = solved[name]
        xs, us = m.trim(sol.xs, sol.us)
        a = analysis.analyse(m.model, xs, us, m.spec.dt)
        axis = 0 if name.startswith("coronal") else 1
        tau1 = a.torques[:, 0]
        sat = np.abs(tau1) >= 0.99 * float(m.model.torque_bounds[0, 1])
        return {"sat5": int(np.sum(sat[a.tu < 0.05 * a.tu[-1]])), "sat10": int(np.sum(sat[a.tu < 0.1 * a.tu[-1]])),
                "rate": float(np.max(np.abs(a.angular_velocity[:, axis]))),
                "prop": float(np.max(np.abs(a.propeller_torque[:, axis]))),
                "joint_rate": float(np.max(np.abs(a.joint_rates[:, 0])))}

    s20, s18, s16, c20 = (measures(n) for n in ("sagittal_tail_2.0", "sagittal_tail_1.8", "sagittal_tail_1.6",
                                                  "coronal_tail_2.0"))
    assert s20["sat5"] > 0 and s16["sat10"] >= s18["sat10"] >= s20["sat10"] > 0
    assert s20["rate"] > c20["rate"] and s20["prop"] < c20["prop"]
    assert c20["joint_rate"] < 0.2 * s20["joint_rate"]
    default = measures("sagittal_2.0")
    assert default["sat10"] == 0, "the default weights should not saturate the tail (the test's control)"
