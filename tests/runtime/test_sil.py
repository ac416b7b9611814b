"""The SIL vehicle: wire protocol, the runtime's UDP link, the vehicle's logic, and the
vehicle as a real-time subprocess on 127.0.0.1 (each of those tests < 15 s)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from borinot_runtime.clock import MonotonicClock
from borinot_runtime.interfaces import FlightMode, JointCommand
from borinot_runtime.sim_vehicle import SimVehicle, SimVehicleOptions, default_x0, spawn_sim_vehicle
from borinot_runtime.transports import sil_protocol as sp
from borinot_runtime.transports.sil_udp import SilLink

pytestmark = pytest.mark.timeout(60)

ROOT = Path(__file__).resolve().parents[2]
G = 9.81


@pytest.fixture(scope="module")
def desc():
    from borinot_jax.dynamics.description import load_description

    return load_description("borinot")


def messages(nr: int, nj: int, rng) -> list:
    def r(n):
        return rng.normal(size=n)

    q = r(4)
    return [
        sp.OdometryMsg(12.5, r(3), q / np.linalg.norm(q), r(3), r(3)),
        sp.JointStateMsg(3.25, r(nj), r(nj), r(nj), -7, True),
        sp.StatusMsg(True, FlightMode.OFFBOARD, True),
        sp.StatusMsg(False, FlightMode.MANUAL, False),
        sp.BatteryMsg(24.1, 13.5, float("nan")),
        sp.RotorThrustsMsg(1.5, r(nr)),
        sp.JointCommandMsg(r(nj), r(nj), r(nj), r(nj), r(nj)),
        sp.ArmMsg(True),
        sp.ModeMsg(FlightMode.POSITION),
        sp.ProofOfLifeMsg(),
        sp.JointEnableMsg(False),
    ]


def assert_same(a, b) -> None:
    assert type(a) is type(b)
    for field in a.__dataclass_fields__:
        x, y = getattr(a, field), getattr(b, field)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)
        elif isinstance(x, float) and np.isnan(x):
            assert np.isnan(y)
        else:
            assert x == y, field


def resign(data: bytes) -> bytes:
    """Recompute the CRC of a (tampered) datagram."""
    import zlib

    return data[:-4] + sp.CRC.pack(zlib.crc32(data[:-4]))


# --- protocol ----------------------------------------------------------------------------


@pytest.mark.parametrize("nr,nj", [(6, 2), (4, 0), (8, 7)])
def test_every_message_round_trips_with_its_documented_size(nr, nj):
    sizes = {sp.MsgType.ODOMETRY: 112, sp.MsgType.JOINT_STATE: 16 + 24 * nj, sp.MsgType.STATUS: 4,
             sp.MsgType.BATTERY: 24, sp.MsgType.ROTOR_THRUSTS: 10 + 8 * nr, sp.MsgType.JOINT_COMMAND: 2 + 40 * nj,
             sp.MsgType.ARM: 1, sp.MsgType.MODE: 1, sp.MsgType.PROOF_OF_LIFE: 0, sp.MsgType.JOINT_ENABLE: 1}
    for seq, msg in enumerate(messages(nr, nj, np.random.default_rng(0))):
        data = sp.encode(msg, 0xFFFFFFF0 + seq, 1234.5678)
        packet = sp.decode(data, nr=nr, nj=nj)
        assert packet.seq == (0xFFFFFFF0 + seq) & 0xFFFFFFFF and packet.t_send == 1234.5678
        assert len(data) == sp.OVERHEAD + sizes[packet.type]
        assert_same(packet.msg, msg)


def test_encoder_counts_per_type_and_refuses_wrong_sizes():
    enc = sp.Encoder()
    seqs = [sp.decode(enc.encode(m, 0.0)).seq for m in (sp.ArmMsg(True), sp.ArmMsg(False), sp.ProofOfLifeMsg())]
    assert seqs == [0, 1, 0]
    with pytest.raises(ValueError):
        sp.encode(sp.OdometryMsg(0.0, np.zeros(2), np.zeros(4), np.zeros(3), np.zeros(3)), 0, 0.0)
    with pytest.raises(ValueError):
        sp.encode(sp.JointCommandMsg(np.zeros(2), np.zeros(3), np.zeros(2), np.zeros(2), np.zeros(2)), 0, 0.0)
    with pytest.raises(ValueError):
        sp.encode(sp.RotorThrustsMsg(0.0, np.zeros(sp.MAX_COUNT + 1)), 0, 0.0)


def reason(data: bytes, **counts) -> str:
    with pytest.raises(sp.ProtocolError) as e:
        sp.decode(data, **counts)
    return e.value.reason


def test_malformed_datagrams_are_refused_with_a_reason():
    good = sp.encode(sp.JointStateMsg(1.0, np.ones(2), np.ones(2), np.ones(2)), 5, 2.0)
    sp.decode(good, nj=2)
    assert {reason(good[:n]) for n in range(sp.OVERHEAD)} == {"truncated"}
    assert {reason(good[:n]) for n in range(sp.OVERHEAD, len(good))} == {"length"}
    assert reason(good + b"\0") == "length"
    assert reason(resign(b"XSIL" + good[4:])) == "magic"
    assert reason(resign(good[:4] + bytes([2]) + good[5:])) == "version"
    assert reason(resign(good[:5] + bytes([0x7F]) + good[6:])) == "type"
    for i in (8, 12, 30, len(good) - 1):  # a flipped bit in seq, t_send, payload, crc
        assert reason(good[:i] + bytes([good[i] ^ 0x10]) + good[i + 1 :]) == "crc"
    assert reason(good, nj=3) == "count"  # a vehicle with other joints
    payload_at = sp.HEADER.size
    three = resign(good[:payload_at] + (3).to_bytes(2, "little") + good[payload_at + 2 :])
    assert reason(three) == "size"  # the count says 3, the payload holds 2
    big = resign(good[:payload_at] + (sp.MAX_COUNT + 1).to_bytes(2, "little") + good[payload_at + 2 :])
    assert reason(big) == "count"
    arm = sp.encode(sp.ArmMsg(True), 0, 0.0)
    assert reason(resign(arm[:payload_at] + bytes([2]) + arm[payload_at + 1 :])) == "value"
    mode = sp.encode(sp.ModeMsg(FlightMode.MANUAL), 0, 0.0)
    assert reason(resign(mode[:payload_at] + bytes([9]) + mode[payload_at + 1 :])) == "value"


def test_sequence_tracker_counts_gaps_and_refuses_old_packets():
    s = sp.SequenceTracker()
    odo, arm = sp.MsgType.ODOMETRY, sp.MsgType.ARM
    assert [s.accept(odo, n) for n in (0, 1, 4, 4, 3, 5)] == [True, True, True, False, False, True]
    assert s.accept(arm, 100)  # its own counter
    assert (s.lost, s.stale) == (2, 2)
    assert s.accept(odo, 0xFFFFFFFF) is False and s.accept(odo, 5000)  # late, then a jump ahead
    assert s.accept(odo, 0) and s.restarts == 1  # far back: a restarted sender


# --- the runtime's link, against a raw socket --------------------------------------------


def wait_for(pred, timeout_s: float, period_s: float = 0.005):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if value := pred():
            return value
        time.sleep(period_s)
    return pred()


def odometry(p=(0.0, 0.0, 1.0)):
    return sp.OdometryMsg(time.monotonic(), np.asarray(p, float), np.array([0, 0, 0, 1.0]), np.zeros(3), np.zeros(3))


def test_link_decodes_counts_rejections_and_sends():
    fake = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fake.bind(("127.0.0.1", 0))
    fake.settimeout(2.0)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    enc = sp.Encoder()
    link = SilLink(6, 2, vehicle_port=fake.getsockname()[1], clock=MonotonicClock())
    fc, joints = link.flight_controller(), link.joint_driver()
    try:
        to = ("127.0.0.1", link.port)
        t0 = time.monotonic()
        fake.sendto(enc.encode(odometry((1.0, 2.0, 3.0)), 0.0), to)
        nan = sp.OdometryMsg(0.0, np.full(3, np.nan), np.array([0, 0, 0, 1.0]), np.zeros(3), np.zeros(3))
        good_js = enc.encode(sp.JointStateMsg(0.0, np.ones(2), np.zeros(2), np.zeros(2), 0, True), 0.0)
        for data in (b"junk", sp.encode(odometry(), 0, 0.0)[:-1], enc.encode(nan, 0.0),  # truncated-ish, NaN
                     enc.encode(sp.JointStateMsg(0.0, np.ones(3), np.ones(3), np.ones(3)), 0.0),  # wrong nj
                     enc.encode(sp.ArmMsg(True), 0.0), good_js, good_js):  # a command type; a duplicate
            fake.sendto(data, to)
        other.sendto(enc.encode(odometry(), 0.0), to)  # not the vehicle
        rejected = {"length": 1, "truncated": 1, "non_finite": 1, "count": 1, "direction": 1, "stale": 1, "peer": 1}
        assert wait_for(lambda: link.stats()["rejected"] == rejected, 2.0), link.stats()
        odo = fc.latest_odometry()
        np.testing.assert_array_equal(odo.position_m, [1.0, 2.0, 3.0])
        assert t0 <= odo.t_received <= time.monotonic() and fc.odometry.rejected == 1
        assert joints.latest().position_rad.tolist() == [1.0, 1.0] and joints.enabled_reported
        fake.sendto(enc.encode(sp.StatusMsg(True, FlightMode.OFFBOARD, True), 0.0), to)
        assert wait_for(lambda: fc.latest_status(), 2.0).mode == FlightMode.OFFBOARD and link.failsafe_reported

        fc.send_rotor_thrusts(np.arange(6.0), 7.0)
        joints.send(JointCommand.damping(2, 0.5))
        fc.arm(True)
        got = [sp.decode(fake.recv(1024), nr=6, nj=2).msg for _ in range(3)]
        assert got[0].thrust_n.tolist() == list(range(6)) and got[0].t_sample == 7.0
        assert got[1].kd.tolist() == [0.5, 0.5] and got[2] == sp.ArmMsg(True)
        with pytest.raises(ValueError):
            fc.send_rotor_thrusts(np.zeros(4), 0.0)
    finally:
        fc.close()
        assert not link.closed  # the joint side still holds it
        joints.close()
        fake.close()
        other.close()
    assert link.closed and not link._thread.is_alive()


def test_link_learns_the_vehicle_port_and_drops_sends_before():
    fake = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fake.bind(("127.0.0.1", 0))
    fake.settimeout(2.0)
    with SilLink(6, 2) as link:
        link.flight_controller().send_proof_of_life()
        assert link.stats()["sent"] == {"no_peer": 1}
        fake.sendto(sp.encode(odometry(), 0, 0.0), ("127.0.0.1", link.port))
        assert wait_for(lambda: link.vehicle_port, 2.0) == fake.getsockname()[1]
        link.flight_controller().request_mode(FlightMode.POSITION)
        assert sp.decode(fake.recv(1024)).msg == sp.ModeMsg(FlightMode.POSITION)
    fake.close()


# --- the vehicle's logic, stepped by hand --------------------------------------------------


def run(vehicle: SimVehicle, t0: float, duration_s: float) -> float:
    n = int(round(duration_s / vehicle.dt))
    for k in range(n):
        t = t0 + k * vehicle.dt
        vehicle.tick(t, t)
    return t0 + n * vehicle.dt


def test_vehicle_modes_failsafe_stand_and_ground(desc):
    x0 = default_x0(desc)
    v = SimVehicle(desc, x0, SimVehicleOptions(offboard_loss_timeout_s=0.2))
    t = run(v, 0.0, 0.3)  # on the stand: the base stays at x0
    np.testing.assert_array_equal(v.plant.state()[:7], x0[:7])
    v.handle(sp.ModeMsg(FlightMode.OFFBOARD), t)
    assert v.mode == FlightMode.POSITION and v.counts["offboard_refused"] == 1  # no proof of life yet
    v.handle(sp.ArmMsg(True), t)
    t = run(v, t, 1.0)  # position mode holds
    assert np.linalg.norm(v.plant.state()[:3] - x0[:3]) < 0.01
    v.handle(sp.ProofOfLifeMsg(), t)
    v.handle(sp.RotorThrustsMsg(t, desc.hover_controls(v.plant.state())[:6]), t)
    v.handle(sp.ModeMsg(FlightMode.OFFBOARD), t)
    assert v.mode == FlightMode.OFFBOARD
    t = run(v, t, 0.3)  # no proof of life for 0.2 s: back to position, flagged
    assert (v.mode, v.failsafe, v.counts["offboard_loss"]) == (FlightMode.POSITION, True, 1)
    v.handle(sp.ArmMsg(False), t)
    t = run(v, t, 0.3)
    assert v.plant.state()[2] < 0.7  # disarmed: it falls...
    t = run(v, t, 0.7)
    x = v.plant.state()
    assert x[2] == 0.0 and np.all(x[9:15] == 0.0)  # ...and lands on the ground (z = 0), at rest


def test_vehicle_joint_driver_pd_and_command_timeout(desc):
    v = SimVehicle(desc, default_x0(desc), SimVehicleOptions(joint_command_timeout_s=0.05))
    v.handle(sp.JointCommandMsg(np.zeros(2), np.full(2, 0.3), np.zeros(2), np.full(2, 10.0), np.full(2, 0.3)), 0.0)
    t = run(v, 0.0, 0.2)
    np.testing.assert_allclose(v.plant.state()[7:9], 0.0, atol=1e-9)  # disabled: commands ignored, no torque
    v.handle(sp.JointEnableMsg(True), t)
    v.handle(sp.JointCommandMsg(np.zeros(2), np.array([0.3, -0.3]), np.zeros(2), np.full(2, 10.0), np.full(2, 0.3)), t)
    for _ in range(20):  # commands at 100 Hz
        t = run(v, t, 0.01)
        v.handle(v.joint_cmd, t)
    np.testing.assert_allclose(v.plant.state()[7:9], [0.3, -0.3], atol=0.02)
    t = run(v, t, 0.1)  # the commands stopped: limp after 50 ms
    assert v.joint_cmd is None and np.all(v.u[6:] == 0.0) and v.counts["joint_command_loss"] == 1


def test_vehicle_faults_in_the_published_odometry(desc):
    opts = SimVehicleOptions(odometry_dropouts=((0.1, 0.05),), nan_odometry_at_s=(0.2,),
                             wild_odometry_at_s=((0.3, 5.0, 0.0, 0.0),))
    v = SimVehicle(desc, default_x0(desc), opts)
    times, xs = [], []
    for k in range(400):
        t = k * v.dt
        for m in v.tick(t, t):
            if isinstance(m, sp.OdometryMsg):
                times.append(t)
                xs.append(m.position_m[0])
    times, xs = np.array(times), np.array(xs)
    assert 0.05 < np.max(np.diff(times)) < 0.06  # the 50 ms dropout (+ one period)
    assert np.sum(np.isnan(xs)) == 1 and times[np.isnan(xs)][0] == pytest.approx(0.2)
    assert np.sum(xs == 5.0) == 1 and times[xs == 5.0][0] == pytest.approx(0.3)


def test_fault_times_can_count_from_the_first_arming(desc):
    """``fault_time_origin="armed"``: no fault before the arming, then at arming + t."""
    opts = SimVehicleOptions(nan_odometry_at_s=(0.1,), fault_time_origin="armed")
    v = SimVehicle(desc, default_x0(desc), opts)
    nan_times = []
    for k in range(600):
        t = k * v.dt
        if k == 300:
            v.handle(sp.ArmMsg(True), t)
        nan_times += [t for m in v.tick(t, t) if isinstance(m, sp.OdometryMsg) and not m.is_finite()]
    assert nan_times == [pytest.approx(0.4)]
    with pytest.raises(ValueError, match="fault_time_origin"):
        SimVehicleOptions(fault_time_origin="takeoff")


def test_sim_vehicle_imports_no_jax():
    code = ("import sys; import borinot_runtime.sim_vehicle, borinot_runtime.transports.sil_udp; "
            "from borinot_jax.dynamics.description import load_description; load_description('borinot'); "
            "assert not [m for m in sys.modules if m.split('.')[0] in ('jax', 'jaxlib')], 'jax imported'")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "runtime"), str(ROOT)]))
    subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=60)


def test_options_survive_json():
    from borinot_jax.sim.plant import Disturbance, PlantOptions

    o = SimVehicleOptions(plant=PlantOptions(mass_scale=1.05, disturbances=(Disturbance(1.0, 0.5, (1.0, 0, 0)),),
                                             noise_std={"position_m": 0.01}),
                          wild_odometry_at_s=((1.0, 1.0, 2.0, 3.0),), nan_odometry_at_s=(2.0,), ground_z_m=None)
    assert SimVehicleOptions.from_json(o.to_json()) == o


# --- the vehicle process on 127.0.0.1 ------------------------------------------------------


@pytest.fixture
def link():
    with SilLink(6, 2, clock=MonotonicClock()) as link:
        yield link


@pytest.fixture
def vehicle_factory(link):
    handles = []

    def spawn(options=None, x0=None):
        h = spawn_sim_vehicle("borinot", x0, options or SimVehicleOptions(), runtime_port=link.port)
        handles.append(h)
        link.set_vehicle_port(h.vehicle_port)
        assert wait_for(link.odometry.get, 5.0), "no odometry from the vehicle"
        return h

    yield spawn
    for h in handles:
        h.stop(timeout_s=5.0)


def counts_over(link: SilLink, duration_s: float) -> dict:
    before = link.stats()["received"]
    time.sleep(duration_s)
    after = link.stats()["received"]
    return {k: (after[k] - before.get(k, 0)) / duration_s for k in after}


def test_vehicle_streams_at_its_rates_and_reports_timing(link, vehicle_factory):
    vehicle = vehicle_factory()
    rates = counts_over(link, 1.0)
    assert 250 * 0.7 < rates["ODOMETRY"] < 250 * 1.3, rates
    assert 1000 * 0.7 < rates["JOINT_STATE"] < 1000 * 1.3, rates
    assert 5 <= rates["STATUS"] <= 15, rates
    odo = link.odometry.get()
    np.testing.assert_array_equal(odo.position_m, [0.0, 0.0, 1.0])  # on the stand at x0
    assert 0.0 <= odo.t_received - odo.t_sample < 0.05  # one clock on one host
    status = link.status.get()
    assert (status.armed, status.mode) == (False, FlightMode.POSITION)
    joints = link.joint_driver()
    joints.enable()
    cmd = JointCommand(np.zeros(2), np.array([0.3, -0.3]), np.zeros(2), np.full(2, 10.0), np.full(2, 0.3))
    assert wait_for(lambda: joints.enabled_reported, 2.0)
    for _ in range(50):
        joints.send(cmd)
        time.sleep(0.01)
    np.testing.assert_allclose(joints.latest().position_rad, [0.3, -0.3], atol=0.03)
    stats = vehicle.stop()
    assert stats["exit"] == "stopped" and stats["ticks"] > 1000 and not vehicle.alive()
    assert {"p50", "p99", "max"} <= set(stats["lateness_us"]) and stats["received"]["JointCommandMsg"] >= 40
    assert stats["rejected"] == {} and link.stats()["rejected"] == {}


def test_offboard_hover_holds_then_disarmed_it_falls_to_the_ground(desc, link, vehicle_factory):
    x0 = default_x0(desc)
    u = desc.hover_controls(x0)
    thrust, tau = u[:6], u[6:]
    import pinocchio as pin

    mass = pin.computeTotalMass(desc.pin_model)
    # Symmetric rotors (6 at 60 deg, radius 0.185 m): the mean is m g / nr; the COM sits ~6 mm
    # off the rotor centre, so equal thrusts would tilt it: the min-norm hover differs per rotor.
    assert np.mean(thrust) == pytest.approx(mass * G / 6, rel=1e-3)
    assert np.ptp(thrust) > 0.3
    vehicle_factory(x0=x0)
    fc, joints = link.flight_controller(), link.joint_driver()
    hold = JointCommand(tau, x0[7:9], np.zeros(2), np.full(2, 5.0), np.full(2, 0.2))
    joints.enable()
    joints.send(hold)
    fc.send_proof_of_life()
    fc.send_rotor_thrusts(thrust, time.monotonic())
    fc.request_mode(FlightMode.OFFBOARD)
    # the first status may not have arrived yet (seen under CI load): wait for it too
    assert wait_for(lambda: fc.latest_status() is not None and fc.latest_status().mode == FlightMode.OFFBOARD, 2.0)
    fc.arm(True)
    assert wait_for(lambda: fc.latest_status().armed, 2.0)
    t_end = time.monotonic() + 1.0
    k = 0
    while time.monotonic() < t_end:  # 100 Hz thrusts, 10 Hz proof of life
        fc.send_rotor_thrusts(thrust, time.monotonic())
        joints.send(hold)
        if k % 10 == 0:
            fc.send_proof_of_life()
        k += 1
        time.sleep(0.01)
    odo = fc.latest_odometry()
    assert np.linalg.norm(odo.position_m - x0[:3]) < 0.03, odo.position_m
    assert np.linalg.norm(odo.velocity_mps) < 0.05 and np.linalg.norm(odo.quaternion_xyzw[:3]) < 0.02
    fc.arm(False)
    assert wait_for(lambda: not fc.latest_status().armed, 2.0)
    assert wait_for(lambda: fc.latest_odometry().position_m[2] < 0.5, 2.0)  # falls...
    assert wait_for(lambda: fc.latest_odometry().position_m[2] == 0.0, 2.0)  # ...to the ground
    time.sleep(0.2)
    odo = fc.latest_odometry()
    assert odo.position_m[2] == 0.0 and np.all(odo.velocity_mps == 0.0)  # and stays there


def test_a_killed_vehicle_shows_as_growing_odometry_age(link, vehicle_factory):
    vehicle = vehicle_factory()
    clock = link.clock
    assert clock.now() - link.odometry.get().t_received < 0.05
    vehicle.kill()
    time.sleep(0.3)
    assert clock.now() - link.odometry.get().t_received > 0.25
    assert vehicle.stop() is None  # SIGKILL: no statistics


def test_injected_nan_and_wild_odometry_and_a_dropout_arrive_as_such(link, vehicle_factory):
    received = []

    def record(packet, data, t):
        if packet.type == sp.MsgType.ODOMETRY:
            received.append((t, packet.msg))

    link.on_packet = record
    vehicle_factory(SimVehicleOptions(nan_odometry_at_s=(0.8,), wild_odometry_at_s=((1.0, 3.0, 0.0, 0.0),),
                                      odometry_dropouts=((1.2, 0.2),)))
    assert wait_for(lambda: link.odometry.rejected == 1, 3.0)
    time.sleep(1.0)
    assert link.stats()["rejected"] == {"non_finite": 1} and link.odometry.rejected == 1
    t = np.array([t for t, _ in received])
    x = np.array([m.position_m[0] for _, m in received])
    assert np.sum(np.isnan(x)) == 1 and np.sum(x == 3.0) == 1  # flagged by the link, counted, not put
    assert np.max(np.diff(t)) > 0.15  # the dropout
    assert link.odometry.get().is_finite()


def test_the_vehicle_exits_when_its_parent_dies(tmp_path):
    script = textwrap.dedent(f"""
        import sys, time
        sys.path[:0] = [{str(ROOT / "runtime")!r}, {str(ROOT)!r}]
        from borinot_runtime.sim_vehicle import spawn_sim_vehicle
        h = spawn_sim_vehicle("borinot", runtime_port=9, ready_timeout_s=30.0)
        print(h.pid, flush=True)
        time.sleep(60)
    """)
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        pid = int(parent.stdout.readline())
        assert _running(pid)
        parent.kill()
        parent.wait(timeout=5)
        assert wait_for(lambda: not _running(pid), 3.0, 0.02), "the orphaned vehicle kept running"
    finally:
        if parent.poll() is None:
            parent.kill()
        if "pid" in locals() and _running(pid):
            os.kill(pid, 9)


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")
