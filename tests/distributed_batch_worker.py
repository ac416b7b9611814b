"""One process of a multi-process ``solvers.solve_batch`` (tests/test_distributed.py runs two).

Usage: python -m tests.distributed_batch_worker COORDINATOR NUM_PROCESSES PROCESS_ID OUT.npz

Every process joins the run, solves the same batch of pendulum swing-ups (the batch split over
every process's devices) and, alone, each problem one by one on its own device; it writes both.
"""

import sys

from borinot_jax._cpu import configure_cpu_process

configure_cpu_process()
import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)


def main(coordinator: str, n: int, pid: int, out: str) -> None:
    import numpy as np

    from borinot_jax import _distributed, solvers

    _distributed.initialize(_distributed.cluster_config(coordinator, n, pid, heartbeat_timeout_s=30))
    from .test_solver_lqr import PENDULUM_X0S, pendulum_problem  # (it makes arrays: after joining)

    assert jax.device_count() == n * jax.local_device_count() and jax.process_count() == n
    base = pendulum_problem()
    problems = solvers.stack_problems([base.replace(x0=x0) for x0 in PENDULUM_X0S])
    solver = solvers.BoxFDDP(max_iter=100)
    batched = solvers.solve_batch(problems, solver, schedule="fused")
    assert all(a.is_fully_addressable for a in jax.tree_util.tree_leaves(batched))  # whole, here
    singles = [solvers.solve(base.replace(x0=x0), solver) for x0 in PENDULUM_X0S]
    np.savez(out, **{f"batched_{k}": np.asarray(getattr(batched, k)) for k in ("xs", "us", "cost", "iterations", "status")},
             **{f"single_{k}": np.stack([np.asarray(getattr(s, k)) for s in singles])
                for k in ("xs", "us", "cost", "iterations", "status")})
    jax.distributed.shutdown()


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4])
