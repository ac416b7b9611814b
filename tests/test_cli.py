"""The ``borinot`` command line (run in-process)."""

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from borinot_jax import cli
from borinot_jax.trajectory import FORMAT_VERSION, load_trajectory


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
    traj = load_trajectory(out)
    assert traj.xs.shape == (126, 17) and traj.us.shape == (125, 8)
    assert np.isclose(traj.metadata["cost"], summary["cost"])
    assert traj.metadata["format_version"] == FORMAT_VERSION
    assert summary["energy_kj"] > 0 and summary["peak_power_w"] > 0  # Borinot declares a power model


def test_non_converged_solve_exits_3(tmp_path, capsys):
    code = cli.main(["solve", "hover", "--max-iter", "1", "--quiet", "--json", *cache_args(), "--out", str(tmp_path / "h.npz")])
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == cli.EXIT_NOT_CONVERGED and summary["status"] == "max_iterations"
    assert (tmp_path / "h.npz").exists()  # nothing is lost


# -- power model only where the platform file declares one ---------------------------------

PLATFORM_DIR = Path(cli.__file__).parent / "dynamics" / "platforms"


def platform_without_power_model(tmp_path, extra=""):
    """borinot_platform.yaml (no limb) without its power_model (plus ``extra`` lines)."""
    text = (PLATFORM_DIR / "borinot_platform.yaml").read_text()
    text = text[: text.index("power_model:")].replace("path: urdf/", f"path: {PLATFORM_DIR / 'urdf'}/")
    f = tmp_path / "bare.yaml"
    f.write_text(text + extra)
    return f


def short_mission(tmp_path, platform):
    f = tmp_path / "bare_hover.yaml"
    f.write_text(textwrap.dedent(f"""\
        name: bare_hover
        robot: {platform}
        dt_s: 0.02
        defaults:
          reg_state: {{kind: state, weight: 0.1, ref: initial}}
          reg_control: {{kind: control, weight: 0.01, ref: hover}}
        stages:
          - name: rise
            duration_s: 0.4
            costs:
              goal: {{kind: frame_translation, frame: borinot__base_link, weight: 10, position_m: [0, 0, 0.1]}}
        """))
    return f


@pytest.mark.slow
def test_solve_without_power_model_has_no_power_figure_and_no_energy(tmp_path, capsys):
    mission = short_mission(tmp_path, platform_without_power_model(tmp_path))
    out, plots = tmp_path / "bare.npz", tmp_path / "figs"
    code = cli.main(["solve", str(mission), "--out", str(out), "--plot", str(plots), "--json", *cache_args()])
    captured = capsys.readouterr()
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert code == 0 and summary["status"] == "converged"
    assert captured.err.count("no power model declared") == 1
    saved = [line for line in captured.err.splitlines() if line.startswith("saved ")]
    assert len(saved) == 1 and "energy" not in saved[0] and "kJ" not in captured.err
    assert summary["energy_kj"] is None and summary["peak_power_w"] is None
    figures = sorted(p.name for p in plots.iterdir())
    assert figures == ["angular_velocity_and_torque.png", "base_pose.png", "thrusts.png"]  # no limb, no power
    traj = load_trajectory(out)
    assert traj.metadata["energy_kj"] is None and traj.metadata["robot"] == "borinot_platform"


def test_bad_power_model_exits_2_with_the_key_path(tmp_path, capsys):
    bad = "power_model:\n  battery_voltage_v: 22.2\n  rotor_current:\n    - {thrust_n: 4.7, current_a: 5.0}\n"
    mission = short_mission(tmp_path, platform_without_power_model(tmp_path, bad))
    assert cli.main(["solve", str(mission), "--json"]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "bare.yaml: power_model.rotor_current: expected 2 points" in err
