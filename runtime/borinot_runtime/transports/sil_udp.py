"""The runtime's side of the SIL vehicle link: UDP on 127.0.0.1, :mod:`.sil_protocol` framing.

One :class:`SilLink` owns one UDP socket and one receive thread; it exposes both vehicle
sides over that socket::

    link = SilLink(nr=6, nj=2, port=0)                  # binds 127.0.0.1:<ephemeral>
    vehicle = spawn_sim_vehicle("borinot", runtime_port=link.port)   # borinot_runtime.sim_vehicle
    link.set_vehicle_port(vehicle.vehicle_port)          # or let the link learn it
    fc, joints = link.flight_controller(), link.joint_driver()
    ...
    fc.close(); joints.close()                           # the link closes with its last side

The receive thread decodes each datagram into the :class:`~borinot_runtime.interfaces.Latest`
slot of its stream, stamped with the injected clock's ``now()``. What it refuses is counted
by reason in :meth:`SilLink.stats` (``rejected``): the protocol's :data:`.sil_protocol.REASONS`
plus ``stale`` (duplicate or reordered sequence number), ``peer`` (not from the vehicle's
address), ``direction`` (a command type sent to the runtime) and ``non_finite`` (a NaN/inf
odometry or joint state, also counted in that slot's ``rejected``). Sends never block: a send
the kernel cannot take at once is dropped and counted.
"""

from __future__ import annotations

import collections
import select
import socket
import threading
from collections.abc import Callable

import numpy as np

from ..clock import Clock, MonotonicClock
from ..interfaces import Battery, FlightMode, FlightStatus, JointCommand, JointState, Latest, Odometry
from . import sil_protocol as sp
from .udp import drain_datagrams

_TO_VEHICLE = {sp.MsgType.ROTOR_THRUSTS, sp.MsgType.JOINT_COMMAND, sp.MsgType.ARM, sp.MsgType.MODE,
               sp.MsgType.PROOF_OF_LIFE, sp.MsgType.JOINT_ENABLE}


