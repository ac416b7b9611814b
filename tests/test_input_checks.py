"""Bad input is refused before any work, with one clear message: YAML files (encoding,
duplicate keys, YAML 1.1 numbers), size limits, robots that cannot hover, 'did you mean',
the solver and initial-guess blocks, plant options. Nothing here compiles a solver."""

import math
import textwrap

import numpy as np
import pytest

from borinot_jax import missions
from borinot_jax._validate import MAX_ITERATIONS, MAX_RUNNING_NODES, ConfigError, Node, load_yaml
from borinot_jax.dynamics import load_description
from borinot_jax.dynamics.description import PLATFORM_DIR
from borinot_jax.sim.plant import Disturbance, PlantOptionError, PlantOptions

from .helpers import random_states

MISSION = """\
robot: {robot}
dt_s: 0.02
defaults:
  reg_state: {{kind: state, weight: 0.1, ref: initial}}
  reg_control: {{kind: control, weight: 0.01, ref: hover}}
stages:
  - {{name: go, duration_s: 0.4}}
"""


def mission(tmp_path, extra="", robot="borinot", text=None, name="m.yaml"):
    f = tmp_path / name
    f.write_text((text if text is not None else MISSION.format(robot=robot)) + textwrap.dedent(extra))
    return f


def error_of(f) -> ConfigError:
    with pytest.raises(ConfigError) as err:
        missions.load_mission(f)
    assert str(f) in str(err.value)
    return err.value


# -- YAML robustness -------------------------------------------------------------------------

def test_non_utf8_file_names_the_byte_offset(tmp_path):
    f = tmp_path / "latin1.yaml"
    f.write_bytes(b"robot: borinot\n# caf\xe9\ndt_s: 0.02\n")
    with pytest.raises(ConfigError) as err:
        load_yaml(f)
    assert "byte offset 20" in err.value.message and "0xe9" in err.value.message and "UTF-8" in err.value.message


def test_duplicate_keys_are_refused_with_key_path_and_line(tmp_path):
    f = mission(tmp_path, "dt_s: 0.03\n")
    err = error_of(f)
    assert err.path == "dt_s" and "duplicate key at line 8" in err.message and "first at line 2" in err.message
    nested = mission(tmp_path, text=MISSION.format(robot="borinot").replace("weight: 0.1,", "weight: 0.1, weight: 0.2,"))
    err = error_of(nested)
    assert err.path == "defaults.reg_state.weight" and "duplicate key" in err.message
    in_list = mission(tmp_path, text=MISSION.format(robot="borinot").replace("duration_s: 0.4}", "duration_s: 0.4, name: b}"))
    assert error_of(in_list).path == "stages[0].name"


def test_yaml_merge_keys_may_override(tmp_path):
    f = tmp_path / "merge.yaml"
    f.write_text("base: &b {a: 1, b: 2}\nother:\n  <<: *b\n  b: 3\n")
    assert load_yaml(f) == {"base": {"a": 1, "b": 2}, "other": {"a": 1, "b": 3}}


def test_yaml11_exponent_strings_say_why(tmp_path):
    f = mission(tmp_path, text=MISSION.format(robot="borinot").replace("dt_s: 0.02", "dt_s: 2e-2"))
    err = error_of(f)
    assert err.path == "dt_s"
    assert "'2e-2' is a string in YAML 1.1: write 2.0e-2 or 0.02" in err.message
    with pytest.raises(ConfigError, match=r"'1\.0e6' is a string in YAML 1\.1: write 1\.0e\+6 or 1000000"):
        Node("1.0e6", "f.yaml", "x").number()
    with pytest.raises(ConfigError, match="is quoted: write it without quotes"):
        Node("5", "f.yaml", "x").number()


# -- size limits -----------------------------------------------------------------------------

