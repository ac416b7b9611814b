"""Platform files: the bundled ones load; bad ones give one clear error (file, key, expectation)."""

import textwrap

import numpy as np
import pytest

from borinot_jax import dynamics as bd
from borinot_jax._validate import ConfigError

GOOD = """
name: test
urdf: {package: example-robot-data, file: robots/borinot_description/urdf/borinot_flying_arm_2.urdf}
base_frame: borinot__base_link
moment_ratio_m: 0.0169
thrust_bounds_n: [0.0, 16.1]
joint_torque_bounds_nm: {default: 2.5}
rotors:
  - {name: r0, position_m: [0.0, -0.185, 0.05], axis: [0, 0, 1], spin: 1}
  - {name: r1, position_m: [0.0, 0.185, 0.05], spin: -1}
"""


def write(tmp_path, text, name="platform.yaml"):
    f = tmp_path / name
    f.write_text(textwrap.dedent(text))
    return f


def test_bundled_platforms_listed():
    assert {"borinot", "borinot_platform"} <= set(bd.bundled_platforms())


def test_good_file_loads_and_overrides_bounds(tmp_path):
    desc = bd.load_platform_file(write(tmp_path, GOOD.replace("{default: 2.5}", "{default: 2.5, flying_arm_2__j_link1_link2: [-1.0, 2.0]}")))
    assert [r.name for r in desc.rotors] == ["r0", "r1"]
    assert desc.torque_bounds.tolist() == [[-2.5, 2.5], [-1.0, 2.0]]


POWER = """
power_model:
  battery_voltage_v: 22.2
  rotor_current:
    - {thrust_n: 4.7, current_a: 5.0}
    - {thrust_n: 16.1, current_a: 35.0}
  joint_actuator: {motor_constant_nm_per_a: 0.025, gear_ratio: 9, winding_resistance_ohm: 0.3}
"""


def test_power_model_is_optional_and_parsed(tmp_path):
    assert bd.load_platform_file(write(tmp_path, GOOD)).power_model is None
    pm = bd.load_platform_file(write(tmp_path, GOOD + POWER)).power_model
    assert pm == bd.PowerModel.through_points((4.7, 5.0), (16.1, 35.0), 22.2, motor_constant_nm_per_a=0.025,
                                              gear_ratio=9.0, winding_resistance_ohm=0.3)
    np.testing.assert_allclose(pm.rotor_current([4.7, 16.1, -1.0]), [5.0, 35.0, 0.0], rtol=1e-12)


def test_bundled_platforms_declare_the_borinot_power_model():
    for name in ("borinot", "borinot_platform"):
        pm = bd.load_description(name).power_model
        assert pm.battery_voltage_v == 22.2
        np.testing.assert_allclose(pm.rotor_current([4.7, 16.1]), [5.0, 35.0], rtol=1e-12)  # the paper's two figures
    assert bd.load_description("borinot").power_model.has_joint_actuator


