"""The safety state machine of one flight and its watchdogs (pure logic, clock injected).

**What.** A :class:`Supervisor` decides, once per control tick, *who* commands the vehicle:
the MPC plan, the hold (hover) controller, nobody, or the flight controller's own safe
mode. The control loop gives it what it knows about the age and health of its inputs
(:class:`TickInputs`) and executes the :class:`Decision` it returns. The supervisor does
no I/O and starts no thread, so it is tested with a :class:`~.clock.FakeClock` and
replayed from logs exactly.

**Why.** The Borinot PX4 fork (``motor_control`` branch, direct-control mode) has **no
command-loss timeout**: if the runtime stops or streams garbage, PX4 keeps applying the last
rotor commands. The ODRI joint driver in ``running`` holds its last command forever too.
So this side must notice stale or bad inputs and act (design notes: runtime_interfaces.md §3.2).

States (:class:`State`) and the operator's transitions (methods of :class:`Supervisor`,
the table :data:`TRANSITIONS`)::

    arm               IDLE                      -> ARMED
    takeoff           ARMED                     -> TAKEOFF
    start_mission     TAKEOFF, HOVER            -> MISSION
    mission_finished  MISSION                   -> HOVER
    land              TAKEOFF, MISSION, HOVER   -> LANDING
    landed            LANDING                   -> ARMED     (on the ground, rotors idle)
    disarm            IDLE, ARMED               -> DISARMED
    request_safe      ARMED ... LANDING         -> SAFE      (terminal)
    request_stop      IDLE, ARMED -> DISARMED;  TAKEOFF, MISSION, HOVER -> LANDING;  LANDING -> SAFE

- IDLE: nothing is sent. ARMED: armed on the ground, rotors at idle (keeps the offboard
  stream alive). TAKEOFF: the hold controller climbs to and holds the plan's start.
  MISSION: the MPC plan flies. HOVER: the hold controller holds a setpoint (after the
  mission, or as a fallback). LANDING: the hold controller descends. DISARMED: the flight
  is over. SAFE: the **safe action** — ask the flight controller for
  :attr:`~.interfaces.FlightMode.POSITION` (its own position hold; the RC pilot takes
  over), stop sending rotor commands, and damp the joints (:meth:`JointCommand.damping`).
- ``request_stop()`` (Ctrl-C): on the ground → DISARMED; in the air → LANDING; a second
  one while LANDING → SAFE; in SAFE or DISARMED it changes nothing.

**Illegal transitions are refused and recorded, never raised.** Operator commands arrive
asynchronously (a GUI, a signal handler) and may race with a watchdog that has just moved
the state (``start_mission()`` one tick after an odometry timeout moved to SAFE): an
exception there would leave the caller half-way, so every transition method returns a
:class:`TransitionResult` (``accepted``, states, a message saying why not) — like the ODRI
driver's ``TransitionCommand`` service — and a refusal is an event of the next tick.
Some transitions also have **preconditions** checked on the last tick's evaluation: ``arm``
needs fresh odometry and healthy joints, ``takeoff`` additionally a flight controller that
reports armed and offboard (when it reports them), ``start_mission`` a usable MPC plan.

**Fallback ladder** (a watchdog never moves the state up, only down)::

    MPC plan (fresh and within its validity)  →  hold / hover  →  safe action

A fault that makes the plan unusable (plan stale or expired, joint fault, k bad commands,
k overruns) moves MISSION to HOVER; the same command or overrun fault while the hold
controller flies (TAKEOFF, HOVER, LANDING) or on the ground (ARMED) moves to SAFE; a fault
that makes any controller blind (odometry stale, the flight controller left offboard or
disarmed) moves straight to SAFE. A joint fault also latches the joints into damping for
the rest of the flight. Nothing climbs back up by itself: ``start_mission()`` from HOVER is
the operator's decision.

Watchdogs (thresholds in :class:`WatchdogConfig`; evaluated in ARMED … LANDING). An age
trips when it is *strictly greater* than its limit; a missing input has an infinite age::

    check                                     default                 action
    MPC plan age, or now > plan valid_until   > 30 ms (3 MPC periods) MISSION -> HOVER
    odometry age                              > 25 ms                 -> SAFE
    joint state age, or driver error != 0     > 10 ms                 joints damped; MISSION -> HOVER
    command non-finite or out of range        k = 3 per state entry   (loop clamps) -> one rung down
    loop overrun (deadline missed)            k = 3 consecutive       -> one rung down
    flight controller not offboard / armed    TAKEOFF ... LANDING     -> SAFE (the pilot took over)

A plan is *usable* only while it is fresh (age ≤ ``plan_max_age_s``: the loop keeps
flying the last plan, interpolated by time, between MPC solutions) and ``now`` is not past
the plan's end (``valid_until``): the last plan is kept while valid, then the hold
controller takes over. Disarmed by the flight controller while LANDING means touched down
and disarmed (→ DISARMED, not SAFE).

Every event (transition, refusal, watchdog trip, fallback, each bad command or overrun) is
counted (:meth:`Supervisor.counters`) and returned once in the next :class:`Decision`.

Its receive-side companion is :class:`~.odometry_gate.OdometryGate`, which drops implausible
odometry samples before they reach the loop, so a rejected sample ages the odometry like a
lost one and trips the odometry watchdog here.

Thread safety: transition methods may be called from any thread; one lock guards the state.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import math
import threading
from collections.abc import Callable

import numpy as np

from .clock import Clock
from .interfaces import FlightMode, FlightStatus, JointCommand, JointState, Odometry


class State(enum.StrEnum):
    """The flight's state (module docstring: diagram and meaning)."""

    IDLE = "idle"
    ARMED = "armed"
    TAKEOFF = "takeoff"
    MISSION = "mission"
    HOVER = "hover"
    LANDING = "landing"
    DISARMED = "disarmed"
    SAFE = "safe"


