"""A fake PX4 on uXRCE-DDS: PX4's side of :mod:`..transports.px4_dds`, for the SIL vehicle.

It plays PX4's ``uxrce_dds_client`` + the agent as one DDS participant (Cyclone, restricted to
what :class:`~..transports.px4_dds.Px4DdsOptions` configures; :data:`LOOPBACK_CONFIG` in the
tests), with PX4's topics, types, QoS and stock rates:

==================================  ===========================================================
publishes ``vehicle_odometry``      100 Hz (PX4's default uXRCE limit), NED pose, NED velocity,
                                    FRD rates, stamps in microseconds of CLOCK_MONOTONIC
publishes ``vehicle_status``        what the vehicle reports (10 Hz and at every change);
                                    arming_state, nav_state (MANUAL 0, POSCTL 2, OFFBOARD 14),
                                    failsafe
publishes ``battery_status``        1 Hz (PX4's default), volts, amperes
``offboard_control_mode``           a proof of life (any sample, as PX4 counts it); its
                                    ``direct_actuator`` flag decides whether ActuatorMotors
                                    is applied
``actuator_motors``                 control[slot] in [0, 1] -> thrust [N] through the rotors'
                                    thrust curve at the battery voltage (``thrust_map``:
                                    the ESC + rotor physics); NaN or < 0: motor stopped;
                                    ignored (counted) unless the last offboard_control_mode
                                    had ``direct_actuator``
``vehicle_command``                 400 arm / disarm; 176 DO_SET_MODE with param1 = 1 and
                                    param2 = PX4 custom main mode (1 MANUAL, 3 POSCTL, 6
                                    OFFBOARD); others counted as ``unsupported``
==================================  ===========================================================

Arming, offboard entry (proof of life first) and offboard loss are the SIL vehicle's own
logic (:mod:`..sim_vehicle_model`). Not emulated: VehicleCommandAck, PX4's timesync, the
agent's session handshake, the commander's pre-arm checks.
"""

from __future__ import annotations

import collections
import math

import numpy as np
from cyclonedds.sub import InvalidSample

from ..thrust_map import ThrustMap, default_thrust_map
from ..transports import px4_dds as pd
from ..transports import px4_types as px
from ..transports import sil_protocol as sp
from ..transports.px4_modes import MAIN_MODE_FLIGHT_MODE


