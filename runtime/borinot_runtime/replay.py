"""``borinot replay FILE.mcap``: re-run a recorded flight through the same code, deterministically.

The log of ``borinot fly --log`` holds every input the runtime received and every decision
point it had:

- ``/inputs/raw``: each datagram as received, with its receive time;
- ``/loop``: each tracking tick's time, scheduler wake-up and operator stop;
- ``/mpc/input``: what each MPC tick solved from (state estimate, mission time);
- ``/mpc/plan``: when each plan was published;
- ``/offline_plan`` and ``/meta``: the trajectory, the robot and the settings.

A replay rebuilds the controller from ``/meta`` and ``/offline_plan`` and runs on a
:class:`~.clock.FakeClock`, as fast as it can. It feeds the datagrams through the same
decoding link (:class:`~.transports.sil_udp.SilLink`, its socket unused) at their receive
times, and re-solves the MPC ticks in order on their recorded inputs
(:func:`~.mpc_worker.mpc_tick`, the worker's own function). Each plan is handed over at its
recorded publication time, and each tick runs :meth:`~.flight.Flight.tick` at its recorded
time.

It reports how far the recomputed commands, plans and supervisor events are from the
recorded ones. On the same machine and versions they agree to round-off (the deterministic
regression test of a real run). A change of controller, tracker or supervisor shows up as a
deviation, which is the point of the check.
"""

from __future__ import annotations

import dataclasses
import heapq

import numpy as np

from .transports.sil_udp import SilLink


@dataclasses.dataclass
class ReplayReport:
    """Deviations of a replay from its log (JSON-ready via :meth:`as_dict`)."""

    ticks: int
    rotor_commands: int
    joint_commands: int
    max_thrust_deviation_n: float
    max_torque_deviation_nm: float
    commands_missing: int
    commands_extra: int
    plans: int
    max_plan_control_deviation: float
    events_match: bool  # the supervisor's events (transitions, watchdog trips, refusals) are the same
    recorded_events: list
    replayed_events: list
    tolerance: float

    @property
    def ok(self) -> bool:
        worst = max(self.max_thrust_deviation_n, self.max_torque_deviation_nm, self.max_plan_control_deviation)
        return bool(self.events_match and worst <= self.tolerance and not self.commands_missing
                    and not self.commands_extra)

    def as_dict(self) -> dict:
        return {**dataclasses.asdict(self), "ok": self.ok}


class _CapturingLink(SilLink):
    """A SilLink whose sends are captured, not sent: a replay talks to no vehicle. Its
    socket is bound but unused; datagrams enter through ``_handle`` as if received."""

    def __init__(self, nr: int, nj: int, clock):
        super().__init__(nr, nj, clock=clock, vehicle_port=1)
        self.sent: list = []

    def send(self, msg) -> bool:
        self.sent.append((self.clock.now(), msg))
        return True


def _events(records) -> list[str]:
    """The supervisor's events of the flight loop, in order (the worker's own notes aside)."""
    return [e for _, r in records for e in (r.get("events") or []) if isinstance(e, str) and ": " in e]