class ControlSource(enum.StrEnum):
    """Which controller produces this tick's rotor (and, unless damped, joint) commands."""

    NONE = "none"  # nothing is sent (not flying)
    IDLE = "idle"  # armed on the ground: rotors at idle thrust, joints held
    MPC_PLAN = "mpc_plan"  # the MPC plan, interpolated at the tick time
    HOLD = "hold"  # the hold controller at a fixed setpoint (TAKEOFF, HOVER)
    LAND = "land"  # the hold controller with a setpoint descending towards the ground
    SAFE = "safe"  # nothing is sent; the flight controller flies in its safe mode


class JointAction(enum.StrEnum):
    """What the joint driver receives this tick."""

    NONE = "none"  # nothing (driver idle / not enabled)
    FOLLOW_SOURCE = "follow_source"  # the joint command of the selected ControlSource
    DAMPING = "damping"  # the safe action: Decision.joint_command (zero torque, damping)


class EventKind(enum.StrEnum):
    """What an :class:`Event` records (each kind has a counter)."""

    TRANSITION = "transition"  # an operator transition was applied
    REFUSED = "refused"  # an operator transition was refused (illegal or precondition)
    FALLBACK = "fallback"  # a watchdog moved the state down the ladder
    ODOMETRY_STALE = "odometry_stale"
    JOINT_STALE = "joint_stale"
    JOINT_ERROR = "joint_error"
    PLAN_STALE = "plan_stale"
    PLAN_EXPIRED = "plan_expired"
    COMMAND_NONFINITE = "command_nonfinite"
    COMMAND_OUT_OF_RANGE = "command_out_of_range"
    COMMAND_FAULT_LIMIT = "command_fault_limit"
    OVERRUN = "overrun"
    OVERRUN_LIMIT = "overrun_limit"
    FC_MODE_LOST = "fc_mode_lost"  # flight controller left OFFBOARD (RC switch, PX4 failsafe)
    FC_DISARMED = "fc_disarmed"  # flight controller reports disarmed while flying