class SilLink:
    """A UDP socket bound to ``host:port`` exchanging :mod:`.sil_protocol` datagrams with the
    SIL vehicle at ``host:vehicle_port``.

    Args:
      nr, nj: rotor and joint counts; messages with other counts are refused (``count``).
      port: local port (0: an ephemeral one, read back as :attr:`port`).
      vehicle_port: the vehicle's port; None: learnt from the first valid datagram (sends
        before that are dropped and counted as ``no_peer``).
      clock: stamps ``t_received`` and the header's ``t_send`` (default: MonotonicClock).
      accept_non_finite: put NaN/inf odometry and joint states in their slots instead of
        refusing them (the supervisor then sees them through ``is_finite()``).
      on_packet: called in the receive thread as ``on_packet(packet, datagram, t_received)``
        for every accepted datagram (logging); its exceptions are counted, not raised.
    """

    def __init__(self, nr: int, nj: int, *, port: int = 0, vehicle_port: int | None = None, host: str = "127.0.0.1",
                 clock: Clock | None = None, accept_non_finite: bool = False,
                 on_packet: Callable[[sp.Packet, bytes, float], None] | None = None):
        self.nr, self.nj, self.host = int(nr), int(nj), host
        self.clock = clock if clock is not None else MonotonicClock()
        self.accept_non_finite = accept_non_finite
        self.on_packet = on_packet
        #: held while a datagram is stamped, decoded and stored; a control loop holding it while it
        #: reads its inputs and stamps its tick sees exactly the datagrams received before the stamp
        self.input_lock = threading.Lock()
        self.odometry: Latest[Odometry] = Latest()
        self.status: Latest[FlightStatus] = Latest()
        self.battery: Latest[Battery] = Latest()
        self.joint_state: Latest[JointState] = Latest()
        self.joint_enabled_reported: bool | None = None
        self.failsafe_reported: bool | None = None
        self._rejected: collections.Counter[str] = collections.Counter()
        self._received: collections.Counter[str] = collections.Counter()
        self._sent: collections.Counter[str] = collections.Counter()
        self._lock = threading.Lock()
        self._sequence = sp.SequenceTracker()
        self._encoder = sp.Encoder()
        self._users: set[int] = set()
        self._closed = threading.Event()
        self._vehicle_port = vehicle_port
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.setblocking(False)
        self.port: int = self._sock.getsockname()[1]
        self._thread = threading.Thread(target=self._receive_loop, name=f"sil-link-{self.port}", daemon=True)
        self._thread.start()

    # --- configuration ---------------------------------------------------------------------

    @property
    def vehicle_port(self) -> int | None:
        return self._vehicle_port

    def set_vehicle_port(self, port: int) -> None:
        """Send to, and accept only from, ``host:port`` from now on."""
        self._vehicle_port = int(port)

    def flight_controller(self) -> SilFlightController:
        """The flight-controller side (a new handle; each handle's ``close`` releases it)."""
        return SilFlightController(self)

    def joint_driver(self) -> SilJointDriver:
        return SilJointDriver(self)

    # --- sending ---------------------------------------------------------------------------

    @property
    def thread_id(self) -> int | None:
        """The receive thread's native id (e.g. to pin it with ``os.sched_setaffinity``)."""
        return self._thread.native_id

    def send(self, msg: sp.Message) -> bool:
        """Encode and send ``msg`` without blocking; False if it was dropped (counted)."""
        data = self._encoder.encode(msg, self.clock.now())
        name = type(msg).__name__
        port = self._vehicle_port
        if port is None or self._closed.is_set():
            self._count(self._sent, "no_peer" if port is None else "closed")
            return False
        try:
            self._sock.sendto(data, (self.host, port))
        except BlockingIOError:
            self._count(self._sent, "dropped")
            return False
        except OSError:
            self._count(self._sent, "errors")
            return False
        self._count(self._sent, name)
        return True

    # --- receiving -------------------------------------------------------------------------

    def _count(self, counter: collections.Counter, key: str, n: int = 1) -> None:
        with self._lock:
            counter[key] += n

    def _receive_loop(self) -> None:
        while not self._closed.is_set():
            try:
                ready, _, _ = select.select([self._sock], [], [], 0.05)
            except (OSError, ValueError):
                return  # closed under us
            if not ready:
                continue
            for data, addr in drain_datagrams(self._sock):  # stops at an ICMP error (ECONNREFUSED) too
                self._handle(data, addr)

    def _handle(self, data: bytes, addr) -> None:
        with self.input_lock:  # stamped and stored atomically w.r.t. a control tick's read (replay exactness)
            self._handle_locked(data, addr)

    def _handle_locked(self, data: bytes, addr) -> None:
        t = self.clock.now()
        try:
            packet = sp.decode(data, nr=self.nr, nj=self.nj)
        except sp.ProtocolError as e:
            self._count(self._rejected, e.reason)
            return
        port = self._vehicle_port
        if addr[0] != self.host or (port is not None and addr[1] != port):
            self._count(self._rejected, "peer")
            return
        if packet.type in _TO_VEHICLE:
            self._count(self._rejected, "direction")
            return
        if not self._sequence.accept(packet.type, packet.seq):
            self._count(self._rejected, "stale")
            return
        if port is None:
            self._vehicle_port = addr[1]
        if self.on_packet is not None:
            try:
                self.on_packet(packet, data, t)
            except Exception:  # a logging hook must not kill the receive thread
                self._count(self._rejected, "callback_errors")
        self._dispatch(packet, t)

    def _dispatch(self, packet: sp.Packet, t: float) -> None:
        msg = packet.msg
        if isinstance(msg, sp.OdometryMsg):
            if not (self.accept_non_finite or msg.is_finite()):
                self.odometry.reject()
                self._count(self._rejected, "non_finite")
                return
            self.odometry.put(Odometry(msg.position_m, msg.quaternion_xyzw, msg.velocity_mps,
                                       msg.angular_velocity_radps, msg.t_sample, t))
        elif isinstance(msg, sp.JointStateMsg):
            if not (self.accept_non_finite or msg.is_finite()):
                self.joint_state.reject()
                self._count(self._rejected, "non_finite")
                return
            self.joint_enabled_reported = msg.enabled
            self.joint_state.put(JointState(msg.position_rad, msg.velocity_radps, msg.torque_nm, msg.error,
                                            msg.t_sample, t))
        elif isinstance(msg, sp.StatusMsg):
            self.failsafe_reported = msg.failsafe
            self.status.put(FlightStatus(msg.armed, msg.mode, t))
        elif isinstance(msg, sp.BatteryMsg):
            self.battery.put(Battery(msg.voltage_v, msg.current_a, msg.remaining, t))
        self._count(self._received, packet.type.name)

    # --- bookkeeping -----------------------------------------------------------------------

    def stats(self) -> dict:
        """Counters: ``received`` per message type, ``rejected`` per reason, ``sent`` per
        message class (plus ``dropped`` / ``errors`` / ``no_peer``), ``lost`` (sequence gaps)."""
        with self._lock:
            return {"received": dict(self._received), "rejected": dict(self._rejected), "sent": dict(self._sent),
                    "lost": self._sequence.lost}

    def _register(self, user: object) -> None:
        self._users.add(id(user))

    def _release(self, user: object) -> None:
        self._users.discard(id(user))
        if not self._users:
            self.close()

    def close(self) -> None:
        """Stop and join the receive thread, close the socket (idempotent)."""
        if self._closed.is_set():
            return
        self._closed.set()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)
        self._sock.close()

    @property
    def closed(self) -> bool:
        return self._closed.is_set()

    def __enter__(self) -> SilLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SilFlightController:
    """:class:`~borinot_runtime.interfaces.FlightController` of the SIL vehicle over a
    :class:`SilLink`. ``close`` releases this handle; the link closes with its last one."""

    def __init__(self, link: SilLink):
        self.link = link
        link._register(self)

    @property
    def odometry(self) -> Latest[Odometry]:
        return self.link.odometry

    def latest_odometry(self) -> Odometry | None:
        return self.link.odometry.get()

    def latest_status(self) -> FlightStatus | None:
        return self.link.status.get()

    def latest_battery(self) -> Battery | None:
        return self.link.battery.get()

    def send_rotor_thrusts(self, thrust_n: np.ndarray, t: float) -> None:
        thrust = np.asarray(thrust_n, dtype=np.float64).reshape(-1)
        if thrust.shape != (self.link.nr,):
            raise ValueError(f"expected {self.link.nr} rotor thrusts, got shape {np.shape(thrust_n)}")
        self.link.send(sp.RotorThrustsMsg(float(t), thrust))

    def send_proof_of_life(self) -> None:
        self.link.send(sp.ProofOfLifeMsg())

    def arm(self, armed: bool) -> None:
        self.link.send(sp.ArmMsg(bool(armed)))

    def request_mode(self, mode: FlightMode) -> None:
        self.link.send(sp.ModeMsg(FlightMode(mode)))

    def close(self) -> None:
        self.link._release(self)


