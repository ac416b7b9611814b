"""Robot descriptions: a floating-base URDF plus a platform file, as plain numpy data.

This is the only place that reads robot files. It uses Pinocchio's URDF parser (fixed links
are merged into their parents) and our own *platform file* (YAML) for what a URDF does not
hold: the rotors (position and thrust axis in the base frame, spin direction, yaw-moment /
thrust ratio, thrust bounds), rigid rotor bodies to add to the base, and joint torque bounds.

Nothing here imports JAX, and Pinocchio is imported only when a URDF is read; :func:`borinot_jax.dynamics.model.build_model` turns a
:class:`RobotDescription` into the traced :class:`~borinot_jax.dynamics.model.RobotModel`.

Platform file schema (all keys but ``urdf``, ``base_frame`` and ``rotors`` optional; a file
with ``extends: borinot`` (a bundled name or a file) starts from that file's keys and
replaces them key by key)::

    name: borinot
    urdf:                                    # a data file of an installed package, or {path: FILE}
      package: example-robot-data            # (relative to this file); see robot_files.py
      file: robots/borinot_description/urdf/borinot_flying_arm_2.urdf
    base_frame: borinot__base_link           # frame the rotor data is expressed in
    moment_ratio_m: 0.016894178              # c = cm / cf [m]: yaw moment = spin * c * thrust
    thrust_bounds_n: [0.0, 16.1]             # per rotor [N]
    joint_torque_bounds_nm: {default: 2.5}   # symmetric bound, or [lo, hi], per joint name;
                                             # a joint not listed keeps its URDF effort limit
    rotor_body:                              # a rigid body added to the base at each rotor
      mass_kg: 0.005
      inertia_kgm2: [9.75e-7, 2.73104e-4, 2.74004e-4]   # diagonal, base-aligned axes
    payloads:                                # rigid bodies fixed to the base (a rail carriage,
      - {name: carriage, mass_kg: 0.7,       # a battery): mass, position in the base frame
         position_m: [0, 0, 0], inertia_kgm2: [0, 0, 0]}   # [m], principal moments (optional)
    rotors:                                  # one entry per rotor, in control order
      - {name: rotor0, position_m: [0.0, -0.185, 0.05], axis: [0, 0, 1], spin: 1}
        # optional per rotor: moment_ratio_m, thrust_bounds_n
    power_model:                             # electrical power (borinot_jax.analysis); without
      battery_voltage_v: 22.2                # it, no power / energy is computed
      rotor_current:                         # per motor I(T) = k T^p through two points,
        - {thrust_n: 4.7, current_a: 5.0}    # in increasing order
        - {thrust_n: 16.1, current_a: 35.0}
      joint_actuator:                        # required when the robot has joints: current
        motor_constant_nm_per_a: 0.025       # i = tau / (Kt N), power max(tau dq, 0) + R i^2
        gear_ratio: 9.0
        winding_resistance_ohm: 0.3

``spin: +1`` is a propeller turning clockwise seen from above (from +axis): its drag moment on
the body is ``+c * thrust`` about the thrust axis (eagle-mpc's convention, Crocoddyl's
``ThrusterType.CW``).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from .._validate import ConfigError, Node, bundled_yaml_files, did_you_mean, load_yaml, resolve_file
from . import robot_files

PLATFORM_DIR = Path(__file__).parent / "platforms"

# Pinocchio joint models we support below the free-flyer: 1-DoF revolute / prismatic.
_REVOLUTE = {"JointModelRX": (1, 0, 0), "JointModelRY": (0, 1, 0), "JointModelRZ": (0, 0, 1)}
_PRISMATIC = {"JointModelPX": (1, 0, 0), "JointModelPY": (0, 1, 0), "JointModelPZ": (0, 0, 1)}


@dataclasses.dataclass(frozen=True)
class RotorDescription:
    """One rotor. Position [m] and unit thrust axis in the root-joint (base) frame."""

    name: str
    position: np.ndarray
    axis: np.ndarray
    spin: float
    moment_ratio: float
    thrust_min: float
    thrust_max: float


@dataclasses.dataclass(frozen=True)
class PowerModel:
    """Electrical power model of a platform, as plain numbers (``power_model`` of a platform file).

    Rotors: per-motor current I(T) = ``current_gain`` T^``current_exponent`` [A] at thrust T
    [N]; electrical power = ``battery_voltage_v`` x total current. Joint actuators (None for a
    robot without joints): current i = tau / (``motor_constant_nm_per_a`` ``gear_ratio``),
    electrical power max(tau dq, 0) + ``winding_resistance_ohm`` i^2 per joint.
    :func:`borinot_jax.analysis.analyse` evaluates it.
    """

    battery_voltage_v: float
    current_gain: float  # A / N^p
    current_exponent: float
    motor_constant_nm_per_a: float | None = None
    gear_ratio: float | None = None
    winding_resistance_ohm: float | None = None

    @classmethod
    def through_points(cls, low: tuple[float, float], high: tuple[float, float], battery_voltage_v: float,
                       **joint_actuator: float) -> PowerModel:
        """The model whose rotor current passes through two (thrust [N], current [A]) points."""
        exponent = math.log(high[1] / low[1]) / math.log(high[0] / low[0])
        return cls(battery_voltage_v, low[1] / low[0] ** exponent, exponent, **joint_actuator)

    @property
    def has_joint_actuator(self) -> bool:
        return self.motor_constant_nm_per_a is not None

    def rotor_current(self, thrust_n):
        """Per-motor current [A] at thrust [N] (negative thrust counts as zero)."""
        return self.current_gain * np.maximum(np.asarray(thrust_n), 0.0) ** self.current_exponent


@dataclasses.dataclass(frozen=True)
class RobotDescription:
    """A floating-base robot: Pinocchio model (rotor bodies merged) plus rotors and bounds.

    Attributes:
      name: robot name.
      pin_model: Pinocchio model with a free-flyer root; rotor bodies added to the base.
      rotors: rotors in control order.
      torque_bounds: (nj, 2) joint torque bounds [N m] (prismatic: [N]).
      source: the platform file it came from ("" when built in code).
      urdf: the URDF file path.
      package_dirs: folders that resolve the URDF's ``package://`` mesh URIs (Pinocchio's
        ``package_dirs`` for its geometry loaders; a viewer's mesh search path).
      power_model: the platform file's :class:`PowerModel`, or None when it declares none.
    """

    name: str
    pin_model: "pin.Model"  # noqa: F821
    rotors: tuple[RotorDescription, ...]
    torque_bounds: np.ndarray
    source: str = ""
    urdf: str = ""
    package_dirs: tuple[str, ...] = ()
    power_model: PowerModel | None = None

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.pin_model.names[2:])

    # -- numpy versions of dynamics.actuation (no JAX: used while validating files) ----------
    def allocation_matrix(self) -> np.ndarray:
        """(6, nr) base wrench (force, moment) per unit rotor thrust (``dynamics.allocation_matrix``)."""
        if not self.rotors:
            return np.zeros((6, 0))
        n = np.array([r.axis for r in self.rotors], float)
        pos = np.array([r.position for r in self.rotors], float)
        c = np.array([r.spin * r.moment_ratio for r in self.rotors], float)
        return np.concatenate([n, np.cross(pos, n) + c[:, None] * n], axis=1).T

    def actuation_matrix(self) -> np.ndarray:
        """(nv, nu) matrix B with tau = B u (``dynamics.actuation_matrix``)."""
        nr, nj = len(self.rotors), self.pin_model.nv - 6
        B = np.zeros((6 + nj, nr + nj))
        B[:6, :nr] = self.allocation_matrix()
        B[6:, nr:] = np.eye(nj)
        return B

    def control_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) control bounds (nu,): rotor thrusts [N], then joint torques [N m]."""
        lo = np.concatenate([[r.thrust_min for r in self.rotors], self.torque_bounds[:, 0]])
        hi = np.concatenate([[r.thrust_max for r in self.rotors], self.torque_bounds[:, 1]])
        return lo, hi

    def hover_controls(self, x) -> np.ndarray:
        """Minimum-norm controls giving zero acceleration at state x (``dynamics.hover_controls``,
        with Pinocchio's nonlinear effects b(q, v) instead of ours): ``pinv(B) @ b``."""
        import pinocchio as pin

        m = self.pin_model
        x = np.asarray(x, float)
        b = pin.nonLinearEffects(m, m.createData(), x[: m.nq], x[m.nq :])
        return np.linalg.pinv(self.actuation_matrix()) @ b


