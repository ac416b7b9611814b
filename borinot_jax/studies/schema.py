"""Study files (YAML): validated before any JAX runs, with the missions' file / key / expectation errors.

A study file::

    name: tail_end_mass                  # optional (default: the file name)
    description: ...                      # optional
    missions:                             # one or more; the design must serve all
      - {mission: sagittal_1.6, weight: 1.0}   # a bundled name or a path (relative to this file)
    parameters:                           # name -> kind, robot element, bounds [SI]
      tip_mass: {kind: end_mass, frame: flying_arm_2__ee, bounds: [0.0, 0.3]}
      link1_length: {kind: link_length, joint: flying_arm_2__j_bl_link1, bounds: [0.12, 0.22]}
    metrics: [cost, energy_j, peak_torque_nm]      # optional (default: every metric)
    sweep: {kind: grid, points: 5}        # grid (points per parameter) | random | sobol (samples, seed)
    optimise:                             # optional: minimise sum_m w_m sum_k c_k metric_k(mission m)
      objective: {energy_j: 1.0}
      constraints: {peak_torque_nm: {max: 2.5}}     # per mission, on the metric itself
      start: nominal                      # nominal | best (of the sweep) | [values]
      max_iter: 20
    gradient_check: {at: [nominal], step: 1.0e-4}  # central differences, relative to each range
    solver: {max_iter: 150, th_stop: 1.0e-12}
    batch: 8                              # designs solved together (vmap)

Parameter kinds: :mod:`borinot_jax.studies.design`. Metrics: :mod:`borinot_jax.studies.metrics`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .._validate import MAX_ITERATIONS, ConfigError, Node, did_you_mean, load_yaml
from .design import DIFFERENTIABLE, KINDS, ParameterSpec

#: The metrics of :func:`borinot_jax.studies.metrics.mission_metrics` (see its module docstring).
BASE_METRICS = ("cost", "energy_j", "peak_power_w", "peak_torque_nm", "peak_tilt_deg", "converged")


def metric_names(joints) -> tuple[str, ...]:
    """Every metric available for a robot with these joint names (the per-joint peak torques too)."""
    return BASE_METRICS + tuple(f"peak_torque_{j}_nm" for j in joints)
SWEEPS = ("grid", "random", "sobol")
#: A sweep may hold at most this many designs (a typo must not start a week of solves).
MAX_DESIGNS = 100_000


@dataclasses.dataclass(frozen=True)
class MissionEntry:
    name: str
    spec: object  # MissionSpec
    weight: float


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    kind: str
    points: int | None = None  # grid: per parameter
    samples: int | None = None  # random / sobol
    seed: int = 0


@dataclasses.dataclass(frozen=True)
class OptimiseSpec:
    objective: tuple[tuple[str, float], ...]
    constraints: tuple[tuple[str, float | None, float | None], ...] = ()  # (metric, min, max)
    start: str | tuple[float, ...] = "nominal"
    max_iter: int = 20
    tolerance: float = 1e-6


@dataclasses.dataclass(frozen=True)
class StudySpec:
    name: str
    description: str
    source: str
    missions: tuple[MissionEntry, ...]
    parameters: tuple[ParameterSpec, ...]
    metrics: tuple[str, ...]
    sweep: SweepSpec | None
    optimise: OptimiseSpec | None
    check_at: tuple[str | tuple[float, ...], ...]
    check_step: float
    max_iter: int
    th_stop: float
    batch: int

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def lower(self) -> np.ndarray:
        return np.array([p.lower for p in self.parameters])

    @property
    def upper(self) -> np.ndarray:
        return np.array([p.upper for p in self.parameters])

    def sweep_designs(self) -> np.ndarray:
        """(D, P) the sweep's designs (empty without a sweep)."""
        P = len(self.parameters)
        if self.sweep is None:
            return np.zeros((0, P))
        lo, hi = self.lower, self.upper
        if self.sweep.kind == "grid":
            axes = [np.linspace(a, b, self.sweep.points) if b > a else np.array([a]) for a, b in zip(lo, hi)]
            return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, P)
        if self.sweep.kind == "random":
            u = np.random.default_rng(self.sweep.seed).uniform(size=(self.sweep.samples, P))
        else:
            from scipy.stats import qmc

            u = qmc.Sobol(P, scramble=True, seed=self.sweep.seed).random(self.sweep.samples)
        return lo + (hi - lo) * u


