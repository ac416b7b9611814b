"""Structure-aware fuzzing of what users hand the command line: mission and platform YAML,
trajectory files, and raw bytes.

Property: the input is accepted, or refused with one ConfigError (``file: key: expectation``);
the CLI exits 0 or 2 and never prints a traceback. Mutations start from the bundled files
(so they reach deep into the schema): replace any value by a hostile one (NaN, inf, huge,
negative, wrong type, unicode, deep nesting), delete a key, add an unknown one. A bounded,
derandomized example count runs in CI (``HYPOTHESIS_PROFILE=long`` for a longer run, see
RESULTS.md). Validation needs no JAX, so each example costs milliseconds.
"""

import io
import math
import os
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from borinot_jax import cli
from borinot_jax._validate import ConfigError
from borinot_jax.dynamics.description import load_platform_file
from borinot_jax.missions import bundled_missions
from borinot_jax.missions.schema import load_mission_file
from borinot_jax.trajectory import load_trajectory, save_trajectory

settings.register_profile("ci", max_examples=60, derandomize=True, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
settings.register_profile("long", max_examples=500, derandomize=False, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")

PLATFORM = Path(__file__).resolve().parent.parent / "borinot_jax" / "dynamics" / "platforms" / "borinot.yaml"

HOSTILE = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-10**12, max_value=10**12),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e-308, 0.0, -0.0, 1e6, -1.0, 2e9]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12), st.sampled_from(["2e-2", "initial", "hover", "zero", "task", "barrier", "💥", "\x00"]),
    st.lists(st.floats(allow_nan=True), max_size=8),
    st.recursive(st.integers(), lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=4), c, max_size=3),
                 max_leaves=12),
)


def _paths(tree, prefix=()):
    """Every (path, value) inside a YAML tree."""
    yield prefix, tree
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from _paths(v, prefix + (i,))


def _set(tree, path, value):
    if not path:
        return value
    node = tree
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return tree


def _delete(tree, path):
    node = tree
    for p in path[:-1]:
        node = node[p]
    del node[path[-1]]
    return tree


@st.composite
def mutated(draw, source: dict):
    tree = yaml.safe_load(yaml.safe_dump(source))  # a deep copy
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p, _ in _paths(tree)]
        path = draw(st.sampled_from(paths))
        action = draw(st.sampled_from(["replace", "delete", "add"]))
        if action == "delete" and path:
            tree = _delete(tree, path)
        elif action == "add":
            holder = [p for p, v in _paths(tree) if isinstance(v, dict)]
            where = draw(st.sampled_from(holder)) if holder else ()
            node = tree
            for p in where:
                node = node[p]
            if isinstance(node, dict):
                node[draw(st.sampled_from(["extra", "kind", "weight", "frame", "duration_s", "dt_s"]))] = draw(HOSTILE)
        else:
            tree = _set(tree, path, draw(HOSTILE))
    return tree


def _dump(tree) -> str:
    try:
        return yaml.safe_dump(tree, allow_unicode=True)
    except yaml.YAMLError:
        return repr(tree)


def _accepted_or_config_error(load, file: Path):
    try:
        load(file)
    except ConfigError as err:
        assert str(file) in str(err) and "\n" not in err.message.strip(), str(err)


def _cli_validate(file: Path) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = cli.main(["validate", str(file)])
    return code, err.getvalue()


MISSIONS = {name: yaml.safe_load(path.read_text()) for name, path in sorted(bundled_missions().items())}


@pytest.mark.parametrize("name", ["sagittal_2.0", "ee_hold", "passthrough"])
def test_mutated_missions_are_accepted_or_refused_clearly(name, tmp_path):
    source = MISSIONS[name]

    @settings(settings.get_profile(PROFILE))
    @given(tree=mutated(source))
    def check(tree):
        file = tmp_path / "m.yaml"
        file.write_text(_dump(tree))
        _accepted_or_config_error(load_mission_file, file)
        code, err = _cli_validate(file)
        assert code in (0, 2) and "Traceback" not in err, err
        assert code == 0 or (err.count("\n") == 1 and err.startswith("error: ")), err

    check()


def test_mutated_platform_files_are_accepted_or_refused_clearly(tmp_path):
    source = yaml.safe_load(PLATFORM.read_text())

    @settings(settings.get_profile(PROFILE))
    @given(tree=mutated(source))
    def check(tree):
        file = tmp_path / "p.yaml"
        file.write_text(_dump(tree))
        _accepted_or_config_error(load_platform_file, file)

    check()


@settings(settings.get_profile(PROFILE))
@given(data=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(str.encode),
                      st.sampled_from([b"", b"\xff\xfe\x00", b"[[[[[[[[[[", b"a: &x [*x]", b"{" * 200, b"- - - -"])))
def test_arbitrary_bytes_are_refused_clearly(data, tmp_path_factory):
    file = tmp_path_factory.mktemp("raw") / "m.yaml"
    file.write_bytes(data)
    _accepted_or_config_error(load_mission_file, file)
    code, err = _cli_validate(file)
    assert code in (0, 2) and "Traceback" not in err, err


def _good_trajectory(path):
    xs, us = np.zeros((4, 17)), np.zeros((3, 8))
    xs[:, 6] = 1.0
    return save_trajectory(path, xs, us, 0.02, metadata={"mission": "fuzz"})


@settings(settings.get_profile(PROFILE))
@given(kind=st.sampled_from(["truncate", "shape", "dtype", "nan", "drop", "garbage"]), cut=st.integers(0, 4000),
       key=st.sampled_from(["xs", "us", "t", "dt", "format", "format_version", "metadata"]))
def test_damaged_trajectory_files_are_refused_clearly(kind, cut, key, tmp_path_factory):
    folder = tmp_path_factory.mktemp("traj")
    path = _good_trajectory(folder / "t.npz")
    if kind == "truncate":
        path.write_bytes(path.read_bytes()[:cut])
    elif kind == "garbage":
        path.write_bytes(os.urandom(cut % 300))
    else:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
        if kind == "drop":
            data.pop(key, None)
        elif kind == "shape":
            data[key] = np.zeros((2, 3, 4))
        elif kind == "dtype":
            data[key] = np.array(["a", "b"])
        elif kind == "nan" and data[key].dtype.kind == "f":
            data[key] = np.full_like(data[key], np.nan)
        with open(path, "wb") as fh:
            np.savez(fh, **data)
    try:
        load_trajectory(path)
    except ConfigError as err:
        assert str(path) in str(err)
