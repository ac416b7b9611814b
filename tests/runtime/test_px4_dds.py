"""The PX4 uXRCE-DDS transport against the fake PX4, both Cyclone DDS participants on 127.0.0.1.

Message-level conversions are checked on known poses (a sign or axis mix-up fails), the link
end to end: commands arrive in order and only when allowed, thrusts survive the thrust map and
the fake's rotor curve to 1 %, motor slots are where the options put them.
"""

import os
import time

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from borinot_runtime.fakes.px4_dds_peer import FakePx4Dds  # noqa: E402
from borinot_runtime.interfaces import FlightMode  # noqa: E402
from borinot_runtime.thrust_map import default_thrust_map  # noqa: E402
from borinot_runtime.transports import px4_dds as pd  # noqa: E402
from borinot_runtime.transports import px4_types as px  # noqa: E402
from borinot_runtime.transports import sil_protocol as sp  # noqa: E402

from .peers import wait_for  # noqa: E402

YAW_90 = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])  # ours (x, y, z, w): facing north in ENU


# --- conversions on known poses ---------------------------------------------------------------


def test_odometry_of_a_robot_facing_north_converts_to_px4_yaw_zero():
    m = pd.odometry_to_px4([1.0, 2.0, 3.0], YAW_90, [1.0, 0.0, 0.0], [0.0, 0.0, 0.5], t_sample=12.5)
    assert m.pose_frame == px.VehicleOdometry.POSE_FRAME_NED
    np.testing.assert_allclose(m.position, [2.0, 1.0, -3.0])  # ENU (e, n, u) -> NED (n, e, -u)
    q = np.asarray(m.q)
    np.testing.assert_allclose(q * np.sign(q[0]), [1.0, 0.0, 0.0, 0.0], atol=1e-7)  # PX4 yaw 0 = north
    np.testing.assert_allclose(m.velocity, [1.0, 0.0, 0.0], atol=1e-7)  # forward = north
    np.testing.assert_allclose(m.angular_velocity, [0.0, 0.0, -0.5])  # yaw left (FLU +z) = FRD -z
    assert m.timestamp_sample == 12_500_000


def test_px4_odometry_rolled_right_converts_to_ours():
    # PX4: rolled 30 deg right (FRD x by +30 deg), facing north, climbing 1 m/s (NED vz = -1)
    a = np.deg2rad(30)
    m = px.VehicleOdometry(timestamp_sample=2_000_000, pose_frame=1, position=[0.0, 0.0, -1.0],
                           q=[np.cos(a / 2), np.sin(a / 2), 0.0, 0.0], velocity_frame=1, velocity=[0.0, 0.0, -1.0],
                           angular_velocity=[0.1, 0.0, 0.0])
    odo = pd.odometry_from_px4(m, 5.0)
    np.testing.assert_allclose(odo.position_m, [0.0, 0.0, 1.0])
    R = pd.frames.quat_xyzw_to_rot(odo.quaternion_xyzw)
    np.testing.assert_allclose(R[:, 0], [0.0, 1.0, 0.0], atol=1e-6)  # body forward = north = ENU +y
    np.testing.assert_allclose(R[:, 1], [-np.cos(a), 0.0, np.sin(a)], atol=1e-6)  # right wing down: left is west, up
    np.testing.assert_allclose(R @ odo.velocity_mps, [0.0, 0.0, 1.0], atol=1e-6)  # climbing in the world
    np.testing.assert_allclose(odo.angular_velocity_radps, [0.1, 0.0, 0.0])  # roll right: +x in both
    assert odo.t_sample == 2.0 and odo.t_received == 5.0