def _joint_or_frame(node: Node, robot, key: str) -> str:
    name = node.string()
    options = robot.joints if key == "joint" else robot.frames
    if name not in options:
        raise node.error(f"unknown {'joint' if key == 'joint' else 'frame'} {name!r}{did_you_mean(name, options)}; "
                         f"the robot's: {', '.join(options)}")
    return name


def _parameter(name: str, node: Node, robot) -> ParameterSpec:
    kind_node = node.mapping(required=("kind", "bounds"), optional=("kind", "bounds", "joint", "frame", "to", "unit"))
    kind = kind_node["kind"].string(tuple(KINDS))
    unit, required, optional = KINDS[kind]
    keys = node.mapping(required=("kind", "bounds", *required), optional=("unit", *optional))
    if "unit" in keys and keys["unit"].string() != unit:
        raise keys["unit"].error(f"a {kind} is in {unit} (SI units), got {keys['unit'].value!r}")
    bounds = keys["bounds"].vector(2)
    if not bounds[0] <= bounds[1]:
        raise keys["bounds"].error(f"expected [lower, upper] with lower <= upper, got {list(bounds)}")
    if kind in ("link_mass", "link_length", "rotor_arm", "thrust_limit", "torque_limit") and bounds[0] <= 0:
        raise keys["bounds"].error(f"a {kind} must stay positive, got a lower bound of {bounds[0]:g}")
    if kind == "end_mass" and bounds[0] < 0:
        raise keys["bounds"].error(f"an added mass is >= 0, got a lower bound of {bounds[0]:g}")
    refs = {k: _joint_or_frame(keys[k], robot, "joint" if k == "joint" else "frame") for k in ("joint", "frame", "to")
            if k in keys}
    return ParameterSpec(name, kind, bounds[0], bounds[1], **refs)


def _design_values(node: Node, P: int) -> str | tuple[float, ...]:
    """'nominal', 'best' or P values (one per parameter, in the file's order)."""
    if isinstance(node.value, str):
        return node.string(("nominal", "best"))
    return node.vector(P)


