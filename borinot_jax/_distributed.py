"""Several processes, one JAX program: ``jax.distributed`` for design studies and batches.

JAX's multi-controller model: every process (one per host, or one per GPU, or several CPU
processes on one host) runs the *same* Python program on the same inputs; ``jax.devices()``
then lists every process's devices, a ``jax.sharding.Mesh`` over them splits a batch axis
across all of them, and one jitted call runs each process's share on its own devices. Inputs
and outputs of such a call are *global* arrays that no single process holds whole; this module
makes them from, and turns them back into, plain host arrays that every process holds:

- :func:`initialize` — ``jax.distributed.initialize`` from explicit values, the environment
  (``JAX_COORDINATOR_ADDRESS``, ``JAX_NUM_PROCESSES``, ``JAX_PROCESS_ID``) or JAX's own cluster
  detection (SLURM, Open MPI, mpi4py, Kubernetes); must run before any JAX computation.
- :func:`put_global` — a host array every process holds whole, as a global array with a given
  sharding (each process places only its own devices' slices).
- :func:`gather` — a pytree of global arrays back to numpy on every process (an all-gather;
  on one process, a plain transfer).
- :func:`broadcast_from_first` / :func:`broadcast_bytes` — process 0's value on every process
  (what process 0 alone read from disk, or computed where every process must then agree).

Failure: when a process dies or stops answering, JAX's coordination service notices within its
heartbeat timeout and *terminates* every other process from C++ (``LOG(FATAL)``, SIGABRT): no
Python code runs. ``borinot study --distributed`` therefore runs its work in a child process
and reports such an end itself (``borinot_jax.cli``); results written so far stay on disk.

On CPUs the cross-process collectives are gloo's (JAX's default), over TCP.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

#: The environment variables read for values not given explicitly (the first is also JAX's own).
ENV_COORDINATOR, ENV_NUM_PROCESSES, ENV_PROCESS_ID = "JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID"
#: Variables that JAX's cluster detection recognises (SLURM, Open MPI; mpi4py and Kubernetes need
#: their own packages): with one of them set, unset values are left to JAX.
CLUSTER_MARKERS = ("SLURM_JOB_ID", "OMPI_COMM_WORLD_SIZE", "OMPI_MCA_orte_hnp_uri")


@dataclasses.dataclass(frozen=True)
class ClusterConfig:
    """How this process joins the run; None: left to JAX's cluster detection."""

    coordinator: str | None
    num_processes: int | None
    process_id: int | None
    heartbeat_timeout_s: int = 100
    init_timeout_s: int = 300

    @property
    def detected(self) -> bool:
        """True when some value is left to JAX's cluster detection."""
        return None in (self.coordinator, self.num_processes, self.process_id)


def cluster_config(coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None,
                   heartbeat_timeout_s: int = 100, init_timeout_s: int = 300, environ=None) -> ClusterConfig:
    """The run's cluster values from arguments, then the environment; checked, before any JAX work.

    Raises:
      ValueError: a malformed value (the message names it), or no values and no cluster that
        JAX detects (SLURM, Open MPI).
    """
    env = os.environ if environ is None else environ

    def integer(name, value, env_name):
        if value is None and env.get(env_name) not in (None, ""):
            value = env[env_name]
            name = env_name
        if value is None:
            return None
        try:
            out = int(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected an integer, got {value!r}") from None
        return out

    coordinator = coordinator or env.get(ENV_COORDINATOR) or None
    if coordinator is not None:
        host, sep, port = coordinator.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f"coordinator: expected HOST:PORT (the address of process 0, e.g. node01:12345), "
                             f"got {coordinator!r}")
    n = integer("--num-processes", num_processes, ENV_NUM_PROCESSES)
    i = integer("--process-id", process_id, ENV_PROCESS_ID)
    if n is not None and n < 1:
        raise ValueError(f"--num-processes: expected an integer >= 1, got {n}")
    if i is not None and (i < 0 or (n is not None and i >= n)):
        raise ValueError(f"--process-id: expected 0 <= id < num_processes ({n}), got {i}")
    for name, v in (("--heartbeat-timeout", heartbeat_timeout_s), ("--init-timeout", init_timeout_s)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name}: expected a whole number of seconds >= 1, got {v!r}")
    config = ClusterConfig(coordinator, n, i, heartbeat_timeout_s, init_timeout_s)
    if config.detected and not any(env.get(k) for k in CLUSTER_MARKERS):
        missing = [name for name, v in (("--coordinator HOST:PORT", coordinator), ("--num-processes N", n),
                                         ("--process-id I", i)) if v is None]
        raise ValueError(f"no cluster to join: give {', '.join(missing)} (or {ENV_COORDINATOR}, {ENV_NUM_PROCESSES}, "
                         f"{ENV_PROCESS_ID}), or run under SLURM or Open MPI, whose variables JAX reads")
    return config


def initialize(config: ClusterConfig) -> tuple[int, int]:
    """``jax.distributed.initialize`` with ``config``; returns (process id, process count).

    Blocks until every process has joined (at most ``config.init_timeout_s``)."""
    import jax

    jax.distributed.initialize(config.coordinator, config.num_processes, config.process_id,
                               initialization_timeout=config.init_timeout_s,
                               heartbeat_timeout_seconds=config.heartbeat_timeout_s)
    return jax.process_index(), jax.process_count()


def process_count() -> int:
    import jax

    return jax.process_count()


def is_first_process() -> bool:
    """True on process 0 (the one that writes files and prints progress), and when alone."""
    import jax

    return jax.process_index() == 0


def spans_processes(sharding) -> bool:
    """True when ``sharding`` (or a device list) places data on devices of other processes."""
    import jax

    devices = sharding if isinstance(sharding, list | tuple) else sharding.device_set
    return any(d.process_index != jax.process_index() for d in devices)


def put_global(tree, sharding):
    """A pytree of host arrays, the same whole value on every process, as global arrays laid out by
    ``sharding`` (every process places only its own devices' slices; with one process this is
    ``jax.device_put``)."""
    import jax

    if not spans_processes(sharding):
        return jax.device_put(tree, sharding)

    def one(a):
        a = np.asarray(a)
        return jax.make_array_from_callback(a.shape, sharding, lambda index: a[index])

    return jax.tree_util.tree_map(one, tree)


def gather(tree):
    """A pytree of (possibly global) arrays as numpy arrays, whole, on every process."""
    import jax

    if process_count() == 1:
        return jax.tree_util.tree_map(np.asarray, tree)
    from jax.experimental import multihost_utils

    def one(a):
        if isinstance(a, jax.Array) and not a.is_fully_addressable:
            return np.asarray(multihost_utils.process_allgather(a, tiled=True))
        return np.asarray(a)

    return jax.tree_util.tree_map(one, tree)


def broadcast_from_first(tree):
    """Process 0's values of a pytree of arrays on every process (shapes must agree)."""
    if process_count() == 1:
        return tree
    import jax
    from jax.experimental import multihost_utils

    return jax.tree_util.tree_map(np.asarray, multihost_utils.broadcast_one_to_all(tree))


def broadcast_bytes(data: bytes | None) -> bytes:
    """Process 0's ``data`` on every process (others may pass None): e.g. a file only process 0
    can read."""
    if process_count() == 1:
        return data or b""
    first = is_first_process()
    payload = (data or b"") if first else b""
    n = int(broadcast_from_first(np.array([len(payload)], np.int64))[0])
    buf = np.frombuffer(payload, np.uint8) if first else np.zeros(n, np.uint8)
    if n == 0:
        return b""
    return bytes(broadcast_from_first(buf).astype(np.uint8))
