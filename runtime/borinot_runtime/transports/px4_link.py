"""What the three PX4 links share (DDS, MAVLink, the Borinot fork): latest-value slots, counters,
the thrust map at the battery's voltage, motor slots and the rule that rotor commands go out
only while PX4 reports that it applies them.

A link subclasses :class:`Px4Link`, decodes its inputs into :attr:`odometry`, :attr:`status`
and :attr:`battery` from its receive thread (holding :attr:`input_lock`), and implements
``_send_motors(u, t)`` with u the normalised commands [0, 1] in our rotor order.
"""

from __future__ import annotations

import collections
import math
import socket
import threading
from collections.abc import Callable

import numpy as np

from ..clock import Clock, MonotonicClock
from ..interfaces import Battery, FlightMode, FlightStatus, Latest, Odometry
from ..thrust_map import ThrustMap


def check_motor_index(motor_index: tuple[int, ...] | None, nr: int, slots: int) -> None:
    """ValueError unless ``motor_index`` names ``nr`` distinct slots in 0..slots-1 (or is None)."""
    if motor_index is not None and (len(motor_index) != nr or len(set(motor_index)) != nr
                                    or not all(0 <= i < slots for i in motor_index)):
        raise ValueError(f"motor_index {motor_index}: needs {nr} distinct slots in 0..{slots - 1}")


class Px4Link:
    """The bookkeeping of a PX4 flight-controller transport (see the module docstring).

    Counters (:meth:`stats`): ``received`` / ``rejected`` by message and reason, ``sent`` by
    message plus ``gated`` (rotor commands withheld: PX4 not in the mode that applies them),
    ``saturated`` (thrusts clamped by the map) and ``voltage_assumed`` (mapped before any
    battery voltage: the middle of the map's range).
    """

    #: how many motor slots the link's actuator message has
    SLOTS = 16

    def __init__(self, thrust_map: ThrustMap, nr: int, motor_index: tuple[int, ...] | None, *,
                 clock: Clock | None, input_lock: threading.Lock | None,
                 on_sample: Callable[[str, bytes, float], None] | None):
        if not 1 <= nr <= self.SLOTS:
            raise ValueError(f"{nr} rotors: this link's actuator message has {self.SLOTS} slots")
        check_motor_index(motor_index, nr, self.SLOTS)
        self.thrust_map, self.nr, self.motor_index = thrust_map, int(nr), motor_index
        self.clock = clock if clock is not None else MonotonicClock()
        self.input_lock = input_lock if input_lock is not None else threading.Lock()
        self.on_sample = on_sample
        self.odometry: Latest[Odometry] = Latest()
        self.status: Latest[FlightStatus] = Latest()
        self.battery: Latest[Battery] = Latest()
        self._received: collections.Counter[str] = collections.Counter()
        self._rejected: collections.Counter[str] = collections.Counter()
        self._sent: collections.Counter[str] = collections.Counter()
        self._lock = threading.Lock()
        self._voltage = math.nan
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None

    # -- inputs (called from the receive thread) -------------------------------------------

    def _put_battery(self, b: Battery) -> None:
        if math.isfinite(b.voltage_v):
            self._voltage = b.voltage_v
        self.battery.put(b)

    def _notify(self, topic: str, data: bytes, t: float) -> None:
        if self.on_sample is not None:
            try:
                self.on_sample(topic, data, t)
            except Exception:  # noqa: BLE001 - a logging callback never stops the receive thread
                self._count(self._rejected, "on_sample_error")

    def latest_odometry(self) -> Odometry | None:
        return self.odometry.get()

    def latest_status(self) -> FlightStatus | None:
        return self.status.get()

    def latest_battery(self) -> Battery | None:
        return self.battery.get()

    # -- rotor commands --------------------------------------------------------------------

    def motor_commands(self, thrust_n: np.ndarray) -> np.ndarray:
        """The normalised commands [0, 1] of thrusts [N] at the latest battery voltage."""
        voltage = self._voltage
        if not math.isfinite(voltage):
            voltage = float(np.mean(self.thrust_map.voltage_range_v))
            self._count(self._sent, "voltage_assumed")
        u, saturated = self.thrust_map.command_for(thrust_n, voltage)
        if saturated.any():
            self._count(self._sent, "saturated", int(saturated.sum()))
        return u

    def in_slots(self, values, fill: float) -> list[float]:
        """``values`` (one per rotor) placed in the actuator message's slots, ``fill`` elsewhere."""
        out = [fill] * self.SLOTS
        for i, v in enumerate(values):
            out[i if self.motor_index is None else self.motor_index[i]] = float(v)
        return out

    def send_rotor_thrusts(self, thrust_n: np.ndarray, t: float) -> None:
        """Rotor thrusts [N] (nr,), stamped with the sample time ``t`` [s] they were computed from;
        withheld (counted as ``gated``) unless PX4 reports the mode that applies them."""
        thrust_n = np.asarray(thrust_n, float)
        if thrust_n.shape != (self.nr,):
            raise ValueError(f"{thrust_n.shape[0] if thrust_n.ndim else 0} thrusts for {self.nr} rotors")
        status = self.status.get()
        if status is None or status.mode is not FlightMode.OFFBOARD:
            self._count(self._sent, "gated")
            return
        self._send_motors(self.motor_commands(thrust_n), t)

    def _send_motors(self, u: np.ndarray, t: float) -> None:
        raise NotImplementedError

    # -- bookkeeping -----------------------------------------------------------------------

    def _count(self, counter: collections.Counter, key: str, n: int = 1) -> None:
        with self._lock:
            counter[key] += n

    def _now_us(self) -> int:
        return int(self.clock.now() * 1e6)

    def stats(self) -> dict:
        with self._lock:
            return {"received": dict(self._received), "rejected": dict(self._rejected), "sent": dict(self._sent)}

    @property
    def thread_id(self) -> int | None:
        return self._thread.native_id if self._thread is not None else None

    @property
    def closed(self) -> bool:
        return self._closed.is_set()

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._release()

    def _wake(self) -> None:
        """Make the receive thread notice :attr:`closed` (default: it polls)."""

    def _release(self) -> None:
        """Close sockets / DDS entities once the receive thread has stopped."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Px4UdpLink(Px4Link):
    """A :class:`Px4Link` on one non-blocking UDP socket bound to ``bind`` (MAVLink, the fork)."""

    def __init__(self, thrust_map: ThrustMap, nr: int, motor_index: tuple[int, ...] | None, bind: tuple[str, int],
                 **kw):
        super().__init__(thrust_map, nr, motor_index, **kw)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(bind)
        self._sock.setblocking(False)

    @property
    def port(self) -> int:
        """The bound UDP port (an ephemeral one when ``bind`` asked for port 0)."""
        return self._sock.getsockname()[1]

    def _release(self) -> None:
        self._sock.close()
