"""A fake Borinot PX4 fork (microRTPS client over UDP): the Pixhawk's side of
:mod:`..transports.px4_fork`, for the SIL vehicle.

As the fork's client and commander do (runtime_interfaces.md §1.2):

- sends ``vehicle_local_position`` (NED position and velocity, all valid),
  ``vehicle_attitude`` (FRD -> NED) and ``vehicle_angular_velocity`` (FRD) with every odometry
  sample of the vehicle (250 Hz; the fork polls them every 2 ms), ``vehicle_control_mode`` at
  every status (armed; motors enabled in MOTORCTL, position control in POSCTL) and
  ``battery_status`` at 1 Hz;
- ``vehicle_command``: 400 arms / disarms; 176 with param2 = 10 enters MOTORCTL (the
  vehicle's OFFBOARD: no proof of life needed on the fork, so the fake supplies one), 3
  POSCTL, 1 MANUAL; others counted;
- ``actuator_direct_control``: ``output[slot]`` in [-1, 1] -> u = (c + 1) / 2 -> thrust through
  the rotor curve; held for ever (no offboard-loss timeout on the fork);
- drops frames carrying its own ``sys_id`` and counts bad CRCs, like the transport.
"""

from __future__ import annotations

import collections
import math
import socket

import numpy as np

from .. import frames
from ..interfaces import FlightMode
from ..thrust_map import ThrustMap, default_thrust_map
from ..transports import px4_fork as pf
from ..transports import sil_protocol as sp
from ..transports.px4_modes import CMD_COMPONENT_ARM_DISARM, CMD_DO_SET_MODE
from ..transports.udp import drain_datagrams

_MODES = {pf.MAIN_MODE_MOTORCTL: FlightMode.OFFBOARD, pf.MAIN_MODE_POSCTL: FlightMode.POSITION,
          pf.MAIN_MODE_MANUAL: FlightMode.MANUAL}


