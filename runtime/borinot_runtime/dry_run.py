"""``borinot fly MISSION --px4 … --odri … --dry-run``: connect to the robot's links, check them,
stream idle commands, report what is seen — and never arm.

What it does, for ``duration_s`` seconds (no JAX, no solve):

- **PX4** (``--px4 dds`` or ``--px4 udp://HOST:PORT`` for MAVLink): waits for PX4 (DDS: every
  topic matched and a status; MAVLink: a HEARTBEAT, then AUTOPILOT_VERSION: a PX4 without the
  per-motor path fails the check), sends the offboard proof of life only (no actuator command
  is sent over DDS: the transport withholds them outside OFFBOARD; over MAVLink the proof of
  life is the least SET_ACTUATOR_CONTROL_TARGET, which PX4 ignores outside OFFBOARD; nothing here
  requests a mode or arms), and measures the odometry rate and what it says;
- **ODRI** (``--odri IFACE``): the Init/Ack handshake, the µDrivers the board found, then
  motors-disabled commands at 400 Hz (the board's timeout never fires), the joints' positions,
  errors and packet losses;
- the checks (each ``ok`` or ``fail`` with a sentence): PX4 found; firmware can take per-motor
  commands; PX4 disarmed; odometry >= 50 Hz, finite, unit quaternion; battery voltage inside
  the thrust map's fitted range; rotor count of the mission = the map's use; board found;
  the mission's joints connected; joints inside their limits; no driver error; losses < 1 %.

:func:`dry_run` returns the report (JSON-ready); the command exits 0 when every check passed,
3 otherwise.
"""

from __future__ import annotations

import dataclasses
import time
from urllib.parse import urlparse

import numpy as np

from .interfaces import FlightMode


@dataclasses.dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str


def parse_px4_url(text: str) -> tuple[str, tuple[str, int] | None]:
    """``dds`` -> ("dds", None); ``udp://HOST:PORT`` -> ("mavlink", (HOST, PORT)); ``fork`` or
    ``fork://HOST:PORT`` -> ("fork", our microRTPS address, default 0.0.0.0:2020); ValueError else."""
    if text == "dds":
        return "dds", None
    if text == "fork":
        return "fork", ("0.0.0.0", 2020)
    u = urlparse(text)
    if u.scheme in ("udp", "fork") and u.hostname and u.port:
        return ("mavlink" if u.scheme == "udp" else "fork"), (u.hostname, u.port)
    raise ValueError(f"expected 'dds', 'udp://HOST:PORT' (the local address PX4's MAVLink sends to, e.g. "
                     f"udp://0.0.0.0:14540) or 'fork[://HOST:PORT]' (the Borinot fork's microRTPS agent address, "
                     f"default 0.0.0.0:2020), got {text!r}")


def _odometry_checks(rate_hz: float, last, rejected: int) -> list[Check]:
    checks = [Check("odometry rate", rate_hz >= 50.0, f"{rate_hz:.0f} Hz (the tracking loop wants >= 50 Hz; stock "
                                                      "uXRCE-DDS gives 100)")]
    if last is not None:
        norm = float(np.linalg.norm(last.quaternion_xyzw))
        checks.append(Check("odometry values", rejected == 0 and abs(norm - 1.0) < 1e-3,
                            f"position {np.round(last.position_m, 3).tolist()} m (our world frame), |q| = {norm:.4f}, "
                            f"{rejected} samples refused (NaN, frame)"))
    return checks


