"""Thrust allocation, actuation and hover, against the documented table and Crocoddyl."""

import jax
import numpy as np
import pinocchio as pin

from borinot_jax import dynamics as bd
from .crocoddyl_reference import crocoddyl_models as cm

from .helpers import random_controls, random_states

C = 0.016894178
X = [0.0, 0.0, 0.1602146997, -0.1602146997, 0.1602146997, -0.1602146997]
Y = [-0.185, 0.185, 0.0925, -0.0925, -0.0925, 0.0925]
SPIN = [1, -1, 1, -1, -1, 1]


def test_borinot_description_numbers(borinot):
    assert (borinot.nq, borinot.nv, borinot.nx, borinot.ndx, borinot.nu) == (9, 8, 17, 16, 8)
    np.testing.assert_allclose(borinot.total_mass(), 2.940538, atol=1e-6)
    np.testing.assert_allclose(borinot.rotor_position[:, :2], np.stack([X, Y], 1), atol=1e-12)
    np.testing.assert_allclose(borinot.rotor_position[:, 2], 0.05)
    np.testing.assert_allclose(borinot.rotor_spin, SPIN)
    np.testing.assert_allclose(borinot.u_lb, [0.0] * 6 + [-2.5, -2.5])
    np.testing.assert_allclose(borinot.u_ub, [16.1] * 6 + [2.5, 2.5])
    platform = bd.load_robot("borinot_platform")
    assert (platform.nq, platform.nv, platform.nu) == (7, 6, 6)
    np.testing.assert_allclose(platform.total_mass(), 2.079, atol=1e-9)


def test_allocation_matrix_is_the_documented_table(borinot):
    """Rows fz = 1, mx = y, my = -x, mz = s c (borinot_model.md section 3.3), fx = fy = 0."""
    A = np.asarray(bd.allocation_matrix(borinot))
    expected = np.stack([np.zeros(6), np.zeros(6), np.ones(6), np.array(Y), -np.array(X), C * np.array(SPIN)])
    np.testing.assert_allclose(A, expected, atol=1e-12)


def test_actuation_matches_crocoddyl(tree_desc, tree, borinot_desc, borinot):
    for desc, model in ((borinot_desc, borinot), (tree_desc, tree)):
        state, actuation = cm.state_and_actuation(desc)
        data = actuation.createData()
        X = random_states(desc.pin_model, 5, seed=1)
        U = random_controls(model.nr, model.nj, 5, seed=2)
        tau = jax.vmap(lambda u: bd.generalized_force(model, u))(U)
        for k in range(5):
            actuation.calc(data, X[k], U[k])
            np.testing.assert_allclose(tau[k], data.tau, atol=1e-12)


def test_hover_controls_give_zero_acceleration(borinot_desc, borinot):
    x0 = bd.zero_state(borinot.nj)
    u = jax.jit(bd.hover_controls)(borinot, x0)
    np.testing.assert_allclose(bd.acceleration(borinot, x0, u), 0.0, atol=1e-12)
    # Independent statics: the rotor wrench cancels gravity acting at Pinocchio's COM.
    pm = borinot_desc.pin_model
    com = pin.centerOfMass(pm, pm.createData(), np.asarray(x0[: pm.nq]))
    mg = pin.computeTotalMass(pm) * 9.81
    expected = [0.0, 0.0, mg, mg * com[1], -mg * com[0], 0.0]
    np.testing.assert_allclose(bd.allocation_matrix(borinot) @ u[:6], expected, atol=1e-9)
    assert np.all(u[:6] > 0.0) and np.all(u[:6] < 16.1)
    gravity_torques = pin.computeGeneralizedGravity(pm, pm.createData(), np.asarray(x0[: pm.nq]))[6:]
    np.testing.assert_allclose(u[6:], gravity_torques, atol=1e-12)  # limb hanging down: ~2e-5 N m
    x1 = bd.step(borinot, x0, u, 0.02)
    np.testing.assert_allclose(x1, x0, atol=1e-14)
