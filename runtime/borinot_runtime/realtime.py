"""Best-effort real-time setup of the control-loop thread (Linux), with a report.

**What.** :func:`configure_realtime` tries, in order:

1. ``SCHED_FIFO`` at ``priority`` (``os.sched_setscheduler``): the loop pre-empts every
   normal process, so a busy core no longer delays its wake-ups by milliseconds;
2. CPU affinity (``os.sched_setaffinity``): pin the loop to a core, ideally one isolated
   from the rest of the system (``isolcpus=`` / a cpuset on the NUC);
3. ``mlockall(MCL_CURRENT | MCL_FUTURE)`` through ctypes: no page of the process is ever
   swapped or lazily faulted in the middle of a tick;
4. ``gc.collect(); gc.freeze()``: move every object alive now (modules, compiled programs,
   buffers) to the collector's permanent generation, so later collections only scan what
   the loop itself allocates and stay short.

**Why a report, not an exception.** Each step needs a privilege (CAP_SYS_NICE or an
``rtprio`` limit; CAP_IPC_LOCK or a ``memlock`` limit) that a developer machine or CI does
not grant. The loop must still run there, only with worse timing, so every step reports
*applied*, *skipped* (not asked for) or *failed* with the reason and the fix, and
:meth:`RealtimeReport.message` says it to the user; nothing raises.

Linux scheduling policy and affinity are **per thread**: call this from the control-loop
thread itself. Threads it creates afterwards inherit both, so start the transports'
receive threads first (or give them their own settings).
"""

from __future__ import annotations

import ctypes
import dataclasses
import enum
import errno
import gc
import os
import resource
from collections.abc import Iterable

MCL_CURRENT = 1  # <sys/mman.h> on x86-64 and arm64 Linux
MCL_FUTURE = 2


class StepStatus(enum.StrEnum):
    APPLIED = "applied"
    SKIPPED = "skipped"  # not requested
    FAILED = "failed"  # requested, not permitted or not possible (detail says why)


@dataclasses.dataclass(frozen=True)
class RealtimeStep:
    """One setup step: ``name`` (scheduler, affinity, memory_lock, gc_freeze), its status and
    a sentence (what was applied, or why not and how to allow it)."""

    name: str
    status: StepStatus
    detail: str


@dataclasses.dataclass(frozen=True)
class RealtimeReport:
    """What :func:`configure_realtime` achieved, step by step."""

    steps: tuple[RealtimeStep, ...]

    @property
    def all_applied(self) -> bool:
        """No requested step failed."""
        return all(s.status is not StepStatus.FAILED for s in self.steps)

    def step(self, name: str) -> RealtimeStep:
        for s in self.steps:
            if s.name == name:
                return s
        raise KeyError(f"no real-time step {name!r}; steps: {[s.name for s in self.steps]}")

    def as_dict(self) -> dict:
        """JSON-serialisable form for the flight log."""
        return {s.name: {"status": s.status.value, "detail": s.detail} for s in self.steps}

    def message(self) -> str:
        """A few lines for the console."""
        failed = [s for s in self.steps if s.status is StepStatus.FAILED]
        head = ("real-time setup: all requested steps applied" if not failed else
                f"real-time setup: {len(failed)} step(s) not applied; the loop runs, with worse timing")
        return "\n".join([head] + [f"  {s.name}: {s.status.value} - {s.detail}" for s in self.steps])


def configure_realtime(
    priority: int | None = 80,
    cpu: int | Iterable[int] | None = None,
    lock_memory: bool = True,
    freeze_gc: bool = True,
) -> RealtimeReport:
    """Apply what is permitted of the real-time setup to the calling thread; never raises
    on a missing privilege or an unsupported platform.

    Args:
      priority: SCHED_FIFO priority (1..99; 80 leaves room above for kernel threads that
        must pre-empt the loop); None: keep the current policy.
      cpu: a CPU index or a set of them to pin the thread to; None: keep the affinity.
      lock_memory: ``mlockall(MCL_CURRENT | MCL_FUTURE)``.
      freeze_gc: ``gc.collect()`` then ``gc.freeze()``.
    """
    return RealtimeReport((
        _scheduler(priority),
        _affinity(cpu),
        _memory_lock() if lock_memory else RealtimeStep("memory_lock", StepStatus.SKIPPED, "not requested"),
        _gc_freeze() if freeze_gc else RealtimeStep("gc_freeze", StepStatus.SKIPPED, "not requested"),
    ))