def test_body_frame_velocity_and_refused_frames():
    m = px.VehicleOdometry(pose_frame=1, q=[1.0, 0.0, 0.0, 0.0], velocity_frame=3, velocity=[1.0, 2.0, 3.0])
    np.testing.assert_allclose(pd.odometry_from_px4(m, 0.0).velocity_mps, [1.0, -2.0, -3.0])
    with pytest.raises(ValueError, match="pose_frame"):
        pd.odometry_from_px4(px.VehicleOdometry(pose_frame=2, q=[1.0, 0, 0, 0], velocity_frame=1), 0.0)
    with pytest.raises(ValueError, match="velocity_frame"):
        pd.odometry_from_px4(px.VehicleOdometry(pose_frame=1, q=[1.0, 0, 0, 0], velocity_frame=2), 0.0)


def test_round_trip_of_random_states():
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        p, v, w = rng.normal(size=(3, 3))
        back = pd.odometry_from_px4(pd.odometry_to_px4(p, q, v, w, 1.0), 0.0)
        np.testing.assert_allclose(back.position_m, p, atol=1e-6)
        np.testing.assert_allclose(back.quaternion_xyzw * np.sign(back.quaternion_xyzw @ q), q, atol=1e-6)
        np.testing.assert_allclose(back.velocity_mps, v, atol=1e-5)
        np.testing.assert_allclose(back.angular_velocity_radps, w, atol=1e-6)


def test_status_battery_and_motor_slots():
    s = pd.status_from_px4(px.VehicleStatus(arming_state=2, nav_state=14), 1.0)
    assert s.armed and s.mode is FlightMode.OFFBOARD
    assert pd.status_from_px4(px.VehicleStatus(arming_state=1, nav_state=18), 1.0).mode is FlightMode.OTHER  # land
    b = pd.battery_from_px4(px.BatteryStatus(voltage_v=0.0, current_a=-1.0, remaining=-1.0), 1.0)
    assert np.isnan(b.voltage_v) and np.isnan(b.current_a) and np.isnan(b.remaining)
    fc = pd.Px4DdsFlightController.__new__(pd.Px4DdsFlightController)  # slots only: no DDS needed
    pd.Px4Link.__init__(fc, default_thrust_map(), 3, (2, 0, 5), clock=None, input_lock=None, on_sample=None)
    control = fc.in_slots(np.array([0.1, 0.2, 0.3]), float("nan"))
    assert len(control) == 12
    assert control[2] == pytest.approx(0.1) and control[0] == pytest.approx(0.2) and control[5] == pytest.approx(0.3)
    assert all(np.isnan(control[i]) for i in (1, 3, 4, 6, 7, 8, 9, 10, 11))
    with pytest.raises(ValueError, match="distinct slots"):
        pd.Px4DdsFlightController(default_thrust_map(), 3, pd.Px4DdsOptions(motor_index=(0, 0, 1)))


# --- the link, end to end ---------------------------------------------------------------------


@pytest.fixture
def link():
    options = pd.Px4DdsOptions(domain_id=205 + os.getpid() % 20, config=pd.LOOPBACK_CONFIG,
                               motor_index=(1, 0, 2, 3, 4, 5))
    fc = pd.Px4DdsFlightController(default_thrust_map(), 6, options)
    fake = FakePx4Dds(6, options)
    try:
        assert wait_for(lambda: min(fc.matched().values()) >= 1 and min(fake.matched().values()) >= 1)
        yield fc, fake
    finally:
        fc.close()
        fake.close()


def test_commands_arrive_in_order_and_motors_only_in_offboard(link):
    fc, fake = link
    fc.send_rotor_thrusts(np.full(6, 5.0), 1.0)  # no status yet: withheld
    fake.publish(sp.StatusMsg(False, FlightMode.POSITION), time.monotonic())
    assert wait_for(lambda: fc.latest_status() is not None)
    fc.send_rotor_thrusts(np.full(6, 5.0), 1.0)  # POSITION: withheld
    fc.send_proof_of_life()
    fc.arm(True)
    fc.request_mode(FlightMode.OFFBOARD)
    got = []
    assert wait_for(lambda: got.extend(fake.poll(time.monotonic())) or len(got) >= 3)
    assert got == [sp.ProofOfLifeMsg(), sp.ArmMsg(True), sp.ModeMsg(FlightMode.OFFBOARD)]
    assert fc.stats()["sent"]["gated"] == 2 and "actuator_motors" not in fc.stats()["sent"]
    with pytest.raises(ValueError, match="cannot be requested"):
        fc.request_mode(FlightMode.OTHER)


