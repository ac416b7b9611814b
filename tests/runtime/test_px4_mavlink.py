"""The PX4 MAVLink transport against the fake PX4 (UDP on 127.0.0.1), and the fake against a
MAVLink client no one here wrote (MAVSDK).

Conversions on known poses, the firmware check (per-motor commands only up to PX4 1.13),
acknowledged and retried commands, offboard entry after the setpoint stream, thrusts through
the thrust map and the fake's rotor curve to 1 %.
"""

import math
import time

import numpy as np
import pytest
from borinot_runtime.fakes.px4_mavlink_peer import FakePx4Mavlink
from borinot_runtime.interfaces import FlightMode
from borinot_runtime.thrust_map import default_thrust_map
from borinot_runtime.transports import px4_mavlink as pm
from borinot_runtime.transports import sil_protocol as sp
from pymavlink.dialects.v20 import common as mavlink

from .peers import MiniVehicle, wait_for

pytestmark = pytest.mark.timeout(120)
YAW_90 = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])


# --- pure pieces ------------------------------------------------------------------------------


def test_version_and_the_per_motor_path():
    assert pm.decode_version(pm.encode_version(1, 13, 3)) == (1, 13, 3)
    info = pm.AutopilotInfo(("127.0.0.1", 1), mavlink.MAV_AUTOPILOT_PX4, 13, (1, 13, 3))
    assert pm.takes_actuator_targets(info) is None
    for version in ((1, 14, 0), (1, 15, 2)):
        why = pm.takes_actuator_targets(pm.AutopilotInfo(info.address, info.autopilot, 13, version))
        assert "removed in 1.14" in why and "uXRCE-DDS" in why
    assert "not PX4" in pm.takes_actuator_targets(pm.AutopilotInfo(info.address, 3, 13, (4, 5, 0)))  # ArduPilot
    assert "version" in pm.takes_actuator_targets(pm.AutopilotInfo(info.address, info.autopilot, 13, None))


def test_heartbeat_status():
    mav = mavlink.MAVLink(None)
    hb = mav.heartbeat_encode(13, 12, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                              6 << 16, 4)
    s = pm.status_from_heartbeat(hb, 1.0)
    assert s.armed and s.mode is FlightMode.OFFBOARD
    hb = mav.heartbeat_encode(13, 12, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (4 << 16) | (6 << 24), 3)  # AUTO.LAND
    s = pm.status_from_heartbeat(hb, 1.0)
    assert not s.armed and s.mode is FlightMode.OTHER
    assert pm.status_from_heartbeat(mav.heartbeat_encode(13, 12, 0, 3 << 16, 3), 1.0).mode is FlightMode.OTHER


def odometry(frame=mavlink.MAV_FRAME_LOCAL_NED, child=mavlink.MAV_FRAME_BODY_FRD, q=(1.0, 0.0, 0.0, 0.0),
             v=(1.0, 0.0, 0.0), w=(0.0, 0.0, -0.5)):
    nan21 = [math.nan] * 21
    return mavlink.MAVLink(None).odometry_encode(2_500_000, frame, child, 2.0, 1.0, -3.0, list(q), *v, *w, nan21,
                                                 nan21)


