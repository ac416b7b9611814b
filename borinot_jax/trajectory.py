"""Trajectory files: the solved trajectories of ``borinot solve`` and the closed-loop logs of
``borinot simulate``, as versioned ``.npz`` archives (numpy only: reading one imports no JAX).

Both formats are numpy ``.npz`` files (``np.savez``, uncompressed, no pickled objects) with
two identification keys and a JSON metadata string:

- ``format``: 0-d string, ``"borinot_jax.trajectory"`` or ``"borinot_jax.closed_loop"``;
- ``format_version``: 0-d integer, the version of that format (:data:`FORMAT_VERSION`,
  :data:`CLOSED_LOOP_FORMAT_VERSION`; both 1). A reader refuses other versions;
- ``metadata``: 0-d string, a JSON object (free-form beyond the keys listed below).

**Trajectory** (:func:`save_trajectory`, :func:`load_trajectory`), version 1; N running
nodes, ``nx = 13 + 2 nj`` states, ``nu = nr + nj`` controls, ``ndx = 12 + 2 nj``:

========= ================ ===========================================================
key       shape            meaning
========= ================ ===========================================================
xs        (N+1, nx)        states at the nodes, x = [p (3) [m], quat xyzw (4),
                           q_joints (nj) [rad], v_base (3) [m/s], w_base (3) [rad/s]
                           (both in the base frame), dq (nj) [rad/s]]
us        (N, nu)          controls held over each node, u = [rotor thrusts (nr) [N],
                           joint torques (nj) [N m]]
t         (N+1,)           node times [s]
dt        ()               node time step [s]
K         (N, nu, ndx)     optional: feedback gains, u = us[k] + K[k] (x (-) xs[k])
contact_forces (N, nc)     optional (missions with ``contacts``): the contact forces at
                           each node [N] (a placement contact's rows: force [N], moment
                           [N m]), in each contact's axes; 0 on released rows
contact_active (N, nc)     optional, with contact_forces: 1 where the row holds
========= ================ ===========================================================

The metadata that ``borinot solve`` writes (:func:`solution_metadata`, plus the CLI's
``solver`` (the mission's solver kind), ``controls_clipped_by`` (0, or how far an
unconstrained solver's controls left their bounds before they were clipped), ``compile_s``,
``solve_s``, ``peak_pitch_deg``, ``peak_roll_deg``, ``energy_kj``, ``peak_power_w``; the last
two ``null`` when the robot declares no power model; the analysis keys are absent from a solve
interrupted with Ctrl-C, whose ``status`` is ``INTERRUPTED``):
``mission``, ``source`` (mission file), ``robot``, ``status`` (a
:class:`~borinot_jax.solvers.Status` name), ``cost``, ``iterations``, ``integrator``,
``dt_s``, ``state_layout``, ``control_layout``, ``joint_names``, ``rotor_names``, ``stages``
([name, start [s], end [s], kind] per stage); with contacts also ``contacts`` ([name, frame,
type, axes, first row, rows] per declared contact).

**Closed-loop log** (:func:`save_closed_loop`, :func:`load_closed_loop`), version 1; K plant
steps, M MPC ticks, L tracking-controller updates:

========= ================ ===========================================================
key       shape            meaning
========= ================ ===========================================================
t         (K,)             plant times [s]
xs        (K, nx)          true plant states (layout as above)
us        (K, nu)          applied controls
x_ref     (K, nx)          reference states
mpc_t     (M,)             MPC tick times [s]
solve_ms  (M,)             wall-clock MPC solve times [ms]
status    (M,)             solver :class:`~borinot_jax.solvers.Status` code per tick
fallback  (M,)             bool, the solve failed and the previous plan was kept
saturated (L,)             bool, a control hit a bound at that tracking update
surface_  (K, S, 3)        optional (a plant with contact surfaces): the world force [N]
forces                     each of the S surfaces exerts on the robot after each step
========= ================ ===========================================================

with metadata ``mission``, ``source``, ``robot``, ``controller``, ``mpc_period_s`` and the
run's summary (``pos_rms_m``, ``pos_max_m``, ``solve_ms`` percentiles, ``overruns``,
``ticks``, ``fallbacks``, ``saturation_fraction``, ``status``, ...; through contacts
``contacts``: per surface the touch-down, force and contact-fraction metrics of
:func:`~borinot_jax.sim.closed_loop.contact_tracking`).

Readers ignore keys they do not know. Files are written atomically (a temporary file in the
same folder, then ``os.replace``): a reader never sees a half-written file. A wrong,
truncated or foreign file raises :class:`TrajectoryFileError` (a ``ValueError``) naming the
file, the key and what was expected.
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
from pathlib import Path

import numpy as np

from ._atomic import atomic_file
from ._validate import ConfigError

TRAJECTORY_FORMAT = "borinot_jax.trajectory"
FORMAT_VERSION = 1
CLOSED_LOOP_FORMAT = "borinot_jax.closed_loop"
CLOSED_LOOP_FORMAT_VERSION = 1


class TrajectoryFileError(ConfigError):
    """A trajectory or closed-loop file is unreadable or not of the expected format and version.

    ``str(err)`` is ``"<file>: <key>: <expectation>"`` (a :class:`ValueError`).
    """


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A trajectory file's content.

    Attributes:
      xs: (N+1, nx) states. us: (N, nu) controls. t: (N+1,) node times [s]. dt: time step [s].
      metadata: the JSON metadata, with ``format_version`` added.
      K: (N, nu, ndx) feedback gains, or None when the file has none.
    """

    xs: np.ndarray
    us: np.ndarray
    t: np.ndarray
    dt: float
    metadata: dict
    K: np.ndarray | None = None
    contact_forces: np.ndarray | None = None
    contact_active: np.ndarray | None = None

    @property
    def n_nodes(self) -> int:
        return self.us.shape[0]


