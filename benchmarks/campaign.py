"""Seeded random-problem campaign: our box-FDDP against Crocoddyl's ``SolverBoxFDDP`` (issue 19, item 1).

Every problem is a random *mission file* (our mission language, robot ``borinot``), drawn by a
pure, seeded generator (numpy, no JAX; :func:`generate`): problem ``i`` of seed ``S``
draws from ``numpy.random.default_rng([S, i])``, so any part of a campaign can be redrawn alone.

==========================  ==============================================================
mission kind                goal (fly, then hold the target) or waypoint (fly, pass a
                            waypoint with a random velocity, fly, hold the target), 50/50
target                      within 10 m of the initial position (uniform direction,
                            distance U(0.5, 10) m), yaw U(-90, 90) deg; waypoint between
initial state               position U(-2, 2)^2 x U(0, 3) m, roll/pitch U(-30, 30) deg,
                            yaw U(-180, 180) deg, linear velocity U(-2, 2) m/s, angular
                            U(-1, 1) rad/s, joints anywhere within limits, joint
                            velocities U(-1, 1) rad/s
weights                     the library's (hover.yaml) x 10^U(-1, 1) each (2 decades)
robot (``--robot``)         ``borinot`` (2-DoF limb; the default), ``platform`` (no limb:
                            no joint terms) or ``tree``: one of :data:`TREES` random
                            kinematic trees on the platform a seed (:func:`random_tree_robot`,
                            files written beside the missions, ``robots/``)
integrator, dt, duration    a structure (below); dt in {0.01, 0.02, 0.025, 0.04} s
                            compatible with it; duration N * dt in [1, 6] s
==========================  ==============================================================

**Structures.** Every mission has the same cost terms (names and kinds: ``reg_state``,
``limits_state``, ``reg_control`` by default; ``base_placement``, ``base_velocity``,
``tail_down`` at the task stages), so the compiled cost structure is one; and its running
horizon N is drawn inside one *bucket* of :data:`BUCKET` nodes: ``compile_mission(spec,
bucket=BUCKET)`` pads it (exactly neutral: dt = 0 identity nodes of zero cost) to a padded
horizon in :data:`HORIZONS`. A structure is (integrator, padded horizon): problems of one
structure share one compiled solver. ``--structures euler:100,rk4:100`` restricts the draw
(a smoke run); the default draws from all :data:`STRUCTURES`. Another robot is another
structure: ``borinot_platform/euler:100``, ``tree_s104_0/euler:200``.

**Solvers.** Both start from the mission's own warm start (x0 everywhere, hover controls) with
``th_stop`` 5e-5 and the same ``max_iter``: ours ``solvers.solve(compiled.problem,
BoxFDDP(max_iter, th_stop))`` (the solver's default gain rule: ``drop`` since 2026-12-25; the
result files before that date were measured with the then default, Crocoddyl's ``keep``, and
``--solver-option bound_feedback=keep`` reproduces them); Crocoddyl's ``SolverBoxFDDP`` on
``tests/crocoddyl_reference/from_mission.crocoddyl_problem`` (Crocoddyl's own models),
``solve(xs_init, us_init, max_iter, False, 1e-9)`` (the translator is given our padded
compiled mission: it reads only its hover controls and its warm start through ``trim``, the
same as the unpadded one's). Crocoddyl's status: converged (solve
returned True), max_iterations (False after max_iter iterations), failed (otherwise, or a
non-finite cost / an exception). Costs are of the unpadded trajectory: our padding nodes
cost 0, so ``sol.cost`` is the unpadded cost; the row also prices our trimmed trajectory in
Crocoddyl's problem (``cost_ours_in_croc``, a check of the translation), and each side's
final base position error to the target (``final_error_*_m``: tells a worse local optimum
from a worse solve).

**Timing.** One process, one core. Per structure, the first problem is solved twice: the
first call's time minus the second's is the structure's compile time (reported apart), the
second is the problem's solve time. The first structure of a process also pays one-off
tracing costs (measured: euler:100 97 s first, euler:200 41 s second in the same process).
Every other problem is one call of the compiled solve (results blocked on), then one
Crocoddyl solve; the time ratio is per problem (ours /
Crocoddyl's), summarised by its median. Crocoddyl's rk4 nodes are Python action models
(``RK4WithEulerCost``: Crocoddyl prices the cost over the RK stages, we do not), so its rk4
times carry Python overhead: compare times on euler structures. Compile on one core
(measured): euler ~85 s, rk4 ~275 s a structure; a smoke run: ``--structures euler:100``.

    python benchmarks/campaign.py --problems 6 --structures euler:100,rk4:100   # smoke
    python benchmarks/campaign.py --problems 1000 --seed 0 --part 1/4 --out results/campaign_1.json
    python benchmarks/campaign.py --summarize results/campaign_*.json             # merge parts
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import shutil
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

#: Padding bucket (nodes) of the running horizon, and the padded horizons drawn.
BUCKET = 100
HORIZONS = (100, 200, 300)
INTEGRATORS = ("euler", "rk4")
#: (integrator, padded horizon): one compiled solver each.
STRUCTURES = tuple((i, h) for i in INTEGRATORS for h in HORIZONS)
DTS = (0.01, 0.02, 0.025, 0.04)
DURATION_S = (1.0, 6.0)
TARGET_M = (0.5, 10.0)
TH_STOP = 5e-5
JOINTS = ("flying_arm_2__j_bl_link1", "flying_arm_2__j_link1_link2")
#: The barrier of ``limits_state`` (the library's), and the initial joints' range: within the
#: barrier and the URDF's +-1.6708 rad.
BARRIER_RAD = ((-1.5, 1.5), (-2.93, 2.93))
JOINT_RANGE_RAD = ((-1.5, 1.5), (-1.67, 1.67))
BASE_FRAME = "borinot__base_link"
#: Nominal weights (the library's hover.yaml); each drawn x 10^U(-1, 1).
WEIGHTS = {"reg_state": 0.1, "limits_state": 100.0, "reg_control": 0.01, "base_placement": 2000.0,
           "base_velocity": 1000.0, "tail_down": 1000.0}
WEIGHT_DECADES = 1.0  # +- decades around the nominal weight

#: The robots a campaign draws for (``--robot``): the bundled Borinot (its 2-DoF flying_arm_2
#: limb), the bare platform (no joints), and random kinematic trees on the platform
#: (:func:`random_tree_robot`: ``TREES`` of them a seed, mission i takes one at random).
ROBOTS = ("borinot", "platform", "tree")
TREES = 3
TREE_STREAM = 1_000_003  # the trees' random stream: default_rng([seed, TREE_STREAM, j]), apart from the missions'
#: Random trees: joints per tree, link masses [kg], the platform's own inertial data (its URDF),
#: and the joints' effort bound [N m or N] (holds any drawn tree against gravity: <= 4 links of
#: <= 0.35 kg at <= 1.2 m).
TREE_JOINTS = (1, 4)
TREE_LINK_MASS_KG = (0.05, 0.35)
TREE_EFFORT = 25.0
PLATFORMS = ROOT / "borinot_jax" / "dynamics" / "platforms"


@functools.cache
def _platform_base_link() -> str:
    """The bare platform's base link, as its URDF (platforms/urdf/borinot_platform.urdf) has it:
    the trees hang from the same body."""
    import xml.etree.ElementTree as ET

    link = ET.parse(PLATFORMS / "urdf" / "borinot_platform.urdf").getroot().find(f"link[@name='{BASE_FRAME}']")
    inertial = link.find("inertial")
    origin, mass, inertia = inertial.find("origin"), inertial.find("mass"), inertial.find("inertia")
    return (f'  <link name="{BASE_FRAME}">\n'
            f'    <inertial><origin xyz="{origin.get("xyz")}" rpy="{origin.get("rpy")}"/>'
            f'<mass value="{mass.get("value")}"/><inertia '
            + " ".join(f'{k}="{inertia.get(k)}"' for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))
            + '/></inertial>\n  </link>')


@functools.cache
def _borinot_power_model() -> dict:
    """Borinot's power model (platforms/borinot.yaml: its rotors and its ODRI joint actuators),
    for the trees' joints (the platform file's own has no joint actuator)."""
    import yaml

    return yaml.safe_load((PLATFORMS / "borinot.yaml").read_text())["power_model"]


# ---------------------------------------------------------------------------------------
# Generator (pure, seeded, numpy; no JAX)
# ---------------------------------------------------------------------------------------


def parse_structures(text: str | None) -> tuple[tuple[str, int], ...]:
    if not text:
        return STRUCTURES
    out = []
    for item in text.split(","):
        integ, _, h = item.strip().partition(":")
        s = (integ, int(h))
        if s not in STRUCTURES:
            raise SystemExit(f"unknown structure {item!r}; declared: "
                             + ", ".join(f"{i}:{n}" for i, n in STRUCTURES))
        out.append(s)
    return tuple(out)


def node_range(dt: float, horizon: int) -> tuple[int, int]:
    """(lo, hi) running nodes of a mission of this dt padded to ``horizon`` (empty if lo > hi)."""
    lo = max(horizon - BUCKET + 1, math.ceil(DURATION_S[0] / dt - 1e-9))
    hi = min(horizon, math.floor(DURATION_S[1] / dt + 1e-9))
    return lo, hi


def _r(x, nd=6):
    return [round(float(v), nd) for v in x] if hasattr(x, "__len__") else round(float(x), nd)


def _w(rng, name):
    return _r(WEIGHTS[name] * 10.0 ** rng.uniform(-WEIGHT_DECADES, WEIGHT_DECADES), 6)


def _task_costs(rng, position, velocity=(0.0, 0.0, 0.0), yaw_deg=0.0, joints=True):
    costs = {
        "base_placement": {"kind": "frame_placement", "frame": BASE_FRAME, "weight": _w(rng, "base_placement"),
                           "position_m": _r(position), "orientation_rpy_deg": [0.0, 0.0, _r(yaw_deg, 3)]},
        "base_velocity": {"kind": "frame_velocity", "frame": BASE_FRAME, "weight": _w(rng, "base_velocity"),
                          "linear_mps": _r(velocity)},
    }
    if joints:  # a robot without joints has no limb to hold down
        costs["tail_down"] = {"kind": "joint_position", "weight": _w(rng, "tail_down")}
    return costs


def _unit(rng) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def random_tree_robot(seed: int, j: int) -> dict:
    """Random robot ``j`` of campaign ``seed``: a kinematic tree of 1-4 joints on the Borinot
    platform (its base link, rotors, bounds and power model: ``extends: borinot_platform``).

    Each joint is revolute (3 in 4) or prismatic, about a random axis (half of them a
    coordinate axis, the others any unit vector: Pinocchio's "unaligned" joints), hangs from
    the base or from an earlier link (a tree, not only a chain), and carries a link of
    U(0.05, 0.35) kg with the inertia of a random box (0.02-0.2 m sides) about a random centre of
    mass, at a random orientation. Limits: revolute +-U(1, 2.5) rad, prismatic +-U(0.05, 0.2) m.
    Pure (numpy; the base link and the power model are read from the bundled platform files).
    Returns {"name", "urdf" (text), "platform" (platform-file dict, its ``urdf`` relative to
    the file), "joints": ((name, lower, upper), ...)}.
    """
    rng = np.random.default_rng([seed, TREE_STREAM, j])
    name = f"tree_s{seed}_{j}"
    n = int(rng.integers(TREE_JOINTS[0], TREE_JOINTS[1] + 1))
    f = lambda v: " ".join(f"{float(x):.6g}" for x in v)  # noqa: E731
    links = [BASE_FRAME]
    body = [f'<robot name="{name}">', _platform_base_link()]
    joints = []
    for k in range(n):
        parent = int(rng.integers(len(links)))
        if parent == 0:  # under the base, inside its 0.2 m footprint
            xyz = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-0.12, -0.03)])
        else:
            xyz = _unit(rng) * rng.uniform(0.05, 0.25)
        rpy = rng.uniform(-np.pi / 2, np.pi / 2, 3)
        axis = np.eye(3)[int(rng.integers(3))] if rng.random() < 0.5 else _unit(rng)
        prismatic = rng.random() < 0.25
        limit = rng.uniform(0.05, 0.2) if prismatic else rng.uniform(1.0, 2.5)
        mass = rng.uniform(*TREE_LINK_MASS_KG)
        sides = rng.uniform(0.02, 0.2, 3)
        diag = mass / 12.0 * np.array([sides[1] ** 2 + sides[2] ** 2, sides[0] ** 2 + sides[2] ** 2,
                                       sides[0] ** 2 + sides[1] ** 2])
        com, com_rpy = rng.uniform(-0.1, 0.1, 3), rng.uniform(-np.pi, np.pi, 3)
        jname, lname = f"{name}__j{k}", f"{name}__link{k}"
        body += [f'  <joint name="{jname}" type="{"prismatic" if prismatic else "revolute"}">',
                 f'    <parent link="{links[parent]}"/><child link="{lname}"/>',
                 f'    <origin xyz="{f(xyz)}" rpy="{f(rpy)}"/><axis xyz="{f(axis)}"/>',
                 f'    <limit lower="{-limit:.6g}" upper="{limit:.6g}" effort="{TREE_EFFORT:g}" velocity="20"/>',
                 '  </joint>',
                 f'  <link name="{lname}">',
                 f'    <inertial><origin xyz="{f(com)}" rpy="{f(com_rpy)}"/><mass value="{mass:.6g}"/>'
                 f'<inertia ixx="{diag[0]:.6g}" ixy="0" ixz="0" iyy="{diag[1]:.6g}" iyz="0" izz="{diag[2]:.6g}"/>'
                 '</inertial>',
                 '  </link>']
        links.append(lname)
        joints.append((jname, -round(float(limit), 6), round(float(limit), 6)))
    body.append("</robot>")
    platform = {"name": name, "extends": "borinot_platform",
                "description": f"random kinematic tree {j} of campaign seed {seed} ({n} joints) on the platform",
                "urdf": {"path": f"{name}.urdf"}, "joint_torque_bounds_nm": {"default": TREE_EFFORT},
                "power_model": _borinot_power_model()}
    return {"name": name, "urdf": "\n".join(body) + "\n", "platform": platform, "joints": tuple(joints)}


def tree_files(tree: dict) -> dict[str, str]:
    """{relative path: text} of a :func:`random_tree_robot`'s URDF and platform file (``robots/``)."""
    import yaml

    rel = f"robots/{tree['name']}"
    return {f"{rel}.urdf": tree["urdf"], f"{rel}.yaml": yaml.safe_dump(tree["platform"], sort_keys=False)}


def write_files(files: dict[str, str], folder: Path) -> None:
    """Write {relative path: text} under ``folder`` (a file already holding that text is left alone)."""
    for rel, text in files.items():
        target = folder / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        if not target.is_file() or target.read_text() != text:
            target.write_text(text)


def robot_for(robot: str, seed: int, index: int) -> dict:
    """What mission ``index`` of a ``robot`` campaign flies: {"robot" (the mission's robot key),
    "label" (its name in the structure: "" for Borinot), "joints" ((name, lower, upper) of the
    barrier), "initial_range" (the initial joints' range), "files" ({relative path: text})}."""
    if robot == "borinot":
        barrier = tuple((n, *b) for n, b in zip(JOINTS, BARRIER_RAD, strict=True))
        return {"robot": "borinot", "label": "", "joints": barrier, "initial_range": JOINT_RANGE_RAD, "files": {}}
    if robot == "platform":
        return {"robot": "borinot_platform", "label": "borinot_platform", "joints": (), "initial_range": (),
                "files": {}}
    if robot == "tree":
        tree = random_tree_robot(seed, int(np.random.default_rng([seed, index, TREE_STREAM]).integers(TREES)))
        return {"robot": f"robots/{tree['name']}.yaml", "label": tree["name"],
                # the barrier at 0.9 x the limits, the initial joints inside 0.8 x
                "joints": tuple((n, round(0.9 * lo, 6), round(0.9 * hi, 6)) for n, lo, hi in tree["joints"]),
                "initial_range": tuple((0.8 * lo, 0.8 * hi) for _, lo, hi in tree["joints"]),
                "files": tree_files(tree)}
    raise SystemExit(f"unknown robot {robot!r}; one of {', '.join(ROBOTS)}")


def _dur(k: int, dt: float) -> float:
    return round(k * dt, 9)


def generate(seed: int, index: int, structures=STRUCTURES, max_iter: int = 200, robot: str = "borinot") -> dict:
    """Problem ``index`` of campaign ``seed``: {"mission": dict, "meta": dict, "files": {relative
    path: text} (a random tree's URDF and platform file)}. Pure: numpy, no JAX. ``robot``: one of
    :data:`ROBOTS` (Borinot's draws are those of the campaigns before the other robots existed)."""
    rng = np.random.default_rng([seed, index])
    flier = robot_for(robot, seed, index)
    jnames = [j[0] for j in flier["joints"]]
    integrator, horizon = structures[int(rng.integers(len(structures)))]
    dts = [dt for dt in DTS if node_range(dt, horizon)[0] <= node_range(dt, horizon)[1]]
    dt = float(dts[int(rng.integers(len(dts)))])
    lo, hi = node_range(dt, horizon)
    n = int(rng.integers(lo, hi + 1))
    kind = "goal" if rng.random() < 0.5 else "waypoint"

    p0 = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(0, 3)])
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    distance = rng.uniform(*TARGET_M)
    target = p0 + distance * direction
    joints = [rng.uniform(*r) for r in flier["initial_range"]]
    initial_state = {
        "base_position_m": _r(p0),
        "base_orientation_rpy_deg": _r([rng.uniform(-30, 30), rng.uniform(-30, 30), rng.uniform(-180, 180)], 3),
        "joints_rad": dict(zip(jnames, _r(joints), strict=True)),
        "base_linear_velocity_mps": _r(rng.uniform(-2, 2, 3)),
        "base_angular_velocity_radps": _r(rng.uniform(-1, 1, 3)),
        "joint_velocities_radps": dict(zip(jnames, _r(rng.uniform(-1, 1, len(jnames))), strict=True)),
    }
    if not jnames:
        del initial_state["joints_rad"], initial_state["joint_velocities_radps"]
    defaults = {
        "reg_state": {"kind": "state", "weight": _w(rng, "reg_state"), "ref": "initial"},
        "limits_state": {"kind": "joint_position", "weight": _w(rng, "limits_state"), "activation": "barrier",
                         "lower_rad": {j[0]: j[1] for j in flier["joints"]},
                         "upper_rad": {j[0]: j[2] for j in flier["joints"]}},
        "reg_control": {"kind": "control", "weight": _w(rng, "reg_control"), "ref": "hover"},
    }
    if not jnames:
        del defaults["limits_state"]
    yaw = rng.uniform(-90, 90)
    n_hold = max(1, int(round(rng.uniform(0.1, 0.3) * n)))
    if kind == "goal":
        stages = [{"name": "to_target", "duration_s": _dur(n - n_hold, dt), "kind": "navigation"},
                  {"name": "hold", "duration_s": _dur(n_hold, dt), "kind": "task",
                   "costs": _task_costs(rng, target, yaw_deg=yaw, joints=bool(jnames))}]
        waypoint = None
    else:
        n_fly = n - n_hold
        n1 = max(1, min(n_fly - 2, int(round(rng.uniform(0.3, 0.7) * n_fly))))
        side = rng.normal(size=3)
        waypoint = p0 + rng.uniform(0.2, 0.8) * (target - p0) + side
        if np.linalg.norm(waypoint - p0) > TARGET_M[1]:
            waypoint = p0 + TARGET_M[1] * (waypoint - p0) / np.linalg.norm(waypoint - p0)
        v = rng.normal(size=3)
        v *= rng.uniform(0, 3) / np.linalg.norm(v)
        stages = [{"name": "to_waypoint", "duration_s": _dur(n1, dt), "kind": "navigation"},
                  {"name": "waypoint", "duration_s": 0.0, "kind": "task",
                   "costs": _task_costs(rng, waypoint, velocity=v, yaw_deg=rng.uniform(-90, 90), joints=bool(jnames))},
                  {"name": "to_target", "duration_s": _dur(n_fly - n1, dt), "kind": "navigation"},
                  {"name": "hold", "duration_s": _dur(n_hold, dt), "kind": "task",
                   "costs": _task_costs(rng, target, yaw_deg=yaw, joints=bool(jnames))}]
    name = f"campaign_s{seed}_{index:05d}"
    on = f", robot {flier['label']}" if flier["label"] else ""
    mission = {
        "name": name,
        "description": f"random {kind} mission {index} of campaign seed {seed} ({integrator}, N {n}, dt {dt:g} s{on})",
        "robot": flier["robot"],
        "dt_s": dt,
        "integrator": integrator,
        "initial_state": initial_state,
        "defaults": defaults,
        "stages": stages,
        "solver": {"kind": "box_fddp", "max_iter": int(max_iter), "th_stop": TH_STOP},
        "initial_guess": {"controls": "hover", "states": "initial"},
    }
    structure = f"{flier['label']}/{integrator}:{horizon}" if flier["label"] else f"{integrator}:{horizon}"
    meta = {"seed": seed, "index": index, "name": name, "kind": kind, "integrator": integrator, "dt": dt,
            "N": n, "horizon": horizon, "structure": structure, "duration_s": _dur(n, dt),
            "target_distance_m": float(distance), "target_m": _r(target),
            "waypoint_distance_m": None if waypoint is None else float(np.linalg.norm(waypoint - p0))}
    if robot != "borinot":  # (Borinot's rows keep the keys of the campaigns before)
        meta.update(robot=flier["robot"], robot_files=sorted(flier["files"]))
    return {"mission": mission, "meta": meta, "files": flier["files"]}


