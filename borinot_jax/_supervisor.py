"""Run a command in a child process and say in one line how it ended when it did not end well.

Why: under ``jax.distributed`` a process whose peer dies is ended from C++ by JAX's coordination
service (``LOG(FATAL)``: SIGABRT and a native stack trace; no Python ``except`` or ``finally``
runs). ``borinot study --distributed`` therefore does its work in a child and this parent,
which never imports JAX, reports the end: the child's stderr is copied whole to a log file and
echoed without the native logging (absl ``I/W/E/F`` lines, gloo's connection lines, XLA's
slow-compile banner, the stack trace after a fatal line), and :class:`Ending` tells why it stopped.

SIGINT sent to the parent is passed to the child (which stops as ``borinot`` does on Ctrl-C);
SIGTERM kills it (under ``jax.distributed`` JAX's preemption service takes SIGTERM as a notice
and carries on; a scheduler's cancel would otherwise wait for its SIGKILL); on Linux the child
is killed if the parent dies.
"""

from __future__ import annotations

import dataclasses
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

#: absl's log prefix (``E1225 01:15:25.032933 5538 file.cc:289] ...``)
_NATIVE = re.compile(r"^[IWEF]\d{4} \d\d:\d\d:\d\d\.\d+\s")
#: lines of native libraries that are not errors: gloo's connections, XLA's slow-compile banner
_NOISE = ("[Gloo]", "[Compiling module")
#: what JAX's coordination service prints when it ends a process because another one is gone
_PEER_LOST = ("JAX distributed service detected fatal errors", "stopped sending heartbeats",
              "another task died", "Terminating process because the coordinator")


@dataclasses.dataclass(frozen=True)
class Ending:
    """How the child ended: its exit status (negative: the signal that ended it) and, for a
    fatal native error, its first line."""

    returncode: int
    fatal: str | None

    @property
    def peer_lost(self) -> bool:
        """JAX ended it because another process of the run died or stopped answering."""
        return self.fatal is not None and any(k in self.fatal for k in _PEER_LOST)

    def reason(self) -> str:
        if self.peer_lost:
            return "JAX's distributed service lost another process of the run (it died or stopped answering)"
        if self.fatal is not None:
            return f"a fatal native error: {self.fatal[:300]}"
        if self.returncode < 0:
            try:
                name = signal.Signals(-self.returncode).name
            except ValueError:
                name = f"signal {-self.returncode}"
            return f"killed by {name}" + (" (out of memory?)" if name == "SIGKILL" else "")
        return f"exit status {self.returncode}"


def _die_with_parent() -> None:  # pragma: no cover  (runs in the child, before exec)
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def run_supervised(cmd: list[str], env: dict, log_path: Path, echo=sys.stderr) -> Ending:
    """Run ``cmd``; its stdout goes to this process's (less gloo's connection lines), its stderr
    to ``log_path`` (whole) and, less the native logging, to ``echo``. Returns how it ended."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    child = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, errors="replace",
                             bufsize=1, preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)

    def copy_stdout():  # gloo prints its connections on stdout: the rest is the command's own
        for line in child.stdout:
            if not line.startswith(_NOISE):
                sys.stdout.write(line)
                sys.stdout.flush()

    out_thread = threading.Thread(target=copy_stdout, daemon=True)
    out_thread.start()
    terminated = []

    def on_signal(sig, _frame):
        if sig == signal.SIGINT:
            child.send_signal(sig)  # the worker stops as borinot does on Ctrl-C (exit 130)
        else:  # JAX's preemption service takes SIGTERM as a notice and carries on: end it here
            terminated.append(sig)
            child.kill()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    fatal, quiet = None, False
    try:
        with open(log_path, "a") as log:
            for line in child.stderr:
                log.write(line)
                log.flush()
                if _NATIVE.match(line):
                    if line[0] == "F" and fatal is None:
                        fatal = line.split("] ", 1)[-1].strip()
                    # the coordination service's error and the fatal line come with continuation
                    # lines and a stack trace: quiet from here on but for the command's own errors
                    quiet = quiet or line[0] == "F" or "coordination" in line.lower()
                    continue
                if fatal is not None and not any(k in fatal for k in _PEER_LOST) and any(k in line for k in _PEER_LOST):
                    fatal = f"{fatal} {line.strip()}"
                if (quiet and not line.startswith("error: ")) or line.startswith(_NOISE) or set(line.strip()) == {"*"}:
                    continue
                echo.write(line)
                echo.flush()
        returncode = child.wait()
        out_thread.join(timeout=10)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if child.poll() is None:
            child.kill()
            child.wait()
    return Ending(-terminated[0] if terminated else returncode, fatal)


def worker_env(extra: dict[str, str]) -> dict[str, str]:
    """This process's environment with ``extra`` added (unbuffered Python output)."""
    return dict(os.environ, PYTHONUNBUFFERED="1", **extra)
