"""Flight logs: MCAP written from a background thread, and read back (crashed files too).

Writing (on the vehicle)::

    with FlightLogger("flight.mcap", meta={"mission": "hover", "platform": "borinot"}) as log:
        restore = install_signal_handlers(log, on_stop=lambda signum: stop.set())
        while not stop.is_set():
            ...
            log.log("/odometry", t, odometry)            # a typed message or a dict
            log.log("/commands/rotors", t, {"thrust_n": thrust})

:meth:`FlightLogger.log` only puts a reference on a :class:`queue.SimpleQueue` (about a
microsecond); it never blocks and never raises. Past ``max_queue`` waiting records, or after
:meth:`~FlightLogger.close`, or for a topic never registered, the record is dropped and
counted. Records are encoded in the writer thread, so **a record must not be mutated after
it is logged** (the typed messages of :mod:`.interfaces` are immutable; pass fresh arrays).

One channel per topic (``json`` messages, ``jsonschema`` schemas: Foxglove opens them); the
topics and their fields are :data:`CHANNELS` (``_log_channels.py``), and
:meth:`FlightLogger.register_channel` adds others. numpy arrays and scalars, bytes (base64),
enums and dataclasses are converted on the way; NaN and +-inf are written as ``null``.

Durability: every ``flush_interval_s`` the writer closes the chunk in progress, flushes the
file and ``fsync``s it, so a file cut at any point (``kill -9``, power loss after the fsync)
holds every record logged more than about one flush interval before the cut.
:meth:`~FlightLogger.close` (also called by ``with``, an ``atexit`` hook and the signal
handlers) writes the summary and footer.

Reading: :func:`read_log` streams the file (the mcap package's non-seeking record reader),
so a complete and a truncated file read the same way; it stops cleanly at the first
incomplete record and says so (``FlightLog.truncated``). Message payloads are decoded lazily,
per topic.

Timing note: the writer thread holds the GIL while it encodes (about 40 us for an odometry
record, about 1 ms for a 50-node plan, the latter in pieces of at most 64 floats, ~30 us, so
that no single json call holds the GIL long). A control loop in the same process should lower
the interpreter's switch interval (``sys.setswitchinterval(2e-4)``; the default, 5 ms, lets a
busy writer keep a woken loop waiting that long).
"""

from __future__ import annotations

import atexit
import base64
import dataclasses
import datetime
import enum
import importlib.metadata
import json
import os
import platform as _platform
import queue
import signal
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import mcap
import numpy as np
from mcap.writer import CompressionType, Writer

from ._log_channels import CHANNELS, check_schema, default_channels
from ._log_read import FlightLog, read_log
from .clock import Clock, MonotonicClock

__all__ = ["CHANNELS", "FlightLog", "FlightLogger", "install_signal_handlers", "read_log"]

_STOP = object()  # the writer thread's end-of-queue marker
_COMPRESSION = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}
_STATS_PERIOD_S = 1.0
_PIECE = 64  # floats per json call in a large array (about 30 us of GIL each)


# -- encoding -------------------------------------------------------------------------------


def _as_dict(record: Any) -> Any:
    if dataclasses.is_dataclass(record) and not isinstance(record, type):
        return {f.name: getattr(record, f.name) for f in dataclasses.fields(record)}
    return record


def _default(o: Any) -> Any:
    """json's hook for what it cannot encode itself."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, bytes | bytearray | memoryview):
        return base64.b64encode(o).decode("ascii")
    if isinstance(o, enum.Enum):
        return o.value
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return _as_dict(o)
    raise TypeError(f"cannot log a {type(o).__name__}")


def _finite(o: Any) -> Any:
    """A copy of ``o`` with every non-finite float replaced by None (JSON's null)."""
    if isinstance(o, float | np.floating):
        return float(o) if np.isfinite(o) else None
    if isinstance(o, np.ndarray) and o.dtype.kind in "fc":
        if np.all(np.isfinite(o)):
            return o
        out = o.astype(object)
        out[~np.isfinite(o)] = None
        return out.tolist()
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_finite(v) for v in o]
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return _finite(_as_dict(o))
    return o


_JSON = json.JSONEncoder(default=_default, allow_nan=False, separators=(",", ":"))  # built once, not per call


