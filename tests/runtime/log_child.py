"""A process that logs like the control loop, for the crash tests of tests/runtime/test_log.py.

Usage: ``python log_child.py MODE PATH FLUSH_INTERVAL_S``. Each 2.5 ms tick (400 Hz) logs a
``/test/tick`` record ``{seq, t}`` (t: ``time.monotonic()``, the same clock as the parent's)
plus an odometry and a rotor command. It prints ``ready`` once ``READY_S`` of ticks are
logged, then, by MODE:

- ``sigint`` / ``sigterm``: runs until the signal (``install_signal_handlers``), then prints
  ``stopped N`` (N: ticks accepted by the logger) and exits normally;
- ``kill9``: runs until killed;
- ``os_exit``: prints ``last SEQ T`` after ``RUN_S`` and calls ``os._exit(3)`` (no close);
- ``raise``: prints ``last SEQ T`` after ``RUN_S`` and raises in the main thread;
- ``thread``: the loop runs in a thread that raises after ``RUN_S`` (printing ``last SEQ T``
  first); the main thread then returns normally.
"""

from __future__ import annotations

import os
import sys
import threading
import time

import numpy as np
from borinot_runtime.log import FlightLogger, install_signal_handlers

READY_S = 0.5
RUN_S = 1.0
TICK_S = 0.0025
TICK_SCHEMA = {
    "type": "object",
    "properties": {"seq": {"type": "integer"}, "t": {"type": "number"}},
    "required": ["seq", "t"],
}


def loop(logger: FlightLogger, stop: threading.Event, run_s: float | None) -> tuple[int, float]:
    t_start = time.monotonic()
    seq, accepted, ready, t = 0, 0, False, t_start
    while not stop.is_set():
        t = time.monotonic()
        if logger.log("/test/tick", t, {"seq": seq, "t": t}):
            accepted += 1
        p = np.array([0.0, 0.0, 1.0 + 1e-3 * seq])
        logger.log("/odometry", t, {"position_m": p, "quaternion_xyzw": np.array([0.0, 0.0, 0.0, 1.0]),
                                    "velocity_mps": np.zeros(3), "angular_velocity_radps": np.zeros(3),
                                    "t_sample": t, "t_received": t})
        logger.log("/commands/rotors", t, {"thrust_n": np.full(6, 4.0)})
        if not ready and t - t_start >= READY_S:
            print("ready", flush=True)
            ready = True
        if run_s is not None and t - t_start >= run_s:
            return seq, t
        seq += 1
        time.sleep(max(0.0, t_start + seq * TICK_S - time.monotonic()))
    return accepted, t


def main() -> None:
    mode, path, flush_s = sys.argv[1], sys.argv[2], float(sys.argv[3])
    logger = FlightLogger(path, flush_interval_s=flush_s, meta={"mission": "crash-test", "platform": "none"})
    logger.register_channel("/test/tick", TICK_SCHEMA)
    stop = threading.Event()
    if mode in ("sigint", "sigterm"):
        install_signal_handlers(logger, on_stop=lambda signum: stop.set())
        accepted, _ = loop(logger, stop, None)
        print(f"stopped {accepted}", flush=True)
    elif mode == "kill9":
        loop(logger, stop, None)
    elif mode in ("os_exit", "raise"):
        seq, t = loop(logger, stop, RUN_S)
        print(f"last {seq} {t!r}", flush=True)
        if mode == "os_exit":
            os._exit(3)
        raise RuntimeError("a crash in the control loop")
    elif mode == "thread":
        def body() -> None:
            seq, t = loop(logger, stop, RUN_S)
            print(f"last {seq} {t!r}", flush=True)
            raise RuntimeError("a crash in the control thread")

        worker = threading.Thread(target=body)
        worker.start()
        worker.join()
    else:
        raise SystemExit(f"unknown mode {mode!r}")


if __name__ == "__main__":
    main()
