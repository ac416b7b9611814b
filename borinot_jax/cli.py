"""The ``borinot`` command line: argument parsing and printing around the library.

The work is done by :func:`borinot_jax.missions.load_mission` / ``compile_mission``,
:func:`borinot_jax.solvers.solve_with_progress`, :mod:`borinot_jax.analysis`,
:mod:`borinot_jax.trajectory` (the ``.npz`` files) and :mod:`borinot_jax.plots`;
``DESCRIPTION`` below is the ``--help`` text.

Every input (mission file, options, output paths, plant options) is checked before any JAX
program is compiled: a problem is one ``error: ...`` line naming the file and key (or the
option) and what was expected, exit status 2. Exit status: 0 converged (``simulate``: no
fallback), 2 bad input, 3 not converged (the output file is still written), 130 interrupted
(Ctrl-C; ``solve`` saves the last completed iterate with status ``interrupted``), 1 an
internal error (a bug: one line; ``BORINOT_DEBUG=1`` shows the traceback).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import textwrap
import time
from pathlib import Path

EXIT_OK, EXIT_INTERNAL_ERROR, EXIT_BAD_INPUT, EXIT_NOT_CONVERGED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
#: borinot study --distributed: a process of the run was lost (died, killed, or unreachable)
EXIT_PROCESS_LOST = 4
#: set in the child that does a distributed study's work (its parent supervises it)
_WORKER_ENV = "BORINOT_DISTRIBUTED_WORKER"

#: Longest closed loop ``simulate`` runs (mission + --extra-time) [s]: its logs grow with it.
MAX_SIMULATED_S = 1800.0

_MISSION_LIBRARY = Path(__file__).parent / "missions" / "library"

DESCRIPTION = """\
Trajectory optimisation and MPC for the Borinot aerial manipulator.

examples:
  borinot missions                                   # list the bundled missions
  borinot validate my_mission.yaml                   # check mission files (no solve)
  borinot solve sagittal_2.0 --plot out/             # solve, save sagittal_2.0.npz and figures
  borinot solve my_mission.yaml --out traj.npz --max-iter 100 --json
  borinot simulate sagittal_2.0 --controller rail --plot out/

'solve' validates the mission file (an error names the file, the key and what was expected;
exit 2), compiles the problem (cached on disk under ~/.cache/borinot_jax; --cache-dir or
BORINOT_CACHE_DIR to move it, --no-cache to disable), solves it with the mission's solver
(default box-FDDP) showing one line per iteration, and saves the trajectory (a versioned .npz,
see borinot_jax.trajectory).
"""

def _exit_codes(ok: str, not_converged: str | None, interrupted: str = "") -> str:
    """The 'exit status' epilog of a command's --help."""
    lines = ["exit status:", f"  0    {ok}",
             "  2    bad input: mission file, option or output path (one error line, before any compilation)"]
    if not_converged:
        lines.append(f"  3    {not_converged}")
    lines += [f"  130  interrupted (Ctrl-C){interrupted}",
              "  1    internal error (a bug; BORINOT_DEBUG=1 shows the traceback)"]
    return "\n".join(lines) + "\n"


def _wrap(text: str, indent: str = "", hanging: int = 16) -> str:
    """``text`` filled to 88 columns; with an ``indent``, continuation lines hang ``hanging`` further in."""
    return textwrap.fill(text, 88, initial_indent=indent, subsequent_indent=indent + (" " * hanging if indent else ""))


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2): ``error: borinot solve: argument --max-iter: ...``."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"error: {self.prog}: {message} (see '{self.prog} --help')\n")


class _BadOption(Exception):
    """An option value found bad after parsing (an output path, a plant option)."""

    def __init__(self, option: str, message: str):
        super().__init__(f"{option}: {message}")


# -- argparse types: the message says what was expected ------------------------------------


def _int_range(lo: int, hi: int | None = None):
    expected = f"an integer from {lo} to {hi}" if hi is not None else f"an integer >= {lo}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if value < lo or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {value}")
        return value

    return parse


