"""One flight: the 400 Hz tracking loop, the MPC worker, the supervisor and the log, composed.

The same code flies the software-in-the-loop vehicle and the real robot: a :class:`Flight`
talks to a :class:`Vehicle` (a :class:`~.interfaces.FlightController` and, for a robot with
limbs, a :class:`~.interfaces.JointDriver`) and nothing else.

The flight, in supervisor states (:mod:`.supervisor`)::

    wait for odometry (and joints) -> ARMED (offboard + armed requested, joints enabled)
    -> TAKEOFF: the hover-hold LQR holds the plan's start; the MPC worker already solves at
       mission time 0, so its plan is converged when the mission starts
    -> MISSION: the MPC plan, interpolated at the tick's mission time, with its Riccati gains
    -> HOVER at the plan's end (hold LQR) -> LANDING (hold point descending) -> ARMED
    -> disarm -> DISARMED

Each tracking tick (absolute deadlines, :class:`~.scheduler.RateScheduler`): read the
newest odometry (through :class:`~.odometry_gate.OdometryGate`: a rejected sample is never
used, so its age grows), joint state and plan; ask the supervisor; compute the control of
the source it names; check and clamp it (:func:`~.supervisor.clamp_command`); send rotor
thrusts and the joint command; log; record timings. The MPC runs in
:class:`~.mpc_worker.MPCWorker`'s thread. Nothing in the tick blocks on I/O, and no
exception leaves it: a failing tick sends the safe action and the flight ends in SAFE.

Times: ``now`` is the runtime clock [s]; mission time ``tau = now - t_mission_start`` [s]
(0 before the mission starts).
"""

from __future__ import annotations

import dataclasses
import gc
import os
import threading
import time
import traceback

import numpy as np

from .clock import Clock, MonotonicClock
from .interfaces import FlightController, FlightMode, JointCommand, JointDriver, Odometry
from .mpc_worker import MPCWorker
from .odometry_gate import OdometryGate, OdometryVerdict
from .plan import Plan, PlanSource, Tracker, hover_state
from .realtime import configure_realtime
from .scheduler import PeriodicSummary, RateScheduler, Tick, TimingStats
from .supervisor import ControlSource, JointAction, State, Supervisor, TickInputs, WatchdogConfig, clamp_command


@dataclasses.dataclass(frozen=True)
class Vehicle:
    """What a flight commands: a flight controller and, for robots with limbs, a joint driver."""

    flight_controller: FlightController
    joints: JointDriver | None = None
    #: the transports' input lock (e.g. ``SilLink.input_lock``): the loop holds it while it
    #: reads its inputs and stamps the tick, so each tick sees exactly the inputs received
    #: before its time stamp (what makes a replay exact); None: no such guarantee
    input_lock: object | None = None


@dataclasses.dataclass(frozen=True)
class FlightConfig:
    """Settings of a flight.

    Attributes:
      tracking_rate_hz, mpc_rate_hz: loop rates (Borinot: 400 and 100).
      tracking_mode: ``"riccati"`` (the plan's gains) | ``"pd"``.
      takeoff_hold_s: hold at the plan's start before the mission starts [s].
      hover_after_s: hold at the plan's end before landing [s].
      landing_speed_mps: descent speed of the landing hold point [m/s].
      ground_z_m: world height of the ground [m] (landing ends there).
      sensor_timeout_s: wait this long for the first odometry / joint state [s].
      proof_of_life_hz: rate of the offboard keep-alive.
      watchdogs: the supervisor's thresholds.
      max_duration_s: the flight is stopped (landing) after this long [s].
      arming_timeout_s: armed but not yet taking off (the flight controller has not reported
        armed and offboard) for this long [s]: the flight is aborted on the ground; in the
        take-off hover without a usable MPC plan this long after ``takeoff_hold_s``: it lands.
      mpc_enabled: False: no MPC worker; the hold LQR hovers at the plan's start for the
        mission's duration, then lands (a baseline of the loop without a solve beside it).
      disarm_confirm_s: after the loop ends DISARMED, wait at most this long for the flight
        controller to report disarmed and to acknowledge every pending command [s]; a flight
        whose disarm is not confirmed in time ends with ``status="fallback"`` and says so.
      realtime_priority: SCHED_FIFO priority of the loop thread (only; the MPC and receive
        threads keep the normal policy, so the loop pre-empts a solve at once), with
        ``gc.freeze``; None: the normal scheduler. Where not permitted the flight goes on
        and the report says why (:func:`~.realtime.configure_realtime`).
    """

    tracking_rate_hz: float = 400.0
    mpc_rate_hz: float = 100.0
    tracking_mode: str = "riccati"
    takeoff_hold_s: float = 1.0
    hover_after_s: float = 1.0
    landing_speed_mps: float = 0.5
    ground_z_m: float = -0.5
    sensor_timeout_s: float = 5.0
    proof_of_life_hz: float = 10.0
    watchdogs: WatchdogConfig = WatchdogConfig()
    max_duration_s: float = 120.0
    realtime_priority: int | None = 80
    arming_timeout_s: float = 5.0
    mpc_enabled: bool = True
    disarm_confirm_s: float = 2.0


