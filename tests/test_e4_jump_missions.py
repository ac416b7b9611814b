"""The bundled E4 jump-and-fly missions ``jump_50/70/90`` (issue 18, robot borinot_rail): they
solve, push, fly and land as the paper's experiment (split from test_missions.py: minutes of
compile and solve on a CI core, one xdist worker per file under ``--dist loadfile``)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from borinot_jax import dynamics as bd
from borinot_jax import solvers

from .helpers import SolvedMissions, check_bundled_solution


@pytest.fixture(scope="module")
def solved(borinot):
    return SolvedMissions(borinot)


@pytest.mark.timeout(1500)
@pytest.mark.parametrize("name", ["jump_50", "jump_70", "jump_90"])
def test_jump_mission_solves(solved, name):
    check_bundled_solution(*solved[name])


@pytest.mark.timeout(1500)
def test_jumps_push_fly_and_land_as_the_paper(solved):
    """E4 planned (jump_50/70/90, robot borinot_rail): the thrust stays at its stage bounds
    (50/70/90 % of the moving weight); the leg pushes off, the robot flies falling at
    (100 - thrust) % of g (the slope of v_z in flight, +-1 % g: the leg's swing), higher and
    longer with more thrust; the foot is back on the ground (to 2 cm) from the touch node on;
    the ground only pushes, inside its cone (mu 1: the inner pyramid's 0.707; to the soft
    barrier's 5 %), at push and landing."""
    from borinot_jax.dynamics import contact as bc

    heights = []
    for name, alpha in (("jump_50", 0.5), ("jump_70", 0.7), ("jump_90", 0.9)):
        m, sol = solved[name]
        assert int(sol.status) == solvers.Status.CONVERGED, (name, sol.describe())
        xs, us = m.trim(sol.xs, sol.us)
        mass = sum(i.mass for i in m.spec.robot.description.pin_model.inertias)
        np.testing.assert_allclose(us[:, :6], alpha * mass * 9.81 / 6, rtol=1e-4)
        (_, push_end), (_, flight_end) = m.spec.stage_times()[:2]
        t = np.arange(m.n_nodes + 1) * m.spec.dt
        takeoff = m.spec.stages[0].nodes
        assert xs[takeoff, 11] > 1.0, (name, xs[takeoff, 11])  # base v_z at take-off [m/s]
        k = np.nonzero((t > push_end + 2 * m.spec.dt) & (t < flight_end - 2 * m.spec.dt))[0]
        slope = np.polyfit(t[k], xs[k, 11], 1)[0]
        assert abs(100 * slope / -9.81 - 100 * (1 - alpha)) < 1.0, (name, 100 * slope / -9.81)
        heights.append(xs[:, 2].max() - xs[0, 2])
        touch = m.spec.stages[0].nodes + m.spec.stages[1].nodes
        ee = m.model.frame_id("flying_arm_2__ee")
        foot_z = np.array([float(bd.frame_placement(m.model, jnp.asarray(x[:9]), ee)[1][2]) for x in xs[touch:]])
        # back on the ground at the touch node and kept there (soft costs on a fixed schedule:
        # measured -0.5 / +1.5 / +1.4 cm at the touch node, within -1.2..+1.5 cm while landing)
        assert np.abs(foot_z).max() < 0.02, (name, foot_z[0], foot_z.min(), foot_z.max())
        dyn, modes = m.problem.dynamics, m.problem.modes
        f = np.asarray(jax.vmap(lambda x, u, s, m=m, dyn=dyn: bc.contact_forces(m.model, dyn.contacts, s, x, u))(
            sol.xs[:-1], sol.us, modes.state))[: m.n_nodes, 6:9]  # the foot (rows 6-8; the rail's are 0-5)
        on = np.asarray(modes.state.active)[: m.n_nodes, 8] > 0
        assert on[:takeoff].all() and not on[takeoff:touch].any() and on[touch:].all()
        # the cone is a quadratic barrier (1000 per second): measured |f_x| / f_z up to 0.742
        # (jump_50, at 70 N), |f_x| 0.16 N where f_z is 0 (jump_90's last nodes)
        assert np.all(f[on, 2] >= -0.05) and np.all(np.abs(f[on, 0]) <= 0.75 * f[on, 2] + 0.2), name
    assert heights[0] < heights[1] < heights[2], heights
