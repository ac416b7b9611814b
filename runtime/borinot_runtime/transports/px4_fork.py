"""The Borinot PX4 fork's link (PX4 ≈ 1.12, microRTPS bridge over UDP): what the robot flies today.

The fork (hidro-iri/PX4-Autopilot ``motor_control``; runtime_interfaces.md §1.2) adds a flight
mode MOTORCTL (custom main mode **10**) in which ``actuator_direct_control.output[i]`` in
[-1, 1] goes straight to the PWM outputs, bypassing the mixer. Its microRTPS client speaks to
an agent on the NUC over UDP; this module *is* that agent, in Python:

- frames (``microRTPS_transport.cpp``): ``">>>" | topic_id | sys_id | seq | len_h | len_l |
  crc_h | crc_l | payload``, the CRC-16/ARC (poly 0x8005 reflected, init 0) of the payload;
  frames carrying our own ``sys_id`` are dropped (PX4 does the same);
- payloads: the uORB message serialised by Micro-CDR, fields in the order of the pinned
  ``.msg`` text (``px4_fork_msgs/``), each aligned to its size from the payload start,
  little-endian (:func:`ucdr_encode` / :func:`ucdr_decode`, driven by that text);
- topic ids: build-specific, read from ``px4_fork_msgs/topics.yaml`` (or your build's file).

=============================  =====  ==========================================================
vehicle_local_position         in     NED position and velocity -> Odometry (with the latest
vehicle_attitude                      attitude and body rates); the fork polls them every 2 ms
vehicle_angular_velocity
vehicle_control_mode           in     ``flag_armed``; ``flag_control_motors_enabled`` = MOTORCTL
                                      (reported as our OFFBOARD), position control = POSITION
battery_status                 in     volts, amperes
actuator_direct_control        out    ``2u - 1`` of the thrust map's u per rotor, -1 elsewhere;
                                      sent only while MOTORCTL is reported
vehicle_command                out    arm (400); DO_SET_MODE (176, 1, main mode): our OFFBOARD
                                      request = MOTORCTL (10), POSITION = POSCTL (3)
=============================  =====  ==========================================================

**No offboard-loss failsafe on the fork**: PX4 holds the last ``actuator_direct_control``
for ever. :meth:`Px4ForkFlightController.send_proof_of_life` is therefore a no-op, and the
supervisor's safe action requests POSITION itself (it always does); the RC pilot's mode switch
and kill switch stay the last line.

Ports: the agent's defaults, receive on 2020, send to the Pixhawk's 2019
(``micrortps_client start -t UDP -i <NUC>`` on the Pixhawk). Not emulated or not validated
without hardware: the agent's timesync (our stamps are our clock), the client's polling
rates, what reaches the PWM outputs.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import re
import select
import struct
import threading
from collections.abc import Callable
from functools import cache
from pathlib import Path

import numpy as np

from .. import frames
from ..clock import Clock
from ..interfaces import Battery, FlightMode, FlightStatus, Odometry
from ..thrust_map import ThrustMap
from .px4_link import Px4UdpLink
from .px4_modes import CMD_COMPONENT_ARM_DISARM, CMD_DO_SET_MODE
from .udp import drain_datagrams

MSG_DIR = Path(__file__).parent / "px4_fork_msgs"
MARKER = b">>>"
HEADER = struct.Struct(">3sBBBBBBB")  # marker, topic_id, sys_id, seq, len_h, len_l, crc_h, crc_l (bytes: no order)
MAIN_MODE_MOTORCTL = 10
MAIN_MODE_POSCTL = 3
MAIN_MODE_MANUAL = 1
N_OUTPUTS = 16
BUFFER_SIZE = 1024  # microRTPS_transport.h: a frame longer than this is dropped (a misread header)

# --- CRC-16/ARC, as microRTPS_transport.cpp's table (poly 0x8005 reflected, init 0) -----------


@cache
def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


def crc16(data: bytes) -> int:
    t, crc = _crc_table(), 0
    for b in data:
        crc = (crc >> 8) ^ t[(crc ^ b) & 0xFF]
    return crc


# --- Micro-CDR from the .msg text -------------------------------------------------------------

_TYPES = {"bool": "?", "int8": "b", "uint8": "B", "char": "B", "int16": "h", "uint16": "H", "int32": "i",
          "uint32": "I", "int64": "q", "uint64": "Q", "float32": "f", "float64": "d"}
_FIELD = re.compile(r"^([a-z0-9]+)(?:\[(\d+)\])?\s+([A-Za-z_][A-Za-z0-9_]*)$")


@dataclasses.dataclass(frozen=True)
class Field:
    name: str
    type: str  # .msg primitive
    length: int | None  # array length, None for a scalar

    @property
    def code(self) -> str:
        return _TYPES[self.type]

    @property
    def size(self) -> int:
        return struct.calcsize(self.code)


@cache
def message_fields(name: str) -> tuple[Field, ...]:
    """The fields of a pinned fork message, in declared order (constants dropped)."""
    out = []
    for raw in (MSG_DIR / f"{name}.msg").read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line or "=" in line:
            continue
        m = _FIELD.match(" ".join(line.split()))
        if m is None or m.group(1) not in _TYPES:
            raise ValueError(f"{name}.msg: cannot read {raw.strip()!r}")
        out.append(Field(m.group(3), m.group(1), int(m.group(2)) if m.group(2) else None))
    return tuple(out)


@cache
def _layout(name: str) -> tuple[tuple[Field, int], ...]:
    """(field, byte offset) with Micro-CDR's alignment (each primitive to its size, from the
    payload start; an array aligned once, its elements contiguous)."""
    offset, out = 0, []
    for f in message_fields(name):
        offset += (-offset) % f.size
        out.append((f, offset))
        offset += f.size * (f.length or 1)
    return tuple(out)


def payload_size(name: str) -> int:
    f, off = _layout(name)[-1]
    return off + f.size * (f.length or 1)


def ucdr_encode(name: str, values: dict) -> bytes:
    """A message's payload; fields not in ``values`` are zero (arrays: zeros)."""
    buf = bytearray(payload_size(name))
    for f, off in _layout(name):
        v = values.get(f.name, 0)
        if f.length is None:
            struct.pack_into("<" + f.code, buf, off, v)
        else:
            seq = list(v) if v != 0 else [0] * f.length
            if len(seq) != f.length:
                raise ValueError(f"{name}.{f.name}: {len(seq)} values for {f.length}")
            struct.pack_into(f"<{f.length}{f.code}", buf, off, *seq)
    return bytes(buf)


