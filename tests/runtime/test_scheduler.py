"""Absolute-deadline scheduling (FakeClock), timing statistics against numpy, the periodic
summary, one short real-clock smoke run, and the best-effort real-time setup."""

import errno
import gc
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from borinot_runtime import realtime
from borinot_runtime.clock import FakeClock, MonotonicClock
from borinot_runtime.realtime import RealtimeReport, StepStatus, configure_realtime
from borinot_runtime.scheduler import DEFAULT_QUANTITIES, PeriodicSummary, RateScheduler, TimingStats, format_summary

RATE = 400.0
T = 1.0 / RATE


class OversleepingClock(FakeClock):
    """A FakeClock whose sleeps end late by a given (e.g. random) amount, like an OS."""

    def __init__(self, t0: float, late):
        super().__init__(t0)
        self.late = late

    def sleep_until(self, t: float) -> None:
        super().sleep_until(t)
        if t >= self.now() - 1e-12:
            self.advance(self.late())


def test_first_tick_starts_the_clock_and_later_ones_are_on_deadlines():
    clock = FakeClock(5.0)
    s = RateScheduler(clock, RATE)
    t = s.wait_next()
    assert (t.index, t.deadline, t.woke, t.lateness_s, t.overrun, t.skipped) == (0, 5.0, 5.0, 0.0, False, 0)
    assert math.isnan(t.period_s) and s.t0 == 5.0
    clock.advance(0.3 * T)
    t = s.wait_next()
    assert t.index == 1 and t.woke == t.deadline == 5.0 + T and t.period_s == pytest.approx(T)


def test_deadline_before_start_is_an_error_and_rates_are_checked():
    with pytest.raises(RuntimeError, match="wait_next"):
        RateScheduler(FakeClock(), RATE).deadline(3)
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="rate_hz"):
            RateScheduler(FakeClock(), bad)


def test_no_drift_over_10k_ticks_with_compute_time():
    clock, rng = FakeClock(1000.0), np.random.default_rng(0)
    s = RateScheduler(clock, RATE)
    s.wait_next()
    compute = rng.uniform(0.0, 0.95 * T, size=10_000)
    for k in range(1, 10_001):
        clock.advance(compute[k - 1])
        t = s.wait_next()
        assert t.index == k and not t.overrun
        assert t.deadline == 1000.0 + k * T  # computed as t0 + k T, never accumulated
    assert clock.now() == pytest.approx(1000.0 + 10_000 * T, abs=1e-9)
    assert (s.ticks, s.overruns, s.skipped) == (10_001, 0, 0)


def test_late_wakeups_do_not_accumulate():
    rng = np.random.default_rng(1)
    clock = OversleepingClock(0.0, late=lambda: rng.uniform(0.0, 0.5 * T))
    s = RateScheduler(clock, RATE)
    first = s.wait_next().woke
    for _ in range(10_000):
        clock.advance(0.3 * T)  # compute + lateness < T: never an overrun
        t = s.wait_next()
    assert s.overruns == 0 and t.index == 10_000
    assert 0.0 <= t.lateness_s < 0.5 * T  # the last wake-up is late by one sleep's error only
    assert (t.woke - first) / 10_000 == pytest.approx(T, abs=0.5 * T / 10_000)


@pytest.mark.parametrize("late_periods", [0.1, 0.5, 1.0 - 1e-6])
def test_lateness_up_to_one_period_runs_at_once_then_recovers(late_periods):
    clock = FakeClock(0.0)
    s = RateScheduler(clock, RATE)
    s.wait_next()
    clock.advance(T + late_periods * T)  # tick 1's deadline passed by late_periods * T
    t = s.wait_next()
    assert t.index == 1 and not t.overrun and t.skipped == 0
    assert t.lateness_s == pytest.approx(late_periods * T)
    t = s.wait_next()
    assert t.index == 2 and t.woke == t.deadline == 2 * T and t.lateness_s == 0.0


@pytest.mark.parametrize("late_periods,skipped", [(1.0 + 1e-6, 2), (1.5, 2), (2.0 + 1e-6, 3), (7.3, 8)])
def test_overrun_skips_to_the_next_future_deadline_keeping_phase(late_periods, skipped):
    clock = FakeClock(0.0)
    s = RateScheduler(clock, RATE)
    s.wait_next()
    clock.advance(T + late_periods * T)
    now = clock.now()
    t = s.wait_next()
    assert t.overrun and t.skipped == skipped and t.index == 1 + skipped
    assert t.deadline == t.index * T and t.deadline > now  # a future deadline, on the original grid
    assert t.woke == t.deadline and t.deadline - now <= T
    assert (s.overruns, s.skipped) == (1, skipped)
    t = s.wait_next()
    assert t.index == 2 + skipped and not t.overrun


def test_overrun_when_landing_exactly_on_a_later_deadline():
    clock = FakeClock(0.0)
    s = RateScheduler(clock, 4.0)  # T = 0.25 s, exact in binary
    s.wait_next()
    clock.set(0.75)  # tick 1 (0.25) passed by two periods; 0.75 itself is not in the future
    t = s.wait_next()
    assert t.overrun and t.index == 4 and t.deadline == 1.0