def bundled_platforms() -> dict[str, Path]:
    """Names and files of the platform files shipped with borinot_jax."""
    return bundled_yaml_files(PLATFORM_DIR)


def load_description(robot: str | Path) -> RobotDescription:
    """Load a robot by bundled name (``"borinot"``, ``"borinot_platform"``) or platform file path."""
    bundled = bundled_platforms()
    file = resolve_file(robot, bundled, suffixes=(".yaml", ".yml"))
    if file is not None:
        return load_platform_file(file)
    raise ConfigError(
        None, "robot", f"unknown robot {str(robot)!r}{did_you_mean(str(robot), bundled)}; "
                       f"expected one of {', '.join(bundled)} or a platform .yaml file"
    )


def load_platform_file(file: str | Path) -> RobotDescription:
    """Parse and validate a platform file (and the URDF it names)."""
    import pinocchio as pin

    file = Path(file)
    root = _with_base(Node(load_yaml(file), file))
    keys = root.mapping(
        required=("urdf", "base_frame", "rotors"),
        optional=("name", "description", "moment_ratio_m", "thrust_bounds_n", "joint_torque_bounds_nm", "rotor_body",
                  "power_model", "payloads", "extends"),
    )
    name = keys["name"].string() if "name" in keys else file.stem
    model, urdf_path = _load_urdf(keys["urdf"], file)

    base_frame = keys["base_frame"].string()
    if not model.existFrame(base_frame):
        raise keys["base_frame"].error(f"frame {base_frame!r} not in the URDF; frames: {_frame_list(model)}")
    fid = model.getFrameId(base_frame)
    if model.frames[fid].parentJoint != 1:
        raise keys["base_frame"].error("expected a frame attached to the floating base (root joint)")
    base_in_root = model.frames[fid].placement  # base_frame -> root joint frame

    default_ratio = keys["moment_ratio_m"].number() if "moment_ratio_m" in keys else None
    default_bounds = _bounds(keys["thrust_bounds_n"]) if "thrust_bounds_n" in keys else None

    rotors = []
    names = set()
    for node in keys["rotors"].sequence(min_len=1):
        r = node.mapping(
            required=("position_m", "spin"), optional=("name", "axis", "moment_ratio_m", "thrust_bounds_n")
        )
        rname = r["name"].string() if "name" in r else f"rotor{len(rotors)}"
        if rname in names:
            where = r["name"] if "name" in r else node  # an implicit name (rotorK) may collide too
            raise where.error(f"duplicate rotor name {rname!r}")
        names.add(rname)
        pos = np.array(r["position_m"].vector(3))
        if np.linalg.norm(pos) > _MAX_ROTOR_BODY:
            raise r["position_m"].error(f"expected a rotor within {_MAX_ROTOR_BODY:g} m of the base, got {pos.tolist()}")
        axis = np.array(r["axis"].vector(3)) if "axis" in r else np.array([0.0, 0.0, 1.0])
        norm = np.linalg.norm(axis)
        if norm < 1e-9:
            raise r["axis"].error("expected a non-zero thrust axis")
        spin = r["spin"].number()
        if spin not in (1.0, -1.0):
            raise r["spin"].error(f"expected +1 (clockwise seen from above) or -1, got {spin:g}")
        if "moment_ratio_m" in r:
            ratio = r["moment_ratio_m"].number(min=0.0)
        elif default_ratio is not None:
            ratio = default_ratio
        else:
            raise node.error("missing 'moment_ratio_m' (give it per rotor or at the top level)")
        if "thrust_bounds_n" in r:
            lo, hi = _bounds(r["thrust_bounds_n"])
        elif default_bounds is not None:
            lo, hi = default_bounds
        else:
            raise node.error("missing 'thrust_bounds_n' (give it per rotor or at the top level)")
        rotors.append(
            RotorDescription(
                name=rname,
                position=base_in_root.act(pos),
                axis=base_in_root.rotation @ (axis / norm),
                spin=spin,
                moment_ratio=ratio,
                thrust_min=lo,
                thrust_max=hi,
            )
        )

    if "rotor_body" in keys:
        rb = keys["rotor_body"].mapping(required=("mass_kg", "inertia_kgm2"))
        mass = rb["mass_kg"].number(min=0.0, max=_MAX_ROTOR_BODY)
        diag = rb["inertia_kgm2"].vector(3)
        if any(not 0.0 <= d <= _MAX_ROTOR_BODY for d in diag):
            raise rb["inertia_kgm2"].error(f"expected three principal moments in [0, {_MAX_ROTOR_BODY:g}] kg m^2, got {list(diag)}")
        inertia = np.diag(diag)
        for rotor in rotors:
            try:
                model.inertias[1] = model.inertias[1] + pin.Inertia(mass, rotor.position, inertia)
            except RuntimeError as err:  # Pinocchio's physical-validity checks
                raise keys["rotor_body"].error(f"not a physical rigid body at rotor {rotor.name!r}: {err}") from None

    for node in keys["payloads"].sequence() if "payloads" in keys else ():
        pk = node.mapping(required=("name", "mass_kg"), optional=("position_m", "inertia_kgm2"))
        mass = pk["mass_kg"].number(positive=True, max=100.0)
        pos = np.array(pk["position_m"].vector(3)) if "position_m" in pk else np.zeros(3)
        if np.linalg.norm(pos) > _MAX_ROTOR_BODY:
            raise pk["position_m"].error(f"expected a payload within {_MAX_ROTOR_BODY:g} m of the base, got {pos.tolist()}")
        diag = pk["inertia_kgm2"].vector(3) if "inertia_kgm2" in pk else (0.0, 0.0, 0.0)
        try:
            model.inertias[1] = model.inertias[1] + pin.Inertia(mass, base_in_root.act(pos),
                                                                base_in_root.rotation @ np.diag(diag) @ base_in_root.rotation.T)
        except RuntimeError as err:
            raise node.error(f"not a physical rigid body: {err}") from None

    torque_bounds = np.stack([-model.effortLimit[6:], model.effortLimit[6:]], axis=1) if model.nv > 6 else np.zeros((0, 2))
    if "joint_torque_bounds_nm" in keys:
        joints = list(model.names[2:])
        spec = keys["joint_torque_bounds_nm"]
        entries = spec.items()
        default = [(n, k) for n, k in entries if n == "default"]
        for jname, node in default + [(n, k) for n, k in entries if n != "default"]:
            if jname != "default" and jname not in joints:
                raise node.error(f"unknown joint {jname!r}{did_you_mean(jname, joints)}; joints: {', '.join(joints)}")
            lo_hi = _bounds(node) if isinstance(node.value, list) else (-node.number(min=0.0), node.number(min=0.0))
            idx = range(len(joints)) if jname == "default" else [joints.index(jname)]
            for i in idx:
                torque_bounds[i] = lo_hi

    _check_mass_matrix(model, keys["urdf"])
    power_model = _power_model(keys["power_model"], model.nv - 6) if "power_model" in keys else None

    return RobotDescription(
        name=name,
        pin_model=model,
        rotors=tuple(rotors),
        torque_bounds=np.asarray(torque_bounds, dtype=float),
        source=str(file),
        urdf=urdf_path,
        package_dirs=robot_files.mesh_package_dirs(urdf_path),
        power_model=power_model,
    )


