"""Trajectory and closed-loop files (numpy only, no JAX): round trips, atomic writes, and one
clear error (file, key, expectation) for a wrong, truncated or foreign file."""

import json
import types

import numpy as np
import pytest

from borinot_jax import trajectory as tr


def arrays(n=5, nx=17, nu=8, ndx=16, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n + 1, nx)), rng.normal(size=(n, nu)), rng.normal(size=(n, nu, ndx))


def test_trajectory_round_trip(tmp_path):
    xs, us, K = arrays()
    path = tr.save_trajectory(tmp_path / "sub" / "t.npz", xs, us, 0.02, K=K,
                              metadata={"mission": "m", "cost": 1.5, "format_version": 99})
    assert path == tmp_path / "sub" / "t.npz"
    assert [p.name for p in path.parent.iterdir()] == ["t.npz"]  # no temporary file left
    back = tr.load_trajectory(path)
    np.testing.assert_array_equal(back.xs, xs)
    np.testing.assert_array_equal(back.us, us)
    np.testing.assert_array_equal(back.K, K)
    np.testing.assert_allclose(back.t, np.arange(6) * 0.02)
    assert back.dt == 0.02 and back.n_nodes == 5
    assert back.metadata == {"format_version": tr.FORMAT_VERSION, "mission": "m", "cost": 1.5}  # the writer's version
    with np.load(path, allow_pickle=False) as f:  # readable without borinot_jax
        assert str(f["format"]) == "borinot_jax.trajectory" and int(f["format_version"]) == 1
        assert json.loads(str(f["metadata"]))["mission"] == "m"


def test_trajectory_without_gains_and_suffix(tmp_path):
    xs, us, _ = arrays(n=3)
    path = tr.save_trajectory(tmp_path / "plain", xs, us, 0.1)
    assert path.name == "plain.npz"  # as np.savez names it
    back = tr.load_trajectory(path)
    assert back.K is None and back.metadata == {"format_version": 1}


