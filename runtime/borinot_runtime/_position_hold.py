"""A crude stand-in for PX4's position mode, for the SIL vehicle (numpy, no JAX).

A geometric controller (Lee et al. 2010, simplified): a PD on position gives the desired
force, its direction the desired thrust axis (tilt limited), the setpoint's yaw the rest of
the attitude; a PD on SO(3) with the base body's diagonal inertia gives the moment; the base
wrench is allocated to the rotors by the pseudo-inverse of the allocation matrix, about the
whole robot's centre of mass (so a limb off centre is compensated), then clipped to the
thrust bounds. It ignores the limb's reaction and the rotor lag; good enough to keep the
SIL vehicle in the air as the runtime's fallback target, not a model of PX4's controller.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .frames import quat_xyzw_to_rot as quat_to_rot


@dataclasses.dataclass(frozen=True)
class PositionHoldGains:
    """Position PD [1/s^2, 1/s], attitude natural frequency [rad/s] and damping ratio, and the
    largest tilt commanded [rad]."""

    kp: float = 4.0
    kd: float = 3.5
    attitude_omega_radps: float = 12.0
    attitude_damping: float = 0.8
    max_tilt_rad: float = 0.5


def cross(a, b) -> np.ndarray:
    """a x b of two 3-vectors (np.cross costs ~10 us a call on small arrays)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def yaw_of(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


class PositionHold:
    """Rotor thrusts that hold a position and yaw setpoint.

    Args:
      allocation: (6, nr) base wrench per unit rotor thrust (``RobotDescription.allocation_matrix``).
      mass_kg: the robot's total mass (the nominal one: a mass mismatch shows as a sag).
      inertia_diag: (3,) base inertia about its principal axes [kg m^2] (a crude diagonal).
      thrust_bounds: (lo (nr,), hi (nr,)) [N].
      gravity_mps2: magnitude of gravity.
    """

    def __init__(self, allocation: np.ndarray, mass_kg: float, inertia_diag: np.ndarray, thrust_bounds, *,
                 gravity_mps2: float = 9.81, gains: PositionHoldGains = PositionHoldGains()):
        self.pinv = np.linalg.pinv(np.asarray(allocation, float))
        self.mass = float(mass_kg)
        self.inertia = np.asarray(inertia_diag, float)
        self.lo, self.hi = (np.asarray(b, float) for b in thrust_bounds)
        self.g = float(gravity_mps2)
        self.gains = gains

    def thrusts(self, x: np.ndarray, nj: int, com_base: np.ndarray, setpoint: tuple[np.ndarray, float]) -> np.ndarray:
        """Thrusts (nr,) at state x (our layout), centre of mass ``com_base`` (base frame),
        towards ``setpoint = (position (3,), yaw)``."""
        g = self.gains
        p, R = x[:3], quat_to_rot(x[3:7])
        v_world = R @ x[7 + nj : 10 + nj]
        w = x[10 + nj : 13 + nj]
        p_sp, yaw_sp = setpoint
        f = self.mass * (g.kp * (p_sp - p) - g.kd * v_world + np.array([0.0, 0.0, self.g]))
        f[2] = max(f[2], 0.2 * self.mass * self.g)
        horizontal = np.linalg.norm(f[:2])
        limit = np.tan(g.max_tilt_rad) * f[2]
        if horizontal > limit:
            f[:2] *= limit / horizontal
        b3 = f / np.linalg.norm(f)
        b2 = cross(b3, (np.cos(yaw_sp), np.sin(yaw_sp), 0.0))
        b2 /= np.linalg.norm(b2)
        Rd = np.column_stack([cross(b2, b3), b2, b3])
        E = Rd.T @ R - R.T @ Rd
        e_R = 0.5 * np.array([E[2, 1], E[0, 2], E[1, 0]])
        om = g.attitude_omega_radps
        moment = -self.inertia * (om * om * e_R + 2.0 * g.attitude_damping * om * w)
        thrust = float(f @ R[:, 2])
        wrench = np.concatenate([[0.0, 0.0, thrust], moment + cross(com_base, (0.0, 0.0, thrust))])
        return np.clip(self.pinv @ wrench, self.lo, self.hi)
