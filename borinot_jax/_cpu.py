"""CPU process setup for JAX on small shared machines (tests, benchmarks, the CLI).

Measured facts on the project's 2-core VMs (jax/jaxlib 0.10.2):

- jaxlib can hang forever in ``block_until_ready`` on larger vmapped graphs when the process
  may use both cores (upstream jax-ml/jax#25861). Pinning the process to one core *before
  JAX starts its thread pools* was reliable.
- XLA:CPU's newer fusion emitters compile our small-matrix dynamics graphs about 2x slower
  and run them ~15 % slower than the classic loop emitters
  (``--xla_cpu_use_fusion_emitters=false``): 35-node step + Jacobians 8.1 s -> 4.7 s compile,
  0.217 -> 0.188 ms run.
- XLA:CPU compiles for the host's instruction set: on an AVX-512 machine (an AMD EPYC here)
  its vector code rounds differently from an AVX2 one, enough to change how a solve on the edge
  of failure ends; every x86 process is held to AVX2 (``--xla_cpu_max_isa=AVX2``).
- XLA:CPU runs a loop body op by op (a thunk each, ≈ 0.5-1 µs) unless the loop is "small";
  every loop of ours is made small (``xla_cpu_small_while_loop_byte_threshold``), so a loop
  free of Eigen and custom calls becomes one compiled kernel (``linalg.small_matmul`` keeps
  the sweeps' matrix products out of Eigen).

:func:`configure_cpu_process` applies the pinning and the flags; call it before ``import jax``.
"""

from __future__ import annotations

import gc
import os
import platform

_XLA_CPU_FLAGS = (
    "--xla_cpu_multi_thread_eigen=false",
    "--xla_cpu_use_fusion_emitters=false",
    # Compile every while loop without Eigen calls or custom calls into one kernel (XLA:CPU's
    # SmallWhileLoopHoistingPass; default threshold 1 KiB moved per iteration), instead of
    # dispatching each op of its body as a thunk (≈ 0.5-1 µs each): the solver's sequential
    # sweeps and the per-node linearization. 35-node backward pass 0.30 -> 0.21 ms, rollout
    # 0.28 -> 0.12 ms, linearization 0.60 -> 0.43 ms; the replayed 1-iteration MPC tick
    # 1.47x -> 0.88x Crocoddyl's (benchmarks/RESULTS.md, issue 14).
    "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1000000000",
) + ((
    # The same instructions on every x86 machine: with AVX-512 available (an AMD EPYC Zen 5 here)
    # XLA:CPU emits other vector code than on an AVX2 host, the rounding differs, and solves on
    # the edge of failure end otherwise (tests/test_campaign_regressions.py: campaign_s100_00353
    # converged with AVX-512 where it ends LINE_SEARCH_FAILED on AVX2, as on the Xeon VMs where
    # its result was recorded). The project's kernels are small: 256-bit vectors lose nothing.
    "--xla_cpu_max_isa=AVX2",
) if platform.machine().lower() in ("x86_64", "amd64") else ())


#: flags that newer XLA versions no longer know: (flag name, first jaxlib (major, minor) without
#: it). XLA ends the process on an unknown flag in XLA_FLAGS ("Unknown flag in XLA_FLAGS",
#: seen with jaxlib 0.11.2 on the GPU host for the fusion emitters' switch, which 0.11 removed).
_XLA_FLAGS_REMOVED = {"--xla_cpu_use_fusion_emitters": (0, 11)}