def _dumps(o: Any) -> str:
    try:
        return _JSON.encode(o)
    except ValueError:  # a non-finite float somewhere (rare): the slow path
        return _JSON.encode(_finite(o))


def _array_text(a: np.ndarray) -> str:
    """A large array as JSON text, ``_PIECE`` values per json call at most."""
    finite = a.dtype.kind not in "fc" or bool(np.all(np.isfinite(a)))
    return _list_text(a.tolist() if finite else _finite(a))


def _list_text(x: list) -> str:
    if x and isinstance(x[0], list):
        return "[" + ",".join(_list_text(row) for row in x) + "]"
    if len(x) <= _PIECE:
        return _JSON.encode(x)
    return "[" + ",".join(_JSON.encode(x[i : i + _PIECE])[1:-1] for i in range(0, len(x), _PIECE)) + "]"


def _encode(record: Any) -> bytes:
    """A record as compact JSON. Large arrays (an MPC plan) are encoded a piece at a time:
    json's C encoder holds the GIL for a whole call (~0.5 us per float), and the pieces let
    the control loop's thread take the GIL back in between."""
    record = _as_dict(record)
    if isinstance(record, dict) and all(isinstance(k, str) for k in record) and any(
            isinstance(v, np.ndarray) and v.size > _PIECE for v in record.values()):
        text = "{" + ",".join(
            json.dumps(k) + ":" + (_array_text(v) if isinstance(v, np.ndarray) and v.size > _PIECE else _dumps(v))
            for k, v in record.items()) + "}"
    else:
        text = _dumps(record)
    return text.encode("utf-8")


def _time_ns(t: float) -> int:
    ns = round(float(t) * 1e9)
    if not 0 <= ns < 2**63:
        raise ValueError(f"log time {t!r} s is out of range")
    return ns


