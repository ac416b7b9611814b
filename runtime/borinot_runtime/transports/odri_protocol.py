"""The ODRI master board's Ethernet protocol (versions 3 and 4): frames, packets, fixed point.

The master board (an ESP32 driving up to six dual-motor µDrivers over SPI) talks to the PC in
raw Ethernet frames, no IP (runtime_interfaces.md §2.1-2.2; the SDK's ``defines.h``,
``protocol.h``, ``master_board_interface.cpp``)::

    frame   = dst MAC (6) | src MAC (6) | ethertype 0x88B5 | u16 LE payload length | payload,
              padded to 64 bytes
    init    = u16 protocol_version | u16 session_id                                       (4 B)
    ack     = v3: u16 session_id | u8 spi_connected                                       (3 B)
              v4: u16 protocol_version | u16 session_id | u8 spi_connected                (5 B)
    command = u16 session_id | 6 x driver command (28 B) | u16 command_index              (172 B)
    sensor  = u16 session_id | 6 x driver sensor (28 B) | imu (24 B) | v4: power board (8 B)
              | u16 sensor_index | u16 packet_loss | u16 last_cmd_index             (200 / 208 B)

All little-endian, packed. Values are **motor side** and fixed point:

==================  =====  ==========================  ======================================
field               Q      wire unit                   SI (what this module takes / returns)
==================  =====  ==========================  ======================================
position            Q24    turns (i32)                 rad = 2 pi turns
velocity            Q11    krpm (i16)                  rad/s = krpm 2 pi 1000 / 60
current, Iq ref     Q10    A (i16)                     A
kp                  Q11    A/turn                      A/rad (x 2 pi on the wire)
kd                  Q10    A/krpm                      A/(rad/s) (x 2 pi 1000/60 on the wire)
i_sat               Q3     A (8 bit)                   A (0: no saturation)
IMU acc, gyr        Q11    g, rad/s                    m/s^2 (x 9.80665), rad/s
IMU attitude        Q13    rad                         rad
==================  =====  ==========================  ======================================

Encoding follows the SDK of each version exactly (so a board cannot tell us from it; the interop
test compares bytes): floats are clamped and truncated toward zero as the C casts do; the gains
and i_sat are **unsigned** in v3 (0..65535, 0..255: kd up to 1.0 A/(rad/s)) and **signed** in v4
(+-32767, +-127: half the range). Encoders clamp, never wrap; :func:`gain_limits` gives the
largest encodable gains so callers can refuse or report a clamp.
"""

from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np

ETHERTYPE = 0x88B5
ETHERTYPE_WIRE = b"\x88\xb5"  # the SDK's little-endian 0xb588 field, as it appears on the wire
SDK_SRC_MAC = bytes.fromhex("a01d4812a0c5")  # the SDK's hard-coded source address
BROADCAST = b"\xff" * 6
MIN_FRAME = 64
N_DRIVERS = 6
VERSIONS = (3, 4)

Q_POS, Q_VEL, Q_IQ, Q_ISAT, Q_KP, Q_KD, Q_ADC = 24, 11, 10, 3, 11, 10, 16
Q_IMU_ACC, Q_IMU_GYR, Q_IMU_ATT = 11, 11, 13
G = 9.80665
TURN = 2.0 * math.pi
KRPM = 2.0 * math.pi * 1000.0 / 60.0  # rad/s per krpm

# mode word (command)
MODE_ES, MODE_EM1, MODE_EM2, MODE_EPRE, MODE_EI1OC, MODE_EI2OC = (1 << 15, 1 << 14, 1 << 13, 1 << 12, 1 << 11,
                                                                    1 << 10)
MODE_TIMEOUT = 0xFF
# status word (sensor)
STATUS_SE, STATUS_M1E, STATUS_M1R, STATUS_M2E, STATUS_M2R = 1 << 15, 1 << 14, 1 << 13, 1 << 12, 1 << 11
STATUS_IDX1D, STATUS_IDX2D, STATUS_IDX1T, STATUS_IDX2T = 1 << 10, 1 << 9, 1 << 8, 1 << 7
STATUS_ERROR = 0xF
ERRORS = {0: "none", 1: "encoder 1", 2: "SPI receive timeout", 3: "critical temperature", 4: "position conversion",
          5: "position rollover", 6: "encoder 2", 7: "other", 0xF: "SPI transaction failed"}

