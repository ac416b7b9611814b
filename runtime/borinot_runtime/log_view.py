"""A flight log (``borinot fly --log FILE.mcap``) as the input of a 3D replay (``borinot view``).

The replay (:mod:`borinot_jax.replay`) draws states in borinot_jax's layout. A flight log has
them in pieces, each at its own rate: ``/odometry`` (base position, orientation, velocities:
the replay's time base), ``/joint_state`` (limb joints), ``/commands/rotors`` (the thrusts
sent), and the offline plan with the mission time of each MPC tick (``/offline_plan``,
``/mpc/input``). At each odometry sample the replay holds the last joint state and rotor
command at or before it, and the reference is the plan's node at the mission time of the
last MPC tick at or before it, advanced by the time since that tick (before the first
tick: the plan's first node). The robot is the log's ``/meta`` platform unless overridden.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _hold(times: np.ndarray, values: np.ndarray, at: np.ndarray, fill) -> np.ndarray:
    """values[last i with times[i] <= at], or ``fill`` before the first sample."""
    if len(times) == 0:
        return np.broadcast_to(fill, (len(at),) + np.shape(fill)).copy()
    idx = np.searchsorted(times, at, side="right") - 1
    out = np.asarray(values)[np.clip(idx, 0, None)].astype(float)
    out[idx < 0] = fill
    return out


def replay_input_of_log(path, robot=None):
    """The :class:`borinot_jax.replay.ReplayInput` of a flight log.

    Raises ``borinot_jax._validate.ConfigError`` for a log without odometry (nothing to
    draw) or with records of the wrong size for the robot.
    """
    from borinot_jax._validate import ConfigError
    from borinot_jax.dynamics.description import RobotDescription, load_description
    from borinot_jax.replay import ReplayInput

    from .log import read_log

    path = Path(path)
    log = read_log(path)
    odo = log.topic("/odometry")
    if not odo:
        raise ConfigError(str(path), "/odometry", "expected odometry records (the base's pose over time) to replay; "
                                                  f"the log has none (topics: {', '.join(log.topics) or 'none'})")
    meta = log.topic("/meta")
    meta = meta[-1][1] if meta else {}
    desc = robot if isinstance(robot, RobotDescription) else load_description(robot or meta.get("platform") or "borinot")
    nj, nr = desc.pin_model.nq - 7, len(desc.rotors)
    t = np.array([tt for tt, _ in odo], float)
    base = np.array([np.concatenate([r["position_m"], r["quaternion_xyzw"], r["velocity_mps"],
                                     r["angular_velocity_radps"]]) for _, r in odo], float)
    joints = log.topic("/joint_state")
    jt = np.array([tt for tt, _ in joints], float)
    jq = np.array([np.concatenate([r["position_rad"], r["velocity_radps"]]) for _, r in joints], float).reshape(-1, 2 * nj) \
        if joints and all(len(r["position_rad"]) == nj for _, r in joints) else None
    if joints and jq is None:
        raise ConfigError(str(path), "/joint_state", f"expected {nj} joint positions per record for robot {desc.name}")
    q_dq = _hold(jt, jq, t, np.zeros(2 * nj)) if jq is not None else np.zeros((len(t), 2 * nj))
    xs = np.concatenate([base[:, :7], q_dq[:, :nj], base[:, 7:], q_dq[:, nj:]], axis=1)

    rotors = log.topic("/commands/rotors")
    thrusts = None
    if rotors:
        values = [np.asarray(r["thrust_n"], float) for _, r in rotors]
        if any(v.shape != (nr,) for v in values):
            raise ConfigError(str(path), "/commands/rotors", f"expected {nr} thrusts per record for robot {desc.name}")
        thrusts = _hold(np.array([tt for tt, _ in rotors], float), np.array(values), t, np.zeros(nr))

    x_ref = None
    offline, ticks = log.topic("/offline_plan"), log.topic("/mpc/input")
    if offline:
        plan = np.asarray(offline[-1][1]["states"], float)
        dt = float(offline[-1][1]["dt_s"])
        if plan.ndim == 2 and plan.shape[1] == xs.shape[1] and dt > 0:
            tick_t = np.array([tt for tt, _ in ticks], float)
            tau0 = _hold(tick_t, np.array([float(r["tau_s"]) for _, r in ticks]), t, np.nan)
            since = t - _hold(tick_t, tick_t, t, np.nan)
            tau = np.where(np.isnan(tau0), 0.0, tau0 + since)
            x_ref = plan[np.clip(np.floor(tau / dt + 1e-9).astype(int), 0, len(plan) - 1)]
    mission = meta.get("mission")
    title = f"{mission if isinstance(mission, str) else path.stem} (flight log, {t[-1] - t[0]:.2f} s)"
    return ReplayInput(desc, t, xs, thrusts, x_ref, title, mission if isinstance(mission, str) and mission else None)
