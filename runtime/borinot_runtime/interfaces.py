"""The vehicle as the runtime sees it: typed messages and two small protocols.

A vehicle is a **flight controller** (PX4 on Borinot: odometry, status and battery in; rotor
thrusts, proof of life, arming and mode requests out) and, when the robot has limbs, a
**joint driver** (the ODRI master board: joint state in; torque + PD targets + gains out).
Every transport implements one of the protocols below and decodes its input in its own
receive thread into a :class:`Latest` slot, so the control loop only ever reads the newest
value and never blocks on I/O.

Conventions (the package docstring): world frame z up, base frame x forward z up (FLU),
base velocities in the base frame, SI units. ``t_sample`` is the sender's stamp (seconds of
its own clock), ``t_received`` the runtime clock's time of decoding (:mod:`.clock`).
"""

from __future__ import annotations

import dataclasses
import enum
import threading
from typing import Generic, Protocol, TypeVar

import numpy as np

T = TypeVar("T")


class FlightMode(enum.StrEnum):
    """Flight-controller modes the runtime asks for (PX4 names; drivers map them)."""

    MANUAL = "manual"
    POSITION = "position"  # the flight controller's own position hold: the safe action
    OFFBOARD = "offboard"  # rotor commands come from the runtime
    OTHER = "other"  # reported only: any other mode (PX4's altitude, land, return, a failsafe, ...)


@dataclasses.dataclass(frozen=True)
class Odometry:
    """The base's state estimate.

    Attributes:
      position_m: (3,) base origin in the world frame.
      quaternion_xyzw: (4,) base-to-world orientation, unit norm.
      velocity_mps: (3,) base linear velocity in the base frame.
      angular_velocity_radps: (3,) base angular velocity in the base frame.
      t_sample: sender's time of the estimate [s]; t_received: runtime clock [s].
    """

    position_m: np.ndarray
    quaternion_xyzw: np.ndarray
    velocity_mps: np.ndarray
    angular_velocity_radps: np.ndarray
    t_sample: float
    t_received: float

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(np.concatenate(
            [self.position_m, self.quaternion_xyzw, self.velocity_mps, self.angular_velocity_radps]))))


@dataclasses.dataclass(frozen=True)
class FlightStatus:
    """Armed state and current mode of the flight controller."""

    armed: bool
    mode: FlightMode
    t_received: float


@dataclasses.dataclass(frozen=True)
class Battery:
    """Battery voltage [V], current [A] and remaining charge (0..1, NaN if unknown)."""

    voltage_v: float
    current_a: float
    remaining: float
    t_received: float


@dataclasses.dataclass(frozen=True)
class JointState:
    """Joint positions [rad], velocities [rad/s], measured torques [N m] (each (nj,)), and
    the driver's error code (0: none)."""

    position_rad: np.ndarray
    velocity_radps: np.ndarray
    torque_nm: np.ndarray
    error: int
    t_sample: float
    t_received: float

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(np.concatenate([self.position_rad, self.velocity_radps]))))


@dataclasses.dataclass(frozen=True)
class JointCommand:
    """Per joint (each (nj,)): feed-forward torque [N m], PD targets [rad, rad/s] and gains
    [N m/rad, N m s/rad]; the driver applies ``tau + kp (q_ref - q) + kd (dq_ref - dq)``."""

    torque_nm: np.ndarray
    position_ref_rad: np.ndarray
    velocity_ref_radps: np.ndarray
    kp: np.ndarray
    kd: np.ndarray

    @classmethod
    def damping(cls, nj: int, kd: float) -> JointCommand:
        """The joints' safe action: zero torque, pure velocity damping towards rest."""
        z = np.zeros(nj)
        return cls(z, z, z, z, np.full(nj, float(kd)))


class Latest(Generic[T]):
    """A "latest value" slot written by one receive thread and read by the control loop.

    ``put`` swaps an immutable value in by reference (atomic under the GIL); ``get`` never
    blocks on I/O. Counts what was accepted and what a transport rejected (undecodable,
    NaN, implausible), so the supervisor and the logs can report it.
    """

    def __init__(self) -> None:
        self._value: T | None = None
        self._lock = threading.Lock()  # only for the counters
        self.received = 0
        self.rejected = 0

    def put(self, value: T) -> None:
        self._value = value
        with self._lock:
            self.received += 1

    def reject(self) -> None:
        with self._lock:
            self.rejected += 1

    def get(self) -> T | None:
        return self._value


class FlightController(Protocol):
    """The flight-controller side of a vehicle (PX4 on Borinot)."""

    def latest_odometry(self) -> Odometry | None: ...

    def latest_status(self) -> FlightStatus | None: ...

    def latest_battery(self) -> Battery | None: ...

    def send_rotor_thrusts(self, thrust_n: np.ndarray, t: float) -> None:
        """Rotor thrusts [N] (nr,), in the platform file's rotor order, stamped t [s]."""
        ...

    def send_proof_of_life(self) -> None:
        """Keep the flight controller's offboard link alive (PX4 needs >= 2 Hz)."""
        ...

    def arm(self, armed: bool) -> None: ...

    def request_mode(self, mode: FlightMode) -> None: ...

    def close(self) -> None: ...


class JointDriver(Protocol):
    """The joint side of a vehicle (the ODRI master board on Borinot)."""

    def latest(self) -> JointState | None: ...

    def send(self, command: JointCommand) -> None: ...

    def enable(self) -> None: ...

    def disable(self) -> None: ...

    def close(self) -> None: ...