def replay_log(path, *, tolerance: float = 1e-9, tracking: str | None = None, progress=print) -> ReplayReport:
    """Replay the flight log at ``path``; see the module docstring.

    Args:
      path: the log file, or a :class:`~.log.FlightLog` already read.
      tolerance: largest deviation [N, N m, controls] that still counts as the same.
      tracking: override the recorded tracking mode (a deliberately different controller:
        the replay must then disagree).
    """
    from borinot_jax import dynamics as bd
    from borinot_jax import mpc as bm

    from .clock import FakeClock
    from .flight import Flight, FlightConfig, Vehicle
    from .log import FlightLog, read_log
    from .mpc_worker import mpc_tick, plan_of
    from .scheduler import Tick
    from .supervisor import WatchdogConfig

    log = path if isinstance(path, FlightLog) else read_log(path)
    meta = log.topic("/meta")[-1][1]
    offline = log.topic("/offline_plan")
    if not offline or not log.count("/loop"):
        raise ValueError(f"{path}: not a replayable flight log (no /offline_plan or /loop: written by an older "
                         "runtime, or cut before the flight started)")
    sources = {r.get("source", "sil") for _, r in log.topic("/inputs/raw")} - {"sil"}
    if sources:  # their samples are logged (CDR, MAVLink bytes), but only the SIL link decodes in a replay yet
        raise ValueError(f"{path}: the flight controller was reached over {', '.join(sorted(sources))}; a replay "
                         "re-decodes only logs of 'borinot fly --sim' (the SIL link) today")
    cfg = meta.get("config") or {}
    flight_cfg = dict(cfg.get("flight") or {})
    flight_cfg["watchdogs"] = WatchdogConfig(**flight_cfg.get("watchdogs", {}))
    if tracking is not None:
        flight_cfg["tracking_mode"] = tracking
    config = FlightConfig(**flight_cfg)
    off = offline[-1][1]
    xs, us, dt = np.asarray(off["states"], float), np.asarray(off["controls"], float), float(off["dt_s"])
    desc = bd.load_description(meta["platform"])
    model = bd.build_model(desc)
    u_hover = np.asarray(bd.hover_controls(model, xs[0]))
    progress(f"replay: {meta.get('mission')} on {desc.name}, rebuilding the MPC ...")
    ctrl = bm.rail_mpc(model, xs, us, dt, u_hover, horizon=int(cfg.get("horizon", 35)),
                       iterations=int(cfg.get("iterations", 1)))
    ctrl.compile(xs[0])

    clock = FakeClock(0.0)
    link = _CapturingLink(model.nr, model.nj, clock)
    try:
        vehicle = Vehicle(link.flight_controller(), link.joint_driver() if model.nj else None, link.input_lock)
        flight = Flight(vehicle, ctrl, model, xs, dt, clock=clock, logger=None, config=config)
        raw = [(r.get("t_received", t), 0, r["data"]) for t, r in log.topic("/inputs/raw")]
        inputs = {int(r["tick"]): (np.asarray(r["x"], float), float(r["tau_s"])) for _, r in log.topic("/mpc/input")}
        published = [(r.get("t_received", t), 1, int(r["tick"]), np.asarray(r["controls"], float))
                     for t, r in log.topic("/mpc/plan") if "tick" in r]
        ticks = [(r.get("t", t), 2, r) for t, r in log.topic("/loop")]
        events = list(heapq.merge(sorted(raw, key=lambda e: e[:2]), sorted(published, key=lambda e: e[:2]),
                                  sorted(ticks, key=lambda e: e[:2]), key=lambda e: e[:2]))
        clock.set(events[0][0])
        flight.start()
        link.sent.clear()  # start's proof of life and enable are not tick commands
        mpc_state, next_tick, plan_dev, n_plans = None, 0, 0.0, 0
        sent_by_tick: list[tuple[float, list]] = []
        for event in events:
            t, kind = event[0], event[1]
            clock.set(max(t, clock.now()))
            if kind == 0:
                link._handle(event[2], (link.host, 1))
            elif kind == 1:
                tick_no, recorded_us = event[2], event[3]
                while next_tick <= tick_no and next_tick in inputs:  # the MPC's tick chain, in order
                    x, tau = inputs[next_tick]
                    mpc_state, out = mpc_tick(ctrl, mpc_state, x, tau)
                    next_tick += 1
                plan = plan_of(out, inputs[tick_no][1], ctrl.config.dt, t, float("nan"), tick_no)
                plan_dev = max(plan_dev, float(np.max(np.abs(np.asarray(plan.us) - recorded_us))))
                n_plans += 1
                flight._plan = plan
            else:
                r = event[2]
                if r.get("stop"):
                    flight.request_stop()
                n_before = len(link.sent)
                tk = Tick(int(r["index"]), t, t, float(r["lateness_s"] if r["lateness_s"] is not None else np.nan),
                          float(r["period_s"] if r["period_s"] is not None else np.nan), bool(r["overrun"]),
                          int(r["skipped"]))
                go_on = flight.tick(tk)
                sent_by_tick.append((t, link.sent[n_before:]))
                if not go_on:
                    break
    finally:
        link.close()

    from .transports import sil_protocol as sp

    def recorded(topic, field):
        return {round(t * 1e9): np.asarray(r[field], float) for t, r in log.topic(topic)}

    rec_rotors = recorded("/commands/rotors", "thrust_n")
    rec_joints = recorded("/commands/joints", "torque_nm")
    rep_rotors, rep_joints = {}, {}
    for t, msgs in sent_by_tick:
        for _, msg in msgs:
            if isinstance(msg, sp.RotorThrustsMsg):
                rep_rotors[round(t * 1e9)] = np.asarray(msg.thrust_n, float)
            elif isinstance(msg, sp.JointCommandMsg):
                rep_joints[round(t * 1e9)] = np.asarray(msg.torque_nm, float)

    def compare(rec, rep):
        common = rec.keys() & rep.keys()
        dev = max((float(np.max(np.abs(rec[k] - rep[k]))) for k in common), default=0.0)
        return len(common), dev, len(rec.keys() - rep.keys()), len(rep.keys() - rec.keys())

    n_r, dev_r, miss_r, extra_r = compare(rec_rotors, rep_rotors)
    n_j, dev_j, miss_j, extra_j = compare(rec_joints, rep_joints)
    recorded_events = _events(log.topic("/supervisor"))
    replayed_events = list(flight.events)
    return ReplayReport(len(sent_by_tick), n_r, n_j, dev_r, dev_j, miss_r + miss_j, extra_r + extra_j, n_plans,
                        plan_dev, recorded_events == replayed_events, recorded_events, replayed_events, tolerance)