INIT = struct.Struct("<HH")
ACK = {3: struct.Struct("<HB"), 4: struct.Struct("<HHB")}
#: a driver command: mode, position refs, velocity refs, current refs, kp, kd, i_sat; the gains and
#: i_sat unsigned in v3 (the SDK's FLOAT_TO_uD*QN), signed in v4 (FLOAT_TO_D*QN); 28 bytes either way
DRIVER_COMMAND = {3: struct.Struct("<H2i2h2h2H2H2B"), 4: struct.Struct("<H2i2h2h2h2h2b")}
DRIVER_SENSOR = struct.Struct("<HH2i2h2h2H2H")
IMU = struct.Struct("<12h")
POWER_BOARD = struct.Struct("<Hhf")
SENSOR_TAIL = struct.Struct("<HHH")
COMMAND_SIZE = 2 + N_DRIVERS * DRIVER_COMMAND[3].size + 2
SENSOR_SIZE = {3: 2 + N_DRIVERS * DRIVER_SENSOR.size + IMU.size + SENSOR_TAIL.size,
               4: 2 + N_DRIVERS * DRIVER_SENSOR.size + IMU.size + POWER_BOARD.size + SENSOR_TAIL.size}
ACK_SIZE = {v: s.size for v, s in ACK.items()}
INIT_SIZE = INIT.size


