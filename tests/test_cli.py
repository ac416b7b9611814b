"""The ``borinot`` command line (run in-process)."""

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from borinot_jax import cli
from borinot_jax.missions import task_report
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


@pytest.mark.slow
def test_the_executable_exits_without_teardown_after_writing_everything(tmp_path):
    """``python -m borinot_jax.cli`` (cli.run, as the ``borinot`` script) skips the interpreter's
    teardown after solve: the summary line, the trajectory and the figures must all be complete
    and the exit status the command's (the same mission as above: its programs are stored)."""
    import os
    import subprocess
    import sys

    out, plots = tmp_path / "hover.npz", tmp_path / "figs"
    env = {**os.environ, "PYTHONPATH": str(Path(cli.__file__).parents[1])}
    res = subprocess.run([sys.executable, "-m", "borinot_jax.cli", "solve", "hover", "--out", str(out), "--plot",
                          str(plots), "--json", *cache_args()], capture_output=True, text=True, env=env, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.endswith("}\n")
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["status"] == "converged" and summary["out"] == str(out)
    assert np.isclose(load_trajectory(out).metadata["cost"], summary["cost"])
    assert sorted(p.name for p in plots.iterdir()) == sorted(Path(p).name for p in summary["plots"])
    assert len(summary["plots"]) == 5

    bad = subprocess.run([sys.executable, "-m", "borinot_jax.cli", "solve", "hover", "--max-iter", "0"],
                         capture_output=True, text=True, env=env, timeout=120)
    assert bad.returncode == cli.EXIT_BAD_INPUT and "--max-iter" in bad.stderr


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


# -- options and output paths: checked before any work --------------------------------------

@pytest.fixture
def no_jax(monkeypatch):
    """Fail the test if the command gets as far as setting JAX up (compiling, solving)."""
    def refuse(args):
        raise AssertionError("the command started JAX work before refusing its input")

    monkeypatch.setattr(cli, "_setup_jax", refuse)


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("value", ["0", "-1", "x", "10001"])
def test_max_iter_must_be_from_1_to_the_limit(no_jax, capsys, value):
    assert cli.main(["solve", "hover", "--max-iter", value]) == cli.EXIT_BAD_INPUT
    line = one_error_line(capsys.readouterr().err)
    assert "--max-iter" in line and "expected an integer from 1 to 10000" in line


def test_bad_output_paths_exit_2_before_solving(no_jax, tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    cases = [(["--out", str(a_file / "t.npz")], "--out: cannot create the folder"),
             (["--out", str(a_file / "sub") + "/"], "--out: cannot create the folder"),
             (["--plot", str(a_file)], "--plot: expected a folder for the figures, got"),
             (["--plot", str(a_file / "figs")], "--plot: cannot create the folder")]
    (tmp_path / "taken.npz").mkdir()
    cases.append((["--out", str(tmp_path / "taken")], "--out: expected a file name, got"))
    for options, message in cases:
        assert cli.main(["solve", "hover", *options]) == cli.EXIT_BAD_INPUT, options
        assert message in one_error_line(capsys.readouterr().err), options
    for options, message in cases[:2]:
        assert cli.main(["simulate", "hover", *options]) == cli.EXIT_BAD_INPUT, options
        assert message in one_error_line(capsys.readouterr().err), options


@pytest.mark.parametrize("options,message", [
    (["--mass-scale", "0"], "--mass-scale: expected a finite number > 0, got 0.0"),
    (["--mass-scale", "-1"], "--mass-scale: expected a finite number > 0"),
    (["--rotor-lag", "-0.005"], "--rotor-lag: expected a finite number >= 0"),
    (["--delay", "nan"], "--delay: expected a finite number >= 0, got nan"),
    (["--disturbance", "1,0.5,10"], "argument --disturbance: expected START,DURATION,FX,FY,FZ[,TX,TY,TZ]"),
    (["--disturbance", "1,0.5,10,x,0"], "got 'x' in '1,0.5,10,x,0'"),
    (["--disturbance", "1,0.5,nan,0,0"], "got 'nan' in"),
    (["--disturbance", "1,-0.5,1,0,0"], "got a negative duration"),
    (["--noise", "position_m"], "argument --noise: expected GROUP=STD[,GROUP=STD...]"),
    (["--noise", "positon_m=0.1"], "unknown group 'positon_m' (did you mean 'position_m'?)"),
    (["--noise", "position_m=nan"], "got position_m='nan'"),
    (["--noise", "position_m=-1"], "got position_m='-1'"),
    (["--extra-time", "5000"], "--extra-time: expected the closed loop"),
    (["--horizon", "1"], "argument --horizon: expected an integer from 2 to 1000, got 1"),
    (["--iters", "0"], "argument --iters: expected an integer from 1 to 1000, got 0"),
    (["--integrator", "rk2"], "argument --integrator: invalid choice: 'rk2'"),
    (["--controller", "tasks"], "argument --controller: invalid choice: 'tasks'"),
    (["--bounds", "stage"], "argument --bounds: invalid choice: 'stage'"),
])
def test_bad_plant_and_mpc_options_exit_2_before_solving(no_jax, capsys, options, message):
    assert cli.main(["simulate", "hover", *options]) == cli.EXIT_BAD_INPUT
    assert message in one_error_line(capsys.readouterr().err)


def test_contact_missions_the_closed_loop_cannot_follow_are_refused_before_solving(no_jax, capsys):
    """A closed loop through contacts needs the Rail-MPC (it follows the plan's contact
    schedule); the MuJoCo model of each contact is checked before any solve
    (tests/test_contact_mpc.py)."""
    assert cli.main(["simulate", "perch", "--controller", "weighted"]) == cli.EXIT_BAD_INPUT
    line = one_error_line(capsys.readouterr().err)
    assert "--controller: expected 'rail' for a mission with contact phases" in line


# -- a fast stand-in for the solver: output paths, the control bounds -----------------------

def fake_solver(us_offset=0.0):
    """solve_with_progress returning the warm start (+ us_offset) as a converged solution."""
    def solve(problem, solver, xs, us, *, on_iteration=None, on_compiled=None, max_iter=None, store=None):
        import jax.numpy as jnp

        from borinot_jax.solvers import IterationLog, ProgressSolution, Solution

        N, nu = us.shape
        z = lambda v: jnp.asarray(v, xs.dtype)  # noqa: E731
        sol = Solution(xs=xs, us=us + us_offset, K=jnp.zeros((N, nu, xs.shape[-1] - 1), xs.dtype),
                       k=jnp.zeros((N, nu), xs.dtype), cost=z(1.0), stop=z(0.0), gap=z(0.0), bound_violation=z(0.0),
                       iterations=jnp.asarray(1),
                       status=jnp.asarray(0), feasible=jnp.asarray(True), reg=z(1e-9), log=IterationLog.empty(1, xs.dtype))
        return ProgressSolution(sol, 0.5, 0.01)

    return solve


def test_out_folder_and_suffix_and_the_reported_path(tmp_path, capsys, monkeypatch):
    from borinot_jax import solvers

    monkeypatch.setattr(solvers, "solve_with_progress", fake_solver())
    # the fake returns the warm start, whose targets are missed: not what this test is about
    # (the task_missed verdict: test_an_unreachable_waypoint_ends_not_converged_with_a_hint)
    monkeypatch.setattr(task_report, "task_misses", lambda spec, xs: [])
    for out, written in ((str(tmp_path), tmp_path / "hover.npz"),            # an existing folder
                         (str(tmp_path / "new") + "/", tmp_path / "new" / "hover.npz"),  # a folder to create
                         (str(tmp_path / "traj"), tmp_path / "traj.npz")):   # .npz appended
        assert cli.main(["solve", "hover", "--out", out, "--json", "--quiet"]) == 0
        captured = capsys.readouterr()
        summary = json.loads(captured.out.strip().splitlines()[-1])
        assert summary["out"] == str(written) and written.is_file()
        assert f"saved {written} " in captured.err
        assert load_trajectory(summary["out"]).us.shape == (125, 8)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hover.npz", "new", "traj.npz"]  # no temporary files left


def test_a_contact_mission_saves_its_contact_forces_and_plots_them(tmp_path, capsys, monkeypatch):
    from borinot_jax import solvers

    monkeypatch.setattr(solvers, "solve_with_progress", fake_solver())
    # the fake returns the warm start, whose targets are missed: not what this test is about
    # (the task_missed verdict: test_an_unreachable_waypoint_ends_not_converged_with_a_hint)
    monkeypatch.setattr(task_report, "task_misses", lambda spec, xs: [])
    out = tmp_path / "perch.npz"
    assert cli.main(["solve", "perch", "--out", str(out), "--plot", str(tmp_path / "fig"), "--json", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    traj = load_trajectory(out)
    assert traj.contact_forces.shape == traj.contact_active.shape == (155, 3)
    assert traj.metadata["contacts"] == [["tip", "flying_arm_2__ee", "point", "world", 0, 3]]
    held = traj.contact_active[:, 0] > 0
    assert held.sum() == 50 and np.all(traj.contact_forces[~held] == 0.0)
    assert str(tmp_path / "fig" / "contact_forces.png") in summary["plots"]


def test_saved_controls_are_never_outside_their_bounds(tmp_path, capsys, monkeypatch):
    from borinot_jax import solvers

    monkeypatch.setattr(solvers, "solve_with_progress", fake_solver(us_offset=20.0))
    out = tmp_path / "h.npz"
    assert cli.main(["solve", "hover", "--out", str(out), "--json", "--quiet"]) == cli.EXIT_NOT_CONVERGED
    captured = capsys.readouterr()
    assert "leaves the control bounds by up to" in captured.err and "clipped" in captured.err
    traj = load_trajectory(out)
    bounds = load_trajectory(out).metadata
    assert bounds["controls_clipped_by"] > 0
    assert np.all(traj.us[:, :6] <= 16.1) and np.all(np.abs(traj.us[:, 6:]) <= 2.5)


# -- Ctrl-C -----------------------------------------------------------------------------------

def test_ctrl_c_saves_the_last_iterate_and_exits_130(tmp_path, capsys, monkeypatch):
    from borinot_jax import missions, solvers

    def interrupt_at_2(record):
        if record.iteration == 2:
            raise KeyboardInterrupt
        return "progress line"

    monkeypatch.setattr(solvers.IterationRecord, "line", interrupt_at_2)
    out = tmp_path / "h.npz"
    code = cli.main(["solve", "hover", "--out", str(out), *cache_args()])
    captured = capsys.readouterr()
    assert code == cli.EXIT_INTERRUPTED == 130 and "Traceback" not in captured.err + captured.out
    lines = [line for line in captured.out.splitlines() if "interrupted" in line]
    assert len(lines) == 1 and "after 3 iterations" in lines[0] and str(out) in lines[0]
    traj = load_trajectory(out)
    assert traj.metadata["status"] == "INTERRUPTED" and traj.metadata["iterations"] == 3

    # the library: the same iterate as a solve stopped after 3 iterations
    monkeypatch.undo()
    m = missions.compile_mission(missions.load_mission("hover"))
    solver = solvers.BoxFDDP(max_iter=m.spec.max_iter)
    three = solvers.solve_with_progress(m.problem, solver, m.xs_init, m.us_init, max_iter=3).solution

    def stop(record):
        if record.iteration == 2:
            raise KeyboardInterrupt

    sol = solvers.solve_with_progress(m.problem, solver, m.xs_init, m.us_init, on_iteration=stop).solution
    assert solvers.Status(int(sol.status)) == solvers.Status.INTERRUPTED and int(sol.iterations) == 3
    np.testing.assert_array_equal(np.asarray(sol.us), np.asarray(three.us))
    np.testing.assert_array_equal(np.asarray(sol.xs), np.asarray(three.xs))
    xs, us = m.trim(sol.xs, sol.us)
    # The CLI ran the program store's (exported) programs, the library traced its own: XLA
    # compiles the two modules to kernels that may round differently (2e-12 after 3
    # iterations once the loops are single kernels, _cpu.py); the same iterate otherwise.
    np.testing.assert_allclose(traj.us, us, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(traj.xs, xs, rtol=1e-9, atol=1e-12)

    # a real SIGINT (Ctrl-C) during iteration 1 is deferred to its end; the handler is restored.
    # The deferral applies under Python's default handler only (a program's own handler is
    # left alone): set it, whatever an earlier test of this worker left (seen once in CI: a
    # SIGINT swallowed, the solve ran to convergence)
    import os
    import signal

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)

    def ctrl_c(record):
        if record.iteration == 1:
            os.kill(os.getpid(), signal.SIGINT)

    try:
        sol = solvers.solve_with_progress(m.problem, solver, m.xs_init, m.us_init, on_iteration=ctrl_c).solution
        assert solvers.Status(int(sol.status)) == solvers.Status.INTERRUPTED and int(sol.iterations) == 2
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


# -- figures are written atomically -----------------------------------------------------------

def test_figures_are_written_atomically(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.figure

    from borinot_jax import plots

    fig = matplotlib.figure.Figure()
    fig.add_subplot().plot([0, 1], [0, 1])
    path = plots._save(fig, tmp_path / "ok.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and [p.name for p in tmp_path.iterdir()] == ["ok.png"]

    def half_then_fail(self, f, **kw):
        (open(f, "wb") if isinstance(f, (str, Path)) else f).write(b"\x89PNG half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", half_then_fail)
    fig = matplotlib.figure.Figure()
    with pytest.raises(OSError):
        plots._save(fig, tmp_path / "broken.png")
    assert [p.name for p in tmp_path.iterdir()] == ["ok.png"]  # no half-written figure, no temporary file


# -- validate, --version, help ----------------------------------------------------------------

def test_validate_lists_every_file(tmp_path, capsys):
    good = short_mission(tmp_path, "borinot")
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: borinot\ndt_s: 0.02\nstagse: []\n")
    assert cli.main(["validate", str(good), "hover"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 2 and out[0].startswith(f"ok: {good}: mission bare_hover, 20 nodes") and "hover" in out[1]
    assert cli.main(["validate", str(good), str(bad), "nope"]) == cli.EXIT_BAD_INPUT
    captured = capsys.readouterr()
    errors = captured.err.splitlines()
    assert len(errors) == 2 and "stagse: unknown key (did you mean 'stages'?)" in errors[0] and "'nope'" in errors[1]
    assert captured.out.startswith("ok: ")


def run_python(code: str) -> dict:
    import os
    import subprocess
    import sys

    root = Path(cli.__file__).parents[1]
    env = {**os.environ, "PYTHONPATH": str(root)}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_validate_version_and_bad_options_import_no_jax(tmp_path):
    good = short_mission(tmp_path, "borinot")
    code = textwrap.dedent(f"""\
        import contextlib, io, json, sys
        from borinot_jax import cli
        with contextlib.redirect_stdout(io.StringIO()) as version:
            assert cli.main(["--version"]) == 0
        assert cli.main(["solve", "hover", "--max-iter", "0"]) == 2
        before = "jax" in sys.modules
        with contextlib.redirect_stdout(io.StringIO()):
            rc = cli.main(["validate", {str(good)!r}, "sagittal_2.0"])
        print(json.dumps({{"rc": rc, "version": version.getvalue(), "jax_before": before,
                          "jax_after": "jax" in sys.modules, "mujoco": "mujoco" in sys.modules}}))
        """)
    res = run_python(code)
    assert res["rc"] == 0 and res["version"].startswith("borinot ")
    assert not res["jax_before"]  # --version and a bad option import no JAX
    assert not res["jax_after"] and not res["mujoco"]  # nor does validation (lazy package exports)


def test_every_argument_has_help_and_the_help_lists_missions_and_exit_codes(capsys):
    import argparse

    parser = cli.build_parser()
    subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in [("borinot", parser)] + list(subparsers.choices.items()):
        for action in sub._actions:
            if not isinstance(action, argparse._SubParsersAction):
                assert action.help, f"{name} {action.dest} has no help"
        assert "exit status:" in sub.epilog and "130" in sub.epilog, name
    for command in ("solve", "simulate"):
        assert cli.main([command, "--help"]) == 0
        out = capsys.readouterr().out
        for mission in ("hover", "sagittal_2.0", "bench_sagittal"):
            assert f"  {mission} " in out
        assert "2    bad input" in out and "130  interrupted" in out


def test_a_robot_that_cannot_hover_exits_2_before_solving(no_jax, tmp_path, capsys):
    weak = tmp_path / "weak.yaml"
    text = (PLATFORM_DIR / "borinot.yaml").read_text()
    weak.write_text(text.replace("thrust_bounds_n: [0.0, 16.1]", "thrust_bounds_n: [0, 1]"))
    mission = short_mission(tmp_path, "weak.yaml")
    assert cli.main(["solve", str(mission), "--json"]) == cli.EXIT_BAD_INPUT
    line = one_error_line(capsys.readouterr().err)
    assert f"{mission}: robot: robot 'borinot' cannot hover at the initial state" in line and "bounds [0, 1] N" in line


def test_size_limits_exit_2_before_solving(no_jax, tmp_path, capsys):
    mission = short_mission(tmp_path, "borinot")
    mission.write_text(mission.read_text().replace("duration_s: 0.4", "duration_s: 1.0e+6"))
    assert cli.main(["solve", str(mission)]) == cli.EXIT_BAD_INPUT
    line = one_error_line(capsys.readouterr().err)
    assert "stages[0].duration_s: expected at most 100,000 running nodes per mission, got 50,000,000" in line


def test_an_internal_error_is_one_line_not_a_traceback(capsys, monkeypatch):
    monkeypatch.setattr(cli, "cmd_validate", lambda args: 1 / 0)
    assert cli.main(["validate", "hover"]) == cli.EXIT_INTERNAL_ERROR
    line = one_error_line(capsys.readouterr().err)
    assert "internal error in 'borinot validate': ZeroDivisionError" in line and "BORINOT_DEBUG=1" in line
    monkeypatch.setenv("BORINOT_DEBUG", "1")
    with pytest.raises(ZeroDivisionError):
        cli.main(["validate", "hover"])


@pytest.mark.slow
def test_an_unreachable_waypoint_ends_not_converged_with_a_hint(tmp_path, capsys):
    """40 m up in 1.5 s needs ~45 m/s^2 of climb, the rotors give ~23 m/s^2 beyond g: the
    solver stops short, the exit code says so (3) and the hint names the saturated thrust."""
    hover = (Path(cli.__file__).parent / "missions" / "library" / "hover.yaml").read_text()
    assert "position_m: [0, 0, 1]" in hover
    mission = tmp_path / "too_high.yaml"
    mission.write_text(hover.replace("position_m: [0, 0, 1]", "position_m: [0, 0, 40]").replace("name: hover", "name: too_high"))
    code = cli.main(["solve", str(mission), "--max-iter", "30", "--quiet", "--json", *cache_args(),
                     "--out", str(tmp_path / "t.npz")])
    captured = capsys.readouterr()
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert code == cli.EXIT_NOT_CONVERGED and summary["status"] != "converged", summary["status"]
    assert "hint: a rotor thrust is at its bound on" in captured.err, captured.err[-1500:]
    assert "Traceback" not in captured.err


def test_a_stalled_solve_gets_a_hint_unless_the_saturation_one_applies():
    """A stalled solve (a damped stop the re-check could not improve) says what to try; the
    saturation hint, when the controls sit on their bounds, comes first."""
    from borinot_jax import solvers

    stalled = cli._failure_hint(solvers.Status.STALLED, None)
    assert stalled and "not a proven optimum" in stalled and "initial_guess" in stalled
    assert cli._failure_hint(solvers.Status.STALLED, "hint: saturated") == "hint: saturated"
    assert cli._failure_hint(solvers.Status.CONVERGED, "hint: saturated") is None
    assert solvers.Status.STALLED.message.startswith("stalled:")