def load_study_file(file: str | Path) -> StudySpec:
    """Read and validate a study file and every mission it names (no JAX)."""
    from ..missions import bundled_missions, load_mission_file

    file = Path(file)
    root = Node(load_yaml(file), file)
    keys = root.mapping(required=("missions", "parameters"),
                        optional=("name", "description", "metrics", "sweep", "optimise", "gradient_check", "solver", "batch"))
    missions = []
    robot = None
    bundled = bundled_missions()
    for node in keys["missions"].sequence(min_len=1):
        mk = node.mapping(required=("mission",), optional=("weight",))
        name = mk["mission"].string()
        path = bundled.get(name) or (file.parent / name if not Path(name).is_absolute() else Path(name))
        if not Path(path).exists():
            raise mk["mission"].error(f"no bundled mission or file named {name!r}{did_you_mean(name, bundled)}; "
                                      f"bundled: {', '.join(bundled)}")
        spec = load_mission_file(path)
        if robot is not None and spec.robot.description.name != robot.description.name:
            raise mk["mission"].error(f"every mission of a study flies one robot: {spec.robot.description.name!r} "
                                      f"here, {robot.description.name!r} before")
        robot = spec.robot
        missions.append(MissionEntry(spec.name, spec, mk["weight"].number(positive=True) if "weight" in mk else 1.0))
    params = tuple(_parameter(n, pn, robot) for n, pn in keys["parameters"].items())
    if not params:
        raise keys["parameters"].error("expected at least one design parameter")
    P = len(params)
    available = metric_names(robot.joints)

    def metric(node: Node) -> str:
        return node.string(available)

    metrics = tuple(metric(n) for n in keys["metrics"].sequence(min_len=1)) if "metrics" in keys else available
    sweep = None
    if "sweep" in keys:
        sk = keys["sweep"].mapping(required=("kind",), optional=("points", "samples", "seed"))
        kind = sk["kind"].string(SWEEPS)
        if kind == "grid":
            if "points" not in sk:
                raise keys["sweep"].error("a grid needs 'points' (values per parameter)")
            points = sk["points"].integer(min=1, max=MAX_DESIGNS)
            if points**P > MAX_DESIGNS:
                raise sk["points"].error(f"{points}^{P} = {points**P:,} designs; at most {MAX_DESIGNS:,}")
            sweep = SweepSpec(kind, points=points)
        else:
            if "samples" not in sk:
                raise keys["sweep"].error(f"a {kind} sweep needs 'samples'")
            sweep = SweepSpec(kind, samples=sk["samples"].integer(min=1, max=MAX_DESIGNS),
                              seed=sk["seed"].integer(min=0) if "seed" in sk else 0)
    optimise = None
    if "optimise" in keys:
        ok = keys["optimise"].mapping(required=("objective",), optional=("constraints", "start", "max_iter", "tolerance"))
        objective = tuple((n, v.number()) for n, v in ok["objective"].items())
        for n, _ in objective:
            if n not in available or n == "converged":
                raise ConfigError(file, f"optimise.objective.{n}", f"expected a metric to minimise, one of "
                                  f"{', '.join(m for m in available if m != 'converged')}{did_you_mean(n, available)}")
        if not objective:
            raise ok["objective"].error("expected at least one metric with its weight")
        cons = []
        if "constraints" in ok:
            for n, cn in ok["constraints"].items():
                if n not in available or n == "converged":
                    raise ConfigError(file, f"optimise.constraints.{n}", f"expected a metric{did_you_mean(n, available)}")
                ck = cn.mapping(optional=("min", "max"))
                if not ck:
                    raise cn.error("expected 'min' and/or 'max'")
                cons.append((n, ck["min"].number() if "min" in ck else None, ck["max"].number() if "max" in ck else None))
        start = _design_values(ok["start"], P) if "start" in ok else "nominal"
        if start == "best" and sweep is None:
            raise ok["start"].error("'best' starts from the sweep's best design: the study has no sweep")
        fixed = [p.name for p in params if p.kind not in DIFFERENTIABLE]
        if fixed:
            raise keys["optimise"].error(f"gradient-based optimisation needs differentiable parameters; "
                                         f"{', '.join(fixed)} (actuator limits) are for sweeps only")
        optimise = OptimiseSpec(objective, tuple(cons), start, ok["max_iter"].integer(min=1, max=1000) if "max_iter" in ok else 20,
                                ok["tolerance"].number(positive=True) if "tolerance" in ok else 1e-6)
    check_at, check_step = (), 1e-4
    if "gradient_check" in keys:
        gk = keys["gradient_check"].mapping(optional=("at", "step"))
        check_at = tuple(_design_values(n, P) for n in gk["at"].sequence(min_len=1)) if "at" in gk else ("nominal",)
        check_step = gk["step"].number(positive=True, max=0.1) if "step" in gk else 1e-4
    max_iter, th_stop = 150, 1e-12
    if "solver" in keys:
        sv = keys["solver"].mapping(optional=("max_iter", "th_stop"))
        max_iter = sv["max_iter"].integer(min=1, max=MAX_ITERATIONS) if "max_iter" in sv else max_iter
        th_stop = sv["th_stop"].number(positive=True) if "th_stop" in sv else th_stop
    batch = keys["batch"].integer(min=1, max=65536) if "batch" in keys else 8
    if sweep is None and optimise is None and not check_at:
        raise root.error("nothing to do: give a 'sweep', an 'optimise' block or a 'gradient_check'")
    for values in ([optimise.start] if optimise and not isinstance(optimise.start, str) else []) + \
            [v for v in check_at if not isinstance(v, str)]:
        for p, v in zip(params, values, strict=True):
            if not p.lower <= v <= p.upper:
                raise root.error(f"design value {v:g} of {p.name!r} outside its bounds [{p.lower:g}, {p.upper:g}]")
    name = keys["name"].string() if "name" in keys else file.stem
    description = keys["description"].string() if "description" in keys else ""
    return StudySpec(name, description, str(file), tuple(missions), params, metrics, sweep, optimise, check_at, check_step,
                     max_iter, th_stop, batch)


STUDY_LIBRARY = Path(__file__).parent / "library"


def load_study(study: str | Path) -> StudySpec:
    """A bundled study by name, or a study file by path (validated)."""
    from .._validate import bundled_yaml_files, resolve_file

    bundled = bundled_yaml_files(STUDY_LIBRARY)
    file = resolve_file(study, bundled, (".yaml", ".yml"))
    if file is None:
        raise ConfigError(None, "study", f"no bundled study or file named {str(study)!r}{did_you_mean(str(study), bundled)}; "
                                         f"bundled: {', '.join(bundled) or 'none'}")
    return load_study_file(file)
