"""The ``borinot`` command line (run in-process)."""

import json

import numpy as np
import pytest

from borinot_jax import cli


def cache_args():
    """Use the test session's compilation cache (see conftest), so both solves compile once."""
    import jax

    directory = jax.config.jax_compilation_cache_dir
    return ["--cache-dir", directory] if directory else ["--no-cache"]


def test_missions_lists_the_library(capsys):
    assert cli.main(["missions"]) == 0
    out = capsys.readouterr().out
    for name in ("hover", "sagittal_2.0", "coronal_2.0", "ee_hold", "passthrough", "bench_sagittal"):
        assert name in out


def test_bad_mission_file_exits_2_with_the_key_path(tmp_path, capsys):
    f = tmp_path / "m.yaml"
    f.write_text("robot: borinot\ndt_s: 0.02\nstages:\n  - {name: a, duration_s: 0.03}\n")
    assert cli.main(["solve", str(f), "--json"]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "stages[0].duration_s" in err and "multiple of dt_s" in err and str(f) in err


def test_unknown_mission_exits_2(capsys):
    assert cli.main(["solve", "no_such_mission"]) == cli.EXIT_BAD_INPUT
    assert "no bundled mission" in capsys.readouterr().err


@pytest.mark.slow
def test_solve_hover_json_plots_and_file(tmp_path, capsys):
    out, plots = tmp_path / "hover.npz", tmp_path / "figs"
    code = cli.main(["solve", "hover", "--out", str(out), "--plot", str(plots), "--json", *cache_args()])
    captured = capsys.readouterr()
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert code == 0 and summary["status"] == "converged"
    assert summary["nodes"] == 125 and summary["iterations"] >= 1
    assert summary["compile_s"] > 0 and summary["solve_s"] > 0 and summary["out"] == str(out)
    assert "iter" in captured.err and "cost" in captured.err  # progress went to stderr
    for name in ("base_pose", "angular_velocity_and_torque", "joints", "thrusts", "power_energy"):
        assert (plots / f"{name}.png").stat().st_size > 10_000
    traj = cli.load_trajectory(out)
    assert traj["xs"].shape == (126, 17) and traj["us"].shape == (125, 8)
    assert np.isclose(traj["metadata"]["cost"], summary["cost"])


def test_non_converged_solve_exits_3(tmp_path, capsys):
    code = cli.main(["solve", "hover", "--max-iter", "1", "--quiet", "--json", *cache_args(), "--out", str(tmp_path / "h.npz")])
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == cli.EXIT_NOT_CONVERGED and summary["status"] == "max_iterations"
    assert (tmp_path / "h.npz").exists()  # nothing is lost