def test_too_many_nodes_is_refused_with_the_number_and_the_limit(tmp_path):
    err = error_of(mission(tmp_path, text=MISSION.format(robot="borinot").replace("duration_s: 0.4", "duration_s: 1.0e+6")))
    assert err.path == "stages[0].duration_s"
    assert f"{MAX_RUNNING_NODES:,}" in err.message and "50,000,000" in err.message
    # a limit on the whole mission, not per stage
    two = MISSION.format(robot="borinot") + "  - {name: more, duration_s: 1900.0}\n  - {name: again, duration_s: 200.0}\n"
    err = error_of(mission(tmp_path, text=two))
    assert err.path == "stages[2].duration_s" and "105,020" in err.message


@pytest.mark.parametrize("value,shown", [("1000000000", "1000000000"), ("1e9", "'1e9'"), ("1.0e+9", "1e+09"), ("0", "0")])
def test_max_iter_limit(tmp_path, value, shown):
    err = error_of(mission(tmp_path, f"solver: {{max_iter: {value}}}\n"))
    assert err.path == "solver.max_iter"
    assert f"expected an integer from 1 to {MAX_ITERATIONS}, got {shown}" in err.message


# -- a robot that cannot hover ---------------------------------------------------------------

def platform(tmp_path, old, new, name="weak.yaml"):
    text = (PLATFORM_DIR / "borinot.yaml").read_text()
    assert old in text
    f = tmp_path / name
    f.write_text(text.replace(old, new))
    return f


def test_numpy_hover_controls_equal_the_jax_ones(borinot_desc, borinot):
    from borinot_jax import dynamics as bd

    for x in random_states(borinot_desc.pin_model, 4, seed=11, vel_scale=0.3):
        np.testing.assert_allclose(borinot_desc.hover_controls(x), np.asarray(bd.hover_controls(borinot, x)), atol=1e-10)
    x0 = np.asarray(bd.zero_state(2))
    u = borinot_desc.hover_controls(x0)
    np.testing.assert_allclose(u, np.asarray(bd.hover_controls(borinot, x0)), atol=1e-12)
    pm = borinot_desc.pin_model
    mass = sum(pm.inertias[i].mass for i in range(1, pm.njoints))
    np.testing.assert_allclose(mass, 2.940538, rtol=1e-6)
    np.testing.assert_allclose(u[:6].sum(), mass * 9.81, rtol=1e-9)  # the weight
    np.testing.assert_allclose(borinot_desc.actuation_matrix(), np.asarray(bd.actuation_matrix(borinot)), atol=1e-15)
    lo, hi = borinot_desc.control_bounds()
    np.testing.assert_array_equal(lo, np.asarray(borinot.u_lb))
    np.testing.assert_array_equal(hi, np.asarray(borinot.u_ub))


def test_weak_rotors_cannot_hover(tmp_path):
    weak = platform(tmp_path, "thrust_bounds_n: [0.0, 16.1]", "thrust_bounds_n: [0, 1]")
    err = error_of(mission(tmp_path, robot=weak.name))
    assert err.path == "robot" and "cannot hover" in err.message
    assert "4.468 to 5.148 N" in err.message and "bounds [0, 1] N" in err.message
    assert "weighs 28.85 N" in err.message and "lift at most 6 N" in err.message


def test_heavy_robot_cannot_hover(tmp_path):
    heavy = platform(tmp_path, "mass_kg: 0.005", "mass_kg: 2.0", "heavy.yaml")  # 6 x 2 kg rotor bodies
    err = error_of(mission(tmp_path, robot=heavy.name))
    assert "cannot hover" in err.message and "lift at most 96.6 N" in err.message


def test_weak_joint_cannot_hold_the_initial_pose(tmp_path):
    weak = platform(tmp_path, "default: 2.5", "default: 0.05", "weak_arm.yaml")
    f = mission(tmp_path, "initial_state: {joints_rad: [1.2, 0.0]}\n", robot=weak.name)
    err = error_of(f)
    assert "joint 'flying_arm_2__j_bl_link1' needs" in err.message and "[-0.05, 0.05] N m" in err.message


# -- did you mean ----------------------------------------------------------------------------

