"""The simulated vehicle: C MuJoCo in real time at 1 kHz behind the SIL UDP protocol.

A separate process (no JAX in it) that plays both vehicle sides the runtime talks to:

- the **flight controller** (PX4-like): arms only when asked, keeps a mode (MANUAL, POSITION,
  OFFBOARD), publishes ODOMETRY (250 Hz), STATUS (10 Hz and at every change) and BATTERY
  (5 Hz); applies the latest ROTOR_THRUSTS only when armed in OFFBOARD;
- the **joint driver** (ODRI-like): when enabled, evaluates ``tau + kp (q_ref - q) + kd
  (dq_ref - dq)`` of the latest JOINT_COMMAND at every 1 kHz step, like a motor driver;
  publishes JOINT_STATE (1 kHz).

Emulated behaviour (what the runtime must cope with):

========================  ===============================================================
disarmed                  no rotor thrust
MANUAL (armed)            no pilot is emulated: no rotor thrust
POSITION (armed)          a crude position hold at the position/yaw where it was engaged
                          (:mod:`._position_hold`); the initial mode, and the fallback
OFFBOARD (armed)          the latest ROTOR_THRUSTS, held for ever (as the Borinot PX4 fork)
OFFBOARD entry            refused unless a PROOF_OF_LIFE arrived within
                          ``offboard_entry_window_s`` (PX4 wants the stream first)
offboard loss             off by default (the Borinot fork has none); with
                          ``offboard_loss_timeout_s``, no PROOF_OF_LIFE for that long in
                          OFFBOARD switches to POSITION with STATUS's failsafe flag
joints disabled           zero torque; enabled: PD to the position at enable (``safe_joint_*``
                          gains) until the first JOINT_COMMAND after it, then that command
joint command loss        off by default; ``joint_command_timeout_s``: zero command (limp), as
                          the ODRI master board does after its timeout
stand                     ``hold_until_armed``: the base is held fixed at x0 (joints free)
                          until the first arming, so a runtime can start with x0 in the air
ground                    ``ground_z_m``: the base origin never goes below it; touching it
                          stops the base (crude: no contact model, the limb can go through)
battery                   the platform's power model: its constant voltage, the current of
                          the applied thrusts and torques; remaining charge NaN (unknown)
========================  ===============================================================

The logic lives in :mod:`.sim_vehicle_model` (:class:`SimVehicle`, steppable by hand); this
module runs it in real time: absolute deadlines on ``time.monotonic`` with a hybrid
sleep + spin, one plant step per tick, all pending commands read first, lateness and
compute-time statistics reported on exit.

Faults for tests (:class:`SimVehicleOptions`), in seconds since the loop started (READY):
odometry / joint-state dropout intervals, a NaN odometry sample, a "wild" odometry sample
(a position offset). Measurement
delay and noise are the plant options' (``delay_s``, ``noise_std``) but applied here, in
numpy (noise: additive, attitude right-multiplied by exp(dtheta)), so that nothing imports
JAX. Times on the wire are CLOCK_MONOTONIC, the runtime's :class:`MonotonicClock` on one host.

Shell::

    python -m borinot_runtime.sim_vehicle --platform borinot --x0 0,0,1,0,0,0,1,0,0,0,0,0,0,0,0,0,0 \\
        --port 14601 --runtime-port 14600

It prints ``READY {json}`` once listening, ``STATS {json}`` (loop lateness, counters) on exit,
exits on SIGTERM / SIGINT and by itself when its parent dies. :func:`spawn_sim_vehicle` does
all this from Python and returns a :class:`SimVehicleHandle`.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .clock import MonotonicClock
from .sim_vehicle_model import SimVehicle, SimVehicleOptions, default_x0
from .transports import sil_protocol as sp

__all__ = ["SimVehicle", "SimVehicleHandle", "SimVehicleOptions", "default_x0", "main", "run_sim_vehicle",
           "spawn_sim_vehicle"]

# --- the real-time loop ------------------------------------------------------------------

_JOINT_COMMANDS = (sp.JointCommandMsg, sp.JointEnableMsg)

#: the flight-controller links a SIL vehicle can offer (``--fc``): its own UDP protocol, or a fake
#: PX4 on a real one (:mod:`.fakes`)
FC_LINKS = ("sil", "px4-dds", "px4-mavlink", "px4-fork")


class _Timing:
    """Per-tick wake lateness and compute time, in a ring of the last ``capacity`` ticks."""

    def __init__(self, capacity: int = 1 << 20):
        self.late = np.zeros(capacity, np.float32)
        self.compute = np.zeros(capacity, np.float32)
        self.n = 0
        self.max_late = 0.0
        self.overruns = 0
        self.skipped = 0

    def record(self, late: float, compute: float) -> None:
        i = self.n % self.late.size
        self.late[i], self.compute[i] = late, compute
        self.max_late = max(self.max_late, late)
        self.n += 1

    def summary(self) -> dict:
        n = min(self.n, self.late.size)

        def pct(a):
            if n == 0:
                return {}
            a = a[:n].astype(np.float64) * 1e6
            return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
                    "p999": float(np.percentile(a, 99.9)), "max": float(a.max())}

        return {"ticks": self.n, "overruns": self.overruns, "skipped": self.skipped,
                "lateness_us": pct(self.late) | ({"max": self.max_late * 1e6} if n else {}),
                "compute_us": pct(self.compute)}


def run_sim_vehicle(desc, x0, options: SimVehicleOptions | None = None, *, runtime_port: int,
                    vehicle_port: int = 0, host: str = "127.0.0.1", stop: threading.Event | None = None,
                    on_ready: Callable[[dict], None] | None = None, parent_pid: int | None = None,
                    duration_s: float | None = None, flight_controller_peer=None, joint_peer=None) -> dict:
    """Run the vehicle in real time until ``stop`` is set, the parent dies, or ``duration_s``.

    Binds ``host:vehicle_port`` (0: ephemeral), sends to ``host:runtime_port`` and accepts
    commands only from there. Calls ``on_ready({"vehicle_port", "nr", "nj", "pid"})`` once
    listening. Returns the loop's statistics (lateness, compute time, overruns, counters).

    ``flight_controller_peer``: a fake flight controller on a real protocol (e.g.
    :class:`~.fakes.px4_dds_peer.FakePx4Dds`) with ``poll(t) -> [messages]``,
    ``publish(msg, t) -> handled`` and ``stats()``: the flight-controller messages go through it
    and only the joint messages through the SIL socket (flight-controller commands arriving
    there are refused as ``link``). ``joint_peer``: the same for the joints (e.g.
    :class:`~.fakes.odri_vehicle_peer.FakeOdriJoints`, a fake master board on a raw interface).
    """
    options = options if options is not None else SimVehicleOptions()
    stop = stop if stop is not None else threading.Event()
    vehicle = SimVehicle(desc, x0, options)
    clock = MonotonicClock(spin_s=options.spin_s)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, vehicle_port))
    sock.setblocking(False)
    peer = (host, int(runtime_port))
    encoder, timing, rejected = sp.Encoder(), _Timing(), collections.Counter()
    latency: list[float] = []  # [s] per rotor command: its odometry sample time to the plant step
    sequence = sp.SequenceTracker()
    sent = collections.Counter()
    dt, exit_reason = vehicle.dt, "stopped"
    if on_ready is not None:
        on_ready({"vehicle_port": sock.getsockname()[1], "nr": vehicle.nr, "nj": vehicle.nj, "pid": os.getpid()})
    t0 = clock.now() + dt
    k = 0
    try:
        while not stop.is_set():
            deadline = t0 + k * dt
            clock.sleep_until(deadline)
            t = clock.now()
            while True:
                try:
                    data, addr = sock.recvfrom(65536)
                except (BlockingIOError, ConnectionRefusedError):
                    break
                try:
                    packet = sp.decode(data, nr=vehicle.nr, nj=vehicle.nj)
                except sp.ProtocolError as e:
                    rejected[e.reason] += 1
                    continue
                if addr != peer:
                    rejected["peer"] += 1
                elif flight_controller_peer is not None and not isinstance(packet.msg, _JOINT_COMMANDS):
                    rejected["link"] += 1
                elif joint_peer is not None and isinstance(packet.msg, _JOINT_COMMANDS):
                    rejected["link"] += 1
                elif not sequence.accept(packet.type, packet.seq):
                    rejected["stale"] += 1
                else:
                    vehicle.handle(packet.msg, t)
                    if isinstance(packet.msg, sp.RotorThrustsMsg) and len(latency) < 1_000_000:
                        # end to end: the sample the command was computed from -> the plant step using it
                        latency.append(t - packet.msg.t_sample)
            if flight_controller_peer is not None:
                for msg in flight_controller_peer.poll(t):
                    vehicle.handle(msg, t)
                    if isinstance(msg, sp.RotorThrustsMsg) and len(latency) < 1_000_000:
                        latency.append(t - msg.t_sample)
            if joint_peer is not None:
                for msg in joint_peer.poll(t):
                    vehicle.handle(msg, t)
            for msg in vehicle.tick(t, t - t0):
                if flight_controller_peer is not None and flight_controller_peer.publish(msg, t):
                    continue
                if joint_peer is not None and joint_peer.publish(msg, t):
                    continue
                try:
                    sock.sendto(encoder.encode(msg, clock.now()), peer)
                    sent[type(msg).__name__] += 1
                except OSError:
                    sent["errors"] += 1
            t_end = clock.now()
            timing.record(t - deadline, t_end - t)
            k += 1
            if t_end > deadline + dt:
                timing.overruns += 1
                behind = t_end - (t0 + k * dt)
                if behind > options.max_catchup_s:
                    skip = int(behind / dt) + 1
                    k += skip
                    timing.skipped += skip
            if timing.n % 100 == 0:
                if parent_pid is not None and os.getppid() != parent_pid:
                    exit_reason = "parent died"
                    break
                if duration_s is not None and t - t0 >= duration_s:
                    exit_reason = "duration"
                    break
    finally:
        sock.close()
        peer_stats = flight_controller_peer.stats() if flight_controller_peer is not None else None
        joint_stats = joint_peer.stats() if joint_peer is not None else None
        for p in (flight_controller_peer, joint_peer):
            if p is not None:
                p.close()
    lat = np.asarray(latency) * 1e3
    lat_ms = ({"p50": float(np.median(lat)), "p99": float(np.percentile(lat, 99)), "max": float(lat.max()),
               "n": int(lat.size)} if lat.size else None)
    return timing.summary() | {"command_latency_ms": lat_ms, "exit": exit_reason, "sim_time_s": vehicle.plant.t,
                               "received": dict(vehicle.counts), "rejected": dict(rejected), "lost": sequence.lost,
                               "sent": dict(sent), "flight_controller_peer": peer_stats, "joint_peer": joint_stats}


# --- process entry point and spawning ----------------------------------------------------


def _parse_x0(text: str | None, desc) -> np.ndarray:
    if not text:
        return default_x0(desc)
    x0 = np.array([float(v) for v in text.replace(" ", "").split(",")])
    nx = 13 + 2 * (desc.pin_model.nv - 6)
    if x0.shape != (nx,):
        raise SystemExit(f"--x0: expected {nx} comma-separated numbers, got {x0.size}")
    return x0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m borinot_runtime.sim_vehicle", description=__doc__.split("\n")[0])
    ap.add_argument("--platform", default="borinot", help="platform name or file (load_description)")
    ap.add_argument("--x0", default=None, help="initial state, comma-separated (default: level at rest at z = 1 m)")
    ap.add_argument("--port", type=int, default=0, help="this vehicle's UDP port (0: ephemeral, printed in READY)")
    ap.add_argument("--runtime-port", type=int, required=True, help="the runtime's UDP port")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--options-json", default=None, help="SimVehicleOptions as JSON (SimVehicleOptions.to_json)")
    ap.add_argument("--offboard-loss-timeout-s", type=float, default=None)
    ap.add_argument("--duration-s", type=float, default=None, help="exit after this long")
    ap.add_argument("--parent-pid", type=int, default=None, help="exit when this is no longer the parent")
    ap.add_argument("--cpus", default=None, help="CPU affinity: 'all' or a comma-separated list")
    ap.add_argument("--realtime-priority", type=int, default=0,
                    help="SCHED_FIFO priority (1-99; needs CAP_SYS_NICE; 0: the normal scheduler)")
    ap.add_argument("--fc", choices=FC_LINKS, default="sil",
                    help="the flight controller's link: the SIL protocol, or a fake PX4 on uXRCE-DDS")
    ap.add_argument("--dds-domain", type=int, default=0, help="--fc px4-dds: the DDS domain id")
    ap.add_argument("--dds-loopback", action="store_true",
                    help="--fc px4-dds: keep DDS on 127.0.0.1 (else CYCLONEDDS_URI decides)")
    ap.add_argument("--mavlink-port", type=int, default=14540,
                    help="--fc px4-mavlink: the runtime's MAVLink UDP port on --host (PX4's onboard default 14540)")
    ap.add_argument("--fork-port", type=int, default=2020,
                    help="--fc px4-fork: the runtime's microRTPS UDP port on --host (the agent's 2020)")
    ap.add_argument("--odri-iface", default=None,
                    help="the joints behind a fake ODRI master board on this raw interface (root; a veth end)")
    ap.add_argument("--odri-version", type=int, choices=[3, 4], default=3)
    ap.add_argument("--odri-timeout-s", type=float, default=0.020,
                    help="the fake board's control timeout (the firmware's 20 ms)")
    ap.add_argument("--px4-version", default="1.13.3",
                    help="--fc px4-mavlink: the firmware version the fake PX4 reports (>= 1.14: no per-motor path)")
    args = ap.parse_args(argv)
    options = SimVehicleOptions.from_json(args.options_json) if args.options_json else SimVehicleOptions()
    if args.offboard_loss_timeout_s is not None:
        options = dataclasses.replace(options, offboard_loss_timeout_s=args.offboard_loss_timeout_s)
    if args.parent_pid is not None and os.getppid() != args.parent_pid:
        return 1
    if args.cpus and hasattr(os, "sched_setaffinity"):
        cpus = range(os.cpu_count() or 1) if args.cpus == "all" else [int(c) for c in args.cpus.split(",")]
        try:
            os.sched_setaffinity(0, set(cpus))
        except OSError:
            pass
    if args.realtime_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.realtime_priority))
        except (OSError, AttributeError) as e:
            print(f"sim_vehicle: no SCHED_FIFO ({e}); running on the normal scheduler", file=sys.stderr)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    from borinot_jax.dynamics.description import load_description

    desc = load_description(args.platform)
    x0 = _parse_x0(args.x0, desc)

    peer = None
    if args.fc == "px4-dds":
        from .fakes.px4_dds_peer import FakePx4Dds
        from .transports.px4_dds import LOOPBACK_CONFIG, Px4DdsOptions

        pm = getattr(desc, "power_model", None)
        dds = Px4DdsOptions(domain_id=args.dds_domain, config=LOOPBACK_CONFIG if args.dds_loopback else None)
        peer = FakePx4Dds(len(desc.rotors), dds,
                          voltage_v=getattr(pm, "battery_voltage_v", 22.2))

    elif args.fc == "px4-mavlink":
        from .fakes.px4_mavlink_peer import FakePx4Mavlink

        pm = getattr(desc, "power_model", None)
        version = tuple(int(v) for v in args.px4_version.split("."))
        peer = FakePx4Mavlink(len(desc.rotors), (args.host, args.mavlink_port), bind=(args.host, 0), version=version,
                              voltage_v=getattr(pm, "battery_voltage_v", 22.2))

    elif args.fc == "px4-fork":
        from .fakes.px4_fork_peer import FakePx4Fork

        pm = getattr(desc, "power_model", None)
        peer = FakePx4Fork(len(desc.rotors), (args.host, args.fork_port), bind=(args.host, 0),
                           voltage_v=getattr(pm, "battery_voltage_v", 22.2))

    joint_peer = None
    if args.odri_iface:
        from .fakes.odri_vehicle_peer import FakeOdriJoints

        joint_peer = FakeOdriJoints(args.odri_iface, args.odri_version, control_timeout_s=args.odri_timeout_s)

    def ready(info):
        extra = {"fc": args.fc} | ({"fc_port": peer.port} if args.fc in ("px4-mavlink", "px4-fork") else {})
        print("READY " + json.dumps(info | extra), flush=True)

    import gc

    gc.collect()
    gc.freeze()
    stats = run_sim_vehicle(desc, x0, options, runtime_port=args.runtime_port, vehicle_port=args.port, host=args.host,
                            stop=stop, on_ready=ready, parent_pid=args.parent_pid, duration_s=args.duration_s,
                            flight_controller_peer=peer, joint_peer=joint_peer)
    print("STATS " + json.dumps(stats), flush=True)
    return 0


class SimVehicleHandle:
    """A running sim-vehicle subprocess (from :func:`spawn_sim_vehicle`); a context manager
    that stops it on exit."""

    def __init__(self, process: subprocess.Popen, lines: queue.Queue, ready_timeout_s: float):
        self.process = process
        self._lines = lines
        self.info: dict = {}
        self.stats: dict | None = None
        self._eof = False
        try:
            line = lines.get(timeout=ready_timeout_s)
        except queue.Empty:
            self.kill()
            raise TimeoutError(f"the sim vehicle was not ready within {ready_timeout_s} s") from None
        if line is None or not line.startswith("READY "):
            self.kill()
            raise RuntimeError(f"the sim vehicle failed to start (exit code {process.poll()}; its stderr says why)")
        self.info = json.loads(line[6:])

    @property
    def vehicle_port(self) -> int:
        return self.info["vehicle_port"]

    @property
    def pid(self) -> int:
        return self.process.pid

    def alive(self) -> bool:
        return self.process.poll() is None

    def _collect(self, timeout_s: float) -> dict | None:
        try:
            while not self._eof:
                line = self._lines.get(timeout=timeout_s)
                self._eof = line is None
                if line and line.startswith("STATS "):
                    self.stats = json.loads(line[6:])
        except queue.Empty:
            pass
        return self.stats

    def stop(self, timeout_s: float = 5.0) -> dict | None:
        """SIGTERM, wait (SIGKILL after ``timeout_s``); returns the vehicle's STATS (or None)."""
        if self.alive():
            self.process.terminate()
            try:
                self.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.kill()
        return self._collect(1.0)

    def kill(self) -> None:
        """SIGKILL now (a crash: no STATS) and reap."""
        if self.alive():
            self.process.kill()
        self.process.wait(timeout=5.0)

    def __enter__(self) -> SimVehicleHandle:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def spawn_sim_vehicle(platform: str | Path = "borinot", x0=None, options: SimVehicleOptions | None = None, *,
                      runtime_port: int, vehicle_port: int = 0, host: str = "127.0.0.1", ready_timeout_s: float = 30.0,
                      cpus: str | None = "all", duration_s: float | None = None, realtime_priority: int = 0,
                      python: str = sys.executable, fc: str = "sil", dds_domain: int = 0,
                      dds_loopback: bool = True, mavlink_port: int | None = None,
                      px4_version: str = "1.13.3", fork_port: int | None = None, odri_iface: str | None = None,
                      odri_version: int = 3, odri_timeout_s: float = 0.020) -> SimVehicleHandle:
    """Start ``python -m borinot_runtime.sim_vehicle`` and wait for its READY line.

    The child inherits stderr, exits when this process dies, and by default may run on all
    CPUs (``cpus="all"``: a parent pinned to one core does not pin it). ``realtime_priority``
    > 0 asks for SCHED_FIFO (a warning on stderr where not permitted). Raises TimeoutError or
    RuntimeError if it does not become ready. ``fc``: the flight controller's link
    (:data:`FC_LINKS`); ``"px4-dds"`` on DDS domain ``dds_domain``, loopback only by default;
    ``"px4-mavlink"`` sending to the runtime's UDP ``mavlink_port``, reporting ``px4_version``;
    ``"px4-fork"`` sending to the runtime's UDP ``fork_port`` (READY's ``fc_port``: the fake's).
    ``odri_iface``: the joints behind a fake master board on that raw interface (protocol
    ``odri_version``) instead of the SIL link.
    """
    if fc not in FC_LINKS:
        raise ValueError(f"fc {fc!r}: one of {FC_LINKS}")
    here = Path(__file__).resolve().parent.parent  # runtime/
    import importlib.util

    paths = [str(here)]
    spec = importlib.util.find_spec("borinot_jax")
    if spec is not None and spec.submodule_search_locations:
        paths.append(str(Path(list(spec.submodule_search_locations)[0]).parent))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(paths + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    cmd = [python, "-m", "borinot_runtime.sim_vehicle", "--platform", str(platform), "--port", str(vehicle_port),
           "--runtime-port", str(runtime_port), "--host", host,
           "--options-json", (options if options is not None else SimVehicleOptions()).to_json(),
           "--parent-pid", str(os.getpid())]
    if x0 is not None:
        cmd += ["--x0", ",".join(f"{float(v):.17g}" for v in np.ravel(x0))]
    if cpus:
        cmd += ["--cpus", cpus]
    if duration_s is not None:
        cmd += ["--duration-s", str(duration_s)]
    if realtime_priority:
        cmd += ["--realtime-priority", str(int(realtime_priority))]
    if fc == "px4-dds":
        cmd += ["--fc", fc, "--dds-domain", str(int(dds_domain))] + (["--dds-loopback"] if dds_loopback else [])
    elif fc == "px4-mavlink":
        if mavlink_port is None:
            raise ValueError("fc='px4-mavlink' needs the runtime's mavlink_port")
        cmd += ["--fc", fc, "--mavlink-port", str(int(mavlink_port)), "--px4-version", px4_version]
    elif fc == "px4-fork":
        if fork_port is None:
            raise ValueError("fc='px4-fork' needs the runtime's fork_port")
        cmd += ["--fc", fc, "--fork-port", str(int(fork_port))]
    if odri_iface:
        cmd += ["--odri-iface", odri_iface, "--odri-version", str(int(odri_version)),
                "--odri-timeout-s", str(float(odri_timeout_s))]
    process = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env)
    lines: queue.Queue = queue.Queue()

    def read():
        for line in process.stdout:
            lines.put(line.rstrip("\n"))
        lines.put(None)

    threading.Thread(target=read, name=f"sim-vehicle-{process.pid}", daemon=True).start()
    return SimVehicleHandle(process, lines, ready_timeout_s)


if __name__ == "__main__":
    sys.exit(main())