def ucdr_decode(name: str, payload: bytes) -> dict:
    if len(payload) < payload_size(name):
        raise ValueError(f"{name}: {len(payload)} bytes, needs {payload_size(name)}")
    out = {}
    for f, off in _layout(name):
        if f.length is None:
            (out[f.name],) = struct.unpack_from("<" + f.code, payload, off)
        else:
            out[f.name] = list(struct.unpack_from(f"<{f.length}{f.code}", payload, off))
    return out


# --- frames -----------------------------------------------------------------------------------


def encode_frame(topic_id: int, sys_id: int, seq: int, payload: bytes) -> bytes:
    n, crc = len(payload), crc16(payload)
    return HEADER.pack(MARKER, topic_id & 0xFF, sys_id & 0xFF, seq & 0xFF, n >> 8, n & 0xFF, crc >> 8, crc & 0xFF) \
        + payload


class FrameParser:
    """Frames out of a byte stream (UDP datagrams may carry several, or garbage): as the
    transport's ``read``: find ``>>>``, wait for the whole payload (at most ``BUFFER_SIZE``),
    check the CRC, drop our own ``sys_id``. Counts ``garbage`` bytes, ``crc`` failures,
    ``size`` (a header announcing more than the buffer) and ``own`` frames."""

    def __init__(self, own_sys_id: int):
        self.own = own_sys_id
        self.buffer = bytearray()
        self.counts: collections.Counter[str] = collections.Counter()

    def feed(self, data: bytes) -> list[tuple[int, int, int, bytes]]:
        """Complete frames as (topic_id, sys_id, seq, payload)."""
        self.buffer += data
        out = []
        while True:
            start = self.buffer.find(MARKER)
            if start < 0:
                keep = 2 if self.buffer.endswith(b">>") else 1 if self.buffer.endswith(b">") else 0
                self.counts["garbage"] += len(self.buffer) - keep
                del self.buffer[:len(self.buffer) - keep]
                return out
            if start:
                self.counts["garbage"] += start
                del self.buffer[:start]
            if len(self.buffer) < HEADER.size:
                return out
            _, topic, sys_id, seq, lh, ll, ch, cl = HEADER.unpack_from(self.buffer)
            n = (lh << 8) | ll
            if HEADER.size + n > BUFFER_SIZE:  # as the transport's -EMSGSIZE: resynchronise after the marker
                self.counts["size"] += 1
                del self.buffer[:1]
                continue
            if len(self.buffer) < HEADER.size + n:
                return out
            payload = bytes(self.buffer[HEADER.size:HEADER.size + n])
            if crc16(payload) != ((ch << 8) | cl):
                self.counts["crc"] += 1
                del self.buffer[:1]  # the length cannot be trusted: resynchronise after the marker
                continue
            del self.buffer[:HEADER.size + n]
            if sys_id == self.own:
                self.counts["own"] += 1
                continue
            out.append((topic, sys_id, seq, payload))


