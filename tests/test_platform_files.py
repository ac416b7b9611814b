"""Platform files: the bundled ones load; bad ones give one clear error (file, key, expectation)."""

import textwrap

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