def description_from_pinocchio(
    model,
    rotors: tuple[RotorDescription, ...] = (),
    torque_bounds: np.ndarray | None = None,
    name: str = "robot",
    power_model: PowerModel | None = None,
) -> RobotDescription:
    """Wrap an in-memory Pinocchio free-flyer model (e.g. a random test tree)."""
    _check_topology(model, Node(None, "<pinocchio model>", "model"))
    _check_mass_matrix(model, Node(None, "<pinocchio model>", "model"))
    nj = model.nv - 6
    if torque_bounds is None:
        torque_bounds = np.tile([-np.inf, np.inf], (nj, 1))
    return RobotDescription(name, model, tuple(rotors), np.asarray(torque_bounds, float), power_model=power_model)


def _power_model(node: Node, nj: int) -> PowerModel:
    """The ``power_model`` entry of a platform file (schema in the module docstring)."""
    keys = node.mapping(required=("battery_voltage_v", "rotor_current"), optional=("joint_actuator",))
    voltage = keys["battery_voltage_v"].number(positive=True)
    entries = keys["rotor_current"].sequence()
    if len(entries) != 2:
        raise keys["rotor_current"].error(
            f"expected 2 points [{{thrust_n: ..., current_a: ...}}, {{...}}] (increasing thrust), got {len(entries)}"
        )
    points = []
    for entry in entries:
        p = entry.mapping(required=("thrust_n", "current_a"))
        points.append((p["thrust_n"].number(positive=True), p["current_a"].number(positive=True)))
    (t0, i0), (t1, i1) = points
    if t1 <= t0:
        raise entries[1].child("thrust_n").error(f"expected a thrust above the first point's {t0:g} N, got {t1:g}")
    if i1 <= i0:
        raise entries[1].child("current_a").error(f"expected a current above the first point's {i0:g} A, got {i1:g}")
    joint = {}
    if "joint_actuator" in keys:
        ja = keys["joint_actuator"].mapping(
            required=("motor_constant_nm_per_a", "gear_ratio", "winding_resistance_ohm")
        )
        joint = dict(
            motor_constant_nm_per_a=ja["motor_constant_nm_per_a"].number(positive=True),
            gear_ratio=ja["gear_ratio"].number(positive=True),
            winding_resistance_ohm=ja["winding_resistance_ohm"].number(min=0.0),
        )
    elif nj > 0:
        raise node.error(f"missing 'joint_actuator' (the robot has {nj} joints; their power needs the actuator model)")
    return PowerModel.through_points((t0, i0), (t1, i1), voltage, **joint)