def test_overwrite_is_atomic_and_keeps_the_old_file_on_failure(tmp_path):
    xs, us, _ = arrays()
    path = tr.save_trajectory(tmp_path / "t.npz", xs, us, 0.02, metadata={"run": 1})
    with pytest.raises(ValueError, match="metadata"):
        tr.save_trajectory(path, xs, us, 0.02, metadata={"bad": object()})
    assert tr.load_trajectory(path).metadata["run"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["t.npz"]
    tr.save_trajectory(path, 2 * xs, us, 0.02, metadata={"run": 2})
    assert tr.load_trajectory(path).metadata["run"] == 2


def test_contact_forces_round_trip(tmp_path):
    xs, us, _ = arrays()
    F, A = np.arange(15.0).reshape(5, 3), np.tile([[0.0], [1.0]], (3, 3))[:5]
    back = tr.load_trajectory(tr.save_trajectory(tmp_path / "c.npz", xs, us, 0.02, contact_forces=F, contact_active=A))
    np.testing.assert_array_equal(back.contact_forces, F)
    np.testing.assert_array_equal(back.contact_active, A)
    assert tr.load_trajectory(tr.save_trajectory(tmp_path / "n.npz", xs, us, 0.02)).contact_forces is None
    with pytest.raises(ValueError, match="together"):
        tr.save_trajectory(tmp_path / "bad.npz", xs, us, 0.02, contact_forces=F)


def test_save_refuses_inconsistent_shapes(tmp_path):
    xs, us, K = arrays()
    with pytest.raises(ValueError, match="xs: expected N\\+1 = 6 rows"):
        tr.save_trajectory(tmp_path / "t.npz", xs[:-1], us, 0.02)
    with pytest.raises(ValueError, match="K: expected"):
        tr.save_trajectory(tmp_path / "t.npz", xs, us, 0.02, K=K[:, :3])
    assert not list(tmp_path.iterdir())


def raw(path, **keys):
    xs, us, _ = arrays()
    data = {"format": np.array("borinot_jax.trajectory"), "format_version": np.array(1), "xs": xs, "us": us,
            "t": np.arange(6) * 0.02, "dt": np.array(0.02), "metadata": np.array("{}")}
    data.update(keys)
    np.savez(path, **{k: v for k, v in data.items() if v is not None})
    return path


BAD_FILES = [
    ("newer version", {"format_version": np.array(2)}, "format_version", "expected 1, got 2"),
    ("version not an integer", {"format_version": np.array("1")}, "format_version", "expected an integer"),
    ("no version (old file)", {"format_version": None}, "format_version", "missing"),
    ("no format", {"format": None}, "format", "missing"),
    ("closed-loop log", {"format": np.array("borinot_jax.closed_loop")}, "format", "expected 'borinot_jax.trajectory'"),
    ("missing us", {"us": None}, "us", "missing"),
    ("missing metadata", {"metadata": None}, "metadata", "missing"),
    ("metadata not JSON", {"metadata": np.array("{oops")}, "metadata", "invalid JSON"),
    ("metadata a list", {"metadata": np.array("[1]")}, "metadata", "expected a JSON object"),
    ("xs one row short", {"xs": np.zeros((5, 17))}, "xs", "expected N+1 = 6 rows"),
    ("xs 1-D", {"xs": np.zeros(17)}, "xs", "expected a float array (N+1, nx)"),
    ("t wrong length", {"t": np.zeros(5)}, "t", "expected 6 node times"),
    ("dt negative", {"dt": np.array(-0.02)}, "dt", "expected a positive number"),
    ("K wrong shape", {"K": np.zeros((5, 7, 16))}, "K", "expected a float array (N, nu, ndx)"),
    ("contact forces without activity", {"contact_forces": np.zeros((5, 3))}, "contact_active", "together"),
    ("contact forces one row short", {"contact_forces": np.zeros((4, 3)), "contact_active": np.zeros((4, 3))},
     "contact_forces", "expected a float array (N, nc) with N = 5"),
    ("contact activity of another shape", {"contact_forces": np.zeros((5, 3)), "contact_active": np.zeros((5, 6))},
     "contact_active", "expected the shape of contact_forces"),
]


@pytest.mark.parametrize("case,keys,key,message", BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_wrong_trajectory_files(tmp_path, case, keys, key, message):
    path = raw(tmp_path / "t.npz", **keys)
    with pytest.raises(tr.TrajectoryFileError) as err:
        tr.load_trajectory(path)
    assert err.value.file == str(path) and err.value.path == key, str(err.value)
    assert message in err.value.message, str(err.value)
    assert str(err.value).startswith(f"{path}: {key}: ")


def test_truncated_and_foreign_files(tmp_path):
    xs, us, K = arrays()
    good = tr.save_trajectory(tmp_path / "good.npz", xs, us, 0.02, K=K)
    data = good.read_bytes()
    for name, content in (("truncated.npz", data[: len(data) // 2]), ("empty.npz", b""), ("text.npz", b"xs = 1\n")):
        bad = tmp_path / name
        bad.write_bytes(content)
        with pytest.raises(tr.TrajectoryFileError, match="expected an .npz archive") as err:
            tr.load_trajectory(bad)
        assert str(err.value).startswith(f"{bad}: ")
    np.save(tmp_path / "one.npy", xs)
    with pytest.raises(tr.TrajectoryFileError, match="single .npy array"):
        tr.load_trajectory(tmp_path / "one.npy")
    with pytest.raises(FileNotFoundError):
        tr.load_trajectory(tmp_path / "missing.npz")
    assert isinstance(tr.TrajectoryFileError("f", "k", "m"), ValueError)


def closed_loop_result(k=40, m=4, nx=17, nu=8, seed=1):
    rng = np.random.default_rng(seed)
    return types.SimpleNamespace(
        t=np.arange(k) * 1e-3, xs=rng.normal(size=(k, nx)), us=rng.normal(size=(k, nu)), x_ref=rng.normal(size=(k, nx)),
        mpc_t=np.arange(m) * 0.01, solve_ms=rng.uniform(1, 3, m), status=np.zeros(m, int), fallback=np.zeros(m, bool),
        saturated=np.zeros(2 * m, bool), mpc_period_s=0.01)


def test_closed_loop_round_trip_and_refusals(tmp_path):
    res = closed_loop_result()
    path = tr.save_closed_loop(tmp_path / "cl.npz", res, {"mission": "hover", "pos_rms_m": 0.01})
    back = tr.load_closed_loop(path)
    for key in ("t", "xs", "us", "x_ref", "mpc_t", "solve_ms", "status", "fallback", "saturated"):
        np.testing.assert_array_equal(getattr(back, key), getattr(res, key))
    assert back.metadata == {"format_version": tr.CLOSED_LOOP_FORMAT_VERSION, "mission": "hover", "pos_rms_m": 0.01}
    with pytest.raises(tr.TrajectoryFileError, match="format: expected 'borinot_jax.trajectory'"):
        tr.load_trajectory(path)
    xs, us, _ = arrays()
    with pytest.raises(tr.TrajectoryFileError, match="format: expected 'borinot_jax.closed_loop'"):
        tr.load_closed_loop(tr.save_trajectory(tmp_path / "t.npz", xs, us, 0.02))
    assert back.surface_forces is None
    res.surface_forces = np.random.default_rng(2).normal(size=(40, 2, 3))  # a plant with two contact surfaces
    np.testing.assert_array_equal(tr.load_closed_loop(tr.save_closed_loop(tmp_path / "cf.npz", res)).surface_forces,
                                  res.surface_forces)
    res.surface_forces = res.surface_forces[1:]
    with pytest.raises(ValueError, match=r"surface_forces: expected \(K = 40, S, 3\) forces"):
        tr.save_closed_loop(tmp_path / "bad.npz", res)
    res.surface_forces = None
    res.fallback = res.fallback[:-1]
    with pytest.raises(ValueError, match="fallback: expected M = 4 values"):
        tr.save_closed_loop(tmp_path / "bad.npz", res)