def load_topic_ids(path: str | Path | None = None) -> dict[str, int]:
    import yaml

    p = Path(path) if path is not None else MSG_DIR / "topics.yaml"
    data = yaml.safe_load(p.read_text())
    if not isinstance(data, dict) or data.get("format") != "borinot-px4-fork-topics/1" or not isinstance(
            data.get("topics"), dict):
        raise ValueError(f"{p}: expected 'format: borinot-px4-fork-topics/1' and a 'topics' map of name: id")
    ids = {str(k): int(v) for k, v in data["topics"].items()}
    if len(set(ids.values())) != len(ids) or not all(1 <= v <= 254 for v in ids.values()):
        raise ValueError(f"{p}: topic ids must be distinct, 1..254")
    return ids


# --- conversions ------------------------------------------------------------------------------


def mode_from_control_mode(m: dict) -> FlightMode:
    if m["flag_control_motors_enabled"]:
        return FlightMode.OFFBOARD  # MOTORCTL: our rotor commands reach the outputs
    if m["flag_control_position_enabled"]:
        return FlightMode.POSITION
    if m["flag_control_manual_enabled"] and not m["flag_control_altitude_enabled"]:
        return FlightMode.MANUAL
    return FlightMode.OTHER


def odometry_from_fork(lpos: dict, att: dict, rates: dict | None, t_received: float,
                       world: frames.WorldFrame = frames.WorldFrame.ENU) -> Odometry:
    q = np.asarray(att["q"], float)
    valid = lpos["xy_valid"] and lpos["z_valid"] and lpos["v_xy_valid"] and lpos["v_z_valid"]
    p = np.array([lpos["x"], lpos["y"], lpos["z"]], float)
    v = np.array([lpos["vx"], lpos["vy"], lpos["vz"]], float)
    if not valid:
        p = np.full(3, np.nan)
    w = np.asarray(rates["xyz"], float) if rates is not None else np.full(3, np.nan)
    return Odometry(position_m=frames.position_from_ned(p, world),
                    quaternion_xyzw=frames.attitude_from_ned_frd(q, world),
                    velocity_mps=frames.body_velocity_from_ned(v, q),
                    angular_velocity_radps=frames.body_vector_from_frd(w),
                    t_sample=lpos["timestamp_sample"] * 1e-6, t_received=t_received)


