"""A fake ODRI master board: the board's side of :mod:`..transports.odri_protocol`, on a raw
Ethernet interface (a veth end in a private network namespace, in the tests).

What it implements, as the firmware does (runtime_interfaces.md §2.3):

- WAITING_FOR_INIT: answers an Init of its protocol version with an Ack (v3: session,
  spi_connected; v4: + the version); an Init of another version is ignored (counted);
- ACTIVE_CONTROL from the first command of that session: a sensor packet **every 1 ms**
  (sensor_index, the count of lost commands from command_index gaps, the last command index),
  the latest command applied at every tick;
- control timeout: no command for ``control_timeout_s`` (20 ms) -> WIFI_ETH_ERROR: zero
  commands with the system enable kept (the joints go limp) until a new Init;
- ack timeout: no command within ``ack_timeout_s`` (1 s) of the Ack -> back to waiting.

The motors (``motors``: a :class:`MotorModel` or anything with ``step(commands, enabled, dt) ->
[(position, velocity, current)] * 12``) evaluate what the µDrivers would: ``i = i_ref + kp (p_ref
- p) + kd (v_ref - v)`` saturated at i_sat, here on a rotor inertia, so a closed loop through the
board converges like the real one.

Shell (the interop test runs it so)::

    python -m borinot_runtime.fakes.odri_board --iface eodri1 --version 3 --duration 3
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import os
import select
import sys
import threading
import time

import numpy as np

from ..transports import odri_protocol as op
from ..transports.odri_ethernet import open_raw_socket

BOARD_MAC = bytes.fromhex("02b0a4d00001")  # a locally administered address of our own


@dataclasses.dataclass
class MotorModel:
    """Twelve motors as rotor inertias with viscous friction, under the µDriver's PD + current
    law. ``inertia`` [kg m^2 motor side], ``kt`` [N m/A], ``friction`` [N m s/rad]."""

    inertia: float = 2e-5
    kt: float = 0.025
    friction: float = 1e-4

    def __post_init__(self):
        self.theta = np.zeros(12)
        self.omega = np.zeros(12)
        self.current = np.zeros(12)

    def step(self, command: op.Command | None, enabled: np.ndarray, dt: float):
        if command is None:
            i = np.zeros(12)
        else:
            m = command.motors
            p_ref = np.array([c.position_rad for c in m])
            v_ref = np.array([c.velocity_radps for c in m])
            i = (np.array([c.current_a for c in m]) + np.array([c.kp for c in m]) * (p_ref - self.theta)
                 + np.array([c.kd for c in m]) * (v_ref - self.omega))
            sat = np.array([c.i_sat for c in m])
            i = np.where(sat > 0, np.clip(i, -sat, sat), i)
        i = np.where(enabled, i, 0.0)
        self.current = i
        # semi-implicit Euler, sub-stepped: stiff gains stay stable
        n = 10
        h = dt / n
        for _ in range(n):
            self.omega += h * (self.kt * i - self.friction * self.omega) / self.inertia
            self.theta += h * self.omega
        return [(self.theta[k], self.omega[k], self.current[k]) for k in range(12)]


class FakeMasterBoard:
    """The board on ``iface``: :meth:`run` serves it at 1 kHz until :meth:`stop`."""

    WAITING, ACK_SENT, ACTIVE, ERROR = "waiting_for_init", "ack_sent", "active_control", "wifi_eth_error"

    def __init__(self, iface: str, version: int = 3, *, spi_connected: int = 0b000001, motors=None,
                 control_timeout_s: float = 0.020, ack_timeout_s: float = 1.0, mac: bytes = BOARD_MAC,
                 record: list | None = None):
        self.iface, self.version = iface, op._check_version(version)
        self.spi_connected, self.mac = spi_connected, mac
        self.motors = motors if motors is not None else MotorModel()
        self.control_timeout_s, self.ack_timeout_s = control_timeout_s, ack_timeout_s
        self.record = record  # raw command payloads, for byte-level comparisons
        self.state = self.WAITING
        self.session_id: int | None = None
        self.command: op.Command | None = None
        self.counts: collections.Counter[str] = collections.Counter()
        self._sock = open_raw_socket(iface)
        self._stop = threading.Event()
        self._t_command = self._t_ack = 0.0
        self._sensor_index = 0
        self._lost = 0
        self._last_index: int | None = None
        self.sensor_fn = None  # optional: sensor_fn(t) -> [(position, velocity, current)] * 12 overrides the model

    def stop(self) -> None:
        self._stop.set()

    def _receive(self, now: float) -> None:
        while True:
            try:
                data = self._sock.recv(2048)
            except (BlockingIOError, InterruptedError):
                return
            if data[6:12] == self.mac:
                continue
            try:
                payload = op.unframe(data)
            except op.OdriProtocolError as e:
                self.counts[f"rejected:{e.reason}"] += 1
                continue
            if len(payload) == op.INIT_SIZE:
                version, session = op.decode_init(payload)
                if version != self.version:
                    self.counts["init:other_version"] += 1
                    continue
                self.session_id, self.state, self._t_ack = session, self.ACK_SENT, now
                self.command, self._last_index, self._lost = None, None, 0
                self._send(op.encode_ack(self.version, session, self.spi_connected))
                self.counts["init"] += 1
            elif len(payload) == op.COMMAND_SIZE and self.state in (self.ACK_SENT, self.ACTIVE):
                cmd = op.decode_command(self.version, payload)
                if cmd.session_id != self.session_id:
                    self.counts["command:other_session"] += 1
                    continue
                if self._last_index is not None:
                    self._lost += (cmd.command_index - self._last_index - 1) & 0xFFFF
                self._last_index = cmd.command_index
                self.command, self._t_command, self.state = cmd, now, self.ACTIVE
                self.counts["commands"] += 1
                if self.record is not None:
                    self.record.append(payload)
            else:
                self.counts[f"ignored:{len(payload)}"] += 1

    def _send(self, payload: bytes) -> None:
        try:
            self._sock.send(op.frame(payload, self.mac))
        except OSError:
            self.counts["send_errors"] += 1

    def tick(self, now: float, dt: float = 0.001) -> None:
        self._receive(now)
        if self.state == self.ACK_SENT and now - self._t_ack > self.ack_timeout_s:
            self.state = self.WAITING
            self.counts["ack_timeout"] += 1
        if self.state == self.ACTIVE and now - self._t_command > self.control_timeout_s:
            self.state = self.ERROR  # zero commands, ES kept: limp joints, until a new Init
            self.counts["control_timeout"] += 1
        if self.state not in (self.ACTIVE, self.ERROR):
            return
        active = self.state == self.ACTIVE and self.command is not None
        enabled = np.array([active and self.command.motor_enabled(k) for k in range(12)])
        motors = self.motors.step(self.command if active else None, enabled, dt)
        if self.sensor_fn is not None:
            motors = self.sensor_fn(now)
        statuses = []
        for d in range(op.N_DRIVERS):
            connected = bool(self.spi_connected & (1 << d))
            st = op.STATUS_SE if connected else 0
            if connected and enabled[2 * d]:
                st |= op.STATUS_M1E | op.STATUS_M1R | op.STATUS_IDX1D
            if connected and enabled[2 * d + 1]:
                st |= op.STATUS_M2E | op.STATUS_M2R | op.STATUS_IDX2D
            statuses.append(st)
        self._sensor_index = (self._sensor_index + 1) & 0xFFFF
        self._send(op.encode_sensor(self.version, self.session_id, statuses, motors, self._sensor_index, self._lost,
                                    self._last_index or 0))
        self.counts["sensors"] += 1

    def run(self, duration_s: float | None = None, period_s: float = 0.001) -> dict:
        t0 = time.monotonic()
        k = 0
        try:
            while not self._stop.is_set():
                deadline = t0 + k * period_s
                while True:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    select.select([self._sock], [], [], min(left, 0.0005) if left > 0.0002 else 0)
                now = time.monotonic()
                self.tick(now, period_s)
                k += 1
                if time.monotonic() - deadline > 0.05:  # far behind (a stall): skip, don't burst
                    k = int((time.monotonic() - t0) / period_s) + 1
                if duration_s is not None and now - t0 >= duration_s:
                    break
        finally:
            self._sock.close()
        return self.stats()

    def stats(self) -> dict:
        return {"state": self.state, "lost_commands": self._lost, **self.counts}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m borinot_runtime.fakes.odri_board", description=__doc__.split("\n")[0])
    ap.add_argument("--iface", required=True)
    ap.add_argument("--version", type=int, choices=op.VERSIONS, default=3)
    ap.add_argument("--duration", type=float, default=None, help="exit after this long [s]")
    ap.add_argument("--spi-connected", type=lambda s: int(s, 0), default=0b000001, help="bit mask of µDrivers")
    ap.add_argument("--record", default=None, help="write every command payload as hex lines here")
    ap.add_argument("--sensor-script", default=None,
                    help="JSON: fixed motor values [[position, velocity, current] * 12] to report instead of the model")
    args = ap.parse_args(argv)
    record = [] if args.record else None
    board = FakeMasterBoard(args.iface, args.version, spi_connected=args.spi_connected, record=record)
    if args.sensor_script:
        fixed = [tuple(v) for v in json.loads(args.sensor_script)]
        board.sensor_fn = lambda t: fixed
    import signal

    signal.signal(signal.SIGTERM, lambda *_: board.stop())
    print("READY " + json.dumps({"iface": args.iface, "version": args.version, "pid": os.getpid()}), flush=True)
    stats = board.run(args.duration)
    if record is not None:
        with open(args.record, "w") as f:
            f.write("\n".join(p.hex() for p in record))
    print("STATS " + json.dumps(stats), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