def _limit(which: str) -> str:
    """A resource limit's soft value as text, or "unknown"."""
    try:
        soft, _ = resource.getrlimit(getattr(resource, which))
    except (AttributeError, OSError, ValueError):
        return "unknown"
    return "unlimited" if soft == resource.RLIM_INFINITY else str(soft)


def _scheduler(priority: int | None) -> RealtimeStep:
    name = "scheduler"
    if priority is None:
        return RealtimeStep(name, StepStatus.SKIPPED, "not requested")
    if not hasattr(os, "sched_setscheduler"):
        return RealtimeStep(name, StepStatus.FAILED, "os.sched_setscheduler is not available (Linux only)")
    try:
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        if not lo <= priority <= hi:
            return RealtimeStep(name, StepStatus.FAILED, f"priority {priority} outside SCHED_FIFO's range {lo}..{hi}")
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError as e:
        return RealtimeStep(name, StepStatus.FAILED, (
            f"SCHED_FIFO {priority} not permitted ({e.strerror}): needs CAP_SYS_NICE (root, or "
            f"`setcap cap_sys_nice+ep` on the interpreter) or an rtprio limit >= {priority} "
            f"(`ulimit -r`, /etc/security/limits.conf; now {_limit('RLIMIT_RTPRIO')}); in a container "
            "`--cap-add SYS_NICE --ulimit rtprio=99` and a cgroup with real-time runtime"))
    except OSError as e:
        return RealtimeStep(name, StepStatus.FAILED, f"SCHED_FIFO {priority} failed: {e}")
    return RealtimeStep(name, StepStatus.APPLIED, f"SCHED_FIFO priority {priority}")


def _affinity(cpu: int | Iterable[int] | None) -> RealtimeStep:
    name = "affinity"
    if cpu is None:
        return RealtimeStep(name, StepStatus.SKIPPED, "not requested")
    if not hasattr(os, "sched_setaffinity"):
        return RealtimeStep(name, StepStatus.FAILED, "os.sched_setaffinity is not available (Linux only)")
    try:
        cpus = {int(cpu)} if isinstance(cpu, int) else {int(c) for c in cpu}
        os.sched_setaffinity(0, cpus)
    except PermissionError as e:
        return RealtimeStep(name, StepStatus.FAILED, f"affinity {sorted(cpus)} not permitted ({e.strerror})")
    except (OSError, ValueError, TypeError) as e:
        try:
            allowed = sorted(os.sched_getaffinity(0))
        except OSError:
            allowed = "unknown"
        return RealtimeStep(name, StepStatus.FAILED, f"affinity {cpu!r} failed ({e}); CPUs allowed: {allowed}")
    return RealtimeStep(name, StepStatus.APPLIED, f"pinned to CPU(s) {sorted(cpus)}")


def _mlockall(flags: int) -> int:
    """``mlockall(flags)`` through libc; returns 0 or the errno. Raises OSError or
    AttributeError where there is no such libc function."""
    libc = ctypes.CDLL(None, use_errno=True)
    return 0 if libc.mlockall(ctypes.c_int(flags)) == 0 else ctypes.get_errno()


def _memory_lock() -> RealtimeStep:
    name = "memory_lock"
    try:
        err = _mlockall(MCL_CURRENT | MCL_FUTURE)
    except (OSError, AttributeError) as e:
        return RealtimeStep(name, StepStatus.FAILED, f"mlockall is not available here ({e})")
    if err == 0:
        return RealtimeStep(name, StepStatus.APPLIED, "mlockall(MCL_CURRENT | MCL_FUTURE)")
    limit = _limit("RLIMIT_MEMLOCK")
    if err == errno.EPERM:
        why = f"not permitted: needs CAP_IPC_LOCK or `ulimit -l unlimited` (memlock limit now {limit})"
    elif err == errno.ENOMEM:
        why = (f"the memlock limit ({limit} bytes) is smaller than the process: "
               "raise `ulimit -l` or run with CAP_IPC_LOCK")
    else:
        why = os.strerror(err)
    return RealtimeStep(name, StepStatus.FAILED, f"mlockall failed: {why}")


def _gc_freeze() -> RealtimeStep:
    gc.collect()
    gc.freeze()
    return RealtimeStep("gc_freeze", StepStatus.APPLIED, f"{gc.get_freeze_count()} objects frozen (gc.freeze)")