def test_thrusts_survive_the_map_and_the_rotor_curve(link):
    fc, fake = link
    fake.publish(sp.StatusMsg(True, FlightMode.OFFBOARD), time.monotonic())
    fake.publish(sp.BatteryMsg(23.5, 12.0, 0.8), time.monotonic())
    assert wait_for(lambda: fc.latest_battery() is not None and fc.latest_status() is not None)
    assert fc.latest_battery().voltage_v == pytest.approx(23.5)
    fake.voltage_v = 23.5
    fc.send_proof_of_life()
    thrust = np.array([2.0, 4.0, 6.0, 8.0, 10.0, 12.0])
    fc.send_rotor_thrusts(thrust, 7.25)
    got = []
    assert wait_for(lambda: got.extend(fake.poll(time.monotonic())) or any(
        isinstance(m, sp.RotorThrustsMsg) for m in got))
    rotor = next(m for m in got if isinstance(m, sp.RotorThrustsMsg))
    np.testing.assert_allclose(rotor.thrust_n, thrust, rtol=0.01)  # motor_index (1, 0, ...) undone by the fake
    assert rotor.t_sample == pytest.approx(7.25)
    assert "voltage_assumed" not in fc.stats()["sent"]


def test_motors_are_ignored_without_direct_actuator(link):
    fc, fake = link
    fake.publish(sp.StatusMsg(True, FlightMode.OFFBOARD), time.monotonic())
    assert wait_for(lambda: fc.latest_status() is not None)
    fc._dds.writers["offboard_control_mode"].write(px.OffboardControlMode(body_rate=True))  # not direct_actuator
    fc.send_rotor_thrusts(np.full(6, 5.0), 1.0)
    assert wait_for(lambda: fake.poll(time.monotonic()) is not None and
                    fake.counts["actuator_motors:no_direct_actuator"] >= 1)


def test_odometry_reaches_the_slot_and_nan_is_refused(link):
    fc, fake = link
    q = np.array([0.1, -0.2, 0.3, 0.9])
    q /= np.linalg.norm(q)
    fake.publish(sp.OdometryMsg(3.0, np.array([1.0, 2.0, 3.0]), q, np.array([0.5, -0.25, 0.125]),
                                np.array([0.25, 0.5, -1.0])), 3.0)
    assert wait_for(lambda: fc.latest_odometry() is not None)
    odo = fc.latest_odometry()
    np.testing.assert_allclose(odo.position_m, [1.0, 2.0, 3.0], atol=1e-6)
    np.testing.assert_allclose(odo.quaternion_xyzw * np.sign(odo.quaternion_xyzw @ q), q, atol=1e-6)
    np.testing.assert_allclose(odo.velocity_mps, [0.5, -0.25, 0.125], atol=1e-6)
    fake.publish(sp.OdometryMsg(4.0, np.array([np.nan, 0.0, 0.0]), q, np.zeros(3), np.zeros(3)), 4.0)
    assert wait_for(lambda: fc.stats()["rejected"].get("odometry:non_finite", 0) == 1)
    assert fc.latest_odometry().t_sample == pytest.approx(3.0)


def test_a_peer_that_leaves_and_comes_back_is_heard_again(link):
    fc, fake = link
    options = fake.options
    fake.close()  # its writers' disposal reaches the transport as data-less samples
    time.sleep(0.2)
    again = FakePx4Dds(6, options)
    try:
        assert wait_for(lambda: min(again.matched().values()) >= 1)
        again.publish(sp.StatusMsg(True, FlightMode.POSITION), time.monotonic())
        assert wait_for(lambda: fc.latest_status() is not None and fc.latest_status().armed)
    finally:
        again.close()