class FakePx4Dds:
    """PX4's DDS endpoints around the simulated vehicle.

    ``poll(t)`` takes what the runtime wrote and returns it as vehicle messages;
    ``publish(msg, t)`` turns a vehicle message into PX4's (returns False for messages that
    are not the flight controller's, e.g. joint states). ``history_depth``: reader depths per
    topic (default: 1, the newest sample wins, as PX4's uORB queue of one; vehicle commands 8).
    """

    FC_MESSAGES = (sp.OdometryMsg, sp.StatusMsg, sp.BatteryMsg)

    def __init__(self, nr: int, options: pd.Px4DdsOptions | None = None, *, thrust_map: ThrustMap | None = None,
                 odometry_rate_hz: float = 100.0, battery_rate_hz: float = 1.0, voltage_v: float = 22.2,
                 history_depth: dict[str, int] | None = None):
        self.options = options if options is not None else pd.Px4DdsOptions()
        self.nr = int(nr)
        self.thrust_map = thrust_map if thrust_map is not None else default_thrust_map()
        self.odometry_period = 1.0 / odometry_rate_hz
        self.battery_period = 1.0 / battery_rate_hz
        self.voltage_v = float(voltage_v)
        self.counts: collections.Counter[str] = collections.Counter()
        self._direct_actuator = False
        self._t_odometry = -math.inf
        self._t_battery = -math.inf
        self._dds = pd.DdsEndpoints(self.options, read=["offboard_control_mode", "actuator_motors", "vehicle_command"],
                                    write=["odometry", "status", "battery"], history_depth=history_depth)
        slots = self.options.motor_index
        self._slots = list(range(self.nr)) if slots is None else list(slots)

    # -- runtime -> vehicle ----------------------------------------------------------------

    def _take(self, key: str) -> list:
        return [m for m in self._dds.readers[key].take(N=64) if not isinstance(m, InvalidSample)]

    def poll(self, t: float) -> list[sp.Message]:
        out: list[sp.Message] = []
        for m in self._take("offboard_control_mode"):
            self._direct_actuator = bool(m.direct_actuator)
            self.counts["offboard_control_mode"] += 1
            out.append(sp.ProofOfLifeMsg())
        for m in self._take("vehicle_command"):
            msg = self._command(m)
            if msg is not None:
                out.append(msg)
        for m in self._take("actuator_motors"):
            if not self._direct_actuator:
                self.counts["actuator_motors:no_direct_actuator"] += 1
                continue
            u = np.array([m.control[i] for i in self._slots], float)
            stopped = ~np.isfinite(u) | (u < 0)
            thrust = self.thrust_map.thrust(self.voltage_v, np.clip(np.where(stopped, 0.0, u), 0.0, 1.0))
            thrust = np.where(stopped, 0.0, thrust)
            self.counts["actuator_motors"] += 1
            out.append(sp.RotorThrustsMsg(t_sample=m.timestamp_sample * 1e-6, thrust_n=np.asarray(thrust, float)))
        return out

    def _command(self, m: px.VehicleCommand) -> sp.Message | None:
        if m.command == px.VehicleCommand.VEHICLE_CMD_COMPONENT_ARM_DISARM:
            self.counts["arm"] += 1
            return sp.ArmMsg(m.param1 > 0.5)
        if m.command == px.VehicleCommand.VEHICLE_CMD_DO_SET_MODE and round(m.param1) == 1:
            mode = MAIN_MODE_FLIGHT_MODE.get(int(round(m.param2)))
            if mode is not None:
                self.counts["mode"] += 1
                return sp.ModeMsg(mode)
        self.counts["unsupported"] += 1
        return None

    # -- vehicle -> runtime ----------------------------------------------------------------

    def publish(self, msg: sp.Message, t: float) -> bool:
        if not isinstance(msg, self.FC_MESSAGES):
            return False
        stamp = int(t * 1e6)
        if isinstance(msg, sp.OdometryMsg):
            if t < self._t_odometry + self.odometry_period - 1e-4:
                return True
            # PX4's SubscriptionInterval: the next slot from the last one, not from now (the mean
            # rate stays 100 Hz on the vehicle's 250 Hz grid), never more than a period behind
            slot = self._t_odometry + self.odometry_period
            self._t_odometry = t if not math.isfinite(slot) else min(max(slot, t - self.odometry_period), t)
            sample = pd.odometry_to_px4(msg.position_m, msg.quaternion_xyzw, msg.velocity_mps,
                                        msg.angular_velocity_radps, msg.t_sample, self.options.world, stamp)
            self._write("odometry", sample)
        elif isinstance(msg, sp.StatusMsg):
            self._write("status", px.VehicleStatus(
                timestamp=stamp, arming_state=(px.VehicleStatus.ARMING_STATE_ARMED if msg.armed
                                               else px.VehicleStatus.ARMING_STATE_DISARMED),
                nav_state=pd.MODE_NAV_STATE[msg.mode], nav_state_user_intention=pd.MODE_NAV_STATE[msg.mode],
                failsafe=bool(msg.failsafe), system_id=self.options.target_system,
                component_id=self.options.target_component, pre_flight_checks_pass=True))
        else:
            if t - self._t_battery < self.battery_period - 1e-4:
                return True
            self._t_battery = t
            self.voltage_v = float(msg.voltage_v)
            self._write("battery", px.BatteryStatus(
                timestamp=stamp, connected=True, voltage_v=msg.voltage_v, voltage_filtered_v=msg.voltage_v,
                current_a=msg.current_a if math.isfinite(msg.current_a) else -1.0,
                remaining=msg.remaining if math.isfinite(msg.remaining) else -1.0, cell_count=6))
        return True

    def _write(self, key: str, sample) -> None:
        try:
            self._dds.writers[key].write(sample)
            self.counts[f"sent:{key}"] += 1
        except Exception:  # noqa: BLE001 - counted; the vehicle loop goes on
            self.counts[f"sent:{key}:error"] += 1

    def matched(self) -> dict[str, int]:
        return self._dds.matched()

    def stats(self) -> dict:
        return dict(self.counts)

    def close(self) -> None:
        self._dds.close()