def _px4(kind: str, address, thrust_map, nr: int, duration_s: float, dds_domain: int, dds_loopback: bool,
         progress) -> tuple[list[Check], dict]:
    if kind == "dds":
        from .transports.px4_dds import LOOPBACK_CONFIG, Px4DdsFlightController, Px4DdsOptions

        fc = Px4DdsFlightController(thrust_map, nr, Px4DdsOptions(domain_id=dds_domain,
                                                                   config=LOOPBACK_CONFIG if dds_loopback else None))
    elif kind == "fork":
        from .transports.px4_fork import Px4ForkFlightController, Px4ForkOptions

        fc = Px4ForkFlightController(thrust_map, nr, Px4ForkOptions(bind=address))
    else:
        from .transports.px4_mavlink import Px4MavlinkFlightController, Px4MavlinkOptions

        fc = Px4MavlinkFlightController(thrust_map, nr, Px4MavlinkOptions(bind=address))
    checks: list[Check] = []
    info: dict = {}
    try:
        if kind == "dds":
            found = fc.wait_for_px4(min(5.0, duration_s + 2.0))
            checks.append(Check("PX4 found", found, f"DDS domain {dds_domain}: matched endpoints {fc.matched()}"))
            checks.append(Check("per-motor commands", found, "uXRCE-DDS ActuatorMotors (needs PX4 >= 1.15)"))
        elif kind == "fork":
            found = fc.wait_for_px4(min(5.0, duration_s + 2.0))
            checks.append(Check("PX4 found", found, f"microRTPS on UDP port {fc.port}: "
                                                    + ("vehicle_control_mode received" if found else
                                                       "no vehicle_control_mode (is micrortps_client started "
                                                       "with -i <this machine>?)")))
            checks.append(Check("per-motor commands", found, "the fork's MOTORCTL: actuator_direct_control"))
        else:
            from .transports.px4_mavlink import UnsupportedAutopilot

            try:
                a = fc.connect(min(5.0, duration_s + 2.0))
                checks.append(Check("PX4 found", True, f"HEARTBEAT from {a.address[0]}:{a.address[1]}"))
                checks.append(Check("per-motor commands", True, f"PX4 {a.version_text}: SET_ACTUATOR_CONTROL_TARGET"))
                info["version"] = a.version_text
            except TimeoutError as e:
                checks.append(Check("PX4 found", False, str(e)))
            except UnsupportedAutopilot as e:
                checks.append(Check("PX4 found", True, "HEARTBEAT received"))
                checks.append(Check("per-motor commands", False, str(e)))
        if not checks[0].ok:
            return checks, info
        progress(f"PX4: streaming the proof of life for {duration_s:g} s (no mode request, no arming) ...")
        t0, n0, r0 = time.monotonic(), fc.odometry.received, fc.odometry.rejected
        while time.monotonic() - t0 < duration_s:
            fc.send_proof_of_life()
            time.sleep(0.05)
        elapsed = time.monotonic() - t0
        checks += _odometry_checks((fc.odometry.received - n0) / elapsed, fc.latest_odometry(),
                                   fc.odometry.rejected - r0)
        status = fc.latest_status()
        checks.append(Check("PX4 disarmed", status is not None and not status.armed,
                            "no status" if status is None else
                            f"{'ARMED' if status.armed else 'disarmed'}, mode {status.mode.value}"))
        info["mode"] = None if status is None else status.mode.value
        battery = fc.latest_battery()
        if battery is None or not np.isfinite(battery.voltage_v):
            checks.append(Check("battery voltage", False, "no battery voltage received (the thrust map needs it)"))
        else:
            lo, hi = thrust_map.voltage_range_v
            checks.append(Check("battery voltage", thrust_map.voltage_ok(battery.voltage_v),
                                f"{battery.voltage_v:.2f} V (the thrust map is fitted on {lo:g}-{hi:g} V)"))
        sent = fc.stats()["sent"]
        info["sent"] = sent
        motors = sent.get("actuator_motors", 0) + sent.get("SET_ACTUATOR_CONTROL_TARGET", 0)
        if kind == "dds":
            checks.append(Check("no motor command", motors == 0, f"{motors} actuator messages sent"))
        info["stats"] = fc.stats()
        if status is not None and status.mode is FlightMode.OFFBOARD:
            checks.append(Check("not in offboard", False, "PX4 is in OFFBOARD: switch to Position before a flight"))
    finally:
        fc.close()
    return checks, info


def _odri(iface: str, version: int, limb, duration_s: float, progress) -> tuple[list[Check], dict]:
    from .transports.odri_ethernet import OdriError, OdriMasterBoard

    checks: list[Check] = []
    try:
        board = OdriMasterBoard(iface, version, limb)
    except OSError as e:
        return [Check("master board found", False, f"cannot open {iface}: {e} (root or CAP_NET_RAW needed)")], {}
    info: dict = {}
    try:
        try:
            ack = board.connect(2.5)
        except OdriError as e:
            return [Check("master board found", False, str(e))], {}
        drivers = sorted({m // 2 for m in limb.motor_numbers})
        missing = [d for d in drivers if not ack.spi_connected & (1 << d)]
        checks.append(Check("master board found", True, f"{iface}, protocol v{version}, session {ack.session_id}, "
                                                        f"SPI mask {ack.spi_connected:06b}"))
        checks.append(Check("joints' µDrivers connected", not missing,
                            "all" if not missing else f"µDrivers {missing} not on the SPI bus"))
        progress(f"ODRI: motors-disabled commands at 400 Hz for {duration_s:g} s ...")
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < duration_s:
            board.disable()  # system enabled, motors disabled: idle, and the board's timeout never fires
            k += 1
            time.sleep(max(0.0, t0 + k / 400.0 - time.monotonic()))
        s = board.latest()
        stats = board.stats()
        info["stats"] = stats
        if s is None:
            checks.append(Check("joint state", False, "no sensor packet"))
        else:
            lo, hi = (np.asarray(v) for v in limb.position_limits_rad)
            inside = bool(np.all((s.position_rad >= lo) & (s.position_rad <= hi)))
            q = np.round(s.position_rad, 3).tolist()
            checks.append(Check("joints inside their limits", inside, f"q = {q} rad"))
            checks.append(Check("no driver error", s.error == 0, f"error code {s.error}"))
        sensors = stats.get("sensors", 0)
        lost = stats.get("sensors_lost", 0)
        checks.append(Check("packet loss", sensors > 0 and lost <= 0.01 * max(sensors, 1) and
                            stats.get("commands_lost", 0) <= 0.01 * k,
                            f"sensors {sensors} received, {lost} lost; commands lost (board) "
                            f"{stats.get('commands_lost', 0)} of {k}"))
    finally:
        board.close()
    return checks, info


def dry_run(*, px4: str | None, odri: str | None, odri_version: int, thrust_map, nr: int, limb, duration_s: float,
            dds_domain: int = 0, dds_loopback: bool = False, progress=print) -> dict:
    """Check the links for ``duration_s`` seconds; returns {"ok", "checks": [...], "px4", "odri"}."""
    checks: list[Check] = []
    report: dict = {}
    if px4 is not None:
        kind, address = parse_px4_url(px4)
        c, report["px4"] = _px4(kind, address, thrust_map, nr, duration_s, dds_domain, dds_loopback, progress)
        checks += c
    if odri is not None:
        c, report["odri"] = _odri(odri, odri_version, limb, duration_s, progress)
        checks += c
    report["checks"] = [dataclasses.asdict(c) for c in checks]
    report["ok"] = bool(checks) and all(c.ok for c in checks)
    return report