def _bounds(node: Node) -> tuple[float, float]:
    lo, hi = node.vector(2)
    if lo > hi:
        raise node.error(f"expected [lower, upper] with lower <= upper, got [{lo:g}, {hi:g}]")
    return lo, hi


def _frame_list(model) -> str:
    return ", ".join(f.name for f in model.frames if f.name != "universe")


def _with_base(root: Node, depth: int = 0) -> Node:
    """A platform file with ``extends: NAME_OR_FILE``: the base file's keys, replaced key by
    key by this file's (a shallow merge; a base's relative URDF path stays the base's)."""
    if not isinstance(root.value, dict) or "extends" not in root.value:
        return root
    where = root.child("extends")
    if depth > 4:
        raise where.error("'extends' nests too deep (a cycle?)")
    name = where.string()
    bundled = bundled_platforms()
    target = Path(name) if name.endswith((".yaml", ".yml")) else None
    if target is not None and not target.is_absolute():
        target = Path(root.file).parent / target
    base_file = resolve_file(str(target) if target else name, bundled, suffixes=(".yaml", ".yml"))
    if base_file is None:
        raise where.error(f"unknown robot {name!r}{did_you_mean(name, bundled)}; expected one of {', '.join(bundled)} "
                          f"or a platform .yaml file")
    base = _with_base(Node(load_yaml(base_file), base_file), depth + 1)
    merged = dict(base.value)
    urdf = merged.get("urdf")
    if isinstance(urdf, dict) and "path" in urdf and not Path(str(urdf["path"])).is_absolute():
        merged["urdf"] = {**urdf, "path": str(Path(base_file).parent / str(urdf["path"]))}
    merged.update({k: v for k, v in root.value.items() if k != "extends"})
    return Node(merged, root.file, root.path)