# -- statistics -------------------------------------------------------------------------------------


def known_data(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).exponential(1e-4, size=(n, len(DEFAULT_QUANTITIES)))


def test_summary_matches_numpy_percentiles():
    data = known_data(1000)
    stats = TimingStats(capacity=2000)
    for row in data:
        stats.record(*row)
    summary = stats.summary()
    assert summary["ticks"] == 1000 and summary["overruns"] == 0
    for j, name in enumerate(DEFAULT_QUANTITIES):
        s = summary[name]
        assert s["n"] == 1000
        assert s["p50"] == pytest.approx(np.percentile(data[:, j], 50), rel=1e-12)
        assert s["p99"] == pytest.approx(np.percentile(data[:, j], 99), rel=1e-12)
        assert s["max"] == data[:, j].max()


def test_ring_keeps_the_newest_samples_in_order_without_reallocating():
    data = known_data(250, seed=2)
    stats = TimingStats(capacity=100)
    buffer = stats._values
    for i, row in enumerate(data):
        stats.record(*row, overrun=(i % 50 == 0))
    assert stats._values is buffer and buffer.shape == (100, len(DEFAULT_QUANTITIES))
    assert len(stats) == 100 and stats.total == 250
    np.testing.assert_array_equal(stats.values("compute_s"), data[150:, 1])
    np.testing.assert_array_equal(stats.values("compute_s", last=7), data[243:, 1])
    s = stats.summary(last=60)
    assert s["ticks"] == 60 and s["compute_s"]["p99"] == pytest.approx(np.percentile(data[190:, 1], 99))
    assert (s["overruns"], s["overruns_total"]) == (1, 5)  # 200 is in the window; 0, 50, …, 200 in all
    assert stats.summary(last=10_000)["ticks"] == 100 and stats.summary(last=0)["ticks"] == 0


def test_nonfinite_values_are_left_out_and_summary_is_strict_json():
    stats = TimingStats(capacity=10, quantities=("compute_s", "plan_age_s", "joint_age_s"))
    for x in (1e-3, 2e-3, 3e-3):
        stats.record(x, math.inf, math.nan)
    stats.record(4e-3, 5e-3, math.nan)
    s = stats.summary()
    json.dumps(s, allow_nan=False)
    assert s["compute_s"]["n"] == 4 and s["compute_s"]["max"] == 4e-3
    assert s["plan_age_s"] == {"p50": 5e-3, "p99": 5e-3, "max": 5e-3, "n": 1}
    assert s["joint_age_s"] == {"p50": None, "p99": None, "max": None, "n": 0}
    empty = TimingStats(capacity=4).summary()
    assert empty["ticks"] == 0 and all(empty[q]["n"] == 0 for q in DEFAULT_QUANTITIES)


def test_record_checks_its_arguments():
    stats = TimingStats(capacity=4)
    with pytest.raises(ValueError, match="expected 6 values"):
        stats.record(1.0, 2.0)
    with pytest.raises(ValueError, match="distinct"):
        TimingStats(quantities=("a", "a"))
    with pytest.raises(ValueError, match="capacity"):
        TimingStats(capacity=0)


def test_periodic_summary_covers_the_ticks_since_the_previous_one():
    stats = TimingStats(capacity=1000, quantities=("compute_s",))
    sink = []
    periodic = PeriodicSummary(stats, period_s=1.0, sink=sink.append)
    t, values = 0.0, []
    assert periodic.poll(t) is None  # starts the period
    emitted = []
    for k in range(1, 1001):  # 2.5 s at 400 Hz
        t = k / RATE
        stats.record(k * 1e-6)
        values.append(k * 1e-6)
        out = periodic.poll(t)
        if out is not None:
            emitted.append((k, out))
    assert [k for k, _ in emitted] == [400, 800] and [s for _, s in emitted] == sink
    first, second = sink
    assert first["ticks"] == 400 and first["t"] == pytest.approx(1.0)
    assert first["compute_s"]["max"] == pytest.approx(400e-6)
    assert second["ticks"] == 400 and second["compute_s"]["p50"] == pytest.approx(np.percentile(values[400:800], 50))
    line = format_summary(second)
    assert line.startswith("400 ticks, 0 overruns") and "compute p50" in line and line.endswith("(ms)")


def test_periodic_summary_after_a_long_gap_emits_once_and_realigns():
    stats = TimingStats(capacity=10, quantities=("compute_s",))
    periodic = PeriodicSummary(stats, period_s=1.0)
    periodic.poll(0.0)
    stats.record(1e-3)
    assert periodic.poll(3.7)["ticks"] == 1
    assert periodic.poll(3.9) is None and periodic.poll(4.0) is not None


def test_format_summary_of_missing_quantities():
    stats = TimingStats(capacity=4, quantities=("compute_s", "plan_age_s"))
    stats.record(1e-3, math.inf)
    assert "plan_age -" in format_summary(stats.summary())


# -- real clock ---------------------------------------------------------------------------------------------


