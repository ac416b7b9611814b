"""Robot files come from installed data, not from a loader module (dynamics/robot_files.py).

example-robot-data 6.0.0 ships the Borinot URDF and meshes but no Python module; the loaders
live in example-robot-data-loaders (here only because Crocoddyl, of the test extra, needs it).
These tests check that we find the files in whatever layout is installed, that the model is the
one the upstream loader builds, that every mesh resolves for Pinocchio's geometry loader, and
that a missing package or file is one clear error naming it.
"""

import importlib.metadata as metadata
import sys
import textwrap

import numpy as np
import pinocchio as pin
import pytest

from borinot_jax import cli
from borinot_jax import dynamics as bd
from borinot_jax._validate import ConfigError
from borinot_jax.dynamics import robot_files

BORINOT_URDF = "robots/borinot_description/urdf/borinot_flying_arm_2.urdf"

PLATFORM = """
urdf: {urdf}
base_frame: borinot__base_link
moment_ratio_m: 0.0169
thrust_bounds_n: [0.0, 16.1]
rotors:
  - {{position_m: [0.0, -0.185, 0.05], spin: 1}}
  - {{position_m: [0.0, 0.185, 0.05], spin: -1}}
"""


def platform(tmp_path, urdf: str):
    f = tmp_path / "platform.yaml"
    f.write_text(textwrap.dedent(PLATFORM.format(urdf=urdf)))
    return f


def test_the_borinot_urdf_is_found_in_the_installed_data_files():
    path = robot_files.find_package_file("example-robot-data", BORINOT_URDF)
    assert path.is_file() and path.name == "borinot_flying_arm_2.urdf"
    installed = {str(f.locate().resolve()) for f in metadata.distribution("example-robot-data").files}
    assert str(path) in installed  # it is the distribution's own file, not a copy elsewhere


def test_the_model_equals_the_upstream_loaders(borinot_desc):
    """Same Pinocchio model as example_robot_data.load('borinot') where the loader is installed."""
    erd = pytest.importorskip("example_robot_data", reason="the loader module is optional")
    ref = erd.load("borinot").model
    ours = pin.buildModelFromUrdf(borinot_desc.urdf, pin.JointModelFreeFlyer())
    assert list(ours.names) == list(ref.names) and (ours.nq, ours.nv) == (ref.nq, ref.nv)
    for a, b in zip(ours.inertias, ref.inertias, strict=True):
        np.testing.assert_array_equal(a.toDynamicParameters(), b.toDynamicParameters())
    for a, b in zip(ours.jointPlacements, ref.jointPlacements, strict=True):
        np.testing.assert_array_equal(a.homogeneous, b.homogeneous)
    np.testing.assert_array_equal(ours.effortLimit, ref.effortLimit)
    # The limb joints' position limits; the loader's RobotWrapper also bounds the free-flyer's
    # configuration to [-1, 1] (plain buildModelFromUrdf leaves it unbounded), which we never read.
    np.testing.assert_array_equal(ours.lowerPositionLimit[7:], ref.lowerPositionLimit[7:])
    np.testing.assert_array_equal(ours.upperPositionLimit[7:], ref.upperPositionLimit[7:])
    assert [f.name for f in ours.frames] == [f.name for f in ref.frames]


def test_every_mesh_resolves_and_pinocchio_loads_the_geometry(borinot_desc):
    uris = robot_files.mesh_uris(borinot_desc.urdf)
    assert len(uris) >= 6 and borinot_desc.package_dirs
    for name, rest in uris:
        assert robot_files.resolve_mesh(name, rest, borinot_desc.package_dirs) is not None, (name, rest)
    model = pin.buildModelFromUrdf(borinot_desc.urdf, pin.JointModelFreeFlyer())
    geom = pin.buildGeomFromUrdf(
        model, borinot_desc.urdf, pin.GeometryType.VISUAL, package_dirs=list(borinot_desc.package_dirs)
    )
    assert geom.ngeoms >= 3
    assert all(__import__("os").path.isfile(g.meshPath) for g in geom.geometryObjects)


def test_a_file_under_an_install_prefix_is_found(tmp_path, monkeypatch):
    """Without installed-file metadata (conda, ROS, a source install): share/<pkg>/<file> of a prefix."""
    target = tmp_path / "prefix" / "share" / "my-robots" / "robots" / "r.urdf"
    target.parent.mkdir(parents=True)
    target.write_text("<robot name='r'/>")
    monkeypatch.setenv("CMAKE_PREFIX_PATH", str(tmp_path / "prefix"))
    assert robot_files.find_package_file("my-robots", "robots/r.urdf") == target.resolve()


def test_a_missing_package_is_one_error_naming_it(tmp_path):
    f = platform(tmp_path, "{package: no-such-robot-data, file: robots/x.urdf}")
    with pytest.raises(ConfigError) as err:
        bd.load_platform_file(f)
    assert err.value.path == "urdf.file" and str(f) in str(err.value)
    assert "'no-such-robot-data', which is not installed" in err.value.message
    assert "pip install" in err.value.message


def test_a_file_the_package_lacks_names_the_installed_version(tmp_path):
    f = platform(tmp_path, "{package: example-robot-data, file: robots/nothing/urdf/nothing.urdf}")
    with pytest.raises(ConfigError, match=rf"example-robot-data {metadata.version('example-robot-data')} is installed but has no file"):
        bd.load_platform_file(f)


@pytest.mark.parametrize(
    "urdf,message",
    [
        ("{package: example-robot-data}", "expected exactly one of"),
        ("{path: a.urdf, package: example-robot-data, file: b.urdf}", "expected exactly one of"),
        ("{package: example-robot-data, file: ../../etc/passwd}", "relative path inside the package"),
        ("{package: '', file: robots/x.urdf}", "name of an installed Python distribution"),  # found by fuzzing
    ],
)
def test_malformed_urdf_entries(tmp_path, urdf, message):
    with pytest.raises(ConfigError, match=message):
        bd.load_platform_file(platform(tmp_path, urdf))


def test_a_loader_name_without_the_loader_module_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "example_robot_data", None)  # as on a runtime-only install
    with pytest.raises(ConfigError) as err:
        bd.load_platform_file(platform(tmp_path, "{example_robot_data: borinot}"))
    assert err.value.path == "urdf.example_robot_data"
    assert "example-robot-data-loaders" in err.value.message and "package: example-robot-data" in err.value.message


def test_the_cli_reports_a_missing_robot_package_without_a_traceback(tmp_path, capsys):
    f = platform(tmp_path, "{package: no-such-robot-data, file: robots/x.urdf}")
    mission = tmp_path / "m.yaml"
    mission.write_text(f"robot: {f.name}\ndt_s: 0.02\nstages:\n  - {{name: a, duration_s: 0.2}}\n")
    assert cli.main(["solve", str(mission)]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "no-such-robot-data" in err and "not installed" in err and "Traceback" not in err