def _load_urdf(node: Node, platform_file: Path):
    """Pinocchio model (free-flyer root) and resolved URDF path of a platform file's ``urdf`` entry.

    Three forms: ``{path: FILE}`` (relative to the platform file), ``{package: DIST, file: REL}``
    (a data file of an installed distribution, found without importing it; see
    :mod:`.robot_files`), and ``{example_robot_data: LOADER}`` (a loader name of the optional
    ``example_robot_data`` module, kept for existing files).
    """
    import pinocchio as pin

    spec = node.mapping(optional=("path", "package", "file", "example_robot_data"))
    forms = [k for k in ("path", "package", "example_robot_data") if k in spec]
    if len(forms) != 1 or ("file" in spec) != ("package" in spec):
        raise node.error(
            "expected exactly one of {path: URDF file}, {package: distribution, file: path inside its data} "
            "or {example_robot_data: loader name}"
        )
    if "path" in spec:
        where = spec["path"]
        path = Path(where.string())
        if not path.is_absolute():
            path = platform_file.parent / path
        if not path.is_file():
            raise where.error(f"URDF file not found: {path}")
    elif "package" in spec:
        where = spec["file"]
        try:
            path = robot_files.find_package_file(spec["package"].string(), where.string())
        except robot_files.RobotFileNotFound as err:
            raise where.error(str(err)) from None
    else:
        where = spec["example_robot_data"]
        path = _example_robot_data_loader_urdf(where)
    xml = _floating_base_urdf(path, where)
    try:
        model = pin.buildModelFromXML(xml, pin.JointModelFreeFlyer())
    except Exception as err:  # Pinocchio raises plain RuntimeError/ValueError
        raise where.error(f"Pinocchio could not parse the URDF {path}: {err}") from None
    _check_topology(model, node)
    return model, str(Path(path).resolve())