@pytest.mark.parametrize("old,new,path,suggestion", [
    ("stages:", "stagse:", "stagse", "'stages'"),
    ("kind: state", "kind: stat", "defaults.reg_state.kind", "'state'"),
    ("duration_s: 0.4}", "duration_s: 0.4, costs: {g: {kind: frame_translation, frame: flying_arm_2__e, weight: 1}}}",
     "stages[0].costs.g.frame", "'flying_arm_2__ee'"),
    ("dt_s: 0.02", "dt_s: 0.02\ninitial_state: {joints_rad: {flying_arm_2__j_bl_link: 0.1}}",
     "initial_state.joints_rad.flying_arm_2__j_bl_link", "'flying_arm_2__j_bl_link1'"),
    ("robot: borinot", "robot: borinto", "robot", "'borinot'"),
])
def test_did_you_mean(tmp_path, old, new, path, suggestion):
    err = error_of(mission(tmp_path, text=MISSION.format(robot="borinot").replace(old, new)))
    assert err.path == path and f"(did you mean {suggestion}?)" in err.message, str(err)


def test_did_you_mean_a_bundled_mission():
    with pytest.raises(ConfigError, match=r"did you mean 'sagittal_2\.0'\?"):
        missions.load_mission("sagital_2.0")


# -- solver and initial guess ----------------------------------------------------------------

def test_solver_block(tmp_path):
    from borinot_jax.missions.compile import make_solver

    spec = missions.load_mission(mission(tmp_path, "solver: {kind: fddp, max_iter: 50, th_stop: 1.0e-6, reg_init: 1.0e-6}\n"))
    assert spec.solver_kind == "fddp" and spec.max_iter == 50
    solver = make_solver(spec)
    assert not solver.box and solver.multiple_shooting and solver.max_iter == 50
    assert solver.th_stop == 1e-6 and solver.reg_init == 1e-6
    assert make_solver(spec, max_iter=7).max_iter == 7
    for kind, box, shooting in (("box_fddp", True, True), ("box_ddp", True, False), ("ddp", False, False)):
        s = make_solver(missions.load_mission(mission(tmp_path, f"solver: {{kind: {kind}}}\n")))
        assert (s.box, s.multiple_shooting, s.max_iter) == (box, shooting, 200)
    default = make_solver(missions.load_mission(mission(tmp_path)))
    assert default.box and default.multiple_shooting and default.th_stop == 5e-5
    err = error_of(mission(tmp_path, "solver: {kind: box_fdp}\n"))
    assert err.path == "solver.kind" and "did you mean 'box_fddp'" in err.message
    assert default.bound_feedback == "drop" and default.value_hessian == "shortcut"
    for text, value in (("false", "drop"), ("true", "keep"), ("on_stall", "on_stall"), ("drop", "drop")):
        s = make_solver(missions.load_mission(mission(tmp_path, f"solver: {{bound_feedback: {text}}}\n")))
        assert s.bound_feedback == value and s.box
    err = error_of(mission(tmp_path, "solver: {bound_feedback: on_stal}\n"))
    assert err.path == "solver.bound_feedback" and "did you mean 'on_stall'" in err.message
    s = make_solver(missions.load_mission(mission(tmp_path, "solver: {value_hessian: closed_loop}\n")))
    assert s.value_hessian == "closed_loop" and s.bound_feedback == "drop"
    err = error_of(mission(tmp_path, "solver: {value_hessian: closed}\n"))
    assert err.path == "solver.value_hessian" and "closed_loop" in err.message


def guess_file(tmp_path, n, nu=8, name="guess.npz", scale=1.0):
    from borinot_jax.trajectory import save_trajectory

    xs = np.tile(np.r_[0, 0, 0, 0, 0, 0, 1.0, np.zeros(10)], (n + 1, 1))
    xs[:, 2] = np.linspace(0, 1, n + 1)
    us = scale * np.tile(np.linspace(3, 6, nu), (n, 1))
    return save_trajectory(tmp_path / name, xs, us, 0.02)


