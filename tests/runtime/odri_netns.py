"""Runs inside a private network namespace (``unshare -n``): a veth pair eodri0 <-> eodri1, the
fake master board on eodri1, and on eodri0 either our driver or the real ODRI SDK. Prints one
JSON line. Used by test_odri.py; needs root (CAP_NET_ADMIN, CAP_NET_RAW)."""

import argparse
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "runtime"))

from borinot_runtime.fakes.odri_board import FakeMasterBoard  # noqa: E402
from borinot_runtime.interfaces import JointCommand  # noqa: E402
from borinot_runtime.transports import odri_protocol as op  # noqa: E402
from borinot_runtime.transports.odri_ethernet import LimbConfig, OdriMasterBoard  # noqa: E402

PC, BOARD = "eodri0", "eodri1"  # the SDK wants an interface name starting with 'e' (Ethernet)


def sh(*cmd):
    subprocess.run(cmd, check=True, capture_output=True)


def setup():
    sh("ip", "link", "set", "lo", "up")
    sh("ip", "link", "add", PC, "type", "veth", "peer", "name", BOARD)
    for iface in (PC, BOARD):
        p = Path(f"/proc/sys/net/ipv6/conf/{iface}/disable_ipv6")
        if p.exists():
            p.write_text("1")  # no neighbour discovery on the board's wire
        sh("ip", "link", "set", iface, "up")


def start_board(version, **kw):
    board = FakeMasterBoard(BOARD, version, **kw)
    thread = threading.Thread(target=board.run, daemon=True)
    thread.start()
    return board, thread


def driver_scenario(version):
    """Our driver closes a PD loop through the fake board; then falls silent (board timeout)."""
    board, thread = start_board(version)
    limb = LimbConfig(position_offsets_rad=(0.0, 0.0), position_limits_rad=((-3.0, -3.0), (3.0, 3.0)))
    out = {}
    with OdriMasterBoard(PC, version, limb) as drv:
        t0 = time.monotonic()
        ack = drv.connect()
        out["connect_s"] = time.monotonic() - t0
        out["ack"] = {"session": ack.session_id, "spi": ack.spi_connected, "version": ack.protocol_version}
        drv.enable()
        target = np.array([0.3, -0.5])
        cmd = JointCommand(np.zeros(2), target, np.zeros(2), np.full(2, 1.0), np.full(2, 0.02))
        for _ in range(int(1.5 * 400)):
            drv.send(cmd)
            time.sleep(0.0025)
        s = drv.latest()
        out["q"] = s.position_rad.tolist()
        out["dq"] = s.velocity_radps.tolist()
        out["error"] = s.error
        out["board_state_flying"] = board.state
        time.sleep(0.08)  # the runtime silent: the driver's keep-alive sends motors-disabled commands
        out["board_state_silent"] = board.state
        out["torque_silent"] = drv.latest().torque_nm.tolist()
        out["driver"] = drv.stats()
        drv.keepalive_s, drv.reconnect = None, False
        time.sleep(0.08)  # no keep-alive: the board's own 20 ms control timeout
        out["board_state_timeout"] = board.state
        for _ in range(30):  # commands the board no longer applies: the driver says so
            drv.send(cmd)
            time.sleep(0.0025)
        out["error_after_timeout"] = drv.latest().error
        out["driver_end"] = drv.stats()
    board.stop()
    thread.join(2)
    out["board"] = board.stats()
    return out


SDK_SCRIPT = r"""
import json, sys, time
import libmaster_board_sdk_pywrap as mbs
refs = json.loads(sys.argv[2])
robot = mbs.MasterBoardInterface(sys.argv[1])
robot.Init()
d = robot.GetDriver(0)
for k, m in enumerate((d.motor1, d.motor2)):
    r = refs[k]
    m.SetCurrentReference(r["current_a"]); m.SetPositionReference(r["position_rad"])
    m.SetVelocityReference(r["velocity_radps"]); m.SetKp(r["kp"]); m.SetKd(r["kd"])
    m.SetSaturationCurrent(r["i_sat"]); m.Enable()
d.EnablePositionRolloverError(); d.SetTimeout(5); d.Enable()
t0 = last = time.monotonic()
while not robot.IsTimeout() and not robot.IsAckMsgReceived():
    if time.monotonic() - last > 0.001:
        last = time.monotonic(); robot.SendInit()
    if time.monotonic() - t0 > 3: break
acked = robot.IsAckMsgReceived()
n = 0
t0 = time.monotonic()
while acked and time.monotonic() - t0 < 0.5:
    robot.ParseSensorData(); robot.SendCommand(); n += 1; time.sleep(0.001)
robot.ParseSensorData()
read = [[m.GetPosition(), m.GetVelocity(), m.GetCurrent(), m.IsEnabled(), m.IsReady()] for m in (d.motor1, d.motor2)]
print(json.dumps({"acked": acked, "session": robot.GetSessionId(), "protocol": robot.GetProtocolVersion(),
                  "commands": n, "read": read, "driver_enabled": d.IsEnabled(), "timeout": robot.IsTimeout(),
                  "sensors_lost": robot.GetSensorsLost()}))
"""

