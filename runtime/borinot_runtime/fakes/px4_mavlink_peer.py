"""A fake PX4 on MAVLink 2 over UDP: PX4's side of :mod:`..transports.px4_mavlink`.

It behaves as PX4 1.13's onboard MAVLink instance does for what the runtime (and MAVSDK)
use (runtime_interfaces.md §1.3):

=============================  ==============================================================
HEARTBEAT                      1 Hz: MAV_TYPE_HEXAROTOR, MAV_AUTOPILOT_PX4, base_mode with
                               CUSTOM_MODE_ENABLED (| SAFETY_ARMED), custom_mode = main << 16
ODOMETRY                       30 Hz (PX4's onboard default) until SET_MESSAGE_INTERVAL sets
                               it (at most the vehicle's 250 Hz): LOCAL_NED pose, BODY_FRD
                               velocity and rates, time_usec of the sample
BATTERY_STATUS, SYS_STATUS     1 Hz: 6 cell voltages [mV] (total / 6), current [cA]
COMMAND_LONG                   ACKed (COMMAND_ACK): 400 arm / disarm; 176 DO_SET_MODE
                               (custom main mode 1 MANUAL, 3 POSCTL, 6 OFFBOARD: offboard only
                               within ``offboard_entry_window_s`` of a setpoint, else
                               TEMPORARILY_REJECTED); 511 SET_MESSAGE_INTERVAL; 512
                               REQUEST_MESSAGE (AUTOPILOT_VERSION); others UNSUPPORTED
AUTOPILOT_VERSION              ``version`` (default 1.13.3): a PX4 that still has the path
SET_ACTUATOR_CONTROL_TARGET    group ``actuator_group``: controls[slot] in [-1, 1] -> u =
                               (c + 1) / 2 -> thrust through the rotor curve (``thrust_map``);
                               refused (counted) when ``version`` >= 1.14, as PX4 dropped it;
                               a setpoint: the offboard proof of life
=============================  ==============================================================

A repeated COMMAND_LONG (confirmation > 0) is acknowledged again and applied again (PX4 does
the same for idempotent commands). Arming, offboard loss and the plant are the SIL vehicle's.
"""

from __future__ import annotations

import collections
import math
import socket

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ..interfaces import FlightMode
from ..thrust_map import ThrustMap, default_thrust_map
from ..transports import px4_mavlink as pm
from ..transports import sil_protocol as sp
from ..transports.px4_modes import CMD_COMPONENT_ARM_DISARM, CMD_DO_SET_MODE, MAIN_MODE_FLIGHT_MODE, MODE_REQUEST
from ..transports.udp import drain_datagrams


