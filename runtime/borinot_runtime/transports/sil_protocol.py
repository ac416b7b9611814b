"""The SIL vehicle's wire format: small binary UDP datagrams, one message per datagram.

Every datagram is ``header | payload | crc32``, little-endian, packed (no padding):

=========  ======  ==========  ===============================================================
field      bytes   struct      meaning
=========  ======  ==========  ===============================================================
magic      4       ``4s``      ``b"BSIL"``
version    1       ``B``       :data:`VERSION` (1)
type       1       ``B``       :class:`MsgType`
length     2       ``H``       payload length [bytes]; must equal the datagram's length - 24
seq        4       ``I``       sender's sequence number, one counter per message type, wraps
t_send     8       ``d``       sender's clock when sent [s] (CLOCK_MONOTONIC on one host)
payload    length              below
crc32      4       ``I``       ``zlib.crc32`` of header + payload
=========  ======  ==========  ===============================================================

Payloads (``d`` float64, vectors as consecutive float64; ``nr`` rotors, ``nj`` joints, each
at most :data:`MAX_COUNT`; counts travel in the payload so the size is checked against them):

==== =============== ========= ====================================================== =================
type name            direction payload (struct, in order)                             size [bytes]
==== =============== ========= ====================================================== =================
0x01 ODOMETRY        vehicle→  t_sample d; position 3d (world); quat xyzw 4d;          112
                                 v 3d (base frame); w 3d (base frame)
0x02 JOINT_STATE     vehicle→  nj H; flags H (bit 0 enabled); error i; t_sample d;      16 + 24 nj
                                 q nj d; dq nj d; tau nj d
0x03 STATUS          vehicle→  armed B (0/1); mode B (:data:`MODE_CODES`); flags H       4
                                 (bit 0 failsafe: the vehicle left OFFBOARD by itself)
0x04 BATTERY         vehicle→  voltage d [V]; current d [A]; remaining d (0..1, NaN)    24
0x10 ROTOR_THRUSTS   →vehicle  nr H; t_sample d; thrust nr d [N], platform rotor order  10 + 8 nr
0x11 JOINT_COMMAND   →vehicle  nj H; tau nj d; q_ref nj d; dq_ref nj d; kp nj d;        2 + 40 nj
                                 kd nj d
0x12 ARM             →vehicle  armed B (0/1)                                            1
0x13 MODE            →vehicle  mode B (:data:`MODE_CODES`)                              1
0x14 PROOF_OF_LIFE   →vehicle  (empty)                                                  0
0x15 JOINT_ENABLE    →vehicle  enabled B (0/1)                                          1
==== =============== ========= ====================================================== =================

:func:`decode` refuses anything malformed with a :class:`ProtocolError` whose ``reason`` is
one of :data:`REASONS` (receivers count rejections by reason): ``truncated`` (shorter than a
header + crc), ``magic``, ``version``, ``type`` (unknown), ``length`` (header length ≠
datagram), ``crc``, ``size`` (payload size wrong for its type and counts), ``count`` (a count
above :data:`MAX_COUNT` or not the receiver's expected ``nr`` / ``nj``), ``value`` (a flag
byte or mode code out of range). Non-finite floats decode faithfully: whether to accept
them is the receiver's choice (:mod:`.sil_udp` rejects them by default).

The PX4 and ODRI transports encode the same :mod:`borinot_runtime.interfaces` on their own
wires; only the SIL vehicle speaks this one.
"""

from __future__ import annotations

import dataclasses
import enum
import struct
import threading
import zlib

import numpy as np

from ..interfaces import FlightMode

MAGIC = b"BSIL"
VERSION = 1
MAX_COUNT = 32
HEADER = struct.Struct("<4sBBHId")
CRC = struct.Struct("<I")
OVERHEAD = HEADER.size + CRC.size  # 24
REASONS = ("truncated", "magic", "version", "type", "length", "crc", "size", "count", "value")
MODE_CODES = {FlightMode.MANUAL: 0, FlightMode.POSITION: 1, FlightMode.OFFBOARD: 2}
_MODES = {code: mode for mode, code in MODE_CODES.items()}


class MsgType(enum.IntEnum):
    ODOMETRY = 0x01
    JOINT_STATE = 0x02
    STATUS = 0x03
    BATTERY = 0x04
    ROTOR_THRUSTS = 0x10
    JOINT_COMMAND = 0x11
    ARM = 0x12
    MODE = 0x13
    PROOF_OF_LIFE = 0x14
    JOINT_ENABLE = 0x15