@dataclasses.dataclass(frozen=True)
class ClosedLoopLog:
    """A closed-loop log file's content (shapes in the module docstring).

    Attributes:
      t, xs, us, x_ref: plant-rate logs. mpc_t, solve_ms, status, fallback: per MPC tick.
      saturated: per tracking update. metadata: JSON metadata, with ``format_version`` added.
      surface_forces: (K, S, 3) or None (a plant without contact surfaces).
    """

    t: np.ndarray
    xs: np.ndarray
    us: np.ndarray
    x_ref: np.ndarray
    mpc_t: np.ndarray
    solve_ms: np.ndarray
    status: np.ndarray
    fallback: np.ndarray
    saturated: np.ndarray
    metadata: dict
    surface_forces: np.ndarray | None = None


# -- trajectories ------------------------------------------------------------------------------


def save_trajectory(path, xs, us, dt: float, *, t=None, K=None, metadata: dict | None = None,
                    contact_forces=None, contact_active=None) -> Path:
    """Write a trajectory file (format in the module docstring); returns its path.

    Args:
      path: the file; ``.npz`` is appended when the name lacks it (as ``np.savez`` does).
      xs: (N+1, nx) states; us: (N, nu) controls; dt: node time step [s].
      t: (N+1,) node times [s] (default ``arange(N+1) * dt``).
      K: optional (N, nu, ndx) feedback gains.
      contact_forces, contact_active: optional (N, nc) contact forces and row activity.
      metadata: JSON-serialisable mapping (e.g. :func:`solution_metadata`); the keys
        ``format`` and ``format_version`` are the writer's and are dropped.

    Raises:
      ValueError: arrays of inconsistent shapes, or metadata that JSON cannot encode.
    """
    xs, us = np.asarray(xs), np.asarray(us)
    arrays = {"xs": xs, "us": us, "t": np.arange(us.shape[0] + 1) * dt if t is None else np.asarray(t),
              "dt": np.asarray(dt, dtype=float)}
    if K is not None:
        arrays["K"] = np.asarray(K)
    if (contact_forces is None) != (contact_active is None):
        raise ValueError("save_trajectory: contact_forces and contact_active go together")
    if contact_forces is not None:
        arrays["contact_forces"] = np.asarray(contact_forces, float)
        arrays["contact_active"] = np.asarray(contact_active, float)
    problem = _trajectory_shape_problem(arrays)
    if problem:
        raise ValueError(f"save_trajectory: {problem[0]}: {problem[1]}")
    return _write(path, TRAJECTORY_FORMAT, FORMAT_VERSION, arrays, metadata or {})


