"""Time sources: the runtime reads time only through a :class:`Clock`.

:class:`MonotonicClock` is the wall clock of a real run (``time.monotonic_ns``, immune to
NTP steps). :class:`FakeClock` is advanced by hand (unit tests of the supervisor) or by a
replay, so logic that depends on time is tested without sleeping.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    """A monotonic time source [s] that can sleep until an absolute time."""

    def now(self) -> float:
        """Seconds since an arbitrary fixed origin (monotonic)."""
        ...

    def sleep_until(self, t: float) -> None:
        """Return at (not before) time ``t`` [s]; at once if ``t`` is past."""
        ...


class MonotonicClock:
    """The process's monotonic clock, with a hybrid sleep: ``time.sleep`` until ``spin_s``
    before the deadline, then a busy wait (Linux wakes a sleeping thread up to ~0.1 ms late
    without an RT kernel; the spin makes the deadline exact at a small CPU cost)."""

    def __init__(self, spin_s: float = 2e-4):
        self.spin_s = spin_s

    def now(self) -> float:
        return time.monotonic_ns() * 1e-9

    def sleep_until(self, t: float) -> None:
        remaining = t - self.now()
        if remaining > self.spin_s:
            time.sleep(remaining - self.spin_s)
        while self.now() < t:
            pass


class FakeClock:
    """A clock that moves only when told: :meth:`advance` / :meth:`set`, or
    :meth:`sleep_until` (which jumps to the deadline). Thread-safe."""

    def __init__(self, t0: float = 0.0):
        self._t = float(t0)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

    def set(self, t: float) -> None:
        with self._lock:
            if t < self._t:
                raise ValueError(f"a monotonic clock cannot go back ({t} < {self._t})")
            self._t = float(t)

    def advance(self, dt: float) -> None:
        with self._lock:
            if dt < 0:
                raise ValueError(f"a monotonic clock cannot go back (dt = {dt})")
            self._t += float(dt)

    def sleep_until(self, t: float) -> None:
        with self._lock:
            self._t = max(self._t, float(t))