BAD_CASES = [
    ("missing rotors", GOOD.split("rotors:")[0], "<root>", "missing required key 'rotors'"),
    ("unknown top-level key", GOOD + "rotor_list: []\n", "rotor_list", "unknown key"),
    ("bad spin", GOOD.replace("spin: -1", "spin: 2"), "rotors[1].spin", "expected +1"),
    ("unknown base frame", GOOD.replace("borinot__base_link", "base"), "base_frame", "not in the URDF"),
    ("unknown joint", GOOD.replace("{default: 2.5}", "{elbow: 2.5}"), "joint_torque_bounds_nm.elbow", "unknown joint"),
    ("reversed thrust bounds", GOOD.replace("[0.0, 16.1]", "[16.1, 0.0]"), "thrust_bounds_n", "lower <= upper"),
    ("short position", GOOD.replace("[0.0, 0.185, 0.05]", "[0.0, 0.185]"), "rotors[1].position_m", "expected 3 numbers"),
    ("zero axis", GOOD.replace("axis: [0, 0, 1]", "axis: [0, 0, 0]"), "rotors[0].axis", "non-zero"),
    ("urdf missing", GOOD.replace("{package: example-robot-data, file: robots/borinot_description/urdf/borinot_flying_arm_2.urdf}", "{path: nowhere.urdf}"), "urdf.path", "not found"),
    ("number as string", GOOD.replace("moment_ratio_m: 0.0169", "moment_ratio_m: fast"), "moment_ratio_m", "expected a number"),
    ("duplicate rotor", GOOD.replace("name: r1", "name: r0"), "rotors[1].name", "duplicate"),
    ("invalid yaml", GOOD.replace("rotors:", "rotors: ["), "<root>", "invalid YAML"),
    # found by tests/test_fuzz_inputs.py: these reached numpy / Pinocchio exceptions
    ("huge rotor inertia", GOOD + "rotor_body: {mass_kg: 0.005, inertia_kgm2: [1.0e+308, 1.0e-4, 1.0e-4]}\n",
     "rotor_body.inertia_kgm2", "principal moments"),
    ("negative rotor inertia", GOOD + "rotor_body: {mass_kg: 0.005, inertia_kgm2: [-1, 1.0e-4, 1.0e-4]}\n",
     "rotor_body.inertia_kgm2", "principal moments"),
    ("implicit duplicate rotor name", GOOD.replace("name: r0", "name: rotor1").replace("{name: r1, ", "{"), "rotors[1]",
     "duplicate rotor name 'rotor1'"),
    ("rotor far away", GOOD.replace("[0.0, 0.185, 0.05]", "[1.0e+300, 0.185, 0.05]"), "rotors[1].position_m", "within"),
    ("power model one point", GOOD + POWER.replace("    - {thrust_n: 16.1, current_a: 35.0}\n", ""),
     "power_model.rotor_current", "expected 2 points"),
    ("power model falling current", GOOD + POWER.replace("current_a: 35.0", "current_a: 4.0"),
     "power_model.rotor_current[1].current_a", "expected a current above"),
    ("power model zero thrust", GOOD + POWER.replace("thrust_n: 4.7", "thrust_n: 0"),
     "power_model.rotor_current[0].thrust_n", "positive"),
    ("power model bad voltage", GOOD + POWER.replace("22.2", "-22.2"), "power_model.battery_voltage_v", "positive"),
    ("power model unknown key", GOOD + POWER.replace("battery_voltage_v", "voltage_v"), "power_model.voltage_v",
     "unknown key"),
    ("power model without joint actuator", GOOD + POWER.split("  joint_actuator")[0], "power_model",
     "missing 'joint_actuator'"),
    ("power model bad gear ratio", GOOD + POWER.replace("gear_ratio: 9", "gear_ratio: nine"),
     "power_model.joint_actuator.gear_ratio", "expected a number"),
]


