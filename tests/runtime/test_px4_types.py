"""The hand-written PX4 DDS types against the pinned px4_msgs ``.msg`` text.

A field added, dropped, reordered, retyped or resized in either place fails here, as does a
constant whose value differs from the pinned definition.
"""

import dataclasses
import re
import typing
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds")

from borinot_runtime.transports import px4_types  # noqa: E402

MSG_DIR = Path(px4_types.__file__).parent / "px4_msgs"
STRUCTS = [px4_types.VehicleOdometry, px4_types.VehicleStatus, px4_types.BatteryStatus,
           px4_types.OffboardControlMode, px4_types.ActuatorMotors, px4_types.VehicleCommand]
_LINE = re.compile(r"^\s*([A-Za-z0-9_]+(?:\[\d+\])?)\s+([A-Za-z_][A-Za-z0-9_]*)\s*(?:=\s*([^#]+?))?\s*(?:#.*)?$")


def parse_msg(text: str) -> tuple[list[tuple[str, str]], dict[str, int]]:
    """(fields [(name, type)], constants {name: value}) of a ROS .msg definition."""
    fields, constants = [], {}
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = _LINE.match(line)
        assert m, f"unparsed .msg line: {raw!r}"
        typ, name, value = m.groups()
        if value is None:
            fields.append((name, typ))
        else:
            constants[name] = int(value)
    return fields, constants


def idl_type_text(annotation) -> str:
    """The .msg spelling of a cyclonedds annotation: 'uint8', 'bool', 'float32[3]'."""
    if annotation is bool:
        return "bool"
    meta = typing.get_args(annotation)[1]
    if isinstance(meta, str):
        return meta
    m = re.fullmatch(r"array\[(\w+), (\d+)\]", str(meta))
    assert m, f"unexpected IDL annotation {annotation!r}"
    return f"{m.group(1)}[{m.group(2)}]"


def struct_fields(cls) -> list[tuple[str, str]]:
    hints = typing.get_type_hints(cls, include_extras=True)
    return [(f.name, idl_type_text(hints[f.name])) for f in dataclasses.fields(cls)]


@pytest.mark.parametrize("cls", STRUCTS, ids=lambda c: c.__name__)
def test_struct_mirrors_the_pinned_msg_field_for_field(cls):
    expected, _ = parse_msg((MSG_DIR / f"{cls.__name__}.msg").read_text())
    assert struct_fields(cls) == expected


@pytest.mark.parametrize("cls", STRUCTS, ids=lambda c: c.__name__)
def test_constants_used_have_the_pinned_values(cls):
    _, constants = parse_msg((MSG_DIR / f"{cls.__name__}.msg").read_text())
    ours = {k: v for k, v in vars(cls).items() if k.isupper()}
    for name, value in ours.items():
        assert constants.get(name) == value, (cls.__name__, name)


@pytest.mark.parametrize("cls", STRUCTS, ids=lambda c: c.__name__)
def test_type_names_follow_ros2_mangling(cls):
    assert cls.__idl_typename__ == f"px4_msgs::msg::dds_::{cls.__name__}_"


def test_the_check_itself_catches_a_moved_field():
    fields = struct_fields(px4_types.VehicleOdometry)
    expected, _ = parse_msg((MSG_DIR / "VehicleOdometry.msg").read_text())
    swapped = list(expected)
    swapped[3], swapped[4] = swapped[4], swapped[3]
    assert fields != swapped
    resized = [(n, "float32[4]" if n == "position" else t) for n, t in expected]
    assert fields != resized


def test_cdr_round_trip_keeps_every_field():
    odo = px4_types.VehicleOdometry(timestamp=123456789, timestamp_sample=123456000, pose_frame=1,
                                    position=[1.0, -2.0, 3.5], q=[1.0, 0.0, 0.0, 0.0], velocity_frame=1,
                                    velocity=[0.25, 0.5, -0.75], angular_velocity=[0.125, 0.25, -0.5],
                                    reset_counter=7, quality=-3)
    back = px4_types.VehicleOdometry.deserialize(odo.serialize())
    assert back == odo
    cmd = px4_types.VehicleCommand(command=400, param1=1.0, param5=1e300, target_system=1, source_component=300,
                                   from_external=True)
    assert px4_types.VehicleCommand.deserialize(cmd.serialize()) == cmd


def test_dds_topic_names():
    assert px4_types.dds_topic("/fmu/out/vehicle_odometry") == "rt/fmu/out/vehicle_odometry"
    assert px4_types.dds_topic("/fmu/in/actuator_motors", "px4_1") == "rt/px4_1/fmu/in/actuator_motors"