@dataclasses.dataclass
class FlightReport:
    """What a flight did (JSON-ready through :meth:`as_dict`)."""

    status: str
    final_state: str
    pos_rms_m: float
    pos_max_m: float
    loop_period_ms: dict
    loop_lateness_ms: dict
    compute_ms: dict
    overruns: int
    mpc_solve_ms: dict
    mpc_ticks: int
    mpc_deadline_misses: int
    fallbacks: int
    supervisor: dict
    odometry: dict
    mission_s: float
    error: str | None = None
    realtime: dict | None = None
    stopped: bool = False  # the operator stopped the flight (Ctrl-C / SIGTERM)
    last_events: list | None = None  # the supervisor's last 20 events (why a flight ended where it did)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


_OFFBOARD_STATES = (State.ARMED, State.TAKEOFF, State.MISSION, State.HOVER, State.LANDING)


@dataclasses.dataclass
class _LoopMemory:
    """What the tracking loop remembers between ticks."""

    hold_point: np.ndarray
    u_last: np.ndarray
    t_start: float | None = None
    phase_t: float = 0.0
    last_state: State | None = None
    touched_down: bool = False
    requested_mode: FlightMode | None = None
    requested_armed: bool | None = None
    bad_command: tuple[bool, bool] = (False, False)
    last_request_t: float = float("-inf")


def _percentiles_ms(values) -> dict:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": float("nan"), "p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"median": float(np.median(v)), "p50": float(np.median(v)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max())}