def _versions() -> dict[str, str]:
    out = {"python": _platform.python_version(), "numpy": np.__version__, "mcap": mcap.__version__}
    for dist in ("borinot_jax", "jax", "jaxlib", "mujoco"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            pass
    return out


# -- writing --------------------------------------------------------------------------------


class FlightLogger:
    """An MCAP flight log written by a background thread.

    Args:
      path: the ``.mcap`` file to create (see ``overwrite``).
      chunk_size: a chunk is closed once it holds this many bytes [B] (or at a flush).
      flush_interval_s: at most this long between chunk close + file flush + fsync.
      max_queue: records waiting for the writer beyond which ``log`` drops (and counts).
      compression: ``"none"`` (default; needs nothing), ``"zstd"`` or ``"lz4"`` (need the
        ``zstandard`` / ``lz4`` packages, to write and to read).
      clock: the runtime clock, for the logger's own records (``/meta``, ``/log/stats``).
      meta: if given, a ``/meta`` record written first: ``mission``, ``platform``,
        ``config``, ...; ``versions`` (python, numpy, mcap, borinot_jax, jax, mujoco) and
        ``started_utc``/``host`` are filled in unless given.
      fsync: fsync the file at each flush (turn off only for throw-away logs).
      overwrite: replace an existing file (by default an existing file is a FileExistsError:
        a flight log is not overwritten by mistake).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        chunk_size: int = 512 * 1024,
        flush_interval_s: float = 0.2,
        max_queue: int = 20_000,
        compression: str = "none",
        clock: Clock | None = None,
        meta: dict | None = None,
        fsync: bool = True,
        overwrite: bool = False,
    ):
        if flush_interval_s <= 0:
            raise ValueError(f"flush_interval_s must be > 0, not {flush_interval_s}")
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}, not {compression!r}")
        if not hasattr(Writer, "flush"):
            raise RuntimeError(f"mcap {mcap.__version__} has no Writer.flush (chunked flushes): need mcap >= 1.6")
        self.path = Path(path)
        self.flush_interval_s = float(flush_interval_s)
        self.max_queue = int(max_queue)
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self._fsync = fsync
        self._schemas = default_channels()  # topic -> schema; read by log() (dict lookups are atomic)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._closed = False  # log() refuses once set
        self._closing = False
        self._close_lock = threading.RLock()  # re-entrant: a signal handler may close inside close()
        self._drop_lock = threading.RLock()  # re-entrant: a signal handler may drop inside a drop
        self._dropped = 0
        self._unknown: set[str] = set()
        # Owned by the writer thread once it runs:
        self._written = 0
        self._errors = 0
        self._last_error: str | None = None
        self._queue_max = 0
        self._failure: BaseException | None = None
        self._channel_ids: dict[str, int] = {}
        self._sequence: dict[str, int] = {}

        self._file = open(self.path, "wb" if overwrite else "xb")  # closed by close()
        try:
            self._writer = Writer(self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression])
            self._writer.start(profile="", library=f"borinot_runtime.log; python mcap {mcap.__version__}")
            self._sync()  # an empty log is a readable (truncated) MCAP file from the start
        except BaseException:
            self._file.close()
            raise
        self._thread = threading.Thread(target=self._run, name="flight-log-writer", daemon=True)
        self._thread.start()
        atexit.register(self.close)
        if meta is not None:
            self.log_meta(**meta)

    # The control loop's side --------------------------------------------------------------

    def log(self, channel: str, t: float, record: Any) -> bool:
        """Queue ``record`` (a dict or a dataclass message) on ``channel`` at time ``t``
        (seconds of the runtime clock; the MCAP log and publish times are ``t`` in ns).

        Returns whether it was queued. Never blocks, never raises, callable from any thread:
        a record refused (queue full, logger closed or failed, unknown channel) is counted in
        :attr:`dropped`. The record is encoded later, in the writer thread: do not mutate it.
        """
        try:
            if self._closed or channel not in self._schemas or self._queue.qsize() >= self.max_queue:
                self._drop(channel)
                return False
            self._queue.put((channel, t, record))
            return True
        except Exception:  # never raise into the control loop
            self._drop(channel)
            return False

    def _drop(self, channel: Any) -> None:
        with self._drop_lock:
            self._dropped += 1
            try:
                if channel not in self._schemas and len(self._unknown) < 32:
                    self._unknown.add(str(channel))
            except Exception:  # an unhashable "channel": counted, not named
                pass

    @property
    def dropped(self) -> int:
        """Records refused by :meth:`log` so far."""
        return self._dropped

    @property
    def pending(self) -> int:
        """Records queued and not yet written (approximate)."""
        return self._queue.qsize()

    # Set-up side ------------------------------------------------------------------------------

    @property
    def thread_id(self) -> int | None:
        """The writer thread's native id (e.g. to pin it with ``os.sched_setaffinity``)."""
        return self._thread.native_id

    def register_channel(self, topic: str, schema: dict) -> None:
        """Add a channel: ``schema`` is an ``"type": "object"`` JSON schema of its records.

        Call before logging on ``topic``; re-registering a topic with the same schema is a
        no-op, with another schema a ValueError.
        """
        check_schema(topic, schema)
        if topic in self._schemas:
            if self._schemas[topic] != schema:
                raise ValueError(f"{topic} is already registered with another schema")
            return
        self._schemas[topic] = json.loads(json.dumps(schema))  # a private, JSON-clean copy

    def log_meta(self, mission: str | dict, platform: str, *, config: dict | None = None,
                 versions: dict[str, str] | None = None, t: float | None = None, **extra: Any) -> bool:
        """Write the run's ``/meta`` record (see :data:`CHANNELS`); ``extra`` fields are kept."""
        record = {"mission": mission, "platform": platform, "versions": {**_versions(), **(versions or {})},
                  "config": config or {},
                  "started_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                  "host": _platform.node(), **extra}
        return self.log("/meta", self.clock.now() if t is None else t, record)

    def stats(self) -> dict:
        """The logger's counters (as in its ``/log/stats`` records)."""
        out = {"written": self._written, "dropped": self._dropped, "errors": self._errors,
               "queue_max": self._queue_max, "bytes": self._bytes(), "last_error": self._last_error}
        with self._drop_lock:
            if self._unknown:
                out["unknown_topics"] = sorted(self._unknown)
        return out

    @property
    def failure(self) -> BaseException | None:
        """The I/O error that stopped the writer thread, if any (the logger then drops all)."""
        return self._failure

    def close(self, timeout_s: float = 5.0) -> None:
        """Write what is queued, then the summary and footer; idempotent, never raises.

        Records logged after this are dropped. If the writer thread does not finish within
        ``timeout_s`` the file is left as it is (readable up to its last flush).
        """
        with self._close_lock:
            if self._closing:
                return
            self._closing = True
        self._closed = True
        atexit.unregister(self.close)
        self._queue.put(_STOP)
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            self._last_error = f"the writer thread did not finish within {timeout_s} s"
            return
        leftover = 0
        while True:  # records queued after the stop marker (raced with close)
            try:
                if self._queue.get_nowait() is not _STOP:
                    leftover += 1
            except queue.Empty:
                break
        with self._drop_lock:
            self._dropped += leftover
        try:
            if self._failure is None:
                self._write_stats()
                self._writer.finish()
                self._sync()
        except Exception as e:  # a failing disk must not raise into the shutdown path
            self._failure = e
        finally:
            try:
                self._file.close()
            except OSError:
                pass

    def __enter__(self) -> FlightLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # The writer thread ------------------------------------------------------------------------

    def _run(self) -> None:
        get, qsize = self._queue.get, self._queue.qsize
        now = time.monotonic
        next_flush = now() + self.flush_interval_s
        next_stats = now() + _STATS_PERIOD_S
        dirty = False
        try:
            while True:
                timeout = next_flush - now()
                item = None
                if timeout > 0:
                    try:
                        item = get(timeout=timeout)
                    except queue.Empty:
                        pass
                if item is _STOP:
                    return
                if item is not None:
                    self._queue_max = max(self._queue_max, qsize() + 1)
                    self._write(*item)
                    dirty = True
                if now() >= next_flush:
                    if now() >= next_stats:
                        self._write_stats()
                        next_stats = now() + _STATS_PERIOD_S
                        dirty = True
                    if dirty:
                        self._sync()
                        dirty = False
                    next_flush = now() + self.flush_interval_s
        except BaseException as e:  # an I/O failure: stop writing, keep the loop alive
            self._failure = e
            self._closed = True

    def _write(self, topic: str, t: float, record: Any) -> None:
        try:
            data = _encode(record)
            ns = _time_ns(t)
        except Exception as e:  # a bad record is counted, never fatal
            self._errors += 1
            self._last_error = f"{topic}: {type(e).__name__}: {e}"
            return
        cid = self._channel_ids.get(topic)
        if cid is None:
            cid = self._open_channel(topic)
        seq = self._sequence[topic] = (self._sequence[topic] + 1) % 2**32
        self._writer.add_message(cid, log_time=ns, data=data, publish_time=ns, sequence=seq)
        self._written += 1

    def _open_channel(self, topic: str) -> int:
        schema = self._schemas[topic]
        sid = self._writer.register_schema(
            name=schema.get("title", topic), encoding="jsonschema", data=json.dumps(schema).encode())
        cid = self._channel_ids[topic] = self._writer.register_channel(topic, message_encoding="json", schema_id=sid)
        self._sequence[topic] = -1
        return cid

    def _write_stats(self) -> None:
        self._write("/log/stats", self.clock.now(), self.stats())

    def _bytes(self) -> int:
        try:
            return self._file.tell()
        except (OSError, ValueError):
            return -1

    def _sync(self) -> None:
        self._writer.flush()  # closes the chunk in progress, flushes the file object
        if self._fsync:
            os.fsync(self._file.fileno())


def install_signal_handlers(logger: FlightLogger, on_stop: Callable[[int], None],
                            signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM)) -> Callable[[], None]:
    """On SIGINT/SIGTERM: call ``on_stop(signum)`` (e.g. set the loop's stop flag), then
    close ``logger``; the process goes on, so the loop can end and send its safe commands
    (records it logs after the close are dropped). A second signal restores the previous
    handlers and re-raises it (a second Ctrl-C stops a hung process the default way). Call
    from the main thread. Without these handlers a SIGTERM kills the process like kill -9:
    the file is then readable up to its last flush.

    Returns a function that restores the previous handlers.
    """
    signals = tuple(signals)
    previous = {s: signal.getsignal(s) for s in signals}
    fired = []

    def restore() -> None:
        for s, h in previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)

    def handler(signum: int, frame: object) -> None:
        if fired:
            restore()
            signal.raise_signal(signum)
            return
        fired.append(signum)
        try:
            on_stop(signum)
        finally:
            logger.close()

    for s in signals:
        signal.signal(s, handler)
    return restore
