"""The bundled contact mission ``perch`` (issue 18): it solves, and the tip holds the wall
through the touch-down (split from test_missions.py: its compile takes minutes on a CI core,
and xdist's ``--dist loadfile`` runs a file on one worker)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from borinot_jax import dynamics as bd

from .helpers import SolvedMissions, check_bundled_solution


@pytest.fixture(scope="module")
def solved(borinot):
    return SolvedMissions(borinot)


@pytest.mark.timeout(1500)
def test_perch_solves(solved):
    check_bundled_solution(*solved["perch"])


@pytest.mark.timeout(1500)
def test_perch_holds_the_tip_through_a_touch_down(solved):
    """The perch mission (contacts): the tip is still from the touch-down to the release, the
    contact force is zero off the wall, and the one impact is the touch-down's."""
    from borinot_jax.dynamics import contact as bc

    m, sol = solved["perch"]
    dyn, modes = m.problem.dynamics, m.problem.modes
    assert dyn.impacts and np.nonzero(np.asarray(modes.impact).sum(axis=1))[0].tolist() == [39]
    xs, _ = m.trim(sol.xs, sol.us)
    held = np.asarray(modes.state.active[: m.n_nodes, 0]) > 0
    k = np.nonzero(held)[0]
    assert k[0] == 40 and k[-1] == 89  # touch (one node, taken from perch by the waypoint rule) + perch
    tip = np.stack([np.asarray(bd.frame_placement(m.model, jnp.asarray(x[:9]), m.model.frame_id("flying_arm_2__ee"))[1])
                    for x in xs[k[0] : k[-1] + 2]])
    # the drift of the discrete constraint (Kd only, semi-implicit Euler): 0.23 mm when the tip
    # only rested there, 4.05 mm (mostly z, along the wall) under the 5 N push, 6.0 mm with the
    # touch node's cone too (measured)
    assert np.abs(tip - tip[0]).max() < 7e-3
    np.testing.assert_allclose(tip[0], [0.40, -0.0593, -0.30], atol=0.025)  # the soft touch waypoint: 1.99 cm
    f = jax.vmap(lambda x, u, s: bc.contact_forces(m.model, dyn.contacts, s, x, u))(sol.xs[:-1], sol.us, modes.state)
    assert np.all(np.asarray(f)[: m.n_nodes][~held] == 0.0) and np.abs(np.asarray(f)[k]).max() > 1.0
    # the perch stage's push (5 N into the wall, -x on the robot) inside its cone (mu 0.5 inner
    # pyramid: |f_y|, |f_z| <= 0.354 f_n; f_n >= 1 N), to the barrier's slack; the touch node
    # (40) inside the same cone (without its own cone term the plan pulled 27 N there, which
    # no wall gives: the MuJoCo closed loop then touched 0.19 s late)
    push = np.asarray(f)[k]
    assert -5.5 < push[1:, 0].mean() < -3.5, push[1:, 0].mean()
    assert np.all(-push[:, 0] >= 0.95) and np.all(np.abs(push[:, 1:]) <= 0.354 * -push[:, :1] + 0.05)