def load_trajectory(path) -> Trajectory:
    """Read a file written by :func:`save_trajectory` (``borinot solve --out``).

    Raises:
      TrajectoryFileError: not a readable ``.npz``, another format or version, a missing key
        or inconsistent shapes (the message names the file and the key).
      FileNotFoundError: no such file.
    """
    arrays, metadata = _read(path, TRAJECTORY_FORMAT, FORMAT_VERSION, required=("xs", "us", "t", "dt"),
                              optional=("K", "contact_forces", "contact_active"))
    problem = _trajectory_shape_problem(arrays)
    if problem:
        raise TrajectoryFileError(path, *problem)
    return Trajectory(xs=arrays["xs"], us=arrays["us"], t=arrays["t"], dt=float(arrays["dt"]), metadata=metadata,
                      K=arrays.get("K"), contact_forces=arrays.get("contact_forces"),
                      contact_active=arrays.get("contact_active"))


def solution_metadata(mission, solution) -> dict:
    """The metadata of a solved mission (a :class:`~borinot_jax.missions.CompiledMission`)."""
    from .solvers import Status

    model, spec = mission.model, mission.spec
    return {
        "mission": spec.name, "source": spec.source, "robot": model.name,
        "status": Status(int(solution.status)).name, "cost": float(solution.cost),
        "iterations": int(solution.iterations), "integrator": spec.integrator, "dt_s": spec.dt,
        "state_layout": "x = [p (3), quat xyzw (4), q_joints (nj), v_base (3, base frame), w_base (3, base frame), dq (nj)]",
        "control_layout": "u = [rotor thrusts (nr) [N], joint torques (nj) [N m]]",
        "joint_names": list(model.joint_names), "rotor_names": list(model.rotor_names),
        "stages": [[s.name, t0, t1, s.kind] for s, (t0, t1) in zip(spec.stages, spec.stage_times(), strict=True)],
    }


def _trajectory_shape_problem(a: dict) -> tuple[str, str] | None:
    """(key, expectation) of the first inconsistency of a trajectory's arrays, or None."""
    xs, us = a["xs"], a["us"]
    for key, ndim, what in (("xs", 2, "(N+1, nx)"), ("us", 2, "(N, nu)")):
        v = a[key]
        if v.ndim != ndim or not np.issubdtype(v.dtype, np.floating):
            return key, f"expected a float array {what}, got {_describe(v)}"
    n = us.shape[0]
    if xs.shape[0] != n + 1:
        return "xs", f"expected N+1 = {n + 1} rows (us has N = {n}), got shape {xs.shape}"
    if a["t"].shape != (n + 1,) or not np.issubdtype(a["t"].dtype, np.number):
        return "t", f"expected {n + 1} node times (N+1,), got {_describe(a['t'])}"
    dt = a["dt"]
    if dt.shape != () or not np.issubdtype(dt.dtype, np.number) or not (np.isfinite(dt) and dt > 0):
        return "dt", f"expected a positive number (0-d array) [s], got {_describe(dt)}"
    K = a.get("K")
    if K is not None and (K.ndim != 3 or K.shape[:2] != us.shape or not np.issubdtype(K.dtype, np.floating)):
        return "K", f"expected a float array (N, nu, ndx) = ({n}, {us.shape[1]}, ndx), got {_describe(K)}"
    F, A = a.get("contact_forces"), a.get("contact_active")
    if (F is None) != (A is None):
        return ("contact_active" if A is None else "contact_forces"), "expected contact_forces and contact_active together"
    if F is not None:
        for key, v in (("contact_forces", F), ("contact_active", A)):
            if v.ndim != 2 or v.shape[0] != n or not np.issubdtype(v.dtype, np.floating):
                return key, f"expected a float array (N, nc) with N = {n}, got {_describe(v)}"
        if A.shape != F.shape:
            return "contact_active", f"expected the shape of contact_forces {F.shape}, got {A.shape}"
    return None