# A continuous joint's range: unbounded (Pinocchio stores it; nothing here reads it).
_UNBOUNDED_RAD = 1e9


def _floating_base_urdf(path: Path, where: Node) -> str:
    """The URDF text as we parse it: its root must be the floating base; continuous joints
    become revolute joints of unbounded range.

    A continuous joint is a revolute joint without limits; Pinocchio would model it with
    (cos, sin) coordinates (nq = 2, nv = 1), which our state layout (one coordinate per joint)
    does not have. The dynamics are the same with the angle itself as coordinate [rad], so it
    is rewritten as ``revolute`` with limits +-1e9 rad (its effort and velocity limits kept;
    none given: unbounded torque, set bounds with ``joint_torque_bounds_nm``).
    """
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(path.read_bytes())
    except (OSError, ET.ParseError) as err:
        raise where.error(f"cannot read the URDF {path}: {err}") from None
    links = [link.get("name") for link in root.iter("link")]
    children = {c.get("link") for j in root.iter("joint") for c in j.iter("child")}
    roots = [name for name in links if name not in children]
    if roots == ["world"]:
        raise where.error(
            f"the URDF {path} starts at a link 'world' (the ROS convention for a robot fixed to the world); "
            "a flying robot's URDF must start at its floating base link: remove 'world' and its joint"
        )
    for joint in root.iter("joint"):
        if joint.get("type") == "continuous":
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit", effort=repr(float(np.finfo(float).max)), velocity=repr(float(np.finfo(float).max)))
            limit.set("lower", repr(-_UNBOUNDED_RAD))
            limit.set("upper", repr(_UNBOUNDED_RAD))
    return ET.tostring(root, encoding="unicode")


