"""The flight log's channels: one JSON schema (draft 2020-12) per topic.

Each schema is an ``"type": "object"`` JSON schema, as Foxglove wants for channels with
message encoding ``json`` and schema encoding ``jsonschema``. Records may carry fields beyond
the listed ones (``additionalProperties`` is left open), so a stream can grow without a
schema change. Conventions:

- units are in the key names (``_m``, ``_mps``, ``_n``, ``_ms``, ...), frames are the
  package's (world z up, base FLU, base velocities in the base frame);
- times are seconds of the runtime clock; the message's MCAP ``log_time``/``publish_time``
  is the same time in nanoseconds;
- float arrays may hold ``null``: the writer stores NaN and +-inf as ``null`` (JSON has no
  non-finite numbers) and the reader gives NaN back;
- bytes are base64 strings with ``"contentEncoding": "base64"``; the reader gives bytes back.
"""

from __future__ import annotations

import copy

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

_NUM = {"type": ["number", "null"]}  # a float that may be non-finite (written as null)
_TIME = {"type": "number", "description": "runtime clock [s]"}
_STATS = {
    "type": "object",
    "description": "percentiles of one quantity over the window",
    "properties": {"p50": _NUM, "p99": _NUM, "max": _NUM},
    "required": ["p50", "p99", "max"],
}


def _vec(description: str, n: int | None = None) -> dict:
    out = {"type": "array", "items": _NUM, "description": description}
    if n is not None:
        out.update(minItems=n, maxItems=n)
    return out


def _mat(description: str) -> dict:
    return {"type": "array", "items": {"type": "array", "items": _NUM}, "description": description}


def _obj(title: str, description: str, properties: dict, required: list[str]) -> dict:
    return {
        "$schema": SCHEMA_DIALECT,
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": required,
    }


_ODOMETRY = _obj(
    "borinot.Odometry",
    "Base state estimate (interfaces.Odometry).",
    {
        "position_m": _vec("base origin in the world frame", 3),
        "quaternion_xyzw": _vec("base-to-world orientation", 4),
        "velocity_mps": _vec("base linear velocity, base frame", 3),
        "angular_velocity_radps": _vec("base angular velocity, base frame", 3),
        "t_sample": {"type": "number", "description": "sender's clock [s]"},
        "t_received": _TIME,
    },
    ["position_m", "quaternion_xyzw", "velocity_mps", "angular_velocity_radps", "t_sample", "t_received"],
)

_FLIGHT_STATUS = _obj(
    "borinot.FlightStatus",
    "Armed state and mode of the flight controller (interfaces.FlightStatus).",
    {
        "armed": {"type": "boolean"},
        "mode": {"type": "string", "enum": ["manual", "position", "offboard"]},
        "t_received": _TIME,
    },
    ["armed", "mode", "t_received"],
)

_BATTERY = _obj(
    "borinot.Battery",
    "Battery state (interfaces.Battery).",
    {"voltage_v": _NUM, "current_a": _NUM, "remaining": _NUM, "t_received": _TIME},
    ["voltage_v", "current_a", "remaining", "t_received"],
)

_JOINT_STATE = _obj(
    "borinot.JointState",
    "Limb joint state (interfaces.JointState), each array (nj,).",
    {
        "position_rad": _vec("joint positions"),
        "velocity_radps": _vec("joint velocities"),
        "torque_nm": _vec("measured joint torques"),
        "error": {"type": "integer", "description": "driver error code (0: none)"},
        "t_sample": {"type": "number", "description": "sender's clock [s]"},
        "t_received": _TIME,
    },
    ["position_rad", "velocity_radps", "torque_nm", "error", "t_sample", "t_received"],
)

_PLAN = _obj(
    "borinot.MpcPlan",
    "One MPC solution. states use borinot_jax's layout [p(3) quat_xyzw(4) q_j v_base w_base dq_j].",
    {
        "t": {"type": "number", "description": "time of the plan's first node (its x0) [s]"},
        "solve_ms": _NUM,
        "status": {"type": ["integer", "string"], "description": "solver status code or name"},
        "iterations": {"type": "integer"},
        "cost": _NUM,
        "dt_s": {"type": "number", "description": "node spacing of the horizon [s]"},
        "states": _mat("(N+1, nx) planned states"),
        "controls": _mat("(N, nu) planned controls"),
        "reference_position_m": _vec("optional: the mission's base position reference at t", 3),
        "converged": {"type": "boolean"},
        "gap": _NUM,
    },
    ["t", "solve_ms", "status", "iterations", "cost", "dt_s", "states", "controls"],
)

_ROTORS = _obj(
    "borinot.RotorCommand",
    "Rotor thrusts sent to the flight controller, in the platform file's rotor order.",
    {
        "thrust_n": _vec("(nr,) rotor thrusts"),
        "clamped": {"type": "integer", "description": "optional: entries clamped to their bounds"},
        "source": {"type": "string", "description": "optional: e.g. 'mpc', 'hold', 'fallback'"},
    },
    ["thrust_n"],
)

_JOINTS = _obj(
    "borinot.JointCommand",
    "Joint command (interfaces.JointCommand), each array (nj,): tau + kp (q_ref - q) + kd (dq_ref - dq).",
    {
        "torque_nm": _vec("feed-forward torques"),
        "position_ref_rad": _vec("PD position targets"),
        "velocity_ref_radps": _vec("PD velocity targets"),
        "kp": _vec("position gains [N m/rad]"),
        "kd": _vec("velocity gains [N m s/rad]"),
    },
    ["torque_nm", "position_ref_rad", "velocity_ref_radps", "kp", "kd"],
)