def test_odometry_of_a_robot_facing_north():
    odo = pm.odometry_from_mavlink(odometry(), 9.0)  # PX4: yaw 0 (north), 1 m/s forward, yawing left
    np.testing.assert_allclose(odo.position_m, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(odo.quaternion_xyzw * np.sign(odo.quaternion_xyzw[3]), YAW_90, atol=1e-7)
    np.testing.assert_allclose(odo.velocity_mps, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(odo.angular_velocity_radps, [0.0, 0.0, 0.5])
    assert odo.t_sample == 2.5 and odo.t_received == 9.0
    a = np.deg2rad(40)  # yawed 40 deg to the east, moving north in the world frame
    q = (np.cos(a / 2), 0.0, 0.0, np.sin(a / 2))
    odo = pm.odometry_from_mavlink(odometry(child=mavlink.MAV_FRAME_LOCAL_NED, q=q, v=(1.0, 0.0, 0.0)), 0.0)
    np.testing.assert_allclose(odo.velocity_mps, [np.cos(a), np.sin(a), 0.0], atol=1e-7)  # ahead and to the left
    with pytest.raises(ValueError, match="frame_id"):
        pm.odometry_from_mavlink(odometry(frame=mavlink.MAV_FRAME_LOCAL_FRD), 0.0)
    with pytest.raises(ValueError, match="child_frame_id"):
        pm.odometry_from_mavlink(odometry(child=mavlink.MAV_FRAME_BODY_NED), 0.0)


def test_battery_and_actuator_slots():
    mav = mavlink.MAVLink(None)
    b = pm.battery_from_battery_status(mav.battery_status_encode(
        0, 0, 1, 2500, [3700] * 6 + [pm.UINT16_MAX] * 4, 1234, -1, -1, 55), 0.0)
    assert b.voltage_v == pytest.approx(22.2) and b.current_a == pytest.approx(12.34) and b.remaining == 0.55
    b = pm.battery_from_battery_status(mav.battery_status_encode(0, 0, 1, 0, [pm.UINT16_MAX] * 10, -1, -1, -1, -1), 0)
    assert math.isnan(b.voltage_v) and math.isnan(b.current_a) and math.isnan(b.remaining)
    with pm.Px4MavlinkFlightController(default_thrust_map(), 3, pm.Px4MavlinkOptions(
            bind=("127.0.0.1", 0), motor_index=(3, 1, 0))) as fc:
        c = fc.in_slots(2.0 * np.array([0.0, 0.5, 1.0]) - 1.0, -1.0)
    assert c == [1.0, 0.0, -1.0, -1.0, -1.0, -1.0, -1.0, -1.0]
    with pytest.raises(ValueError, match="8 slots"):
        pm.Px4MavlinkFlightController(default_thrust_map(), 9, pm.Px4MavlinkOptions(bind=("127.0.0.1", 0)))


# --- the link, end to end ---------------------------------------------------------------------


def make_link(version=(1, 13, 3), drop_first_commands=0, **options):
    fc = pm.Px4MavlinkFlightController(default_thrust_map(), 6, pm.Px4MavlinkOptions(
        bind=("127.0.0.1", 0), command_retry_s=0.05, **options))
    fake = FakePx4Mavlink(6, ("127.0.0.1", fc.port), version=version, motor_index=options.get("motor_index"))
    if drop_first_commands:
        handle, left = fake._command, [drop_first_commands]

        def lossy(m, t):
            if left[0] > 0:
                left[0] -= 1
                return []
            return handle(m, t)
        fake._command = lossy
    return fc, MiniVehicle(fake)


@pytest.fixture
def link():
    fc, vehicle = make_link(motor_index=(5, 4, 3, 2, 1, 0))
    try:
        yield fc, vehicle
    finally:
        fc.close()
        vehicle.close()


def test_connect_reads_the_version_and_sets_rates(link):
    fc, vehicle = link
    info = fc.connect(3.0)
    assert info.version == (1, 13, 3) and info.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert wait_for(lambda: fc.stats()["acks"].get("511:accepted") == 2)
    assert wait_for(lambda: fc.latest_odometry() is not None and fc.latest_battery() is not None)
    t0, n0 = time.monotonic(), fc.stats()["received"]["ODOMETRY"]
    time.sleep(0.5)
    rate = (fc.stats()["received"]["ODOMETRY"] - n0) / (time.monotonic() - t0)
    assert rate > 150, rate  # 250 Hz asked for, not PX4's 30 Hz default
    np.testing.assert_allclose(fc.latest_odometry().position_m, [1.0, 2.0, 3.0], atol=1e-6)
    assert fc.latest_battery().voltage_v == pytest.approx(23.0, abs=0.01)


def test_px4_without_the_per_motor_path_is_refused_clearly():
    fc, vehicle = make_link(version=(1, 15, 0))
    try:
        with pytest.raises(pm.UnsupportedAutopilot, match="PX4 1.15.0 has no SET_ACTUATOR_CONTROL_TARGET"):
            fc.connect(3.0)
    finally:
        fc.close()
        vehicle.close()


def test_no_heartbeat_is_a_timeout_that_names_the_port():
    with pm.Px4MavlinkFlightController(default_thrust_map(), 6, pm.Px4MavlinkOptions(bind=("127.0.0.1", 0))) as fc:
        with pytest.raises(TimeoutError, match=f"UDP port {fc.port}"):
            fc.connect(0.2)


def test_lost_commands_are_resent_until_acknowledged():
    fc, vehicle = make_link(drop_first_commands=2)
    try:
        fc.connect(3.0)  # its REQUEST_MESSAGE is the first command: dropped twice, then answered
        assert fc.info.version == (1, 13, 3)
        fc.arm(True)
        assert wait_for(lambda: vehicle.armed and not fc.pending_commands())
        assert wait_for(lambda: fc.latest_status().armed)
        assert fc.stats()["acks"]["512:accepted"] == 1
    finally:
        fc.close()
        vehicle.close()


def test_a_silent_autopilot_exhausts_the_attempts():
    fc, vehicle = make_link()
    try:
        fc.connect(3.0)
        vehicle.stop.set()  # PX4 stops answering
        vehicle.thread.join()
        fc.arm(True)
        assert wait_for(lambda: fc.stats()["acks"].get("400:no_ack") == 1)
        assert fc.stats()["sent"]["COMMAND_LONG"] >= 1 + 4  # the first try and three more
    finally:
        fc.close()
        vehicle.close()


def test_offboard_needs_the_setpoint_stream_then_motors_flow(link):
    fc, vehicle = link
    fc.connect(3.0)
    fc.arm(True)
    fc.request_mode(FlightMode.OFFBOARD)  # no setpoint yet: PX4 refuses
    assert wait_for(lambda: fc.stats()["acks"].get("176:temporarily_rejected") == 1)
    fc.send_rotor_thrusts(np.full(6, 5.0), 1.0)
    assert fc.stats()["sent"]["gated"] == 1  # not in OFFBOARD: withheld
    fc.send_proof_of_life()
    fc.request_mode(FlightMode.OFFBOARD)
    assert wait_for(lambda: fc.latest_status().mode is FlightMode.OFFBOARD)
    thrust = np.array([2.0, 4.0, 6.0, 8.0, 10.0, 12.0])
    fc.send_rotor_thrusts(thrust, 4.5)
    assert wait_for(lambda: any(isinstance(m, sp.RotorThrustsMsg) and m.t_sample == 4.5 for m in vehicle.got))
    rotor = next(m for m in vehicle.got if isinstance(m, sp.RotorThrustsMsg) and m.t_sample == 4.5)
    np.testing.assert_allclose(rotor.thrust_n, thrust, rtol=0.01)  # slots (5, 4, ...) undone by the fake


# --- the fake PX4 against MAVSDK -------------------------------------------------------------


def test_mavsdk_connects_to_the_fake_px4_reads_telemetry_and_arms():
    """MAVSDK (the Dronecode SDK, a MAVLink client no one here wrote) sees the fake as a PX4:
    it discovers the autopilot, reads odometry, flight mode and battery, and arms it."""
    mavsdk = pytest.importorskip("mavsdk")
    import socket

    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import Telemetry

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    assert sdk.add_any_connection(f"udpin://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
    vehicle = MiniVehicle(FakePx4Mavlink(6, ("127.0.0.1", port), odometry_rate_hz=50.0))
    try:
        system = sdk.first_autopilot(5.0)
        assert system is not None, "MAVSDK did not discover the fake PX4"
        telemetry, action = Telemetry(system), Action(system)
        odometry = []
        telemetry.subscribe_odometry(lambda o, *_: odometry.append(o))
        assert wait_for(lambda: odometry, 5.0)
        o = odometry[-1]
        np.testing.assert_allclose([o.position_body.x_m, o.position_body.y_m, o.position_body.z_m],
                                   [2.0, 1.0, -3.0], atol=1e-5)  # NED of our ENU (1, 2, 3)
        assert wait_for(lambda: telemetry.flight_mode().name == "POSCTL", 5.0), telemetry.flight_mode()
        assert wait_for(lambda: abs(telemetry.battery().voltage_v - 23.0) < 0.05, 5.0), telemetry.battery()
        assert not telemetry.armed()
        action.arm()  # COMMAND_LONG 400, waits for the COMMAND_ACK
        assert wait_for(lambda: vehicle.armed and telemetry.armed(), 5.0)
    finally:
        vehicle.close()
        sdk.destroy()


def _confirmation(fc, timeout_s):
    """The part of a flight after its loop ended DISARMED: Flight._confirm_disarmed on this link."""
    import types

    from borinot_runtime.clock import MonotonicClock
    from borinot_runtime.flight import Flight, FlightConfig

    flight = types.SimpleNamespace(vehicle=types.SimpleNamespace(flight_controller=fc), errors=[],
                                   clock=MonotonicClock(spin_s=0.0), config=FlightConfig(disarm_confirm_s=timeout_s))
    return Flight._confirm_disarmed(flight), flight.errors


def test_a_flight_ends_after_the_disarm_is_acknowledged_and_reported(link):
    fc, vehicle = link
    fc.connect(3.0)
    fc.arm(True)
    assert wait_for(lambda: fc.latest_status() is not None and fc.latest_status().armed)
    fc.arm(False)  # the loop's last request; it stops at once
    confirmed, errors = _confirmation(fc, 2.0)
    assert confirmed and errors == []
    assert not fc.latest_status().armed and fc.pending_commands() == []
    assert fc.stats()["acks"]["400:accepted"] == 2


def test_a_disarm_no_one_confirms_is_an_error_of_the_flight():
    fc, vehicle = make_link()
    try:
        fc.connect(3.0)
        fc.arm(True)
        assert wait_for(lambda: fc.latest_status() is not None and fc.latest_status().armed)
        vehicle.stop.set()  # PX4 stops answering: the disarm is neither acknowledged nor reported
        vehicle.thread.join()
        fc.arm(False)
        t0 = time.monotonic()
        confirmed, errors = _confirmation(fc, 0.1)  # within the link's 4 × 0.05 s of resends
        assert not confirmed and 0.1 <= time.monotonic() - t0 < 1.0
        assert len(errors) == 1 and "did not confirm the disarm within 0.1 s" in errors[0], errors
        assert "armed=True" in errors[0] and "[400]" in errors[0], errors
    finally:
        fc.close()
        vehicle.close()
