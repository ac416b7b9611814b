"""Derived quantities of a trajectory (numpy): attitude, platform torques, electrical power.

Power model (documented assumptions, every constant a parameter):

- **Rotors.** Per-motor current from thrust, I(T) = k T^p, fitted through the Borinot
  paper's two figures: 5 A per motor at hover (~4.7 N) and 35 A at full thrust (16.1 N)
  (``../shared/docs/paper_experiments.md``). This gives p = ln 7 / ln(16.1/4.7) ~= 1.58,
  close to momentum theory's 1.5. Electrical power = battery voltage x total current
  (default 22.2 V, 6S nominal).
- **Limb.** ODRI actuator: current i = tau / (Kt N) with Kt = 0.025 N m/A and N = 9
  (``runtime_interfaces.md`` section 2.5). Electrical power = max(tau qdot, 0) + R i^2:
  positive mechanical power (no regeneration) plus winding losses. R = 0.3 ohm is an
  *assumption* (typical of a 4004-size 300 KV motor), not a Borinot figure.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

HOVER_POINT = (4.7, 5.0)  # (thrust N, current A) per motor, paper
FULL_POINT = (16.1, 35.0)
CURRENT_EXPONENT = math.log(FULL_POINT[1] / HOVER_POINT[1]) / math.log(FULL_POINT[0] / HOVER_POINT[0])
CURRENT_GAIN = HOVER_POINT[1] / HOVER_POINT[0] ** CURRENT_EXPONENT


@dataclasses.dataclass(frozen=True)
class PowerModel:
    """Electrical power model (see the module docstring)."""

    battery_voltage_v: float = 22.2
    current_gain: float = CURRENT_GAIN  # A / N^p
    current_exponent: float = CURRENT_EXPONENT
    motor_constant_nm_per_a: float = 0.025
    gear_ratio: float = 9.0
    winding_resistance_ohm: float = 0.3  # assumption

    def rotor_current(self, thrust_n):
        return self.current_gain * np.maximum(np.asarray(thrust_n), 0.0) ** self.current_exponent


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
      rotor_power, limb_power, power: (N,) electrical power [W]; energy: (N+1,) [J].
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
    rotor_power: np.ndarray
    limb_power: np.ndarray
    power: np.ndarray
    energy: np.ndarray


def analyse(model, xs, us, dt: float, power: PowerModel | None = None) -> TrajectoryAnalysis:
    """Derived quantities of (xs (N+1, nx), us (N, nu)) for a robot model."""
    from .dynamics import allocation_matrix

    power = power or PowerModel()
    xs, us = np.asarray(xs, float), np.asarray(us, float)
    nq, nj, nr = model.nq, model.nj, model.nr
    N = us.shape[0]
    t = np.arange(N + 1) * dt
    A = np.asarray(allocation_matrix(model), float)
    thrusts, torques = us[:, :nr], us[:, nr:]
    joint_rates = xs[:, nq + 6 :]
    rotor_power = power.battery_voltage_v * np.sum(power.rotor_current(thrusts), axis=1)
    qd = joint_rates[:-1]
    current = torques / (power.motor_constant_nm_per_a * power.gear_ratio)
    limb_power = np.sum(np.maximum(torques * qd, 0.0) + power.winding_resistance_ohm * current**2, axis=1)
    total = rotor_power + limb_power
    energy = np.concatenate([[0.0], np.cumsum(total * dt)])
    return TrajectoryAnalysis(
        t=t, tu=t[:-1], position=xs[:, :3], rpy=quat_to_rpy(xs[:, 3:7]), angular_velocity=xs[:, nq + 3 : nq + 6],
        joints=xs[:, 7:nq], joint_rates=joint_rates, thrusts=thrusts, torques=torques,
        propeller_torque=thrusts @ A[3:].T, rotor_power=rotor_power, limb_power=limb_power, power=total, energy=energy,
    )