_SUPERVISOR = _obj(
    "borinot.Supervisor",
    "Supervisor state and the events raised since its last record.",
    {
        "state": {"type": "string"},
        "events": {"type": "array", "items": {"type": "string"}},
        "reason": {"type": "string", "description": "optional: why the state is what it is"},
    },
    ["state", "events"],
)

_TIMING = _obj(
    "borinot.Timing",
    "Control-loop timing over one window (about 1 s); each quantity as p50/p99/max.",
    {
        "window_s": {"type": "number"},
        "ticks": {"type": "integer"},
        "overruns": {"type": "integer"},
        "wake_late_ms": _STATS,
        "compute_ms": _STATS,
        "send_ms": _STATS,
        "period_ms": _STATS,
        "input_age_ms": {"type": "object", "additionalProperties": _STATS, "description": "per input name"},
    },
    ["window_s", "ticks", "overruns"],
)

_RAW = _obj(
    "borinot.RawInput",
    "Bytes as received from a transport, for replay through the same decode path.",
    {
        "source": {"type": "string", "description": "the transport, e.g. 'px4', 'odri', 'sim'"},
        "data": {"type": "string", "contentEncoding": "base64"},
    },
    ["source", "data"],
)

_META = _obj(
    "borinot.RunMeta",
    "What was flown, on what, with which software and configuration.",
    {
        "mission": {"type": ["string", "object"], "description": "mission name, path or content"},
        "platform": {"type": "string"},
        "versions": {"type": "object", "additionalProperties": {"type": "string"}},
        "config": {"type": "object"},
        "started_utc": {"type": "string", "description": "wall-clock start, ISO 8601"},
        "host": {"type": "string"},
    },
    ["mission", "platform", "versions", "config"],
)

_LOG_STATS = _obj(
    "borinot.LogStats",
    "The logger's own counters (cumulative), written about once a second and at close.",
    {
        "written": {"type": "integer"},
        "dropped": {"type": "integer", "description": "log() calls refused: queue full, closed, unknown topic"},
        "errors": {"type": "integer", "description": "records that could not be encoded"},
        "queue_max": {"type": "integer", "description": "queue depth high-water mark"},
        "bytes": {"type": "integer"},
        "last_error": {"type": ["string", "null"]},
        "unknown_topics": {"type": "array", "items": {"type": "string"}},
    },
    ["written", "dropped", "errors", "queue_max", "bytes"],
)

_LOOP = _obj(
    "borinot.LoopTick",
    "One tracking-loop tick: the scheduler's wake-up and whether an operator stop was taken (replay input).",
    {
        "index": {"type": "integer", "description": "deadline index k of t0 + k T"},
        "lateness_s": _NUM, "period_s": _NUM,
        "overrun": {"type": "boolean"}, "skipped": {"type": "integer"},
        "stop": {"type": "boolean", "description": "a stop request (Ctrl-C) was taken at this tick"},
    },
    ["index", "lateness_s", "period_s", "overrun", "skipped", "stop"],
)

_MPC_INPUT = _obj(
    "borinot.MPCInput",
    "What one MPC tick solved from: the state estimate and its mission time (replay input).",
    {
        "tick": {"type": "integer", "description": "the worker's tick number (matches /mpc/plan's)"},
        "x": _vec("state estimate (borinot_jax state layout)"),
        "tau_s": {"type": "number", "description": "mission time [s]"},
    },
    ["tick", "x", "tau_s"],
)

_OFFLINE_PLAN = _obj(
    "borinot.OfflinePlan",
    "The offline trajectory the flight follows (once, at the start).",
    {
        "dt_s": {"type": "number"},
        "states": _mat("(M+1, nx) node states"),
        "controls": _mat("(M, nu) node controls"),
    },
    ["dt_s", "states", "controls"],
)

#: topic -> JSON schema of its records.
CHANNELS: dict[str, dict] = {
    "/odometry": _ODOMETRY,
    "/flight_status": _FLIGHT_STATUS,
    "/battery": _BATTERY,
    "/joint_state": _JOINT_STATE,
    "/mpc/plan": _PLAN,
    "/commands/rotors": _ROTORS,
    "/commands/joints": _JOINTS,
    "/supervisor": _SUPERVISOR,
    "/timing": _TIMING,
    "/inputs/raw": _RAW,
    "/meta": _META,
    "/log/stats": _LOG_STATS,
    "/loop": _LOOP,
    "/mpc/input": _MPC_INPUT,
    "/offline_plan": _OFFLINE_PLAN,
}


def default_channels() -> dict[str, dict]:
    """A fresh copy of :data:`CHANNELS` (a logger may add to its own)."""
    return copy.deepcopy(CHANNELS)


def check_schema(topic: str, schema: dict) -> None:
    """The light checks a schema must pass to be registered (ValueError otherwise)."""
    if not topic.startswith("/"):
        raise ValueError(f"a topic starts with '/': {topic!r}")
    if not isinstance(schema, dict) or schema.get("type") != "object":
        raise ValueError(f"the schema of {topic} must be a JSON schema dict with \"type\": \"object\" (Foxglove)")
    props = schema.get("properties", {})
    if not isinstance(props, dict) or not all(isinstance(v, dict) for v in props.values()):
        raise ValueError(f"the schema of {topic}: 'properties' must map names to schemas")
    missing = [k for k in schema.get("required", []) if k not in props]
    if missing:
        raise ValueError(f"the schema of {topic} requires fields it does not describe: {missing}")
