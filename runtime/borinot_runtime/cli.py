"""The runtime's subcommands of ``borinot``: ``fly``, ``replay``, ``log summary|plot`` and
``thrust-map fit|show``.

Registered by :func:`borinot_jax.cli.build_parser` through :func:`add_commands`; this module
imports nothing heavy at import time (``--help`` and bad options stay instant), and every
input is checked before anything is compiled, solved or started.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def add_commands(sub, fmt, mission_names: str) -> None:
    """Add ``fly``, ``replay`` and ``log`` to the ``borinot`` subparsers ``sub`` (the same
    help layout, option types and cache options as the library's commands)."""
    from borinot_jax.cli import _add_cache_arguments as cache_arguments
    from borinot_jax.cli import _exit_codes as exit_codes
    from borinot_jax.cli import _float_range, _int_range
    from borinot_jax.cli import _wrap as wrap

    f = sub.add_parser("fly", help="fly a mission with the onboard runtime (--sim: the simulated vehicle)",
                       formatter_class=fmt,
                       description=wrap(
                           "Solve a mission offline (or load a trajectory saved by 'borinot solve'), then fly it "
                           "with the onboard runtime: 400 Hz tracking loop, 100 Hz MPC worker, supervisor and "
                           "watchdogs, MCAP log. --sim flies the software-in-the-loop vehicle (MuJoCo in real "
                           "time at 1 kHz, its own process) through UDP on 127.0.0.1: arm, take off, fly the "
                           "mission, hover, land, disarm. Ctrl-C lands (a second one: the safe action).")
                       + f"\n\nbundled missions:\n{mission_names}",
                       epilog=exit_codes("flown, landed and disarmed without a fallback",
                                         "a fallback or the safe action happened, or the offline solve did not "
                                         "converge (the log is still written)",
                                         ": the vehicle lands first, the log is complete"))
    f.add_argument("mission", help="a bundled mission name, a mission .yaml file, or a trajectory .npz")
    f.add_argument("--sim", nargs="?", const="sil", default=None,
                   choices=["sil", "px4-dds", "px4-mavlink", "px4-fork"],
                   metavar="LINK",
                   help="fly the simulated vehicle; LINK: how its flight controller is reached: 'sil' (default, "
                        "the SIL UDP protocol), 'px4-dds' (the PX4 uXRCE-DDS transport against a fake PX4 on "
                        "127.0.0.1: PX4's topics, types, QoS and rates, the thrust map to ESC commands) or "
                        "'px4-mavlink' (MAVLink 2 against a fake PX4 1.13: heartbeats, acknowledged commands, "
                        "ODOMETRY, SET_ACTUATOR_CONTROL_TARGET) or 'px4-fork' (the Borinot PX4 fork's microRTPS "
                        "link: MOTORCTL, actuator_direct_control)")
    f.add_argument("--px4", metavar="LINK", default=None,
                   help="the robot's PX4: 'dds' (uXRCE-DDS through the agent; CYCLONEDDS_URI picks the interface) "
                        "or 'udp://HOST:PORT' (MAVLink: the local address PX4 sends to, e.g. udp://0.0.0.0:14540) "
                        "or 'fork[://HOST:PORT]' (the Borinot PX4 fork's microRTPS, default 0.0.0.0:2020); today "
                        "only with --dry-run")
    f.add_argument("--odri", metavar="IFACE", default=None,
                   help="the Ethernet interface of the ODRI master board (root or CAP_NET_RAW); only with --dry-run")
    f.add_argument("--odri-version", type=int, choices=[3, 4], default=3,
                   help="the master board's protocol: 3 (PyPI SDK, Borinot's fork) or 4 (master-board >= 1.0.6)")
    f.add_argument("--thrust-map", metavar="MAP.yaml", default=None,
                   help="the thrust map (borinot thrust-map fit); default: the datasheet map")
    f.add_argument("--dry-run", action="store_true",
                   help="with --px4/--odri: connect, check versions, modes, rates, battery and joints, stream idle "
                        "commands for --duration seconds, print what is seen; never arms")
    f.add_argument("--duration", type=_float_range(0.5, 600.0), default=5.0, metavar="S",
                   help="--dry-run: how long to watch the links (default %(default)s s)")
    f.add_argument("--dds-domain", type=_int_range(0, 232), default=0, metavar="ID",
                   help="--px4 dds: the DDS domain (PX4's UXRCE_DDS_DOM_ID, default 0)")
    f.add_argument("--dds-loopback", action="store_true", help="--px4 dds: DDS on 127.0.0.1 only (a local fake PX4)")
    f.add_argument("--log", metavar="FILE.mcap", help="write the flight log (MCAP, opens in Foxglove)")
    f.add_argument("--view", metavar="FILE.html",
                   help="after the flight, write its 3D replay from the log (needs --log): one self-contained HTML page")
    f.add_argument("--iters", type=_int_range(1, 100), default=1, metavar="N",
                   help="MPC solver iterations per tick, 1 to 100 (default %(default)s)")
    f.add_argument("--horizon", type=_int_range(2, 200), default=35, metavar="N",
                   help="MPC nodes of 20 ms, 2 to 200 (default %(default)s)")
    f.add_argument("--tracking", choices=["riccati", "pd"], default="riccati", help="400 Hz tracking feedback")
    f.add_argument("--no-realtime", action="store_true",
                   help="keep the loop thread on the normal scheduler (default: SCHED_FIFO 80 where permitted)")
    f.add_argument("--json", action="store_true", help="last stdout line: a JSON summary (progress goes to stderr)")
    cache_arguments(f)
    f.set_defaults(func=cmd_fly, float32=False)

    r = sub.add_parser("replay", help="re-run a flight log through the same code and compare the commands",
                       formatter_class=fmt,
                       description=wrap("Re-run a flight recorded by 'borinot fly --log' as fast as possible on a "
                                        "fake clock: the recorded datagrams through the same decoding, the MPC "
                                        "re-solved on its recorded inputs, every tracking tick at its recorded "
                                        "time. Prints how far the recomputed rotor and joint commands, plans and "
                                        "supervisor events are from the recorded ones (a deterministic regression "
                                        "test of a real run)."),
                       epilog=exit_codes("the replay reproduces the log (within --tolerance)",
                                         "the replay differs from the log"))
    r.add_argument("file", help="an .mcap flight log")
    r.add_argument("--tolerance", type=_float_range(0.0), default=1e-9, metavar="TOL",
                   help="largest command/control deviation that counts as equal (default %(default)g)")
    r.add_argument("--tracking", choices=["riccati", "pd"], default=None,
                   help="replay with another tracking feedback than recorded (a what-if: it will differ)")
    r.add_argument("--json", action="store_true", help="print the report as one JSON object")
    cache_arguments(r)
    r.set_defaults(func=cmd_replay, float32=False)

    lg = sub.add_parser("log", help="summarise or plot a flight log (.mcap)", formatter_class=fmt,
                        description=wrap("Read a flight log written by 'borinot fly --log' (also one cut short by a "
                                         "crash) and print its summary or draw its figure."),
                        epilog=exit_codes("done", None))
    lsub = lg.add_subparsers(dest="log_command", required=True, metavar="{summary,plot}")
    s = lsub.add_parser("summary", help="print the log's summary (JSON with --json)", formatter_class=fmt)
    s.add_argument("file", help="an .mcap flight log")
    s.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    s.set_defaults(func=cmd_log_summary)
    p = lsub.add_parser("plot", help="draw the log's figure (PNG)", formatter_class=fmt)
    p.add_argument("file", help="an .mcap flight log")
    p.add_argument("--out", metavar="FILE.png", help="figure file (default: the log's name with .png)")
    p.set_defaults(func=cmd_log_plot)

    tm = sub.add_parser("thrust-map", help="fit or show the thrust map (newtons + battery volts -> ESC command)",
                        formatter_class=fmt,
                        description=wrap("The map between a rotor's thrust [N] at a battery voltage and the ESC "
                                         "command (PX4's normalised 0-1, PWM, the Borinot fork's -1..1): a "
                                         "third-degree (voltage, command) surface and its explicit inverse. 'fit' "
                                         "reads thrust-stand samples; 'show' prints a map (default: the datasheet "
                                         "default, which a stand fit should replace)."),
                        epilog=exit_codes("done", "the fitted map fails its checks (nothing written)"))
    tsub = tm.add_subparsers(dest="thrust_map_command", required=True, metavar="{fit,show}")
    fit = tsub.add_parser("fit", help="fit a map to thrust-stand samples (CSV)", formatter_class=fmt,
                          description=wrap("Least squares on normalised variables; reports the RMSE, the RMSE on a "
                                           "held-out voltage level, that thrust rises with the command over the "
                                           "whole envelope, and the forward-of-inverse error (at most 1 % of the "
                                           "largest thrust). The CSV has a header row and columns voltage_v, "
                                           "thrust_n and command (0-1) or pwm_us."),
                          epilog=exit_codes("fitted and written", "the map fails its checks (nothing written)"))
    fit.add_argument("csv", help="stand samples (.csv), or 'synthetic' for the shipped synthetic stand file "
                                 "(a known surface plus noise)")
    fit.add_argument("--out", metavar="MAP.yaml", required=True, help="the map file to write")
    fit.add_argument("--plot", metavar="FILE.png", help="also draw the samples, the fitted curves and the residuals")
    fit.add_argument("--holdout-voltage", type=_float_range(0.0), metavar="V",
                     help="the voltage level left out for the held-out RMSE (default: the middle level)")
    fit.add_argument("--pwm-range", type=float, nargs=2, metavar=("MIN_US", "MAX_US"), default=None,
                     help="PWM at commands 0 and 1 for a pwm_us column (default 1075 1949, Borinot's ESCs)")
    fit.set_defaults(func=cmd_thrust_map_fit)
    show = tsub.add_parser("show", help="print a map's ranges and a few commands", formatter_class=fmt)
    show.add_argument("map", nargs="?", default=None, help="a map .yaml (default: the datasheet default)")
    show.add_argument("--json", action="store_true", help="print the map as one JSON object")
    show.set_defaults(func=cmd_thrust_map_show)


def cmd_fly(args) -> int:
    from borinot_jax._validate import ConfigError
    from borinot_jax.cli import (
        EXIT_BAD_INPUT,
        EXIT_INTERRUPTED,
        EXIT_NOT_CONVERGED,
        EXIT_OK,
        _BadOption,
        _fail,
        _log,
        _setup_jax,
    )

    if args.px4 is not None or args.odri is not None or args.dry_run:
        return _cmd_dry_run(args)
    try:
        if args.sim is None:
            raise _BadOption("--sim", "expected --sim [LINK] (the simulated vehicle), or --px4/--odri with "
                                      "--dry-run (flying the real robot from the command line is not in this "
                                      "release)")
        log_path = None
        if args.log:
            log_path = Path(args.log)
            if log_path.suffix != ".mcap":
                raise _BadOption("--log", f"expected a file name ending in .mcap, got {args.log!r}")
            if log_path.is_dir():
                raise _BadOption("--log", f"expected a file, got the folder {args.log!r}")
            if not log_path.parent.resolve().is_dir():
                raise _BadOption("--log", f"the folder {log_path.parent} does not exist")
        view_path = None
        if args.view:
            if log_path is None:
                raise _BadOption("--view", "expected --log FILE.mcap too: the replay is drawn from the flight log")
            from borinot_jax.cli import _output_html

            view_path = _output_html("--view", args.view, log_path.with_suffix(".html").name)
        from borinot_jax.missions import load_mission

        is_trajectory = args.mission.endswith(".npz")
        if is_trajectory:
            from borinot_jax.trajectory import load_trajectory

            load_trajectory(args.mission)  # validated before any JAX runs
            spec = None
        else:
            spec = load_mission(args.mission)
            if spec.contacts:
                raise ConfigError(spec.source, "contacts", "the runtime does not fly contact phases yet (issue 18); "
                                  "`borinot solve` plans them")
    except (ConfigError, _BadOption) as err:
        return _fail(str(err), EXIT_BAD_INPUT)
    from borinot_jax._cpu import configure_cpu_process

    from .fly import fly_sim, plan_from_file, plan_from_mission, runtime_cpu, sim_flight_config

    configure_cpu_process(runtime_cpu())  # the loop, the MPC and JAX on one core; the vehicle on another
    store = _setup_jax(args)
    log = _log(args)
    try:
        plan = plan_from_file(Path(args.mission)) if is_trajectory else plan_from_mission(spec, store, log)
    except ConfigError as err:
        return _fail(str(err), EXIT_BAD_INPUT)
    if isinstance(plan, int):
        return plan
    config = sim_flight_config(args.tracking, None if args.no_realtime else 80)
    summary = fly_sim(plan, log_path=log_path, iterations=args.iters, horizon=args.horizon, tracking=args.tracking,
                      flight_config=config, sim_link=args.sim, progress=log)
    p, m = summary["loop_period_ms"], summary["mpc_solve_ms"]
    log(f"{summary['status']}: final state {summary['final_state']}; base position error during the mission: RMS "
        f"{summary['pos_rms_m'] * 100:.2f} cm, max {summary['pos_max_m'] * 100:.2f} cm")
    log(f"loop period [ms]: p50 {p['p50']:.3f}, p99 {p['p99']:.3f}, max {p['max']:.3f}; "
        f"overruns {summary['overruns']}; "
        f"MPC solve [ms]: median {m['median']:.2f}, p99 {m['p99']:.2f}, max {m['max']:.2f}; deadline misses "
        f"{summary['mpc_deadline_misses']}/{summary['mpc_ticks']}; fallbacks {summary['fallbacks']}")
    if summary.get("log"):
        log(f"log: {summary['log']}")
    if view_path is not None and summary.get("log"):
        from borinot_jax.replay import write_replay

        from .log_view import replay_input_of_log

        try:
            r = replay_input_of_log(summary["log"])
            summary["view"] = str(write_replay(view_path, r.robot, r.t, r.xs, thrusts=r.thrusts, x_ref=r.x_ref,
                                               title=r.title))
        except (ConfigError, OSError) as err:  # the flight is over and logged: say why there is no replay
            return _fail(f"--view: no replay written: {err}", EXIT_BAD_INPUT)
        log(f"3D replay: {summary['view']}")
    if args.json:
        print(json.dumps(summary, default=str))
    if summary.get("stopped"):
        return EXIT_INTERRUPTED
    return EXIT_OK if summary["status"] == "ok" else EXIT_NOT_CONVERGED


def _cmd_dry_run(args) -> int:
    """``fly MISSION --px4 … --odri … --dry-run``: everything validated before any link opens."""
    from borinot_jax._validate import ConfigError
    from borinot_jax.cli import EXIT_BAD_INPUT, EXIT_NOT_CONVERGED, EXIT_OK, _BadOption, _fail, _log

    try:
        if not args.dry_run:
            raise _BadOption("--px4/--odri", "only with --dry-run in this release (it checks the links and never "
                                             "arms); flying the real robot from the command line is the next step")
        if args.px4 is None and args.odri is None:
            raise _BadOption("--dry-run", "expected --px4 LINK and/or --odri IFACE: the links to check")
        if args.sim is not None:
            raise _BadOption("--sim", "--sim flies the simulated vehicle; --dry-run checks the robot's links")
        from .dry_run import parse_px4_url

        if args.px4 is not None:
            try:
                parse_px4_url(args.px4)
            except ValueError as e:
                raise _BadOption("--px4", str(e)) from None
        if args.odri is not None:
            import socket

            try:
                socket.if_nametoindex(args.odri)  # this network namespace's interfaces (not /sys's)
            except OSError:
                raise _BadOption("--odri", f"no network interface {args.odri!r} (see 'ip link')") from None
        from .thrust_map import default_thrust_map, load_thrust_map

        tmap = default_thrust_map() if args.thrust_map is None else load_thrust_map(args.thrust_map)
        from borinot_jax.missions import load_mission

        spec = None if args.mission.endswith(".npz") else load_mission(args.mission)
    except (ConfigError, _BadOption, OSError, ValueError) as err:
        return _fail(str(err), EXIT_BAD_INPUT)
    from .dry_run import dry_run
    from .transports.odri_ethernet import LimbConfig

    log = _log(args)
    nr = len(spec.robot.description.rotors) if spec is not None else 6
    nj = spec.robot.description.pin_model.nv - 6 if spec is not None else 2
    limb = LimbConfig()
    if args.odri is not None and nj != limb.nj:
        return _fail(f"--odri: the mission's robot has {nj} joints, the limb configuration {limb.nj}", EXIT_BAD_INPUT)
    report = dry_run(px4=args.px4, odri=args.odri, odri_version=args.odri_version, thrust_map=tmap, nr=nr,
                     limb=limb, duration_s=args.duration, dds_domain=args.dds_domain, dds_loopback=args.dds_loopback,
                     progress=log)
    for c in report["checks"]:
        log(f"  {'ok  ' if c['ok'] else 'FAIL'}  {c['name']}: {c['detail']}")
    log("dry run: every check passed (nothing was armed)" if report["ok"] else "dry run: some checks FAILED "
        "(nothing was armed)")
    if args.json:
        print(json.dumps(report, default=str))
    return EXIT_OK if report["ok"] else EXIT_NOT_CONVERGED


def cmd_replay(args) -> int:
    from borinot_jax.cli import EXIT_BAD_INPUT, EXIT_NOT_CONVERGED, EXIT_OK, _fail, _log, _setup_jax

    try:
        flight_log = _read(args)  # readable before any JAX runs; read once
    except Exception as err:  # noqa: BLE001 - any unreadable file is a bad input, one line
        return _fail(f"{args.file}: cannot read the flight log: {err}", EXIT_BAD_INPUT)
    from borinot_jax._cpu import configure_cpu_process

    configure_cpu_process()
    _setup_jax(args)
    from .replay import replay_log

    log = _log(args)
    try:
        report = replay_log(flight_log, tolerance=args.tolerance, tracking=args.tracking, progress=log)
    except (ValueError, KeyError) as err:
        return _fail(f"{args.file}: cannot replay: {err}", EXIT_BAD_INPUT)
    d = report.as_dict()
    log(f"replayed {d['ticks']} ticks, {d['plans']} MPC plans: rotor commands {d['rotor_commands']} (max deviation "
        f"{d['max_thrust_deviation_n']:.3g} N), joint commands {d['joint_commands']} (max "
        f"{d['max_torque_deviation_nm']:.3g} N m), plan controls max {d['max_plan_control_deviation']:.3g}; "
        f"supervisor events {'equal' if d['events_match'] else 'DIFFERENT'}; missing {d['commands_missing']}, "
        f"extra {d['commands_extra']}: {'reproduced' if report.ok else 'DIFFERS'}")
    if args.json:
        d.pop("recorded_events")
        d.pop("replayed_events")
        print(json.dumps(d))
    return EXIT_OK if report.ok else EXIT_NOT_CONVERGED


def _read(args):
    from .log import read_log

    path = Path(args.file)
    if not path.is_file():
        raise FileNotFoundError(f"{args.file}: expected an .mcap flight log, no such file")
    flight_log = read_log(path)
    if flight_log.error and not flight_log.topics:  # a cut log still has its messages; this has none
        raise ValueError(f"not an MCAP flight log ({flight_log.error})")
    return flight_log


def cmd_log_summary(args) -> int:
    from borinot_jax.cli import EXIT_BAD_INPUT, EXIT_OK, _fail

    try:
        flight_log = _read(args)
    except Exception as err:  # noqa: BLE001 - any unreadable file is a bad input, one line
        return _fail(f"{args.file}: cannot read the flight log: {err}", EXIT_BAD_INPUT)
    summary = flight_log.summary()
    if args.json:
        print(json.dumps(summary, default=str))
    else:
        for key, value in summary.items():
            print(f"{key}: {json.dumps(value, default=str)}")
    return EXIT_OK


def cmd_log_plot(args) -> int:
    from borinot_jax.cli import EXIT_BAD_INPUT, EXIT_OK, _fail

    try:
        flight_log = _read(args)
    except Exception as err:  # noqa: BLE001
        return _fail(f"{args.file}: cannot read the flight log: {err}", EXIT_BAD_INPUT)
    out = Path(args.out) if args.out else Path(args.file).with_suffix(".png")
    try:
        written = flight_log.plot(out)
    except OSError as err:
        return _fail(f"--out: cannot write {out}: {err.strerror or err}", EXIT_BAD_INPUT)
    print(written, file=sys.stderr)
    return EXIT_OK


def cmd_thrust_map_fit(args) -> int:
    from borinot_jax._validate import ConfigError
    from borinot_jax.cli import EXIT_BAD_INPUT, EXIT_NOT_CONVERGED, EXIT_OK, _BadOption, _check_folder, _fail

    from . import thrust_map as tm

    try:
        out = Path(args.out)
        if out.suffix not in (".yaml", ".yml"):
            raise _BadOption("--out", f"expected a file name ending in .yaml, got {args.out!r}")
        _check_folder("--out", out.parent)
        if args.plot:
            if Path(args.plot).suffix != ".png":
                raise _BadOption("--plot", f"expected a file name ending in .png, got {args.plot!r}")
            _check_folder("--plot", Path(args.plot).parent)
        pwm = tuple(args.pwm_range) if args.pwm_range else tm.PWM_RANGE_US
        if not (0 < pwm[0] < pwm[1] < 5000):
            raise _BadOption("--pwm-range", f"expected 0 < MIN_US < MAX_US < 5000, got {pwm[0]:g} {pwm[1]:g}")
        csv = tm.SYNTHETIC_STAND if args.csv == "synthetic" else Path(args.csv)
        V, u, T = tm.read_stand_csv(csv, pwm)
    except (ConfigError, _BadOption) as err:
        return _fail(str(err), EXIT_BAD_INPUT)
    m, report = tm.fit_thrust_map(V, u, T, holdout_voltage_v=args.holdout_voltage, pwm_range_us=pwm,
                                  source=f"fitted to {csv.name}")
    held = (f", held-out {report.holdout_voltage_v:.2f} V: RMSE {report.holdout_rmse_n:.4f} N"
            if report.holdout_rmse_n is not None else "")
    print(f"{report.samples} samples at {report.voltage_levels} voltages ({m.voltage_range_v[0]:.2f}-"
          f"{m.voltage_range_v[1]:.2f} V): RMSE {report.rmse_n:.4f} N{held}; min dT/du "
          f"{report.min_dthrust_dcommand:.3g} N; inverse round trip <= {report.max_roundtrip_error_n:.4f} N "
          f"({100 * report.roundtrip_error_fraction:.2f} % of the largest thrust)")
    if report.problems:
        return _fail("the fitted map is unusable: " + "; ".join(report.problems), EXIT_NOT_CONVERGED)
    try:
        tm.save_thrust_map(m, out, report)
        if args.plot:
            tm.plot_fit(m, V, u, T, args.plot)
    except OSError as err:
        return _fail(f"cannot write {err.filename}: {err.strerror or err}", EXIT_BAD_INPUT)
    print(f"wrote {out}" + (f" and {args.plot}" if args.plot else ""))
    return EXIT_OK


def cmd_thrust_map_show(args) -> int:
    import numpy as np

    from borinot_jax._validate import ConfigError
    from borinot_jax.cli import EXIT_BAD_INPUT, EXIT_OK, _fail

    from . import thrust_map as tm

    try:
        m = tm.load_thrust_map(args.map) if args.map else tm.default_thrust_map()
    except ConfigError as err:
        return _fail(str(err), EXIT_BAD_INPUT)
    if args.json:
        print(json.dumps(tm.thrust_map_dict(m)))
        return EXIT_OK
    lo, hi = m.voltage_range_v
    print(f"thrust map: {m.source}")
    print(f"valid for {lo:.2f}-{hi:.2f} V, commands {m.command_range[0]:g}-{m.command_range[1]:g} "
          f"(PWM {m.pwm_range_us[0]:g}-{m.pwm_range_us[1]:g} us)")
    print(f"{'voltage [V]':>11s} {'max thrust [N]':>14s} {'u at 4.81 N':>11s} {'PWM [us]':>8s} {'fork':>7s}")
    for v in np.linspace(lo, hi, 5):
        u, _ = m.command_for(4.81, v)  # Borinot's hover thrust per rotor
        print(f"{v:11.2f} {float(m.thrust_range(v)[1]):14.2f} {float(u):11.3f} {float(m.pwm_us(u)):8.0f} "
              f"{float(m.fork_output(u)):7.3f}")
    return EXIT_OK