SDK_REFS = [dict(position_rad=1.234, velocity_radps=-2.5, current_a=0.25, kp=0.5, kd=0.01, i_sat=3.0),
            dict(position_rad=-3.0, velocity_radps=10.0, current_a=-1.5, kp=4.0, kd=0.8, i_sat=20.0)]  # > v4's range
SENSOR_VALUES = [(2.5, -12.0, 0.75), (-1.25, 30.0, -2.0)] + [(0.0, 0.0, 0.0)] * 10


def sdk_scenario(version, sdk_python):
    """The real SDK talks to the fake board: its commands against our encoder byte for byte, our
    sensor packets as it reads them."""
    record = []
    board, thread = start_board(version, record=record)
    board.sensor_fn = lambda t: SENSOR_VALUES
    run = subprocess.run([sdk_python, "-c", SDK_SCRIPT, PC, json.dumps(SDK_REFS)], capture_output=True, text=True,
                         timeout=30)
    board.stop()
    thread.join(2)
    if run.returncode != 0:
        return {"sdk_error": run.stderr[-2000:]}
    sdk = json.loads(run.stdout.strip().splitlines()[-1])
    ours = []
    for payload in record[-5:]:
        cmd = op.decode_command(version, payload)
        drivers = [op.DriverCommand(True, (True, True), 5, True, motors=tuple(op.MotorCommand(**r) for r in SDK_REFS))]
        ours.append(op.encode_command(version, cmd.session_id, drivers, cmd.command_index) == payload)
    decoded = op.decode_command(version, record[-1]) if record else None
    return {"sdk": sdk, "sensor_values": SENSOR_VALUES, "commands_recorded": len(record), "bytes_equal": ours,
            "first_payload_hex": record[-1].hex() if record else None,
            "decoded": None if decoded is None else [vars(m) for m in decoded.motors[:2]],
            "mode0": decoded.modes[0] if decoded else None, "board": board.stats()}


def dry_run_scenario(version):
    """``borinot fly hover --odri eodri0 --dry-run`` (a child process: it inherits the namespace)."""
    board, thread = start_board(version)
    run = subprocess.run([sys.executable, "-m", "borinot_jax.cli", "fly", "hover", "--odri", PC, "--odri-version",
                          str(version), "--dry-run", "--duration", "1", "--json"], capture_output=True, text=True,
                         timeout=60)
    board.stop()
    thread.join(2)
    last = run.stdout.strip().splitlines()[-1] if run.stdout.strip() else "null"
    return {"returncode": run.returncode, "stderr": run.stderr[-2000:], "report": json.loads(last),
            "board": board.stats()}


def fly_scenario(version, link, board_timeout_s, mission="hover"):
    """The hover mission flown with the joints through the ODRI driver and the vehicle's fake
    master board (the flight controller on ``link``)."""
    from borinot_runtime.flight import FlightConfig
    from borinot_runtime.fly import fly_sim, plan_from_mission, runtime_cpu
    from borinot_runtime.supervisor import WatchdogConfig

    from borinot_jax._cpu import configure_cpu_process

    configure_cpu_process(runtime_cpu())  # as `borinot fly`: JAX on one core (jaxlib can hang on two), XLA flags
    from borinot_jax.missions import load_mission

    plan = plan_from_mission(load_mission(mission), None, lambda m: None)
    config = FlightConfig(watchdogs=WatchdogConfig(plan_max_age_s=0.2, odometry_max_age_s=0.2, joint_max_age_s=0.2,
                                                   overrun_limit=80))
    s = fly_sim(plan, log_path=None, flight_config=config, sim_link=link, odri=(PC, BOARD), odri_version=version,
                odri_timeout_s=board_timeout_s, progress=lambda m: print(m, file=sys.stderr, flush=True))
    keys = ("status", "final_state", "pos_rms_m", "pos_max_m", "last_events", "error", "odri", "link", "mission_s",
            "overruns", "mpc_deadline_misses", "mpc_ticks")
    vehicle = s.get("vehicle") or {}
    return {k: s.get(k) for k in keys} | {"joint_peer": vehicle.get("joint_peer"),
                                          "vehicle_rejected": vehicle.get("rejected")}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario", choices=["driver", "sdk", "dry-run", "fly"])
    ap.add_argument("--link", default="sil", help="fly: the flight controller's link")
    ap.add_argument("--board-timeout", type=float, default=0.2, help="fly: the fake board's control timeout [s]")
    ap.add_argument("--mission", default="hover", help="fly: the mission")
    ap.add_argument("--version", type=int, default=3)
    ap.add_argument("--sdk-python", default=None)
    args = ap.parse_args()
    setup()
    if args.scenario == "driver":
        out = driver_scenario(args.version)
    elif args.scenario == "sdk":
        out = sdk_scenario(args.version, args.sdk_python)
    elif args.scenario == "dry-run":
        out = dry_run_scenario(args.version)
    else:
        out = fly_scenario(args.version, args.link, args.board_timeout, args.mission)
    print(json.dumps(out, default=str))


if __name__ == "__main__":
    main()