class OdriProtocolError(ValueError):
    """A frame or payload that is not the protocol's (``reason``: a short tag for counters)."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def _check_version(version: int) -> int:
    if version not in VERSIONS:
        raise ValueError(f"ODRI protocol version {version}: one of {VERSIONS}")
    return version


# --- fixed point: as the SDK's FLOAT_TO_* / D*QN_TO_FLOAT macros ------------------------------


def _to_fixed(x: float, q: int, lo: float, hi: float) -> int:
    """``(int)min(max(x 2^q, lo), hi)``: clamp, then truncate toward zero (a C cast)."""
    v = float(x) * (1 << q)
    if not math.isfinite(v):
        v = 0.0 if math.isnan(v) else (hi if v > 0 else lo)
    return int(math.trunc(min(max(v, lo), hi)))


def _f32(x: float) -> float:
    """The SDK keeps every motor field in a C float."""
    return float(np.float32(x))


def gain_limits(version: int) -> dict[str, float]:
    """Largest encodable motor-side values of a version: kp [A/rad], kd [A/(rad/s)], i_sat [A]."""
    _check_version(version)
    top16, top8 = (65535.0, 255.0) if version == 3 else (32767.0, 127.0)
    return {"kp": top16 / (1 << Q_KP) / TURN, "kd": top16 / (1 << Q_KD) / KRPM, "i_sat": top8 / (1 << Q_ISAT)}


@dataclasses.dataclass(frozen=True)
class MotorCommand:
    """One motor's references, motor side, SI: position [rad], velocity [rad/s], current [A],
    kp [A/rad], kd [A/(rad/s)], i_sat [A] (0: none). The µDriver applies
    ``i = i_ref + kp (p_ref - p) + kd (v_ref - v)``, saturated at i_sat."""

    position_rad: float = 0.0
    velocity_radps: float = 0.0
    current_a: float = 0.0
    kp: float = 0.0
    kd: float = 0.0
    i_sat: float = 0.0


@dataclasses.dataclass(frozen=True)
class DriverCommand:
    """One dual-motor µDriver: enable bits, its SPI timeout [ms] (0: none), two motors."""

    enable: bool = False
    motor_enable: tuple[bool, bool] = (False, False)
    timeout_ms: int = 0
    rollover_error: bool = False
    index_compensation: tuple[bool, bool] = (False, False)
    motors: tuple[MotorCommand, MotorCommand] = (MotorCommand(), MotorCommand())

    @property
    def mode(self) -> int:
        m = (MODE_ES if self.enable else 0) | (MODE_EM1 if self.motor_enable[0] else 0)
        m |= (MODE_EM2 if self.motor_enable[1] else 0) | (MODE_EPRE if self.rollover_error else 0)
        m |= (MODE_EI1OC if self.index_compensation[0] else 0) | (MODE_EI2OC if self.index_compensation[1] else 0)
        return m | (int(self.timeout_ms) & MODE_TIMEOUT)


DISABLED = DriverCommand()


def encode_motor_fields(version: int, motors: tuple[MotorCommand, MotorCommand]) -> tuple[int, ...]:
    """The driver command's fixed-point fields after ``mode``, in struct order (the SDK's
    arithmetic: C floats, then doubles, clamped, truncated toward zero)."""
    lo16, hi16, lo8, hi8 = (0.0, 65535.0, 0.0, 255.0) if version == 3 else (-32767.0, 32767.0, -127.0, 127.0)
    pos = [_to_fixed(_f32(m.position_rad) / TURN, Q_POS, -2147483647.0, 2147483647.0) for m in motors]
    vel = [_to_fixed(_f32(m.velocity_radps) * 60.0 / (TURN * 1000.0), Q_VEL, -32767.0, 32767.0) for m in motors]
    cur = [_to_fixed(_f32(m.current_a), Q_IQ, -32767.0, 32767.0) for m in motors]
    kp = [_to_fixed(TURN * _f32(m.kp), Q_KP, lo16, hi16) for m in motors]
    kd = [_to_fixed(KRPM * _f32(m.kd), Q_KD, lo16, hi16) for m in motors]
    isat = [_to_fixed(_f32(m.i_sat), Q_ISAT, lo8, hi8) for m in motors]
    return (*pos, *vel, *cur, *kp, *kd, *isat)


def _pack_driver_command(version: int, d: DriverCommand) -> bytes:
    return DRIVER_COMMAND[version].pack(d.mode, *encode_motor_fields(version, d.motors))


_DISABLED_BYTES = {v: _pack_driver_command(v, DISABLED) for v in VERSIONS}


def encode_init(version: int, session_id: int) -> bytes:
    return INIT.pack(_check_version(version), session_id & 0xFFFF)


def encode_command(version: int, session_id: int, drivers: list[DriverCommand], command_index: int) -> bytes:
    """The 172-byte command payload (drivers beyond ``len(drivers)``: disabled)."""
    _check_version(version)
    if len(drivers) > N_DRIVERS:
        raise ValueError(f"{len(drivers)} drivers: the board has {N_DRIVERS}")
    body = b"".join(_DISABLED_BYTES[version] if d is DISABLED else _pack_driver_command(version, d)
                    for d in list(drivers) + [DISABLED] * (N_DRIVERS - len(drivers)))
    return struct.pack("<H", session_id & 0xFFFF) + body + struct.pack("<H", command_index & 0xFFFF)


# --- decoding -------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Ack:
    session_id: int
    spi_connected: int  # bit i: SPI bus i has a µDriver
    protocol_version: int | None  # v4 only


@dataclasses.dataclass(frozen=True)
class MotorSensor:
    position_rad: float
    velocity_radps: float
    current_a: float
    enabled: bool
    ready: bool
    index_detected: bool
    index_toggle: bool


@dataclasses.dataclass(frozen=True)
class DriverSensor:
    enabled: bool
    error: int
    timestamp: int
    motors: tuple[MotorSensor, MotorSensor]
    adc_v: tuple[float, float]

    @property
    def error_text(self) -> str:
        return ERRORS.get(self.error, f"code {self.error}")


@dataclasses.dataclass(frozen=True)
class Sensor:
    session_id: int
    drivers: tuple[DriverSensor, ...]
    imu_accelerometer: np.ndarray  # (3,) m/s^2
    imu_gyroscope: np.ndarray  # (3,) rad/s
    imu_attitude: np.ndarray  # (3,) rad (roll, pitch, yaw)
    imu_linear_acceleration: np.ndarray  # (3,) m/s^2
    bus_voltage_v: float | None  # v4 power board
    bus_current_a: float | None
    sensor_index: int
    packet_loss: int  # commands the board saw lost (cumulative, 16 bit)
    last_command_index: int


@dataclasses.dataclass(frozen=True)
class Command:
    """A decoded command payload (the fake board's side)."""

    session_id: int
    modes: tuple[int, ...]
    motors: tuple[MotorCommand, ...]  # 12 motors, SI, as the board's µDrivers would read them
    command_index: int

    def driver_enabled(self, i: int) -> bool:
        return bool(self.modes[i] & MODE_ES)

    def motor_enabled(self, i: int) -> bool:
        return bool(self.modes[i // 2] & (MODE_EM1 if i % 2 == 0 else MODE_EM2))

    def timeout_ms(self, i: int) -> int:
        return self.modes[i] & MODE_TIMEOUT


def decode_ack(version: int, payload: bytes) -> Ack:
    if len(payload) != ACK_SIZE[_check_version(version)]:
        raise OdriProtocolError("length", f"ack of {len(payload)} bytes, v{version} has {ACK_SIZE[version]}")
    if version == 3:
        session, spi = ACK[3].unpack(payload)
        return Ack(session, spi, None)
    proto, session, spi = ACK[4].unpack(payload)
    return Ack(session, spi, proto)


def _motor_sensor(status: int, pos: int, vel: int, cur: int, first: bool) -> MotorSensor:
    if vel in (1, -1):  # the SDK zeroes the µDriver's +-1 LSB idle velocity (master-board issue #92)
        vel = 0
    bits = (STATUS_M1E, STATUS_M1R, STATUS_IDX1D, STATUS_IDX1T) if first else (STATUS_M2E, STATUS_M2R, STATUS_IDX2D,
                                                                               STATUS_IDX2T)
    return MotorSensor(TURN * pos / (1 << Q_POS), KRPM * vel / (1 << Q_VEL), cur / (1 << Q_IQ),
                       *(bool(status & b) for b in bits))


def decode_sensor(version: int, payload: bytes) -> Sensor:
    if len(payload) != SENSOR_SIZE[_check_version(version)]:
        raise OdriProtocolError("length", f"sensor packet of {len(payload)} bytes, v{version} has "
                                          f"{SENSOR_SIZE[version]}")
    (session,) = struct.unpack_from("<H", payload, 0)
    drivers, off = [], 2
    for _ in range(N_DRIVERS):
        st, ts, p1, p2, v1, v2, c1, c2, _r1, _r2, a1, a2 = DRIVER_SENSOR.unpack_from(payload, off)
        off += DRIVER_SENSOR.size
        drivers.append(DriverSensor(bool(st & STATUS_SE), st & STATUS_ERROR, ts,
                                    (_motor_sensor(st, p1, v1, c1, True), _motor_sensor(st, p2, v2, c2, False)),
                                    (a1 / (1 << Q_ADC), a2 / (1 << Q_ADC))))
    imu = np.array(IMU.unpack_from(payload, off), float)
    off += IMU.size
    vbus = ibus = None
    if version == 4:
        raw_vbus, raw_vshunt, _energy = POWER_BOARD.unpack_from(payload, off)
        vbus, ibus = raw_vbus * 3.125e-3, raw_vshunt * 5e-6 / 4e-3
        off += POWER_BOARD.size
    index, loss, last_cmd = SENSOR_TAIL.unpack_from(payload, off)
    return Sensor(session, tuple(drivers), G * imu[0:3] / (1 << Q_IMU_ACC), imu[3:6] / (1 << Q_IMU_GYR),
                  imu[6:9] / (1 << Q_IMU_ATT), G * imu[9:12] / (1 << Q_IMU_ACC), vbus, ibus, index, loss, last_cmd)


def decode_init(payload: bytes) -> tuple[int, int]:
    """(protocol_version, session_id) of an init payload."""
    if len(payload) != INIT_SIZE:
        raise OdriProtocolError("length", f"init of {len(payload)} bytes")
    return INIT.unpack(payload)


def decode_command(version: int, payload: bytes) -> Command:
    """A command payload as the board reads it (gains unsigned in v3, signed in v4)."""
    if len(payload) != COMMAND_SIZE:
        raise OdriProtocolError("length", f"command of {len(payload)} bytes, not {COMMAND_SIZE}")
    _check_version(version)
    (session,) = struct.unpack_from("<H", payload, 0)
    modes, motors, off = [], [], 2
    for _ in range(N_DRIVERS):
        mode, p1, p2, v1, v2, c1, c2, kp1, kp2, kd1, kd2, s1, s2 = DRIVER_COMMAND[version].unpack_from(payload, off)
        off += DRIVER_COMMAND[version].size
        modes.append(mode)
        for p, v, c, kp, kd, s in ((p1, v1, c1, kp1, kd1, s1), (p2, v2, c2, kp2, kd2, s2)):
            motors.append(MotorCommand(TURN * p / (1 << Q_POS), KRPM * v / (1 << Q_VEL), c / (1 << Q_IQ),
                                       kp / (1 << Q_KP) / TURN, kd / (1 << Q_KD) / KRPM, s / (1 << Q_ISAT)))
    (index,) = struct.unpack_from("<H", payload, off)
    return Command(session, tuple(modes), tuple(motors), index)


# --- the board's packets (for the fake board) -----------------------------------------------


def encode_ack(version: int, session_id: int, spi_connected: int) -> bytes:
    if _check_version(version) == 3:
        return ACK[3].pack(session_id & 0xFFFF, spi_connected & 0xFF)
    return ACK[4].pack(4, session_id & 0xFFFF, spi_connected & 0xFF)


def encode_sensor(version: int, session_id: int, statuses: list[int], motors: list[tuple[float, float, float]],
                  sensor_index: int, packet_loss: int, last_command_index: int, *, imu: np.ndarray | None = None,
                  bus_voltage_v: float = 24.0, timestamps: list[int] | None = None) -> bytes:
    """A sensor payload: per driver a status word, per motor (position [rad], velocity [rad/s],
    current [A]) motor side; ``imu``: (12,) raw values (acc, gyr, attitude, linear acc) in SI."""
    _check_version(version)
    out = [struct.pack("<H", session_id & 0xFFFF)]
    for i in range(N_DRIVERS):
        a, b = motors[2 * i], motors[2 * i + 1]
        out.append(DRIVER_SENSOR.pack(
            statuses[i] & 0xFFFF, (timestamps[i] if timestamps else 0) & 0xFFFF,
            _to_fixed(a[0] / TURN, Q_POS, -2147483647.0, 2147483647.0),
            _to_fixed(b[0] / TURN, Q_POS, -2147483647.0, 2147483647.0),
            _to_fixed(a[1] / KRPM, Q_VEL, -32767.0, 32767.0), _to_fixed(b[1] / KRPM, Q_VEL, -32767.0, 32767.0),
            _to_fixed(a[2], Q_IQ, -32767.0, 32767.0), _to_fixed(b[2], Q_IQ, -32767.0, 32767.0), 0, 0, 0, 0))
    raw = np.zeros(12) if imu is None else np.asarray(imu, float)
    scale = np.r_[np.full(3, (1 << Q_IMU_ACC) / G), np.full(3, 1 << Q_IMU_GYR), np.full(3, 1 << Q_IMU_ATT),
                  np.full(3, (1 << Q_IMU_ACC) / G)]
    out.append(IMU.pack(*(_to_fixed(v * s, 0, -32767.0, 32767.0) for v, s in zip(raw, scale, strict=True))))
    if version == 4:
        out.append(POWER_BOARD.pack(int(bus_voltage_v / 3.125e-3) & 0xFFFF, 0, 0.0))
    out.append(SENSOR_TAIL.pack(sensor_index & 0xFFFF, packet_loss & 0xFFFF, last_command_index & 0xFFFF))
    return b"".join(out)


# --- Ethernet frames ------------------------------------------------------------------------


def frame(payload: bytes, src: bytes = SDK_SRC_MAC, dst: bytes = BROADCAST) -> bytes:
    """An Ethernet frame of the protocol, padded to 64 bytes."""
    f = dst + src + ETHERTYPE_WIRE + struct.pack("<H", len(payload)) + payload
    return f + b"\x00" * max(0, MIN_FRAME - len(f))


def unframe(data: bytes) -> bytes:
    """The payload of a protocol frame; OdriProtocolError for other traffic or a bad length."""
    if len(data) < 16:
        raise OdriProtocolError("truncated", f"{len(data)} bytes")
    if data[12:14] != ETHERTYPE_WIRE:
        raise OdriProtocolError("ethertype", data[12:14].hex())
    (n,) = struct.unpack_from("<H", data, 14)
    if 16 + n > len(data):
        raise OdriProtocolError("length", f"payload length {n} in a {len(data)}-byte frame")
    return data[16:16 + n]
