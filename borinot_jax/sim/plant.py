"""The simulated robot: C MuJoCo, stepped at 1 kHz, with the imperfections of a real one.

Options (all off by default): mass/inertia mismatch (the plant's bodies scaled), a
first-order rotor lag (5 ms on Borinot's F90 motors), weak rotors (a thrust efficiency per
rotor), actuator saturation (MuJoCo's control ranges), state-estimate noise (on the tangent
space) and delay, and external force/torque pulses on the base (world frame).
"""

from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np

from .mujoco_model import Rail, Surface, build_mujoco, from_mujoco, to_mujoco

NOISE_GROUPS = ("position_m", "attitude_rad", "joints_rad", "linear_velocity_mps", "angular_velocity_radps", "joint_velocities_radps")


@dataclasses.dataclass(frozen=True)
class Disturbance:
    """A wrench on the base from ``start_s`` for ``duration_s``: force [N] and torque [N m],
    world frame, applied at the base origin."""

    start_s: float
    duration_s: float
    force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    torque_nm: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s


@dataclasses.dataclass(frozen=True)
class PlantOptions:
    """Simulation settings.

    Attributes:
      timestep_s: MuJoCo step (1 kHz default).
      mass_scale: plant masses and inertias = model's x this (1.05: +5 % mismatch).
      inertia_scale: the plant's rotational inertias x this, on top of mass_scale.
      rotor_time_constant_s: first-order lag of the rotor thrusts (0: ideal).
      rotor_efficiency: per rotor, the fraction of the commanded thrust (and drag moment) it
        produces (None: all 1; (1, 1, 0.8, 1, 1, 1): the third rotor at 80 %).
      noise_std: standard deviations per group (see NOISE_GROUPS), tangent-space Gaussian.
      delay_s: the state estimate is this old.
      disturbances: force pulses on the base.
      seed: of the noise.
    """

    timestep_s: float = 1e-3
    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    rotor_time_constant_s: float = 0.0
    rotor_efficiency: tuple[float, ...] | None = None
    noise_std: dict | None = None
    delay_s: float = 0.0
    disturbances: tuple[Disturbance, ...] = ()
    seed: int = 0

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Raise :class:`PlantOptionError` (a ValueError naming the field) on a bad value."""
        def number(field, v, positive=False):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v) \
                    or v < 0 or (positive and v == 0):
                raise PlantOptionError(field, f"expected a finite number {'> 0' if positive else '>= 0'}, got {v!r}")

        number("timestep_s", self.timestep_s, positive=True)
        number("mass_scale", self.mass_scale, positive=True)
        number("inertia_scale", self.inertia_scale, positive=True)
        for i, e in enumerate(self.rotor_efficiency or ()):
            number(f"rotor_efficiency[{i}]", e)
        number("rotor_time_constant_s", self.rotor_time_constant_s)
        number("delay_s", self.delay_s)
        for group, std in (self.noise_std or {}).items():
            if group not in NOISE_GROUPS:
                raise PlantOptionError("noise_std", f"unknown group {group!r}; expected one of {', '.join(NOISE_GROUPS)}")
            number(f"noise_std.{group}", std)
        for i, d in enumerate(self.disturbances):
            if not isinstance(d, Disturbance):
                raise PlantOptionError(f"disturbances[{i}]", f"expected a Disturbance, got {type(d).__name__}")
            number(f"disturbances[{i}].start_s", d.start_s)
            number(f"disturbances[{i}].duration_s", d.duration_s)
            for key in ("force_n", "torque_nm"):
                v = np.asarray(getattr(d, key), dtype=object)
                if v.shape != (3,):
                    raise PlantOptionError(f"disturbances[{i}].{key}", f"expected 3 numbers, got {getattr(d, key)!r}")
                for x in v:
                    if isinstance(x, bool) or not isinstance(x, (int, float, np.number)) or not np.isfinite(x):
                        raise PlantOptionError(f"disturbances[{i}].{key}", f"expected 3 finite numbers, got {getattr(d, key)!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise PlantOptionError("seed", f"expected an integer >= 0, got {self.seed!r}")


class PlantOptionError(ValueError):
    """An invalid :class:`PlantOptions` value. ``field`` names it (``mass_scale``,
    ``disturbances[0].force_n``, ...); ``expectation`` says what was expected."""

    def __init__(self, field: str, expectation: str):
        self.field, self.expectation = field, expectation
        super().__init__(f"PlantOptions.{field}: {expectation}")


class MujocoPlant:
    """A MuJoCo simulation of the robot of a :class:`RobotDescription`."""

    def __init__(self, desc, x0, options: PlantOptions = PlantOptions(), scene=()):
        """``scene``: contact surfaces and rails (:func:`~borinot_jax.sim.mujoco_model.scene_of`
        a mission); none: free flight, contacts disabled."""
        import mujoco

        self._mujoco = mujoco
        self.options = options
        self.surfaces = tuple(s for s in scene if isinstance(s, Surface))
        self.rails = tuple(r for r in scene if isinstance(r, Rail))
        self.model = build_mujoco(desc, timestep=options.timestep_s, mass_scale=options.mass_scale, scene=tuple(scene))
        self._touch = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"touch_{sf.name}") for sf in self.surfaces]
        rail_joints = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, f"rail_{r.name}") for r in self.rails]
        self._rail_dofs = [(int(self.model.jnt_qposadr[j]), int(self.model.jnt_dofadr[j])) for j in rail_joints]
        self.model.body_inertia[:] *= options.inertia_scale
        self.data = mujoco.MjData(self.model)
        self.nj = desc.pin_model.nv - 6
        self.nr = len(desc.rotors)
        eff = options.rotor_efficiency
        if eff is not None and len(eff) != self.nr:
            raise PlantOptionError("rotor_efficiency", f"expected {self.nr} numbers (one per rotor), got {len(eff)}")
        self._efficiency = None if eff is None else np.asarray(eff, float)
        self.base = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "base")
        self.ctrl_range = self.model.actuator_ctrlrange.copy()
        self._rng = np.random.default_rng(options.seed)
        std = options.noise_std or {}
        unknown = set(std) - set(NOISE_GROUPS)
        if unknown:
            raise ValueError(f"unknown noise groups {sorted(unknown)}; expected {NOISE_GROUPS}")
        nj = self.nj
        sizes = dict(zip(NOISE_GROUPS, (3, 3, nj, 3, 3, nj)))
        self._noise = np.concatenate([np.full(sizes[g], float(std.get(g, 0.0))) for g in NOISE_GROUPS])
        self._integrate = None
        self.reset(x0)

    def reset(self, x0) -> None:
        qpos, qvel = to_mujoco(np.asarray(x0, float), self.nj)
        self.data.qpos[: qpos.size] = qpos
        self.data.qvel[: qvel.size] = qvel
        for r, (iq, iv) in zip(self.rails, self._rail_dofs, strict=True):  # the carriage where the base is, at its speed
            self.data.qpos[iq] = (qpos[:3] - r.point) @ r.axis
            self.data.qvel[iv] = qvel[:3] @ r.axis
        self.data.time = 0.0
        self._mujoco.mj_forward(self.model, self.data)
        self.thrust = None
        n_delay = int(round(self.options.delay_s / self.options.timestep_s))
        self._history = deque([self.state()] * (n_delay + 1), maxlen=n_delay + 1)

    @property
    def t(self) -> float:
        return float(self.data.time)

    def state(self) -> np.ndarray:
        """The true state in our layout."""
        return from_mujoco(self.data.qpos, self.data.qvel, self.nj)

    def surface_forces(self) -> np.ndarray:
        """(n_surfaces, 3) the world force [N] each surface exerts on the robot now (the sum over
        its contacts with the frame's sphere; zero when not touching)."""
        out = np.zeros((len(self.surfaces), 3))
        f6 = np.zeros(6)
        for i in range(self.data.ncon):
            con = self.data.contact[i]
            for s, g in enumerate(self._touch):
                if g in (con.geom1, con.geom2):
                    self._mujoco.mj_contactForce(self.model, self.data, i, f6)
                    f = con.frame.reshape(3, 3).T @ f6[:3]  # contact frame (normal first) -> world
                    out[s] += f if f @ self.surfaces[s].normal >= 0 else -f  # the surface pushes
        return out

    def measure(self) -> np.ndarray:
        """The state estimate: delayed and noisy."""
        x = self._history[0]
        if not np.any(self._noise):
            return x.copy()
        if self._integrate is None:  # one compiled call (22 µs a sample), not dozens of eager ops
            import jax

            from ..dynamics.state import integrate

            self._integrate = jax.jit(integrate)
        dx = self._rng.normal(size=self._noise.shape) * self._noise
        return np.asarray(self._integrate(np.asarray(x), dx))

    def step(self, u) -> np.ndarray:
        """Apply controls u (nu,) for one step; returns the control actually applied."""
        u = np.clip(np.asarray(u, float), self.ctrl_range[:, 0], self.ctrl_range[:, 1])
        tau = self.options.rotor_time_constant_s
        if tau > 0:
            if self.thrust is None:
                self.thrust = u[: self.nr].copy()
            self.thrust += (1.0 - np.exp(-self.options.timestep_s / tau)) * (u[: self.nr] - self.thrust)
            u = np.concatenate([self.thrust, u[self.nr :]])
        self.data.ctrl[:] = u
        if self._efficiency is not None:  # what the rotors make of it (u stays what was applied)
            self.data.ctrl[: self.nr] = u[: self.nr] * self._efficiency
        wrench = np.zeros(6)
        for d in self.options.disturbances:
            if d.active(self.t):
                wrench += np.concatenate([d.force_n, d.torque_nm])
        self.data.xfrc_applied[self.base] = wrench
        self._mujoco.mj_step(self.model, self.data)
        self._history.append(self.state())
        return u