# A rotor's body [kg, kg m^2]: anything larger is a typo, and overflows the mass matrix.
_MAX_ROTOR_BODY = 100.0


def _check_mass_matrix(model, node: Node) -> None:
    """Refuse a description whose joint-space mass matrix is singular (a joint moving no inertia)."""
    import pinocchio as pin

    data = model.createData()
    for q in (pin.neutral(model), pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))):
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        if not np.all(np.isfinite(M)) or np.max(np.abs(M)) > 1e12:
            raise node.error("the mass matrix is not finite (masses, inertias or positions far too large)")
        eig = np.linalg.eigvalsh(M)
        if eig[0] > 1e-12 * max(eig[-1], 1e-300):
            continue
        weak = [model.names[j] for j in range(1, model.njoints)
                if M[model.idx_vs[j], model.idx_vs[j]] <= 1e-12 * max(eig[-1], 1e-300)]
        which = f"joint(s) {', '.join(map(repr, weak))} move no inertia" if weak else f"smallest eigenvalue {eig[0]:.3g}"
        raise node.error(
            f"the mass matrix is singular ({which}): every moving link needs a mass and inertia "
            "(a massless root link, or a massless link on a joint); give it an <inertial> or make the joint fixed"
        )


def _example_robot_data_loader_urdf(node: Node) -> Path:
    """The URDF behind an ``example_robot_data`` loader name (needs the optional loader module)."""
    name = node.string()
    try:
        import example_robot_data
    except ImportError:
        raise node.error(
            f"a loader name needs the Python module 'example_robot_data' (pip install example-robot-data-loaders), "
            f"which is not installed; or name the file, e.g. {{package: example-robot-data, "
            f"file: robots/{name}_description/urdf/{name}.urdf}}"
        ) from None
    try:
        loader = example_robot_data.robots_loader.ROBOTS[name]
    except (AttributeError, KeyError):
        known = ", ".join(sorted(getattr(getattr(example_robot_data, "robots_loader", None), "ROBOTS", {})))
        raise node.error(f"example_robot_data has no loader {name!r}; loaders: {known}") from None
    try:
        return Path(example_robot_data.load_full(name)[2])
    except Exception as err:
        raise node.error(f"example_robot_data cannot load {name!r} ({loader.__name__}): {err}") from None


def _check_topology(model, node: Node) -> None:
    if model.njoints < 2 or model.joints[1].shortname() != "JointModelFreeFlyer":
        raise node.error("expected a floating-base robot (the root joint must be a free-flyer)")
    for j in range(2, model.njoints):
        kind = model.joints[j].shortname()
        if kind not in _REVOLUTE and kind not in _PRISMATIC and kind not in (
            "JointModelRevoluteUnaligned",
            "JointModelPrismaticUnaligned",
        ):
            urdf_kind = _URDF_NAMES.get(kind[len("JointModel"):], kind)
            raise node.error(
                f"joint {model.names[j]!r} is a {urdf_kind} joint; supported below the floating base: revolute, "
                "continuous and prismatic joints (planar and floating joints are not)"
            )


# Pinocchio joint models (prefix JointModel stripped) -> what a URDF calls them, for messages.
_URDF_NAMES = {"Planar": "planar", "FreeFlyer": "floating", "RUBX": "continuous", "RUBY": "continuous",
               "RUBZ": "continuous", "RevoluteUnboundedUnaligned": "continuous", "Spherical": "spherical"}


def joint_kind_and_axis(model, j: int) -> tuple[str, np.ndarray]:
    """('R' | 'P', unit axis in the joint frame) of Pinocchio joint index j >= 2."""
    jm = model.joints[j]
    kind = jm.shortname()
    if kind in _REVOLUTE:
        return "R", np.array(_REVOLUTE[kind], float)
    if kind in _PRISMATIC:
        return "P", np.array(_PRISMATIC[kind], float)
    axis = np.array(jm.extract().axis, float)
    return ("R" if kind == "JointModelRevoluteUnaligned" else "P"), axis / np.linalg.norm(axis)
