"""The ODRI master-board protocol, our raw-Ethernet driver against the fake board, and the fake
board against the real ODRI SDK (PyPI ``master-board``, protocol v3) — byte for byte.

Codec tests run anywhere. The link tests need a private network namespace with a veth pair
(root: CI runs as root) and skip with the reason elsewhere; the SDK test also needs the SDK in
a venv of its own (it pins numpy < 1.25), built once into ~/.cache and skipped with the reason
when it cannot be installed.
"""

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from borinot_runtime.interfaces import JointCommand
from borinot_runtime.transports import odri_protocol as op
from borinot_runtime.transports.odri_ethernet import LimbConfig

HERE = Path(__file__).resolve().parent
pytestmark = pytest.mark.timeout(300)


# --- the codec --------------------------------------------------------------------------------


def test_packet_sizes_of_both_versions():
    assert op.COMMAND_SIZE == 172 and op.INIT_SIZE == 4
    assert op.SENSOR_SIZE == {3: 200, 4: 208} and op.ACK_SIZE == {3: 3, 4: 5}
    assert len(op.encode_command(3, 1, [], 0)) == len(op.encode_command(4, 1, [], 0)) == 172
    sensor = op.encode_sensor(4, 7, [0] * 6, [(0.0, 0.0, 0.0)] * 12, 1, 0, 0)
    assert len(sensor) == 208 and len(op.encode_sensor(3, 7, [0] * 6, [(0.0, 0.0, 0.0)] * 12, 1, 0, 0)) == 200


def test_golden_command_bytes():
    """The documented example: ES|EM1|EM2 with a 5 ms timeout = 0xE005; kp 0.5 A/rad = 6433;
    Iq 0.25 A = 256 (runtime_interfaces.md §3.1); the rest of the packet zero."""
    d = op.DriverCommand(True, (True, True), 5, motors=(op.MotorCommand(current_a=0.25, kp=0.5), op.MotorCommand()))
    payload = op.encode_command(3, 0x1234, [d], 0xBEEF)
    expected = (bytes.fromhex("3412") + bytes.fromhex("05e0") + bytes(8) + bytes(4) + (256).to_bytes(2, "little")
                + bytes(2) + (6433).to_bytes(2, "little") + bytes(2) + bytes(4) + bytes(2)
                + bytes(5 * 28) + bytes.fromhex("efbe"))
    assert payload == expected


def test_golden_sensor_and_ack_bytes():
    assert op.encode_ack(3, 0xABCD, 0b11) == bytes.fromhex("cdab03")
    assert op.encode_ack(4, 0xABCD, 0b11) == bytes.fromhex("0400cdab03")
    assert op.encode_init(4, 0x0102) == bytes.fromhex("04000201")
    status = op.STATUS_SE | op.STATUS_M1E | op.STATUS_M1R | 2  # SPI receive timeout
    payload = op.encode_sensor(3, 0x0001, [status] + [0] * 5, [(math.pi, 0.0, 1.0)] + [(0.0, 0.0, 0.0)] * 11,
                               0x0203, 0x0405, 0x0607)
    # half a turn = 2^23 in Q24; 1 A = 1024 in Q10
    assert payload[:2] == bytes.fromhex("0100") and payload[2:4] == status.to_bytes(2, "little")
    assert payload[6:10] == (1 << 23).to_bytes(4, "little") and payload[18:20] == (1024).to_bytes(2, "little")
    assert payload[-6:] == bytes.fromhex("030205040706")
    s = op.decode_sensor(3, payload)
    assert s.drivers[0].error == 2 and s.drivers[0].error_text == "SPI receive timeout"
    assert s.drivers[0].motors[0].enabled and not s.drivers[0].motors[1].enabled
    assert (s.sensor_index, s.packet_loss, s.last_command_index) == (0x0203, 0x0405, 0x0607)