def write_mission(problem: dict, folder: Path) -> Path:
    import yaml

    folder.mkdir(parents=True, exist_ok=True)
    write_files(problem.get("files", {}), folder)  # a random tree's URDF and platform file
    m = problem["meta"]
    path = folder / f"{m['name']}.yaml"
    head = (f"# Random campaign mission (benchmarks/campaign.py): seed {m['seed']}, problem {m['index']}, "
            f"{m['kind']}, structure {m['structure']} (bucket {BUCKET}), N {m['N']}, dt {m['dt']:g} s.\n")
    path.write_text(head + yaml.safe_dump(problem["mission"], sort_keys=False, default_flow_style=None, width=120))
    return path


def part_indices(problems: int, part: str) -> range:
    i, _, k = part.partition("/")
    i, k = int(i), int(k)
    if not 1 <= i <= k:
        raise SystemExit(f"--part {part}: expected I/K with 1 <= I <= K")
    size = -(-problems // k)
    return range((i - 1) * size, min(problems, i * size))


# ---------------------------------------------------------------------------------------
# Solves
# ---------------------------------------------------------------------------------------


def _croc_status(converged: bool, iters: int, max_iter: int, cost: float) -> str:
    if converged and math.isfinite(cost):
        return "converged"
    if math.isfinite(cost) and iters >= max_iter:
        return "max_iterations"
    return "failed"


def _ours_status(code: int) -> str:
    from borinot_jax.solvers import Status

    return "converged" if code == Status.CONVERGED else "max_iterations" if code == Status.MAX_ITERATIONS \
        else f"failed:{Status(code).name.lower()}"


def solve_problem(path: Path, meta: dict, max_iter: int, compiled_structures: dict, th_stop: float = TH_STOP,
                  croc_row: dict | None = None, solver_options: dict | None = None) -> dict:
    """Both solvers on one mission file: a row of the campaign's table.

    ``croc_row``: a row of an earlier run of the same mission (``--reuse-croc``): its Crocoddyl
    columns are kept instead of solving again, except where our cost is not the earlier one
    bit for bit (the problem changed since, e.g. its hover controls) or ours does not converge
    and Crocoddyl did (solved again: a check that they reproduce, and ``reg_croc``).
    ``solver_options``: our solver's settings beyond the campaign's (a variant of ours against
    the same Crocoddyl runs: with them, ``croc_row`` is always kept).
    """
    import jax
    import numpy as np

    from borinot_jax import solvers
    from borinot_jax.missions import compile_mission, load_mission
    from tests.crocoddyl_reference.from_mission import crocoddyl_problem

    spec = load_mission(path)
    t = time.perf_counter()
    mission = compile_mission(spec, bucket=BUCKET)
    build_s = time.perf_counter() - t
    assert mission.problem.horizon == meta["horizon"], (mission.problem.horizon, meta)
    solver = solvers.BoxFDDP(max_iter=max_iter, th_stop=th_stop, **(solver_options or {}))

    def ours():
        t = time.perf_counter()
        sol = jax.block_until_ready(solvers.solve(mission.problem, solver, mission.xs_init, mission.us_init))
        return sol, time.perf_counter() - t

    sol, t_ours = ours()
    row = dict(meta)
    key = meta["structure"]
    if key not in compiled_structures:  # first of its structure: compile + solve, then the solve alone
        sol, t_again = ours()
        compiled_structures[key] = {"compile_s": t_ours - t_again, "first_call_s": t_ours}
        t_ours = t_again
    last = max(int(sol.iterations) - 1, 0)
    row.update(status_ours=_ours_status(int(sol.status)), cost_ours=float(sol.cost),
               iterations_ours=int(sol.iterations), gap_ours=float(sol.gap),
               bound_violation_ours=float(sol.bound_violation), time_ours_s=t_ours, build_ours_s=build_s,
               reg_ours=float(sol.log.reg[last]))

    t = time.perf_counter()
    problem, xs0, us0 = crocoddyl_problem(spec, mission=mission)
    build_croc_s = time.perf_counter() - t
    xs_o, us_o = mission.trim(sol.xs, sol.us)
    try:
        row["cost_ours_in_croc"] = float(problem.calc([np.asarray(x, float) for x in xs_o],
                                                      [np.asarray(u, float) for u in us_o]))
    except Exception:  # noqa: BLE001
        row["cost_ours_in_croc"] = None
    target = np.asarray(meta["target_m"], float)
    row["final_error_ours_m"] = float(np.linalg.norm(np.asarray(xs_o[-1][:3], float) - target))
    if croc_row is not None:  # the same mission, the same iterates of ours (else: its problem changed since)
        row["ours_reproduced"] = row["cost_ours"] == croc_row["cost_ours"]
    resolve = croc_row is None or (not solver_options and (not row["ours_reproduced"] or (
        croc_row["status_croc"] == "converged" and row["status_ours"] != "converged")))
    if resolve:
        row["build_croc_s"] = build_croc_s
        row.update(_solve_croc(problem, xs0, us0, max_iter, th_stop, target))
        if croc_row is not None:
            row["croc_reproduced"] = row["cost_croc"] == croc_row["cost_croc"]
    else:
        row.update({k: croc_row.get(k) for k in CROC_COLUMNS})
    cost_c = row["cost_croc"]
    row["cost_ratio"] = row["cost_ours"] / cost_c if cost_c and math.isfinite(cost_c) else None
    row["time_ratio"] = t_ours / row["time_croc_s"]
    row["iteration_ratio"] = row["iterations_ours"] / max(1, row["iterations_croc"])
    return row


#: a row's Crocoddyl columns (what ``--reuse-croc`` keeps)
CROC_COLUMNS = ("status_croc", "cost_croc", "iterations_croc", "gap_croc", "error_croc", "time_croc_s", "reg_croc",
                "final_error_croc_m", "build_croc_s")


def _solve_croc(problem, xs0, us0, max_iter: int, th_stop: float, target) -> dict:
    """Crocoddyl's columns of a row (``reg_croc``: its ``preg`` after the solve: within a factor
    ``reg_factor`` of the regularization its last direction was computed with)."""
    import crocoddyl
    import numpy as np

    croc = crocoddyl.SolverBoxFDDP(problem)
    croc.th_stop = th_stop
    t = time.perf_counter()
    try:
        converged = bool(croc.solve(xs0, us0, max_iter, False, 1e-9))
        error = None
    except Exception as err:  # noqa: BLE001 (Crocoddyl raises on a diverging forward pass)
        converged, error = False, repr(err)[:200]
    elapsed = time.perf_counter() - t
    cost_c = float(croc.cost) if error is None else float("nan")
    return dict(status_croc=_croc_status(converged, int(croc.iter), max_iter, cost_c), cost_croc=cost_c,
                iterations_croc=int(croc.iter), gap_croc=float(croc.ffeas) if hasattr(croc, "ffeas") else None,
                error_croc=error, time_croc_s=elapsed, reg_croc=float(croc.preg),
                final_error_croc_m=float(np.linalg.norm(np.asarray(croc.xs[-1][:3], float) - target)))


# ---------------------------------------------------------------------------------------
# Summary
# ---------------------------------------------------------------------------------------


def _outcome(status: str) -> str:
    return status if status in ("converged", "max_iterations") else "failed"


def summarize(rows: list[dict]) -> list[dict]:
    import statistics

    import numpy as np

    out = []
    groups = {"all": rows}
    for r in rows:
        groups.setdefault(r["structure"], []).append(r)
    for name, rs in groups.items():
        s = {"set": name, "problems": len(rs)}
        for side in ("ours", "croc"):
            outs = [_outcome(r[f"status_{side}"]) for r in rs]
            s[f"conv_{side}"], s[f"maxit_{side}"], s[f"fail_{side}"] = (
                outs.count("converged"), outs.count("max_iterations"), outs.count("failed"))
        s["stalled_ours"] = sum(r["status_ours"] == "failed:stalled" for r in rs)
        # Crocoddyl has no re-check: a claim after its preg climbed past our reg_recheck (1e3;
        # preg >= 1e4 after the solve, within a reg_factor of the claim's) certifies nothing
        s["croc_damped"] = sum(r["status_croc"] == "converged" and (r.get("reg_croc") or 0.0) >= 1e4 for r in rs)
        both = [r for r in rs if r["status_ours"] == "converged" and r["status_croc"] == "converged"]
        s["both_conv"] = len(both)
        if both:
            c = np.array([r["cost_ratio"] for r in both])
            s["cost_med"], s["cost_p99"] = float(np.median(c)), float(np.percentile(c, 99))
            s["cost_worst"] = float(c.max())
            s["cost_best"] = float(c.min())
            s["iter_med"] = statistics.median(r["iteration_ratio"] for r in both)
            s["time_med"] = statistics.median(r["time_ratio"] for r in both)
        finite = [_ratio_key(r) for r in rs if math.isfinite(_ratio_key(r))]
        s["cost_worst_all"] = max(finite) if finite else None
        s["time_med_all"] = statistics.median(r["time_ratio"] for r in rs)
        s["ms_ours"] = 1e3 * statistics.median(r["time_ours_s"] for r in rs)
        s["ms_croc"] = 1e3 * statistics.median(r["time_croc_s"] for r in rs)
        out.append(s)
    return out


COLUMNS = [("set", "set", "s"), ("problems", "n", "d"), ("conv_ours", "conv", "d"), ("maxit_ours", "maxit", "d"),
           ("fail_ours", "fail", "d"), ("conv_croc", "c.conv", "d"), ("maxit_croc", "c.maxit", "d"),
           ("fail_croc", "c.fail", "d"), ("stalled_ours", "stalled", "d"), ("croc_damped", "c.damped", "d"),
           ("both_conv", "both", "d"), ("cost_med", "J med", ".6f"),
           ("cost_p99", "J p99", ".6f"), ("cost_worst", "J worst", ".6f"), ("cost_best", "J best", ".6f"),
           ("cost_worst_all", "J worst(all)", ".4g"),
           ("iter_med", "it med", ".2f"), ("time_med", "t med", ".3f"), ("time_med_all", "t med(all)", ".3f"),
           ("ms_ours", "ms ours", ".1f"), ("ms_croc", "ms croc", ".1f")]


def _ratio_key(r: dict) -> float:
    c = r.get("cost_ratio")
    return math.inf if c is None or not math.isfinite(c) else c


def worst_cases(rows: list[dict], k: int) -> list[dict]:
    """The k highest cost ratios ours / Crocoddyl (whatever the statuses), then up to k more
    where ours did not converge and Crocoddyl did (highest cost ratio first)."""
    by_ratio = sorted(rows, key=_ratio_key, reverse=True)[:k]
    ours_only = [r for r in sorted(rows, key=_ratio_key, reverse=True)
                 if r["status_ours"] != "converged" and r["status_croc"] == "converged" and r not in by_ratio][:k]
    return by_ratio + ours_only


def print_summary(rows: list[dict], compile_info: dict, refused=()) -> list[dict]:
    import _common

    table = summarize(rows)
    if refused:
        print(f"\n{len(refused)} drawn missions refused by the mission validator (not solved by either side): "
              + "; ".join(f"#{r['index']} {r['error'].split(': ', 2)[-1][:90]}" for r in refused[:5])
              + (" ..." if len(refused) > 5 else ""))
    print("\nOutcomes (ours | Crocoddyl c.*), ratios ours / Crocoddyl where both converge "
          "(J: cost, it: iterations, t: solve time; (all): every problem, whatever its statuses):")
    _common.print_table(table, COLUMNS)
    if compile_info:
        print("\ncompile (first call - second call) per structure:")
        _common.print_table([{"structure": k, **v} for k, v in compile_info.items()],
                            [("structure", "structure", "s"), ("compile_s", "compile s", ".1f"),
                             ("first_call_s", "first call s", ".1f")])
    return table


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--problems", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--part", default="1/1", help="I/K: run the I-th of K contiguous slices of the problems")
    ap.add_argument("--max-iter", type=int, default=200)
    ap.add_argument("--structures", default=None, help="restrict the draw, e.g. euler:100,rk4:100")
    ap.add_argument("--robot", default="borinot", choices=ROBOTS, help="borinot (2-DoF limb), platform (no limb) or "
                    f"tree ({TREES} random kinematic trees a seed on the platform)")
    ap.add_argument("--out", default=None, help="JSON (default benchmarks/results/campaign.json)")
    ap.add_argument("--missions-dir", default=None, help="where the generated missions go (default: next to --out)")
    ap.add_argument("--worst-dir", default=None, help="the worst missions are copied here (default: next to --out)")
    ap.add_argument("--worst", type=int, default=5, help="K: the K highest cost ratios and up to K more where "
                    "only Crocoddyl converged are copied")
    ap.add_argument("--generate-only", action="store_true", help="write the missions, solve nothing")
    ap.add_argument("--th-stop", type=float, default=TH_STOP, help="both solvers' stop threshold (the missions "
                    f"are drawn with {TH_STOP:g}; a tighter one tells a stop's resolution from a different optimum)")
    ap.add_argument("--only", default=None, help="a file of mission names: solve only those of the draw")
    ap.add_argument("--summarize", nargs="+", default=None, help="print the table of these JSONs (merged parts)")
    ap.add_argument("--reuse-croc", nargs="+", default=None, help="earlier campaign JSONs of the same draw: keep "
                    "their Crocoddyl columns (solved again where our cost differs from the earlier row's, or "
                    "Crocoddyl converged and ours does not: rows record ours_reproduced / croc_reproduced)")
    ap.add_argument("--solver-option", action="append", default=[], metavar="KEY=VALUE",
                    help="a setting of our BoxFDDP beyond the campaign's (e.g. bound_feedback=false): a variant "
                    "of ours; with --reuse-croc, Crocoddyl's columns are taken from those files as they are")
    args = ap.parse_args(argv)

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    if args.summarize:
        rows, comp, refused = [], {}, []
        for f in args.summarize:
            d = json.loads(Path(f).read_text())
            rows += d["rows"]
            refused += d.get("refused", [])
            comp.update({f"{k} ({Path(f).name})": v for k, v in d.get("compile", {}).items()})
        print_summary(rows, comp, refused)
        return

    import _common

    out = Path(args.out) if args.out else _common.RESULTS_DIR / "campaign.json"
    missions_dir = Path(args.missions_dir) if args.missions_dir else out.with_name(out.stem + "_missions")
    worst_dir = Path(args.worst_dir) if args.worst_dir else out.with_name(out.stem + "_worst")
    structures = parse_structures(args.structures)
    indices = part_indices(args.problems, args.part)
    problems = [generate(args.seed, i, structures, args.max_iter, args.robot) for i in indices]
    if args.only:
        wanted = set(Path(args.only).read_text().split())
        problems = [p for p in problems if p["meta"]["name"] in wanted]
    paths = [write_mission(p, missions_dir) for p in problems]
    used = sorted({p["meta"]["structure"] for p in problems})
    print(f"campaign seed {args.seed}, problems {indices.start}..{indices.stop - 1} of {args.problems} "
          f"(part {args.part}), max_iter {args.max_iter}; {len(used)} structures: {', '.join(used)}; "
          f"missions in {missions_dir}", flush=True)
    if args.generate_only:
        return

    from borinot_jax._cpu import configure_cpu_process

    configure_cpu_process()  # the first CPU allowed: run parts side by side under taskset -c 0 / -c 1
    import jax

    jax.config.update("jax_enable_x64", True)
    # one structure at a time: its compile once, then its problems
    order = sorted(range(len(problems)), key=lambda k: (used.index(problems[k]["meta"]["structure"]), k))
    from borinot_jax._validate import ConfigError

    solver_options = dict(_solver_option(o) for o in args.solver_option)
    earlier = {}
    for f in args.reuse_croc or ():
        earlier.update({r["name"]: r for r in json.loads(Path(f).read_text())["rows"]})
    rows, compile_info, refused = [], {}, []
    started = time.perf_counter()
    for done, k in enumerate(order, 1):
        meta = problems[k]["meta"]
        fresh = meta["structure"] not in compile_info
        if fresh:
            print(f"[{meta['structure']}] compiling our solver (first problem)...", flush=True)
        try:
            row = solve_problem(paths[k], meta, args.max_iter, compile_info, args.th_stop,
                                croc_row=earlier.get(meta["name"]) if args.reuse_croc else None,
                                solver_options=solver_options)
        except ConfigError as err:  # the mission validator refused the drawn mission: counted, not solved
            refused.append({**meta, "mission_file": str(paths[k]), "error": str(err)[:400]})
            print(f"{done:4d}/{len(order)} #{meta['index']:<5d} {meta['structure']:9s} refused by the mission "
                  f"validator: {str(err).split(': ', 2)[-1][:160]}", flush=True)
            continue
        row["mission_file"] = str(paths[k])
        rows.append(row)
        extra = f"  (compile {compile_info[meta['structure']]['compile_s']:.1f} s)" if fresh else ""
        ratio = "-" if row["cost_ratio"] is None else f"{row['cost_ratio']:.6f}"
        print(f"{done:4d}/{len(order)} #{meta['index']:<5d} {meta['structure']:9s} {meta['kind']:8s} "
              f"dt {meta['dt']:<5g} N {meta['N']:3d} | ours {row['status_ours']:>14s} it {row['iterations_ours']:3d} "
              f"{1e3 * row['time_ours_s']:8.1f} ms J {row['cost_ours']:.5g} | croc {row['status_croc']:>14s} "
              f"it {row['iterations_croc']:3d} {1e3 * row['time_croc_s']:8.1f} ms J {row['cost_croc']:.5g} | "
              f"J ratio {ratio} | end err {row['final_error_ours_m']:.3f}/{row['final_error_croc_m']:.3f} m"
              f"{extra}  [{time.perf_counter() - started:.0f} s]", flush=True)
        if done % 10 == 0:  # a partial file, should the run be cut
            _common.write_json("campaign", _payload(args, rows, compile_info, None, refused), out=str(out))

    table = print_summary(rows, compile_info, refused)
    worst = worst_cases(rows, args.worst)
    worst_dir.mkdir(parents=True, exist_ok=True)
    for r in worst:
        shutil.copy(r["mission_file"], worst_dir)
        for rel in r.get("robot_files", ()):  # a random tree's files, at the same relative path
            (worst_dir / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(Path(r["mission_file"]).parent / rel, worst_dir / rel)
    print(f"\nworst {len(worst)} (copied to {worst_dir}): "
          + ", ".join(f"#{r['index']} ({r['status_ours']}/{r['status_croc']}, J ratio "
                      f"{'-' if r['cost_ratio'] is None else format(r['cost_ratio'], '.4g')})" for r in worst))
    _common.write_json("campaign", _payload(args, rows, compile_info, table, refused), out=str(out))


def _solver_option(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` -> (key, value): true/false, an int, a float, else the string."""
    key, sep, value = text.partition("=")
    if not sep:
        raise SystemExit(f"--solver-option: expected KEY=VALUE, got {text!r}")
    low = value.strip().lower()
    if low in ("true", "false"):
        return key.strip(), low == "true"
    for kind in (int, float):
        try:
            return key.strip(), kind(value)
        except ValueError:
            pass
    return key.strip(), value


def _payload(args, rows, compile_info, table, refused=()) -> dict:
    import _common

    return {"benchmark": "campaign", "args": vars(args), "bucket": BUCKET, "structures_declared":
            [f"{i}:{h}" for i, h in STRUCTURES], "th_stop": args.th_stop, "machine": _common.machine_info(),
            "compile": compile_info, "summary": table, "rows": rows, "refused": list(refused)}


if __name__ == "__main__":
    main()
