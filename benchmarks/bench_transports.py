"""Benchmark: the hardware links — codec cost, loopback round trip, loss under a 400 Hz stream,
and the tracking of a flight through each link.

Links (each against its fake peer, :mod:`borinot_runtime.fakes`):

- ``sil``: the SIL UDP protocol (the reference);
- ``px4-dds``: PX4 uXRCE-DDS types on Cyclone DDS, 127.0.0.1 only;
- ``px4-mavlink``: MAVLink 2 (pymavlink) on UDP 127.0.0.1;
- ``px4-fork``: the Borinot PX4 fork's microRTPS frames on UDP 127.0.0.1 (codec and flights);
- ``odri``: the master board's raw Ethernet on a veth pair in a private network namespace
  (root; skipped with the reason elsewhere).

Measured:

1. encode / decode cost per message (median of 2000, µs), including the frame conversions;
2. round trip (p50 / p99 / max, ms): a command out, the peer's answer back, the peer polling as
   fast as it can (ODRI: the board answers in its next 1 kHz sensor packet, as the firmware);
3. loss: rotor (joint) commands at 400 Hz for ``--duration`` seconds, counted at the peer;
4. ``--flights``: ``borinot fly MISSION --sim LINK --json`` per link (tracking RMS, loop overruns,
   MPC deadline misses, command latency), and the mission with the joints through the ODRI
   driver and a fake board (root), with the firmware's 20 ms control timeout and with 200 ms.

Results: a table on stdout and ``benchmarks/results/bench_transports.json``; timing never
decides a pass or fail.

    python benchmarks/bench_transports.py [--duration 60] [--flights] [--mission sagittal_2.0]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "runtime"))
RESULTS = Path(__file__).resolve().parent / "results" / "bench_transports.json"


def per_call_us(fn, n: int = 2000) -> float:
    times = []
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(n // 5):
            fn()
        times.append((time.perf_counter() - t) / (n // 5) * 1e6)
    return statistics.median(times)


def pct(samples_s) -> dict:
    a = np.asarray(samples_s) * 1e3
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max()),
            "n": int(a.size)}


# --- 1. codecs --------------------------------------------------------------------------------


def codec_costs() -> dict:
    from borinot_runtime.fakes.px4_mavlink_peer import FakePx4Mavlink  # noqa: F401 (import cost outside)
    from borinot_runtime.thrust_map import default_thrust_map
    from borinot_runtime.transports import odri_protocol as op
    from borinot_runtime.transports import px4_dds as pd
    from borinot_runtime.transports import px4_mavlink as pm
    from borinot_runtime.transports import px4_types as px
    from borinot_runtime.transports import sil_protocol as sp
    from pymavlink.dialects.v20 import common as mavlink

    q = np.array([0.1, 0.2, 0.3, 0.9])
    q /= np.linalg.norm(q)
    p, v, w = np.array([1.0, 2.0, 3.0]), np.array([0.1, -0.2, 0.3]), np.array([0.01, 0.02, -0.03])
    out = {}
    enc = sp.Encoder()
    sil_odo = sp.OdometryMsg(1.0, p, q, v, w)
    data = enc.encode(sil_odo, 1.0)
    out["sil odometry encode"] = per_call_us(lambda: enc.encode(sil_odo, 1.0))
    out["sil odometry decode"] = per_call_us(lambda: sp.decode(data, nr=6, nj=2))
    thrusts = sp.RotorThrustsMsg(1.0, np.full(6, 5.0))
    out["sil rotor thrusts encode"] = per_call_us(lambda: enc.encode(thrusts, 1.0))

    dds_odo = pd.odometry_to_px4(p, q, v, w, 1.0)
    cdr = dds_odo.serialize()
    out["dds VehicleOdometry: ours -> NED + serialize"] = per_call_us(
        lambda: pd.odometry_to_px4(p, q, v, w, 1.0).serialize())
    out["dds VehicleOdometry: deserialize + -> ENU"] = per_call_us(
        lambda: pd.odometry_from_px4(px.VehicleOdometry.deserialize(cdr), 0.0))
    tmap = default_thrust_map()
    out["dds ActuatorMotors: thrust map + serialize"] = per_call_us(lambda: px.ActuatorMotors(
        timestamp=1, control=list(tmap.command_for(np.full(6, 5.0), 22.2)[0]) + [float("nan")] * 6).serialize())

    mav = mavlink.MAVLink(None, 1, 1)
    nan21 = [float("nan")] * 21
    msg = mav.odometry_encode(1, 1, 12, 1.0, 2.0, 3.0, [1.0, 0, 0, 0], 0.1, 0.2, 0.3, 0, 0, 0, nan21, nan21)
    raw = msg.pack(mav)
    parser = mavlink.MAVLink(None)
    out["mavlink ODOMETRY pack"] = per_call_us(lambda: msg.pack(mav))
    out["mavlink ODOMETRY parse + -> ENU"] = per_call_us(
        lambda: pm.odometry_from_mavlink(parser.parse_buffer(raw)[0], 0.0))
    out["mavlink SET_ACTUATOR_CONTROL_TARGET: thrust map + pack"] = per_call_us(
        lambda: mav.set_actuator_control_target_encode(1, 0, 1, 1, list(
            2.0 * tmap.command_for(np.full(6, 5.0), 22.2)[0] - 1.0) + [-1.0, -1.0]).pack(mav))

    from borinot_runtime.transports import px4_fork as pf

    out["fork actuator_direct_control: ucdr + frame"] = per_call_us(lambda: pf.encode_frame(
        9, 2, 1, pf.ucdr_encode("actuator_direct_control", {"timestamp": 1, "noutputs": 16, "output": [0.1] * 16})))
    lpos = pf.encode_frame(3, 1, 1, pf.ucdr_encode("vehicle_local_position", {"xy_valid": True}))
    parser = pf.FrameParser(2)
    out["fork vehicle_local_position: parse frame + ucdr"] = per_call_us(
        lambda: [pf.ucdr_decode("vehicle_local_position", p) for *_, p in parser.feed(lpos)])

    d = op.DriverCommand(True, (True, True), 5, motors=(op.MotorCommand(1.0, 2.0, 0.5, 0.3, 0.01, 4.0),) * 2)
    out["odri command encode (1 driver)"] = per_call_us(lambda: op.frame(op.encode_command(3, 1, [d], 1)))
    sensor = op.encode_sensor(3, 1, [0] * 6, [(1.0, 2.0, 0.5)] * 12, 1, 0, 0)
    out["odri sensor decode"] = per_call_us(lambda: op.decode_sensor(3, sensor))
    return out


# --- 2/3. round trip and loss, per link -------------------------------------------------------


class Responder:
    """The fake peer served by a thread that polls as fast as it can; answers arm/mode at once."""

    def __init__(self, fake, status_cls, mode):
        self.fake, self.armed, self.mode = fake, False, mode
        self.status_cls, self.thrusts = status_cls, 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self):
        from borinot_runtime.transports import sil_protocol as sp

        last = 0.0
        while not self.stop.is_set():
            t = time.monotonic()
            changed = False
            for msg in self.fake.poll(t):
                if isinstance(msg, sp.ArmMsg):
                    self.armed, changed = msg.armed, True
                elif isinstance(msg, sp.ModeMsg):
                    self.mode, changed = msg.mode, True
                elif isinstance(msg, sp.RotorThrustsMsg):
                    self.thrusts += 1
            if changed or t - last > 0.1:
                self.fake.publish(sp.StatusMsg(self.armed, self.mode), t)
                last = t
            time.sleep(0.0001)

    def close(self):
        self.stop.set()
        self.thread.join(2)
        self.fake.close()


def link_bench(name: str, duration_s: float, depth: int = 32) -> dict:
    """Round trip and loss of one PX4 link. The DDS fake's ActuatorMotors reader keeps ``depth``
    samples, so the count is what the wire lost (with PX4's depth of 1 a sample the peer takes
    late is overwritten by the next one: counted apart, ``depth=1``)."""
    from borinot_runtime.interfaces import FlightMode
    from borinot_runtime.thrust_map import default_thrust_map
    from borinot_runtime.transports import sil_protocol as sp

    tmap = default_thrust_map()
    if name == "px4-dds":
        from borinot_runtime.fakes.px4_dds_peer import FakePx4Dds
        from borinot_runtime.transports import px4_dds as pd

        options = pd.Px4DdsOptions(domain_id=230, config=pd.LOOPBACK_CONFIG)
        fc = pd.Px4DdsFlightController(tmap, 6, options)
        fake = FakePx4Dds(6, options, history_depth={"actuator_motors": depth})
        fc.wait_for_px4(0.0)
    else:
        from borinot_runtime.fakes.px4_mavlink_peer import FakePx4Mavlink
        from borinot_runtime.transports import px4_mavlink as pm

        fc = pm.Px4MavlinkFlightController(tmap, 6, pm.Px4MavlinkOptions(bind=("127.0.0.1", 0)))
        fake = FakePx4Mavlink(6, ("127.0.0.1", fc.port))
    responder = Responder(fake, sp.StatusMsg, FlightMode.POSITION)
    try:
        deadline = time.monotonic() + 5
        while (fc.latest_status() is None) and time.monotonic() < deadline:
            time.sleep(0.01)
        if name == "px4-mavlink":
            fc.connect(5.0)
        rtt = []
        for k in range(200):  # arm/disarm -> the status that reports it
            want = k % 2 == 0
            t0 = time.perf_counter()
            fc.arm(want)
            while fc.latest_status().armed is not want:
                if time.perf_counter() - t0 > 1.0:
                    break
                time.sleep(0.00005)
            else:
                rtt.append(time.perf_counter() - t0)
        fc.send_proof_of_life()
        fc.arm(True)
        fc.request_mode(FlightMode.OFFBOARD)
        deadline = time.monotonic() + 3
        while fc.latest_status().mode is not FlightMode.OFFBOARD and time.monotonic() < deadline:
            fc.send_proof_of_life()
            time.sleep(0.01)
        before = responder.thrusts
        sent0 = fc.stats()["sent"]
        sent_before = sent0.get("actuator_motors", sent0.get("SET_ACTUATOR_CONTROL_TARGET", 0))
        n, period = int(duration_s * 400), 1 / 400
        t0 = time.monotonic()
        for i in range(n):
            while time.monotonic() < t0 + i * period:
                time.sleep(0.0002)
            fc.send_rotor_thrusts(np.full(6, 5.0), time.monotonic())
            if i % 40 == 0 and name == "px4-dds":
                fc.send_proof_of_life()
        time.sleep(0.2)
        received = responder.thrusts - before
        sent = fc.stats()["sent"]
        written = sent.get("actuator_motors", sent.get("SET_ACTUATOR_CONTROL_TARGET", 0)) - sent_before
        return {"round_trip": pct(rtt), "stream_hz": 400, "duration_s": duration_s, "sent": written,
                "withheld": n - written, "received": received, "lost": written - received,
                "loss_pct": 100.0 * (written - received) / max(written, 1)}
    finally:
        responder.close()
        fc.close()


ODRI_CHILD_FLAG = "--odri-child"


def odri_child(duration_s: float) -> dict:
    """Inside ``unshare -n``: veth pair, fake board, our driver."""
    sys.path.insert(0, str(ROOT / "tests" / "runtime"))
    import odri_netns
    from borinot_runtime.interfaces import JointCommand
    from borinot_runtime.transports.odri_ethernet import LimbConfig, OdriMasterBoard

    odri_netns.setup()
    board, thread = odri_netns.start_board(3)
    limb = LimbConfig(position_offsets_rad=(0.0, 0.0), position_limits_rad=((-9.0, -9.0), (9.0, 9.0)))
    with OdriMasterBoard(odri_netns.PC, 3, limb) as drv:
        drv.connect()
        drv.enable()
        cmd = JointCommand(np.zeros(2), np.zeros(2), np.zeros(2), np.full(2, 1.0), np.full(2, 0.02))
        rtt = []
        for _ in range(200):  # a command -> the first sensor packet that names it
            drv.send(cmd)
            t0 = time.perf_counter()
            index = drv._command_index
            while drv.last_sensor is None or drv.last_sensor.last_command_index != index:
                if time.perf_counter() - t0 > 0.1:
                    break
                time.sleep(0.00005)
            else:
                rtt.append(time.perf_counter() - t0)
            time.sleep(0.002)
        s0 = drv.stats()
        n, period = int(duration_s * 400), 1 / 400
        t0 = time.monotonic()
        for i in range(n):
            while time.monotonic() < t0 + i * period:
                time.sleep(0.0002)
            drv.send(cmd)
        time.sleep(0.05)
        s1 = drv.stats()
    board.stop()
    thread.join(2)
    b = board.stats()
    sensors = s1.get("sensors", 0) - s0.get("sensors", 0)
    return {"round_trip": pct(rtt), "stream_hz": 400, "duration_s": duration_s, "sent": n,
            "received": b.get("commands", 0) - 200, "lost": b.get("lost_commands", 0),
            "loss_pct": 100.0 * b.get("lost_commands", 0) / n,
            "sensors_1khz": sensors, "sensors_lost": s1.get("sensors_lost", 0) - s0.get("sensors_lost", 0)}


def odri_bench(duration_s: float) -> dict:
    if os.geteuid() != 0:
        return {"skipped": "needs root (a private network namespace, raw sockets)"}
    run = subprocess.run(["unshare", "-n", sys.executable, __file__, ODRI_CHILD_FLAG, str(duration_s)],
                         capture_output=True, text=True, timeout=duration_s + 120)
    if run.returncode != 0:
        return {"skipped": f"the namespace run failed: {run.stderr[-500:]}"}
    return json.loads(run.stdout.strip().splitlines()[-1])


# --- 4. flights -------------------------------------------------------------------------------


def flight(mission: str, link: str) -> dict:
    run = subprocess.run([sys.executable, "-m", "borinot_jax.cli", "fly", mission, "--sim", link, "--json"],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    try:
        s = json.loads(run.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {"error": run.stderr[-500:]}
    lat = (s.get("vehicle") or {}).get("command_latency_ms") or {}
    return {"status": s["status"], "pos_rms_cm": 100 * s["pos_rms_m"], "pos_max_cm": 100 * s["pos_max_m"],
            "overruns": s["overruns"], "mpc_deadline_misses": s["mpc_deadline_misses"], "mpc_ticks": s["mpc_ticks"],
            "command_latency_p50_ms": lat.get("p50"), "command_latency_p99_ms": lat.get("p99"),
            "loop_period_max_ms": s["loop_period_ms"]["max"], "last_events": s.get("last_events", [])[-3:]}


def odri_flight(mission: str, board_timeout_s: float) -> dict:
    """The mission with the joints through the ODRI driver and a fake board (a namespace)."""
    if os.geteuid() != 0:
        return {"skipped": "needs root (a private network namespace, raw sockets)"}
    run = subprocess.run(["unshare", "-n", sys.executable, str(ROOT / "tests" / "runtime" / "odri_netns.py"), "fly",
                          "--mission", mission, "--board-timeout", str(board_timeout_s)], capture_output=True,
                         text=True, timeout=600)
    try:
        s = json.loads(run.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {"error": run.stderr[-500:]}
    return {"status": s["status"], "pos_rms_cm": 100 * s["pos_rms_m"], "pos_max_cm": 100 * s["pos_max_m"],
            "overruns": s["overruns"], "mpc_deadline_misses": s["mpc_deadline_misses"], "mpc_ticks": s["mpc_ticks"],
            "board_timeout_s": board_timeout_s, "odri": s["odri"],
            "last_events": [e for e in s.get("last_events", []) if "overrun" not in e][-3:]}


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == ODRI_CHILD_FLAG:
        print(json.dumps(odri_child(float(sys.argv[2]))))
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of the 400 Hz stream per link")
    ap.add_argument("--flights", action="store_true", help="also fly MISSION through each link")
    ap.add_argument("--mission", default="sagittal_2.0")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    result = {"date": time.strftime("%Y-%m-%d %H:%M"), "cpus": os.cpu_count(), "codec_us": codec_costs(), "links": {}}
    print("codec (median µs per call)")
    for k, v in result["codec_us"].items():
        print(f"  {k:<58s} {v:8.1f}")
    for name in ("px4-dds", "px4-mavlink"):
        print(f"{name}: round trip and a {args.duration:g} s stream at 400 Hz ...", flush=True)
        result["links"][name] = link_bench(name, args.duration)
    print("px4-dds with PX4's reader depth of 1 (the newest wins) ...", flush=True)
    result["links"]["px4-dds (depth 1)"] = link_bench("px4-dds", args.duration, depth=1)
    print("odri: the same on a veth pair ...", flush=True)
    result["links"]["odri"] = odri_bench(args.duration)
    print(f"\n{'link':<18s} {'RTT p50':>8s} {'p99':>7s} {'max':>7s} {'sent':>7s} {'lost':>6s} {'loss %':>7s}")
    for name, r in result["links"].items():
        if "skipped" in r:
            print(f"{name:<18s} skipped: {r['skipped']}")
            continue
        t = r["round_trip"]
        print(f"{name:<18s} {t['p50_ms']:8.3f} {t['p99_ms']:7.3f} {t['max_ms']:7.3f} {r['sent']:7d} {r['lost']:6d} "
              f"{r['loss_pct']:7.3f}")
    if args.flights:
        result["flights"] = {}
        print(f"\nflights of {args.mission}")
        for link in ("sil", "px4-dds", "px4-mavlink", "px4-fork"):
            r = result["flights"][link] = flight(args.mission, link)
            print(f"  {link:<12s} {json.dumps(r)}", flush=True)
        for timeout in (0.02, 0.2):  # the firmware's control timeout, and ten times it
            key = f"sil + odri joints (board timeout {timeout * 1e3:g} ms)"
            r = result["flights"][key] = odri_flight(args.mission, timeout)
            print(f"  {key} {json.dumps(r)}", flush=True)
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2))
    print(f"\nwrote {RESULTS}")


if __name__ == "__main__":
    main()
