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


def mpc_tick(mpc, state, x, t: float):
    """One MPC tick from ``state`` (None: the first), synchronously: (new state, output).
    The worker and a replay run exactly this, so a replay recomputes the same plans."""
    import jax
    import jax.numpy as jnp

    if state is None:
        state = mpc.init(jnp.asarray(x, mpc.params.reference.xs.dtype), t)
    out = mpc.step(state, x, t)
    jax.block_until_ready(out.us)
    return out.state, out


def plan_of(out, t: float, dt: float, t_received: float, solve_ms: float, tick: int) -> Plan:
    """The :class:`Plan` of an MPC output solved at mission time t."""
    stats = out.stats
    return Plan(out.xs, out.us, out.K, float(t), dt, PlanSource.MPC, t_received, solve_ms, int(stats.status),
                int(stats.iterations), float(stats.cost), tick)


class MPCWorker:
    """Runs ``mpc`` (a compiled :class:`borinot_jax.mpc.MPC`) at ``rate_hz``.

    Args:
      mpc: the controller (call ``mpc.compile`` before :meth:`start`).
      clock: the runtime clock. rate_hz: tick rate (100 Hz on Borinot).
      estimate: returns ``(x (nx,), mission time [s])`` or None when no estimate exists yet.
      publish: receives each new plan (called from the worker thread).
      on_error: receives the traceback text when a tick raises.
      on_input: receives ``(tick, x, tau)`` before each solve (the log's replay input).
    """

    def __init__(self, mpc, clock: Clock, rate_hz: float, estimate: Callable[[], tuple[np.ndarray, float] | None],
                 publish: Callable[[Plan], None], on_error: Callable[[str], None] | None = None,
                 on_input: Callable[[int, np.ndarray, float], None] | None = None):
        self.mpc, self.clock, self.period = mpc, clock, 1.0 / rate_hz
        self._estimate, self._publish, self._on_error, self._on_input = estimate, publish, on_error, on_input
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._state = None
        self.ticks = 0
        self.deadline_misses = 0  # ticks whose solve took longer than the period
        self.solve_ms: list[float] = []
        self.error: str | None = None
        self._fail_next = False

    def start(self, warm_up: tuple[np.ndarray, float] | None = None, timeout_s: float = 60.0) -> None:
        """Start the thread; with ``warm_up = (x, t)`` it first runs one throw-away tick from
        there and this returns once it has (measured: the first tick in a new thread took
        0.29-0.38 s even after one in the main thread; later ones, 3-5 ms)."""
        self._warm_up = warm_up
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mpc-worker", daemon=True)
        self._thread.start()
        if warm_up is not None and not self._ready.wait(timeout_s):
            raise TimeoutError(f"the MPC worker's warm-up tick took more than {timeout_s:g} s")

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
        got = self._estimate()
        if got is None:
            return
        x, t = got
        if self._fail_next:
            raise RuntimeError("injected MPC worker failure")
        if self._on_input is not None:
            self._on_input(self.ticks, x, t)
        start = time.perf_counter()
        self._state, out = mpc_tick(self.mpc, self._state, x, t)
        solve_ms = 1e3 * (time.perf_counter() - start)
        self.solve_ms.append(solve_ms)
        if solve_ms > 1e3 * self.period:
            self.deadline_misses += 1
        self._publish(plan_of(out, t, self.mpc.config.dt, self.clock.now(), solve_ms, self.ticks))
        self.ticks += 1

    def _run(self) -> None:
        from .scheduler import RateScheduler

        try:
            if self._warm_up is not None:
                mpc_tick(self.mpc, None, *self._warm_up)
        except Exception:  # noqa: BLE001 - reported like a failed tick
            self.error = traceback.format_exc()
            if self._on_error is not None:
                self._on_error(self.error)
            return
        finally:
            self._ready.set()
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
