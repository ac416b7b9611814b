"""The ODRI master board over raw Ethernet (AF_PACKET): the runtime's joint driver, pure Python.

Replaces the C++ SDK (``master-board``, whose PyPI wheel pins ``numpy < 1.25`` and installs a
SIGINT handler that calls ``exit``) with :mod:`.odri_protocol` on a raw socket bound to the
board's interface (needs root or CAP_NET_RAW; the SDK's rule: a name starting with ``e`` is
Ethernet). The kernel filters on the protocol's ethertype, so other traffic never reaches the
decoder (the SDK dispatches on length alone).

**Joint <-> motor** (``odri_control_interface``'s joint modules; runtime_interfaces.md §2.5),
per joint with gear ratio N, torque constant Kt, polarity s = +-1 and offset q0 [rad]::

    q = s theta / N - q0        dq = s omega / N        tau = s i N Kt
    theta_ref = s (q_ref + q0) N    omega_ref = s dq_ref N    i_ref = s tau_ref / (N Kt)
    kp_motor = Kp / (N^2 Kt)        kd_motor = Kd / (N^2 Kt)        [A/rad, A/(rad/s)]

Gains beyond what the protocol version can encode (:func:`~.odri_protocol.gain_limits`) are
clamped and counted (``gain_clamped``), never wrapped.

**Safety.** Commands carry the µDriver's own SPI timeout (``driver_timeout_ms``, 5 ms as
odri_control_interface); the board itself zeroes every command 20 ms after the last one (the
joints go limp) and then needs a new Init; :meth:`OdriMasterBoard.disable` sends
system-enabled, motors-disabled commands. **Keep-alive**: from :meth:`~OdriMasterBoard.connect`
on, whenever nothing was sent for ``keepalive_s`` (10 ms, half the board's 20 ms; 15 ms left
only 5 ms for a stall of this process, and a CI run on the loaded 2-core VM once saw the board
time out in the silent phase), the
receive thread sends a command itself: the last one again while it is younger than ``hold_s``
(0.1 s: the board repeats the PC's last command every millisecond anyway; this bridges a
loop that sends joint commands less often, or a collection pause), a motors-disabled one after
that — so the board streams its sensors before the flight loop starts, and a loop that stopped
ends with limp joints on a link that still answers, not with a board waiting for an Init. If the board timed
out all the same (this process stalled longer than 20 ms: a garbage collection, a compile), the
receive thread notices from the board's ``last_cmd_index`` and starts a new session at once
(``reconnect``, counted as ``reinit``); commands sent meanwhile are dropped (``not_connected``).

A sensor packet whose joint is outside ``position_limits_rad`` or faster than
``max_velocity_radps``, or a driver error, or a board that no longer applies our commands
(its ``last_cmd_index`` lagging ours by more than ``LINK_LAG`` commands: it timed out and waits
for an Init), is reported in ``JointState.error`` (the supervisor damps the joints); codes:
:data:`ERROR_LIMIT`, :data:`ERROR_VELOCITY`, :data:`ERROR_LINK`, or 16 + the driver's.

Not validated without hardware: the board's firmware timing, real encoders and calibration
(index search, which this driver leaves to the offsets it is given).
"""

from __future__ import annotations

import collections
import dataclasses
import select
import socket
import threading
import time
from collections.abc import Callable

import numpy as np

from ..clock import Clock, MonotonicClock
from ..interfaces import JointCommand, JointState, Latest
from . import odri_protocol as op

ERROR_LIMIT = 1  # a joint outside its position limits
ERROR_VELOCITY = 2  # a joint faster than max_velocity_radps
ERROR_LINK = 3  # the board stopped applying our commands (its control timeout fired: it needs an Init)
ERROR_DRIVER = 16  # + the µDriver's error code (op.ERRORS)
LINK_LAG = 16  # commands behind before ERROR_LINK (40 ms at 400 Hz, twice the board's timeout)


class OdriError(RuntimeError):
    """The board did not answer, or answered with another protocol version."""