@pytest.mark.parametrize("case,text,path,message", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_bad_platform_files(tmp_path, case, text, path, message):
    f = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        bd.load_platform_file(f)
    assert err.value.file == str(f)
    assert err.value.path == path, str(err.value)
    assert message in err.value.message, str(err.value)
    assert str(f) in str(err.value)


def test_a_platform_file_extends_another_and_adds_payloads(tmp_path):
    """``extends`` starts from the named file's keys; ``payloads`` add rigid bodies to the
    base (Pinocchio's inertia algebra as the reference); the bundled rail robot is Borinot
    plus its 0.7 kg carriage with the paper's 2.7 N m leg torques."""
    import pinocchio as pin

    base = bd.load_description("borinot")
    f = write(tmp_path, "extends: borinot\nname: heavy\npayloads:\n  - {name: box, mass_kg: 0.5, position_m: [0.1, 0, -0.1], "
                        "inertia_kgm2: [1.0e-3, 2.0e-3, 3.0e-3]}\n  - {name: nut, mass_kg: 0.1}\n")
    heavy = bd.load_platform_file(f)
    assert heavy.name == "heavy" and [r.name for r in heavy.rotors] == [r.name for r in base.rotors]
    expected = base.pin_model.inertias[1] + pin.Inertia(0.5, np.array([0.1, 0, -0.1]), np.diag([1e-3, 2e-3, 3e-3])) \
        + pin.Inertia(0.1, np.zeros(3), np.zeros((3, 3)))
    np.testing.assert_allclose(heavy.pin_model.inertias[1].toDynamicParameters(), expected.toDynamicParameters(), atol=1e-14)
    rail = bd.load_description("borinot_rail")
    assert abs(sum(i.mass for i in rail.pin_model.inertias) - (sum(i.mass for i in base.pin_model.inertias) + 0.7)) < 1e-12
    assert rail.torque_bounds.tolist() == [[-2.7, 2.7], [-2.7, 2.7]]
    with pytest.raises(ConfigError, match="unknown robot 'borinotx'") as err:
        bd.load_platform_file(write(tmp_path, "extends: borinotx\n"))
    assert err.value.path == "extends"
    with pytest.raises(ConfigError, match="positive") as err:
        bd.load_platform_file(write(tmp_path, "extends: borinot\npayloads: [{name: box, mass_kg: -1}]\n"))
    assert err.value.path == "payloads[0].mass_kg"


def test_unknown_robot_name():
    with pytest.raises(ConfigError, match="unknown robot 'borinotx'"):
        bd.load_description("borinotx")


# -- URDFs the project was not written for ----------------------------------------------------

URDF = """<robot name="r">
 {world}
 <link name="base"><inertial><mass value="1.5"/><origin xyz="0 0 0"/>
   <inertia ixx="0.02" iyy="0.02" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial></link>
 <joint name="j1" type="{kind}"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/>{limit}</joint>
 <link name="l1"><inertial><mass value="{mass}"/><origin xyz="0 0 -0.1"/>
   <inertia ixx="{inertia}" iyy="{inertia}" izz="{inertia}" ixy="0" ixz="0" iyz="0"/></inertial></link>
</robot>"""
WORLD = '<link name="world"/><joint name="world_fixed" type="fixed"><parent link="world"/><child link="base"/></joint>'
QUAD = """
urdf: {path: r.urdf}
base_frame: base
moment_ratio_m: 0.016
thrust_bounds_n: [0.0, 10.0]
rotors:
  - {position_m: [0.2, 0.0, 0.0], spin: 1}
  - {position_m: [0.0, 0.2, 0.0], spin: -1}
  - {position_m: [-0.2, 0.0, 0.0], spin: 1}
  - {position_m: [0.0, -0.2, 0.0], spin: -1}
"""


def quad(tmp_path, world="", kind="revolute", limit='<limit lower="-1" upper="1" effort="2" velocity="10"/>',
         mass=0.1, inertia=1e-3):
    (tmp_path / "r.urdf").write_text(URDF.format(world=world, kind=kind, limit=limit, mass=mass, inertia=inertia))
    return write(tmp_path, QUAD)


def test_a_continuous_joint_is_an_unbounded_revolute_joint(tmp_path):
    import pinocchio as pin

    desc = bd.load_platform_file(quad(tmp_path, kind="continuous", limit='<limit effort="2" velocity="10"/>'))
    assert desc.joint_names == ("j1",) and desc.pin_model.nq == 8 and desc.pin_model.nv == 7
    assert desc.torque_bounds.tolist() == [[-2.0, 2.0]]  # the URDF's effort limit is kept
    # same dynamics as Pinocchio's own continuous-joint model (cos/sin coordinates) at the same angle
    ref = pin.buildModelFromUrdf(str(tmp_path / "r.urdf"), pin.JointModelFreeFlyer())
    ours = desc.pin_model.copy()
    ours.inertias[1] = ref.inertias[1]  # our description adds the (zero-mass here) rotor bodies; none
    angle, v = 0.7, np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6, 1.5])
    q_ours = np.r_[0, 0, 0, 0, 0, 0, 1, angle]
    q_ref = np.r_[0, 0, 0, 0, 0, 0, 1, np.cos(angle), np.sin(angle)]
    a_ours = pin.aba(ours, ours.createData(), q_ours, v, np.zeros(7))
    a_ref = pin.aba(ref, ref.createData(), q_ref, v, np.zeros(7))
    np.testing.assert_allclose(a_ours, a_ref, atol=1e-12)


def test_a_continuous_joint_without_limits_gets_unbounded_torque(tmp_path):
    desc = bd.load_platform_file(quad(tmp_path, kind="continuous", limit=""))
    assert np.all(np.isinf(desc.torque_bounds) | (np.abs(desc.torque_bounds) > 1e300))


def test_a_ros_world_root_link_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="starts at a link 'world'") as err:
        bd.load_platform_file(quad(tmp_path, world=WORLD))
    assert err.value.path == "urdf.path"


def test_a_massless_link_on_a_joint_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"mass matrix is singular \(joint\(s\) 'j1' move no inertia\)") as err:
        bd.load_platform_file(quad(tmp_path, mass=0.0, inertia=0.0))
    assert err.value.path == "urdf"


def test_a_planar_joint_is_named_as_the_urdf_names_it(tmp_path):
    with pytest.raises(ConfigError, match="'j1' is a planar joint"):
        bd.load_platform_file(quad(tmp_path, kind="planar", limit=""))
