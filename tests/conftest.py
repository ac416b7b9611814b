"""Shared fixtures. Pins each test process to its own core before JAX starts (see _cpu.py).

Under pytest-xdist (``-n 2``) worker ``gwK`` takes the K-th allowed CPU: two single-core
processes are safe (the jaxlib hang needs one process spanning both cores) and halve the
wall time of the compile-heavy suite.
"""

import os

from borinot_jax._cpu import configure_cpu_process, relax_gc_for_tracing


def pytest_configure(config):
    """Pin before any JAX computation: each xdist worker to its own CPU, a plain run to one.

    The xdist controller runs no tests and stays unpinned, so the workers it spawns can
    still see (and choose among) all CPUs.
    """
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker is None and getattr(config.option, "numprocesses", None):
        return  # xdist controller
    cpu = None
    if worker is not None and worker.startswith("gw") and hasattr(os, "sched_getaffinity"):
        allowed = sorted(os.sched_getaffinity(0))
        cpu = allowed[int(worker[2:]) % len(allowed)]
    configure_cpu_process(cpu)
    if not os.environ.get("BORINOT_TEST_DEFAULT_GC"):
        relax_gc_for_tracing()  # the suite traces thousands of programs (_cpu.py)
    import jax

    jax.config.update("jax_enable_x64", True)
    # A compilation cache shared by the workers of one run (and by later local runs):
    # programs compiled twice in a session (e.g. the CLI's) are read back from disk.
    if not os.environ.get("BORINOT_TEST_NO_CACHE"):
        jax.config.update("jax_compilation_cache_dir", str(config.rootpath / ".pytest_cache" / "jax-cache"))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


import numpy as np
import pytest

from borinot_jax import dynamics as bd
from borinot_jax.dynamics.description import RotorDescription

from .helpers import random_tree_model


@pytest.fixture(scope="session")
def borinot_desc():
    return bd.load_description("borinot")


@pytest.fixture(scope="session")
def borinot(borinot_desc):
    return bd.build_model(borinot_desc)


@pytest.fixture(scope="session")
def tree_desc():
    """A random 8-joint tree (all joint types, branching) with 4 tilted rotors."""
    model = random_tree_model(8, seed=3)
    rotors = tuple(
        RotorDescription(f"r{k}", np.array([0.2 * np.cos(a), 0.2 * np.sin(a), 0.1]),
                         np.array([0.1 * np.sin(a), 0.1, 1.0]) / np.linalg.norm([0.1 * np.sin(a), 0.1, 1.0]),
                         (-1.0) ** k, 0.02, 0.0, 30.0)
        for k, a in enumerate(np.linspace(0, 2 * np.pi, 4, endpoint=False))
    )
    return bd.description_from_pinocchio(model, rotors, torque_bounds=np.tile([-5.0, 5.0], (model.nv - 6, 1)), name="tree")


@pytest.fixture(scope="session")
def tree(tree_desc):
    return bd.build_model(tree_desc)
