"""Benchmark problems shared by the benchmark scripts (ours and Crocoddyl's, same numbers).

- ``bench_sagittal``: the 255-node mission of ``tests.crocoddyl_reference.bench_sagittal``.
- ``tracking``: a 35-node, 20 ms Rail-MPC-style problem (the MPC size): starting at the
  bench_sagittal optimum's state at t = 1.0 s, track its next 35 nodes with
  1/2 |x (-) x_ref|^2_W + 0.01 * 1/2 |u - u_hover|^2, W = diag(100 (position), 100
  (attitude), 10 (joints), 10 (linear velocity), 10 (angular velocity), 1 (joint rates));
  terminal 10 * 1/2 |x (-) x_ref,N|^2_W.
- ``batch``: bench_sagittal copies whose hold waypoint is drawn around (5, 0, 0) m.
"""

from __future__ import annotations

import numpy as np

TRACK_K0, TRACK_N = 50, 35
TRACK_W = np.array([100.0] * 3 + [100.0] * 3 + [10.0] * 2 + [10.0] * 3 + [10.0] * 3 + [1.0] * 2)
W_CONTROL, W_TERMINAL = 0.01, 10.0


def tracking_ours(model, xs_ref, us_hover):
    """(Problem, xs_init, us_init) tracking xs_ref[TRACK_K0 : TRACK_K0 + TRACK_N + 1]."""
    from borinot_jax.costs import CostStack, TermValues, make_residual
    from borinot_jax.problem import assemble_problem

    ref = np.asarray(xs_ref[TRACK_K0 : TRACK_K0 + TRACK_N + 1])
    running = CostStack(("track", "reg_control"), (make_residual("state"), make_residual("control")))
    terminal = CostStack(("track",), (make_residual("state"),), terminal=True)
    values = [dict(track=TermValues(1.0, ref[k], act_weights=TRACK_W), reg_control=TermValues(W_CONTROL, us_hover))
              for k in range(TRACK_N)]
    tv = dict(track=TermValues(W_TERMINAL, ref[-1], act_weights=TRACK_W))
    pb = assemble_problem(model, ref[0], [0.02] * TRACK_N, running, values, terminal, tv)
    return pb, np.tile(ref[0], (TRACK_N + 1, 1)), np.tile(us_hover, (TRACK_N, 1))


def tracking_crocoddyl(desc, xs_ref, us_hover):
    import crocoddyl

    from tests.crocoddyl_reference.crocoddyl_models import shooting_problem, state_and_actuation

    state, actuation = state_and_actuation(desc)
    ref = np.asarray(xs_ref[TRACK_K0 : TRACK_K0 + TRACK_N + 1], float)
    u_h = np.asarray(us_hover, float)

    def track(k):
        return ("track", crocoddyl.ResidualModelState(state, ref[k], actuation.nu), crocoddyl.ActivationModelWeightedQuad(TRACK_W), 1.0)

    running = [[track(k), ("reg_control", crocoddyl.ResidualModelControl(state, u_h), crocoddyl.ActivationModelQuad(actuation.nu), W_CONTROL)]
               for k in range(TRACK_N)]
    name, res, act, _ = track(TRACK_N)
    problem, _, _ = shooting_problem(desc, ref[0], [0.02] * TRACK_N, running, [(name, res, act, W_TERMINAL)])
    return problem, [ref[0].copy() for _ in range(TRACK_N + 1)], [u_h.copy() for _ in range(TRACK_N)]


def batch_of_bench(problem, size: int, seed: int = 0):
    """``size`` copies of bench_sagittal with hold waypoints drawn from (5, 0, 0) + N(0, 0.3^2) m."""
    import jax
    import jax.numpy as jnp

    from tests.crocoddyl_reference.bench_sagittal import node_targets

    hold = np.array([t is not None and t[0] == 5.0 for t in node_targets()])
    rng = np.random.default_rng(seed)
    offsets = rng.normal(scale=0.3, size=(size, 3))
    offsets[0] = 0.0
    refs = np.asarray(problem.cost.running.refs["base_placement"])
    batch = np.repeat(refs[None], size, axis=0)
    batch[:, hold, :3] += offsets[:, None, :]
    stacked = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (size,) + a.shape), problem)
    running = stacked.cost.running.replace(refs=dict(stacked.cost.running.refs, base_placement=jnp.asarray(batch)))
    return stacked.replace(cost=stacked.cost.replace(running=running))


def batch_of(name: str, base, xs, us, size: int, dtype, seed: int | None = None):
    """``size`` problems of ``base``'s structure and their warm starts (leading axis ``size``):
    bench_sagittal copies with their hold waypoint varied (:func:`batch_of_bench`), or tracking
    problems whose initial base position is varied by N(0, 5 cm) per axis (seed: ``size``)."""
    import jax
    import jax.numpy as jnp

    if name == "bench_sagittal":
        probs = batch_of_bench(base, size)
    else:
        probs = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (size,) + a.shape), base)
        rng = np.random.default_rng(size if seed is None else seed)
        x0 = np.asarray(probs.x0).copy()
        x0[:, :3] += rng.normal(scale=0.05, size=(size, 3))
        probs = probs.replace(x0=jnp.asarray(x0, dtype))
    xs_b = jnp.broadcast_to(jnp.asarray(xs, dtype), (size,) + np.shape(xs))
    us_b = jnp.broadcast_to(jnp.asarray(us, dtype), (size,) + np.shape(us))
    return probs, xs_b, us_b
