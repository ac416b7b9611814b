"""``borinot fly``: solve (or load) a mission's offline plan and fly it with the runtime.

``--sim`` flies the software-in-the-loop vehicle (:mod:`.sim_vehicle`, MuJoCo in real time
at 1 kHz in its own process) through real UDP sockets on 127.0.0.1; on the robot the same
:class:`~.flight.Flight` gets the PX4 / ODRI transports instead (next issue).

CPU layout on a small machine (measured in benchmarks/bench_runtime.py): this process (the
400 Hz loop thread, SCHED_FIFO; the MPC worker, UDP receive and log threads; JAX) is pinned
to one core (:func:`runtime_cpu`), and the simulated vehicle (SCHED_FIFO 70) may run on
every core (pinning it, and the log writer, to the other core lost: RESULTS.md, "Runtime").
On Borinot's NUC: isolate a core for the loop (README, "Flying it").
"""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np


@dataclasses.dataclass(frozen=True)
class OfflinePlan:
    """The trajectory a flight follows and the robot it is for."""

    name: str
    platform: str  # platform name or file (what the simulated vehicle loads)
    model: object
    description: object
    xs: np.ndarray
    us: np.ndarray
    dt: float


def runtime_cpu() -> int | None:
    """The CPU to pin this process to: the last one it may run on (None where unsupported)."""
    return max(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None


def sim_flight_config(tracking: str = "riccati", realtime_priority: int | None = 80):
    """The :class:`~.flight.FlightConfig` of ``fly --sim``, for a shared machine without an RT
    kernel (the supervisor's defaults are for the robot):

    - 8 consecutive overruns (20 ms, under the odometry timeout) before falling back, not 3:
      a solve can delay the loop a few periods;
    - joint state older than 25 ms (the odometry limit), not 10 ms: the SIL vehicle's 1 kHz
      stream arrives 11-12 ms late in some flights here, and a joint fault latches the joints
      in damping for the flight (before take-off: no take-off at all; measured in CI, the
      flight was aborted on the ground by the arming timeout).
    """
    from .flight import FlightConfig
    from .supervisor import WatchdogConfig

    return FlightConfig(tracking_mode=tracking, watchdogs=WatchdogConfig(overrun_limit=8, joint_max_age_s=0.025),
                        realtime_priority=realtime_priority)


def plan_from_mission(spec, store, log) -> OfflinePlan | int:
    """Solve the mission offline (the CLI's ``simulate`` path); an int is an exit code."""
    from borinot_jax.cli import solve_offline

    solved = solve_offline(spec, store, log)
    if isinstance(solved, int):
        return solved
    mission, xs, us = solved
    desc = spec.robot.description
    return OfflinePlan(spec.name, desc.source or desc.name, mission.model, desc, np.asarray(xs), np.asarray(us),
                       spec.dt)


def plan_from_file(path: Path) -> OfflinePlan:
    """A trajectory saved by ``borinot solve`` (its metadata names the mission and robot)."""
    from borinot_jax import dynamics as bd
    from borinot_jax.missions import load_mission
    from borinot_jax.trajectory import TrajectoryFileError, load_trajectory

    traj = load_trajectory(path)
    source = traj.metadata.get("source") or traj.metadata.get("mission")
    if not source:
        raise TrajectoryFileError(f"{path}: metadata: expected the mission the trajectory was solved for")
    spec = load_mission(source)
    desc = spec.robot.description
    if traj.xs.shape[1] != 13 + 2 * (desc.pin_model.nv - 6):
        raise TrajectoryFileError(f"{path}: xs: expected states of the robot {desc.name}, got shape {traj.xs.shape}")
    model = bd.build_model(desc)
    return OfflinePlan(spec.name, desc.source or desc.name, model, desc, traj.xs, traj.us, traj.dt)


def fly_sim(plan: OfflinePlan, *, log_path: Path | None, controller: str = "rail", iterations: int = 1,
            horizon: int = 35, tracking: str = "riccati", vehicle_options=None, flight_config=None,
            fault=None, mpc=None, vehicle_priority: int = 70, sim_link: str = "sil", thrust_map=None,
            odri: tuple[str, str] | None = None, odri_version: int = 3, odri_timeout_s: float = 0.020,
            progress=print) -> dict:
    """Fly ``plan`` on the simulated vehicle; returns the JSON summary (FlightReport + log path).

    ``fault`` (tests, benchmarks): a callable ``fault(flight, vehicle_handle)`` started in a
    thread once the flight runs, to inject failures (kill the MPC worker, the vehicle, ...).
    ``mpc``: a compiled Rail MPC of this plan to reuse (default: built and compiled here).
    ``flight_config``: default :func:`sim_flight_config` with ``tracking``.
    ``vehicle_priority``: SCHED_FIFO priority of the simulated vehicle (a plant runs in real
    time whatever else the machine does; 0: normal scheduler; a warning where not permitted).
    ``sim_link``: how the flight controller is reached: ``"sil"`` (the SIL protocol) or
    ``"px4-dds"`` (the PX4 uXRCE-DDS transport against the vehicle's fake PX4, on a DDS domain
    of its own on 127.0.0.1; the joints stay on the SIL link) or ``"px4-mavlink"`` (the MAVLink
    transport against a fake PX4 1.13 on UDP 127.0.0.1) or ``"px4-fork"`` (the Borinot fork's
    microRTPS link against a fake of it, UDP 127.0.0.1); ``thrust_map``: the runtime's
    thrust -> ESC command map for PX4 links (default :func:`~.thrust_map.default_thrust_map`).
    ``odri``: (our interface, the vehicle's interface), two ends of a veth pair: the joints
    through the ODRI driver and a fake master board instead of the SIL link (root; the caller
    sets the pair up, e.g. in a private network namespace); ``odri_timeout_s``: the fake board's
    control timeout (the firmware's 20 ms; this shared VM's stalls exceed it now and then).
    """
    import threading

    from .flight import Flight, Vehicle
    from .log import FlightLogger
    from .sim_vehicle import spawn_sim_vehicle
    from .sim_vehicle_model import SimVehicleOptions
    from .transports.sil_udp import SilLink

    model = plan.model
    if controller != "rail":
        raise ValueError(f"controller {controller!r}: only 'rail' flies from a trajectory")
    ctrl = mpc
    if ctrl is None:
        from borinot_jax import mpc as bm
        from borinot_jax.dynamics import hover_controls

        t0 = time.perf_counter()
        u_hover = np.asarray(hover_controls(model, plan.xs[0]))
        ctrl = bm.rail_mpc(model, plan.xs, plan.us, plan.dt, u_hover, horizon=horizon, iterations=iterations)
        ctrl.compile(plan.xs[0])
        progress(f"MPC (rail, {horizon} x {ctrl.config.dt * 1e3:g} ms, {iterations} iteration(s)) compiled in "
                 f"{time.perf_counter() - t0:.1f} s")
    config = flight_config or sim_flight_config(tracking)
    options = vehicle_options or SimVehicleOptions(ground_z_m=config.ground_z_m)
    logger = FlightLogger(log_path, overwrite=True) if log_path is not None else None
    scene = None
    if logger is not None:
        logger.log_meta(plan.name, plan.platform, config={"controller": controller, "horizon": horizon,
                                                          "iterations": iterations, "tracking": tracking,
                                                          "flight": dataclasses.asdict(config)})
        from borinot_jax.dynamics.description import load_description

        from .foxglove import FoxgloveScene

        scene = FoxgloveScene(load_description(plan.platform))  # the robot in Foxglove's 3D panel
        scene.register(logger)
    sys.setswitchinterval(2e-4)  # a woken loop thread gets the GIL within 0.2 ms (log.py's finding)
    on_packet = None
    if logger is not None:  # every datagram as received: the replay's input (borinot replay)
        def on_packet(packet, data, t):
            logger.log("/inputs/raw", t, {"source": "sil", "data": data, "t_received": t})
    if sim_link not in SIM_LINKS:
        raise ValueError(f"sim_link {sim_link!r}: one of {SIM_LINKS}")
    link = SilLink(model.nr, model.nj, on_packet=on_packet)
    handle = fc = joints = None
    try:
        domain, mavlink_port, fork_port = 0, None, None
        if sim_link == "px4-fork":
            fc = _px4_fork_flight_controller(model.nr, link, logger, thrust_map)
            fork_port = fc.port
        elif sim_link == "px4-dds":
            fc, domain = _px4_dds_flight_controller(model.nr, link, logger, thrust_map)
        elif sim_link == "px4-mavlink":
            fc = _px4_mavlink_flight_controller(model.nr, link, logger, thrust_map)
            mavlink_port = fc.port
        handle = spawn_sim_vehicle(plan.platform, plan.xs[0], options, runtime_port=link.port, cpus=_vehicle_cpus(),
                                   realtime_priority=vehicle_priority, fc=sim_link, dds_domain=domain,
                                   mavlink_port=mavlink_port, fork_port=fork_port,
                                   odri_iface=odri[1] if odri else None, odri_version=odri_version,
                                   odri_timeout_s=odri_timeout_s)
        joints = link.joint_driver() if model.nj else None
        if odri is not None and model.nj:
            import gc

            from .transports.odri_ethernet import OdriMasterBoard

            # the flight's own full collection (Flight.run) would hold the GIL for ~0.25 s with the
            # board's 20 ms timeout running: collect and freeze now, before the link has a deadline
            gc.collect()
            gc.freeze()
            joints = OdriMasterBoard(odri[0], odri_version, clock=link.clock, input_lock=link.input_lock)
            joints.connect(5.0)
        link.set_vehicle_port(handle.vehicle_port)
        if fc is None:
            fc = link.flight_controller()
        elif sim_link == "px4-dds" and not fc.wait_for_px4(10.0):
            raise RuntimeError(f"the fake PX4 did not appear on DDS domain {domain}: matched {fc.matched()}")
        elif sim_link == "px4-fork":
            fc.set_pixhawk(("127.0.0.1", handle.info["fc_port"]))
            if not fc.wait_for_px4(10.0):
                raise RuntimeError("the fake PX4 fork sent no vehicle_control_mode within 10 s")
        elif sim_link == "px4-mavlink":
            info = fc.connect(10.0)
            progress(f"PX4 {info.version_text} over MAVLink at {info.address[0]}:{info.address[1]}")
        vehicle = Vehicle(fc, joints, link.input_lock)
        flight = Flight(vehicle, ctrl, model, plan.xs, plan.dt, logger=logger, config=config, progress=progress,
                        foxglove=scene)
        restore = None
        if threading.current_thread() is threading.main_thread():
            restore = _stop_on_signals(flight)
        if fault is not None:
            threading.Thread(target=fault, args=(flight, handle), daemon=True).start()
        t_fly = time.perf_counter()
        try:
            report = flight.run()
        finally:  # the caller's handlers back, also when the flight raised
            if restore is not None:
                restore()
        summary = report.as_dict()
        summary["flight_s"] = time.perf_counter() - t_fly
        summary["link"] = link.stats()
        if sim_link != "sil":
            summary["px4"] = fc.stats()
        if odri is not None and joints is not None:
            summary["odri"] = joints.stats()
    finally:
        vehicle_stats = handle.stop() if handle is not None else None
        if odri is not None and joints is not None:
            joints.close()
        if fc is not None:
            fc.close()
        link.close()
        if logger is not None:
            logger.close()
    summary["vehicle"] = vehicle_stats
    summary["log"] = str(log_path) if log_path is not None else None
    return summary


SIM_LINKS = ("sil", "px4-dds", "px4-mavlink", "px4-fork")


def _vehicle_cpus() -> str:
    """The simulated vehicle's CPUs: every CPU but this process's when there are others (a
    SCHED_FIFO plant on the runtime's core would starve its receive and MPC threads), else all."""
    if not hasattr(os, "sched_getaffinity"):
        return "all"
    ours = os.sched_getaffinity(0)
    others = sorted(set(range(os.cpu_count() or 1)) - ours)
    return ",".join(map(str, others)) if others and len(ours) == 1 else "all"


def _raw_input_logger(logger, source: str):
    """A transport's ``on_sample(topic, data, t)`` writing each input as received to
    ``/inputs/raw`` (None without a logger)."""
    if logger is None:
        return None

    def on_sample(topic, data, t):
        logger.log("/inputs/raw", t, {"source": source, "topic": topic, "data": data, "t_received": t})
    return on_sample


def _px4_fork_flight_controller(nr: int, link, logger, thrust_map):
    """The Borinot fork's microRTPS link on an ephemeral UDP port of 127.0.0.1."""
    from .thrust_map import default_thrust_map
    from .transports.px4_fork import Px4ForkFlightController, Px4ForkOptions

    on_sample = _raw_input_logger(logger, "px4-fork")
    return Px4ForkFlightController(thrust_map or default_thrust_map(), nr, Px4ForkOptions(bind=("127.0.0.1", 0)),
                                   clock=link.clock, input_lock=link.input_lock, on_sample=on_sample)


def _px4_mavlink_flight_controller(nr: int, link, logger, thrust_map):
    """The PX4 MAVLink transport on an ephemeral UDP port of 127.0.0.1, sharing the SIL link's
    input lock."""
    from .thrust_map import default_thrust_map
    from .transports.px4_mavlink import Px4MavlinkFlightController, Px4MavlinkOptions

    on_sample = _raw_input_logger(logger, "px4-mavlink")
    return Px4MavlinkFlightController(thrust_map or default_thrust_map(), nr, Px4MavlinkOptions(bind=("127.0.0.1", 0)),
                                      clock=link.clock, input_lock=link.input_lock, on_sample=on_sample)


def _px4_dds_flight_controller(nr: int, link, logger, thrust_map):
    """The PX4 DDS transport on a loopback DDS domain of this flight's own (parallel flights on
    one machine must not see each other), sharing the SIL link's input lock."""
    from .thrust_map import default_thrust_map
    from .transports.px4_dds import LOOPBACK_CONFIG, Px4DdsFlightController, Px4DdsOptions

    domain = 1 + os.getpid() % 200
    on_sample = _raw_input_logger(logger, "px4-dds")
    fc = Px4DdsFlightController(thrust_map or default_thrust_map(), nr,
                                Px4DdsOptions(domain_id=domain, config=LOOPBACK_CONFIG),
                                clock=link.clock, input_lock=link.input_lock, on_sample=on_sample)
    return fc, domain


def _stop_on_signals(flight):
    """SIGINT / SIGTERM ask the flight to land (a second one: the safe action)."""
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def handler(signum, frame):
        flight.request_stop()

    for s in previous:
        signal.signal(s, handler)

    def restore():
        for s, h in previous.items():
            signal.signal(s, h)

    return restore