class FakePx4Mavlink:
    """PX4's MAVLink endpoint around the simulated vehicle (``poll`` / ``publish`` as
    :class:`~.px4_dds_peer.FakePx4Dds`), on its own UDP socket sending to ``peer``."""

    FC_MESSAGES = (sp.OdometryMsg, sp.StatusMsg, sp.BatteryMsg)

    def __init__(self, nr: int, peer: tuple[str, int], *, bind: tuple[str, int] = ("127.0.0.1", 0),
                 thrust_map: ThrustMap | None = None, version: tuple[int, int, int] = (1, 13, 3),
                 actuator_group: int = 0, motor_index: tuple[int, ...] | None = None, system_id: int = 1,
                 component_id: int = 1, voltage_v: float = 22.2, offboard_entry_window_s: float = 0.5,
                 odometry_rate_hz: float = 30.0):
        self.nr, self.peer = int(nr), peer
        self.thrust_map = thrust_map if thrust_map is not None else default_thrust_map()
        self.version, self.actuator_group = tuple(version), int(actuator_group)
        self.slots = list(range(self.nr)) if motor_index is None else list(motor_index)
        self.voltage_v, self.offboard_entry_window_s = float(voltage_v), float(offboard_entry_window_s)
        self.counts: collections.Counter[str] = collections.Counter()
        self._mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(bind)
        self._sock.setblocking(False)
        self._armed, self._mode = False, FlightMode.POSITION
        self._t_setpoint = -math.inf
        self._period = {mavlink.MAVLINK_MSG_ID_ODOMETRY: 1.0 / odometry_rate_hz,
                        mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0, mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
                        mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0}
        self._next = {k: -math.inf for k in self._period}
        self._current_a = 0.0

    @property
    def port(self) -> int:
        return self._sock.getsockname()[1]

    def takes_actuator_targets(self) -> bool:
        return self.version[:2] <= pm.LAST_ACTUATOR_TARGET_RELEASE

    # -- runtime -> vehicle ----------------------------------------------------------------

    def poll(self, t: float) -> list[sp.Message]:
        out: list[sp.Message] = []
        for data, _ in drain_datagrams(self._sock):
            try:
                messages = self._parser.parse_buffer(data) or []
            except Exception:  # noqa: BLE001
                self.counts["undecodable"] += 1
                continue
            for m in messages:
                self.counts[f"in:{m.get_type()}"] += 1
                out.extend(self._handle(m, t))
        if self._due(mavlink.MAVLINK_MSG_ID_HEARTBEAT, t):
            self._heartbeat()
        return out

    def _handle(self, m, t: float) -> list[sp.Message]:
        name = m.get_type()
        if name == "SET_ACTUATOR_CONTROL_TARGET":
            if not self.takes_actuator_targets():
                self.counts["actuator_target:not_in_this_version"] += 1
                return []
            if m.group_mlx != self.actuator_group:
                self.counts["actuator_target:other_group"] += 1
                return []
            self._t_setpoint = t
            c = np.array([m.controls[i] for i in self.slots], float)
            u = np.clip((np.where(np.isfinite(c), c, -1.0) + 1.0) / 2.0, 0.0, 1.0)
            thrust = np.asarray(self.thrust_map.thrust(self.voltage_v, u), float)
            return [sp.ProofOfLifeMsg(), sp.RotorThrustsMsg(t_sample=m.time_usec * 1e-6, thrust_n=thrust)]
        if name == "COMMAND_LONG":
            if m.target_system not in (0, self._mav.srcSystem):
                self.counts["command:other_system"] += 1
                return []
            return self._command(m, t)
        return []

    def _command(self, m, t: float) -> list[sp.Message]:
        out: list[sp.Message] = []
        result = mavlink.MAV_RESULT_ACCEPTED
        if m.command == CMD_COMPONENT_ARM_DISARM:
            out.append(sp.ArmMsg(m.param1 > 0.5))
        elif m.command == CMD_DO_SET_MODE and int(m.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            mode = MAIN_MODE_FLIGHT_MODE.get(int(round(m.param2)))
            if mode is None:
                result = mavlink.MAV_RESULT_UNSUPPORTED
            elif mode is FlightMode.OFFBOARD and t - self._t_setpoint > self.offboard_entry_window_s:
                result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # PX4: no offboard setpoint stream yet
            else:
                out.append(sp.ModeMsg(mode))
        elif m.command == pm.CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = int(m.param1), m.param2
            if msg_id in self._period and interval_us > 0:
                self._period[msg_id] = max(interval_us * 1e-6, 0.004)  # at most the vehicle's 250 Hz
        elif m.command == pm.CMD_REQUEST_MESSAGE and int(m.param1) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._send(self._mav.autopilot_version_encode(
                mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                pm.encode_version(*self.version), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0))
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self.counts[f"command:{m.command}:{pm.ACK_RESULTS.get(result, result)}"] += 1
        self._send(self._mav.command_ack_encode(m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))
        return out

    # -- vehicle -> runtime ----------------------------------------------------------------

    def publish(self, msg: sp.Message, t: float) -> bool:
        if not isinstance(msg, self.FC_MESSAGES):
            return False
        if isinstance(msg, sp.StatusMsg):
            changed = (msg.armed, msg.mode) != (self._armed, self._mode)
            self._armed, self._mode = msg.armed, msg.mode
            if changed:
                self._heartbeat()
        elif isinstance(msg, sp.OdometryMsg):
            if self._due(mavlink.MAVLINK_MSG_ID_ODOMETRY, t):
                self._odometry(msg)
        else:
            self.voltage_v = float(msg.voltage_v)
            self._current_a = float(msg.current_a) if math.isfinite(msg.current_a) else -1.0
            if self._due(mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, t):
                cell = int(round(self.voltage_v * 1e3 / 6))
                self._send(self._mav.battery_status_encode(
                    0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 2500,
                    [cell] * 6 + [pm.UINT16_MAX] * 4, int(self._current_a * 100) if self._current_a >= 0 else -1,
                    -1, -1, -1))
            if self._due(mavlink.MAVLINK_MSG_ID_SYS_STATUS, t):
                self._send(self._mav.sys_status_encode(0, 0, 0, 0, int(self.voltage_v * 1e3),
                                                       int(self._current_a * 100) if self._current_a >= 0 else -1,
                                                       -1, 0, 0, 0, 0, 0, 0))
        return True

    def _due(self, msg_id: int, t: float) -> bool:
        """PX4's stream scheduling: the next slot one period after the last (mean rate kept)."""
        if t < self._next[msg_id] - 1e-4:
            return False
        slot = self._next[msg_id] + self._period[msg_id]
        self._next[msg_id] = t + self._period[msg_id] if not math.isfinite(slot) else max(slot, t)
        return True

    def _heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self._armed else 0)
        main = MODE_REQUEST.get(self._mode, 0)
        self._send(self._mav.heartbeat_encode(mavlink.MAV_TYPE_HEXAROTOR, mavlink.MAV_AUTOPILOT_PX4, base, main << 16,
                                              mavlink.MAV_STATE_ACTIVE if self._armed else mavlink.MAV_STATE_STANDBY))

    def _odometry(self, msg: sp.OdometryMsg) -> None:
        from .. import frames

        q = frames.attitude_to_ned_frd(msg.quaternion_xyzw)
        p = frames.position_to_ned(msg.position_m)
        v = frames.body_vector_to_frd(msg.velocity_mps)
        w = frames.body_vector_to_frd(msg.angular_velocity_radps)
        nan21 = [math.nan] * 21
        self._send(self._mav.odometry_encode(
            int(round(msg.t_sample * 1e6)), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, *map(float, p),
            [float(c) for c in q], *map(float, v), *map(float, w), nan21, nan21, 0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE,
            100))

    def _send(self, msg) -> None:
        data = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        try:
            self._sock.sendto(data, self.peer)
            self.counts[f"out:{msg.get_type()}"] += 1
        except OSError:
            self.counts["out:dropped"] += 1

    def stats(self) -> dict:
        return dict(self.counts)

    def close(self) -> None:
        self._sock.close()
