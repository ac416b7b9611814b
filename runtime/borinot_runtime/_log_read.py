"""Reading flight logs back: :func:`read_log` and :class:`FlightLog` (re-exported by :mod:`.log`).

The file is streamed with the mcap package's non-seeking record reader (CRCs checked), so a
complete file and one cut by a crash read the same way: up to the footer, or up to the first
incomplete or corrupt record. Message payloads are kept as bytes and decoded per topic on
first use, so a summary of a long flight decodes only the topics it needs.
"""

from __future__ import annotations

import base64
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel, Header, Message, Schema
from mcap.stream_reader import StreamReader

__all__ = ["FlightLog", "read_log"]


def _decoders(schema: dict) -> dict[str, Callable[[Any], Any]]:
    """Field -> decoder for the top-level fields the writer converted: float arrays (null ->
    NaN), nullable numbers (null -> NaN) and base64 strings (-> bytes)."""
    out: dict[str, Callable[[Any], Any]] = {}
    for name, prop in schema.get("properties", {}).items():
        if prop.get("contentEncoding") == "base64":
            out[name] = _bytes
            continue
        item, depth = prop, 0
        while isinstance(item, dict) and item.get("type") == "array":
            item, depth = item.get("items", {}), depth + 1
        types = item.get("type", ()) if isinstance(item, dict) else ()
        types = [types] if isinstance(types, str) else list(types)
        if depth and "number" in types:
            out[name] = _float_array
        elif not depth and "number" in types and "null" in types:
            out[name] = _float
    return out


def _bytes(value: Any) -> Any:
    return base64.b64decode(value) if isinstance(value, str) else value


def _float(value: Any) -> Any:
    return float("nan") if value is None else value


def _float_array(value: Any) -> Any:
    if value is None:
        return None
    try:
        return np.asarray(value, dtype=float)  # null -> NaN
    except (TypeError, ValueError):  # ragged: leave it as JSON
        return value


class FlightLog:
    """A flight log read back by :func:`read_log`.

    Attributes:
      path: the file. truncated: the file ended before its footer (a crash, a cut copy).
      error: why reading stopped early (None for a complete file).
      schemas: topic -> JSON schema. library: the writer's name from the MCAP header.
    """

    def __init__(self, path: Path, truncated: bool, error: str | None, schemas: dict[str, dict],
                 raw: dict[str, list[tuple[int, bytes]]], library: str):
        self.path = path
        self.truncated = truncated
        self.error = error
        self.schemas = schemas
        self.library = library
        self._raw = raw
        self._decoded: dict[str, list[tuple[float, dict]]] = {}

    @property
    def topics(self) -> list[str]:
        """Topics with at least one message, sorted."""
        return sorted(t for t, v in self._raw.items() if v)

    def count(self, name: str) -> int:
        return len(self._raw.get(name, ()))

    def topic(self, name: str) -> list[tuple[float, dict]]:
        """``[(t [s], record), ...]`` in time order ([] for an absent topic). Float arrays
        (per the schema) come back as numpy arrays (null -> NaN), base64 fields as bytes."""
        if name not in self._decoded:
            decoders = _decoders(self.schemas.get(name, {}))
            out = []
            for ns, data in self._raw.get(name, ()):
                rec = json.loads(data)
                if isinstance(rec, dict):
                    for k, fn in decoders.items():
                        if k in rec:
                            rec[k] = fn(rec[k])
                out.append((ns * 1e-9, rec))
            self._decoded[name] = out
        return self._decoded[name]

    def times(self, name: str) -> np.ndarray:
        """(n,) log times [s] of a topic."""
        return np.array([ns for ns, _ in self._raw.get(name, ())], dtype=np.int64) * 1e-9

    def series(self, name: str, field: str) -> tuple[np.ndarray, np.ndarray]:
        """``(t (n,), values (n, ...))``: one field of a topic stacked over its messages
        (records without the field are skipped; values is an object array if ragged)."""
        pairs = [(t, r[field]) for t, r in self.topic(name) if field in r]
        t = np.array([p[0] for p in pairs], dtype=float)
        try:
            v = np.array([p[1] for p in pairs], dtype=float) if pairs else np.zeros((0,))
        except (TypeError, ValueError):
            v = np.empty(len(pairs), dtype=object)
            v[:] = [p[1] for p in pairs]
        return t, v

    def summary(self) -> dict:
        """Duration, message counts, drops, supervisor events, timing, solve time, tracking
        error (``_log_summary.summarize``: keys and their meaning there)."""
        from ._log_summary import summarize

        return summarize(self)

    def plot(self, path_png: str | os.PathLike) -> Path:
        """A multi-panel figure (position vs plan and reference, rotor commands, solve time,
        supervisor state) written atomically as PNG; returns its path."""
        from ._log_summary import plot

        return plot(self, Path(path_png))


def read_log(path: str | os.PathLike) -> FlightLog:
    """Read a flight log, complete or truncated: records are streamed up to the footer or
    to the first incomplete (or corrupt) record, whichever comes first."""
    path = Path(path)
    schemas_by_id: dict[int, dict] = {}
    topic_of: dict[int, str] = {}
    schemas: dict[str, dict] = {}
    raw: dict[str, list[tuple[int, bytes]]] = {}
    library, error, complete = "", None, False  # complete: footer and closing magic read
    with open(path, "rb") as f:
        records = StreamReader(f, validate_crcs=True).records
        while True:
            try:
                rec = next(records)
            except StopIteration:
                complete = True
                break
            except Exception as e:  # the cut: an incomplete or corrupt record
                error = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
                break
            if isinstance(rec, Message):
                topic = topic_of.get(rec.channel_id)
                if topic is not None:
                    raw[topic].append((rec.log_time, rec.data))
            elif isinstance(rec, Schema):
                schemas_by_id[rec.id] = json.loads(rec.data) if rec.encoding == "jsonschema" else {}
            elif isinstance(rec, Channel) and rec.id not in topic_of:
                topic_of[rec.id] = rec.topic
                schemas.setdefault(rec.topic, schemas_by_id.get(rec.schema_id, {}))
                raw.setdefault(rec.topic, [])
            elif isinstance(rec, Header):
                library = rec.library
    for msgs in raw.values():
        msgs.sort(key=lambda m: m[0])  # stable: file order among equal times
    if not complete and error is None:
        error = "no footer"
    return FlightLog(path, truncated=not complete, error=None if complete else error, schemas=schemas, raw=raw,
                     library=library)
