"""float32 products are full float32 in every program the solver traces (``_precision.py``).

A GPU since Ampere computes a DEFAULT-precision float32 ``dot`` in TensorFloat-32 (10-bit
mantissa): an H100 solved 0 of 1024 float32 tracking problems to a feasible trajectory that
way, all of which converge on the CPU. The test cannot run on a GPU here, so it checks the
cause instead of the symptom: every ``dot_general`` in the traced solve of a Borinot problem
asks for HIGHEST precision, whatever the user's global default."""

import jax
import jax.extend
import jax.numpy as jnp
import pytest

from borinot_jax import solvers  # noqa: F401  (BoxFDDP)
from borinot_jax.solvers import fddp as _fddp

from .test_solver_borinot import tail_problem

pytestmark = pytest.mark.timeout(300)


def _dot_precisions(jaxpr) -> list:
    """The ``precision`` parameter of every dot_general in ``jaxpr`` and its sub-jaxprs."""
    found = []
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "dot_general":
            found.append(eqn.params["precision"])
        for sub in jax.extend.core.jaxprs_in_params(eqn.params):
            found += _dot_precisions(sub)
    return found


def _assert_all_highest(jaxpr):
    """Every dot_general of ``jaxpr`` (there are more than 10: the dynamics and the sweeps) is HIGHEST."""
    precisions = _dot_precisions(jaxpr)
    assert len(precisions) > 10  # the dynamics and the sweeps do hold matrix products
    highest = (jax.lax.Precision.HIGHEST, jax.lax.Precision.HIGHEST)
    wrong = [p for p in precisions if p != highest]
    assert not wrong, f"{len(wrong)} of {len(precisions)} products at {set(map(str, wrong))}"


def _float32(tree):
    return jax.tree_util.tree_map(lambda a: a.astype(jnp.float32) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree)


@pytest.mark.parametrize("user_default", [None, "tensorfloat32"])
def test_every_product_of_a_float32_solve_is_full_precision(borinot, user_default):
    problem, xs, us = _float32(tail_problem(borinot))
    solver = solvers.BoxFDDP(max_iter=3)
    with jax.default_matmul_precision(user_default):
        jaxpr = jax.make_jaxpr(lambda p, xs, us: _fddp.run(p, solver, xs, us))(problem, xs, us).jaxpr
    _assert_all_highest(jaxpr)


def test_every_product_of_the_pool_program_is_full_precision(borinot):
    """The batch pool (``solve_batch``'s default on one device) traces its own program around
    the solver's steps: its products are full float32 too."""
    from borinot_jax.solvers import pool as _pool

    problem, xs, us = _float32(tail_problem(borinot))
    batch = jax.tree_util.tree_map(lambda a: jnp.stack([a, a]), (problem, xs, us))
    solver = solvers.BoxFDDP(max_iter=3)
    with jax.default_matmul_precision("tensorfloat32"):
        empty = _pool._empty_pool(*batch[:1], solver, *batch[1:], width=2, is_feasible=False)
        advance = lambda p, xs, us, pool: _pool._advance(p, solver, xs, us, pool, chunk=3, is_feasible=False)  # noqa: E731
        jaxpr = jax.make_jaxpr(advance)(*batch, empty).jaxpr
    _assert_all_highest(jaxpr)