class FakePx4Fork:
    """``poll`` / ``publish`` as the other fakes; UDP from ``bind`` to the runtime at ``peer``."""

    FC_MESSAGES = (sp.OdometryMsg, sp.StatusMsg, sp.BatteryMsg)

    def __init__(self, nr: int, peer: tuple[str, int], *, bind: tuple[str, int] = ("127.0.0.1", 0),
                 thrust_map: ThrustMap | None = None, sys_id: int = 1, topic_ids: str | None = None,
                 motor_index: tuple[int, ...] | None = None, voltage_v: float = 22.2):
        self.nr, self.peer, self.sys_id = int(nr), peer, sys_id
        self.thrust_map = thrust_map if thrust_map is not None else default_thrust_map()
        self.ids = pf.load_topic_ids(topic_ids)
        self._names = {v: k for k, v in self.ids.items()}
        self.slots = list(range(self.nr)) if motor_index is None else list(motor_index)
        self.voltage_v = float(voltage_v)
        self.counts: collections.Counter[str] = collections.Counter()
        self._parser = pf.FrameParser(sys_id)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(bind)
        self._sock.setblocking(False)
        self._seq = 0
        self._t_battery = -math.inf
        self._mode = FlightMode.POSITION

    @property
    def port(self) -> int:
        return self._sock.getsockname()[1]

    def poll(self, t: float) -> list[sp.Message]:
        out: list[sp.Message] = []
        for data, _ in drain_datagrams(self._sock):
            for topic_id, _sys, _seq, payload in self._parser.feed(data):
                name = self._names.get(topic_id)
                try:
                    m = pf.ucdr_decode(name, payload) if name else None
                except ValueError:
                    m = None
                if m is None:
                    self.counts[f"in:undecodable:{topic_id}"] += 1
                    continue
                self.counts[f"in:{name}"] += 1
                out.extend(self._handle(name, m))
        return out

    def _handle(self, name: str, m: dict) -> list[sp.Message]:
        if name == "actuator_direct_control":
            c = np.array([m["output"][i] for i in self.slots], float)
            u = np.clip((np.where(np.isfinite(c), c, -1.0) + 1.0) / 2.0, 0.0, 1.0)
            thrust = np.asarray(self.thrust_map.thrust(self.voltage_v, u), float)
            return [sp.RotorThrustsMsg(t_sample=m["timestamp"] * 1e-6, thrust_n=thrust)]
        if name == "vehicle_command":
            if m["command"] == CMD_COMPONENT_ARM_DISARM:
                return [sp.ArmMsg(m["param1"] > 0.5)]
            if m["command"] == CMD_DO_SET_MODE and round(m["param1"]) == 1:
                mode = _MODES.get(int(round(m["param2"])))
                if mode is FlightMode.OFFBOARD:
                    return [sp.ProofOfLifeMsg(), sp.ModeMsg(mode)]  # MOTORCTL asks for no offboard stream
                if mode is not None:
                    return [sp.ModeMsg(mode)]
            self.counts["command:unsupported"] += 1
        return []

    def publish(self, msg: sp.Message, t: float) -> bool:
        if not isinstance(msg, self.FC_MESSAGES):
            return False
        stamp = int(t * 1e6)
        if isinstance(msg, sp.OdometryMsg):
            sample = int(round(msg.t_sample * 1e6))
            q = frames.attitude_to_ned_frd(msg.quaternion_xyzw)
            p = frames.position_to_ned(msg.position_m)
            v = frames.quat_wxyz_to_rot(q) @ frames.body_vector_to_frd(msg.velocity_mps)
            w = frames.body_vector_to_frd(msg.angular_velocity_radps)
            self._send("vehicle_attitude", {"timestamp": stamp, "timestamp_sample": sample, "q": list(q)})
            self._send("vehicle_angular_velocity", {"timestamp": stamp, "timestamp_sample": sample, "xyz": list(w)})
            self._send("vehicle_local_position", {
                "timestamp": stamp, "timestamp_sample": sample, "xy_valid": True, "z_valid": True,
                "v_xy_valid": True, "v_z_valid": True, "x": p[0], "y": p[1], "z": p[2], "vx": v[0], "vy": v[1],
                "vz": v[2], "heading": math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))})
        elif isinstance(msg, sp.StatusMsg):
            self._mode = msg.mode
            self._send("vehicle_control_mode", {
                "timestamp": stamp, "flag_armed": msg.armed,
                "flag_control_manual_enabled": msg.mode is not FlightMode.OFFBOARD,
                "flag_control_position_enabled": msg.mode is FlightMode.POSITION,
                "flag_control_altitude_enabled": msg.mode is FlightMode.POSITION,
                "flag_control_velocity_enabled": msg.mode is FlightMode.POSITION,
                "flag_control_attitude_enabled": msg.mode is not FlightMode.OFFBOARD,
                "flag_control_rates_enabled": msg.mode is not FlightMode.OFFBOARD,
                "flag_control_motors_enabled": msg.mode is FlightMode.OFFBOARD})
        else:
            self.voltage_v = float(msg.voltage_v)
            if t - self._t_battery >= 1.0:
                self._t_battery = t
                self._send("battery_status", {
                    "timestamp": stamp, "connected": True, "voltage_v": msg.voltage_v,
                    "voltage_filtered_v": msg.voltage_v,
                    "current_a": msg.current_a if math.isfinite(msg.current_a) else -1.0,
                    "remaining": msg.remaining if math.isfinite(msg.remaining) else -1.0, "cell_count": 6})
        return True

    def _send(self, name: str, values: dict) -> None:
        data = pf.encode_frame(self.ids[name], self.sys_id, self._seq, pf.ucdr_encode(name, values))
        self._seq = (self._seq + 1) & 0xFF
        try:
            self._sock.sendto(data, self.peer)
            self.counts[f"out:{name}"] += 1
        except OSError:
            self.counts["out:dropped"] += 1

    def stats(self) -> dict:
        return dict(self.counts) | {f"frame:{k}": v for k, v in self._parser.counts.items()}

    def close(self) -> None:
        self._sock.close()