@dataclasses.dataclass(frozen=True)
class LimbConfig:
    """The limb's joints as motors of the board (Borinot's flying arm: odri_ros2's
    ``flying_arm_2.yaml``).

    Attributes:
      motor_numbers: board motor of each joint (driver = n // 2, its motor n % 2).
      motor_constant_nm_per_a, gear_ratio: Kt [N m/A] and N, per joint or one for all.
      reverse_polarities: s = -1 where True.
      position_offsets_rad: q0 per joint (the calibration's result).
      max_current_a: the µDriver's current saturation (i_sat) [A].
      position_limits_rad: (lower, upper) per joint; max_velocity_radps: per joint.
      driver_timeout_ms: the µDriver's SPI timeout in the mode word (0: none).
    """

    motor_numbers: tuple[int, ...] = (0, 1)
    motor_constant_nm_per_a: float = 0.025
    gear_ratio: float = 9.0
    reverse_polarities: tuple[bool, ...] = (True, True)
    position_offsets_rad: tuple[float, ...] = (0.452274, 0.327471)
    max_current_a: float = 4.0
    position_limits_rad: tuple[tuple[float, ...], tuple[float, ...]] = ((-2.0, -3.0), (1.5, 3.0))
    max_velocity_radps: float = 80.0
    driver_timeout_ms: int = 5

    def __post_init__(self):
        n = len(self.motor_numbers)
        if len(set(self.motor_numbers)) != n or not all(0 <= m < 2 * op.N_DRIVERS for m in self.motor_numbers):
            raise ValueError(f"motor_numbers {self.motor_numbers}: distinct board motors 0..11")
        for name in ("reverse_polarities", "position_offsets_rad"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name}: {n} values, one per joint")

    @property
    def nj(self) -> int:
        return len(self.motor_numbers)

    @property
    def sign(self) -> np.ndarray:
        return np.where(np.asarray(self.reverse_polarities), -1.0, 1.0)

    @property
    def torque_per_amp(self) -> float:
        return self.gear_ratio * self.motor_constant_nm_per_a  # N Kt [N m/A] at the joint

    def joint_state(self, theta, omega, current):
        """(q, dq, tau) of motor positions [rad], velocities [rad/s], currents [A] (each (nj,))."""
        s, n = self.sign, self.gear_ratio
        return (s * np.asarray(theta) / n - np.asarray(self.position_offsets_rad), s * np.asarray(omega) / n,
                s * np.asarray(current) * self.torque_per_amp)

    def motor_references(self, c: JointCommand):
        """(theta_ref, omega_ref, i_ref, kp, kd) motor side of a joint command (each (nj,))."""
        s, n, kt = self.sign, self.gear_ratio, self.motor_constant_nm_per_a
        return (s * (np.asarray(c.position_ref_rad) + np.asarray(self.position_offsets_rad)) * n,
                s * np.asarray(c.velocity_ref_radps) * n, s * np.asarray(c.torque_nm) / (n * kt),
                np.asarray(c.kp) / (n * n * kt), np.asarray(c.kd) / (n * n * kt))

    def motor_sensors(self, q, dq, tau):
        """The inverse of :meth:`joint_state` (the fake board's side): (theta, omega, current)."""
        s, n = self.sign, self.gear_ratio
        return (s * (np.asarray(q) + np.asarray(self.position_offsets_rad)) * n, s * np.asarray(dq) * n,
                s * np.asarray(tau) / self.torque_per_amp)

    def joint_command(self, theta_ref, omega_ref, i_ref, kp, kd) -> JointCommand:
        """The inverse of :meth:`motor_references` (the fake board's side)."""
        s, n, kt = self.sign, self.gear_ratio, self.motor_constant_nm_per_a
        return JointCommand(torque_nm=s * np.asarray(i_ref) * n * kt,
                            position_ref_rad=s * np.asarray(theta_ref) / n - np.asarray(self.position_offsets_rad),
                            velocity_ref_radps=s * np.asarray(omega_ref) / n,
                            kp=np.asarray(kp) * n * n * kt, kd=np.asarray(kd) * n * n * kt)