@dataclasses.dataclass(frozen=True)
class WatchdogConfig:
    """Watchdog thresholds (defaults: the design notes, runtime_interfaces.md §3.2; to be tuned).

    Attributes:
      plan_max_age_s: a plan older than this [s] is not used (3 periods of a 100 Hz MPC).
      odometry_max_age_s: odometry older than this [s] → SAFE (stock uXRCE gives 100 Hz).
      joint_max_age_s: joint state older than this [s] → joints damped (ODRI streams 1 kHz).
      command_fault_limit: bad (non-finite or out-of-range) commands tolerated per state
        entry before falling back one rung; the loop clamps each one meanwhile.
      overrun_limit: consecutive loop overruns before falling back one rung.
      check_flight_controller: watch the flight controller's reported mode and arming.
    """

    plan_max_age_s: float = 0.030
    odometry_max_age_s: float = 0.025
    joint_max_age_s: float = 0.010
    command_fault_limit: int = 3
    overrun_limit: int = 3
    check_flight_controller: bool = True

    def __post_init__(self):
        for name in ("plan_max_age_s", "odometry_max_age_s", "joint_max_age_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"WatchdogConfig.{name} must be > 0 s, got {getattr(self, name)}")
        for name in ("command_fault_limit", "overrun_limit"):
            if getattr(self, name) < 1:
                raise ValueError(f"WatchdogConfig.{name} must be >= 1, got {getattr(self, name)}")


@dataclasses.dataclass(frozen=True)
class SafeActionConfig:
    """The safe action. ``flight_mode``: the flight controller's own mode to request
    (POSITION: PX4 position hold, the RC pilot's mode); ``joint_damping_kd`` [N m s/rad]:
    the joints' damping gain (ODRI flying_arm_2 ``safety_damping`` 0.5)."""

    flight_mode: FlightMode = FlightMode.POSITION
    joint_damping_kd: float = 0.5

    def __post_init__(self):
        if self.flight_mode is FlightMode.OFFBOARD:
            raise ValueError("the safe action cannot be OFFBOARD: it hands control to the flight controller")
        if not self.joint_damping_kd >= 0:
            raise ValueError(f"joint_damping_kd must be >= 0, got {self.joint_damping_kd}")


@dataclasses.dataclass(frozen=True)
class TickInputs:
    """What the loop knows at a tick. Times are runtime-clock seconds; ``None`` = never.

    Attributes:
      odometry_t_received, joint_t_received, plan_t_received: receive times of the newest
        odometry, joint state and MPC plan.
      joint_error: the joint driver's error code (0: none).
      plan_valid_until: the newest plan's end time (its last node) [s].
      command_nonfinite, command_out_of_range: the previous tick's command had NaN/inf, or
        elements outside their limits (see :func:`clamp_command`).
      overrun: this tick's deadline was missed by more than a period (scheduler).
      fc_armed, fc_mode: the flight controller's reported arming and mode (None: unknown).
    """

    odometry_t_received: float | None = None
    joint_t_received: float | None = None
    joint_error: int = 0
    plan_t_received: float | None = None
    plan_valid_until: float | None = None
    command_nonfinite: bool = False
    command_out_of_range: bool = False
    overrun: bool = False
    fc_armed: bool | None = None
    fc_mode: FlightMode | None = None

    @classmethod
    def from_messages(
        cls,
        odometry: Odometry | None,
        joints: JointState | None,
        status: FlightStatus | None,
        *,
        plan_t_received: float | None = None,
        plan_valid_until: float | None = None,
        command_nonfinite: bool = False,
        command_out_of_range: bool = False,
        overrun: bool = False,
    ) -> TickInputs:
        """Build the inputs from the transports' latest messages (any may be None)."""
        return cls(
            odometry_t_received=None if odometry is None else odometry.t_received,
            joint_t_received=None if joints is None else joints.t_received,
            joint_error=0 if joints is None else int(joints.error),
            plan_t_received=plan_t_received,
            plan_valid_until=plan_valid_until,
            command_nonfinite=command_nonfinite,
            command_out_of_range=command_out_of_range,
            overrun=overrun,
            fc_armed=None if status is None else status.armed,
            fc_mode=None if status is None else status.mode,
        )


@dataclasses.dataclass(frozen=True)
class Event:
    """Something the log must show: when [s, runtime clock], what, and a sentence."""

    t: float
    kind: EventKind
    message: str


@dataclasses.dataclass(frozen=True)
class TransitionResult:
    """The answer to an operator transition; truthy when accepted."""

    accepted: bool
    previous: State
    state: State
    message: str

    def __bool__(self) -> bool:
        return self.accepted


@dataclasses.dataclass(frozen=True)
class Decision:
    """What the loop does this tick.

    Attributes:
      t: the tick time [s]. state: the state after this tick's watchdogs.
      source: the controller whose commands are sent.
      send_rotor_commands: send rotor thrusts (and offboard proof of life) at all.
      flight_mode: the mode the flight controller should be in (request it on change);
        None: no opinion (IDLE). armed: the arming the flight controller should have;
        None: leave it to the flight controller and the pilot (IDLE, SAFE).
      joint_action: what the joint driver receives; joint_command: the prebuilt damping
        command when ``joint_action`` is DAMPING, else None.
      odometry_age_s, joint_age_s, plan_age_s: input ages at ``t`` [s] (inf: never
        received; NaN for joints on a robot without joints) — record them in the stats.
      plan_usable: the MPC plan is fresh and within its validity at ``t``.
      events: the events since the previous tick, oldest first.
    """

    t: float
    state: State
    source: ControlSource
    send_rotor_commands: bool
    flight_mode: FlightMode | None
    armed: bool | None
    joint_action: JointAction
    joint_command: JointCommand | None
    odometry_age_s: float
    joint_age_s: float
    plan_age_s: float
    plan_usable: bool
    events: tuple[Event, ...]


@dataclasses.dataclass(frozen=True)
class _Health:
    """One tick's evaluation of the inputs (kept for the transitions' preconditions)."""

    odometry_age_s: float
    joint_age_s: float
    plan_age_s: float
    odometry_ok: bool
    joints_ok: bool
    plan_usable: bool
    plan_expired: bool
    fc_armed: bool | None
    fc_mode: FlightMode | None


_S = State
# state -> (source, flight mode wanted, arming wanted)
_OUTPUTS: dict[State, tuple[ControlSource, FlightMode | None, bool | None]] = {
    _S.IDLE: (ControlSource.NONE, None, None),
    _S.ARMED: (ControlSource.IDLE, FlightMode.OFFBOARD, True),
    _S.TAKEOFF: (ControlSource.HOLD, FlightMode.OFFBOARD, True),
    _S.MISSION: (ControlSource.MPC_PLAN, FlightMode.OFFBOARD, True),
    _S.HOVER: (ControlSource.HOLD, FlightMode.OFFBOARD, True),
    _S.LANDING: (ControlSource.LAND, FlightMode.OFFBOARD, True),
    _S.DISARMED: (ControlSource.NONE, FlightMode.POSITION, False),
    _S.SAFE: (ControlSource.SAFE, FlightMode.POSITION, None),
}
_SENDING = frozenset({ControlSource.IDLE, ControlSource.MPC_PLAN, ControlSource.HOLD, ControlSource.LAND})
_WATCHED = frozenset({_S.ARMED, _S.TAKEOFF, _S.MISSION, _S.HOVER, _S.LANDING})  # watchdogs run here
_AIRBORNE = frozenset({_S.TAKEOFF, _S.MISSION, _S.HOVER, _S.LANDING})
_RANK = {_S.HOVER: 1, _S.DISARMED: 2, _S.SAFE: 3}  # how far down the ladder a watchdog target is

# Operator transitions: name -> {from: to}. Anything else is refused.
TRANSITIONS: dict[str, dict[State, State]] = {
    "arm": {_S.IDLE: _S.ARMED},
    "takeoff": {_S.ARMED: _S.TAKEOFF},
    "start_mission": {_S.TAKEOFF: _S.MISSION, _S.HOVER: _S.MISSION},
    "mission_finished": {_S.MISSION: _S.HOVER},
    "land": {_S.TAKEOFF: _S.LANDING, _S.MISSION: _S.LANDING, _S.HOVER: _S.LANDING},
    "landed": {_S.LANDING: _S.ARMED},
    "disarm": {_S.IDLE: _S.DISARMED, _S.ARMED: _S.DISARMED},
    "request_safe": {s: _S.SAFE for s in (_S.ARMED, _S.TAKEOFF, _S.MISSION, _S.HOVER, _S.LANDING)},
    "request_stop": {
        _S.IDLE: _S.DISARMED, _S.ARMED: _S.DISARMED,
        _S.TAKEOFF: _S.LANDING, _S.MISSION: _S.LANDING, _S.HOVER: _S.LANDING, _S.LANDING: _S.SAFE,
    },
}


def _age(now: float, t: float | None) -> float:
    return math.inf if t is None else now - t


class Supervisor:
    """The flight's safety state machine (module docstring: states, ladder, watchdogs).

    Args:
      clock: stamps the operator transitions' events (ticks use their own ``now``).
      n_joints: number of limb joints (0: no joint driver, no joint checks).
      watchdogs: thresholds. safe_action: what SAFE does.
    """

    def __init__(
        self,
        clock: Clock,
        *,
        n_joints: int,
        watchdogs: WatchdogConfig = WatchdogConfig(),
        safe_action: SafeActionConfig = SafeActionConfig(),
    ):
        if n_joints < 0:
            raise ValueError(f"n_joints must be >= 0, got {n_joints}")
        self.clock = clock
        self.n_joints = n_joints
        self.watchdogs = watchdogs
        self.safe_action = safe_action
        self._damping = JointCommand.damping(n_joints, safe_action.joint_damping_kd) if n_joints else None
        if self._damping is not None:  # shared by every Decision: make it immutable
            for a in dataclasses.astuple(self._damping):
                a.flags.writeable = False
        self._lock = threading.Lock()
        self._state = State.IDLE
        self._pending: list[Event] = []
        self._counts: collections.Counter[EventKind] = collections.Counter()
        self._fallbacks: collections.Counter[str] = collections.Counter()
        self._joints_latched = False
        self._command_faults = 0  # since the last state entry
        self._overruns_in_row = 0
        self._last: _Health | None = None

    # -- queries ----------------------------------------------------------------------------

    @property
    def state(self) -> State:
        return self._state

    @property
    def joints_damped(self) -> bool:
        """A joint fault has latched the joints into damping for the rest of the flight."""
        return self._joints_latched

    def counters(self) -> dict:
        """Every event kind's count (zeros included), fallbacks by ``"from->to"``, the state.
        JSON-serialisable."""
        with self._lock:
            return {
                "state": self._state.value,
                "events": {k.value: self._counts[k] for k in EventKind},
                "fallbacks": dict(sorted(self._fallbacks.items())),
                "joints_damped": self._joints_latched,
            }

    # -- operator transitions -----------------------------------------------------------------

    def arm(self) -> TransitionResult:
        """IDLE → ARMED (needs fresh odometry and healthy joints)."""
        return self._request("arm", self._needs_sensors)

    def takeoff(self) -> TransitionResult:
        """ARMED → TAKEOFF: climb to and hold the plan's start (needs sensors and a flight
        controller that reports armed and offboard, when it reports them)."""
        return self._request("takeoff", self._needs_takeoff)

    def start_mission(self) -> TransitionResult:
        """TAKEOFF or HOVER → MISSION (needs sensors and a usable MPC plan)."""
        return self._request("start_mission", self._needs_plan)

    def mission_finished(self) -> TransitionResult:
        """MISSION → HOVER: the plan is done; hold its end."""
        return self._request("mission_finished")

    def land(self) -> TransitionResult:
        """TAKEOFF, MISSION or HOVER → LANDING."""
        return self._request("land")

    def landed(self) -> TransitionResult:
        """LANDING → ARMED: touched down (land detector), rotors back to idle."""
        return self._request("landed")

    def disarm(self) -> TransitionResult:
        """IDLE or ARMED → DISARMED (never in the air: land first)."""
        return self._request("disarm")

    def request_safe(self, reason: str = "operator") -> TransitionResult:
        """ARMED … LANDING → SAFE: hand the vehicle to the flight controller now."""
        return self._request("request_safe", note=reason)

    def request_stop(self) -> TransitionResult:
        """Ctrl-C: on the ground → DISARMED, in the air → LANDING, while LANDING → SAFE;
        in SAFE or DISARMED it is accepted and changes nothing."""
        with self._lock:
            if self._state in (State.SAFE, State.DISARMED):
                return TransitionResult(True, self._state, self._state, f"stop: already {self._state.value}")
        return self._request("request_stop")

    # -- the tick -------------------------------------------------------------------------------

    def decide(self, now: float, inputs: TickInputs) -> Decision:
        """Evaluate the inputs at time ``now`` [s], run the watchdogs, and say what to send."""
        with self._lock:
            health = self._evaluate(now, inputs)
            self._last = health
            if self._state in _WATCHED:
                self._run_watchdogs(now, inputs, health)
            events = tuple(self._pending)
            self._pending.clear()
            state = self._state
            source, mode, armed = _OUTPUTS[state]
            if state is State.SAFE:
                mode = self.safe_action.flight_mode
            if not self.n_joints or state is State.IDLE:
                joint_action = JointAction.NONE
            elif state in (State.SAFE, State.DISARMED) or self._joints_latched:
                joint_action = JointAction.DAMPING
            else:
                joint_action = JointAction.FOLLOW_SOURCE
            return Decision(
                t=now, state=state, source=source, send_rotor_commands=source in _SENDING,
                flight_mode=mode, armed=armed, joint_action=joint_action,
                joint_command=self._damping if joint_action is JointAction.DAMPING else None,
                odometry_age_s=health.odometry_age_s, joint_age_s=health.joint_age_s,
                plan_age_s=health.plan_age_s, plan_usable=health.plan_usable, events=events,
            )

    # -- internals (called with the lock held) -------------------------------------------------

    def _evaluate(self, now: float, inputs: TickInputs) -> _Health:
        w = self.watchdogs
        odom_age = _age(now, inputs.odometry_t_received)
        plan_age = _age(now, inputs.plan_t_received)
        expired = inputs.plan_valid_until is None or now > inputs.plan_valid_until
        if self.n_joints:
            joint_age = _age(now, inputs.joint_t_received)
            joints_ok = joint_age <= w.joint_max_age_s and inputs.joint_error == 0
        else:
            joint_age, joints_ok = math.nan, True
        return _Health(
            odometry_age_s=odom_age, joint_age_s=joint_age, plan_age_s=plan_age,
            odometry_ok=odom_age <= w.odometry_max_age_s, joints_ok=joints_ok,
            plan_usable=plan_age <= w.plan_max_age_s and not expired, plan_expired=expired,
            fc_armed=inputs.fc_armed, fc_mode=inputs.fc_mode,
        )

    def _run_watchdogs(self, now: float, inputs: TickInputs, h: _Health) -> None:
        w, start = self.watchdogs, self._state
        targets: list[tuple[State, str]] = []
        down = State.HOVER if start is State.MISSION else State.SAFE  # one rung down

        def trip(kind: EventKind, message: str, target: State | None) -> None:
            self._record(now, kind, message)
            if target is not None:
                targets.append((target, f"{kind.value}: {message}"))

        if w.check_flight_controller and start in _AIRBORNE:
            if inputs.fc_armed is False:
                to = State.DISARMED if start is State.LANDING else State.SAFE
                trip(EventKind.FC_DISARMED, f"flight controller reports disarmed in {start.value}", to)
            elif inputs.fc_mode is not None and inputs.fc_mode is not FlightMode.OFFBOARD:
                trip(EventKind.FC_MODE_LOST, f"flight controller in {inputs.fc_mode.value}, not offboard; "
                     "stop sending rotor commands", State.SAFE)
        if not h.odometry_ok:
            trip(EventKind.ODOMETRY_STALE, f"odometry {_ms(h.odometry_age_s)} old "
                 f"(limit {_ms(w.odometry_max_age_s)})", State.SAFE)
        if self.n_joints and not self._joints_latched and not h.joints_ok:
            self._joints_latched = True
            to = State.HOVER if start is State.MISSION else None
            if inputs.joint_error != 0:
                trip(EventKind.JOINT_ERROR, f"joint driver error {inputs.joint_error}; joints damped", to)
            else:
                trip(EventKind.JOINT_STALE, f"joint state {_ms(h.joint_age_s)} old "
                     f"(limit {_ms(w.joint_max_age_s)}); joints damped", to)
        if start is State.MISSION and not h.plan_usable:
            if h.plan_age_s > w.plan_max_age_s:
                trip(EventKind.PLAN_STALE, f"MPC plan {_ms(h.plan_age_s)} old "
                     f"(limit {_ms(w.plan_max_age_s)})", State.HOVER)
            else:
                trip(EventKind.PLAN_EXPIRED, f"MPC plan ended at {inputs.plan_valid_until} s "
                     f"(now {now:.4f} s)", State.HOVER)
        if inputs.command_nonfinite:
            self._record(now, EventKind.COMMAND_NONFINITE, "non-finite command replaced")
        if inputs.command_out_of_range:
            self._record(now, EventKind.COMMAND_OUT_OF_RANGE, "command clamped to its limits")
        if inputs.command_nonfinite or inputs.command_out_of_range:
            self._command_faults += 1
            if self._command_faults >= w.command_fault_limit:
                trip(EventKind.COMMAND_FAULT_LIMIT, f"{self._command_faults} bad commands in "
                     f"{start.value} (limit {w.command_fault_limit})", down)
        if inputs.overrun:
            self._overruns_in_row += 1
            self._record(now, EventKind.OVERRUN, f"loop overrun ({self._overruns_in_row} in a row)")
            if self._overruns_in_row >= w.overrun_limit:
                self._overruns_in_row = 0
                trip(EventKind.OVERRUN_LIMIT, f"{w.overrun_limit} consecutive overruns", down)
        else:
            self._overruns_in_row = 0
        if targets:
            target, reason = max(targets, key=lambda tr: _RANK[tr[0]])
            self._enter(now, target, EventKind.FALLBACK, reason)

    def _enter(self, now: float, target: State, kind: EventKind, reason: str) -> None:
        previous = self._state
        self._state = target
        self._command_faults = 0
        if kind is EventKind.FALLBACK:
            self._fallbacks[f"{previous.value}->{target.value}"] += 1
        self._record(now, kind, f"{previous.value} -> {target.value}: {reason}")

    def _record(self, now: float, kind: EventKind, message: str) -> None:
        self._counts[kind] += 1
        self._pending.append(Event(now, kind, message))

    def _request(
        self, name: str, precondition: Callable[[State], str | None] | None = None, note: str = ""
    ) -> TransitionResult:
        now = self.clock.now()
        with self._lock:
            previous = self._state
            table = TRANSITIONS[name]
            if previous not in table:
                legal = ", ".join(s.value for s in table)
                message = f"{name}() refused in {previous.value}: legal only from {legal}"
            else:
                target = table[previous]
                why_not = precondition(target) if precondition else None
                if why_not is None:
                    self._enter(now, target, EventKind.TRANSITION, name + (f" ({note})" if note else ""))
                    return TransitionResult(True, previous, target, f"{name}: {previous.value} -> {target.value}")
                message = f"{name}() refused in {previous.value}: {why_not}"
            self._record(now, EventKind.REFUSED, message)
            return TransitionResult(False, previous, previous, message)

    def _needs_sensors(self, _target: State) -> str | None:
        h, w = self._last, self.watchdogs
        if h is None:
            return "no tick evaluated yet (call decide() first)"
        if not h.odometry_ok:
            return f"odometry {_ms(h.odometry_age_s)} old (limit {_ms(w.odometry_max_age_s)})"
        if self._joints_latched:
            return "the joints are latched in damping after a joint fault"
        if not h.joints_ok:
            return f"joint state unhealthy (age {_ms(h.joint_age_s)}, limit {_ms(w.joint_max_age_s)}, or driver error)"
        return None

    def _needs_takeoff(self, target: State) -> str | None:
        why_not = self._needs_sensors(target)
        if why_not is None and self._last.fc_armed is False:
            why_not = "the flight controller reports disarmed"
        if why_not is None and self._last.fc_mode not in (None, FlightMode.OFFBOARD):
            why_not = f"the flight controller is in {self._last.fc_mode.value}, not offboard"
        return why_not

    def _needs_plan(self, target: State) -> str | None:
        why_not = self._needs_sensors(target)
        h = self._last
        if why_not is None and not h.plan_usable:
            if h.plan_expired:
                why_not = "no MPC plan, or the plan has ended"
            else:
                why_not = f"MPC plan {_ms(h.plan_age_s)} old (limit {_ms(self.watchdogs.plan_max_age_s)})"
        return why_not


def _ms(t_s: float) -> str:
    return f"{t_s * 1e3:.1f} ms"


@dataclasses.dataclass(frozen=True)
class CommandCheck:
    """A command after :func:`clamp_command`, and what was wrong with it."""

    value: np.ndarray
    nonfinite: bool
    out_of_range: bool


def clamp_command(u: np.ndarray, lower: np.ndarray, upper: np.ndarray, replacement: np.ndarray) -> CommandCheck:
    """Make a command safe to send: non-finite elements become ``replacement`` (e.g. the
    hover thrust, or the last good command), the rest is clipped to ``[lower, upper]``.
    Report both faults in the next :class:`TickInputs` so the supervisor counts them."""
    u = np.asarray(u, dtype=float)
    finite = np.isfinite(u)
    out = np.where(finite, u, replacement)
    clipped = np.clip(out, lower, upper)
    return CommandCheck(clipped, nonfinite=not bool(finite.all()), out_of_range=bool(np.any(clipped != out)))
