"""Atomic file writes: a temporary file in the destination folder, then a rename.

A reader never sees a half-written output (trajectory and closed-loop ``.npz`` files,
figures): the temporary file is named ``.<name>.<pid>.<random>.tmp`` beside the
destination, flushed and fsynced, then ``os.replace``'d over it (atomic on POSIX and
Windows within one file system); on any error (Ctrl-C included) it is removed.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO


@contextlib.contextmanager
def atomic_file(path: str | Path) -> Iterator[BinaryIO]:
    """``with atomic_file(path) as f: f.write(...)``: ``path`` appears complete or not at all."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "xb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
