"""Derived quantities of a trajectory (numpy): attitude, platform torques, electrical power.

Electrical power needs the robot's power model, a
:class:`~borinot_jax.dynamics.description.PowerModel` declared by the ``power_model`` key of
its platform file (``RobotDescription.power_model``; None when the file has none: then no
power or energy is computed). The model's form:

- **Rotors.** Per-motor current from thrust, I(T) = k T^p, fitted through two (thrust,
  current) points of the platform file. Electrical power = battery voltage x total current.
- **Limb.** Joint actuator current i = tau / (Kt N) (motor constant Kt, gear ratio N).
  Electrical power = max(tau qdot, 0) + R i^2: positive mechanical power (no regeneration)
  plus winding losses (R: winding resistance).

The numbers and their sources are in the platform files (``borinot_jax/dynamics/platforms``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .dynamics.description import PowerModel

__all__ = ["PowerModel", "TrajectoryAnalysis", "analyse", "frame_translation_errors", "quat_to_rpy"]


def quat_to_rpy(quat_xyzw) -> np.ndarray:
    """(roll, pitch, yaw) [rad] of quaternions (..., 4), R = Rz Ry Rx."""
    x, y, z, w = (quat_xyzw[..., i] for i in range(4))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


@dataclasses.dataclass(frozen=True)
class TrajectoryAnalysis:
    """Time series (arrays over nodes) of one trajectory. Controls are held over a node.

    Attributes:
      t: (N+1,) node times [s]; tu: (N,) control times [s].
      position: (N+1, 3) base position [m]; rpy: (N+1, 3) attitude [rad].
      angular_velocity: (N+1, 3) base angular velocity, base frame [rad/s].
      joints, joint_rates: (N+1, nj) [rad], [rad/s].
      thrusts: (N, nr) [N]; torques: (N, nj) [N m].
      propeller_torque: (N, 3) moment of the rotor thrusts and drag about the base origin,
        base frame [N m] (the torque on the platform from the propellers only).
      rotor_power, limb_power, power: (N,) electrical power [W]; energy: (N+1,) [J]; all
        four None when no power model was given.
    """

    t: np.ndarray
    tu: np.ndarray
    position: np.ndarray
    rpy: np.ndarray
    angular_velocity: np.ndarray
    joints: np.ndarray
    joint_rates: np.ndarray
    thrusts: np.ndarray
    torques: np.ndarray
    propeller_torque: np.ndarray
    rotor_power: np.ndarray | None
    limb_power: np.ndarray | None
    power: np.ndarray | None
    energy: np.ndarray | None

    def summary(self) -> dict:
        """Peak pitch and roll [deg], energy [kJ] and peak power [W] (None without a power model)."""
        return {"peak_pitch_deg": float(abs(self.rpy[:, 1]).max() * 57.29577951308232),
                "peak_roll_deg": float(abs(self.rpy[:, 0]).max() * 57.29577951308232),
                "energy_kj": None if self.energy is None else float(self.energy[-1] / 1e3),
                "peak_power_w": None if self.power is None else float(self.power.max())}


def analyse(model, xs, us, dt: float, power: PowerModel | None = None) -> TrajectoryAnalysis:
    """Derived quantities of (xs (N+1, nx), us (N, nu)) for a robot model.

    Args:
      power: the electrical power model (e.g. ``description.power_model``); None: no power
        and energy series.
    """
    from .dynamics import allocation_matrix

    xs, us = np.asarray(xs, float), np.asarray(us, float)
    nq, nj, nr = model.nq, model.nj, model.nr
    N = us.shape[0]
    t = np.arange(N + 1) * dt
    A = np.asarray(allocation_matrix(model), float)
    thrusts, torques = us[:, :nr], us[:, nr:]
    joint_rates = xs[:, nq + 6 :]
    rotor_power = limb_power = total = energy = None
    if power is not None:
        rotor_power = power.battery_voltage_v * np.sum(power.rotor_current(thrusts), axis=1)
        if power.has_joint_actuator:
            qd = joint_rates[:-1]
            current = torques / (power.motor_constant_nm_per_a * power.gear_ratio)
            limb_power = np.sum(np.maximum(torques * qd, 0.0) + power.winding_resistance_ohm * current**2, axis=1)
        elif nj == 0:
            limb_power = np.zeros(N)
        else:
            raise ValueError(f"analyse: the power model has no joint actuator model and the robot has {nj} joints")
        total = rotor_power + limb_power
        energy = np.concatenate([[0.0], np.cumsum(total * dt)])
    return TrajectoryAnalysis(
        t=t, tu=t[:-1], position=xs[:, :3], rpy=quat_to_rpy(xs[:, 3:7]), angular_velocity=xs[:, nq + 3 : nq + 6],
        joints=xs[:, 7:nq], joint_rates=joint_rates, thrusts=thrusts, torques=torques,
        propeller_torque=thrusts @ A[3:].T, rotor_power=rotor_power, limb_power=limb_power, power=total, energy=energy,
    )


def frame_translation_errors(mission, t, xs, stride: int = 5) -> tuple[float, float] | None:
    """(RMS, max) [m] of the frame position error during the stages with a frame translation task.

    For every stage of ``mission`` (a :class:`~borinot_jax.missions.CompiledMission`) with a
    ``frame_translation`` term of positive weight, the distance between that frame and the
    term's reference at every ``stride``-th of the states ``xs`` (K, nx) whose times ``t``
    (K,) [s] fall in the stage. None when the mission has no such term.
    """
    import jax.numpy as jnp

    from .dynamics import frame_placement

    model, spec = mission.model, mission.spec
    t, xs = np.asarray(t), np.asarray(xs)
    errs = []
    for stage, (t0, t1) in zip(spec.stages, spec.stage_times(), strict=True):
        for term in stage.terms:
            if term.kind == "frame_translation" and term.weight > 0:
                f = model.frame_id(term.frame)
                mask = (t >= t0) & (t < t1)
                for x in xs[mask][::stride]:
                    p = np.asarray(frame_placement(model, jnp.asarray(x[: model.nq]), f)[1])
                    errs.append(np.linalg.norm(p - term.ref))
    if not errs:
        return None
    e = np.array(errs)
    return float(np.sqrt(np.mean(e**2))), float(e.max())
