"""The hover-hold LQR (the runtime's fallback controller): an independent DARE solution and
the nonlinear closed loop in MuJoCo."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from borinot_jax import dynamics as bd
from borinot_jax.mpc import tracking_control
from borinot_jax.mpc.hover import hold_plan, hover_lqr_gain


@pytest.fixture(scope="module")
def gain(borinot):
    x0 = np.asarray(bd.zero_state(borinot.nj))
    return hover_lqr_gain(borinot, x0)


def test_gain_equals_scipys_discrete_riccati_solution(borinot, gain):
    scipy_linalg = pytest.importorskip("scipy.linalg")
    from borinot_jax.dynamics.derivatives import step_jacobians
    from borinot_jax.mpc import RAIL_CONTROL_WEIGHT, rail_state_weights

    u_h, K = gain
    x0 = np.asarray(bd.zero_state(borinot.nj))
    _, A, B = (np.asarray(a) for a in step_jacobians(borinot, x0, u_h, 0.02))
    Q, R = np.diag(rail_state_weights(borinot.nj)), RAIL_CONTROL_WEIGHT * np.eye(borinot.nu)
    P = scipy_linalg.solve_discrete_are(A, B, Q, R)
    K_ref = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(K, K_ref, rtol=1e-6, atol=1e-6 * np.abs(K_ref).max())
    # hover controls: zero acceleration at the hover
    np.testing.assert_allclose(np.sum(u_h[:6]), float(np.sum(borinot.body_mass)) * 9.81, rtol=1e-3)


def test_gain_does_not_depend_on_the_hold_position_or_yaw(borinot, gain):
    x = np.array(bd.zero_state(borinot.nj))
    x[:3] = [3.0, -2.0, 1.5]
    yaw = 0.7
    x[3:7] = [0, 0, np.sin(yaw / 2), np.cos(yaw / 2)]
    _, K = hover_lqr_gain(borinot, x)
    np.testing.assert_allclose(K, gain[1], atol=1e-6 * np.abs(K).max())


def test_hold_recovers_from_an_offset_in_mujoco(borinot_desc, borinot, gain):
    """The LQR hold, run through the tracking controller at 400 Hz on the MuJoCo plant,
    brings a 20 cm / 10 degree offset back to the hold point."""
    from borinot_jax.sim.plant import MujocoPlant

    u_h, K = gain
    x_hold = np.array(bd.zero_state(borinot.nj))
    xs, us, Ks = (jnp.asarray(a) for a in hold_plan(x_hold, u_h, K, 35, borinot.nj))
    x0 = x_hold.copy()
    x0[:3] = [0.2, -0.1, 0.15]
    x0[3:7] = [np.sin(0.087), 0, 0, np.cos(0.087)]
    plant = MujocoPlant(borinot_desc, x0)
    lb, ub = jnp.asarray(borinot.u_lb), jnp.asarray(borinot.u_ub)
    track = jax.jit(lambda x: tracking_control(xs, us, Ks, 0.0, 0.02, x, 0.0, lb, ub))
    u = np.asarray(u_h)
    for k in range(3000):  # 3 s at 1 kHz, control updated at 400 Hz
        if k == 0 or int(k * 0.4) != int((k - 1) * 0.4):
            u = np.asarray(track(jnp.asarray(plant.measure())))
        plant.step(u)
    x = plant.state()
    assert np.linalg.norm(x[:3] - x_hold[:3]) < 0.01, x[:3]
    assert np.linalg.norm(x[7 + borinot.nj:]) < 0.05