class Flight:
    """Flies ``mpc`` along its reference on ``vehicle``.

    Args:
      vehicle: the transports. mpc: a compiled :class:`borinot_jax.mpc.MPC` (its reference
        is the mission). model: the robot model (bounds, hover LQR). x_ref (M+1, nx), dt_ref:
        the offline trajectory (for the hold points and the tracking error).
      clock: the runtime clock. logger: a :class:`~.log.FlightLogger` or None.
      config: :class:`FlightConfig`.
      foxglove: a :class:`~.foxglove.FoxgloveScene` whose channels the logger has: the robot's
        scene is logged at start and its transforms and thrust arrows at
        ``foxglove.TF_RATE_HZ`` (Foxglove's 3D panel); None: not logged.
    """

    def __init__(self, vehicle: Vehicle, mpc, model, x_ref, dt_ref: float, *, clock: Clock | None = None,
                 logger=None, config: FlightConfig = FlightConfig(), progress=None, foxglove=None):
        from borinot_jax.mpc.hover import hover_lqr_gain

        self.vehicle, self.mpc, self.model, self.config = vehicle, mpc, model, config
        # No busy wait before a deadline: in one process the spin holds the GIL the MPC thread
        # needs (measured: the normal scheduler's solves went from ~5 ms to ~0.5 s median).
        self.clock = clock or MonotonicClock(spin_s=0.0)
        self.logger = logger
        self.foxglove = foxglove if logger is not None else None
        self._progress = progress or (lambda message: None)
        self.x_ref = np.asarray(x_ref, float)
        self.dt_ref = float(dt_ref)
        self.nr, self.nj = int(model.nr), int(model.nj)
        self.u_lb, self.u_ub = np.asarray(model.u_lb, float), np.asarray(model.u_ub, float)
        self.horizon = mpc.config.horizon
        self.u_hover, self.K_hover = hover_lqr_gain(model, self.x_ref[0], mpc.config.dt)
        self.tracker = Tracker(self.u_lb, self.u_ub, mpc.config.dt, config.tracking_mode, self.u_hover, self.K_hover,
                               np.dtype(mpc.params.reference.xs.dtype))
        self.supervisor = Supervisor(self.clock, n_joints=self.nj, watchdogs=config.watchdogs)
        self.gate = OdometryGate()
        self.stats = TimingStats(capacity=int(config.tracking_rate_hz * 600))
        self._plan: Plan | None = None
        self._estimate: tuple[np.ndarray, float] | None = None
        self._t_mission: float | None = None
        self._mission_done = False
        self._odometry: Odometry | None = None
        self._last_odometry_seen: Odometry | None = None
        self._odometry_logged = self._joints_logged = None
        self._stop_requests = 0
        self._stops_total = 0
        self._input_lock = vehicle.input_lock if vehicle.input_lock is not None else threading.Lock()
        self.worker = MPCWorker(mpc, self.clock, config.mpc_rate_hz, self._worker_estimate, self._publish_plan,
                                self._worker_failed, self._log_mpc_input)
        self.errors: list[str] = []
        self.events: list[str] = []  # the supervisor's events as logged ("kind: message")
        self.mission_s = self.dt_ref * (len(self.x_ref) - 1)
        self._proof_of_life_every = max(1, int(round(config.tracking_rate_hz / config.proof_of_life_hz)))
        self._track_samples: list[tuple[float, np.ndarray]] = []

    # -- worker side ------------------------------------------------------------------------

    def _worker_estimate(self):
        return self._estimate

    def _publish_plan(self, plan: Plan) -> None:
        with self._input_lock:  # stamped when it becomes visible to the loop
            plan = dataclasses.replace(plan, t_received=self.clock.now())
            self._plan = plan
        if self.logger is not None:
            self.logger.log("/mpc/plan", plan.t_received, {
                "t": plan.t0, "tick": plan.tick, "t_received": plan.t_received, "dt_s": plan.dt,
                "solve_ms": plan.solve_ms, "status": plan.status, "iterations": plan.iterations, "cost": plan.cost,
                "states": np.asarray(plan.xs),
                "controls": np.asarray(plan.us)})

    def _log_mpc_input(self, tick: int, x, tau: float) -> None:
        if self.logger is not None:
            self.logger.log("/mpc/input", self.clock.now(), {"tick": tick, "x": np.asarray(x), "tau_s": float(tau)})

    def _worker_failed(self, text: str) -> None:
        self.errors.append(text)
        if self.logger is not None:
            self.logger.log("/supervisor", self.clock.now(), {"state": self.supervisor.state.value,
                                                               "events": ["mpc_worker_died"], "reason": text})

    # -- operator ---------------------------------------------------------------------------

    def request_stop(self) -> None:
        """Ctrl-C / SIGTERM: land (a second request: the safe action). Thread- and signal-safe."""
        self._stop_requests += 1
        self._stops_total += 1

    # -- the loop ---------------------------------------------------------------------------

    def _state_estimate(self, odom: Odometry, joints) -> np.ndarray | None:
        if self.nj and joints is None:
            return None
        qj = joints.position_rad if self.nj else np.zeros(0)
        dqj = joints.velocity_radps if self.nj else np.zeros(0)
        return np.concatenate([odom.position_m, odom.quaternion_xyzw, qj, odom.velocity_mps,
                               odom.angular_velocity_radps, dqj])

    def _read_odometry(self) -> Odometry | None:
        odom = self.vehicle.flight_controller.latest_odometry()
        if odom is not None and odom is not self._last_odometry_seen:
            self._last_odometry_seen = odom
            if self.gate.check(odom) is OdometryVerdict.ACCEPTED:
                self._odometry = odom
        return self._odometry

    def _wait_for_sensors(self) -> bool:
        deadline = self.clock.now() + self.config.sensor_timeout_s
        while self.clock.now() < deadline:
            odom = self.vehicle.flight_controller.latest_odometry()
            joints = self.vehicle.joints.latest() if self.vehicle.joints is not None else None
            if odom is not None and (not self.nj or joints is not None):
                return True
            time.sleep(0.005)
        return False

    def run(self) -> FlightReport:
        """Fly: blocks until DISARMED or SAFE (or a stop); returns the report."""
        cfg = self.config
        if not self._wait_for_sensors():
            return self._report("no_sensors", f"no odometry{' / joint state' if self.nj else ''} within "
                                              f"{cfg.sensor_timeout_s:g} s")
        self.start()
        gc.collect()  # a full collection holds the GIL for ~0.25 s: before any thread has a deadline
        gc.freeze()
        if cfg.mpc_enabled:
            self.worker.start(warm_up=(self.x_ref[0], 0.0))
        self.realtime = configure_realtime(priority=cfg.realtime_priority, lock_memory=False, freeze_gc=False)
        if cfg.realtime_priority is not None and not self.realtime.all_applied:
            self._progress(self.realtime.message())
        sched = RateScheduler(self.clock, cfg.tracking_rate_hz)
        # The cyclic garbage collector stops every thread while it runs (measured: 60-280 ms
        # stalls of the loop and the solve mid-flight); off for the flight, a young-generation
        # pass each second (about 1 ms) keeps memory bounded, a full one afterwards.
        gc_was_enabled = gc.isenabled()
        gc.disable()
        try:
            while self.tick(sched.wait_next()):
                pass
        except Exception:  # noqa: BLE001 - never leave the vehicle with a stale command
            self.errors.append(traceback.format_exc())
            self._safe_action()
        finally:
            self.worker.stop()
            if gc_was_enabled:
                gc.enable()
            if cfg.realtime_priority is not None and hasattr(os, "sched_setscheduler"):
                try:  # back to the normal policy for whatever this thread does next
                    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
                except OSError:
                    pass
        if self.supervisor.state is State.DISARMED and self._loop.requested_armed is False:  # a disarm was sent
            self._confirm_disarmed()
        return self.finish()

    def _confirm_disarmed(self) -> bool:
        """Wait (at most ``disarm_confirm_s``) until the flight controller's latest status says
        disarmed (the newest one received: after an armed one it can only be newer than the
        request) and no command awaits its acknowledgement (links that track acknowledgements:
        MAVLink); the loop has already stopped, so the request's retries are the link's own.
        Not confirmed in time: an error in the report."""
        fc = self.vehicle.flight_controller
        deadline = self.clock.now() + self.config.disarm_confirm_s
        pending = getattr(fc, "pending_commands", lambda: [])
        while True:
            status = fc.latest_status()
            disarmed = status is not None and not status.armed
            waiting = pending()
            if disarmed and not waiting:
                return True
            if self.clock.now() >= deadline:
                break
            time.sleep(0.01)
        self.errors.append(f"the flight controller did not confirm the disarm within "
                           f"{self.config.disarm_confirm_s:g} s (status: {status}; commands awaiting an "
                           f"acknowledgement: {waiting})")
        return False

    def finish(self) -> FlightReport:
        fell_back = any(self.supervisor.counters()["fallbacks"].values())
        status = "ok" if self.supervisor.state is State.DISARMED and not self.errors and not fell_back else "fallback"
        return self._report(status, self.errors[-1] if self.errors else None)

    def start(self) -> None:
        """Prepare the loop: compile the tracker's programs, reset the loop's memory.
        (:meth:`run` calls it; a replay calls it, then :meth:`tick` per recorded tick.)"""
        from borinot_jax.mpc.hover import hold_plan

        jd = self.vehicle.joints
        xs, us, K = hold_plan(self.x_ref[0], self.u_hover, self.K_hover, self.horizon, self.nj)
        self.tracker.warm_up(Plan(xs, us, K, 0.0, self.mpc.config.dt, PlanSource.HOLD, 0.0), self.x_ref[0])
        odom = self.vehicle.flight_controller.latest_odometry()
        if odom is not None:
            x = self._state_estimate(odom, jd.latest() if jd else None)
            if x is not None:
                self._estimate = (x, 0.0)
        self._summary = PeriodicSummary(self.stats, 1.0, sink=self._log_timing)
        if self.logger is not None:
            self.logger.log("/offline_plan", self.clock.now(), {"dt_s": self.dt_ref, "states": self.x_ref,
                                                                 "controls": np.asarray(self.mpc.params.reference.us)})
            if self.foxglove is not None:  # the meshes, once, before the loop has a deadline
                self.logger.log("/foxglove/scene", self.clock.now(), self.foxglove.scene(self.clock.now()))
        self._loop = _LoopMemory(hold_point=hover_state(self.x_ref[0], self.nj),
                                 u_last=np.concatenate([self.u_hover[: self.nr], np.zeros(self.nj)]))
        self.vehicle.flight_controller.send_proof_of_life()
        if jd is not None:
            jd.enable()

    def tick(self, tick: Tick) -> bool:
        """One tracking tick (see the module docstring); False once the flight is over."""
        cfg, m = self.config, self._loop
        fc, jd = self.vehicle.flight_controller, self.vehicle.joints
        t_compute = self.clock.now()
        # -- inputs; `now` is stamped after reading them (a replay feeds every input received by then)
        with self._input_lock:
            odom = self._read_odometry()
            joints = jd.latest() if jd is not None else None
            status = fc.latest_status()
            plan = self._plan
            stop = self._stop_requests > 0
            now = self.clock.now()
        if m.t_start is None:
            m.t_start = now
            m.phase_t = now
        x = self._state_estimate(odom, joints) if odom is not None else None
        tau = 0.0 if self._t_mission is None else now - self._t_mission
        # The MPC solves from take-off (so its plan has converged when the mission starts) to
        # the mission's end; the hold LQR flies the rest, and the worker idles.
        if self._mission_done or self.supervisor.state in (State.LANDING, State.SAFE, State.DISARMED):
            self._estimate = None
        elif x is not None:
            self._estimate = (x, max(tau, 0.0))
        t_base = now if self._t_mission is None else self._t_mission
        inputs = TickInputs.from_messages(
            odom, joints, status, plan_t_received=None if plan is None else plan.t_received,
            plan_valid_until=None if plan is None else t_base + plan.valid_until,
            command_nonfinite=m.bad_command[0], command_out_of_range=m.bad_command[1], overrun=tick.overrun)
        # -- operator script (phase changes) and stop requests
        state = self.supervisor.state
        if stop:
            self._stop_requests -= 1
            self.supervisor.request_stop()
        elif now - m.t_start > cfg.max_duration_s and state in (State.TAKEOFF, State.MISSION, State.HOVER):
            self.supervisor.land()
        elif state is State.IDLE:
            self.supervisor.arm()
        elif state is State.ARMED and m.touched_down:
            fc.arm(False)
            m.requested_armed = False
            self.supervisor.disarm()
        elif state is State.ARMED and now - m.phase_t > cfg.arming_timeout_s:
            self.errors.append(f"the flight controller did not report armed and offboard within "
                               f"{cfg.arming_timeout_s:g} s (status: {status})")
            self.supervisor.request_stop()  # on the ground: disarm
        elif state is State.ARMED:
            # ask (again every 0.5 s: a request may be refused or lost) until the flight
            # controller reports armed and offboard
            retry = now - m.last_request_t >= 0.5
            offboard = status is not None and status.mode is FlightMode.OFFBOARD
            if m.requested_mode is not FlightMode.OFFBOARD or (retry and not offboard):
                fc.request_mode(FlightMode.OFFBOARD)
                m.requested_mode, m.last_request_t = FlightMode.OFFBOARD, now
            if m.requested_armed is not True or (retry and (status is None or not status.armed)):
                fc.arm(True)
                m.requested_armed, m.last_request_t = True, now
            self.supervisor.takeoff()
        elif state is State.TAKEOFF and not cfg.mpc_enabled:
            if now - m.phase_t >= cfg.takeoff_hold_s + self.mission_s:
                self.supervisor.land()
        elif state is State.TAKEOFF and now - m.phase_t > cfg.takeoff_hold_s + cfg.arming_timeout_s:
            plan_age = "none" if plan is None else f"{1e3 * (now - plan.t_received):.1f} ms old"
            self.errors.append(f"no usable MPC plan {cfg.arming_timeout_s:g} s after the take-off hold (plan: "
                               f"{plan_age}; worker alive: {self.worker.alive}; {self.worker.error or ''})")
            self.supervisor.land()
        elif state is State.TAKEOFF and now - m.phase_t >= cfg.takeoff_hold_s:
            if self.supervisor.start_mission():
                self._t_mission = now
                tau = 0.0
        elif state is State.MISSION and tau >= self.mission_s:
            self._mission_done = bool(self.supervisor.mission_finished())
        elif state is State.HOVER and now - m.phase_t >= cfg.hover_after_s:
            self.supervisor.land()
        elif state is State.LANDING and x is not None and x[2] <= cfg.ground_z_m + 0.02:
            m.touched_down = bool(self.supervisor.landed())
        decision = self.supervisor.decide(now, inputs)
        self.events.extend(f"{e.kind.value}: {e.message}" for e in decision.events)
        if decision.state is not m.last_state:
            m.phase_t = now
            if decision.state in (State.HOVER, State.LANDING, State.TAKEOFF):
                m.hold_point = self._hold_point(decision.state, x)
            self._progress(f"{decision.state.value} (t = {now - m.t_start:.2f} s)")
            m.last_state = decision.state
        # -- flight-controller requests
        if decision.flight_mode is not None and decision.flight_mode is not m.requested_mode:
            fc.request_mode(decision.flight_mode)
            m.requested_mode = decision.flight_mode
        if decision.armed is not None and decision.armed is not m.requested_armed:
            fc.arm(decision.armed)
            m.requested_armed = decision.armed
        if tick.index % self._proof_of_life_every == 0 and decision.state in _OFFBOARD_STATES:
            fc.send_proof_of_life()  # the offboard stream PX4 wants before and while in offboard
        # -- the control
        u = None
        src = decision.source
        if x is not None and src is ControlSource.MPC_PLAN and plan is not None:
            u = self.tracker(plan, x, tau)
        elif x is not None and src is ControlSource.HOLD:
            u = self.tracker.hold(m.hold_point, x)
        elif x is not None and src is ControlSource.LAND:
            target = m.hold_point.copy()
            target[2] = max(cfg.ground_z_m, m.hold_point[2] - cfg.landing_speed_mps * (now - m.phase_t))
            u = self.tracker.hold(target, x)
        elif src is ControlSource.IDLE:
            u = np.zeros(self.nr + self.nj)
        if u is not None:
            check = clamp_command(u, self.u_lb, self.u_ub, m.u_last)
            u = check.value
            m.bad_command = (check.nonfinite, check.out_of_range)
            m.u_last = u
        else:
            m.bad_command = (False, False)
        # -- send (rotor commands are stamped with the sample time of the odometry they use)
        if decision.send_rotor_commands and u is not None:
            fc.send_rotor_thrusts(u[: self.nr], odom.t_sample if odom is not None else now)
        joint_command = None
        if jd is not None:
            if decision.joint_action is JointAction.DAMPING:
                joint_command = decision.joint_command
            elif decision.joint_action is JointAction.FOLLOW_SOURCE and u is not None:
                z = np.zeros(self.nj)
                joint_command = JointCommand(u[self.nr:], z, z, z, z)
            if decision.state is State.SAFE and joint_command is None:
                joint_command = self._damping()
            if joint_command is not None:
                jd.send(joint_command)
        compute_s = self.clock.now() - t_compute
        plan_age = decision.plan_age_s if decision.state is State.MISSION else float("nan")  # in use only there
        self.stats.record(tick.lateness_s, compute_s, tick.period_s, decision.odometry_age_s,
                          decision.joint_age_s, plan_age, overrun=tick.overrun)
        if self._summary.poll(now) is not None and not gc.isenabled():
            gc.collect(0)
        if decision.state is State.MISSION and x is not None:
            self._track_samples.append((tau, x[:3].copy()))
        self._log_tick(now, tick, stop, u, decision, tau, joints, joint_command, m.bad_command[1])
        return decision.state not in (State.DISARMED, State.SAFE)

    def _damping(self) -> JointCommand:
        return JointCommand.damping(self.nj, self.supervisor.safe_action.joint_damping_kd)

    def _safe_action(self) -> None:
        try:
            self.vehicle.flight_controller.request_mode(FlightMode.POSITION)
            if self.vehicle.joints is not None:
                self.vehicle.joints.send(self._damping())
            self.supervisor.request_safe("exception in the control loop")
        except Exception:  # noqa: BLE001
            self.errors.append(traceback.format_exc())

    def _hold_point(self, state: State, x) -> np.ndarray:
        """The hover a hold state holds: the plan's start (take-off), the plan's end (the
        hover after a completed mission), else where the vehicle is (landing, fallbacks)."""
        if state is State.TAKEOFF or x is None:
            return hover_state(self.x_ref[0] if state is State.TAKEOFF else self.x_ref[-1], self.nj)
        if state is State.HOVER and self._t_mission is not None and self._mission_done:
            return hover_state(self.x_ref[-1], self.nj)
        return hover_state(x, self.nj)

    # -- logging and the report -------------------------------------------------------------

    def _log_timing(self, summary: dict) -> None:
        if self.logger is None:
            return

        def ms(q):
            v = summary.get(q) or {}
            return {k: (None if v.get(k) is None else 1e3 * v[k]) for k in ("p50", "p99", "max")}

        self.logger.log("/timing", self.clock.now(), {
            "window_s": 1.0, "ticks": summary["ticks"], "overruns": summary["overruns"],
            "wake_late_ms": ms("wake_lateness_s"), "compute_ms": ms("compute_s"), "period_ms": ms("period_s"),
            "input_age_ms": {q[:-6]: ms(q) for q in ("odometry_age_s", "joint_age_s", "plan_age_s")}})

    def _log_tick(self, now, tick, stop, u, decision, tau, joints, joint_command, clamped) -> None:
        log = self.logger
        if log is None:
            return
        log.log("/loop", now, {"t": now, "index": tick.index, "lateness_s": tick.lateness_s, "period_s": tick.period_s,
                               "overrun": tick.overrun, "skipped": tick.skipped, "stop": stop})
        if self._odometry is not None and self._odometry is not self._odometry_logged:
            self._odometry_logged = self._odometry
            log.log("/odometry", now, self._odometry)
        if joints is not None and joints is not self._joints_logged:
            self._joints_logged = joints
            log.log("/joint_state", now, joints)
        if u is not None and decision.send_rotor_commands:
            log.log("/commands/rotors", now, {"thrust_n": u[: self.nr], "source": decision.source.value,
                                              "clamped": int(clamped), "tau": tau})
        if joint_command is not None:
            log.log("/commands/joints", now, joint_command)
        fox = self.foxglove
        if fox is not None and self._odometry is not None and fox.due(now):
            q = joints.position_rad if joints is not None else (
                self._joints_logged.position_rad if self._joints_logged is not None else np.zeros(self.nj))
            log.log("/foxglove/tf", now, fox.transforms(now, self._odometry.position_m, self._odometry.quaternion_xyzw, q))
            if u is not None and decision.send_rotor_commands:
                log.log("/foxglove/thrust", now, fox.thrust_arrows(now, u[: self.nr]))
        if decision.events:
            log.log("/supervisor", now, {"state": decision.state.value,
                                         "events": self.events[len(self.events) - len(decision.events):]})

    def _report(self, status: str, error: str | None = None) -> FlightReport:
        err = np.full(1, np.nan)
        if self._track_samples:
            taus = np.array([s[0] for s in self._track_samples])
            pos = np.array([s[1] for s in self._track_samples])
            t_ref = self.dt_ref * np.arange(len(self.x_ref))
            ref = np.stack([np.interp(taus, t_ref, self.x_ref[:, k]) for k in range(3)], axis=1)
            err = np.linalg.norm(pos - ref, axis=1)
        s = self.stats
        ms = lambda name: 1e3 * s.values(name)  # noqa: E731
        counters = self.supervisor.counters()
        fallbacks = int(sum(counters["fallbacks"].values()))
        return FlightReport(
            status=status, final_state=self.supervisor.state.value,
            pos_rms_m=float(np.sqrt(np.mean(err**2))), pos_max_m=float(np.max(err)),
            loop_period_ms=_percentiles_ms(ms("period_s")), loop_lateness_ms=_percentiles_ms(ms("wake_lateness_s")),
            compute_ms=_percentiles_ms(ms("compute_s")), overruns=int(s.overruns_total),
            mpc_solve_ms=_percentiles_ms(self.worker.solve_ms), mpc_ticks=self.worker.ticks,
            mpc_deadline_misses=self.worker.deadline_misses, fallbacks=fallbacks, supervisor=counters,
            realtime=self.realtime.as_dict() if getattr(self, "realtime", None) is not None else None,
            stopped=self._stops_total > 0, last_events=self.events[-20:], odometry=self.gate.counts(),
            mission_s=float(self.mission_s), error=error,
        )