def _float_range(lo: float | None = None, hi: float | None = None, positive: bool = False):
    parts = ["a finite number"] + ([f"> {lo:g}" if positive else f">= {lo:g}"] if lo is not None else []) + \
        ([f"<= {hi:g}"] if hi is not None else [])
    expected = " ".join(parts)

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if not math.isfinite(value) or (lo is not None and (value < lo or (positive and value == lo))) or \
                (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    return parse


DISTURBANCE_FORMAT = "START,DURATION,FX,FY,FZ[,TX,TY,TZ]"


def _disturbance(text: str) -> tuple[float, ...]:
    """--disturbance START,DURATION,FX,FY,FZ[,TX,TY,TZ] (s, s, N, N m, world frame)."""
    expected = (f"expected {DISTURBANCE_FORMAT}: 5 or 8 comma-separated finite numbers (start >= 0 [s], "
                f"duration >= 0 [s], force [N], torque [N m], world frame)")
    items = text.split(",")
    if len(items) not in (5, 8):
        raise argparse.ArgumentTypeError(f"{expected}, got {len(items)} value(s) in {text!r}")
    values = []
    for item in items:
        try:
            v = float(item)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{expected}, got {item.strip()!r} in {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{expected}, got {item.strip()!r} in {text!r}")
        values.append(v)
    if values[0] < 0 or values[1] < 0:
        raise argparse.ArgumentTypeError(f"{expected}, got a negative {'start' if values[0] < 0 else 'duration'} in {text!r}")
    return tuple(values)


def _noise(text: str) -> dict[str, float]:
    """--noise GROUP=STD[,GROUP=STD...] with groups from borinot_jax.sim.plant.NOISE_GROUPS."""
    from ._validate import did_you_mean
    from .sim.plant import NOISE_GROUPS

    expected = f"expected GROUP=STD[,GROUP=STD...] with STD a finite number >= 0 and GROUP one of {', '.join(NOISE_GROUPS)}"
    out: dict[str, float] = {}
    for item in text.split(","):
        key, eq, value = (part.strip() for part in item.partition("="))
        if not eq:
            raise argparse.ArgumentTypeError(f"{expected}, got {item.strip()!r} (no '=')")
        if key not in NOISE_GROUPS:
            raise argparse.ArgumentTypeError(f"unknown group {key!r}{did_you_mean(key, NOISE_GROUPS)}; {expected}")
        if key in out:
            raise argparse.ArgumentTypeError(f"group {key!r} given twice; {expected}")
        try:
            std = float(value)
        except ValueError:
            std = math.nan
        if not math.isfinite(std) or std < 0:
            raise argparse.ArgumentTypeError(f"{expected}, got {key}={value!r}")
        out[key] = std
    return out


# -- output paths, checked before any work --------------------------------------------------


def _output_file(option: str, value: str | None, default_name: str) -> Path:
    """The file an output option names (``.npz`` appended when missing), checked writable.

    An existing folder, or a value ending in '/', means ``FOLDER/<default_name>``.
    """
    from .trajectory import npz_path

    if value is None:
        path = Path(default_name)
    elif value.endswith(("/", os.sep)) or Path(value).is_dir():
        path = Path(value) / default_name
    else:
        path = Path(value)
    path = npz_path(path)
    if path.is_dir():
        raise _BadOption(option, f"expected a file name, got {path}, an existing folder")
    _check_folder(option, path.parent)
    return path


def _output_folder(option: str, value: str) -> Path:
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise _BadOption(option, f"expected a folder for the figures, got {path}, an existing file")
    _check_folder(option, path)
    return path


def _output_html(option: str, value: str, default_name: str) -> Path:
    """The HTML file an option names (``.html`` appended when missing; an existing folder or a
    value ending in '/' means ``FOLDER/<default_name>``), checked writable."""
    if value.endswith(("/", os.sep)) or Path(value).is_dir():
        path = Path(value) / default_name
    else:
        path = Path(value)
    if path.suffix.lower() not in (".html", ".htm"):
        path = path.with_name(path.name + ".html")
    if path.is_dir():
        raise _BadOption(option, f"expected a file name, got {path}, an existing folder")
    _check_folder(option, path.parent)
    return path


def _write_view(option: str, view_path: Path, source: Path, robot, markers, log) -> str | int:
    """Write the 3D replay of a saved file (``--view`` of solve / simulate); returns its path,
    or the exit code after a one-line error."""
    from .replay import write_replay_of_file

    try:
        out = write_replay_of_file(source, view_path, robot=robot, markers=markers)
    except OSError as err:
        return _fail(f"{option}: cannot write {view_path}: {err.strerror or err}", EXIT_BAD_INPUT)
    log(f"3D replay: {out} (open it in a browser; no server needed)")
    return str(out)


def _output_video(option: str, value: str, default_name: str) -> Path:
    """The video file an option names (.mp4 or .gif; an existing folder or a value ending in
    '/' means ``FOLDER/<default_name>``), checked writable, with its encoder and an offscreen
    OpenGL context tried now (before any solve)."""
    from .sim import video

    path = Path(value) / default_name if value.endswith(("/", os.sep)) or Path(value).is_dir() else Path(value)
    try:
        video.check_output_format(path)
        _check_folder(option, path.parent)
        video.check_gl()
    except (ValueError, video.VideoUnavailable) as err:
        raise _BadOption(option, str(err)) from None
    return path


def _write_video(option: str, path: Path, desc, runs, log) -> str | int:
    """Render ``runs`` [(t, xs), ...] side by side into ``path``; its path, or an exit code."""
    import time

    from .sim import video

    start = time.perf_counter()
    try:
        frames = video.render_runs(desc, runs, fps=VIDEO_FPS)
        out = video.write_video(path, frames, VIDEO_FPS)
    except video.VideoUnavailable as err:
        return _fail(f"{option}: {err}", EXIT_BAD_INPUT)
    except OSError as err:
        return _fail(f"{option}: cannot write {path}: {err.strerror or err}", EXIT_BAD_INPUT)
    log(f"video: {out} ({len(frames)} frames at {VIDEO_FPS:g} fps, {' | '.join(['plan', 'closed loop'][:len(runs)])}; "
        f"{time.perf_counter() - start:.1f} s)")
    return str(out)


VIDEO_FPS = 30.0


def _check_folder(option: str, folder: Path) -> None:
    """``folder`` exists and is writable, or can be created (its first existing parent is a
    writable folder)."""
    folder = Path(folder) if str(folder) else Path(".")
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise _BadOption(option, f"cannot create the folder {folder}: {probe} is a file")
    if not os.access(probe, os.W_OK | os.X_OK):
        what = f"the folder {probe} is not writable" if probe == folder else f"cannot create {folder}: {probe} is not writable"
        raise _BadOption(option, what)


def _mission_names() -> str:
    """``  name  description`` lines of the bundled missions, for --help (no robot is loaded)."""
    from ._validate import bundled_yaml_files

    lines = []
    files = bundled_yaml_files(_MISSION_LIBRARY)
    width = max([len(name) for name in files] + [14]) + 2  # the longest name and two spaces
    for name, file in files.items():
        description = ""
        try:
            import yaml

            description = str((yaml.safe_load(file.read_text()) or {}).get("description", ""))
        except Exception:  # help text only: never fail on it
            pass
        lines.append(_wrap(f"{name:{width}s}{description}", "  ", hanging=width))
    return "\n".join(lines)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("borinot_jax")
    except PackageNotFoundError:
        return "unknown (not installed)"


def _setup_jax(args):
    """Pin the process, configure JAX; returns the solver program store (None with --no-cache).

    The XLA compilation cache keeps compiled executables; the program store beside it
    (``<cache>/borinot-programs``) keeps the solver's exported programs, so a warm start
    skips tracing and lowering (``borinot_jax.solvers.programs``).
    """
    from ._cpu import configure_cpu_process

    configure_cpu_process()
    import jax

    jax.config.update("jax_enable_x64", not getattr(args, "float32", False))
    if getattr(args, "no_cache", False):
        return None
    from .solvers.programs import ProgramStore

    cache = args.cache_dir or os.environ.get("BORINOT_CACHE_DIR") or str(Path.home() / ".cache" / "borinot_jax" / "xla")
    jax.config.update("jax_compilation_cache_dir", cache)
    # every program, the small ones too: each costs a compile on every start otherwise
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    if os.environ.get("BORINOT_PROGRAM_STORE", "1") == "0":  # benchmarks/bench_startup.py compares the routes
        return None
    return ProgramStore(Path(cache) / "borinot-programs", executables=os.environ.get("BORINOT_PROGRAM_EXECUTABLES", "1") != "0")


def _log(args):
    """Progress printer: stdout, or stderr with --json (stdout's last line is then the summary)."""
    stream = sys.stderr if getattr(args, "json", False) else sys.stdout
    return lambda *a: print(*a, file=stream, flush=True)


def _fail(message: str, code: int) -> int:
    print(f"error: {message}", file=sys.stderr)
    return code


def cmd_missions(args) -> int:
    from .missions import bundled_missions, load_mission

    print(f"{'mission':16s} {'nodes':>5s} {'time [s]':>8s}  description")
    for name in bundled_missions():
        spec = load_mission(name)
        print(f"{name:16s} {spec.n_nodes:5d} {spec.duration_s:8.2f}  {spec.description}")
    return EXIT_OK


def cmd_validate(args) -> int:
    """Validate mission files (and the robots and trajectory files they name); compiles nothing."""
    from ._validate import ConfigError
    from .missions import load_mission

    bad = 0
    for name in args.files:
        try:
            spec = load_mission(name)
        except ConfigError as err:
            print(f"error: {err}", file=sys.stderr)
            bad += 1
            continue
        if not args.quiet:
            print(f"ok: {spec.source}: mission {spec.name}, {spec.n_nodes} nodes x {spec.dt * 1e3:g} ms "
                  f"({spec.duration_s:.2f} s), robot {spec.robot.description.name}, {spec.solver_kind}, "
                  f"max_iter {spec.max_iter}")
    return EXIT_BAD_INPUT if bad else EXIT_OK


def _controls_within_bounds(model, us):
    """(us clipped to the model's control bounds, largest violation, (node, control) of it)."""
    import numpy as np

    lb, ub = np.asarray(model.u_lb, float), np.asarray(model.u_ub, float)
    clipped = np.clip(us, lb, ub)
    excess = np.abs(np.asarray(us, float) - clipped)
    if excess.size == 0:
        return clipped, 0.0, (0, 0)
    k, i = np.unravel_index(int(np.argmax(excess)), excess.shape)
    return clipped, float(excess[k, i]), (int(k), int(i))


def _saturation_hint(model, us, u_lb, u_ub) -> str | None:
    """Where the controls sat on their bounds, as a hint (an unreachable waypoint or target
    under the thrust / torque limits looks like this), or None."""
    import numpy as np

    us, lb, ub = (np.asarray(a, float) for a in (us, u_lb, u_ub))
    span = np.maximum(ub - lb, 1e-12)
    at_bound = (us - lb < 1e-3 * span) | (ub - us < 1e-3 * span)
    parts = []
    for name, cols in (("a rotor thrust", slice(0, model.nr)), ("a joint torque", slice(model.nr, None))):
        frac = float(np.mean(np.any(at_bound[:, cols], axis=1))) if at_bound[:, cols].size else 0.0
        if frac >= 0.25:
            parts.append(f"{name} is at its bound on {100 * frac:.0f} % of the nodes")
    if not parts:
        return None
    return ("hint: " + " and ".join(parts) + ": a waypoint or target may be unreachable within the "
            "actuator limits in the time given (lengthen the stage, move the target, or check the limits)")


def _failure_hint(status, saturation: str | None) -> str | None:
    """A hint for a solve that did not converge (``saturation``: :func:`_saturation_hint`'s)."""
    from . import solvers

    if status in (solvers.Status.CONVERGED, solvers.Status.INTERRUPTED):
        return None
    if status == solvers.Status.NONFINITE:
        return ("hint: NaN or inf appeared in the problem: check the mission's references and weights "
                "(a frame target the robot cannot express, a zero quaternion)")
    if saturation:
        return saturation
    if status == solvers.Status.MAX_ITERATIONS:
        return "hint: raise --max-iter, or warm-start the mission (initial_guess)"
    if status == solvers.Status.STALLED:
        return ("hint: the solver found no descent from this trajectory (it is not a proven optimum): "
                "warm-start the mission from another guess (initial_guess), or lengthen the stage "
                "whose controls sit on their bounds")
    return None


def cmd_solve(args) -> int:
    from ._validate import ConfigError

    try:
        from .missions import load_mission

        spec = load_mission(args.mission)  # validated before any JAX runs
        out_path = _output_file("--out", args.out, f"{spec.name}.npz")
        plot_dir = _output_folder("--plot", args.plot) if args.plot else None
        view_path = _output_html("--view", args.view, f"{spec.name}.html") if args.view else None
        video_path = _output_video("--video", args.video, f"{spec.name}.mp4") if args.video else None
    except (ConfigError, _BadOption) as err:
        return _fail(str(err), EXIT_BAD_INPUT)
    store = _setup_jax(args)
    from ._cpu import relax_gc_for_tracing

    relax_gc_for_tracing()
    import dataclasses

    import jax.numpy as jnp
    import numpy as np

    from . import solvers, trajectory
    from .analysis import analyse
    from .dynamics.model import build_model
    from .missions.compile import compile_for_store, make_solver, program_max_iter

    log = _log(args)
    desc = spec.robot.description
    log(f"mission {spec.name}: {spec.n_nodes} nodes x {spec.dt * 1e3:g} ms ({spec.duration_s:.2f} s), "
        f"robot {desc.name}, {spec.integrator}, solver {spec.solver_kind}")
    # The compiled program depends on the mission's structure only (its iteration limit
    # rounded up to a bucket); --max-iter and the mission's limit stop the host loop.
    max_iter = args.max_iter if args.max_iter is not None else spec.max_iter
    solver = make_solver(spec, program_max_iter(max(spec.max_iter, max_iter)))
    model = build_model(desc).astype(jnp.float32) if args.float32 else None
    mission = compile_for_store(spec, solver, store, model)

    def compiled(seconds):
        log(f"compiled in {seconds:.1f} s")
        if not args.quiet:
            log(solvers.ITERATION_HEADER)

    sol, compile_s, solve_s = solvers.solve_with_progress(
        mission.problem, solver, mission.xs_init, mission.us_init, on_compiled=compiled,
        on_iteration=None if args.quiet else (lambda record: log(record.line())), max_iter=max_iter, store=store)
    status = solvers.Status(int(sol.status))
    xs, us = mission.trim(sol.xs, sol.us)
    m = mission.model
    us, excess, (k, i) = _controls_within_bounds(m, us)
    metadata = {**trajectory.solution_metadata(mission, sol), "solver": str(spec.solver_kind), "compile_s": compile_s,
                "solve_s": solve_s, "controls_clipped_by": excess}
    K = np.asarray(sol.K)[: mission.n_nodes]

    if status == solvers.Status.INTERRUPTED:
        try:
            out = trajectory.save_trajectory(out_path, xs, us, spec.dt, t=mission.times, K=K, metadata=metadata)
        except OSError as err:
            return _fail(f"--out: cannot write {out_path}: {err.strerror or err}", EXIT_BAD_INPUT)
        log(f"interrupted after {int(sol.iterations)} iterations (cost {float(sol.cost):.6g}): saved the last iterate "
            f"to {out} with status interrupted")
        if args.json:
            print(json.dumps({"status": "interrupted", "cost": float(sol.cost), "iterations": int(sol.iterations),
                              "nodes": spec.n_nodes, "compile_s": compile_s, "solve_s": solve_s, "out": str(out),
                              "plots": [], "mission": spec.name, "stop": float(sol.stop), "gap": float(sol.gap)}))
        return EXIT_INTERRUPTED

    log(f"{status.name.lower()} after {int(sol.iterations)} iterations in {solve_s:.3f} s: cost {float(sol.cost):.6g}, "
        f"stop {float(sol.stop):.2e}, max gap {float(sol.gap):.2e}")
    from .missions.task_report import DEFAULT_MISS_TOLERANCE_M, task_misses

    u_lb, u_ub = mission.control_bounds()
    saturation = _saturation_hint(m, us, u_lb, u_ub)
    if status != solvers.Status.CONVERGED:
        log(f"warning: {status.message}")
        hint = _failure_hint(status, saturation)
        if hint:
            log(hint)
    misses = task_misses(spec, xs)  # a converged compromise is not a reached target
    for miss in misses:
        log(f"warning: target missed by more than {DEFAULT_MISS_TOLERANCE_M:g} m: {miss.line()}")
    if misses and status == solvers.Status.CONVERGED:
        log("the solver converged to a compromise: the mission's targets are not all reachable as weighted"
            + (f"; {saturation}" if saturation else ""))
    metadata["task_misses"] = [dataclasses.asdict(miss) for miss in misses]
    clipped = excess > 1e-9
    if clipped:
        names = list(m.rotor_names) + list(m.joint_names)
        log(f"warning: the {spec.solver_kind} solution leaves the control bounds by up to {excess:.4g} ({names[i]} at "
            f"node {k}); the saved controls are clipped to their bounds, the saved states are the solver's "
            f"(solver kind box_fddp or box_ddp enforces the bounds)")

    power = desc.power_model
    if power is None:
        log(f"no power model declared for robot {desc.name} (key power_model of {desc.source or 'its platform file'}): "
            "no energy, peak power or power_energy.png")
    elif args.battery_voltage is not None:
        power = dataclasses.replace(power, battery_voltage_v=args.battery_voltage)
    a = analyse(m, xs, us, spec.dt, power)
    summary = a.summary()
    metadata.update(summary)
    forces = mission.contact_forces(xs, us)
    contact_arrays = {}
    if forces is not None:
        contact_arrays = dict(contact_forces=forces[0], contact_active=forces[1])
        metadata["contacts"] = mission.contact_table()
    try:
        out = trajectory.save_trajectory(out_path, xs, us, spec.dt, t=mission.times, K=K, metadata=metadata,
                                         **contact_arrays)
    except OSError as err:
        return _fail(f"--out: cannot write {out_path}: {err.strerror or err}", EXIT_BAD_INPUT)
    energy = "" if power is None else (f"energy {summary['energy_kj']:.2f} kJ, "
                                       f"peak power {summary['peak_power_w']:.0f} W, ")
    log(f"saved {out}  ({energy}peak pitch {summary['peak_pitch_deg']:.1f} deg)")
    plots = []
    if plot_dir is not None:
        from .plots import mission_figures

        stages = [(s.name, t0, t1, s.kind) for s, (t0, t1) in zip(spec.stages, spec.stage_times(), strict=True)]
        try:
            plots = [str(p) for p in mission_figures(a, stages, plot_dir, spec.name, np.asarray(m.thrust_bounds),
                                                     np.asarray(m.torque_bounds), m.joint_names)]
            if forces is not None:
                from .plots import contact_figure

                plots.append(str(contact_figure(mission.times[:-1], *forces, mission.contact_table(), stages,
                                                plot_dir / "contact_forces.png", spec.name)))
        except OSError as err:
            return _fail(f"--plot: cannot write the figures into {plot_dir}: {err.strerror or err}", EXIT_BAD_INPUT)
        log(f"figures: {', '.join(plots)}")
    view = None
    if view_path is not None:
        from .replay import mission_markers

        view = _write_view("--view", view_path, out, desc, mission_markers(spec), log)
        if isinstance(view, int):
            return view
    video = None
    if video_path is not None:
        video = _write_video("--video", video_path, desc, [(np.asarray(mission.times), np.asarray(xs))], log)
        if isinstance(video, int):
            return video
    verdict = "task_missed" if misses and status == solvers.Status.CONVERGED else status.name.lower()
    if args.json:
        print(json.dumps({"status": verdict, "cost": float(sol.cost), "iterations": int(sol.iterations),
                          "nodes": spec.n_nodes, "compile_s": compile_s, "solve_s": solve_s, "out": str(out),
                          "plots": plots, "view": view, "video": video, "mission": spec.name, "stop": float(sol.stop), "gap": float(sol.gap),
                          "bound_violation": float(sol.bound_violation), "solver": str(spec.solver_kind),
                          "controls_clipped_by": excess, "task_misses": metadata["task_misses"], **summary}))
    return EXIT_OK if status == solvers.Status.CONVERGED and not clipped and not misses else EXIT_NOT_CONVERGED


# PlantOptions fields -> the simulate options that set them (for messages)
_PLANT_OPTIONS = {"mass_scale": "--mass-scale", "rotor_time_constant_s": "--rotor-lag", "delay_s": "--delay",
                  "noise_std": "--noise", "disturbances": "--disturbance", "seed": "--seed"}


def _plant_options(args):
    """PlantOptions of the simulate options; a bad value is a _BadOption naming the option."""
    from .sim.plant import Disturbance, PlantOptionError, PlantOptions

    disturbances = tuple(Disturbance(v[0], v[1], tuple(v[2:5]), tuple(v[5:8]) if len(v) == 8 else (0.0, 0.0, 0.0))
                         for v in args.disturbance or ())
    try:
        return PlantOptions(mass_scale=args.mass_scale, rotor_time_constant_s=args.rotor_lag, noise_std=args.noise,
                            delay_s=args.delay, disturbances=disturbances, seed=args.seed)
    except PlantOptionError as err:
        field = err.field.split(".")[0].split("[")[0]
        option = _PLANT_OPTIONS.get(field, field)
        if field == "disturbances" and "[" in err.field:
            option += f" #{int(err.field.split('[')[1].split(']')[0]) + 1}"
        raise _BadOption(option, err.expectation) from None


def solve_offline(spec, store, log):
    """Solve a mission offline for a closed loop (``simulate``, ``fly``): returns
    ``(mission, xs, us)`` trimmed to the mission's nodes with controls inside their bounds, or
    the exit code after a logged reason (interrupted, not converged, bounds left)."""
    from . import solvers
    from .missions.compile import compile_for_store, make_solver, program_max_iter

    solver = make_solver(spec, program_max_iter(spec.max_iter))
    mission = compile_for_store(spec, solver, store)
    log(f"offline: solving {spec.name} ({spec.n_nodes} nodes, {spec.solver_kind}) ...")
    sol, compile_s, solve_s = solvers.solve_with_progress(mission.problem, solver, mission.xs_init, mission.us_init,
                                                          max_iter=spec.max_iter, store=store)
    off_status = solvers.Status(int(sol.status))
    if off_status == solvers.Status.INTERRUPTED:
        log(f"interrupted during the offline solve (after {int(sol.iterations)} iterations): nothing saved")
        return EXIT_INTERRUPTED
    log(f"offline: {off_status.name.lower()}, cost {float(sol.cost):.6g}, {int(sol.iterations)} iterations "
        f"(compile {compile_s:.1f} s, solve {solve_s:.3f} s)")
    if off_status != solvers.Status.CONVERGED:
        log(f"error: the offline problem did not converge ({off_status.message})")
        return EXIT_NOT_CONVERGED
    xs, us = mission.trim(sol.xs, sol.us)
    us, excess, _ = _controls_within_bounds(mission.model, us)
    if excess > 1e-9:
        log(f"error: the offline {spec.solver_kind} solution leaves the control bounds by up to {excess:.4g}; "
            "use solver kind box_fddp or box_ddp")
        return EXIT_NOT_CONVERGED
    return mission, xs, us


def cmd_simulate(args) -> int:
    from ._validate import ConfigError

    try:
        from .missions import load_mission

        spec = load_mission(args.mission)
        scene = ()
        if spec.contacts:
            if args.controller != "rail":
                raise _BadOption("--controller", f"expected 'rail' for a mission with contact phases ({spec.name}: the "
                                                 "Rail-MPC follows the plan's contact schedule), got " + repr(args.controller))
            from .sim.mujoco_model import scene_of

            try:
                scene = scene_of(spec)  # MuJoCo's walls, ground and rails, before any solve
            except ValueError as err:
                raise ConfigError(spec.source, "contacts", f"{err}: the closed loop needs a MuJoCo surface for each "
                                  "contact") from None
        if args.integrator is not None and args.integrator != spec.integrator:
            import dataclasses

            spec = dataclasses.replace(spec, integrator=args.integrator)
        out_path = _output_file("--out", args.out, f"{spec.name}_closed_loop.npz")
        plot_dir = _output_folder("--plot", args.plot) if args.plot else None
        view_path = _output_html("--view", args.view, f"{spec.name}_closed_loop.html") if args.view else None
        video_path = (_output_video("--video", args.video, f"{spec.name}_closed_loop.mp4") if args.video else None)
        if spec.duration_s + args.extra_time > MAX_SIMULATED_S:
            raise _BadOption("--extra-time", f"expected the closed loop (mission {spec.duration_s:.2f} s + --extra-time "
                                             f"{args.extra_time:g} s) to last at most {MAX_SIMULATED_S:g} s")
        opts = _plant_options(args)
    except (ConfigError, _BadOption) as err:
        return _fail(str(err), EXIT_BAD_INPUT)
    store = _setup_jax(args)
    from ._cpu import relax_gc_for_tracing

    relax_gc_for_tracing()
    import numpy as np

    from . import mpc as bm
    from . import trajectory
    from .analysis import frame_translation_errors
    from .sim.closed_loop import plan_contacts, run_closed_loop
    from .sim.plant import MujocoPlant

    log = _log(args)
    solved = solve_offline(spec, store, log)
    if isinstance(solved, int):
        return solved
    mission, xs, us = solved
    kw = dict(iterations=args.iters, horizon=args.horizon)
    if args.controller == "rail":
        ctrl = bm.rail_mpc(mission.model, xs, us, spec.dt, mission.u_hover, integrator=spec.integrator,
                           contact_plan=mission.contact_plan(xs, us),
                           control_bounds=mission.control_bounds() if args.bounds == "plan" else None, **kw)
    elif args.controller == "weighted":
        ctrl = bm.weighted_mpc(mission, xs, us, **kw)
    elif args.controller == "carrot":
        ctrl = bm.carrot_mpc(mission, xs, us, **kw)
    else:
        ctrl = bm.task_mpc(mission, xs, us, **kw)
    plant = MujocoPlant(spec.robot.description, xs[0], opts, scene=scene)
    t0 = time.perf_counter()
    ctrl.compile(xs[0])
    log(f"MPC ({args.controller}, {args.horizon} x {ctrl.config.dt * 1e3:g} ms, {args.iters} iteration(s)) compiled in "
        f"{time.perf_counter() - t0:.1f} s; running the closed loop for {spec.duration_s + args.extra_time:.2f} s ...")
    try:
        res = run_closed_loop(ctrl, plant, spec.duration_s + args.extra_time, tracking_mode=args.tracking)
    except KeyboardInterrupt:
        log("interrupted during the closed loop: nothing saved")
        return EXIT_INTERRUPTED
    summary = res.summary()
    ee = frame_translation_errors(mission, res.t, res.xs)
    if ee is not None:
        summary["ee_rms_m"], summary["ee_max_m"] = ee
    if plant.surfaces:
        from .sim.closed_loop import contact_tracking

        summary["contacts"] = contact_tracking(mission, xs, us, res)
    summary["status"] = "ok" if summary["fallbacks"] == 0 and np.all(np.isfinite(res.xs)) else "fallbacks"
    sm = summary["solve_ms"]
    log(f"base position error vs reference: RMS {summary['pos_rms_m'] * 100:.2f} cm, max {summary['pos_max_m'] * 100:.2f} cm")
    if ee is not None:
        log(f"end-effector error in EE tasks: RMS {ee[0] * 100:.2f} cm, max {ee[1] * 100:.2f} cm")
    log(f"MPC solve [ms]: median {sm['median']:.2f}, p90 {sm['p90']:.2f}, p99 {sm['p99']:.2f}, max {sm['max']:.2f}; "
        f"overruns of {1e3 / 100:.0f} ms: {summary['overruns']}/{summary['ticks']}; fallbacks {summary['fallbacks']}; "
        f"saturated {100 * summary['saturation_fraction']:.1f} % of control updates")
    for name, c in summary.get("contacts", {}).items():
        log(f"contact {name}: touch-down {c['touch_measured_s']:.3f} s (planned {c['touch_planned_s']:.3f} s); force error "
            f"RMS {c['force_error_rms_n']:.2f} N, max {c['force_error_max_n']:.2f} N; normal force {c['normal_force_plant_mean_n']:.2f} N "
            f"(planned {c['normal_force_plan_mean_n']:.2f} N); touching {100 * c['contact_fraction']:.0f} % of the planned phase")
    metadata = {"mission": spec.name, "source": spec.source, "robot": spec.robot.description.name,
                "controller": args.controller, "mpc_period_s": res.mpc_period_s, **summary}
    try:
        out = trajectory.save_closed_loop(out_path, res, metadata)
    except OSError as err:
        return _fail(f"--out: cannot write {out_path}: {err.strerror or err}", EXIT_BAD_INPUT)
    summary["out"] = str(out)
    log(f"saved {out}")
    plots = []
    if plot_dir is not None:
        from .plots import closed_loop_figures

        try:
            plots = [str(p) for p in closed_loop_figures(res, plot_dir, f"{spec.name} ({args.controller} MPC)",
                                                         mission.model, plan_contacts(mission, xs, us, plant.surfaces))]
        except OSError as err:
            return _fail(f"--plot: cannot write the figures into {plot_dir}: {err.strerror or err}", EXIT_BAD_INPUT)
        log(f"figures: {', '.join(plots)}")
    summary["plots"] = plots
    if view_path is not None:
        from .replay import mission_markers

        view = _write_view("--view", view_path, out, spec.robot.description, mission_markers(spec), log)
        if isinstance(view, int):
            return view
        summary["view"] = view
    if video_path is not None:  # the plan and the closed loop side by side
        video = _write_video("--video", video_path, spec.robot.description,
                             [(np.asarray(mission.times[: len(xs)]), np.asarray(xs)), (res.t, res.xs)], log)
        if isinstance(video, int):
            return video
        summary["video"] = video
    if args.json:
        print(json.dumps(summary))
    return EXIT_OK if summary["status"] == "ok" else EXIT_NOT_CONVERGED


def cmd_view(args) -> int:
    """Write the 3D replay of a trajectory or closed-loop file; every input checked first."""
    from ._validate import ConfigError
    from .trajectory import npz_path

    try:
        given = Path(args.file)
        source = given if given.is_file() or given.suffix == ".mcap" else npz_path(given)
        if not source.is_file():
            raise _BadOption("FILE", f"no such file: {given}" + ("" if given == source else f" (nor {source})"))
        out = None if args.video and not args.html else \
            _output_html("--html", args.html or str(source.with_suffix(".html")), f"{source.stem}.html")
        video_path = _output_video("--video", args.video, f"{source.stem}.mp4") if args.video else None
        from .replay import mission_markers, replay_input

        if source.suffix == ".mcap":  # a flight log of the onboard runtime
            from borinot_runtime.log_view import replay_input_of_log

            r = replay_input_of_log(source, args.robot)
        else:
            r = replay_input(source, args.robot)
        markers, note = [], None
        mission = args.mission or r.mission
        if mission:
            from .missions import load_mission

            try:
                markers = mission_markers(load_mission(mission))
            except ConfigError as err:
                if args.mission:
                    raise
                note = f"note: no mission targets drawn ({err})"
    except (ConfigError, _BadOption) as err:
        return _fail(str(err), EXIT_BAD_INPUT)
    if note:
        print(note, file=sys.stderr)
    from .replay import write_replay

    if out is not None:
        try:
            path = write_replay(out, r.robot, r.t, r.xs, thrusts=r.thrusts, x_ref=r.x_ref, markers=markers,
                                contacts=r.contacts, title=r.title, max_fps=args.max_fps)
        except OSError as err:
            return _fail(f"--html: cannot write {out}: {err.strerror or err}", EXIT_BAD_INPUT)
        contacts = f", {len(r.contacts)} contacts" if r.contacts else ""
        print(f"3D replay: {path} ({len(markers)} targets{contacts}; open it in a browser, no server needed)")
    if video_path is not None:  # a closed loop or a flight: its reference and itself side by side
        runs = [(r.t, r.xs)] if r.x_ref is None else [(r.t, r.x_ref), (r.t, r.xs)]
        video = _write_video("--video", video_path, r.robot, runs, print)
        if isinstance(video, int):
            return video
    return EXIT_OK


def _study_table(summary: dict) -> list[str]:
    """The summary table of ``borinot study``: one row per design (sorted by the first mission's cost)."""
    names = summary["parameters"]
    rows = summary["designs"]
    if not rows:
        return []
    missions = list(rows[0]["metrics"])
    metrics = [k for k in rows[0]["metrics"][missions[0]] if not k.endswith("_exact") and k != "converged"]
    head = [f"{n:>12.12s}" for n in names] + [f"{m[:7]}:{k[:14]:>14s}" for m in missions for k in metrics] + ["  status"]
    lines = ["  ".join(head)]
    for r in sorted(rows, key=lambda r: tuple(r["design"][n] for n in names)):
        cells = [f"{r['design'][n]:12.5g}" for n in names]
        cells += [f"{r['metrics'][m][k]:22.6g}" for m in missions for k in metrics]
        cells.append("  " + ",".join(str(r["status"][m]) for m in missions))
        lines.append("  ".join(cells))
    return lines


def cmd_study(args) -> int:
    """Run a design study (see borinot_jax.studies)."""
    import json

    from ._validate import ConfigError

    try:
        from .studies import load_study

        spec = load_study(args.study)  # the study and its missions validated before any JAX runs
        out_dir = _output_folder("--out", args.out or spec.name)
    except (ConfigError, _BadOption) as err:
        return _fail(str(err), EXIT_BAD_INPUT)
    cluster = None
    if args.distributed:
        from ._distributed import cluster_config

        try:
            cluster = cluster_config(args.coordinator, args.num_processes, args.process_id,
                                     args.heartbeat_timeout, args.init_timeout)
        except ValueError as err:
            return _fail(f"borinot study --distributed: {err}", EXIT_BAD_INPUT)
        if not os.environ.get(_WORKER_ENV):  # this process supervises; a child does the work
            return _supervise_study(args, cluster, out_dir)
    elif any(v is not None for v in (args.coordinator, args.num_processes, args.process_id)):
        return _fail("borinot study: --coordinator, --num-processes and --process-id need --distributed", EXIT_BAD_INPUT)
    if args.device == "gpu":
        os.environ.setdefault("BORINOT_NO_PIN", "1")
    else:  # a GPU host runs the study on its CPU when asked to
        os.environ.setdefault("JAX_PLATFORMS", "cpu")
        if cluster is not None:  # several processes on one host: one core each
            _pin_local_rank(cluster)
    args.no_cache = getattr(args, "no_cache", False)
    _setup_jax(args)
    import jax

    if cluster is not None:
        from ._distributed import initialize

        try:
            initialize(cluster)
        except Exception as err:  # noqa: BLE001  (a coordinator that never answered, a port in use)
            return _fail(f"borinot study --distributed: could not join the run (coordinator "
                         f"{cluster.coordinator or 'from the cluster environment'}): {type(err).__name__}: "
                         f"{str(err).splitlines()[0] if str(err) else ''}", EXIT_PROCESS_LOST)

    if args.device == "gpu" and jax.default_backend() != "gpu":
        return _fail(f"--device gpu: no GPU is visible to JAX (backend {jax.default_backend()!r})", EXIT_BAD_INPUT)
    from ._cpu import relax_gc_for_tracing
    from .studies.run import RESULTS_FILE, run_study

    relax_gc_for_tracing()
    log = _log(args)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        summary = run_study(spec, out_dir, log)
    except KeyboardInterrupt:
        log(f"interrupted: the designs evaluated so far are in {out_dir / RESULTS_FILE}; run again to resume")
        return EXIT_INTERRUPTED
    except Exception as err:  # a collective whose peer went away raises before JAX's service ends us
        if cluster is None or os.environ.get("BORINOT_DEBUG"):
            raise
        _fail(f"borinot study --distributed: the run failed on process {jax.process_index()} of "
              f"{jax.process_count()}: {type(err).__name__}: {(str(err).splitlines() or [''])[0][:300]}. The "
              f"designs computed so far are in {out_dir / RESULTS_FILE} (on process 0's host); run the same "
              f"command again on every host to resume", EXIT_PROCESS_LOST)
        _exit_now(EXIT_PROCESS_LOST)  # not through JAX's shutdown: it would wait for the lost process
    runner = summary.pop("_runner")
    code = EXIT_OK if summary["status"] == "ok" else EXIT_NOT_CONVERGED
    if not runner.first:  # process 0 reports, plots and writes the summary
        jax.distributed.shutdown()  # waits for the others (a barrier): no process leaves early
        return code
    for line in _study_table(summary):
        log(line)
    opt = summary.get("optimise")
    if opt:
        log(f"optimise ({opt['method']}): {opt['message']}; {opt['evaluations']} evaluations, objective "
            f"{opt['objective']:.6g} at {opt['design']}")
    gc = summary.get("gradient_check")
    if gc:
        log(f"gradient check: worst relative error {gc['worst_relative_error']:.2e} over {len(gc['rows'])} gradients")
    if summary["best"]:
        log(f"best design: {summary['best']['design']}")
    if not args.no_plot:
        from .studies.plots import study_figures

        try:
            for f in study_figures(summary, runner, out_dir):
                log(f"wrote {f}")
        except OSError as err:
            return _fail(f"--out: cannot write the figures into {out_dir}: {err.strerror or err}", EXIT_BAD_INPUT)
    from ._atomic import atomic_file

    with atomic_file(out_dir / "summary.json") as f:
        f.write(json.dumps(summary, indent=1, default=float).encode())
    log(f"wrote {out_dir / 'summary.json'} ({summary['wall_s']:.1f} s)")
    if args.json:
        print(json.dumps({k: summary[k] for k in ("status", "study", "parameters", "designs", "best", "wall_s")}
                         | {k: summary[k] for k in ("optimise", "gradient_check") if k in summary}, default=float),
              flush=True)
    if cluster is not None:
        jax.distributed.shutdown()
    return code


def _exit_now(code: int) -> None:
    """End this process at once (outputs flushed), skipping the interpreter's teardown."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except OSError:  # a closed pipe: nothing more can be said
        pass
    os._exit(code)


def _pin_local_rank(cluster) -> None:
    """Several CPU processes of a distributed study on one host: each on its own core, by its
    local rank (SLURM_LOCALID, OMPI_COMM_WORLD_LOCAL_RANK, or the process id when the
    coordinator is this host's loopback), unless it was already given fewer cores (taskset)."""
    if os.environ.get("BORINOT_NO_PIN") or not hasattr(os, "sched_getaffinity"):
        return
    allowed = sorted(os.sched_getaffinity(0))
    rank = os.environ.get("SLURM_LOCALID") or os.environ.get("OMPI_COMM_WORLD_LOCAL_RANK")
    if rank is None and cluster.coordinator and cluster.coordinator.rpartition(":")[0] in ("127.0.0.1", "localhost", "[::1]"):
        rank = cluster.process_id
    if rank is not None and len(allowed) > 1:
        os.sched_setaffinity(0, {allowed[int(rank) % len(allowed)]})


def _supervise_study(args, cluster, out_dir: Path) -> int:
    """``borinot study --distributed``: the same command in a child process (the one that joins
    the JAX run), supervised: when JAX ends it because another process was lost, one error line
    says so and how to resume (the results file keeps every design computed so far)."""
    from ._supervisor import run_supervised, worker_env
    from .studies.run import RESULTS_FILE

    rank = cluster.process_id if cluster.process_id is not None else (
        os.environ.get("SLURM_PROCID") or os.environ.get("OMPI_COMM_WORLD_RANK") or f"pid{os.getpid()}")
    of = f" of {cluster.num_processes}" if cluster.num_processes else ""
    log_path = out_dir / "logs" / f"process-{rank}.log"
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        ending = run_supervised([sys.executable, "-m", "borinot_jax.cli", *args.argv], worker_env({_WORKER_ENV: "1"}),
                                log_path)
    except OSError as err:
        return _fail(f"--out: cannot write {log_path}: {err.strerror or err}", EXIT_BAD_INPUT)
    code = ending.returncode
    if code in (EXIT_OK, EXIT_NOT_CONVERGED, EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_PROCESS_LOST, EXIT_INTERNAL_ERROR):
        return code  # the worker said what happened itself
    results = out_dir / RESULTS_FILE
    saved = sum(1 for line in results.read_text(errors="replace").splitlines() if line.strip()) if results.exists() else 0
    where = f"{saved} designs are saved in {results}" if saved else f"no design was saved in {results} by this host"
    return _fail(f"borinot study --distributed: process {rank}{of} stopped: {ending.reason()}. {where}; run the same "
                 f"command again on every host to resume (this process's log: {log_path})", EXIT_PROCESS_LOST)


def _add_cache_arguments(p) -> None:
    p.add_argument("--cache-dir", default=None, metavar="DIR",
                   help="XLA compilation cache directory (default: $BORINOT_CACHE_DIR, else ~/.cache/borinot_jax/xla)")
    p.add_argument("--no-cache", action="store_true", help="do not use the compilation cache")


def build_parser() -> argparse.ArgumentParser:
    from ._validate import MAX_ITERATIONS

    fmt = argparse.RawDescriptionHelpFormatter
    ap = _Parser(prog="borinot", description=DESCRIPTION, formatter_class=fmt,
                 epilog=_exit_codes("success (solve: converged; simulate: no MPC fallback; validate: every file valid)",
                                    "not converged (the output is still written)"))
    ap.add_argument("--version", action="version", version=f"borinot {_version()}",
                    help="print the installed borinot_jax version and exit")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    bundled = _mission_names()

    m = sub.add_parser("missions", help="list the bundled missions", formatter_class=fmt,
                       description="List the bundled missions (nodes, duration, description).",
                       epilog=_exit_codes("listed", None))
    m.set_defaults(func=cmd_missions)

    v = sub.add_parser("validate", help="check mission files without solving them", formatter_class=fmt,
                       description=_wrap("Validate mission files (and the robots and trajectory files they name) as "
                                         "'solve' does, without compiling or solving anything: one 'ok:' line per valid "
                                         "file, one 'error:' line (file, key path, expectation) per invalid one."),
                       epilog=_exit_codes("every file is valid", None))
    v.add_argument("files", nargs="+", metavar="MISSION",
                   help="mission .yaml files or bundled mission names")
    v.add_argument("--quiet", action="store_true", help="print only the errors")
    v.set_defaults(func=cmd_validate)

    s = sub.add_parser("solve", help="solve a mission (bundled name or YAML path)", formatter_class=fmt,
                       description="Solve a mission with its solver (default box-FDDP) and save the trajectory.\n\n"
                                   f"bundled missions:\n{bundled}",
                       epilog=_exit_codes("converged", "not converged, a frame target missed by more than 0.1 m (a converged "
                                          "compromise: an unreachable waypoint), or controls clipped to their bounds "
                                          "(fddp/ddp); the trajectory is still saved",
                                          "; the last completed iterate is saved with status interrupted"))
    s.add_argument("mission", help="a bundled mission name (listed above; 'borinot missions') or a mission .yaml file")
    s.add_argument("--out", metavar="FILE",
                   help="trajectory file (.npz appended when missing; default <mission>.npz); an existing folder or a "
                        "name ending in '/' means FOLDER/<mission>.npz")
    s.add_argument("--plot", metavar="DIR", help="write PNG figures into the folder DIR (created if missing)")
    s.add_argument("--view", metavar="FILE.html",
                   help="write a 3D replay of the trajectory: one self-contained HTML page (any browser, offline)")
    s.add_argument("--video", metavar="FILE.mp4",
                   help="render a video of the trajectory with MuJoCo (.mp4 needs ffmpeg, .gif does not; needs an "
                        "offscreen OpenGL: EGL or OSMesa)")
    s.add_argument("--max-iter", type=_int_range(1, MAX_ITERATIONS), default=None, metavar="N",
                   help=f"iteration limit, 1 to {MAX_ITERATIONS} (default: the mission's solver.max_iter, else 200)")
    s.add_argument("--json", action="store_true", help="last stdout line: a JSON summary (progress goes to stderr)")
    s.add_argument("--quiet", action="store_true", help="no per-iteration progress")
    s.add_argument("--float32", action="store_true", help="solve in float32 (default float64)")
    s.add_argument("--battery-voltage", type=_float_range(0.0, positive=True), default=None, metavar="V",
                   help="battery voltage of the power model [V] (default: the platform file's battery_voltage_v; "
                        "used only when the robot declares a power_model)")
    _add_cache_arguments(s)
    s.set_defaults(func=cmd_solve)

    m = sub.add_parser("simulate", help="solve a mission offline, then track it in closed loop in MuJoCo",
                       formatter_class=fmt,
                       description=_wrap("Solve a mission offline, then track it with an MPC in a MuJoCo closed loop "
                                         "and save the log.") + f"\n\nbundled missions:\n{bundled}",
                       epilog=_exit_codes("no MPC fallback", "offline solve not converged, or MPC fallbacks (the log "
                                          "is still written)", "; nothing is saved"))
    m.add_argument("mission", help="a bundled mission name (listed above) or a mission .yaml file")
    m.add_argument("--controller", choices=["rail", "weighted", "carrot", "task"], default="rail",
                   help="MPC: rail (track the offline trajectory), weighted (the mission's own costs, task "
                        "stages weighted in time), carrot (track the reference in task stages and at the horizon "
                        "end) or task (rail plus the mission's task terms as they enter the horizon) "
                        "(default %(default)s)")
    m.add_argument("--integrator", choices=["euler", "rk4"], default=None,
                   help="integrator of the offline plan and the MPC horizon (default: the mission's)")
    m.add_argument("--iters", type=_int_range(1, 1000), default=1, metavar="N",
                   help="solver iterations per MPC tick, 1 to 1000 (default %(default)s)")
    m.add_argument("--horizon", type=_int_range(2, 1000), default=35, metavar="N",
                   help="MPC nodes of 20 ms, 2 to 1000 (default %(default)s)")
    m.add_argument("--tracking", choices=["riccati", "pd"], default="riccati",
                   help="400 Hz tracking feedback (default %(default)s)")
    m.add_argument("--bounds", choices=["plan", "actuator"], default="plan",
                   help="controls the Rail-MPC and its tracking keep: the plan's per-stage bounds (a stage's "
                        "thrust_bounds_n, e.g. the E4 jumps' held thrust) or the actuators' only (default %(default)s)")
    m.add_argument("--mass-scale", type=float, default=1.0, metavar="S",
                   help="plant mass and inertia / model's, > 0 (1.05: +5 %%; default %(default)s)")
    m.add_argument("--rotor-lag", type=float, default=0.0, metavar="TAU",
                   help="rotor first-order time constant [s], >= 0 (Borinot: 0.005; default %(default)s)")
    m.add_argument("--disturbance", action="append", type=_disturbance, metavar="T,D,FX,FY,FZ[,TX,TY,TZ]",
                   help="force pulse on the base from T for D seconds [s, s, N, N m, world frame]; repeatable")
    m.add_argument("--noise", type=_noise, default=None, metavar="GROUP=STD,...",
                   help="state-estimate noise standard deviations, e.g. position_m=0.002,attitude_rad=0.01 "
                        "(groups: position_m, attitude_rad, joints_rad, linear_velocity_mps, angular_velocity_radps, "
                        "joint_velocities_radps)")
    m.add_argument("--delay", type=float, default=0.0, metavar="S",
                   help="state-estimate delay [s], >= 0 (default %(default)s)")
    m.add_argument("--seed", type=_int_range(0), default=0, metavar="N",
                   help="seed of the state-estimate noise, >= 0 (default %(default)s)")
    m.add_argument("--extra-time", type=_float_range(0.0), default=1.0, metavar="S",
                   help=f"simulate this long past the mission [s], >= 0; mission + extra time at most "
                        f"{MAX_SIMULATED_S:g} s (default %(default)s)")
    m.add_argument("--out", metavar="FILE",
                   help="closed-loop log file (.npz appended when missing; default <mission>_closed_loop.npz); an "
                        "existing folder or a name ending in '/' means FOLDER/<mission>_closed_loop.npz")
    m.add_argument("--plot", metavar="DIR",
                   help="write PNG figures (tracking, controls, solve times) into the folder DIR (created if missing)")
    m.add_argument("--view", metavar="FILE.html",
                   help="write a 3D replay of the closed loop (plant, reference): one self-contained HTML page")
    m.add_argument("--video", metavar="FILE.mp4",
                   help="render the plan and the closed loop side by side with MuJoCo (.mp4 needs ffmpeg, .gif does "
                        "not; needs an offscreen OpenGL: EGL or OSMesa)")
    m.add_argument("--json", action="store_true", help="last stdout line: a JSON summary (progress goes to stderr)")
    _add_cache_arguments(m)
    m.set_defaults(func=cmd_simulate, float32=False)

    st = sub.add_parser("study", help="run a design study (sweep / optimise a robot's design through the solver)",
                        formatter_class=fmt,
                        description=_wrap("Run a design study file: design parameters of the robot, missions, metrics "
                                          "of their optima with gradients through the solver (implicit adjoint), a "
                                          "sweep and/or a gradient-based optimisation. Every evaluated design is "
                                          "appended to OUT/results.jsonl as it arrives: run the same command again to "
                                          "resume. See borinot_jax/studies and docs/studies.md."),
                        epilog=_exit_codes("a feasible best design, every solve converged",
                                           "some designs did not converge, or none is feasible",
                                           "; the designs evaluated so far are kept")
                        + "  4    --distributed: a process of the run was lost (the designs computed so far are kept)\n")
    st.add_argument("study", help="a study .yaml file or a bundled study name (tail_end_mass, tail_design)")
    st.add_argument("--out", metavar="DIR", help="output folder (default: ./<study name>): results.jsonl, "
                                                   "summary.json, figures")
    st.add_argument("--device", choices=["cpu", "gpu"], default="cpu", help="where JAX runs (default %(default)s)")
    st.add_argument("--json", action="store_true", help="last stdout line: a JSON summary (progress goes to stderr)")
    st.add_argument("--no-plot", action="store_true", help="no figures")
    _add_cache_arguments(st)
    dist = st.add_argument_group(
        "several processes or hosts (jax.distributed)",
        _wrap("Run the same command once per process (one per host or per GPU; SLURM: srun, which JAX reads; "
              "elsewhere give the three values or JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID). The "
              "designs are split over every process's devices; process 0 writes OUT and prints progress. A lost "
              "process ends the run (exit 4) with the designs computed so far kept: run the command again to resume."))
    dist.add_argument("--distributed", action="store_true", help="join a multi-process run")
    dist.add_argument("--coordinator", metavar="HOST:PORT", help="process 0's address (it listens there)")
    dist.add_argument("--num-processes", metavar="N", help="processes in the run")
    dist.add_argument("--process-id", metavar="I", help="this process's id, 0 .. N-1 (0 writes the outputs)")
    dist.add_argument("--heartbeat-timeout", metavar="S", type=int, default=100,
                      help="seconds without a sign of life after which a process counts as lost (default %(default)s)")
    dist.add_argument("--init-timeout", metavar="S", type=int, default=300,
                      help="seconds to wait for every process to join (default %(default)s)")
    st.set_defaults(func=cmd_study)

    vw = sub.add_parser("view", help="write a 3D replay (HTML) of a trajectory, closed-loop or flight-log file",
                        formatter_class=fmt,
                        description=_wrap("Write a 3D replay of a trajectory (borinot solve), a closed-loop run "
                                          "(borinot simulate) or a flight log (borinot fly --log FILE.mcap) as one "
                                          "self-contained HTML page: the robot's meshes, its "
                                          "path, the reference, the mission's targets and an arrow per rotor thrust, "
                                          "with play / pause and a time scrubber (meshcat's viewer; opens offline in "
                                          "any browser; FILE.html#t=1.5 opens paused at 1.5 s)."),
                        epilog=_exit_codes("written", None))
    vw.add_argument("file", metavar="FILE", help="a trajectory or closed-loop .npz file, or an .mcap flight log")
    vw.add_argument("--html", metavar="OUT.html", default=None,
                    help="the page to write (default: FILE with .html; an existing folder means FOLDER/<name>.html)")
    vw.add_argument("--robot", default=None, metavar="ROBOT",
                    help="robot name or platform file (default: the file's metadata)")
    vw.add_argument("--mission", default=None, metavar="MISSION",
                    help="draw this mission's frame targets (default: the file's mission, when it can be found)")
    vw.add_argument("--video", metavar="OUT.mp4", default=None,
                    help="also (or, without --html, only) render a video with MuJoCo: a closed loop or flight next "
                         "to its reference (.mp4 needs ffmpeg, .gif does not; needs EGL or OSMesa)")
    vw.add_argument("--max-fps", type=_float_range(0.0, positive=True), default=50.0, metavar="FPS",
                    help="most frames per second of trajectory time (default %(default)g)")
    vw.set_defaults(func=cmd_view)

    from borinot_runtime.cli import add_commands  # fly, log: the onboard runtime's commands

    add_commands(sub, fmt, bundled)
    return ap


def main(argv=None) -> int:
    """Run the command line; returns the exit status (also for --help, --version and bad options)."""
    try:
        args = build_parser().parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)
    except SystemExit as exc:  # --help / --version (0) or a bad option (2, one line printed)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_BAD_INPUT)
    from . import _validate

    if getattr(args, "video", None):  # MuJoCo reads MUJOCO_GL when first imported
        from .sim.video import gl_backend

        os.environ.setdefault("MUJOCO_GL", gl_backend())
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("interrupted (nothing saved)", file=sys.stderr)
        return EXIT_INTERRUPTED
    except _validate.InsufficientMemoryError as err:  # refused before compiling (solvers.memory)
        print(f"error: borinot {args.command}: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as err:  # a bug: one line, unless asked for the traceback
        if os.environ.get("BORINOT_DEBUG"):
            raise
        print(f"error: internal error in 'borinot {args.command}': {type(err).__name__}: {err} "
              "(a bug; BORINOT_DEBUG=1 shows the traceback)", file=sys.stderr)
        return EXIT_INTERNAL_ERROR


# Set by the commands after which the interpreter's teardown may be skipped (see run()).
_TEARDOWN_FREE_COMMANDS = frozenset({"solve", "simulate"})


def run() -> None:
    """The ``borinot`` executable: :func:`main`, then exit.

    After ``solve`` and ``simulate`` (every output written, closed and renamed, nothing else
    running) the process exits without the interpreter's teardown, which spends ≈ 0.3–0.4 s
    destroying JAX's loaded executables and the traced graphs on this project's CPU (a warm
    ``borinot solve`` is ≈ 2 s in all; benchmarks/RESULTS.md "Time to first result").
    ``BORINOT_FULL_EXIT=1`` keeps the normal exit.
    """
    import threading

    argv = sys.argv[1:]
    code = main(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    if (command in _TEARDOWN_FREE_COMMANDS and threading.active_count() == 1
            and not os.environ.get("BORINOT_FULL_EXIT")):
        _exit_now(code)
    sys.exit(code)


if __name__ == "__main__":
    run()
