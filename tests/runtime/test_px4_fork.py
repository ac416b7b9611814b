"""The Borinot PX4 fork's microRTPS link: CRC, frames, Micro-CDR layouts from the pinned .msg
text, and the transport against the fake fork (UDP on 127.0.0.1)."""

import struct

import numpy as np
import pytest
from borinot_runtime.fakes.px4_fork_peer import FakePx4Fork
from borinot_runtime.interfaces import FlightMode
from borinot_runtime.thrust_map import default_thrust_map
from borinot_runtime.transports import px4_fork as pf
from borinot_runtime.transports import sil_protocol as sp

from .peers import YAW_90, MiniVehicle, wait_for

pytestmark = pytest.mark.timeout(120)


def test_crc_is_crc16_arc():
    assert pf.crc16(b"123456789") == 0xBB3D  # the catalogued check value of CRC-16/ARC
    assert pf.crc16(b"") == 0


def test_micro_cdr_layouts_by_hand():
    """Offsets worked out by hand from the .msg text and CDR alignment (each primitive aligned
    to its size from the payload start)."""
    assert [(f.name, o) for f, o in pf._layout("actuator_direct_control")] == [
        ("timestamp", 0), ("noutputs", 8), ("output", 12)]
    assert pf.payload_size("actuator_direct_control") == 12 + 16 * 4
    cmd = dict(pf._layout("vehicle_command"))
    offsets = {f.name: o for f, o in cmd.items()}
    assert offsets == {"timestamp": 0, "param1": 8, "param2": 12, "param3": 16, "param4": 20, "param5": 24,
                       "param6": 32, "param7": 40, "command": 44, "target_system": 48, "target_component": 49,
                       "source_system": 50, "source_component": 51, "confirmation": 52, "from_external": 53}
    att = {f.name: o for f, o in pf._layout("vehicle_attitude")}
    assert att == {"timestamp": 0, "timestamp_sample": 8, "q": 16, "delta_q_reset": 32, "quat_reset_counter": 48}
    lpos = {f.name: o for f, o in pf._layout("vehicle_local_position")}
    assert lpos["x"] == 20 and lpos["delta_xy"] == 32 and lpos["xy_reset_counter"] == 40 and lpos["delta_z"] == 44
    assert lpos["ref_timestamp"] == 112 and lpos["ref_lat"] == 120  # uint64 after two bools: 8-aligned


def test_encode_decode_round_trip_and_bytes():
    values = {"timestamp": 123456789, "noutputs": 16, "output": [0.5 * i / 15 - 0.25 for i in range(16)]}
    payload = pf.ucdr_encode("actuator_direct_control", values)
    assert payload[:8] == struct.pack("<Q", 123456789) and payload[8:12] == struct.pack("<I", 16)
    back = pf.ucdr_decode("actuator_direct_control", payload)
    assert back["timestamp"] == 123456789 and np.allclose(back["output"], values["output"])
    with pytest.raises(ValueError, match="needs 76"):
        pf.ucdr_decode("actuator_direct_control", payload[:-1])


def test_frames_survive_garbage_split_datagrams_bad_crc_and_echoes():
    a = pf.encode_frame(9, 2, 7, b"\x01\x02\x03")
    b = pf.encode_frame(6, 1, 8, bytes(22))
    assert a[:3] == b">>>" and a[3:6] == bytes([9, 2, 7]) and a[6:8] == b"\x00\x03"
    assert a[8:10] == pf.crc16(b"\x01\x02\x03").to_bytes(2, "big")
    parser = pf.FrameParser(own_sys_id=2)
    bad = bytearray(b)
    bad[-1] ^= 0xFF
    got = parser.feed(b"noise>" + a + bytes(bad) + b[:5]) + parser.feed(b[5:])
    assert [(t, s, q) for t, s, q, _ in got] == [(6, 1, 8)]  # a: our own id; bad: CRC; b: split in two
    assert parser.counts["own"] == 1 and parser.counts["crc"] == 1 and parser.counts["garbage"] >= 6


def test_topic_ids_file_is_checked(tmp_path):
    ids = pf.load_topic_ids()
    assert ids["actuator_direct_control"] == 9 and ids["vehicle_control_mode"] == 6 and ids["battery_status"] == 13
    p = tmp_path / "t.yaml"
    p.write_text("format: borinot-px4-fork-topics/1\ntopics: {a: 1, b: 1}\n")
    with pytest.raises(ValueError, match="distinct"):
        pf.load_topic_ids(p)
    p.write_text("topics: {a: 1}\n")
    with pytest.raises(ValueError, match="format"):
        pf.load_topic_ids(p)


@pytest.fixture
def link():
    fc = pf.Px4ForkFlightController(default_thrust_map(), 6, pf.Px4ForkOptions(bind=("127.0.0.1", 0),
                                                                                motor_index=(0, 1, 2, 3, 5, 4)))
    fake = FakePx4Fork(6, ("127.0.0.1", fc.port), motor_index=(0, 1, 2, 3, 5, 4))
    fc.set_pixhawk(("127.0.0.1", fake.port))
    vehicle = MiniVehicle(fake)
    try:
        yield fc, vehicle
    finally:
        fc.close()
        vehicle.close()


def test_state_arrives_in_our_frames(link):
    fc, vehicle = link
    assert fc.wait_for_px4(3.0)
    assert wait_for(lambda: fc.latest_odometry() is not None and fc.latest_battery() is not None)
    odo = fc.latest_odometry()
    np.testing.assert_allclose(odo.position_m, [1.0, 2.0, 3.0], atol=1e-6)
    np.testing.assert_allclose(odo.quaternion_xyzw * np.sign(odo.quaternion_xyzw[3]), YAW_90, atol=1e-6)
    s = fc.latest_status()
    assert not s.armed and s.mode is FlightMode.POSITION
    assert fc.latest_battery().voltage_v == pytest.approx(23.0)


def test_motorctl_arming_and_motor_commands(link):
    fc, vehicle = link
    assert fc.wait_for_px4(3.0)
    fc.send_rotor_thrusts(np.full(6, 5.0), 1.0)  # POSCTL: withheld
    assert fc.stats()["sent"]["gated"] == 1
    fc.arm(True)
    fc.request_mode(FlightMode.OFFBOARD)  # = MOTORCTL (10)
    assert wait_for(lambda: fc.latest_status().armed and fc.latest_status().mode is FlightMode.OFFBOARD)
    assert wait_for(lambda: fc.latest_battery() is not None)
    thrust = np.array([2.0, 4.0, 6.0, 8.0, 10.0, 12.0])
    fc.send_rotor_thrusts(thrust, 3.0)
    assert wait_for(lambda: any(isinstance(m, sp.RotorThrustsMsg) for m in vehicle.got))
    rotor = next(m for m in vehicle.got if isinstance(m, sp.RotorThrustsMsg))
    # the fake's rotor curve is at the battery it reports (23 V): the transport's map used that voltage
    np.testing.assert_allclose(rotor.thrust_n, thrust, rtol=0.01)
    fc.request_mode(FlightMode.POSITION)
    assert wait_for(lambda: fc.latest_status().mode is FlightMode.POSITION)
    with pytest.raises(ValueError, match="cannot be requested"):
        fc.request_mode(FlightMode.OTHER)
