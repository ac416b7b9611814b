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


def test_unknown_robot_name():
    with pytest.raises(ConfigError, match="unknown robot 'borinotx'"):
        bd.load_description("borinotx")
