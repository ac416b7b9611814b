"""Fixed-rate scheduling on absolute deadlines, and the loop's timing statistics.

**What.** :class:`RateScheduler` wakes the control loop at ``t0 + k T`` (T = 1 / rate);
:class:`TimingStats` keeps the last N ticks' timings in preallocated numpy arrays and
summarises them as percentiles; :class:`PeriodicSummary` turns that into a summary once per
second (for the log and the console).

**Why absolute deadlines.** Sleeping "T after the last wake-up" accumulates every wake-up
delay, so a 400 Hz loop drifts below 400 Hz and its phase wanders against the flight
controller's. Deadlines computed as ``t0 + k T`` (a multiplication, not a running sum) never
drift: a late wake-up shortens the next wait instead.

**Overruns.** If a tick's deadline has already passed by *more than one period* when
:meth:`RateScheduler.wait_next` is called (the previous tick's work, or the OS, took too
long), that tick is an **overrun**: it is counted, the missed deadlines are dropped
(``skipped``) and the loop waits for the next deadline still in the future, keeping the
original phase. Running the missed ticks back-to-back instead would send a burst of
commands computed from the same, old inputs. Lateness up to one period is absorbed: the
tick runs at once and the next one is on time again.

All times are seconds of the injected :class:`~.clock.Clock`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from .clock import Clock


@dataclasses.dataclass(frozen=True, slots=True)
class Tick:
    """One wake-up of the loop.

    Attributes:
      index: k of the deadline ``t0 + k T`` this tick woke for (0: the first tick).
      deadline: that deadline [s]. woke: the clock time when ``wait_next`` returned [s].
      lateness_s: ``woke - deadline`` [s] (>= 0 on a real clock).
      period_s: time since the previous tick woke [s] (NaN for the first tick).
      overrun: the deadline due at this call had passed by more than one period.
      skipped: deadlines dropped by this call (0 unless ``overrun``).
    """

    index: int
    deadline: float
    woke: float
    lateness_s: float
    period_s: float
    overrun: bool
    skipped: int


class RateScheduler:
    """Wakes a loop at ``rate_hz`` on absolute deadlines (module docstring: overruns).

    The first :meth:`wait_next` fixes ``t0`` at the current time and returns at once (tick
    0); each later call sleeps until ``t0 + k T`` for the next k.
    """

    def __init__(self, clock: Clock, rate_hz: float):
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be a positive finite number, got {rate_hz}")
        self.clock = clock
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self.t0: float | None = None
        self.ticks = 0  # wake-ups so far
        self.overruns = 0  # wake-ups that were overruns
        self.skipped = 0  # deadlines dropped in all
        self._k = 0
        self._last_woke = math.nan

    def deadline(self, k: int) -> float:
        """The k-th deadline ``t0 + k T`` [s] (after the first tick)."""
        if self.t0 is None:
            raise RuntimeError("the scheduler has not started: call wait_next() first")
        return self.t0 + k * self.period_s

    def wait_next(self) -> Tick:
        """Sleep until the next deadline (dropping missed ones on an overrun); return the tick."""
        clock, period = self.clock, self.period_s
        overrun, skipped = False, 0
        if self.t0 is None:
            self.t0 = clock.now()
            k = 0
        else:
            k = self._k + 1
            now = clock.now()
            if now - (self.t0 + k * period) > period:
                overrun = True
                k_next = max(k + 1, int((now - self.t0) / period))
                while self.t0 + k_next * period <= now:  # the first deadline still ahead
                    k_next += 1
                skipped = k_next - k
                k = k_next
            clock.sleep_until(self.t0 + k * period)
        deadline = self.t0 + k * period
        woke = clock.now()
        tick = Tick(k, deadline, woke, woke - deadline, woke - self._last_woke, overrun, skipped)
        self._k, self._last_woke = k, woke
        self.ticks += 1
        self.overruns += overrun
        self.skipped += skipped
        return tick


DEFAULT_QUANTITIES = ("wake_lateness_s", "compute_s", "period_s", "odometry_age_s", "joint_age_s", "plan_age_s")


class TimingStats:
    """A ring buffer of the last ``capacity`` ticks' timings, and their percentiles.

    Each tick records one value per quantity (seconds; NaN: not measured this tick, inf:
    the input was never received) and whether it overran. Storage is allocated once
    (``capacity x len(quantities)`` float64), so recording costs no allocation that grows.

    Example, in the loop::

        stats = TimingStats(capacity=4000)
        tick = scheduler.wait_next()
        ...                                   # read, decide, compute, send
        stats.record(tick.lateness_s, compute_s, tick.period_s,
                     d.odometry_age_s, d.joint_age_s, d.plan_age_s, overrun=tick.overrun)
    """

    def __init__(self, capacity: int = 4096, quantities: Sequence[str] = DEFAULT_QUANTITIES):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        if len(set(quantities)) != len(quantities) or not quantities:
            raise ValueError(f"quantities must be distinct names, got {quantities}")
        self.capacity = int(capacity)
        self.quantities = tuple(quantities)
        self._index = {name: j for j, name in enumerate(self.quantities)}
        self._values = np.full((self.capacity, len(self.quantities)), np.nan)
        self._overrun = np.zeros(self.capacity, dtype=bool)
        self.total = 0  # ticks recorded since creation (not capped)
        self.overruns_total = 0

    def record(self, *values: float, overrun: bool = False) -> None:
        """Store one tick: one value per quantity, in the order of ``quantities``."""
        if len(values) != len(self.quantities):
            raise ValueError(f"expected {len(self.quantities)} values {self.quantities}, got {len(values)}")
        i = self.total % self.capacity
        self._values[i] = values
        self._overrun[i] = overrun
        self.total += 1
        self.overruns_total += bool(overrun)

    def __len__(self) -> int:
        """Ticks currently stored (at most ``capacity``)."""
        return min(self.total, self.capacity)

    def values(self, name: str, last: int | None = None) -> np.ndarray:
        """A copy of one quantity's stored values, oldest first (the last ``last`` only)."""
        return self._values[self._window(last), self._index[name]]

    def summary(self, last: int | None = None) -> dict:
        """p50 / p99 / max of each quantity over the stored ticks (the last ``last`` only).

        Non-finite values (not measured, never received) are left out of the percentiles;
        ``n`` counts the finite ones, and a quantity with none has ``None`` statistics.
        Percentiles are numpy's default (linear interpolation). Returns a JSON-serialisable
        dict: ``{"ticks", "overruns" (in the window), "overruns_total", <quantity>: {"p50",
        "p99", "max", "n"}}``, all times in seconds.
        """
        rows = self._window(last)
        out: dict = {
            "ticks": len(rows),
            "overruns": int(self._overrun[rows].sum()),
            "overruns_total": self.overruns_total,
        }
        block = self._values[rows]
        for j, name in enumerate(self.quantities):
            col = block[:, j]
            col = col[np.isfinite(col)]
            if col.size:
                p50, p99 = np.percentile(col, [50.0, 99.0])
                out[name] = {"p50": float(p50), "p99": float(p99), "max": float(col.max()), "n": int(col.size)}
            else:
                out[name] = {"p50": None, "p99": None, "max": None, "n": 0}
        return out

    def _window(self, last: int | None) -> np.ndarray:
        n = len(self) if last is None else max(0, min(int(last), len(self)))
        end = self.total % self.capacity  # one past the newest row
        return (np.arange(end - n, end) % self.capacity) if n else np.zeros(0, dtype=int)