@dataclasses.dataclass(frozen=True)
class Px4ForkOptions:
    """Settings of the fork's link.

    Attributes:
      bind: our UDP address (the agent's receive port, 2020).
      pixhawk: where the client listens (the agent's send port); None: the host of the first
        valid frame, at ``pixhawk_port`` (the client sends from another, ephemeral port).
      pixhawk_port: the client's receive port (the agent's default send port, 2019).
      sys_id: our microRTPS system id (frames with it are dropped as echoes); the client's is
        1 by default, so anything else.
      topic_ids: a topics file of the build (None: ``px4_fork_msgs/topics.yaml``).
      motor_index: output slot of each rotor (None: rotor i -> output i).
      target_system, target_component, source_system, source_component: VehicleCommand ids.
      world, accept_non_finite: as the other PX4 links.
    """

    bind: tuple[str, int] = ("0.0.0.0", 2020)
    pixhawk: tuple[str, int] | None = None
    pixhawk_port: int = 2019
    sys_id: int = 2
    topic_ids: str | None = None
    motor_index: tuple[int, ...] | None = None
    target_system: int = 1
    target_component: int = 1
    source_system: int = 1
    source_component: int = 1
    world: frames.WorldFrame = frames.WorldFrame.ENU
    accept_non_finite: bool = False


