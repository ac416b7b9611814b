"""The runtime end to end: the flight loop, MPC worker and supervisor flying the simulated
vehicle (a separate MuJoCo process) through real UDP sockets, and the faults of issue 12,
each injected for real (a dead MPC thread, a silent or dead vehicle, NaN / wild odometry,
commands beyond their bounds, SIGINT)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

pytestmark = pytest.mark.timeout(300)


@pytest.fixture(scope="module")
def hover_flight():
    """The bundled 'hover' mission solved offline and its Rail MPC compiled (once)."""
    from borinot_runtime.fly import plan_from_mission

    from borinot_jax import mpc as bm
    from borinot_jax.dynamics import hover_controls
    from borinot_jax.missions import load_mission

    spec = load_mission("hover")
    plan = plan_from_mission(spec, None, lambda m: None)
    assert not isinstance(plan, int)
    ctrl = bm.rail_mpc(plan.model, plan.xs, plan.us, plan.dt, np.asarray(hover_controls(plan.model, plan.xs[0])))
    ctrl.compile(plan.xs[0])
    return plan, ctrl


def relaxed_watchdogs(**limits):
    """Watchdog limits far above this shared machine's scheduling noise (a test of something
    else must not fail on a 30 ms stall while another pytest worker compiles on the other
    core); ``limits`` keep some of them as a test needs. The limits themselves are tested in
    test_supervisor.py."""
    from borinot_runtime.supervisor import WatchdogConfig

    return WatchdogConfig(**{"plan_max_age_s": 0.2, "odometry_max_age_s": 0.2, "joint_max_age_s": 0.2,
                             "overrun_limit": 80, **limits})


def fly(hover_flight, tmp_path, relaxed: bool = False, **kw):
    """Fly the hover mission. ``relaxed``: :func:`relaxed_watchdogs`; the tests of faults keep
    the defaults."""
    from borinot_runtime.flight import FlightConfig
    from borinot_runtime.fly import fly_sim

    plan, ctrl = hover_flight
    kw.setdefault("log_path", tmp_path / "flight.mcap")
    if relaxed:
        kw["flight_config"] = FlightConfig(watchdogs=relaxed_watchdogs())
    return fly_sim(plan, mpc=ctrl, progress=lambda m: None, **kw)


def events(summary):
    return summary["supervisor"]["events"]


@pytest.fixture(scope="module")
def flown(hover_flight, tmp_path_factory):
    """One clean flight of the hover mission, with its log."""
    return fly(hover_flight, tmp_path_factory.mktemp("flight"), relaxed=True)


def test_hover_mission_flies_lands_and_disarms(hover_flight, flown):
    from borinot_runtime.log import read_log

    s = flown
    assert s["final_state"] == "disarmed", (s["last_events"], s["error"], s["supervisor"])
    assert s["mpc_ticks"] > 100 and s["pos_rms_m"] < 0.05, (s["mpc_ticks"], s["pos_rms_m"])
    log = read_log(s["log"])
    assert not log.truncated
    for topic in ("/odometry", "/joint_state", "/mpc/plan", "/commands/rotors", "/commands/joints", "/supervisor",
                  "/meta"):
        assert log.count(topic) > 0, topic
    thrusts = np.array([r["thrust_n"] for _, r in log.topic("/commands/rotors")])
    lb, ub = np.asarray(hover_flight[0].model.u_lb), np.asarray(hover_flight[0].model.u_ub)
    assert np.all(thrusts >= lb[:6] - 1e-9) and np.all(thrusts <= ub[:6] + 1e-9)


def test_replay_reproduces_the_flight_and_a_changed_controller_does_not(flown):
    """`borinot replay`: the recorded datagrams, MPC inputs and tick times through the same code
    give the recorded commands and plans exactly; the PD tracking feedback instead of Riccati
    gives other commands (the check can fail)."""
    from borinot_runtime.replay import replay_log

    same = replay_log(flown["log"], progress=lambda m: None)
    assert same.ok, same.as_dict()
    assert same.rotor_commands > 1000 and same.plans > 100
    assert same.max_thrust_deviation_n == 0.0 and same.max_plan_control_deviation == 0.0
    other = replay_log(flown["log"], tracking="pd", progress=lambda m: None)
    assert not other.ok and other.max_thrust_deviation_n > 1e-3


def test_killed_mpc_worker_falls_back_to_hover_and_keeps_flying(hover_flight, tmp_path):
    """The MPC thread dies mid-mission: the plan goes stale, the supervisor falls back to the
    hold LQR within the plan-age limit plus one tracking period, and the vehicle hovers and lands."""

    def kill_mpc(flight, vehicle):
        while flight.supervisor.state.value != "mission":
            time.sleep(0.01)
        time.sleep(0.5)
        flight.worker.inject_failure()

    s = fly(hover_flight, tmp_path, relaxed=True, fault=kill_mpc)  # the plan goes stale for good: it trips
    ev = events(s)
    assert ev["plan_stale"] >= 1 and s["supervisor"]["fallbacks"].get("mission->hover") == 1, s["last_events"]
    assert "injected MPC worker failure" in (s["error"] or "")
    assert s["final_state"] in ("disarmed", "safe")
    assert s["vehicle"] is not None and s["vehicle"]["exit"] == "stopped"  # the vehicle flew on to the end


def test_odometry_silence_of_100_ms_takes_the_safe_action(hover_flight, tmp_path):
    """The fault times count from the arming (the take-off hold is 1 s, then the mission)."""
    from borinot_runtime.sim_vehicle_model import SimVehicleOptions

    options = SimVehicleOptions(ground_z_m=-0.5, odometry_dropouts=((2.0, 0.1),), fault_time_origin="armed")
    s = fly(hover_flight, tmp_path, vehicle_options=options)
    assert events(s)["odometry_stale"] >= 1
    assert s["final_state"] == "safe"


def test_nan_and_wild_odometry_samples_are_rejected_and_counted(hover_flight, tmp_path):
    """The gate judges the latest sample the 400 Hz loop reads, so a single wild sample that the
    next one supersedes during a stall of this shared VM is never seen (twice in CI): the wild
    offset (30 m: far beyond 0.05 m + 10 m/s x dt) lasts 40 ms of samples here."""
    from borinot_runtime.sim_vehicle_model import SimVehicleOptions

    wild = tuple((2.0 + 0.004 * k, 30.0, 0.0, 0.0) for k in range(10))  # 10 samples at 250 Hz
    options = SimVehicleOptions(ground_z_m=-0.5, nan_odometry_at_s=(1.5,), wild_odometry_at_s=wild,
                                fault_time_origin="armed")
    s = fly(hover_flight, tmp_path, relaxed=True, vehicle_options=options)
    assert s["link"]["rejected"].get("non_finite", 0) >= 1 or s["odometry"]["non_finite"] >= 1, s["link"]
    assert s["odometry"]["position_jump"] >= 1, (s["odometry"], s["vehicle"])
    assert s["final_state"] == "disarmed", s["supervisor"]  # one bad sample is not a fault


def test_commands_beyond_the_bounds_are_clamped(hover_flight, tmp_path, monkeypatch):
    """A plan whose controls leave the bounds (a broken solver): every command sent is clamped,
    and the supervisor counts the out-of-range commands and falls back."""
    from borinot_runtime import plan as plan_module
    from borinot_runtime.log import read_log

    original = plan_module.Tracker.__call__

    def wild(self, plan, x, t):
        return original(self, plan, x, t) * 0.0 + 100.0  # far above every bound

    monkeypatch.setattr(plan_module.Tracker, "__call__", wild)
    s = fly(hover_flight, tmp_path, relaxed=True)
    assert s["supervisor"]["events"]["command_out_of_range"] >= 1
    assert s["supervisor"]["fallbacks"].get("mission->hover") == 1, s["last_events"]
    thrusts = np.array([r["thrust_n"] for _, r in read_log(s["log"]).topic("/commands/rotors")])
    ub = np.asarray(hover_flight[0].model.u_ub)[:6]
    assert np.all(thrusts <= ub + 1e-9)


def test_dead_vehicle_is_noticed_within_the_odometry_timeout(hover_flight, tmp_path):
    """Timed by the flight log's stamps (the runtime clock), not by a polling thread:
    the flight ends at SAFE, possibly before such a thread runs again (seen in CI).

    The vehicle is killed once the mission has started. With the robot's 25 ms odometry limit
    on a VM shared with another test worker, a flight ended in the safe action before its
    mission started (a scheduling stall of 25-30 ms during take-off; seen in CI, once in both
    attempts of one run). So this flight isolates the odometry watchdog: its limit is 60 ms
    (the default's own value is tested in test_supervisor.py) and the other watchdogs are
    relaxed (:func:`relaxed_watchdogs`). An attempt that still ends before the mission tests
    nothing about a dead vehicle: it is reported and flown again, at most three times."""
    import dataclasses

    from borinot_runtime.fly import sim_flight_config
    from borinot_runtime.log import read_log

    limit_s = 0.060
    config = dataclasses.replace(sim_flight_config(), watchdogs=relaxed_watchdogs(odometry_max_age_s=limit_s))
    voided = []
    for attempt in range(3):
        seen = {}
        killed = threading.Event()
        done = threading.Event()

        def kill_vehicle(flight, vehicle, seen=seen, killed=killed, done=done):
            while flight.supervisor.state.value != "mission":
                if done.is_set():
                    return
                time.sleep(0.01)
            seen["t"] = flight.clock.now()
            vehicle.kill()
            killed.set()

        s = fly(hover_flight, tmp_path, log_path=tmp_path / f"flight{attempt}.mcap", fault=kill_vehicle,
                flight_config=config)
        done.set()
        if killed.wait(5.0):
            break
        voided.append((s["final_state"], s["last_events"]))
        print(f"attempt {attempt}: the flight ended ({s['final_state']}) before its mission started: "
              f"{s['last_events']}")
    assert killed.is_set(), voided
    assert s["final_state"] == "safe" and events(s)["odometry_stale"] >= 1
    stale = [t for t, r in read_log(s["log"]).topic("/supervisor")
             if t >= seen["t"] and any(e.startswith("odometry_stale") for e in r["events"])]
    assert stale, s["last_events"]
    assert stale[0] - seen["t"] < limit_s + 0.05  # the timeout, plus the last sample's age and slack


def test_sigint_lands_disarms_and_leaves_a_readable_log(tmp_path):
    """Ctrl-C on `borinot fly`: the vehicle lands and disarms, exit 130, the log is complete.

    The signal is sent once the mission has started. This runs the real command line with
    the robot's watchdogs on a VM shared with another test worker, so a flight can end in
    the safe action before the mission starts (a scheduling stall of the runtime there; seen
    once in CI). Such an attempt tests nothing about Ctrl-C: it is reported and the flight is
    flown once more. A second attempt that ends early fails the test.
    """
    from borinot_runtime.log import read_log

    log = tmp_path / "run.mcap"
    env = dict(os.environ, BORINOT_CACHE_DIR=str(tmp_path.parent / "cache"))
    command = [sys.executable, "-m", "borinot_jax.cli", "fly", "hover", "--sim", "--log", str(log), "--json",
               "--view", str(tmp_path / "run.html")]  # the 3D replay of the log, written after the landing
    voided = []
    for _attempt in range(2):
        p = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        deadline = time.monotonic() + 240
        lines, in_mission = [], False
        while time.monotonic() < deadline:
            line = p.stderr.readline()
            lines.append(line)
            if not line:
                break
            if line.startswith("mission"):
                in_mission = True
                break
        if not in_mission:  # the flight ended (or never reached the mission) before the signal
            out, err = p.communicate(timeout=60)
            voided.append("".join(lines) + err)
            continue
        time.sleep(0.5)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
        break
    else:
        pytest.fail("both flights ended before the mission started:\n" + "\n---\n".join(voided))
    if voided:
        print("a first flight ended before the mission (not a Ctrl-C result):\n" + voided[0])
    assert p.returncode == 130, "".join(lines) + err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["final_state"] == "disarmed" and summary["stopped"], (summary["last_events"], summary["error"])
    flight_log = read_log(log)
    assert not flight_log.truncated
    states = [r["state"] for _, r in flight_log.topic("/supervisor")]
    assert "landing" in states and states[-1] == "disarmed"
    assert summary["view"] == str(tmp_path / "run.html") and "new MeshCat.Viewer" in (tmp_path / "run.html").read_text()
    # the robot for Foxglove's 3D panel: its meshes once, its transforms and thrust arrows at ~50 Hz
    assert flight_log.count("/foxglove/scene") == 1
    tf, odometry = flight_log.topic("/foxglove/tf"), flight_log.topic("/odometry")
    assert len(tf) > 20 and tf[-1][0] - tf[0][0] > 0.5
    span = odometry[-1][0] - odometry[0][0]
    assert len(tf) <= 1.2 * 50 * span + 5, (len(tf), span)
    assert flight_log.count("/foxglove/thrust") > 0


def test_hover_flies_through_the_px4_dds_transport_and_the_fake_px4(hover_flight, tmp_path):
    """The same flight with the flight controller behind PX4's real encodings: CDR on Cyclone
    DDS, NED/FRD frames, 100 Hz odometry, the thrust map to normalised ESC commands and the fake
    PX4's rotor curve back to newtons."""
    pytest.importorskip("cyclonedds")
    from borinot_runtime.log import read_log

    s = fly(hover_flight, tmp_path, relaxed=True, sim_link="px4-dds")
    assert s["final_state"] == "disarmed", (s["last_events"], s["error"])
    assert s["pos_rms_m"] < 0.05, s["pos_rms_m"]
    px4, peer = s["px4"], s["vehicle"]["flight_controller_peer"]
    assert not {k: v for k, v in px4["rejected"].items() if not k.endswith(":no_data")}, px4["rejected"]
    assert peer["arm"] >= 2 and peer["mode"] >= 1  # arm, offboard, ..., disarm
    assert peer["actuator_motors"] > 0.9 * px4["sent"]["actuator_motors"]  # best effort, latest value
    assert s["link"]["rejected"] == {} and s["vehicle"]["rejected"] == {}  # nothing flight-controller on SIL
    raw = [r for _, r in read_log(s["log"]).topic("/inputs/raw")]
    assert {r["source"] for r in raw} == {"sil", "px4-dds"}
    t = np.array([r["t_received"] for r in raw if r.get("topic") == "odometry"])
    rate = (t.size - 1) / (t[-1] - t[0])
    assert 80 < rate < 105, rate  # PX4's stock 100 Hz, not the SIL vehicle's 250 Hz


def test_hover_flies_through_the_px4_mavlink_transport_and_the_fake_px4(hover_flight, tmp_path):
    """The flight over MAVLink 2: heartbeats, acknowledged arm and mode commands (the first
    offboard request refused until the setpoint stream runs, as PX4 does), ODOMETRY at the
    250 Hz the transport asks for, SET_ACTUATOR_CONTROL_TARGET through the thrust map."""
    from borinot_runtime.log import read_log

    s = fly(hover_flight, tmp_path, relaxed=True, sim_link="px4-mavlink")
    assert s["final_state"] == "disarmed", (s["last_events"], s["error"])
    assert s["pos_rms_m"] < 0.05, s["pos_rms_m"]
    px4, peer = s["px4"], s["vehicle"]["flight_controller_peer"]
    assert px4["rejected"] == {}, px4["rejected"]
    assert px4["autopilot"]["version"] == "1.13.3"
    assert px4["acks"]["400:accepted"] >= 2 and px4["acks"]["176:accepted"] >= 1  # arm, disarm; offboard
    assert not any(k.endswith("no_ack") for k in px4["acks"]), px4["acks"]
    assert peer["in:SET_ACTUATOR_CONTROL_TARGET"] > 0.9 * px4["sent"]["SET_ACTUATOR_CONTROL_TARGET"]
    assert s["link"]["rejected"] == {} and s["vehicle"]["rejected"] == {}
    raw = [r for _, r in read_log(s["log"]).topic("/inputs/raw")]
    t = np.array([r["t_received"] for r in raw if r.get("topic") == "ODOMETRY"])
    rate = (t.size - 1) / (t[-1] - t[0])
    assert 200 < rate < 260, rate


def test_a_log_of_a_px4_link_flight_is_refused_by_replay_with_the_reason(tmp_path):
    """Its inputs are logged (CDR / MAVLink bytes) but only SIL datagrams are re-decoded today."""
    from borinot_runtime.log import FlightLogger, read_log
    from borinot_runtime.replay import replay_log

    path = tmp_path / "f.mcap"
    with FlightLogger(path) as logger:
        logger.log_meta("hover", "borinot", config={})
        logger.log("/offline_plan", 0.0, {"states": [[0.0]], "controls": [[0.0]], "dt_s": 0.02})
        logger.log("/loop", 0.0, {"t": 0.0})
        logger.log("/inputs/raw", 0.0, {"source": "px4-dds", "topic": "odometry", "data": b"\x00", "t_received": 0.0})
    with pytest.raises(ValueError, match="over px4-dds"):
        replay_log(read_log(path))


def test_hover_flies_through_the_borinot_fork_link(hover_flight, tmp_path):
    """The flight over the Borinot PX4 fork's microRTPS link: MOTORCTL by DO_SET_MODE(1, 10),
    actuator_direct_control in [-1, 1], state from local position + attitude + rates."""
    s = fly(hover_flight, tmp_path, relaxed=True, sim_link="px4-fork")
    assert s["final_state"] == "disarmed", (s["last_events"], s["error"])
    assert s["pos_rms_m"] < 0.05, s["pos_rms_m"]
    px4, peer = s["px4"], s["vehicle"]["flight_controller_peer"]
    assert not {k: v for k, v in px4["rejected"].items() if v}, px4["rejected"]
    assert peer["in:vehicle_command"] >= 4  # arm, MOTORCTL, ..., POSCTL or disarm
    assert peer["in:actuator_direct_control"] > 0.9 * px4["sent"]["actuator_direct_control"]
    assert px4["received"]["vehicle_local_position"] > 100 * s["mission_s"]
    assert s["link"]["rejected"] == {} and s["vehicle"]["rejected"] == {}