class PeriodicSummary:
    """Emits a :meth:`TimingStats.summary` of the ticks recorded since the previous one,
    once per ``period_s`` (1 Hz by default).

    Call :meth:`poll` every tick (cheap until a period has passed), or from a
    lower-priority thread. The first call only starts the period. Each emitted summary gets
    ``"t"`` (the poll time [s]) and goes to ``sink`` (e.g. the log, or
    ``lambda s: print(format_summary(s))``) and is returned.
    """

    def __init__(self, stats: TimingStats, period_s: float = 1.0, sink: Callable[[dict], None] | None = None):
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.stats = stats
        self.period_s = float(period_s)
        self.sink = sink
        self._next: float | None = None
        self._last_total = 0

    def poll(self, now: float) -> dict | None:
        """Return (and sink) a summary if a period has passed since the last one, else None."""
        if self._next is None:
            self._next = now + self.period_s
            self._last_total = self.stats.total
            return None
        if now < self._next:
            return None
        summary = self.stats.summary(last=self.stats.total - self._last_total)
        summary["t"] = now
        self._last_total = self.stats.total
        self._next += self.period_s * max(1, math.floor((now - self._next) / self.period_s) + 1)
        if self.sink is not None:
            self.sink(summary)
        return summary


def format_summary(summary: dict) -> str:
    """One console line of a summary, times in milliseconds."""
    parts = [f"{summary['ticks']} ticks, {summary['overruns']} overruns"]
    for name, s in summary.items():
        if isinstance(s, dict):
            label = name.removesuffix("_s")
            if s["n"]:
                parts.append(f"{label} p50 {s['p50'] * 1e3:.3f} p99 {s['p99'] * 1e3:.3f} max {s['max'] * 1e3:.3f}")
            else:
                parts.append(f"{label} -")
    return " | ".join(parts) + " (ms)"
