"""PX4 over MAVLink 2 (``pymavlink``'s common dialect): the runtime's flight-controller transport.

What it speaks (runtime_interfaces.md §1.3):

=============================  =====  ===========================================================
HEARTBEAT (0)                  in     armed (``base_mode & SAFETY_ARMED``) and PX4's custom main
                                      mode (``custom_mode >> 16 & 0xff``) -> FlightStatus
                               out    1 Hz, as an onboard computer (MAV_TYPE_ONBOARD_CONTROLLER)
ODOMETRY (331)                 in     LOCAL_NED pose, BODY_FRD (or LOCAL_NED) velocity, FRD rates
                                      -> Odometry (our world/FLU, :mod:`..frames`)
BATTERY_STATUS (147),          in     cell voltages [mV] summed, current [cA], remaining [%]
SYS_STATUS (1)                        -> Battery (SYS_STATUS only until a BATTERY_STATUS arrives)
COMMAND_LONG (76) /            out/   arm (400), DO_SET_MODE (176, param1 = 1 custom, param2 =
COMMAND_ACK (77)               in     PX4 main mode), SET_MESSAGE_INTERVAL (511),
                                      REQUEST_MESSAGE (512); resent every ``command_retry_s``
                                      until acknowledged, at most ``command_attempts`` times
AUTOPILOT_VERSION (148)        in     the firmware version: the per-motor path needs PX4 <= 1.13
SET_ACTUATOR_CONTROL_TARGET    out    per-motor commands: thrust [N] + voltage -> the thrust
(139)                                 map's u in [0, 1] -> ``2u - 1`` in actuator group
                                      ``actuator_group`` (PX4 <= 1.13 with a pass-through mixer
                                      on that group, or a custom build); also PX4's offboard
                                      proof of life
=============================  =====  ===========================================================

**Per-motor commands over MAVLink end with PX4 1.13**: 1.14 removed SET_ACTUATOR_CONTROL_TARGET
(PX4 PR #20837). :meth:`Px4MavlinkFlightController.connect` reads AUTOPILOT_VERSION and raises
:class:`UnsupportedAutopilot` for a PX4 that cannot take them (fly upstream >= 1.15 through
``px4_dds``), unless ``Px4MavlinkOptions.allow_any_firmware`` (a custom build).

The link is UDP: the transport binds ``bind`` (PX4's onboard link sends to 14540 by default)
and answers whoever sent the first HEARTBEAT of ``autopilot_system`` (or ``autopilot_address``).
One receive thread decodes into :class:`~..interfaces.Latest` slots and runs the command
retries; sends never block (a datagram the kernel refuses is counted).

Not validated without hardware: PX4's pass-through mixer on a real 1.12/1.13 build, its
offboard behaviour with actuator targets, timesync.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import select
import threading
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from .. import frames
from ..clock import Clock
from ..interfaces import Battery, FlightMode, FlightStatus, Odometry
from ..thrust_map import ThrustMap
from .px4_link import Px4UdpLink
from .px4_modes import CMD_COMPONENT_ARM_DISARM, CMD_DO_SET_MODE, MAIN_MODE_FLIGHT_MODE, requested_main_mode
from .udp import drain_datagrams

#: the last PX4 release with SET_ACTUATOR_CONTROL_TARGET (1.14 removed it, PR #20837)
LAST_ACTUATOR_TARGET_RELEASE = (1, 13)
CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
CMD_REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE  # 512
ACK_RESULTS = {mavlink.MAV_RESULT_ACCEPTED: "accepted", mavlink.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily_rejected",
               mavlink.MAV_RESULT_DENIED: "denied", mavlink.MAV_RESULT_UNSUPPORTED: "unsupported",
               mavlink.MAV_RESULT_FAILED: "failed", mavlink.MAV_RESULT_IN_PROGRESS: "in_progress"}
UINT16_MAX = 0xFFFF


class UnsupportedAutopilot(RuntimeError):
    """The connected autopilot cannot take per-motor commands over MAVLink."""


@dataclasses.dataclass(frozen=True)
class Px4MavlinkOptions:
    """Settings of the MAVLink link.

    Attributes:
      bind: local UDP address (PX4's onboard MAVLink instance sends to port 14540).
      autopilot_address: where PX4 listens, or None: learnt from its first HEARTBEAT.
      autopilot_system, autopilot_component: PX4's ids (1, 1).
      system_id, component_id: ours (the vehicle's system, MAV_COMP_ID_ONBOARD_COMPUTER).
      actuator_group: SET_ACTUATOR_CONTROL_TARGET's ``group_mlx`` (the pass-through mixer's).
      motor_index: actuator slot (0..7) of each of our rotors; None: rotor i in slot i.
      odometry_rate_hz, battery_rate_hz: asked for with SET_MESSAGE_INTERVAL on connect
        (PX4's onboard default is 30 Hz ODOMETRY).
      command_retry_s, command_attempts: COMMAND_LONG resent this often, this many times in all.
      allow_any_firmware: skip the firmware check (a custom build that kept the message).
      world: our z-up world frame.
      accept_non_finite: pass NaN odometry to the slot instead of refusing it.
    """

    bind: tuple[str, int] = ("0.0.0.0", 14540)
    autopilot_address: tuple[str, int] | None = None
    autopilot_system: int = 1
    autopilot_component: int = 1
    system_id: int = 1
    component_id: int = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
    actuator_group: int = 0
    motor_index: tuple[int, ...] | None = None
    odometry_rate_hz: float = 250.0
    battery_rate_hz: float = 2.0
    command_retry_s: float = 0.25
    command_attempts: int = 4
    allow_any_firmware: bool = False
    world: frames.WorldFrame = frames.WorldFrame.ENU
    accept_non_finite: bool = False


@dataclasses.dataclass(frozen=True)
class AutopilotInfo:
    """What :meth:`Px4MavlinkFlightController.connect` found."""

    address: tuple[str, int]
    autopilot: int  # MAV_AUTOPILOT (12: PX4)
    vehicle_type: int  # MAV_TYPE (13: hexarotor)
    version: tuple[int, int, int] | None  # flight_sw_version major, minor, patch; None: not reported

    @property
    def version_text(self) -> str:
        return "unknown" if self.version is None else ".".join(map(str, self.version))


def decode_version(flight_sw_version: int) -> tuple[int, int, int]:
    """PX4's ``flight_sw_version``: major, minor, patch in the three high bytes."""
    v = int(flight_sw_version)
    return (v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF


def encode_version(major: int, minor: int, patch: int, release_type: int = 255) -> int:
    return (major << 24) | (minor << 16) | (patch << 8) | release_type


def takes_actuator_targets(info: AutopilotInfo) -> str | None:
    """None if per-motor SET_ACTUATOR_CONTROL_TARGET can work; else why not (a sentence)."""
    if info.autopilot != mavlink.MAV_AUTOPILOT_PX4:
        return f"autopilot type {info.autopilot} is not PX4 (MAV_AUTOPILOT_PX4 = 12)"
    if info.version is None:
        return "the autopilot did not report its version (AUTOPILOT_VERSION)"
    if info.version[:2] > LAST_ACTUATOR_TARGET_RELEASE:
        return (f"PX4 {info.version_text} has no SET_ACTUATOR_CONTROL_TARGET (removed in 1.14, PX4 PR #20837): "
                "fly PX4 >= 1.15 over uXRCE-DDS (--px4 dds), or allow a custom build explicitly")
    return None


# --- conversions (pure) -----------------------------------------------------------------------


def status_from_heartbeat(m, t_received: float) -> FlightStatus:
    armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    custom = bool(m.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    main_mode = (m.custom_mode >> 16) & 0xFF if custom else -1
    return FlightStatus(armed=armed, mode=MAIN_MODE_FLIGHT_MODE.get(main_mode, FlightMode.OTHER),
                        t_received=t_received)


def odometry_from_mavlink(m, t_received: float, world: frames.WorldFrame = frames.WorldFrame.ENU) -> Odometry:
    """Our Odometry of an ODOMETRY message (LOCAL_NED pose; BODY_FRD or LOCAL_NED velocity);
    ValueError for other frames."""
    if m.frame_id != mavlink.MAV_FRAME_LOCAL_NED:
        raise ValueError(f"frame_id {m.frame_id} (only MAV_FRAME_LOCAL_NED = 1 is understood)")
    q_wxyz = np.asarray(m.q, float)
    v = np.array([m.vx, m.vy, m.vz], float)
    if m.child_frame_id == mavlink.MAV_FRAME_BODY_FRD:
        v_body = frames.body_vector_from_frd(v)
    elif m.child_frame_id == mavlink.MAV_FRAME_LOCAL_NED:
        v_body = frames.body_velocity_from_ned(v, q_wxyz)
    else:
        raise ValueError(f"child_frame_id {m.child_frame_id} (only BODY_FRD = 12 and LOCAL_NED = 1 are understood)")
    finite_q = np.all(np.isfinite(q_wxyz)) and np.linalg.norm(q_wxyz) > 0
    return Odometry(position_m=frames.position_from_ned([m.x, m.y, m.z], world),
                    quaternion_xyzw=frames.attitude_from_ned_frd(q_wxyz, world) if finite_q else np.full(4, np.nan),
                    velocity_mps=v_body,
                    angular_velocity_radps=frames.body_vector_from_frd([m.rollspeed, m.pitchspeed, m.yawspeed]),
                    t_sample=m.time_usec * 1e-6, t_received=t_received)


def battery_from_battery_status(m, t_received: float) -> Battery:
    cells = [v for v in m.voltages if v != UINT16_MAX] + [v for v in m.voltages_ext if v not in (0, UINT16_MAX)]
    voltage = sum(cells) * 1e-3 if cells else math.nan
    current = m.current_battery * 1e-2 if m.current_battery >= 0 else math.nan
    remaining = m.battery_remaining * 1e-2 if m.battery_remaining >= 0 else math.nan
    return Battery(voltage_v=voltage, current_a=current, remaining=remaining, t_received=t_received)


def battery_from_sys_status(m, t_received: float) -> Battery:
    voltage = m.voltage_battery * 1e-3 if m.voltage_battery not in (0, UINT16_MAX) else math.nan
    current = m.current_battery * 1e-2 if m.current_battery >= 0 else math.nan
    remaining = m.battery_remaining * 1e-2 if m.battery_remaining >= 0 else math.nan
    return Battery(voltage_v=voltage, current_a=current, remaining=remaining, t_received=t_received)


# --- the transport ----------------------------------------------------------------------------


@dataclasses.dataclass
class _Pending:
    command: int
    params: tuple[float, ...]
    attempts: int
    next_t: float


class Px4MavlinkFlightController(Px4UdpLink):
    """The :class:`~..interfaces.FlightController` of PX4 over MAVLink 2 (UDP).

    Args:
      thrust_map: thrust [N] + battery voltage -> normalised command.
      nr: rotor count (at most 8: one actuator group).
      options: :class:`Px4MavlinkOptions`.
      clock, input_lock, on_sample: as :class:`~.px4_dds.Px4DdsFlightController`
        (``on_sample(message_name, raw_bytes, t)``).

    Counters (:meth:`stats`, :class:`~.px4_link.Px4Link`), plus ``acks`` per command and
    result (``<command>:no_ack`` when the attempts ran out).
    """

    SLOTS = 8  # one actuator group

    def __init__(self, thrust_map: ThrustMap, nr: int, options: Px4MavlinkOptions | None = None, *,
                 clock: Clock | None = None, input_lock: threading.Lock | None = None,
                 on_sample: Callable[[str, bytes, float], None] | None = None):
        self.options = o = options if options is not None else Px4MavlinkOptions()
        super().__init__(thrust_map, nr, o.motor_index, o.bind, clock=clock, input_lock=input_lock,
                         on_sample=on_sample)
        self.info: AutopilotInfo | None = None
        self._acks: collections.Counter[str] = collections.Counter()
        self._pending: dict[int, _Pending] = {}  # guarded by _lock, as the encoder's sequence
        self._battery_status_seen = False
        self._version: tuple[int, int, int] | None = None
        self._heartbeat: tuple[tuple[str, int], int, int] | None = None
        self._last_actuator_t = -math.inf
        self._peer = o.autopilot_address
        self._mav = mavlink.MAVLink(None, srcSystem=o.system_id, srcComponent=o.component_id)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._thread = threading.Thread(target=self._receive_loop, name="px4-mavlink-receive", daemon=True)
        self._thread.start()

    # -- connecting ----------------------------------------------------------------------------

    def connect(self, timeout_s: float = 5.0) -> AutopilotInfo:
        """Wait for PX4's HEARTBEAT, read its version, ask for the telemetry rates; raises
        TimeoutError (no heartbeat) or :class:`UnsupportedAutopilot`."""
        deadline = self.clock.now() + timeout_s
        while self._heartbeat is None:
            if self.clock.now() > deadline:
                raise TimeoutError(f"no HEARTBEAT from system {self.options.autopilot_system} on UDP port "
                                   f"{self.port} within {timeout_s:g} s")
            self._closed.wait(0.01)
        self.command(CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
        while self._version is None and self.clock.now() < deadline:
            self._closed.wait(0.01)
        address, autopilot, vehicle_type = self._heartbeat
        self.info = AutopilotInfo(address, autopilot, vehicle_type, self._version)
        why_not = takes_actuator_targets(self.info)
        if why_not is not None and not self.options.allow_any_firmware:
            raise UnsupportedAutopilot(why_not)
        for msg_id, rate in ((mavlink.MAVLINK_MSG_ID_ODOMETRY, self.options.odometry_rate_hz),
                             (mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, self.options.battery_rate_hz)):
            self.command(CMD_SET_MESSAGE_INTERVAL, float(msg_id), 1e6 / rate)
        return self.info

    # -- inputs --------------------------------------------------------------------------------

    def _receive_loop(self) -> None:
        next_heartbeat = 0.0
        while not self._closed.is_set():
            try:
                readable, _, _ = select.select([self._sock], [], [], 0.02)
            except (OSError, ValueError):
                break
            if readable:
                for data, addr in drain_datagrams(self._sock):
                    self._handle(data, addr)
            now = self.clock.now()
            if now >= next_heartbeat and self._peer is not None:
                self._send(self._mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                      mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE))
                next_heartbeat = now + 1.0
            self._retry_commands(now)

    def _handle(self, data: bytes, addr) -> None:
        try:
            messages = self._parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a bad datagram is counted, never raised
            self._count(self._rejected, "undecodable")
            return
        for m in messages:
            name = m.get_type()
            if name == "BAD_DATA":
                self._count(self._rejected, "bad_data")
                continue
            if m.get_srcSystem() != self.options.autopilot_system or m.get_srcComponent() != \
                    self.options.autopilot_component:
                self._count(self._rejected, "other_system")
                continue
            if self._peer is None and name == "HEARTBEAT":
                self._peer = addr
            if self._peer is not None and addr != self._peer:
                self._count(self._rejected, "other_address")
                continue
            with self.input_lock:
                t = self.clock.now()
                try:
                    accepted = self._dispatch(name, m, addr, t)
                except Exception:  # noqa: BLE001 - the receive thread must outlive any message
                    self._count(self._rejected, f"{name}:decode")
                    continue
            if accepted and self.on_sample is not None:
                self._notify(name, bytes(m.get_msgbuf()), t)

    def _dispatch(self, name: str, m, addr, t: float) -> bool:
        if name == "HEARTBEAT":
            self._heartbeat = (addr, m.autopilot, m.type)
            self.status.put(status_from_heartbeat(m, t))
        elif name == "ODOMETRY":
            try:
                odom = odometry_from_mavlink(m, t, self.options.world)
            except ValueError:
                self._count(self._rejected, "ODOMETRY:frame")
                self.odometry.reject()
                return False
            if not odom.is_finite() and not self.options.accept_non_finite:
                self._count(self._rejected, "ODOMETRY:non_finite")
                self.odometry.reject()
                return False
            self.odometry.put(odom)
        elif name in ("BATTERY_STATUS", "SYS_STATUS"):
            if name == "SYS_STATUS" and self._battery_status_seen:
                return False
            self._battery_status_seen |= name == "BATTERY_STATUS"
            self._put_battery(battery_from_battery_status(m, t) if name == "BATTERY_STATUS"
                              else battery_from_sys_status(m, t))
        elif name == "COMMAND_ACK":
            result = ACK_RESULTS.get(m.result, str(m.result))
            self._count(self._acks, f"{m.command}:{result}")
            if m.result != mavlink.MAV_RESULT_IN_PROGRESS:
                with self._lock:
                    self._pending.pop(m.command, None)
        elif name == "AUTOPILOT_VERSION":
            self._version = decode_version(m.flight_sw_version)
        else:
            return False
        self._count(self._received, name)
        return True

    # -- outputs -------------------------------------------------------------------------------

    def _send(self, msg) -> bool:
        if self._peer is None:
            self._count(self._sent, "no_peer")
            return False
        with self._lock:
            data = msg.pack(self._mav)
            self._mav.seq = (self._mav.seq + 1) % 256
        try:
            self._sock.sendto(data, self._peer)
        except OSError:  # includes BlockingIOError: a full socket buffer drops the datagram
            self._count(self._sent, "dropped")
            return False
        self._count(self._sent, msg.get_type())
        return True

    def command(self, command: int, *params: float) -> None:
        """Send a COMMAND_LONG now and resend it until PX4 acknowledges it (a newer request of the
        same command replaces a pending one)."""
        p = tuple(float(v) for v in params) + (0.0,) * (7 - len(params))
        with self._lock:
            self._pending[command] = _Pending(command, p, 1, self.clock.now() + self.options.command_retry_s)
        self._send_command(command, p, 0)

    def _send_command(self, command: int, p: tuple[float, ...], confirmation: int) -> None:
        o = self.options
        self._send(self._mav.command_long_encode(o.autopilot_system, o.autopilot_component, command, confirmation,
                                                 *p))

    def _retry_commands(self, now: float) -> None:
        due = []
        with self._lock:
            for key, pending in list(self._pending.items()):
                if now < pending.next_t:
                    continue
                if pending.attempts >= self.options.command_attempts:
                    del self._pending[key]
                    self._acks[f"{key}:no_ack"] += 1
                    continue
                pending.attempts += 1
                pending.next_t = now + self.options.command_retry_s
                due.append((pending.command, pending.params, pending.attempts - 1))
        for command, p, confirmation in due:
            self._send_command(command, p, min(confirmation, 255))

    def pending_commands(self) -> list[int]:
        with self._lock:
            return sorted(self._pending)

    def _send_motors(self, u: np.ndarray, t: float) -> None:
        o = self.options
        self._send(self._mav.set_actuator_control_target_encode(
            int(t * 1e6), o.actuator_group, o.autopilot_system, o.autopilot_component,
            self.in_slots(2.0 * np.asarray(u, float) - 1.0, -1.0)))  # -1: the pass-through mixer's minimum
        self._last_actuator_t = self.clock.now()

    def send_proof_of_life(self) -> None:
        """PX4 over MAVLink counts setpoints as the offboard stream: while rotor commands flow
        they are the proof; otherwise (before offboard, idle) the least command is sent."""
        if self.clock.now() - self._last_actuator_t < 0.05:
            return
        self._send_motors(np.zeros(self.nr), self.clock.now())

    def arm(self, armed: bool) -> None:
        self.command(CMD_COMPONENT_ARM_DISARM, 1.0 if armed else 0.0)

    def request_mode(self, mode: FlightMode) -> None:
        self.command(CMD_DO_SET_MODE, float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                     float(requested_main_mode(mode)))

    # -- bookkeeping ---------------------------------------------------------------------------

    def stats(self) -> dict:
        out = super().stats()
        with self._lock:
            out["acks"] = dict(self._acks)
        out["autopilot"] = None if self.info is None else {"version": self.info.version_text,
                                                           "autopilot": self.info.autopilot,
                                                           "type": self.info.vehicle_type}
        return out