class ProtocolError(ValueError):
    """A datagram that is not a valid message; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str):
        assert reason in REASONS, reason
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


def _vec(a, n: int | None = None) -> np.ndarray:
    v = np.asarray(a, dtype=np.float64).reshape(-1)
    if n is not None and v.shape != (n,):
        raise ValueError(f"expected {n} values, got shape {np.shape(a)}")
    return v


# --- messages (wire payloads; the transport turns them into interfaces' types) -------------


@dataclasses.dataclass(frozen=True, eq=False)
class OdometryMsg:
    t_sample: float
    position_m: np.ndarray
    quaternion_xyzw: np.ndarray
    velocity_mps: np.ndarray
    angular_velocity_radps: np.ndarray

    def values(self) -> np.ndarray:
        return np.concatenate([self.position_m, self.quaternion_xyzw, self.velocity_mps, self.angular_velocity_radps])

    def is_finite(self) -> bool:
        return bool(np.isfinite(self.t_sample) and np.all(np.isfinite(self.values())))


@dataclasses.dataclass(frozen=True, eq=False)
class JointStateMsg:
    t_sample: float
    position_rad: np.ndarray
    velocity_radps: np.ndarray
    torque_nm: np.ndarray
    error: int = 0
    enabled: bool = False

    def is_finite(self) -> bool:
        return bool(np.isfinite(self.t_sample) and np.all(np.isfinite(
            np.concatenate([self.position_rad, self.velocity_radps, self.torque_nm]))))


@dataclasses.dataclass(frozen=True)
class StatusMsg:
    armed: bool
    mode: FlightMode
    failsafe: bool = False


@dataclasses.dataclass(frozen=True)
class BatteryMsg:
    voltage_v: float
    current_a: float
    remaining: float


@dataclasses.dataclass(frozen=True, eq=False)
class RotorThrustsMsg:
    t_sample: float
    thrust_n: np.ndarray

    def is_finite(self) -> bool:
        return bool(np.isfinite(self.t_sample) and np.all(np.isfinite(self.thrust_n)))


@dataclasses.dataclass(frozen=True, eq=False)
class JointCommandMsg:
    torque_nm: np.ndarray
    position_ref_rad: np.ndarray
    velocity_ref_radps: np.ndarray
    kp: np.ndarray
    kd: np.ndarray

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(np.concatenate(
            [self.torque_nm, self.position_ref_rad, self.velocity_ref_radps, self.kp, self.kd]))))


@dataclasses.dataclass(frozen=True)
class ArmMsg:
    armed: bool


@dataclasses.dataclass(frozen=True)
class ModeMsg:
    mode: FlightMode


@dataclasses.dataclass(frozen=True)
class ProofOfLifeMsg:
    pass


@dataclasses.dataclass(frozen=True)
class JointEnableMsg:
    enabled: bool


Message = (OdometryMsg | JointStateMsg | StatusMsg | BatteryMsg | RotorThrustsMsg | JointCommandMsg | ArmMsg
           | ModeMsg | ProofOfLifeMsg | JointEnableMsg)


@dataclasses.dataclass(frozen=True)
class Packet:
    """A decoded datagram: its header fields and its message."""

    type: MsgType
    seq: int
    t_send: float
    msg: Message


# --- payload codecs ----------------------------------------------------------------------

_ODOM = struct.Struct("<14d")
_JS_HEAD = struct.Struct("<HHid")
_STATUS = struct.Struct("<BBH")
_BATTERY = struct.Struct("<3d")
_RT_HEAD = struct.Struct("<Hd")
_COUNT = struct.Struct("<H")
_BYTE = struct.Struct("<B")


def _floats(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


def _payload(msg: Message) -> tuple[MsgType, bytes]:
    if isinstance(msg, OdometryMsg):
        v = np.concatenate([_vec(msg.position_m, 3), _vec(msg.quaternion_xyzw, 4), _vec(msg.velocity_mps, 3),
                            _vec(msg.angular_velocity_radps, 3)])
        return MsgType.ODOMETRY, _ODOM.pack(float(msg.t_sample), *v)
    if isinstance(msg, JointStateMsg):
        q = _vec(msg.position_rad)
        nj = q.size
        _check_count(nj)
        body = np.concatenate([q, _vec(msg.velocity_radps, nj), _vec(msg.torque_nm, nj)])
        return MsgType.JOINT_STATE, _JS_HEAD.pack(nj, int(bool(msg.enabled)), int(msg.error), float(msg.t_sample)) \
            + _floats(body)
    if isinstance(msg, StatusMsg):
        flags = int(bool(msg.failsafe))
        return MsgType.STATUS, _STATUS.pack(int(bool(msg.armed)), MODE_CODES[FlightMode(msg.mode)], flags)
    if isinstance(msg, BatteryMsg):
        return MsgType.BATTERY, _BATTERY.pack(float(msg.voltage_v), float(msg.current_a), float(msg.remaining))
    if isinstance(msg, RotorThrustsMsg):
        f = _vec(msg.thrust_n)
        _check_count(f.size)
        return MsgType.ROTOR_THRUSTS, _RT_HEAD.pack(f.size, float(msg.t_sample)) + _floats(f)
    if isinstance(msg, JointCommandMsg):
        tau = _vec(msg.torque_nm)
        nj = tau.size
        _check_count(nj)
        rest = (msg.position_ref_rad, msg.velocity_ref_radps, msg.kp, msg.kd)
        body = np.concatenate([tau] + [_vec(a, nj) for a in rest])
        return MsgType.JOINT_COMMAND, _COUNT.pack(nj) + _floats(body)
    if isinstance(msg, ArmMsg):
        return MsgType.ARM, _BYTE.pack(int(bool(msg.armed)))
    if isinstance(msg, ModeMsg):
        return MsgType.MODE, _BYTE.pack(MODE_CODES[FlightMode(msg.mode)])
    if isinstance(msg, ProofOfLifeMsg):
        return MsgType.PROOF_OF_LIFE, b""
    if isinstance(msg, JointEnableMsg):
        return MsgType.JOINT_ENABLE, _BYTE.pack(int(bool(msg.enabled)))
    raise TypeError(f"not a SIL message: {type(msg).__name__}")


def _check_count(n: int) -> None:
    if n > MAX_COUNT:
        raise ValueError(f"at most {MAX_COUNT} rotors / joints, got {n}")


def _count(payload: bytes, expected: int | None, what: str) -> int:
    if len(payload) < 2:
        raise ProtocolError("size", f"{what}: no count")
    (n,) = _COUNT.unpack_from(payload)
    if n > MAX_COUNT:
        raise ProtocolError("count", f"{what}: {n} > {MAX_COUNT}")
    if expected is not None and n != expected:
        raise ProtocolError("count", f"{what}: {n}, expected {expected}")
    return n


def _size(payload: bytes, size: int, what: str) -> None:
    if len(payload) != size:
        raise ProtocolError("size", f"{what}: payload of {len(payload)} bytes, expected {size}")


def _flag(b: int, what: str) -> bool:
    if b not in (0, 1):
        raise ProtocolError("value", f"{what}: flag byte {b}, expected 0 or 1")
    return bool(b)


def _mode(b: int) -> FlightMode:
    if b not in _MODES:
        raise ProtocolError("value", f"mode code {b}")
    return _MODES[b]


def _array(payload: bytes, offset: int, n: int) -> np.ndarray:
    return np.frombuffer(payload, dtype="<f8", count=n, offset=offset).astype(np.float64)


def _decode_payload(kind: MsgType, p: bytes, nr: int | None, nj: int | None) -> Message:
    if kind == MsgType.ODOMETRY:
        _size(p, _ODOM.size, "ODOMETRY")
        v = _array(p, 0, 14)
        return OdometryMsg(float(v[0]), v[1:4], v[4:8], v[8:11], v[11:14])
    if kind == MsgType.JOINT_STATE:
        n = _count(p, nj, "JOINT_STATE nj")
        _size(p, _JS_HEAD.size + 24 * n, "JOINT_STATE")
        _, flags, error, t = _JS_HEAD.unpack_from(p)
        v = _array(p, _JS_HEAD.size, 3 * n)
        return JointStateMsg(t, v[:n], v[n : 2 * n], v[2 * n :], error, bool(flags & 1))
    if kind == MsgType.STATUS:
        _size(p, _STATUS.size, "STATUS")
        armed, mode, flags = _STATUS.unpack(p)
        return StatusMsg(_flag(armed, "STATUS armed"), _mode(mode), bool(flags & 1))
    if kind == MsgType.BATTERY:
        _size(p, _BATTERY.size, "BATTERY")
        return BatteryMsg(*_BATTERY.unpack(p))
    if kind == MsgType.ROTOR_THRUSTS:
        n = _count(p, nr, "ROTOR_THRUSTS nr")
        _size(p, _RT_HEAD.size + 8 * n, "ROTOR_THRUSTS")
        return RotorThrustsMsg(_RT_HEAD.unpack_from(p)[1], _array(p, _RT_HEAD.size, n))
    if kind == MsgType.JOINT_COMMAND:
        n = _count(p, nj, "JOINT_COMMAND nj")
        _size(p, 2 + 40 * n, "JOINT_COMMAND")
        v = _array(p, 2, 5 * n)
        return JointCommandMsg(*(v[k * n : (k + 1) * n] for k in range(5)))
    if kind == MsgType.PROOF_OF_LIFE:
        _size(p, 0, "PROOF_OF_LIFE")
        return ProofOfLifeMsg()
    _size(p, 1, kind.name)
    if kind == MsgType.ARM:
        return ArmMsg(_flag(p[0], "ARM"))
    if kind == MsgType.MODE:
        return ModeMsg(_mode(p[0]))
    return JointEnableMsg(_flag(p[0], "JOINT_ENABLE"))


# --- datagrams ---------------------------------------------------------------------------


def encode(msg: Message, seq: int, t_send: float) -> bytes:
    """The datagram of ``msg`` (raises ValueError on wrong vector sizes or counts)."""
    kind, payload = _payload(msg)
    head = HEADER.pack(MAGIC, VERSION, int(kind), len(payload), int(seq) & 0xFFFFFFFF, float(t_send))
    return head + payload + CRC.pack(zlib.crc32(head + payload))


def decode(data: bytes, *, nr: int | None = None, nj: int | None = None) -> Packet:
    """Decode one datagram; ``nr`` / ``nj``, when given, are the only counts accepted.

    Raises:
      ProtocolError: the datagram is malformed (``reason`` says how).
    """
    data = bytes(data)
    if len(data) < OVERHEAD:
        raise ProtocolError("truncated", f"{len(data)} bytes < {OVERHEAD}")
    magic, version, kind, length, seq, t_send = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError("magic", repr(magic))
    if version != VERSION:
        raise ProtocolError("version", f"{version}, expected {VERSION}")
    if length != len(data) - OVERHEAD:
        raise ProtocolError("length", f"header says {length} payload bytes, datagram has {len(data) - OVERHEAD}")
    (crc,) = CRC.unpack_from(data, len(data) - CRC.size)
    if crc != zlib.crc32(data[: -CRC.size]):
        raise ProtocolError("crc", f"{crc:#010x}")
    try:
        mtype = MsgType(kind)
    except ValueError:
        raise ProtocolError("type", f"{kind:#04x}") from None
    msg = _decode_payload(mtype, data[HEADER.size : -CRC.size], nr, nj)
    return Packet(mtype, seq, t_send, msg)


class Encoder:
    """Encodes messages with one wrapping sequence counter per message type (thread-safe)."""

    def __init__(self) -> None:
        self._seq: dict[MsgType, int] = {}
        self._lock = threading.Lock()

    def encode(self, msg: Message, t_send: float) -> bytes:
        kind = _type_of(msg)
        with self._lock:
            seq = self._seq.get(kind, 0)
            self._seq[kind] = (seq + 1) & 0xFFFFFFFF
        return encode(msg, seq, t_send)


_TYPES = {OdometryMsg: MsgType.ODOMETRY, JointStateMsg: MsgType.JOINT_STATE, StatusMsg: MsgType.STATUS,
          BatteryMsg: MsgType.BATTERY, RotorThrustsMsg: MsgType.ROTOR_THRUSTS, JointCommandMsg: MsgType.JOINT_COMMAND,
          ArmMsg: MsgType.ARM, ModeMsg: MsgType.MODE, ProofOfLifeMsg: MsgType.PROOF_OF_LIFE,
          JointEnableMsg: MsgType.JOINT_ENABLE}


def _type_of(msg: Message) -> MsgType:
    try:
        return _TYPES[type(msg)]
    except KeyError:
        raise TypeError(f"not a SIL message: {type(msg).__name__}") from None


class SequenceTracker:
    """Per message type: accepts a packet whose ``seq`` moves forward, counts the gaps
    (``lost``), and refuses duplicates and late (reordered) packets (``stale``). A jump back
    by more than ``restart_window`` is taken as a restarted sender and accepted."""

    def __init__(self, restart_window: int = 64) -> None:
        self.restart_window = restart_window
        self._last: dict[MsgType, int] = {}
        self.lost = 0
        self.stale = 0
        self.restarts = 0

    def accept(self, kind: MsgType, seq: int) -> bool:
        last = self._last.get(kind)
        if last is not None:
            ahead = (seq - last) & 0xFFFFFFFF
            if ahead == 0 or (ahead > 0x7FFFFFFF and (last - seq) & 0xFFFFFFFF <= self.restart_window):
                self.stale += 1
                return False
            if ahead <= 0x7FFFFFFF:
                self.lost += ahead - 1
            else:
                self.restarts += 1
        self._last[kind] = seq
        return True