def test_initial_guess_from_a_trajectory_file(tmp_path):
    path = guess_file(tmp_path, 20)
    spec = missions.load_mission(mission(tmp_path, f"initial_guess: {path.name}\n"))
    assert spec.initial_guess.states.shape == (21, 17) and spec.initial_guess.controls.shape == (20, 8)
    assert spec.initial_guess.sources == (str(path),)
    spec = missions.load_mission(mission(tmp_path, "initial_guess: {controls: zero, states: guess.npz}\n"))
    assert spec.initial_guess.controls == "zero" and spec.initial_guess.states.shape == (21, 17)
    spec = missions.load_mission(mission(tmp_path, "initial_guess: {controls: [5, 5, 5, 5, 5, 5, 0, 0]}\n"))
    np.testing.assert_array_equal(spec.initial_guess.controls, [5, 5, 5, 5, 5, 5, 0, 0])


@pytest.mark.parametrize("extra,path,message", [
    ("initial_guess: short.npz\n", "initial_guess", "expected a trajectory of this mission's shape, xs (21, 17) and us (20, 8), "
                                                    "got xs (11, 17) and us (10, 8)"),
    ("initial_guess: {states: missing.npz}\n", "initial_guess.states", "cannot read the trajectory file"),
    ("initial_guess: {states: m.yaml.npz}\n", "initial_guess.states", "not a usable trajectory file"),
    ("initial_guess: {controls: [1, 2, 3]}\n", "initial_guess.controls", "expected 8 numbers, got 3"),
    ("initial_guess: {controls: [20, 5, 5, 5, 5, 5, 0, 0]}\n", "initial_guess.controls[0]", "within its bounds [0, 16.1]"),
    ("initial_guess: {controls: hovr}\n", "initial_guess.controls", "did you mean 'hover'"),
    ("initial_guess: {state: initial}\n", "initial_guess.state", "did you mean 'states'"),
    ("initial_guess: {states: rolout}\n", "initial_guess.states", "did you mean 'rollout'"),
    ("initial_guess: {controls: refrence}\n", "initial_guess.controls", "did you mean 'reference'"),
])
def test_bad_initial_guess(tmp_path, extra, path, message):
    guess_file(tmp_path, 10, name="short.npz")
    (tmp_path / "m.yaml.npz").write_bytes(b"not a zip")
    err = error_of(mission(tmp_path, extra))
    assert err.path == path and message in err.message, str(err)


def test_warm_start_of_the_initial_guess_is_padded_and_within_bounds(tmp_path, borinot):
    path = guess_file(tmp_path, 20, scale=4.0)  # thrusts up to 24 N: above the 16.1 N bound
    spec = missions.load_mission(mission(tmp_path, f"initial_guess: {path.name}\n"))
    m = missions.compile_mission(spec, borinot)
    xs, us = np.asarray(m.xs_init), np.asarray(m.us_init)
    assert xs.shape == (65, 17) and us.shape == (64, 8)  # padded to the 64-node bucket
    np.testing.assert_array_equal(xs[:21], spec.initial_guess.states)
    np.testing.assert_array_equal(xs[21:], np.tile(spec.initial_guess.states[-1], (44, 1)))
    np.testing.assert_array_equal(us[:20], np.clip(spec.initial_guess.controls, m.model.u_lb, m.model.u_ub))
    np.testing.assert_allclose(us[20:], np.tile(m.u_hover, (44, 1)))
    assert np.all(us <= np.asarray(m.model.u_ub)) and np.all(us >= np.asarray(m.model.u_lb))