def open_raw_socket(iface: str) -> socket.socket:
    """An AF_PACKET socket on ``iface`` receiving only the protocol's ethertype (root or
    CAP_NET_RAW); PermissionError / OSError with the reason otherwise."""
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(op.ETHERTYPE))
    try:
        sock.bind((iface, op.ETHERTYPE))
        sock.setblocking(False)
    except OSError:
        sock.close()
        raise
    return sock


class OdriMasterBoard:
    """The :class:`~..interfaces.JointDriver` of an ODRI master board on ``iface``.

    Args:
      iface: the Ethernet interface wired to the board (e.g. Borinot's ``enxa0cec8792aa5``).
      version: protocol 3 (the PyPI SDK, most likely Borinot's fork) or 4 (master-board >= 1.0.6).
      limb: :class:`LimbConfig`.
      clock, input_lock, on_packet: as the other transports (``on_packet(payload, t)``).

    :meth:`connect` performs the Init/Ack handshake; then each :meth:`send` is one command
    packet. Counters (:meth:`stats`): ``sensors`` received, ``sensors_lost`` (sensor_index
    gaps), ``commands_lost`` (the board's count), ``rejected`` by reason, ``gain_clamped``.
    """

    def __init__(self, iface: str, version: int = 3, limb: LimbConfig | None = None, *, clock: Clock | None = None,
                 input_lock: threading.Lock | None = None, on_packet: Callable[[bytes, float], None] | None = None,
                 src_mac: bytes = op.SDK_SRC_MAC, keepalive_s: float | None = 0.010, hold_s: float = 0.1,
                 reconnect: bool = True):
        self.iface, self.version = iface, op._check_version(version)
        self.limb = limb if limb is not None else LimbConfig()
        self.nj = self.limb.nj
        self.clock = clock if clock is not None else MonotonicClock()
        self.input_lock = input_lock if input_lock is not None else threading.Lock()
        self.on_packet, self.src_mac = on_packet, src_mac
        self.state: Latest[JointState] = Latest()
        self.session_id: int | None = None
        self.ack: op.Ack | None = None
        self.last_sensor: op.Sensor | None = None
        self._enabled = False
        self._command_index = 0
        self.keepalive_s, self.hold_s, self.reconnect = keepalive_s, hold_s, reconnect
        self._last_command: JointCommand | None = None
        self._t_command = -1.0  # when the runtime last sent a command (monotonic)
        self._t_sent = -1.0
        self._counts: collections.Counter[str] = collections.Counter()
        self._lock = threading.Lock()
        self._last_sensor_index: int | None = None
        self._acked = threading.Event()
        self._init_frame: bytes | None = None  # while a handshake runs
        self._send_lock = threading.Lock()
        self._closed = threading.Event()
        self._sock = open_raw_socket(iface)
        self._drivers = sorted({m // 2 for m in self.limb.motor_numbers})
        self._n_drivers = max(self._drivers) + 1
        self._limit = op.gain_limits(self.version)
        self._thread = threading.Thread(target=self._receive_loop, name=f"odri-{iface}", daemon=True)
        self._thread.start()

    # -- link --------------------------------------------------------------------------------

    def _begin_init(self) -> None:
        """A new session: send Init now; the receive thread resends it every millisecond until
        the board's Ack (then sends a first, motors-disabled, command: the board streams its
        sensors from its first command on)."""
        session = (int(time.time() * 1000) & 0xFFFF) or 1  # 0 is reserved
        if session == self.session_id:
            session = (session % 0xFFFF) + 1  # a new session, even within the same millisecond
        self._acked.clear()
        self.last_sensor = None  # the old session's last_cmd_index says nothing about the new one
        self.session_id = session
        self._init_frame = op.frame(op.encode_init(self.version, session), self.src_mac)
        self._write(self._init_frame)

    def connect(self, timeout_s: float = 2.5) -> op.Ack:
        """The Init/Ack handshake (Init every millisecond, as the SDK); raises OdriError after
        ``timeout_s`` (the SDK's 2.5 s) or on a protocol version mismatch (v4 acks)."""
        self._begin_init()
        if not self._acked.wait(timeout_s):
            self._init_frame = None
            raise OdriError(f"no ack from the master board on {self.iface} within {timeout_s:g} s "
                            f"(protocol v{self.version}; is the board powered and the cable direct?)")
        ack = self.ack
        if ack.protocol_version is not None and ack.protocol_version != self.version:
            raise OdriError(f"the board speaks protocol v{ack.protocol_version}, this driver v{self.version}")
        missing = [d for d in self._drivers if not ack.spi_connected & (1 << d)]
        if missing:
            self._count("driver_not_connected", len(missing))
        return ack

    def _write(self, data: bytes) -> bool:
        try:
            self._sock.send(data)
            self._t_sent = time.monotonic()
            return True
        except OSError:
            self._count("send_errors")
            return False

    def _receive_loop(self) -> None:
        while not self._closed.is_set():
            initiating = self._init_frame is not None
            try:
                readable, _, _ = select.select([self._sock], [], [], 0.001 if initiating else
                                               0.005 if self.keepalive_s else 0.05)
            except (OSError, ValueError):
                break
            if initiating and not readable:
                self._write(self._init_frame)
            elif (self.keepalive_s and self._acked.is_set() and self._t_sent >= 0
                    and time.monotonic() - self._t_sent > self.keepalive_s):
                held = self._last_command if time.monotonic() - self._t_command <= self.hold_s else None
                if self._send_command(held):
                    self._count("keepalive" if held is not None or not self._enabled else "keepalive_limp")
            if not readable:
                continue
            while True:
                try:
                    data = self._sock.recv(2048)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    return
                self._handle(data)

    def _handle(self, data: bytes) -> None:
        try:
            payload = op.unframe(data)
        except op.OdriProtocolError as e:
            self._count(f"rejected:{e.reason}")
            return
        if data[6:12] == self.src_mac:
            return  # our own frame, seen on the interface (a bridge, or packet sockets in a test)
        n = len(payload)
        if n == op.ACK_SIZE[self.version] and not self._acked.is_set():
            ack = op.decode_ack(self.version, payload)
            if ack.session_id != self.session_id:
                self._count("rejected:session")
                return
            self.ack = ack
            self._init_frame = None
            self._acked.set()
            self._send_command(None)
        elif n == op.SENSOR_SIZE[self.version] and self._acked.is_set():
            with self.input_lock:
                t = self.clock.now()
                try:
                    sensor = op.decode_sensor(self.version, payload)
                except op.OdriProtocolError as e:
                    self._count(f"rejected:{e.reason}")
                    return
                if sensor.session_id != self.session_id:
                    self._count("rejected:session")
                    return
                self._sensor(sensor, t)
            if self.reconnect and self._init_frame is None and self.link_lost():
                self._count("reinit")  # the board timed out (a stall of this process): a new session
                self._begin_init()
            if self.on_packet is not None:
                try:
                    self.on_packet(payload, t)
                except Exception:  # noqa: BLE001
                    self._count("on_packet_error")
        elif n in (op.INIT_SIZE, op.COMMAND_SIZE):
            return  # another PC's init/command on the wire
        else:
            self._count("rejected:size")

    def _sensor(self, s: op.Sensor, t: float) -> None:
        with self._lock:
            if self._last_sensor_index is not None:
                self._counts["sensors_lost"] += (s.sensor_index - self._last_sensor_index - 1) & 0xFFFF
            self._last_sensor_index = s.sensor_index
            self._counts["sensors"] += 1
            self._counts["commands_lost"] = s.packet_loss
        motors = [s.drivers[m // 2].motors[m % 2] for m in self.limb.motor_numbers]
        q, dq, tau = self.limb.joint_state([m.position_rad for m in motors], [m.velocity_radps for m in motors],
                                           [m.current_a for m in motors])
        error = 0
        if (self._command_index - s.last_command_index) & 0xFFFF > LINK_LAG:
            error = ERROR_LINK
        for d in self._drivers:
            if s.drivers[d].error and not error:
                error = ERROR_DRIVER + s.drivers[d].error
                break
        lo, hi = (np.asarray(v, float) for v in self.limb.position_limits_rad)
        if not error and np.any((q < lo) | (q > hi)):
            error = ERROR_LIMIT
        if not error and np.any(np.abs(dq) > self.limb.max_velocity_radps):
            error = ERROR_VELOCITY
        self.last_sensor = s
        self.state.put(JointState(q, dq, tau, error, t_sample=t, t_received=t))

    # -- the JointDriver protocol ------------------------------------------------------------

    def latest(self) -> JointState | None:
        return self.state.get()

    def _packet(self, command: JointCommand | None) -> list[op.DriverCommand]:
        drivers = [op.DISABLED] * self._n_drivers
        motors = {d: [op.MotorCommand(), op.MotorCommand()] for d in range(self._n_drivers)}
        enabled_motors = {d: [False, False] for d in range(self._n_drivers)}
        if command is not None and self._enabled:
            theta, omega, i_ref, kp, kd = self.limb.motor_references(command)
            kp_c = np.clip(kp, 0.0, self._limit["kp"])
            kd_c = np.clip(kd, 0.0, self._limit["kd"])
            if np.any(kp_c != kp) or np.any(kd_c != kd):
                self._count("gain_clamped")
            i_sat = min(self.limb.max_current_a, self._limit["i_sat"])
            for j, m in enumerate(self.limb.motor_numbers):
                motors[m // 2][m % 2] = op.MotorCommand(theta[j], omega[j], i_ref[j], kp_c[j], kd_c[j], i_sat)
                enabled_motors[m // 2][m % 2] = True
        for d in range(self._n_drivers):
            if d in self._drivers:
                drivers[d] = op.DriverCommand(enable=True, motor_enable=tuple(enabled_motors[d]),
                                              timeout_ms=self.limb.driver_timeout_ms, motors=tuple(motors[d]))
        return drivers

    def _send_command(self, command: JointCommand | None) -> bool:
        """Encode and send one command packet; the loop's and the keep-alive's packets are numbered
        and sent in one order (the board counts gaps in ``command_index`` as lost commands)."""
        drivers = self._packet(command)
        with self._send_lock:
            self._command_index = (self._command_index + 1) & 0xFFFF
            frame = op.frame(op.encode_command(self.version, self.session_id or 0, drivers, self._command_index),
                             self.src_mac)
            return self._write(frame)

    def send(self, command: JointCommand) -> None:
        """One command packet: the joints' torques, PD targets and gains (enabled joints only)."""
        if self.session_id is None or not self._acked.is_set():
            self._count("not_connected")  # before connect(), or while a new session is set up
            return
        self._last_command, self._t_command = command, time.monotonic()
        if self._send_command(command):
            self._count("commands")

    def link_lost(self) -> bool:
        """The board stopped applying our commands (its control timeout fired; it needs an Init)."""
        s = self.last_sensor
        return s is not None and (self._command_index - s.last_command_index) & 0xFFFF > LINK_LAG

    def enable(self) -> None:
        """Enable the motors from the next command."""
        self._enabled = True

    def disable(self) -> None:
        """Motors disabled (zero current), the system left enabled: what the board itself does
        after its control timeout."""
        self._enabled = False
        if self._acked.is_set():
            self._send_command(None)

    def _count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self._counts[key] += n

    def stats(self) -> dict:
        with self._lock:
            return dict(self._counts)

    @property
    def thread_id(self) -> int | None:
        return self._thread.native_id

    def close(self) -> None:
        if self._closed.is_set():
            return
        try:
            self.disable()
        finally:
            self._closed.set()
            self._thread.join(timeout=2.0)
            self._sock.close()

    def __enter__(self) -> OdriMasterBoard:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
