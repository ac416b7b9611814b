"""``borinot fly MISSION --px4 … --odri … --dry-run`` against the fakes: it connects, checks,
streams idle commands, reports — and never arms; bad options end with exit 2 before any link."""

import json
import os
import socket
import subprocess
import sys

import pytest
from borinot_runtime.fakes.px4_mavlink_peer import FakePx4Mavlink
from borinot_runtime.transports import sil_protocol as sp

from .peers import MiniVehicle

pytestmark = pytest.mark.timeout(120)


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def borinot(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "borinot_jax.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def checks(run) -> dict:
    report = json.loads(run.stdout.strip().splitlines()[-1])
    return {c["name"]: c for c in report["checks"]} | {"_ok": report["ok"]}


def test_mavlink_dry_run_checks_everything_and_never_arms():
    port = free_udp_port()
    vehicle = MiniVehicle(FakePx4Mavlink(6, ("127.0.0.1", port)))
    try:
        run = borinot("fly", "hover", "--px4", f"udp://127.0.0.1:{port}", "--dry-run", "--duration", "1", "--json")
    finally:
        vehicle.close()
    assert run.returncode == 0, run.stderr[-2000:]
    c = checks(run)
    assert c["_ok"] and c["PX4 found"]["ok"] and "1.13.3" in c["per-motor commands"]["detail"]
    assert c["odometry rate"]["ok"] and c["PX4 disarmed"]["ok"] and c["battery voltage"]["ok"]
    assert "nothing was armed" in run.stderr
    commands = {k for k in vehicle.fake.stats() if k.startswith("command:")}
    assert not any(k.startswith(("command:400", "command:176")) for k in commands), commands  # no arm, no mode
    assert not any(isinstance(m, (sp.ArmMsg, sp.ModeMsg)) for m in vehicle.got)


def test_mavlink_dry_run_fails_on_a_px4_without_the_per_motor_path():
    port = free_udp_port()
    vehicle = MiniVehicle(FakePx4Mavlink(6, ("127.0.0.1", port), version=(1, 15, 0)))
    try:
        run = borinot("fly", "hover", "--px4", f"udp://127.0.0.1:{port}", "--dry-run", "--duration", "1", "--json")
    finally:
        vehicle.close()
    assert run.returncode == 3, run.stderr[-2000:]
    c = checks(run)
    assert not c["per-motor commands"]["ok"] and "removed in 1.14" in c["per-motor commands"]["detail"]
    assert "FAIL  per-motor commands" in run.stderr


def test_dds_dry_run_against_the_fake_px4():
    pytest.importorskip("cyclonedds")
    from borinot_runtime.fakes.px4_dds_peer import FakePx4Dds
    from borinot_runtime.transports.px4_dds import LOOPBACK_CONFIG, Px4DdsOptions

    domain = 180 + os.getpid() % 20
    vehicle = MiniVehicle(FakePx4Dds(6, Px4DdsOptions(domain_id=domain, config=LOOPBACK_CONFIG)))
    try:
        run = borinot("fly", "hover", "--px4", "dds", "--dds-domain", str(domain), "--dds-loopback", "--dry-run",
                      "--duration", "1.5", "--json")
    finally:
        vehicle.close()
    assert run.returncode in (0, 3), run.stderr[-2000:]
    c = checks(run)
    assert c["PX4 found"]["ok"] and c["odometry rate"]["ok"] and c["no motor command"]["ok"], c
    assert 80 <= float(c["odometry rate"]["detail"].split()[0]) <= 110  # PX4's stock 100 Hz
    assert not any(isinstance(m, (sp.ArmMsg, sp.ModeMsg)) for m in vehicle.got)
    assert c["_ok"] and run.returncode == 0, c


def test_no_px4_is_a_failed_check_not_a_traceback():
    run = borinot("fly", "hover", "--px4", f"udp://127.0.0.1:{free_udp_port()}", "--dry-run", "--duration", "0.5",
                  "--json")
    assert run.returncode == 3 and "Traceback" not in run.stderr
    assert "no HEARTBEAT" in checks(run)["PX4 found"]["detail"]


@pytest.mark.parametrize("args, message", [
    (["--px4", "dds"], "only with --dry-run"),
    (["--dry-run"], "expected --px4 LINK and/or --odri IFACE"),
    (["--px4", "ftp://x", "--dry-run"], "expected 'dds', 'udp://HOST:PORT'"),
    (["--px4", "dds", "--sim", "--dry-run"], "--sim flies the simulated vehicle"),
    (["--odri", "enosuch9", "--dry-run"], "no network interface 'enosuch9'"),
    (["--px4", "dds", "--dry-run", "--thrust-map", "/nonexistent/map.yaml"], "map.yaml"),
])
def test_bad_options_exit_2_before_any_link(args, message):
    run = borinot("fly", "hover", *args, timeout=30)
    assert run.returncode == 2, (run.returncode, run.stderr[-1000:])
    assert message in run.stderr and "Traceback" not in run.stderr


def test_fork_dry_run_against_the_fake_fork():
    from borinot_runtime.fakes.px4_fork_peer import FakePx4Fork

    port = free_udp_port()
    fake = FakePx4Fork(6, ("127.0.0.1", port))
    vehicle = MiniVehicle(fake)
    try:
        run = borinot("fly", "hover", "--px4", f"fork://127.0.0.1:{port}", "--dry-run", "--duration", "1", "--json")
    finally:
        vehicle.close()
    assert run.returncode == 0, run.stderr[-2000:]
    c = checks(run)
    assert c["PX4 found"]["ok"] and c["odometry rate"]["ok"] and c["PX4 disarmed"]["ok"], c
    assert not any(isinstance(m, (sp.ArmMsg, sp.ModeMsg)) for m in vehicle.got)
    assert fake.stats().get("in:actuator_direct_control", 0) == 0  # the fork gets nothing to apply