def test_warm_start_rolls_the_stages_reference_controls_out(tmp_path, borinot):
    """``{controls: reference, states: rollout}``: each stage's commanded controls (its
    heaviest control term's reference; hover where none), integrated through the problem's own
    dynamics, so the start has no gaps; a new stage reference changes the start."""
    from borinot_jax.problem import gaps

    extra = """\
      - name: climb
        duration_s: 0.2
        costs:
          reg_control: {kind: control, weight: 0.01, ref: {thrusts_n: 6.0, torques_nm: [0.1, -0.1]}}
          push: {kind: control, weight: 1.0, ref: {thrusts_n: 7.0, torques_nm: [0.2, -0.2]}}
    initial_guess: {controls: reference, states: rollout}
    """
    spec = missions.load_mission(mission(tmp_path, extra))
    assert (spec.initial_guess.controls, spec.initial_guess.states) == ("reference", "rollout")
    m = missions.compile_mission(spec, borinot)
    xs, us = np.asarray(m.xs_init), np.asarray(m.us_init)
    np.testing.assert_allclose(us[:20], np.tile(m.u_hover, (20, 1)))
    np.testing.assert_array_equal(us[20:30], np.tile([7.0] * 6 + [0.2, -0.2], (10, 1)))  # the heavier term
    np.testing.assert_allclose(us[30:], np.tile(m.u_hover, (34, 1)))  # padding
    assert np.abs(np.asarray(gaps(m.problem, m.xs_init, m.us_init))).max() < 1e-12
    assert xs[30, 2] > 0.05 and abs(xs[20, 2]) < 1e-6  # hovers, then climbs (42 N > 2.6 kg g)
    # dt = 0 padding nodes hold the state (to the quaternion renormalisation's last bit: seen in CI)
    np.testing.assert_allclose(xs[30:], np.tile(xs[30], (35, 1)), rtol=0, atol=1e-15)


# -- plant options ---------------------------------------------------------------------------

@pytest.mark.parametrize("options,field", [
    (dict(mass_scale=0.0), "mass_scale"),
    (dict(mass_scale=-1.0), "mass_scale"),
    (dict(rotor_time_constant_s=-0.005), "rotor_time_constant_s"),
    (dict(delay_s=math.nan), "delay_s"),
    (dict(timestep_s=0.0), "timestep_s"),
    (dict(noise_std={"position_m": math.nan}), "noise_std.position_m"),
    (dict(noise_std={"position_m": -0.1}), "noise_std.position_m"),
    (dict(noise_std={"pos": 0.1}), "noise_std"),
    (dict(disturbances=(Disturbance(1.0, 0.5, (1.0, math.nan, 0.0)),)), "disturbances[0].force_n"),
    (dict(disturbances=(Disturbance(1.0, -0.5, (1.0, 0.0, 0.0)),)), "disturbances[0].duration_s"),
    (dict(disturbances=(Disturbance(1.0, 0.5, (1.0, 0.0)),)), "disturbances[0].force_n"),
    (dict(seed=-1), "seed"),
    (dict(inertia_scale=0.0), "inertia_scale"),
    (dict(rotor_efficiency=(1.0, 1.0, -0.8)), "rotor_efficiency[2]"),
    (dict(rotor_efficiency=(1.0, math.inf)), "rotor_efficiency[1]"),
])
def test_bad_plant_options(options, field):
    with pytest.raises(PlantOptionError) as err:
        PlantOptions(**options)
    assert err.value.field == field and isinstance(err.value, ValueError) and "expected" in str(err.value)


def test_good_plant_options():
    opts = PlantOptions(mass_scale=1.05, rotor_time_constant_s=0.005, noise_std={"position_m": 0.002}, delay_s=0.01,
                        disturbances=(Disturbance(1.0, 0.5, (10, 0, 0), (0, 0, 1)),), seed=3)
    assert opts.mass_scale == 1.05


def test_bundled_description_can_hover_everywhere():
    for name in ("borinot", "borinot_platform"):
        desc = load_description(name)
        lo, hi = desc.control_bounds()
        u = desc.hover_controls(np.r_[0, 0, 0, 0, 0, 0, 1.0, np.zeros(2 * (desc.pin_model.nv - 6) + 6)])
        assert np.all(u >= lo - 1e-9) and np.all(u <= hi)