def _installed_jaxlib() -> tuple[int, int] | None:
    """(major, minor) of the installed jaxlib, read from its metadata (no import), or None."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        major, minor = version("jaxlib").split(".")[:2]
        return int(major), int(minor)
    except (PackageNotFoundError, ValueError):
        return None


def xla_flags_for(jaxlib: tuple[int, int] | None) -> tuple[str, ...]:
    """The XLA:CPU flags above that the given jaxlib version accepts (None: an unknown version
    is treated as the tested one, jaxlib 0.10)."""
    return tuple(f for f in _XLA_CPU_FLAGS
                 if jaxlib is None or jaxlib < _XLA_FLAGS_REMOVED.get(f.split("=")[0], (1_000_000, 0)))


def configure_cpu_process(cpu: int | None = None) -> int | None:
    """Pin this process to one CPU and set the XLA:CPU flags above.

    Must run before ``import jax`` to take effect. ``BORINOT_NO_PIN=1`` skips the pinning
    (a workstation, a GPU host); ``BORINOT_NO_XLA_FLAGS=1`` skips the flags.

    Args:
      cpu: the CPU index to use; default: the first CPU this process may run on.

    Returns:
      The CPU pinned to, or None when pinning was skipped or is unsupported.
    """
    if not os.environ.get("BORINOT_NO_XLA_FLAGS"):
        flags = os.environ.get("XLA_FLAGS", "").split()
        for flag in xla_flags_for(_installed_jaxlib()):
            if flag.split("=")[0] not in " ".join(flags):
                flags.append(flag)
        os.environ["XLA_FLAGS"] = " ".join(flags)
    if os.environ.get("BORINOT_NO_PIN"):
        return None
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    if not hasattr(os, "sched_setaffinity"):
        return None
    allowed = sorted(os.sched_getaffinity(0))
    chosen = allowed[0] if cpu is None else cpu
    os.sched_setaffinity(0, {chosen})
    return chosen


#: gen-0 threshold of Python's cycle collector while tracing (the default is 700)
TRACING_GC_THRESHOLD = 50_000


def relax_gc_for_tracing() -> None:
    """Run Python's cycle collector ~70x less often (gen-0 threshold 700 -> 50 000).

    Tracing and lowering JAX programs allocate millions of short-lived containers; with the
    default threshold the collector ran thousands of times and took ≈ 0.3 s of a 2.7 s warm
    ``borinot solve`` (perf: ``gc_collect_main`` + ``visit_*``), for no memory gained. For
    processes that compile and then exit or run Python at leisure (the CLI's solve and simulate,
    tests, benchmarks), not for a real-time loop: the onboard runtime freezes its heap instead
    (``borinot_runtime.realtime``).
    """
    _, gen1, gen2 = gc.get_threshold()
    gc.set_threshold(TRACING_GC_THRESHOLD, max(gen1, 50), max(gen2, 100))


def loops_run_op_by_op(hlo_text: str) -> list[str]:
    """The while loops of a compiled CPU program that XLA did not make into one kernel.

    ``hlo_text``: ``compiled.as_text()`` of a ``jax.jit(...).lower(...).compile()``. A loop
    that the ``SmallWhileLoopHoistingPass`` accepted sits in a computation called through a
    ``call`` marked ``xla_cpu_small_call``; every other loop reachable from the entry runs its
    body op by op (one thunk each). Returns those loops' names (empty: every loop is one
    kernel). A diagnostic for tests and benchmarks: an Eigen-sized matrix product or a custom
    call added to a loop body shows up here.
    """
    import re

    computations = {}
    for m in re.finditer(r"^(ENTRY )?%([\w.\-]+) .*?\{\n(.*?)^\}", hlo_text, re.S | re.M):
        computations[m.group(2)] = (bool(m.group(1)), m.group(3))
    entry = next((name for name, (is_entry, _) in computations.items() if is_entry), None)
    callee = re.compile(r"(?:body|condition|to_apply|calls|true_computation|false_computation)=%([\w.\-]+)"
                        r"|branch_computations=\{([^}]*)\}")
    seen, stack, loops = set(), [entry], []
    while stack:
        name = stack.pop()
        if name is None or name in seen or name not in computations:
            continue
        seen.add(name)
        for line in computations[name][1].splitlines():
            if "xla_cpu_small_call" in line or " fusion(" in line:
                continue  # one kernel (or a fused elementwise kernel): nothing inside is dispatched
            if " while(" in line:
                loops.append(line.split("=")[0].strip().lstrip("%"))
            for m in callee.finditer(line):
                names = [m.group(1)] if m.group(1) else re.findall(r"%([\w.\-]+)", m.group(2))
                stack.extend(names)
    return loops


def tracing_for_cpu() -> bool:
    """Whether the program being traced runs on the CPU: the platform of ``jax_default_device``
    when it is set, else of the default backend. (Structure choices made at trace time: the
    solver's node loop, the large-system Cholesky.)"""
    import jax

    device = jax.config.jax_default_device
    if device is None:
        return jax.default_backend() == "cpu"
    return (device if isinstance(device, str) else device.platform) == "cpu"
