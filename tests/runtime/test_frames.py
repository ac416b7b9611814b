"""PX4 (NED/FRD) <-> our (z-up/FLU) frame conversions (runtime/borinot_runtime/frames.py):
known rotations worked out by hand, and the property that a body point is the same
physical point in both conventions (so a sign error in any one conversion fails)."""

import numpy as np
import pytest
from borinot_runtime import frames as fr

FRAMES = list(fr.WorldFrame)


def yaw_wxyz(angle):
    return np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])


def test_known_positions():
    p_ned = [1.0, 2.0, 3.0]  # 1 m north, 2 m east, 3 m down
    np.testing.assert_allclose(fr.position_from_ned(p_ned, "enu"), [2.0, 1.0, -3.0])
    np.testing.assert_allclose(fr.position_from_ned(p_ned, "nwu"), [1.0, -2.0, -3.0])
    for f in FRAMES:
        np.testing.assert_allclose(fr.position_to_ned(fr.position_from_ned(p_ned, f), f), p_ned)


def test_known_attitudes():
    # level, nose north: in ENU the nose (body x) points along +y, i.e. yaw +90 deg; in NWU: identity
    level_north = [1.0, 0.0, 0.0, 0.0]
    R = fr.quat_xyzw_to_rot(fr.attitude_from_ned_frd(level_north, "enu"))
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-15)  # forward = north
    np.testing.assert_allclose(R @ [0, 1, 0], [-1, 0, 0], atol=1e-15)  # left = west
    np.testing.assert_allclose(R @ [0, 0, 1], [0, 0, 1], atol=1e-15)  # up = up
    np.testing.assert_allclose(np.abs(fr.attitude_from_ned_frd(level_north, "nwu")), [0, 0, 0, 1], atol=1e-15)
    # NED yaw +90 deg (nose east, clockwise seen from above): in ENU that is identity
    np.testing.assert_allclose(np.abs(fr.attitude_from_ned_frd(yaw_wxyz(np.pi / 2), "enu")), [0, 0, 0, 1], atol=1e-15)
    # nose north, pitched up 30 deg (FRD pitch positive = nose up): the nose points north and up
    th = np.radians(30)
    pitch_up = [np.cos(th / 2), 0.0, np.sin(th / 2), 0.0]
    R = fr.quat_xyzw_to_rot(fr.attitude_from_ned_frd(pitch_up, "nwu"))
    np.testing.assert_allclose(R @ [1, 0, 0], [np.cos(th), 0, np.sin(th)], atol=1e-15)
    # rolled right 20 deg (right wing down): the body's left axis (FLU y) points up
    ph = np.radians(20)
    roll_right = [np.cos(ph / 2), np.sin(ph / 2), 0.0, 0.0]
    R = fr.quat_xyzw_to_rot(fr.attitude_from_ned_frd(roll_right, "nwu"))
    assert (R @ [0, 1, 0])[2] == pytest.approx(np.sin(ph))


def test_known_rates_and_velocities():
    # FRD yaw rate +1 rad/s turns the nose right (clockwise from above): FLU yaw rate -1
    np.testing.assert_allclose(fr.body_vector_from_frd([0.2, 0.5, 1.0]), [0.2, -0.5, -1.0])
    # flying north at 3 m/s, climbing 1 m/s, nose east: the velocity is to the body's left and up
    v_flu = fr.body_velocity_from_ned([3.0, 0.0, -1.0], yaw_wxyz(np.pi / 2))
    np.testing.assert_allclose(v_flu, [0.0, 3.0, 1.0], atol=1e-15)


@pytest.mark.parametrize("frame", FRAMES)
def test_a_body_point_is_the_same_physical_point_in_both_conventions(frame):
    rng = np.random.default_rng(7)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        p_ned, b_frd, v_ned, w_frd = (rng.normal(size=3) for _ in range(4))
        R_nf = fr.quat_wxyz_to_rot(q)
        world_point_ned = p_ned + R_nf @ b_frd
        q_ours = fr.attitude_from_ned_frd(q, frame)
        p_ours = fr.position_from_ned(p_ned, frame)
        b_flu = fr.body_vector_from_frd(b_frd)
        R_ours = fr.quat_xyzw_to_rot(q_ours)
        np.testing.assert_allclose(p_ours + R_ours @ b_flu, fr.position_from_ned(world_point_ned, frame), atol=1e-12)
        # the world velocity, through our body-frame velocity, is the same vector
        v_flu = fr.body_velocity_from_ned(v_ned, q)
        np.testing.assert_allclose(R_ours @ v_flu, fr.position_from_ned(v_ned, frame), atol=1e-12)
        # an angular velocity: the same world vector too
        np.testing.assert_allclose(R_ours @ fr.body_vector_from_frd(w_frd), fr.position_from_ned(R_nf @ w_frd, frame),
                                   atol=1e-12)
        # round trips (a quaternion and its negative are the same rotation)
        back = fr.attitude_to_ned_frd(q_ours, frame)
        assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-12
        np.testing.assert_allclose(fr.body_vector_to_frd(b_flu), b_frd)
