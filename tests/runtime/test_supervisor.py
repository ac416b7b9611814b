"""The supervisor: every transition (legal and illegal), every watchdog at its threshold,
the fallback ladder, the counters; and the odometry gate. All on a FakeClock."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from borinot_runtime.clock import FakeClock
from borinot_runtime.interfaces import FlightMode, FlightStatus, JointCommand, JointState, Odometry
from borinot_runtime.odometry_gate import OdometryGate, OdometryGateConfig, OdometryVerdict
from borinot_runtime.supervisor import (
    TRANSITIONS,
    ControlSource,
    EventKind,
    JointAction,
    SafeActionConfig,
    State,
    Supervisor,
    TickInputs,
    WatchdogConfig,
    clamp_command,
)

S = State
EPS = 1e-6  # margin around thresholds: far above float rounding, far below any threshold
T0 = 100.0


def healthy(now: float, **changes) -> TickInputs:
    """Inputs with everything just received, a plan valid for 1 s, an armed offboard FC."""
    fields = dict(
        odometry_t_received=now, joint_t_received=now, joint_error=0, plan_t_received=now,
        plan_valid_until=now + 1.0, fc_armed=True, fc_mode=FlightMode.OFFBOARD,
    )
    fields.update(changes)
    return TickInputs(**fields)


class Harness:
    """A supervisor on a FakeClock, ticked with healthy inputs unless told otherwise."""

    def __init__(self, n_joints: int = 2, **watchdogs):
        self.clock = FakeClock(T0)
        self.sup = Supervisor(self.clock, n_joints=n_joints, watchdogs=WatchdogConfig(**watchdogs))

    def tick(self, inputs: TickInputs | None = None, dt: float = 0.0025):
        self.clock.advance(dt)
        now = self.clock.now()
        return self.sup.decide(now, inputs if inputs is not None else healthy(now))

    def kinds(self, decision) -> list[EventKind]:
        return [e.kind for e in decision.events]


# Operator calls that bring a fresh supervisor into each state.
PATHS = {
    S.IDLE: [],
    S.ARMED: ["arm"],
    S.TAKEOFF: ["arm", "takeoff"],
    S.MISSION: ["arm", "takeoff", "start_mission"],
    S.HOVER: ["arm", "takeoff", "start_mission", "mission_finished"],
    S.LANDING: ["arm", "takeoff", "land"],
    S.DISARMED: ["disarm"],
    S.SAFE: ["arm", "request_safe"],
}


def reach(state: State, n_joints: int = 2, **watchdogs) -> Harness:
    h = Harness(n_joints, **watchdogs)
    h.tick()
    for name in PATHS[state]:
        assert getattr(h.sup, name)().accepted, name
        h.tick()
    assert h.sup.state is state
    return h


LEGAL = [(name, src, dst) for name, table in TRANSITIONS.items() for src, dst in table.items()]
ILLEGAL = [(name, s) for name, table in TRANSITIONS.items() for s in State
           if s not in table and not (name == "request_stop" and s in (S.SAFE, S.DISARMED))]


def test_transition_table_covers_every_method_and_state():
    assert len(LEGAL) + len(ILLEGAL) + 2 == len(TRANSITIONS) * len(State)
    assert set(TRANSITIONS) == {"arm", "takeoff", "start_mission", "mission_finished", "land", "landed",
                                "disarm", "request_safe", "request_stop"}


@pytest.mark.parametrize("name,src,dst", LEGAL, ids=[f"{n}:{s}->{d}" for n, s, d in LEGAL])
def test_legal_transition(name, src, dst):
    h = reach(src)
    result = getattr(h.sup, name)()
    assert result.accepted and bool(result)
    assert (result.previous, result.state, h.sup.state) == (src, dst, dst)
    d = h.tick()
    assert d.state is dst
    assert h.kinds(d) == [EventKind.TRANSITION]
    assert f"{src.value} -> {dst.value}" in d.events[0].message
    assert h.tick().events == ()  # delivered once


@pytest.mark.parametrize("name,state", ILLEGAL, ids=[f"{n}:{s}" for n, s in ILLEGAL])
def test_illegal_transition_is_refused_and_recorded(name, state):
    h = reach(state)
    before = h.sup.counters()["events"]["refused"]
    result = getattr(h.sup, name)()
    assert not result.accepted and not result
    assert result.previous is result.state is h.sup.state is state
    assert name in result.message and state.value in result.message and "legal only from" in result.message
    assert h.sup.counters()["events"]["refused"] == before + 1
    d = h.tick()
    assert d.state is state and h.kinds(d) == [EventKind.REFUSED]


@pytest.mark.parametrize("state", [S.SAFE, S.DISARMED])
def test_request_stop_when_already_stopped_changes_nothing(state):
    h = reach(state)
    result = h.sup.request_stop()
    assert result.accepted and h.sup.state is state and "already" in result.message
    assert h.tick().events == ()


def test_ctrl_c_twice_in_the_air_lands_then_hands_over():
    h = reach(S.MISSION)
    assert h.sup.request_stop().state is S.LANDING
    assert h.sup.request_stop().state is S.SAFE


def test_arm_needs_a_tick_fresh_odometry_and_healthy_joints():
    h = Harness()
    r = h.sup.arm()
    assert not r and "no tick" in r.message
    now = T0 + 1.0
    h.clock.set(now)
    h.sup.decide(now, healthy(now, odometry_t_received=None))
    assert "odometry" in h.sup.arm().message
    h.sup.decide(now, healthy(now, joint_error=7))
    assert "joint" in h.sup.arm().message
    h.sup.decide(now, healthy(now))
    assert h.sup.arm() and h.sup.state is S.ARMED
    assert h.sup.counters()["events"]["refused"] == 3


@pytest.mark.parametrize("changes,needle", [
    (dict(fc_armed=False), "disarmed"),
    (dict(fc_mode=FlightMode.POSITION), "position"),
    (dict(joint_error=2), "joint"),  # (stale odometry in ARMED is a watchdog trip to SAFE instead)
])
def test_takeoff_preconditions(changes, needle):
    h = reach(S.ARMED)
    h.tick(healthy(h.clock.now() + 0.0025, **changes))
    r = h.sup.takeoff()
    assert not r and needle in r.message and h.sup.state is S.ARMED


def test_takeoff_allowed_when_the_flight_controller_reports_nothing():
    h = reach(S.ARMED)
    h.tick(healthy(h.clock.now() + 0.0025, fc_armed=None, fc_mode=None))
    assert h.sup.takeoff()


@pytest.mark.parametrize("changes,needle", [
    (dict(plan_t_received=None, plan_valid_until=None), "no MPC plan"),
    (dict(plan_t_received=T0 - 1.0), "MPC plan"),
    (dict(plan_valid_until=T0), "ended"),
])
def test_start_mission_needs_a_usable_plan(changes, needle):
    h = reach(S.TAKEOFF)
    h.tick(healthy(h.clock.now() + 0.0025, **changes))
    r = h.sup.start_mission()
    assert not r and needle in r.message and h.sup.state is S.TAKEOFF


# -- what each state sends ----------------------------------------------------------------

OUTPUTS = {  # state: (source, send rotors, flight mode, armed, joint action)
    S.IDLE: (ControlSource.NONE, False, None, None, JointAction.NONE),
    S.ARMED: (ControlSource.IDLE, True, FlightMode.OFFBOARD, True, JointAction.FOLLOW_SOURCE),
    S.TAKEOFF: (ControlSource.HOLD, True, FlightMode.OFFBOARD, True, JointAction.FOLLOW_SOURCE),
    S.MISSION: (ControlSource.MPC_PLAN, True, FlightMode.OFFBOARD, True, JointAction.FOLLOW_SOURCE),
    S.HOVER: (ControlSource.HOLD, True, FlightMode.OFFBOARD, True, JointAction.FOLLOW_SOURCE),
    S.LANDING: (ControlSource.LAND, True, FlightMode.OFFBOARD, True, JointAction.FOLLOW_SOURCE),
    S.DISARMED: (ControlSource.NONE, False, FlightMode.POSITION, False, JointAction.DAMPING),
    S.SAFE: (ControlSource.SAFE, False, FlightMode.POSITION, None, JointAction.DAMPING),
}


@pytest.mark.parametrize("state", list(State))
def test_decision_outputs_per_state(state):
    d = reach(state).tick()
    assert (d.source, d.send_rotor_commands, d.flight_mode, d.armed, d.joint_action) == OUTPUTS[state]
    if d.joint_action is JointAction.DAMPING:
        assert isinstance(d.joint_command, JointCommand)
        np.testing.assert_array_equal(d.joint_command.kd, [0.5, 0.5])
        np.testing.assert_array_equal(d.joint_command.kp, [0.0, 0.0])
        np.testing.assert_array_equal(d.joint_command.torque_nm, [0.0, 0.0])
    else:
        assert d.joint_command is None


def test_safe_action_is_configurable():
    clock = FakeClock()
    sup = Supervisor(clock, n_joints=3, safe_action=SafeActionConfig(FlightMode.MANUAL, joint_damping_kd=2.0))
    sup.decide(0.0, healthy(0.0))
    sup.arm()
    sup.request_safe("test")
    d = sup.decide(0.001, healthy(0.001))
    assert d.flight_mode is FlightMode.MANUAL
    np.testing.assert_array_equal(d.joint_command.kd, [2.0, 2.0, 2.0])
    with pytest.raises(ValueError, match="OFFBOARD"):
        SafeActionConfig(FlightMode.OFFBOARD)


# -- watchdogs: each trips at its threshold and not before -----------------------------------------


def test_default_thresholds_are_the_design_table():
    w = WatchdogConfig()
    assert (w.plan_max_age_s, w.odometry_max_age_s, w.joint_max_age_s) == (0.030, 0.025, 0.010)
    assert w.command_fault_limit >= 1 and w.overrun_limit >= 1 and w.check_flight_controller


@pytest.mark.parametrize("bad", [dict(odometry_max_age_s=0.0), dict(plan_max_age_s=-1.0),
                                 dict(joint_max_age_s=math.nan), dict(overrun_limit=0), dict(command_fault_limit=0)])
def test_watchdog_config_rejects_nonsense(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        WatchdogConfig(**bad)


@pytest.mark.parametrize("limit", [0.025, 0.040])
@pytest.mark.parametrize("state", [S.ARMED, S.TAKEOFF, S.MISSION, S.HOVER, S.LANDING])
def test_odometry_age_trips_to_safe_at_threshold(state, limit):
    h = reach(state, odometry_max_age_s=limit)
    now = h.clock.now() + 0.0025
    d = h.tick(healthy(now, odometry_t_received=now - (limit - EPS)))
    assert d.state is state and d.events == ()
    now += 0.0025
    d = h.tick(healthy(now, odometry_t_received=now - (limit + EPS)))
    assert d.state is S.SAFE and not d.send_rotor_commands and d.flight_mode is FlightMode.POSITION
    assert h.kinds(d) == [EventKind.ODOMETRY_STALE, EventKind.FALLBACK]
    assert h.sup.counters()["fallbacks"] == {f"{state.value}->safe": 1}


def test_never_received_odometry_is_infinitely_old():
    h = reach(S.HOVER)
    d = h.tick(healthy(h.clock.now() + 0.0025, odometry_t_received=None))
    assert d.state is S.SAFE and d.odometry_age_s == math.inf


@pytest.mark.parametrize("limit", [0.030, 0.050])
def test_plan_age_trips_mission_to_hover_at_threshold(limit):
    h = reach(S.MISSION, plan_max_age_s=limit)
    now = h.clock.now() + 0.0025
    d = h.tick(healthy(now, plan_t_received=now - (limit - EPS)))
    assert (d.state, d.source, d.plan_usable) == (S.MISSION, ControlSource.MPC_PLAN, True)
    now += 0.0025
    d = h.tick(healthy(now, plan_t_received=now - (limit + EPS)))
    assert (d.state, d.source, d.plan_usable) == (S.HOVER, ControlSource.HOLD, False)
    assert h.kinds(d) == [EventKind.PLAN_STALE, EventKind.FALLBACK]


def test_plan_is_usable_only_until_its_end_time():
    h = reach(S.MISSION)
    now = h.clock.now() + 0.0025
    d = h.tick(healthy(now, plan_valid_until=now))  # now == valid_until: still usable
    assert d.state is S.MISSION and d.plan_usable
    now += 0.0025
    d = h.tick(healthy(now, plan_valid_until=now - EPS))
    assert d.state is S.HOVER and h.kinds(d) == [EventKind.PLAN_EXPIRED, EventKind.FALLBACK]


@pytest.mark.parametrize("state", [S.ARMED, S.TAKEOFF, S.HOVER, S.LANDING])
def test_plan_is_not_watched_when_not_flying_it(state):
    h = reach(state)
    d = h.tick(healthy(h.clock.now() + 0.0025, plan_t_received=None, plan_valid_until=None))
    assert d.state is state and d.events == () and not d.plan_usable


@pytest.mark.parametrize("limit", [0.010, 0.020])
def test_joint_age_damps_joints_and_falls_back_at_threshold(limit):
    h = reach(S.MISSION, joint_max_age_s=limit)
    now = h.clock.now() + 0.0025
    d = h.tick(healthy(now, joint_t_received=now - (limit - EPS)))
    assert d.state is S.MISSION and d.joint_action is JointAction.FOLLOW_SOURCE
    now += 0.0025
    d = h.tick(healthy(now, joint_t_received=now - (limit + EPS)))
    assert d.state is S.HOVER and d.joint_action is JointAction.DAMPING and d.joint_command is not None
    assert h.kinds(d) == [EventKind.JOINT_STALE, EventKind.FALLBACK]
    # latched: healthy joints again do not undo it, and no mission restarts with damped joints
    d = h.tick()
    assert d.joint_action is JointAction.DAMPING and d.events == () and h.sup.joints_damped
    assert not h.sup.start_mission()


def test_joint_driver_error_trips_at_once():
    h = reach(S.MISSION)
    d = h.tick(healthy(h.clock.now() + 0.0025, joint_error=3))
    assert d.state is S.HOVER and d.joint_action is JointAction.DAMPING
    assert h.kinds(d) == [EventKind.JOINT_ERROR, EventKind.FALLBACK] and "error 3" in d.events[0].message


@pytest.mark.parametrize("state", [S.ARMED, S.TAKEOFF, S.HOVER, S.LANDING])
def test_joint_fault_outside_the_mission_damps_joints_only(state):
    h = reach(state)
    d = h.tick(healthy(h.clock.now() + 0.0025, joint_error=1))
    assert d.state is state and d.joint_action is JointAction.DAMPING
    assert h.kinds(d) == [EventKind.JOINT_ERROR]


def test_robot_without_joints_ignores_joint_inputs():
    h = reach(S.MISSION, n_joints=0)
    d = h.tick(healthy(h.clock.now() + 0.0025, joint_t_received=None, joint_error=9))
    assert d.state is S.MISSION and d.joint_action is JointAction.NONE and math.isnan(d.joint_age_s)


@pytest.mark.parametrize("k", [1, 3, 5])
@pytest.mark.parametrize("fault", ["command_nonfinite", "command_out_of_range"])
def test_bad_commands_fall_back_after_k_events(fault, k):
    h = reach(S.MISSION, command_fault_limit=k)
    kind = EventKind.COMMAND_NONFINITE if fault == "command_nonfinite" else EventKind.COMMAND_OUT_OF_RANGE
    for i in range(k - 1):  # not consecutive: a good tick between bad ones does not reset the count
        d = h.tick(healthy(h.clock.now() + 0.0025, **{fault: True}))
        assert d.state is S.MISSION and h.kinds(d) == [kind], i
        assert h.tick().state is S.MISSION
    d = h.tick(healthy(h.clock.now() + 0.0025, **{fault: True}))
    assert d.state is S.HOVER
    assert h.kinds(d) == [kind, EventKind.COMMAND_FAULT_LIMIT, EventKind.FALLBACK]
    assert h.sup.counters()["events"][kind.value] == k


def test_bad_command_count_restarts_at_each_state_entry_and_both_flags_are_one_fault():
    h = reach(S.MISSION, command_fault_limit=3)
    for _ in range(2):
        h.tick(healthy(h.clock.now() + 0.0025, command_nonfinite=True, command_out_of_range=True))
    assert h.sup.state is S.MISSION  # two faults (four events), limit 3
    assert h.sup.counters()["events"]["command_nonfinite"] == 2
    assert h.sup.mission_finished()
    for _ in range(2):
        assert h.tick(healthy(h.clock.now() + 0.0025, command_out_of_range=True)).state is S.HOVER
    d = h.tick(healthy(h.clock.now() + 0.0025, command_out_of_range=True))
    assert d.state is S.SAFE  # hold controller's third bad command: next rung


@pytest.mark.parametrize("k", [1, 3, 4])
def test_consecutive_overruns_fall_back(k):
    h = reach(S.MISSION, overrun_limit=k)
    for _ in range(2):  # k-1 in a row, then a good tick: the run restarts
        for _ in range(k - 1):
            assert h.tick(healthy(h.clock.now() + 0.0025, overrun=True)).state is S.MISSION
        assert h.tick().state is S.MISSION
    for _ in range(k - 1):
        h.tick(healthy(h.clock.now() + 0.0025, overrun=True))
    d = h.tick(healthy(h.clock.now() + 0.0025, overrun=True))
    assert d.state is S.HOVER and h.kinds(d) == [EventKind.OVERRUN, EventKind.OVERRUN_LIMIT, EventKind.FALLBACK]
    assert h.sup.counters()["events"]["overrun"] == 3 * (k - 1) + 1


@pytest.mark.parametrize("state", [S.TAKEOFF, S.MISSION, S.HOVER])
@pytest.mark.parametrize("changes,kind", [
    (dict(fc_mode=FlightMode.POSITION), EventKind.FC_MODE_LOST),
    (dict(fc_mode=FlightMode.MANUAL), EventKind.FC_MODE_LOST),
    (dict(fc_armed=False), EventKind.FC_DISARMED),
])
def test_flight_controller_taking_over_goes_safe(state, changes, kind):
    h = reach(state)
    d = h.tick(healthy(h.clock.now() + 0.0025, **changes))
    assert d.state is S.SAFE and not d.send_rotor_commands and h.kinds(d) == [kind, EventKind.FALLBACK]


def test_flight_controller_disarming_while_landing_ends_the_flight():
    h = reach(S.LANDING)
    d = h.tick(healthy(h.clock.now() + 0.0025, fc_armed=False))
    assert d.state is S.DISARMED and h.kinds(d) == [EventKind.FC_DISARMED, EventKind.FALLBACK]


def test_flight_controller_checks_can_be_off_and_are_off_on_the_ground():
    h = reach(S.MISSION, check_flight_controller=False)
    assert h.tick(healthy(h.clock.now() + 0.0025, fc_mode=FlightMode.POSITION, fc_armed=False)).state is S.MISSION
    h = reach(S.ARMED)  # on the ground the mode switch to offboard is still under way
    assert h.tick(healthy(h.clock.now() + 0.0025, fc_mode=FlightMode.POSITION, fc_armed=False)).state is S.ARMED
    h = reach(S.MISSION)  # unknown mode/arming: no opinion
    assert h.tick(healthy(h.clock.now() + 0.0025, fc_mode=None, fc_armed=None)).state is S.MISSION


@pytest.mark.parametrize("state", [S.IDLE, S.DISARMED, S.SAFE])
def test_watchdogs_sleep_when_nothing_is_commanded(state):
    h = reach(state)
    d = h.tick(TickInputs(joint_error=5, command_nonfinite=True, overrun=True))
    assert d.state is state and d.events == ()


# -- the fallback ladder ------------------------------------------------------------------------------


def test_ladder_goes_plan_then_hold_then_safe_and_never_climbs_back():
    h = reach(S.MISSION, overrun_limit=2)
    now = h.clock.now() + 0.0025
    assert h.tick(healthy(now, plan_t_received=now - 0.1)).state is S.HOVER  # rung 1
    assert h.tick().state is S.HOVER  # fresh plan again: stays on the hold controller
    h.tick(healthy(h.clock.now() + 0.0025, overrun=True))
    assert h.tick(healthy(h.clock.now() + 0.0025, overrun=True)).state is S.SAFE  # rung 2
    for _ in range(3):
        assert h.tick().state is S.SAFE  # terminal
    assert not h.sup.land() and not h.sup.start_mission() and not h.sup.arm()
    assert h.sup.counters()["fallbacks"] == {"hover->safe": 1, "mission->hover": 1}


def test_simultaneous_faults_take_the_lowest_rung_in_one_step():
    h = reach(S.MISSION)
    now = h.clock.now() + 0.0025
    d = h.tick(healthy(now, plan_t_received=now - 0.1, odometry_t_received=now - 0.1))
    assert d.state is S.SAFE
    assert h.kinds(d) == [EventKind.ODOMETRY_STALE, EventKind.PLAN_STALE, EventKind.FALLBACK]
    assert "odometry_stale" in d.events[-1].message
    assert h.sup.counters()["fallbacks"] == {"mission->safe": 1}


def test_hover_can_restart_a_mission_by_hand():
    h = reach(S.MISSION)
    now = h.clock.now() + 0.0025
    h.tick(healthy(now, plan_t_received=now - 0.1))
    assert h.sup.state is S.HOVER
    h.tick()
    assert h.sup.start_mission() and h.sup.state is S.MISSION


# -- counters, inputs, commands -------------------------------------------------------------------


def test_counters_are_complete_and_json_serialisable():
    h = reach(S.MISSION)
    h.sup.arm()  # refused
    now = h.clock.now() + 0.0025
    h.tick(healthy(now, plan_t_received=now - 0.1))
    c = h.sup.counters()
    json.dumps(c, allow_nan=False)
    assert set(c["events"]) == {k.value for k in EventKind}
    assert c["events"]["transition"] == 3 and c["events"]["refused"] == 1
    assert c["events"]["plan_stale"] == 1 and c["events"]["fallback"] == 1
    assert c["fallbacks"] == {"mission->hover": 1} and c["state"] == "hover"


def test_transition_events_are_stamped_by_the_clock_and_ticks_by_now():
    h = reach(S.IDLE)
    h.clock.set(200.0)
    h.sup.arm()
    d = h.sup.decide(201.0, healthy(201.0))
    assert d.events[0].t == 200.0 and d.t == 201.0


def test_tick_inputs_from_messages():
    z3 = np.zeros(3)
    odom = Odometry(z3, np.array([0, 0, 0, 1.0]), z3, z3, t_sample=1.0, t_received=2.0)
    joints = JointState(np.zeros(2), np.zeros(2), np.zeros(2), error=4, t_sample=1.0, t_received=3.0)
    status = FlightStatus(armed=True, mode=FlightMode.OFFBOARD, t_received=2.5)
    i = TickInputs.from_messages(odom, joints, status, plan_t_received=1.5, plan_valid_until=9.0, overrun=True)
    assert (i.odometry_t_received, i.joint_t_received, i.joint_error) == (2.0, 3.0, 4)
    assert (i.plan_t_received, i.plan_valid_until, i.overrun) == (1.5, 9.0, True)
    assert (i.fc_armed, i.fc_mode) == (True, FlightMode.OFFBOARD)
    empty = TickInputs.from_messages(None, None, None)
    assert empty.odometry_t_received is None and empty.fc_mode is None and empty.joint_error == 0


def test_clamp_command_replaces_nonfinite_and_clips():
    lo, hi = np.zeros(4), np.full(4, 10.0)
    ok = clamp_command(np.array([1.0, 2.0, 3.0, 10.0]), lo, hi, replacement=5.0)
    assert not ok.nonfinite and not ok.out_of_range
    bad = clamp_command(np.array([np.nan, -1.0, np.inf, 12.0]), lo, hi, replacement=np.full(4, 5.0))
    np.testing.assert_array_equal(bad.value, [5.0, 0.0, 5.0, 10.0])
    assert bad.nonfinite and bad.out_of_range
    only_nan = clamp_command(np.array([np.nan, 1.0]), lo[:2], hi[:2], replacement=4.0)
    assert only_nan.nonfinite and not only_nan.out_of_range


# -- the odometry gate ---------------------------------------------------------------------------------


def odom(t: float, p=(0.0, 0.0, 1.0), q=(0.0, 0.0, 0.0, 1.0), v=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0)) -> Odometry:
    return Odometry(np.array(p, float), np.array(q, float), np.array(v, float), np.array(w, float),
                    t_sample=t, t_received=t)


@pytest.mark.parametrize("field", ["p", "q", "v", "w"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_gate_rejects_nonfinite_and_counts(field, bad):
    gate = OdometryGate()
    assert gate.check(odom(0.0)) is OdometryVerdict.ACCEPTED
    sample = {"p": (bad, 0, 1), "q": (0, 0, bad, 1), "v": (bad, 0, 0), "w": (0, bad, 0)}[field]
    assert gate.check(odom(0.01, **{field: sample})) is OdometryVerdict.NON_FINITE
    assert gate.check(odom(0.02)) is OdometryVerdict.ACCEPTED
    assert (gate.accepted, gate.rejected, gate.counts()["non_finite"]) == (2, 1, 1)
    json.dumps(gate.counts())


def test_gate_rejects_a_nonfinite_stamp():
    assert OdometryGate().check(odom(math.nan)) is OdometryVerdict.NON_FINITE


def test_gate_limits_trip_at_threshold():
    c = OdometryGateConfig(max_speed_mps=5.0, max_angular_speed_radps=20.0, quaternion_norm_tol=0.01)
    gate, V = OdometryGate(c), OdometryVerdict
    assert gate.check(odom(0.00, v=(3.0, 4.0 - EPS, 0.0))) is V.ACCEPTED  # |v| = 5 - eps
    assert gate.check(odom(0.01, v=(3.0, 4.0 + EPS, 0.0))) is V.SPEED
    assert gate.check(odom(0.02, w=(0.0, 0.0, 20.0 - EPS))) is V.ACCEPTED
    assert gate.check(odom(0.03, w=(0.0, 0.0, -20.0 - EPS))) is V.ANGULAR_SPEED
    assert gate.check(odom(0.04, q=(0.0, 0.0, 0.0, 1.01 - EPS))) is V.ACCEPTED
    assert gate.check(odom(0.05, q=(0.0, 0.0, 0.0, 0.99 - EPS))) is V.QUATERNION_NORM
    assert gate.counts() == {"accepted": 3, "non_finite": 0, "quaternion_norm": 1, "speed": 1,
                             "angular_speed": 1, "not_newer": 0, "position_jump": 0}


@pytest.mark.parametrize("dt", [0.004, 0.01, 0.5])
def test_gate_position_jump_threshold_grows_with_dt(dt):
    c = OdometryGateConfig(max_speed_mps=10.0, max_position_jump_m=0.05)
    gate = OdometryGate(c)
    allowed = 0.05 + 10.0 * dt
    gate.check(odom(1.0, p=(0.0, 0.0, 1.0)))
    assert gate.check(odom(1.0 + dt, p=(allowed + EPS, 0.0, 1.0))) is OdometryVerdict.POSITION_JUMP
    assert gate.check(odom(1.0 + dt, p=(0.0, allowed - EPS, 1.0))) is OdometryVerdict.ACCEPTED


def test_gate_judges_jumps_from_the_last_accepted_sample_and_rejects_old_stamps():
    gate, V = OdometryGate(), OdometryVerdict
    gate.check(odom(1.0, p=(0.0, 0.0, 1.0)))
    assert gate.check(odom(1.01, p=(5.0, 0.0, 1.0))) is V.POSITION_JUMP  # outlier
    assert gate.check(odom(1.02, p=(0.01, 0.0, 1.0))) is V.ACCEPTED  # judged against t = 1.0, not the outlier
    assert gate.check(odom(1.02, p=(0.01, 0.0, 1.0))) is V.NOT_NEWER
    assert gate.check(odom(1.00)) is V.NOT_NEWER
    gate.reset()  # e.g. after an estimator reset: the next sample is the new reference
    assert gate.check(odom(1.03, p=(5.0, 0.0, 1.0))) is V.ACCEPTED
    assert gate.rejected == 3 and gate.accepted == 3


def test_gate_config_rejects_nonsense():
    with pytest.raises(ValueError, match="max_speed_mps"):
        OdometryGateConfig(max_speed_mps=0.0)


def test_safety_modules_do_not_import_jax():
    """The runtime's safety path is pure Python + numpy (a child process: conftest loads JAX here)."""
    runtime = Path(__file__).resolve().parents[2] / "runtime"
    code = (f"import sys; sys.path.insert(0, {str(runtime)!r}); "
            "import borinot_runtime.supervisor, borinot_runtime.odometry_gate, "
            "borinot_runtime.scheduler, borinot_runtime.realtime; "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('jax', 'jaxlib', 'borinot_jax')); "
            "print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stdout + out.stderr
