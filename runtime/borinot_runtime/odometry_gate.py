"""Receive-side odometry filter: reject NaN/inf and physically implausible samples.

**Why.** A state estimate that jumps (an EKF reset, a motion-capture marker swap), has a
non-unit quaternion or NaN would be fed straight into the MPC and the hold controller. The
transport checks each decoded sample here, in its receive thread, before putting it into the
:class:`~.interfaces.Latest` slot; a rejected sample is counted (``Latest.reject``) and simply
not used, so the odometry ages and the supervisor's odometry watchdog
(:mod:`.supervisor`) takes over if rejections persist.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import math

import numpy as np

from .interfaces import Odometry


class OdometryVerdict(enum.StrEnum):
    """The gate's answer for one odometry sample."""

    ACCEPTED = "accepted"
    NON_FINITE = "non_finite"  # NaN or inf in any field or stamp
    QUATERNION_NORM = "quaternion_norm"  # | |q| - 1 | above tolerance
    SPEED = "speed"  # linear speed above the limit
    ANGULAR_SPEED = "angular_speed"  # angular speed above the limit
    NOT_NEWER = "not_newer"  # t_sample not after the last accepted sample's
    POSITION_JUMP = "position_jump"  # moved farther than the limits allow since the last one


@dataclasses.dataclass(frozen=True)
class OdometryGateConfig:
    """Plausibility limits for odometry samples.

    Attributes:
      max_speed_mps: linear speed limit [m/s] (an indoor arena: 10 m/s).
      max_angular_speed_radps: angular speed limit [rad/s] (well below gyro saturation).
      quaternion_norm_tol: accepted | |q| - 1 |.
      max_position_jump_m: position change [m] allowed between consecutive accepted samples
        on top of ``max_speed_mps * dt`` (dt from the sender's stamps), so a sample after a
        gap is judged by how far the vehicle could have flown, and a long gap cannot lock
        the gate out for ever.
    """

    max_speed_mps: float = 10.0
    max_angular_speed_radps: float = 30.0
    quaternion_norm_tol: float = 0.01
    max_position_jump_m: float = 0.05

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if not getattr(self, f.name) > 0:
                raise ValueError(f"OdometryGateConfig.{f.name} must be > 0, got {getattr(self, f.name)}")


class OdometryGate:
    """Rejects implausible odometry before it reaches the control loop, and counts why.

    Use in the transport's receive thread (one thread; not locked)::

        verdict = gate.check(odom)
        slot.put(odom) if verdict is OdometryVerdict.ACCEPTED else slot.reject()

    Checks in order: finite, quaternion norm, speed, angular speed, stamp newer than the
    last accepted sample, position jump from the last accepted sample. A rejected sample
    never becomes the reference for the next jump check.
    """

    def __init__(self, config: OdometryGateConfig = OdometryGateConfig()):
        self.config = config
        self._counts: collections.Counter[OdometryVerdict] = collections.Counter()
        self._last: Odometry | None = None

    @property
    def accepted(self) -> int:
        return self._counts[OdometryVerdict.ACCEPTED]

    @property
    def rejected(self) -> int:
        return sum(n for v, n in self._counts.items() if v is not OdometryVerdict.ACCEPTED)

    def counts(self) -> dict[str, int]:
        """Samples per verdict (zeros included); JSON-serialisable."""
        return {v.value: self._counts[v] for v in OdometryVerdict}

    def reset(self) -> None:
        """Forget the reference sample (e.g. after an estimator reset); counts are kept."""
        self._last = None

    def check(self, odom: Odometry) -> OdometryVerdict:
        verdict = self._verdict(odom)
        self._counts[verdict] += 1
        if verdict is OdometryVerdict.ACCEPTED:
            self._last = odom
        return verdict

    def _verdict(self, odom: Odometry) -> OdometryVerdict:
        c, V = self.config, OdometryVerdict
        if not (odom.is_finite() and math.isfinite(odom.t_sample) and math.isfinite(odom.t_received)):
            return V.NON_FINITE
        if abs(float(np.linalg.norm(odom.quaternion_xyzw)) - 1.0) > c.quaternion_norm_tol:
            return V.QUATERNION_NORM
        if float(np.linalg.norm(odom.velocity_mps)) > c.max_speed_mps:
            return V.SPEED
        if float(np.linalg.norm(odom.angular_velocity_radps)) > c.max_angular_speed_radps:
            return V.ANGULAR_SPEED
        last = self._last
        if last is not None:
            dt = odom.t_sample - last.t_sample
            if dt <= 0:
                return V.NOT_NEWER
            jump = float(np.linalg.norm(np.asarray(odom.position_m) - np.asarray(last.position_m)))
            if jump > c.max_position_jump_m + c.max_speed_mps * dt:
                return V.POSITION_JUMP
        return V.ACCEPTED