@pytest.mark.parametrize("version", op.VERSIONS)
def test_command_round_trip_within_one_lsb(version):
    rng = np.random.default_rng(version)
    lim = op.gain_limits(version)
    for _ in range(50):
        motors = tuple(op.MotorCommand(rng.uniform(-50, 50), rng.uniform(-500, 500), rng.uniform(-20, 20),
                                       rng.uniform(0, lim["kp"]), rng.uniform(0, lim["kd"]),
                                       rng.uniform(0, lim["i_sat"])) for _ in range(2))
        d = op.DriverCommand(True, (True, False), 7, motors=motors)
        back = op.decode_command(version, op.encode_command(version, 9, [d, d], 3))
        assert back.modes[:2] == (d.mode, d.mode) and back.modes[2:] == (0,) * 4 and back.command_index == 3
        for a, b in zip(motors, back.motors[:2], strict=True):  # one LSB, plus the SDK's C-float rounding
            assert abs(a.position_rad - b.position_rad) <= op.TURN / 2 ** 24 + abs(a.position_rad) * 2 ** -23
            assert abs(a.velocity_radps - b.velocity_radps) <= op.KRPM / 2 ** 11 * 1.01
            assert abs(a.current_a - b.current_a) <= 2 ** -10 * 1.01
            assert abs(a.kp - b.kp) <= 1 / op.TURN / 2 ** 11 * 1.01 and abs(a.kd - b.kd) <= 1 / op.KRPM / 2 ** 10 * 1.01
            assert abs(a.i_sat - b.i_sat) <= 2 ** -3 * 1.01


@pytest.mark.parametrize("version", op.VERSIONS)
def test_out_of_range_values_clamp_never_wrap(version):
    lim = op.gain_limits(version)
    big = op.MotorCommand(position_rad=1e9, velocity_radps=-1e9, current_a=1e3, kp=1e3, kd=1e3, i_sat=1e3)
    back = op.decode_command(version, op.encode_command(version, 1, [op.DriverCommand(motors=(big, big))], 0))
    m = back.motors[0]
    assert m.position_rad > 0 and m.velocity_radps < 0 and m.current_a > 31
    assert m.kp == pytest.approx(lim["kp"], rel=1e-4) and m.kd == pytest.approx(lim["kd"], rel=1e-4)
    assert m.i_sat == pytest.approx(lim["i_sat"])
    nan = op.MotorCommand(position_rad=math.nan, kp=-5.0)
    m = op.decode_command(version, op.encode_command(version, 1, [op.DriverCommand(motors=(nan, nan))], 0)).motors[0]
    assert m.position_rad == 0.0 and m.kp == (0.0 if version == 3 else pytest.approx(-lim["kp"], rel=1e-4))


def test_gain_ranges_differ_by_version():
    """v3 (PyPI SDK) encodes gains unsigned, v4 signed: the joint Kd limit halves (N = 9, Kt =
    0.025: 0.62 N m s/rad in v4, as runtime_interfaces.md §2.5 derives)."""
    joint = 9 ** 2 * 0.025
    assert op.gain_limits(4)["kd"] * joint == pytest.approx(0.619, abs=1e-3)
    assert op.gain_limits(4)["kp"] * joint == pytest.approx(5.16, abs=1e-2)
    assert op.gain_limits(3)["kd"] == pytest.approx(2 * op.gain_limits(4)["kd"], rel=1e-4)


def test_frames_and_foreign_traffic():
    f = op.frame(b"\x01\x02\x03")
    assert len(f) == 64 and f[12:14] == b"\x88\xb5" and f[14:16] == b"\x03\x00" and f[:6] == b"\xff" * 6
    assert op.unframe(f) == b"\x01\x02\x03"
    with pytest.raises(op.OdriProtocolError, match="ethertype"):
        op.unframe(f[:12] + b"\x86\xdd" + f[14:])  # IPv6
    with pytest.raises(op.OdriProtocolError, match="length"):
        op.unframe(f[:14] + b"\xff\x00" + f[16:])
    with pytest.raises(op.OdriProtocolError, match="length"):
        op.decode_sensor(4, bytes(200))


