"""Discrete steps and their Jacobians vs Crocoddyl, tangent-space FD, and each other."""

import jax
import numpy as np
import pytest

from borinot_jax import dynamics as bd
from .crocoddyl_reference import crocoddyl_models as cm

from .helpers import random_controls, random_states

DT = 0.02
N = 20


def rel_err(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)).max() / max(1.0, np.abs(np.asarray(b)).max())


@pytest.fixture(scope="module")
def borinot_batch(borinot_desc):
    X = random_states(borinot_desc.pin_model, N, seed=40, vel_scale=1.5)
    U = random_controls(6, 2, N, seed=41)
    return X, U


@pytest.fixture(scope="module")
def borinot_jacobians(borinot, borinot_batch):
    """(integrator, method) -> (x', Fx, Fu) on the batch; each compiled once."""
    X, U = borinot_batch
    out = {}
    # The autodiff reference for RK4 takes ~40 s to compile; RK4 is checked against
    # Crocoddyl and central differences instead.
    for integrator, method in (("euler", "structured"), ("euler", "autodiff"), ("rk4", "structured")):
        f = jax.jit(jax.vmap(lambda x, u: bd.step_jacobians(borinot, x, u, DT, integrator, method)))
        out[integrator, method] = f(X, U)
    return out


def crocoddyl_reference(desc, integrator, X, U):
    iam = cm.integrated_model(desc, DT, integrator)
    data = iam.createData()
    res = []
    for x, u in zip(X, U):
        iam.calc(data, x, u)
        iam.calcDiff(data, x, u)
        res.append((data.xnext.copy(), data.Fx.copy(), data.Fu.copy()))
    return res, iam


def crocoddyl_fd_fx(iam, x, u, eps=1e-6):
    """Central FD, on the tangent space, of Crocoddyl's own calc."""
    state, data = iam.state, iam.createData()
    iam.calc(data, x, u)
    x1 = data.xnext.copy()
    cols = []
    for e in np.eye(state.ndx) * eps:
        iam.calc(data, state.integrate(x, e), u)
        plus = state.diff(x1, data.xnext)
        iam.calc(data, state.integrate(x, -e), u)
        cols.append((plus - state.diff(x1, data.xnext)) / (2 * eps))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("method", ["structured", "autodiff"])
def test_euler_matches_crocoddyl(borinot_desc, borinot_batch, borinot_jacobians, method):
    X, U = borinot_batch
    xn, Fx, Fu = borinot_jacobians["euler", method]
    ref, _ = crocoddyl_reference(borinot_desc, "euler", X, U)
    for k, (x1, Fx_c, Fu_c) in enumerate(ref):
        assert np.abs(bd.difference(x1, xn[k])).max() < 1e-10
        assert rel_err(Fx[k], Fx_c) < 1e-8
        assert rel_err(Fu[k], Fu_c) < 1e-8


def test_rk4_matches_crocoddyl(borinot_desc, borinot_batch, borinot_jacobians):
    """State and Fu match Crocoddyl's RK4; Fx matches FD of Crocoddyl's own calc.

    Crocoddyl 3.2.1's RK4 calcDiff is not the exact derivative of its calc (its Fx differs
    from central differences of its own calc by ~1e-6 relative), so Fx is checked against
    those central differences instead.
    """
    X, U = borinot_batch
    xn, Fx, Fu = borinot_jacobians["rk4", "structured"]
    ref, iam = crocoddyl_reference(borinot_desc, "rk4", X, U)
    for k, (x1, _, Fu_c) in enumerate(ref):
        assert np.abs(bd.difference(x1, xn[k])).max() < 1e-10
        assert rel_err(Fu[k], Fu_c) < 1e-8
    for k in range(4):
        assert rel_err(Fx[k], crocoddyl_fd_fx(iam, X[k], U[k])) < 1e-7


def test_structured_equals_autodiff(borinot_jacobians):
    s, a = borinot_jacobians["euler", "structured"], borinot_jacobians["euler", "autodiff"]
    for x, y in zip(s, a):
        assert rel_err(x, y) < 1e-11


def test_rk4_jacobians_match_finite_differences(borinot, borinot_batch, borinot_jacobians):
    X, U = borinot_batch
    _, Fx, Fu = borinot_jacobians["rk4", "structured"]
    Fx_fd, Fu_fd = fd_jacobians(borinot, "rk4", X[0], U[0])
    assert rel_err(Fx[0], Fx_fd) < 1e-7
    assert rel_err(Fu[0], Fu_fd) < 1e-7


def fd_jacobians(model, integrator, x, u, eps=1e-6):
    """Central FD on the tangent space of x (+) dx and of u."""
    x1 = bd.step(model, x, u, DT, integrator)
    f = jax.jit(lambda x_, u_: bd.difference(x1, bd.step(model, x_, u_, DT, integrator)))
    Fx = np.stack([(f(bd.integrate(x, e), u) - f(bd.integrate(x, -e), u)) / (2 * eps) for e in np.eye(model.ndx) * eps], 1)
    Fu = np.stack([(f(x, u + e) - f(x, u - e)) / (2 * eps) for e in np.eye(model.nu) * eps], 1)
    return Fx, Fu


def test_jacobians_match_finite_differences_on_random_tree(tree_desc, tree):
    """Generality: a branching tree with every joint type and tilted rotors (Euler; RK4 is
    composed from the same pieces and checked on Borinot)."""
    integrator = "euler"
    X = random_states(tree_desc.pin_model, 2, seed=50)
    U = random_controls(tree.nr, tree.nj, 2, seed=51)
    jac = jax.jit(lambda x, u: bd.step_jacobians(tree, x, u, DT, integrator))
    for x, u in zip(X, U):
        _, Fx, Fu = jac(x, u)
        Fx_fd, Fu_fd = fd_jacobians(tree, integrator, x, u)
        assert rel_err(Fx, Fx_fd) < 1e-6
        assert rel_err(Fu, Fu_fd) < 1e-6


def test_jacobians_match_finite_differences_without_joints():
    platform = bd.load_robot("borinot_platform")
    X = random_states(bd.load_description("borinot_platform").pin_model, 2, seed=52)
    U = random_controls(6, 0, 2, seed=53)
    jac = jax.jit(lambda x, u: bd.step_jacobians(platform, x, u, DT, "euler"))
    for x, u in zip(X, U):
        _, Fx, Fu = jac(x, u)
        Fx_fd, Fu_fd = fd_jacobians(platform, "euler", x, u)
        assert rel_err(Fx, Fx_fd) < 1e-6
        assert rel_err(Fu, Fu_fd) < 1e-6


def test_acceleration_derivatives_match_finite_differences(borinot, borinot_batch):
    X, U = borinot_batch
    x, u = X[0], U[0]
    a, a_x, a_u = jax.jit(lambda x, u: bd.acceleration_derivatives(borinot, x, u))(x, u)
    f = jax.jit(lambda x_, u_: bd.acceleration(borinot, x_, u_))
    np.testing.assert_allclose(a, f(x, u), atol=1e-12)
    eps = 1e-6
    a_x_fd = np.stack([(f(bd.integrate(x, e), u) - f(bd.integrate(x, -e), u)) / (2 * eps) for e in np.eye(16) * eps], 1)
    a_u_fd = np.stack([(f(x, u + e) - f(x, u - e)) / (2 * eps) for e in np.eye(8) * eps], 1)
    assert rel_err(a_x, a_x_fd) < 1e-7
    assert rel_err(a_u, a_u_fd) < 1e-7