# -- closed-loop logs --------------------------------------------------------------------------

_CLOSED_LOOP_PLANT = ("t", "xs", "us", "x_ref")
_CLOSED_LOOP_TICKS = ("mpc_t", "solve_ms", "status", "fallback")


def save_closed_loop(path, result, metadata: dict | None = None) -> Path:
    """Write a closed-loop log (a :class:`~borinot_jax.sim.closed_loop.ClosedLoopResult`).

    Args:
      path: the file (``.npz`` appended when missing).
      result: anything with the attributes of the module docstring's table.
      metadata: JSON-serialisable mapping (mission, controller, summary, ...).
    """
    arrays = {k: np.asarray(getattr(result, k)) for k in _CLOSED_LOOP_PLANT + _CLOSED_LOOP_TICKS + ("saturated",)}
    if getattr(result, "surface_forces", None) is not None:
        arrays["surface_forces"] = np.asarray(result.surface_forces, float)
    problem = _closed_loop_shape_problem(arrays)
    if problem:
        raise ValueError(f"save_closed_loop: {problem[0]}: {problem[1]}")
    return _write(path, CLOSED_LOOP_FORMAT, CLOSED_LOOP_FORMAT_VERSION, arrays, metadata or {})


def load_closed_loop(path) -> ClosedLoopLog:
    """Read a file written by :func:`save_closed_loop` (``borinot simulate --out``)."""
    keys = _CLOSED_LOOP_PLANT + _CLOSED_LOOP_TICKS + ("saturated",)
    arrays, metadata = _read(path, CLOSED_LOOP_FORMAT, CLOSED_LOOP_FORMAT_VERSION, required=keys,
                             optional=("surface_forces",))
    problem = _closed_loop_shape_problem(arrays)
    if problem:
        raise TrajectoryFileError(path, *problem)
    return ClosedLoopLog(**{k: arrays[k] for k in keys}, metadata=metadata, surface_forces=arrays.get("surface_forces"))


def _closed_loop_shape_problem(a: dict) -> tuple[str, str] | None:
    n, m = a["t"].shape[:1], a["mpc_t"].shape[:1]
    if a["t"].ndim != 1:
        return "t", f"expected plant times (K,), got {_describe(a['t'])}"
    for key in ("xs", "us", "x_ref"):
        if a[key].ndim != 2 or a[key].shape[:1] != n:
            return key, f"expected a 2-D array with K = {n[0]} rows (one per plant time), got {_describe(a[key])}"
    if a["x_ref"].shape != a["xs"].shape:
        return "x_ref", f"expected the shape of xs {a['xs'].shape}, got {a['x_ref'].shape}"
    if a["mpc_t"].ndim != 1:
        return "mpc_t", f"expected MPC tick times (M,), got {_describe(a['mpc_t'])}"
    for key in _CLOSED_LOOP_TICKS[1:]:
        if a[key].shape != m:
            return key, f"expected M = {m[0]} values (one per MPC tick), got {_describe(a[key])}"
    if a["saturated"].ndim != 1:
        return "saturated", f"expected one flag per tracking update (L,), got {_describe(a['saturated'])}"
    f = a.get("surface_forces")
    if f is not None and (f.ndim != 3 or f.shape[0] != n[0] or f.shape[2] != 3):
        return "surface_forces", f"expected (K = {n[0]}, S, 3) forces (one per plant time and surface), got {_describe(f)}"
    return None