class Px4ForkFlightController(Px4UdpLink):
    """The :class:`~..interfaces.FlightController` of the Borinot PX4 fork over microRTPS/UDP.

    Args and counters as :class:`~.px4_dds.Px4DdsFlightController` (``on_sample(topic, payload,
    t)``); :attr:`port` is the bound UDP port; :meth:`wait_for_px4` waits for the first
    ``vehicle_control_mode``.
    """

    SLOTS = N_OUTPUTS
    IN = ("vehicle_local_position", "vehicle_attitude", "vehicle_angular_velocity", "vehicle_control_mode",
          "battery_status")

    def __init__(self, thrust_map: ThrustMap, nr: int, options: Px4ForkOptions | None = None, *,
                 clock: Clock | None = None, input_lock: threading.Lock | None = None,
                 on_sample: Callable[[str, bytes, float], None] | None = None):
        self.options = o = options if options is not None else Px4ForkOptions()
        self.ids = load_topic_ids(o.topic_ids)  # checked before the socket opens
        missing = [t for t in self.IN + ("actuator_direct_control", "vehicle_command") if t not in self.ids]
        if missing:
            raise ValueError(f"the topics file has no id for {missing}")
        super().__init__(thrust_map, nr, o.motor_index, o.bind, clock=clock, input_lock=input_lock,
                         on_sample=on_sample)
        self._names = {v: k for k, v in self.ids.items()}
        self._latest: dict[str, dict] = {}
        self._seq = 0
        self._parser = FrameParser(o.sys_id)
        self._peer = o.pixhawk
        self._thread = threading.Thread(target=self._receive_loop, name="px4-fork-receive", daemon=True)
        self._thread.start()

    def set_pixhawk(self, address: tuple[str, int]) -> None:
        """Where to send (e.g. a fake client's port, known once it started)."""
        self._peer = address

    def wait_for_px4(self, timeout_s: float = 5.0) -> bool:
        deadline = self.clock.now() + timeout_s
        while self.status.get() is None:
            if self.clock.now() > deadline:
                return False
            self._closed.wait(0.01)
        return True

    # -- inputs ------------------------------------------------------------------------------

    def _receive_loop(self) -> None:
        while not self._closed.is_set():
            try:
                readable, _, _ = select.select([self._sock], [], [], 0.05)
            except (OSError, ValueError):
                break
            if not readable:
                continue
            for data, addr in drain_datagrams(self._sock):
                self._handle(data, addr)

    def _handle(self, data: bytes, addr) -> None:
        frames_ = self._parser.feed(data)
        for topic_id, _sys, _seq, payload in frames_:
            name = self._names.get(topic_id)
            if name not in self.IN:
                self._count(self._rejected, f"topic:{topic_id}")
                continue
            if self._peer is None:
                self._peer = (addr[0], self.options.pixhawk_port)
            with self.input_lock:
                t = self.clock.now()
                try:
                    accepted = self._dispatch(name, ucdr_decode(name, payload), t)
                except Exception:  # noqa: BLE001 - the receive thread must outlive any frame
                    self._count(self._rejected, f"{name}:decode")
                    continue
            if accepted and self.on_sample is not None:
                self._notify(name, payload, t)

    def _dispatch(self, name: str, m: dict, t: float) -> bool:
        self._latest[name] = m
        self._count(self._received, name)
        if name == "vehicle_local_position":
            att = self._latest.get("vehicle_attitude")
            if att is None:
                return True
            odom = odometry_from_fork(m, att, self._latest.get("vehicle_angular_velocity"), t, self.options.world)
            if not odom.is_finite() and not self.options.accept_non_finite:
                self._count(self._rejected, "odometry:non_finite")
                self.odometry.reject()
                return True
            self.odometry.put(odom)
        elif name == "vehicle_control_mode":
            self.status.put(FlightStatus(bool(m["flag_armed"]), mode_from_control_mode(m), t))
        elif name == "battery_status":
            self._put_battery(Battery(m["voltage_v"] if m["voltage_v"] > 0 else math.nan,
                                      m["current_a"] if m["current_a"] >= 0 else math.nan,
                                      m["remaining"] if m["remaining"] >= 0 else math.nan, t))
        return True

    # -- outputs -----------------------------------------------------------------------------

    def _send(self, name: str, values: dict) -> None:
        if self._peer is None:
            self._count(self._sent, "no_peer")
            return
        with self._lock:
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFF
        data = encode_frame(self.ids[name], self.options.sys_id, seq, ucdr_encode(name, values))
        try:
            self._sock.sendto(data, self._peer)
            self._count(self._sent, name)
        except OSError:
            self._count(self._sent, f"{name}:dropped")

    def _send_motors(self, u: np.ndarray, t: float) -> None:
        self._send("actuator_direct_control", {"timestamp": self._now_us(), "noutputs": N_OUTPUTS,
                                               "output": self.in_slots(self.thrust_map.fork_output(u), -1.0)})

    def send_proof_of_life(self) -> None:
        """Nothing: the fork has no offboard-loss timeout (the module docstring)."""

    def _command(self, command: int, *params: float) -> None:
        o = self.options
        p = list(params) + [0.0] * (7 - len(params))
        self._send("vehicle_command", {"timestamp": self._now_us(), "param1": p[0], "param2": p[1], "param3": p[2],
                                       "param4": p[3], "param5": p[4], "param6": p[5], "param7": p[6],
                                       "command": command, "target_system": o.target_system,
                                       "target_component": o.target_component, "source_system": o.source_system,
                                       "source_component": o.source_component, "confirmation": 0,
                                       "from_external": True})

    def arm(self, armed: bool) -> None:
        self._command(CMD_COMPONENT_ARM_DISARM, 1.0 if armed else 0.0)

    def request_mode(self, mode: FlightMode) -> None:
        main = {FlightMode.OFFBOARD: MAIN_MODE_MOTORCTL, FlightMode.POSITION: MAIN_MODE_POSCTL,
                FlightMode.MANUAL: MAIN_MODE_MANUAL}.get(mode)
        if main is None:
            raise ValueError(f"mode {mode!r} cannot be requested")
        self._command(CMD_DO_SET_MODE, 1.0, float(main))

    # -- bookkeeping -------------------------------------------------------------------------

    def stats(self) -> dict:
        out = super().stats()
        out["rejected"] |= {f"frame:{k}": v for k, v in self._parser.counts.items()}
        return out
