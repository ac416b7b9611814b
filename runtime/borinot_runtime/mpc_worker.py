"""The MPC worker: solves the MPC at its own rate in a thread beside the tracking loop.

Why a thread suffices (measured, benchmarks/bench_runtime.py and RESULTS.md): compiled JAX
releases the GIL while it runs, so the 400 Hz loop keeps its period while a tick solves;
the loop's own JAX call is not queued behind the solve. A slow solve therefore never delays
a tracking tick: the loop tracks the previous plan, and the supervisor's plan-age watchdog
decides when that plan is too old.

Each tick (absolute deadlines of :class:`~borinot_runtime.scheduler.RateScheduler`): take the
newest state estimate and its mission time from ``estimate()``, run one compiled MPC tick
warm-started from the previous one, and hand a :class:`~borinot_runtime.plan.Plan` to
``publish``. An exception inside a tick is reported through ``on_error`` and ends the worker
(the supervisor then falls back): the worker never restarts itself half-way through a flight.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable

import numpy as np

from .clock import Clock
from .plan import Plan, PlanSource


class MPCWorker:
    """Runs ``mpc`` (a compiled :class:`borinot_jax.mpc.MPC`) at ``rate_hz``.

    Args:
      mpc: the controller (call ``mpc.compile`` before :meth:`start`).
      clock: the runtime clock. rate_hz: tick rate (100 Hz on Borinot).
      estimate: returns ``(x (nx,), mission time [s])`` or None when no estimate exists yet.
      publish: receives each new plan (called from the worker thread).
      on_error: receives the traceback text when a tick raises.
    """

    def __init__(self, mpc, clock: Clock, rate_hz: float, estimate: Callable[[], tuple[np.ndarray, float] | None],
                 publish: Callable[[Plan], None], on_error: Callable[[str], None] | None = None):
        self.mpc, self.clock, self.period = mpc, clock, 1.0 / rate_hz
        self._estimate, self._publish, self._on_error = estimate, publish, on_error
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._state = None
        self.ticks = 0
        self.deadline_misses = 0  # ticks whose solve took longer than the period
        self.solve_ms: list[float] = []
        self.error: str | None = None
        self._fail_next = False

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="mpc-worker", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def inject_failure(self) -> None:
        """Fault injection (tests): the next tick raises, which ends the worker."""
        self._fail_next = True

    def _tick(self) -> None:
        import jax
        import jax.numpy as jnp

        got = self._estimate()
        if got is None:
            return
        x, t = got
        dtype = self.mpc.params.reference.xs.dtype
        if self._state is None:
            self._state = self.mpc.init(jnp.asarray(x, dtype), t)
        if self._fail_next:
            raise RuntimeError("injected MPC worker failure")
        start = time.perf_counter()
        out = self.mpc.step(self._state, x, t)
        jax.block_until_ready(out.us)
        solve_ms = 1e3 * (time.perf_counter() - start)
        self._state = out.state
        self.ticks += 1
        self.solve_ms.append(solve_ms)
        if solve_ms > 1e3 * self.period:
            self.deadline_misses += 1
        stats = out.stats
        self._publish(Plan(out.xs, out.us, out.K, float(t), self.mpc.config.dt, PlanSource.MPC, self.clock.now(),
                           solve_ms, int(stats.status), int(stats.iterations), float(stats.cost)))

    def _run(self) -> None:
        from .scheduler import RateScheduler

        sched = RateScheduler(self.clock, 1.0 / self.period)
        while not self._stop.is_set():
            try:
                self._tick()
            except Exception:  # noqa: BLE001 - reported, and the supervisor falls back
                self.error = traceback.format_exc()
                if self._on_error is not None:
                    self._on_error(self.error)
                return
            sched.wait_next()