# -- the container -----------------------------------------------------------------------------


def npz_path(path) -> Path:
    """The file :func:`save_trajectory` / :func:`save_closed_loop` write for ``path``
    (``.npz`` appended when the name lacks it)."""
    path = Path(path)
    return path if path.name.endswith(".npz") else path.with_name(path.name + ".npz")


def _write(path, fmt: str, version: int, arrays: dict, metadata: dict) -> Path:
    meta = {k: v for k, v in metadata.items() if k not in ("format", "format_version")}
    try:
        text = json.dumps(meta)
    except (TypeError, ValueError) as err:
        raise ValueError(f"metadata: expected JSON-serialisable values ({err})") from None
    path = npz_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as f:
        np.savez(f, format=np.array(fmt), format_version=np.array(version), **arrays, metadata=np.array(text))
    return path


def _read(path, fmt: str, version: int, required: tuple[str, ...], optional: tuple[str, ...] = ()):
    """(arrays, metadata) of an ``.npz`` of format ``fmt`` and version ``version``."""
    unreadable = "expected an .npz archive of plain arrays (is the file truncated, corrupted or of another kind?)"
    try:
        f = np.load(path, allow_pickle=False)
        if not hasattr(f, "files"):
            raise TrajectoryFileError(path, "", f"{unreadable}: found a single .npy array")
        with f:
            data = {k: f[k] for k in f.files}
    except (FileNotFoundError, IsADirectoryError, PermissionError, TrajectoryFileError):
        raise
    except (ValueError, zipfile.BadZipFile, EOFError, OSError) as err:
        raise TrajectoryFileError(path, "", f"{unreadable}: {err}") from None

    keys = ", ".join(sorted(data)) or "none"
    if "format_version" not in data or "format" not in data:
        missing = "format" if "format" not in data else "format_version"
        raise TrajectoryFileError(path, missing, f"missing: expected a {fmt} file (version {version}) with keys "
                                   f"'format' and 'format_version' (keys found: {keys}); files of borinot_jax before "
                                   f"format version 1 have none: write them again")
    got_fmt = data["format"]
    if got_fmt.shape != () or got_fmt.dtype.kind != "U" or str(got_fmt) != fmt:
        raise TrajectoryFileError(path, "format", f"expected {fmt!r}, got {_describe_value(got_fmt)}")
    got = data["format_version"]
    if got.shape != () or got.dtype.kind not in "iu":
        raise TrajectoryFileError(path, "format_version", f"expected an integer, got {_describe_value(got)}")
    if int(got) != version:
        newer = " (written by a newer borinot_jax?)" if int(got) > version else ""
        raise TrajectoryFileError(path, "format_version", f"expected {version}, got {int(got)}{newer}")
    for key in required + ("metadata",):
        if key not in data:
            raise TrajectoryFileError(path, key, f"missing (keys found: {keys})")
    raw = data.pop("metadata")
    try:
        metadata = json.loads(str(raw)) if raw.shape == () and raw.dtype.kind == "U" else None
    except json.JSONDecodeError as err:
        raise TrajectoryFileError(path, "metadata", f"expected a JSON object, got invalid JSON ({err})") from None
    if not isinstance(metadata, dict):
        raise TrajectoryFileError(path, "metadata", "expected a JSON object (0-d string array)")
    arrays = {k: data[k] for k in required + optional if k in data}
    return arrays, {"format_version": int(got), **metadata}


def _describe(a: np.ndarray) -> str:
    return f"shape {a.shape}, dtype {a.dtype}"


def _describe_value(a: np.ndarray) -> str:
    return repr(a.item()) if a.shape == () else _describe(a)
