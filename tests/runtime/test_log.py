"""The flight log (borinot_runtime.log): round trips, schemas, non-blocking writes, crashes.

The crash tests run tests/runtime/log_child.py, a process logging like the control loop at
400 Hz, and read its file after SIGINT, SIGTERM, os._exit, an unhandled exception (main
thread and child thread) and kill -9.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from borinot_runtime.clock import FakeClock
from borinot_runtime.interfaces import Battery, FlightMode, FlightStatus, JointCommand, JointState, Odometry
from borinot_runtime.log import CHANNELS, FlightLogger, read_log
from mcap.reader import make_reader

RUNTIME = Path(__file__).resolve().parents[2] / "runtime"
CHILD = Path(__file__).with_name("log_child.py")
FLUSH_S = 0.1  # the crash tests' flush interval
# kill -9 keeps what the last fsync wrote: records older than one flush interval, plus the
# writer's delay on a loaded machine. The brief's bound is ~2 intervals; SLACK_S absorbs load.
SLACK_S = 0.3

CUSTOM = {"type": "object", "properties": {"gain": {"type": "number"}, "name": {"type": "string"}},
          "required": ["gain", "name"]}


def _records() -> dict[str, object]:
    """One record for each default channel (typed messages where :mod:`.interfaces` has one)."""
    rng = np.random.default_rng(0)
    return {
        "/odometry": Odometry(rng.normal(size=3), np.array([0.0, 0.0, 0.6, 0.8]), rng.normal(size=3),
                              np.array([0.1, np.nan, np.inf]), 1.25, 1.2501),
        "/flight_status": FlightStatus(True, FlightMode.OFFBOARD, 1.2502),
        "/battery": Battery(24.1, 12.5, float("nan"), 1.2503),
        "/joint_state": JointState(rng.normal(size=2), rng.normal(size=2), rng.normal(size=2), 0, 1.24, 1.2504),
        "/mpc/plan": {"t": 1.25, "solve_ms": np.float32(3.5), "status": 0, "iterations": np.int64(2), "cost": 12.5,
                      "dt_s": 0.02, "states": rng.normal(size=(5, 17)), "controls": rng.normal(size=(4, 8)),
                      "reference_position_m": np.array([0.0, 0.0, 1.0]), "converged": np.bool_(True)},
        "/commands/rotors": {"thrust_n": rng.uniform(0, 10, size=6), "clamped": 1, "source": "mpc"},
        "/commands/joints": JointCommand.damping(2, 0.5),
        "/supervisor": {"state": "flying", "events": ["armed", "offboard"], "reason": "mission started"},
        "/timing": {"window_s": 1.0, "ticks": 400, "overruns": 1,
                    "compute_ms": {"p50": 0.4, "p99": 0.9, "max": 1.3},
                    "input_age_ms": {"odometry": {"p50": 4.0, "p99": 9.0, "max": 11.0}}},
        "/inputs/raw": {"source": "px4", "data": bytes(range(256))},
        "/meta": {"mission": "hover", "platform": "borinot", "versions": {"borinot_jax": "0.1.0"},
                  "config": {"rate_hz": 400, "horizon": 50}},
        "/loop": {"t": 1.25, "index": 7, "lateness_s": 1e-5, "period_s": 0.0025, "overrun": False, "skipped": 0,
                  "stop": False},
        "/mpc/input": {"tick": 3, "x": rng.normal(size=17), "tau_s": 0.5},
        "/offline_plan": {"dt_s": 0.02, "states": rng.normal(size=(4, 17)), "controls": rng.normal(size=(3, 8))},
        "/custom": {"gain": 2.0, "name": "a registered channel"},
    }


def _plain(value):
    """A record as plain comparable data (arrays -> lists with NaN kept, enums -> values)."""
    if hasattr(value, "__dataclass_fields__"):
        value = {k: getattr(value, k) for k in value.__dataclass_fields__}
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray | list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, FlightMode):
        return value.value
    if isinstance(value, float) and np.isinf(value):
        return float("nan")  # +-inf is written as null and read back as NaN
    return value


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (np.isnan(a) and np.isnan(b)) or a == b
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def _write_all(path: Path) -> dict[str, object]:
    records = _records()
    with FlightLogger(path, clock=FakeClock(1.0)) as log:
        log.register_channel("/custom", CUSTOM)
        for i, (topic, rec) in enumerate(records.items()):
            assert log.log(topic, 1.25 + 1e-3 * i, rec)
    return records


def test_round_trip_every_channel(tmp_path):
    path = tmp_path / "all.mcap"
    records = _write_all(path)
    log = read_log(path)
    assert not log.truncated and log.error is None
    assert set(records) <= set(log.topics)
    for i, (topic, rec) in enumerate(records.items()):
        [(t, got)] = log.topic(topic)
        assert t == pytest.approx(1.25 + 1e-3 * i, abs=1e-9)
        assert _same(_plain(got), _plain(rec)), topic
    assert isinstance(log.topic("/mpc/plan")[0][1]["states"], np.ndarray)
    assert log.topic("/mpc/plan")[0][1]["states"].shape == (5, 17)
    assert log.topic("/inputs/raw")[0][1]["data"] == bytes(range(256))
    assert log.topic("/log/stats")[-1][1]["dropped"] == 0
    # The standard (seeking) reader takes the finished file: summary, encodings, exact times.
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == log.count("/log/stats") + len(records)
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            assert message.log_time == message.publish_time


# -- schemas --------------------------------------------------------------------------------

_KEYWORDS = {"$schema", "title", "description", "type", "properties", "required", "items", "enum",
             "additionalProperties", "minItems", "maxItems", "contentEncoding"}
_TYPES = {"object", "array", "string", "number", "integer", "boolean", "null"}


def _check_schema(s, where="$"):
    """A small meta-check: known keywords, known types, well-formed sub-schemas."""
    assert isinstance(s, dict), where
    assert set(s) <= _KEYWORDS, (where, set(s) - _KEYWORDS)
    types = [s["type"]] if isinstance(s.get("type"), str) else s.get("type", [])
    assert set(types) <= _TYPES, where
    for name, sub in s.get("properties", {}).items():
        _check_schema(sub, f"{where}.{name}")
    if "items" in s:
        _check_schema(s["items"], f"{where}[]")
    if isinstance(s.get("additionalProperties"), dict):
        _check_schema(s["additionalProperties"], f"{where}.*")
    assert set(s.get("required", [])) <= set(s.get("properties", {})), where


def _is(value, t) -> bool:
    if t == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if t == "number":
        return isinstance(value, int | float) and not isinstance(value, bool)
    return isinstance(value, {"object": dict, "array": list, "string": str, "boolean": bool,
                              "null": type(None)}[t])


def _errors(value, s, where="$") -> list[str]:
    """Where ``value`` (decoded JSON) breaks schema ``s`` (the keywords the channels use)."""
    types = [s["type"]] if isinstance(s.get("type"), str) else s.get("type")
    if types and not any(_is(value, t) for t in types):
        return [f"{where}: {type(value).__name__} is not {types}"]
    out = []
    if "enum" in s and value not in s["enum"]:
        out.append(f"{where}: {value!r} not in {s['enum']}")
    if isinstance(value, dict):
        out += [f"{where}: missing {k}" for k in s.get("required", []) if k not in value]
        for k, v in value.items():
            sub = s.get("properties", {}).get(k, s.get("additionalProperties"))
            if isinstance(sub, dict):
                out += _errors(v, sub, f"{where}.{k}")
    if isinstance(value, list):
        if len(value) < s.get("minItems", 0) or len(value) > s.get("maxItems", len(value)):
            out.append(f"{where}: {len(value)} items")
        if "items" in s:
            for i, v in enumerate(value):
                out += _errors(v, s["items"], f"{where}[{i}]")
    return out


def _raw_payloads(path: Path) -> dict[str, tuple[dict, dict]]:
    with open(path, "rb") as f:
        return {c.topic: (json.loads(s.data), json.loads(m.data)) for s, c, m in make_reader(f).iter_messages()}


def test_each_schema_describes_its_records(tmp_path):
    path = tmp_path / "all.mcap"
    _write_all(path)
    payloads = _raw_payloads(path)
    assert set(CHANNELS) <= set(payloads) | {"/custom"}
    for topic, (schema, payload) in payloads.items():
        _check_schema(schema)
        assert schema["type"] == "object"  # Foxglove's requirement for jsonschema channels
        assert _errors(payload, schema) == [], topic
        assert set(schema.get("required", [])) <= set(payload), topic
    # The validator is not vacuous: broken records fail.
    schema, payload = payloads["/odometry"]
    assert _errors({k: v for k, v in payload.items() if k != "position_m"}, schema)
    assert _errors({**payload, "position_m": [1.0, 2.0]}, schema)
    assert _errors({**payload, "t_sample": "soon"}, schema)
    assert _errors({**payloads["/flight_status"][1], "mode": "acro"}, payloads["/flight_status"][0])
    assert payloads["/odometry"][1]["angular_velocity_radps"] == [0.1, None, None]  # JSON has no NaN


def test_schemas_pass_jsonschema_if_installed(tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    path = tmp_path / "all.mcap"
    _write_all(path)
    for _topic, (schema, payload) in _raw_payloads(path).items():
        jsonschema.Draft202012Validator.check_schema(schema)
        jsonschema.Draft202012Validator(schema).validate(payload)


# -- the control loop's side ---------------------------------------------------------------


def test_log_does_not_block_at_loop_rates(tmp_path):
    """10 000 small records (4 per tick at 1 kHz, 2.5x a 400 Hz loop) plus a 50-node plan
    every 4 ticks: every log() returns at once and nothing is dropped."""
    path = tmp_path / "rate.mcap"
    rng = np.random.default_rng(1)
    states, controls = rng.normal(size=(51, 17)), rng.normal(size=(50, 8))
    costs, n_ticks, period = [], 2500, 1e-3
    with FlightLogger(path) as log:
        t_start = time.monotonic()
        for k in range(n_ticks):
            t = time.monotonic()
            odo = Odometry(rng.normal(size=3), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3), t, t)
            js = JointState(np.zeros(2), np.zeros(2), np.zeros(2), 0, t, t)
            items = [("/odometry", odo), ("/joint_state", js), ("/commands/rotors", {"thrust_n": np.full(6, 4.0)}),
                     ("/commands/joints", JointCommand.damping(2, 0.5))]
            if k % 4 == 0:
                items.append(("/mpc/plan", {"t": t, "solve_ms": 2.0, "status": 0, "iterations": 1, "cost": 1.0,
                                            "dt_s": 0.02, "states": states, "controls": controls}))
            for topic, rec in items:
                c0 = time.perf_counter_ns()
                ok = log.log(topic, t, rec)
                costs.append(time.perf_counter_ns() - c0)
                assert ok
            time.sleep(max(0.0, t_start + (k + 1) * period - time.monotonic()))
        elapsed = time.monotonic() - t_start
        assert log.dropped == 0
    c = np.array(costs) * 1e-3
    print(f"\nlog(): {c.size} calls in {elapsed:.2f} s, p50 {np.percentile(c, 50):.2f} us, "
          f"p99 {np.percentile(c, 99):.2f} us, max {c.max():.1f} us; file {path.stat().st_size / 1e6:.1f} MB")
    back = read_log(path)
    assert not back.truncated
    assert back.count("/odometry") == back.count("/commands/joints") == n_ticks
    assert back.count("/mpc/plan") == n_ticks // 4
    assert back.summary()["dropped"] == 0


def test_log_drops_and_counts_instead_of_raising(tmp_path):
    path = tmp_path / "drops.mcap"
    log = FlightLogger(path, max_queue=5)
    results = [log.log("/commands/rotors", 1.0 + 1e-3 * i, {"thrust_n": np.ones(6)}) for i in range(2000)]
    assert not all(results) and any(results)  # the writer keeps up with some, not all
    while log.pending:  # let the writer catch up
        time.sleep(0.005)
    assert not log.log("/no/such/topic", 1.0, {})
    assert not log.log(["unhashable"], 1.0, {})  # a wrong argument is counted, not raised
    assert log.log("/commands/rotors", 3.0, {"thrust_n": object()})  # queued; fails to encode in the writer
    assert log.log("/commands/rotors", 4.0, {"thrust_n": float("nan")})  # NaN is fine (null)
    dropped = results.count(False) + 2
    assert log.dropped == dropped
    log.close()
    log.close()  # idempotent
    assert not log.log("/commands/rotors", 5.0, {"thrust_n": np.ones(6)})  # after close: dropped
    back = read_log(path)
    assert not back.truncated
    assert back.count("/commands/rotors") == results.count(True) + 1
    stats = back.topic("/log/stats")[-1][1]
    assert stats["dropped"] == dropped and stats["errors"] == 1
    assert stats["unknown_topics"] == ["/no/such/topic"]  # the unhashable one is counted, not named
    assert "TypeError" in stats["last_error"]
    assert back.summary()["dropped"] == dropped and back.summary()["log_errors"] == 1


def test_register_channel_checks_its_schema(tmp_path):
    with FlightLogger(tmp_path / "reg.mcap") as log:
        with pytest.raises(ValueError, match="type"):
            log.register_channel("/bad", {"properties": {}})
        with pytest.raises(ValueError, match="requires"):
            log.register_channel("/bad", {"type": "object", "properties": {}, "required": ["x"]})
        with pytest.raises(ValueError, match="starts with"):
            log.register_channel("bad", CUSTOM)
        log.register_channel("/custom", CUSTOM)
        log.register_channel("/custom", CUSTOM)  # the same again: fine
        with pytest.raises(ValueError, match="another schema"):
            log.register_channel("/custom", {"type": "object"})


def test_an_existing_log_is_not_overwritten(tmp_path):
    path = tmp_path / "flight.mcap"
    FlightLogger(path).close()
    with pytest.raises(FileExistsError):
        FlightLogger(path)
    with FlightLogger(path, overwrite=True) as log:
        log.log("/supervisor", 1.0, {"state": "idle", "events": []})
    assert read_log(path).count("/supervisor") == 1


# -- truncated files ---------------------------------------------------------------------------


def test_every_cut_of_a_file_reads_up_to_its_last_complete_chunk(tmp_path):
    path = tmp_path / "full.mcap"
    with FlightLogger(path, chunk_size=2000, clock=FakeClock(0.0)) as log:
        log.register_channel("/custom", CUSTOM)
        for i in range(300):
            log.log("/custom", 1.0 + 0.01 * i, {"gain": float(i), "name": "x" * (i % 7)})
    data = path.read_bytes()
    full = [r["gain"] for _, r in read_log(path).topic("/custom")]
    assert full == [float(i) for i in range(300)]
    cut_path, previous = tmp_path / "cut.mcap", 0
    for n in [*range(0, len(data), 97), len(data) - 1]:
        cut_path.write_bytes(data[:n])
        back = read_log(cut_path)  # never raises
        assert back.truncated and back.error
        got = [r["gain"] for _, r in back.topic("/custom")]
        assert got == full[: len(got)]  # a prefix, no hole, nothing invented
        assert len(got) >= previous  # more bytes never give fewer messages
        previous = len(got)
    assert previous == 300  # the data section is complete long before the footer
    cut_path.write_bytes(data[: len(data) // 2] + b"\0" * 4096)  # a zero-filled tail (power loss)
    assert 0 < len(read_log(cut_path).topic("/custom")) < 300


# -- crashes and signals (a child process) ------------------------------------------------


def _spawn(mode: str, path: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(RUNTIME), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen([sys.executable, str(CHILD), mode, str(path), str(FLUSH_S)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _line(proc: subprocess.Popen, timeout_s: float = 8.0) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    if not ready:
        proc.kill()
        pytest.fail(f"no output from the child within {timeout_s} s; stderr: {proc.stderr.read()}")
    return proc.stdout.readline().strip()


def _ticks(path: Path):
    log = read_log(path)
    seqs = [r["seq"] for _, r in log.topic("/test/tick")]
    assert seqs == list(range(len(seqs))), "the records kept are a prefix, with no hole"
    assert log.count("/meta") == 1
    return log, seqs, [r["t"] for _, r in log.topic("/test/tick")]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_stops_the_loop_and_finishes_the_file(tmp_path, sig):
    path = tmp_path / "sig.mcap"
    proc = _spawn("sigint" if sig == signal.SIGINT else "sigterm", path)
    assert _line(proc) == "ready"
    proc.send_signal(sig)
    word, accepted = _line(proc).split()
    assert word == "stopped" and proc.wait(5) == 0
    log, seqs, _ = _ticks(path)
    assert not log.truncated
    assert len(seqs) == int(accepted) > 100  # every record the logger accepted is in the file
    assert log.summary()["dropped"] >= 0


@pytest.mark.parametrize("mode", ["raise", "thread"])
def test_unhandled_exception_still_finishes_the_file(tmp_path, mode):
    """An exception that ends the program (main thread, or the control thread) goes through
    the atexit hook: the file is complete and holds every record up to the crash."""
    path = tmp_path / f"{mode}.mcap"
    proc = _spawn(mode, path)
    assert _line(proc) == "ready"
    _, last_seq, _ = _line(proc).split()
    rc = proc.wait(5)
    assert "a crash in the control" in proc.stderr.read()
    assert rc == (1 if mode == "raise" else 0)
    log, seqs, _ = _ticks(path)
    assert not log.truncated
    assert seqs[-1] == int(last_seq)


def test_os_exit_keeps_all_but_the_last_flush_interval(tmp_path):
    path = tmp_path / "exit.mcap"
    proc = _spawn("os_exit", path)
    assert _line(proc) == "ready"
    _, last_seq, last_t = _line(proc).split()
    assert proc.wait(5) == 3
    log, seqs, ts = _ticks(path)
    assert log.truncated
    lag = float(last_t) - ts[-1]
    print(f"\nos._exit: {len(seqs)} of {int(last_seq) + 1} ticks kept, the last {lag * 1e3:.0f} ms lost")
    assert lag <= 2 * FLUSH_S + SLACK_S


def test_kill_9_keeps_all_but_the_last_flush_interval(tmp_path):
    path = tmp_path / "kill9.mcap"
    proc = _spawn("kill9", path)
    assert _line(proc) == "ready"
    time.sleep(0.4)
    t_kill = time.monotonic()
    proc.kill()
    assert proc.wait(5) == -signal.SIGKILL
    log, seqs, ts = _ticks(path)
    assert log.truncated
    lag = t_kill - ts[-1]
    print(f"\nkill -9: {len(seqs)} ticks kept ({len(seqs) * 0.0025:.2f} s of log), the last {lag * 1e3:.0f} ms lost")
    assert lag <= 2 * FLUSH_S + SLACK_S
    assert log.count("/odometry") >= len(seqs) - 1


def test_module_imports_neither_jax_nor_matplotlib():
    code = "import sys, borinot_runtime.log; print(sorted(m for m in ('jax', 'matplotlib') if m in sys.modules))"
    env = {**os.environ, "PYTHONPATH": str(RUNTIME)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == "[]"


# -- summary and figure -----------------------------------------------------------------------


def _synthetic(path: Path) -> None:
    """2 s at 400 Hz: the base flies 0.1 m ahead (in x) of a plan that moves at 1 m/s."""
    clock = FakeClock(0.0)
    with FlightLogger(path, clock=clock) as log:
        log.log_meta("goto", "borinot", config={"rate_hz": 400})
        nodes = np.arange(11) * 0.02
        for k in range(800):
            t = 10.0 + k / 400
            if k % 4 == 0:
                states = np.zeros((11, 17))
                states[:, 0], states[:, 2] = t + nodes, 1.0
                log.log("/mpc/plan", t, {"t": t, "solve_ms": 1.0 + (k % 40) / 10, "status": 0, "iterations": 2,
                                         "cost": 1.0, "dt_s": 0.02, "states": states, "controls": np.zeros((10, 8)),
                                         "reference_position_m": np.array([12.0, 0.0, 1.0])})
            log.log("/odometry", t + 1e-4, Odometry(np.array([t + 1e-4 + 0.1, 0.0, 1.0]), np.array([0, 0, 0, 1.0]),
                                                    np.zeros(3), np.zeros(3), t, t + 1e-4))
            log.log("/commands/rotors", t, {"thrust_n": np.full(6, 4.0 + np.sin(t))})
            if k % 200 == 0:
                state = "flying" if k < 600 else "fallback"
                log.log("/supervisor", t, {"state": state, "events": ["odometry_stale"] if k == 600 else []})
            if k % 400 == 399:
                log.log("/timing", t, {"window_s": 1.0, "ticks": 400, "overruns": k // 400,
                                       "compute_ms": {"p50": 0.5 + k // 400, "p99": 1.0 + k // 400, "max": 2.0},
                                       "input_age_ms": {"odometry": {"p50": 3.0, "p99": 5.0, "max": 7.0}}})
        log.log("/typo", 11.0, {})  # an unknown topic: dropped, counted
        clock.set(12.0)


def test_summary(tmp_path):
    path = tmp_path / "flight.mcap"
    _synthetic(path)
    s = read_log(path).summary()
    json.dumps(s)  # JSON-ready
    assert not s["truncated"] and s["dropped"] == 1 and s["log_errors"] == 0
    assert s["messages"]["/odometry"] == 800 and s["messages"]["/mpc/plan"] == 200
    assert s["t_start_s"] == pytest.approx(0.0) and s["duration_s"] == pytest.approx(12.0)
    assert s["supervisor"]["events"] == [[pytest.approx(11.5), "odometry_stale"]]
    assert [x[1] for x in s["supervisor"]["states"]] == ["flying", "fallback"]
    assert s["supervisor"]["final_state"] == "fallback"
    assert s["timing"]["ticks"] == 800 and s["timing"]["overruns"] == 1
    assert s["timing"]["compute_ms"] == {"p50": 1.0, "p99": 2.0, "max": 2.0}
    assert s["timing"]["input_age_ms"]["odometry"] == {"p50": 3.0, "p99": 5.0, "max": 7.0}
    assert s["solve_ms"]["max"] == pytest.approx(4.6) and s["solve_ms"]["p50"] == pytest.approx(2.8)
    assert s["status"] == {"0": 200}
    err = s["tracking_error_m"]
    assert err["rms"] == pytest.approx(0.1, abs=1e-6) and err["max"] == pytest.approx(0.1, abs=1e-6)
    assert err["rms_xyz"] == pytest.approx([0.1, 0.0, 0.0], abs=1e-6) and err["coverage"] == 1.0
    assert s["reference_error_m"]["max"] == pytest.approx(12.0 - 10.0 - 0.1 - 1e-4, abs=1e-6)


def test_plot_writes_a_png_atomically(tmp_path):
    path = tmp_path / "flight.mcap"
    _synthetic(path)
    png = read_log(path).plot(tmp_path / "flight.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    sparse = tmp_path / "sparse.mcap"
    with FlightLogger(sparse) as log:
        log.log("/commands/rotors", 1.0, {"thrust_n": np.ones(6)})
    read_log(sparse).plot(tmp_path / "sparse.png")  # missing panels say "no ...", no error
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight.mcap", "flight.png", "sparse.mcap", "sparse.png"]


def test_log_commands_refuse_a_file_that_is_not_a_flight_log(tmp_path, capsys):
    """`borinot log summary|plot` and `borinot replay` on another kind of file: one error line, exit 2."""
    from borinot_jax.cli import main

    other = tmp_path / "mission.yaml"
    other.write_text("# Borinot mission\nname: x\n")
    for argv in (["log", "summary", str(other)], ["log", "plot", str(other)], ["replay", str(other)]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "not an MCAP flight log" in err and err.count("\n") == 1, err