class SilJointDriver:
    """:class:`~borinot_runtime.interfaces.JointDriver` of the SIL vehicle over a
    :class:`SilLink`. ``close`` releases this handle; the link closes with its last one."""

    def __init__(self, link: SilLink):
        self.link = link
        link._register(self)

    @property
    def state(self) -> Latest[JointState]:
        return self.link.joint_state

    @property
    def enabled_reported(self) -> bool | None:
        """The driver's enabled flag in the last joint state (None before the first)."""
        return self.link.joint_enabled_reported

    def latest(self) -> JointState | None:
        return self.link.joint_state.get()

    def send(self, command: JointCommand) -> None:
        nj = self.link.nj
        fields = [np.asarray(getattr(command, f), dtype=np.float64).reshape(-1)
                  for f in ("torque_nm", "position_ref_rad", "velocity_ref_radps", "kp", "kd")]
        if any(a.shape != (nj,) for a in fields):
            raise ValueError(f"expected joint command fields of {nj} values, got {[a.shape for a in fields]}")
        self.link.send(sp.JointCommandMsg(*fields))

    def enable(self) -> None:
        self.link.send(sp.JointEnableMsg(True))

    def disable(self) -> None:
        self.link.send(sp.JointEnableMsg(False))

    def close(self) -> None:
        self.link._release(self)