def test_real_clock_smoke_400hz_for_a_quarter_second():
    """Counts only: the shared CI machine gives no timing guarantee."""
    clock = MonotonicClock()
    s = RateScheduler(clock, RATE)
    stats = TimingStats(capacity=512)
    t0 = s.wait_next().woke
    while True:
        tick = s.wait_next()
        stats.record(tick.lateness_s, 0.0, tick.period_s, math.nan, math.nan, math.nan, overrun=tick.overrun)
        if tick.woke - t0 >= 0.25:
            break
    assert s.ticks + s.skipped == tick.index + 1  # every deadline either woke or was skipped
    assert tick.deadline <= tick.woke and s.ticks >= 2
    assert 50 <= tick.index + 1 <= 1000  # ~100 deadlines in 0.25 s; bounds loose on purpose
    summary = stats.summary()
    assert summary["ticks"] == s.ticks - 1 and summary["overruns"] == s.overruns
    assert summary["wake_lateness_s"]["n"] == s.ticks - 1
    json.dumps(summary, allow_nan=False)


# -- real-time setup ----------------------------------------------------------------------------------------


SETPRIV = shutil.which("setpriv")


@pytest.mark.parametrize("user", ["current", "unprivileged"])
def test_configure_realtime_never_raises_whatever_the_user(user):
    """The real calls, in a child process so that the test process keeps its scheduling;
    again as ``nobody`` without capabilities when the tests run as root."""
    prefix = []
    if user == "unprivileged":
        if os.geteuid() != 0 or SETPRIV is None:
            pytest.skip("needs root and setpriv to drop privileges")
        prefix = [SETPRIV, "--reuid=65534", "--regid=65534", "--clear-groups", "--inh-caps=-all"]
    runtime = Path(__file__).resolve().parents[2] / "runtime"
    code = (f"import sys; sys.path.insert(0, {str(runtime)!r}); import json; "
            "from borinot_runtime.realtime import configure_realtime; "
            "r = configure_realtime(cpu=0); print(r.message()); print(json.dumps(r.as_dict()))")
    out = subprocess.run(prefix + [sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    if user == "unprivileged" and out.returncode != 0 and ("Permission denied" in out.stderr
                                                           or "ModuleNotFoundError" in out.stderr):
        pytest.skip(f"nobody cannot read the interpreter or the checkout: {out.stderr.strip()[-200:]}")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert lines[0].startswith("real-time setup:")
    steps = json.loads(lines[-1])
    assert set(steps) == {"scheduler", "affinity", "memory_lock", "gc_freeze"}
    assert all(s["status"] in {"applied", "failed"} and s["detail"] for s in steps.values())
    assert steps["gc_freeze"]["status"] == "applied"
    if user == "unprivileged":
        assert steps["scheduler"]["status"] == "failed" and "not permitted" in steps["scheduler"]["detail"]


def test_configure_realtime_reports_each_refusal(monkeypatch):
    def no_fifo(*args):
        raise PermissionError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", no_fifo)
    monkeypatch.setattr(realtime, "_mlockall", lambda flags: errno.EPERM)
    report = configure_realtime(priority=80, cpu=10_000, freeze_gc=False)
    assert isinstance(report, RealtimeReport) and not report.all_applied
    assert report.step("scheduler").status is StepStatus.FAILED and "CAP_SYS_NICE" in report.step("scheduler").detail
    assert report.step("affinity").status is StepStatus.FAILED and "10000" in report.step("affinity").detail
    lock = report.step("memory_lock")
    assert lock.status is StepStatus.FAILED and "CAP_IPC_LOCK" in lock.detail
    assert report.step("gc_freeze").status is StepStatus.SKIPPED
    msg = report.message()
    assert "3 step(s) not applied" in msg and msg.count("\n") == 4
    with pytest.raises(KeyError, match="steps"):
        report.step("nope")


def test_configure_realtime_other_failures(monkeypatch):
    monkeypatch.setattr(realtime, "_mlockall", lambda flags: errno.ENOMEM)
    r = configure_realtime(priority=1000, cpu=None, freeze_gc=False)  # out of range: never applied
    assert r.step("scheduler").status is StepStatus.FAILED and "range" in r.step("scheduler").detail
    assert r.step("affinity").status is StepStatus.SKIPPED
    assert "memlock limit" in r.step("memory_lock").detail

    def no_libc(flags):
        raise AttributeError("undefined symbol: mlockall")

    monkeypatch.setattr(realtime, "_mlockall", no_libc)
    monkeypatch.delattr(os, "sched_setscheduler")
    r = configure_realtime(priority=80, freeze_gc=False)
    assert "not available" in r.step("scheduler").detail and "not available" in r.step("memory_lock").detail


def test_configure_realtime_skips_what_is_not_asked_and_freezes_gc():
    r = configure_realtime(priority=None, cpu=None, lock_memory=False, freeze_gc=False)
    assert r.all_applied and all(s.status is StepStatus.SKIPPED for s in r.steps)
    assert r.message().startswith("real-time setup: all requested steps applied")
    try:
        r = configure_realtime(priority=None, cpu=None, lock_memory=False, freeze_gc=True)
        assert r.step("gc_freeze").status is StepStatus.APPLIED and gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()