def test_limb_conversions_are_the_joint_modules():
    limb = LimbConfig()
    # 2.5 N m at the joint = 11.1 A at the motor, sign reversed (Borinot's polarities)
    _, _, i_ref, kp, kd = limb.motor_references(JointCommand(np.array([2.5, -1.0]), np.zeros(2), np.zeros(2),
                                                             np.array([2.0, 0.0]), np.array([0.1, 0.0])))
    np.testing.assert_allclose(i_ref, [-2.5 / 0.225, 1.0 / 0.225])
    np.testing.assert_allclose(kp, [2.0 / (81 * 0.025), 0.0])
    np.testing.assert_allclose(kd, [0.1 / (81 * 0.025), 0.0])
    q, dq, tau = np.array([0.3, -1.2]), np.array([2.0, -4.0]), np.array([0.5, -2.0])
    back = limb.joint_state(*limb.motor_sensors(q, dq, tau))
    for a, b in zip(back, (q, dq, tau), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    c = JointCommand(np.array([0.5, 1.0]), np.array([0.1, -0.2]), np.array([1.0, 2.0]), np.array([1.0, 2.0]),
                     np.array([0.1, 0.2]))
    again = limb.joint_command(*limb.motor_references(c))
    for name in ("torque_nm", "position_ref_rad", "velocity_ref_radps", "kp", "kd"):
        np.testing.assert_allclose(getattr(again, name), getattr(c, name), atol=1e-12)


# --- on a veth pair in a private network namespace --------------------------------------------


def _netns_reason() -> str | None:
    if not sys.platform.startswith("linux"):
        return "raw Ethernet (AF_PACKET) is Linux only"
    if os.geteuid() != 0:
        return "needs root for a private network namespace and raw sockets (CI runs as root)"
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "needs unshare (util-linux) and ip (iproute2)"
    probe = subprocess.run(["unshare", "-n", "ip", "link", "add", "eprobe0", "type", "veth", "peer", "name",
                            "eprobe1"], capture_output=True, text=True)
    if probe.returncode != 0:
        return f"this machine refuses network namespaces or veth pairs: {probe.stderr.strip()}"
    return None


NETNS = _netns_reason()
needs_netns = pytest.mark.skipif(NETNS is not None, reason=str(NETNS))


def in_netns(*args, python=sys.executable, timeout=120) -> dict:
    run = subprocess.run(["unshare", "-n", python, str(HERE / "odri_netns.py"), *args], capture_output=True, text=True,
                         timeout=timeout)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


@needs_netns
@pytest.mark.parametrize("version", op.VERSIONS)
def test_driver_closes_a_pd_loop_through_the_fake_board_and_the_board_times_out(version):
    r = in_netns("driver", "--version", str(version))
    assert r["ack"]["spi"] == 1 and r["ack"]["version"] == (None if version == 3 else 4)
    np.testing.assert_allclose(r["q"], [0.3, -0.5], atol=2e-3)  # the µDriver PD law on the fake's rotors
    assert r["error"] == 0 and r["board_state_flying"] == "active_control"
    # the runtime silent: the keep-alive holds the link with motors disabled (limp), no re-Init needed
    assert r["board_state_silent"] == "active_control" and r["torque_silent"] == [0.0, 0.0]
    d, b = r["driver"], r["board"]
    assert d["commands"] == 600 and d["keepalive"] >= 4 and b["lost_commands"] == 0 and d["commands_lost"] == 0
    # every command packet the driver sent reached the board: applied, or ignored while it was timed
    # out (after the silence below; or during the flight if the whole machine stalled for > 20 ms,
    # which the driver answers with a new session: counted as reinit, seen once on a CI machine)
    e = r["driver_end"]
    sent = e["commands"] + e.get("keepalive", 0) + e.get("keepalive_limp", 0)
    received = b["commands"] + b.get(f"ignored:{op.COMMAND_SIZE}", 0)
    assert received >= sent, (b, e)
    if not d.get("reinit"):
        assert b["commands"] >= 600 + d["keepalive"], (b, d)
    # without it, the board's 20 ms timeout: it ignores commands until an Init, and the driver reports it
    assert r["board_state_timeout"] == "wifi_eth_error" and r["error_after_timeout"] == 3
    assert d["sensors"] > 1400 and d["sensors_lost"] <= 0.01 * d["sensors"]  # 1 kHz for about 2 s


def _sdk_python() -> str:
    """A Python with the PyPI ODRI SDK, in a venv of its own (built once)."""
    if sys.version_info[:2] != (3, 11) and shutil.which("python3.11") is None:
        pytest.skip("the PyPI master-board wheel is for CPython 3.11 only")
    base = sys.executable if sys.version_info[:2] == (3, 11) else shutil.which("python3.11")
    venv = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "borinot_jax" / "odri-sdk-1.0-py311"
    python = venv / "bin" / "python"
    check = [str(python), "-c", "import libmaster_board_sdk_pywrap"]
    if python.exists() and subprocess.run(check, capture_output=True).returncode == 0:
        return str(python)
    try:
        subprocess.run([base, "-m", "venv", "--clear", str(venv)], check=True, capture_output=True, timeout=120)
        subprocess.run([str(python), "-m", "pip", "install", "--quiet", "master-board==1.0"], check=True,
                       capture_output=True, text=True, timeout=600)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as e:
        pytest.skip(f"could not install the ODRI SDK (master-board==1.0) in its own venv: "
                    f"{(getattr(e, 'stderr', '') or '')[-400:]}")
    return str(python)


@needs_netns
def test_the_real_odri_sdk_drives_the_fake_board_byte_for_byte():
    r = in_netns("sdk", "--version", "3", "--sdk-python", _sdk_python())
    assert "sdk_error" not in r, r.get("sdk_error")
    sdk = r["sdk"]
    assert sdk["acked"] and sdk["protocol"] == 3 and not sdk["timeout"] and sdk["commands"] > 100
    assert r["commands_recorded"] > 100 and r["bytes_equal"] == [True] * 5  # our encoder = the SDK's, bytes
    assert r["mode0"] == op.MODE_ES | op.MODE_EM1 | op.MODE_EM2 | op.MODE_EPRE | 5
    # what the SDK reads from our fake's sensor packets = what our decoder reads (C floats)
    sent = [tuple(v) for v in r["sensor_values"]]
    ours = op.decode_sensor(3, op.encode_sensor(3, 1, [op.STATUS_SE | op.STATUS_M1E | op.STATUS_M1R | op.STATUS_M2E
                                                      | op.STATUS_M2R] + [0] * 5, sent, 1, 0, 0))
    for k, (pos, vel, cur, enabled, ready) in enumerate(sdk["read"]):
        m = ours.drivers[0].motors[k]
        assert (pos, vel, cur) == pytest.approx((m.position_rad, m.velocity_radps, m.current_a), rel=1e-6, abs=1e-6)
        assert enabled and ready
    assert sdk["sensors_lost"] <= 5


@needs_netns
@pytest.mark.parametrize("version", op.VERSIONS)
def test_odri_dry_run_finds_the_board_and_its_joints_and_leaves_the_motors_disabled(version):
    r = in_netns("dry-run", "--version", str(version))
    assert r["returncode"] == 0, r["stderr"]
    c = {k["name"]: k for k in r["report"]["checks"]}
    assert c["master board found"]["ok"] and f"protocol v{version}" in c["master board found"]["detail"]
    assert c["joints' µDrivers connected"]["ok"] and c["joints inside their limits"]["ok"]
    assert c["no driver error"]["ok"] and c["packet loss"]["ok"]
    assert r["board"]["commands"] >= 300 and r["board"]["state"] in ("active_control", "wifi_eth_error")


@needs_netns
def test_hover_flies_with_the_joints_through_the_odri_driver_and_a_fake_board():
    """The SIL vehicle's joints behind the master-board protocol: the runtime's commands as
    command packets on the wire, the limb's state back in 1 kHz sensor packets. The fake board's
    control timeout is 200 ms here, not the firmware's 20 ms: this shared 2-core VM stalls the
    runtime beyond 20 ms now and then (measured: 3-19 board timeouts a flight, each recovered by
    the driver's new session but latching the joints in damping); the 20 ms behaviour itself is
    tested with the driver alone above."""
    r = in_netns("fly", "--version", "3", timeout=240)
    assert r["final_state"] == "disarmed", (r["last_events"], r["error"])
    assert r["pos_rms_m"] < 0.05
    d, b = r["odri"], r["joint_peer"]
    assert d["commands"] > 400 * r["mission_s"] and b["commands"] >= d["commands"] - 5
    assert b.get("control_timeout", 0) == 0, b  # the board never timed out
    # Lost sensor packets are counted, not hidden; a stall of this shared VM (a vehicle tick of
    # 183 ms seen in CI beside it) lost 1.3 % once: 5 % is the bound, a real loss is more.
    assert d["sensors"] > 900 * r["mission_s"] and d.get("sensors_lost", 0) <= 0.05 * d["sensors"], d
    assert r["link"]["rejected"] == {} and r["vehicle_rejected"] == {}  # no joint command on the SIL link
